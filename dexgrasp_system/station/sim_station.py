"""The simulated station: plant, scene graph, camera and joint controllers in one Diagram.

Exported ports (the hardware interface exports the same names, except ``sim_only.*``):
  inputs   panda.position_commanded (7), allegro.position_commanded (16, joint_0..15)
  outputs  panda.state_estimated (14), allegro.state_estimated (32, [q; v] by joint name),
           camera0.depth_image, camera0.point_cloud (in W),
           sim_only.body_poses (ground truth, simulation only), sim_only.contact_results (the plant's),
           sim_only.viewer_image (ImageRgba8U: a colour camera placed for a person, ``scenario.viewer``;
           renders only when evaluated; the filmstrip's source, simulation only)

The Panda wears its published link meshes when rtb-data is installed (robot_visuals.dress_panda).

Camera imperfections (``scenario.camera_noise``, e.g. stations/sim_noisy.yaml): depth noise is applied
to the rendered depth image before it is exported or turned into a cloud, and the cloud is put in W
with the believed (calibrated) X_WC' = X_WC * X_CC', while the camera renders from the true X_WC.
``SimStation.X_WC`` is the pose perception uses (X_WC'); ``SimStation.X_WC_true`` the rendering one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    MakeRenderEngineVtk,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RenderCameraCore,
    RenderEngineVtkParams,
    Role,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.perception import DepthImageToPointCloud
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, MatrixGain
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, PixelType, RgbdSensor

from dexgrasp_system import robot_models, robot_visuals
from dexgrasp_system.drake_release import ReleasableLeafSystem, add_plant_and_scene_graph
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, look_at
from dexgrasp_system.sim.contact import assign_contact, contact_properties
from dexgrasp_system.sim.protocol import load_protocol
from dexgrasp_system.station.gravity_compensation import GravityCompensation
from dexgrasp_system.station.object_body import add_object_body
from dexgrasp_system.station.scenario import BoxObjectConfig, Scenario
from dexgrasp_system.station.settle import settled_pose


@dataclass
class SimStation:
    diagram: object
    plant: object
    scene_graph: object
    instances: robot_models.RobotInstances
    object_instance: object
    X_WC: RigidTransform  # the camera pose perception uses (calibrated; = X_WC_true without calibration error)
    visualizer: object = None  # MeshcatVisualizer, when built with meshcat
    X_WC_true: RigidTransform | None = None  # the pose the camera renders from (simulation ground truth)
    object_model: object = None  # the ObjectModel of a library or mesh-file object; None for the box
    object_points_M: np.ndarray | None = None  # (N, 3) points of the object's surface in M (ground truth)


def object_points_M(scenario: Scenario, model=None, max_points: int = 2000) -> np.ndarray:
    """Points of the object in its frame M: the mesh's vertices (evenly subsampled to ``max_points``), or
    the scenario box's 8 corners. Ground truth, for judging and probing the simulation."""
    if model is None:
        half = np.asarray(scenario.object.size, float) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    v = np.asarray(model.mesh.vertices, float)
    return v[:: max(1, len(v) // max_points)]


class DepthNoiseSystem(ReleasableLeafSystem):
    """Depth image (ImageDepth32F, metres) -> the same image with ``perception.noise`` depth noise.

    Each evaluation draws from np.random.default_rng((seed, round(t * 1e6))): one image per time is
    reproducible, and images at different times get independent noise.
    """

    def __init__(self, noise, seed: int, width: int, height: int, depth_range_m: tuple[float, float]):
        super().__init__()
        self._noise, self._seed, self._range = noise, int(seed), depth_range_m
        self._in = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(ImageDepth32F(width, height)),
                                       self._calc, prerequisites_of_calc={self._in.ticket()})

    def _calc(self, context, output):
        from dexgrasp_system.perception.noise import apply_depth_noise

        image = self._in.Eval(context)
        depth = np.array(image.data[:, :, 0], dtype=np.float32)
        lo, hi = self._range
        depth[~((depth >= lo) & (depth <= hi))] = np.nan  # Drake: 0 too close, inf too far
        rng = np.random.default_rng((self._seed, int(round(context.get_time() * 1e6))))
        noisy = apply_depth_noise(depth, self._noise, rng)
        noisy[~((noisy >= lo) & (noisy <= hi))] = np.inf  # out of range after the noise: no return
        out = output.get_mutable_value()
        out.resize(image.width(), image.height())
        out.mutable_data[:, :, 0] = noisy


def box_sdf(cfg: BoxObjectConfig) -> str:
    """SDFormat text of a solid box with uniform density, its frame at the box centre."""
    x, y, z = cfg.size
    m = cfg.mass
    ixx, iyy, izz = m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12
    r, g, b, a = cfg.rgba
    return f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="{cfg.name}"><link name="{cfg.name}">
  <inertial><mass>{m}</mass><inertia><ixx>{ixx}</ixx><iyy>{iyy}</iyy><izz>{izz}</izz>
    <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
  <visual name="visual"><geometry><box><size>{x} {y} {z}</size></box></geometry>
    <material><diffuse>{r} {g} {b} {a}</diffuse></material></visual>
  <collision name="collision"><geometry><box><size>{x} {y} {z}</size></box></geometry></collision>
</link></model></sdf>"""


def object_default_pose(cfg: BoxObjectConfig) -> RigidTransform:
    """X_WM: the box resting on the table top (z = 0 in W)."""
    return RigidTransform(RollPitchYaw(0, 0, np.radians(cfg.yaw_deg)),
                          [cfg.p_WO[0], cfg.p_WO[1], cfg.size[2] / 2])


def object_model(cfg: BoxObjectConfig):
    """The ObjectModel of a mesh-file object (``cfg.mesh_file``) or a library object (``cfg.library``).

    ValueError / FileNotFoundError (from the object library or mesh import) say what is wrong.
    """
    from dexgrasp_system.objects import build_object, find_object, import_mesh

    if cfg.mesh_file:
        return import_mesh(cfg.mesh_file, name=cfg.name, scale=cfg.mesh_scale)
    if not cfg.library:
        raise ValueError("the object is the scenario's box: it has neither a library name nor a mesh file")
    return build_object(find_object(cfg.library))


def add_library_object(plant, cfg: BoxObjectConfig, model=None):
    """Adds a library or mesh-file object (its convex pieces for contact and for looks), resting on the table.

    Returns (model instance, X_WM, ObjectModel). ``cfg.name`` becomes the body's name. ``model``: an
    ObjectModel already built from cfg (else built here). Call before Finalize().
    """
    model = model if model is not None else object_model(cfg)
    body = add_object_body(plant, cfg.name, model, rgba=cfg.rgba)
    instance = body.model_instance()
    X_WM = RigidTransform(RollPitchYaw(0, 0, np.radians(cfg.yaw_deg)),
                          [cfg.p_WO[0], cfg.p_WO[1], -float(model.mesh.bounds[0][2])])
    return instance, X_WM, model


def viewer_camera(scenario: Scenario, scene_graph) -> RgbdSensor:
    """The person's colour camera (``scenario.viewer``, aimed at the object's place); simulation only."""
    v = scenario.viewer
    p_WC, p_WT = v.pose(scenario.object.p_WO)
    core = RenderCameraCore("vtk", CameraInfo(v.width, v.height, np.radians(v.fov_y_deg)),
                            ClippingRange(0.02, 10.0), RigidTransform())
    color = ColorRenderCamera(core, show_window=False)
    depth = AZURE_KINECT_NFOV.drake_depth_camera("vtk")  # unused; RgbdSensor wants one
    return RgbdSensor(parent_id=scene_graph.world_frame_id(), X_PB=look_at(p_WC, p_WT), color_camera=color,
                      depth_camera=depth)


def make_sim_station(scenario: Scenario, meshcat=None) -> SimStation:
    """Builds the simulated station Diagram. ``meshcat`` (optional) receives live visualisation."""
    builder = DiagramBuilder()
    plant_config = MultibodyPlantConfig(time_step=scenario.time_step, contact_model=scenario.contact_model,
                                        discrete_contact_approximation=scenario.discrete_contact_approximation,
                                        sap_near_rigid_threshold=scenario.sap_near_rigid_threshold)
    plant, scene_graph = add_plant_and_scene_graph(builder, plant_config)
    instances = robot_models.add_robot(plant, scenario.resolve(scenario.directives))
    robot_visuals.dress_panda(plant, scene_graph, instances.panda)
    gains = robot_models.load_gains(scenario.resolve(scenario.gains))
    robot_models.apply_pd_gains(plant, instances.panda, gains["panda"])
    robot_models.apply_pd_gains(plant, instances.allegro, gains["allegro"])
    parser = robot_models.make_parser(plant)
    model = None
    if scenario.object.library or scenario.object.mesh_file:
        obj, X_WM, model = add_library_object(plant, scenario.object)
    else:
        (obj,) = parser.AddModelsFromString(box_sdf(scenario.object), "sdf")
        X_WM = object_default_pose(scenario.object)
    body = plant.GetBodyByName(scenario.object.name, obj)
    props = None if scenario.contact_protocol is None else contact_properties(load_protocol(scenario.contact_protocol))
    if model is not None:  # a library or mesh object starts where it rests, not where it was stood (settle.py)
        X_WM = settled_pose(model, X_WM, plant_config, props)
    plant.SetDefaultFloatingBaseBodyPose(body, X_WM)
    if props is not None:  # the hand and the object touch as in the grasp trial
        hand_and_object = [plant.get_body(b) for b in plant.GetBodyIndices(instances.allegro)] + [body]
        assign_contact(plant, scene_graph, hand_and_object, props)
    plant.Finalize()
    q0 = plant.GetDefaultPositions()
    q0[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = scenario.q_home_panda
    q0[robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)] = scenario.q_home_allegro
    plant.SetDefaultPositions(q0)

    gravity = builder.AddNamedSystem("gravity_compensation", GravityCompensation(plant))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port(0))
    builder.Connect(gravity.get_output_port(0), plant.get_actuation_input_port())
    for prefix, instance, names in (("panda", instances.panda, robot_models.PANDA_JOINT_NAMES),
                                    ("allegro", instances.allegro, ALLEGRO_JOINT_NAMES)):
        D = builder.AddNamedSystem(f"{prefix}.desired_state",
                                   MatrixGain(robot_models.desired_state_selector(plant, instance, names)))
        builder.Connect(D.get_output_port(), plant.get_desired_state_input_port(instance))
        builder.ExportInput(D.get_input_port(), f"{prefix}.position_commanded")
        S = builder.AddNamedSystem(f"{prefix}.state_by_name",
                                   MatrixGain(robot_models.instance_state_selector(plant, instance, names)))
        builder.Connect(plant.get_state_output_port(instance), S.get_input_port())
        builder.ExportOutput(S.get_output_port(), f"{prefix}.state_estimated")

    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    cam, noise = scenario.camera, scenario.camera_noise
    X_WC_true = look_at(cam.p_WC, cam.p_WT)
    X_WC = X_WC_true if noise is None else X_WC_true.multiply(noise.X_CCbelieved())
    sensor = builder.AddNamedSystem(cam.name, RgbdSensor(
        parent_id=scene_graph.world_frame_id(), X_PB=X_WC_true,
        depth_camera=AZURE_KINECT_NFOV.drake_depth_camera("vtk"), show_window=False))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    depth_port = sensor.depth_image_32F_output_port()
    depth_noise = None if noise is None else noise.depth_noise_model()
    if depth_noise is not None:
        noisy = builder.AddNamedSystem(f"{cam.name}.depth_noise", DepthNoiseSystem(
            depth_noise, noise.seed, AZURE_KINECT_NFOV.width, AZURE_KINECT_NFOV.height,
            (AZURE_KINECT_NFOV.min_depth_m, AZURE_KINECT_NFOV.max_depth_m)))
        builder.Connect(depth_port, noisy.get_input_port())
        depth_port = noisy.get_output_port()
    to_cloud = builder.AddNamedSystem(f"{cam.name}.to_point_cloud", DepthImageToPointCloud(
        AZURE_KINECT_NFOV.drake_camera_info(), PixelType.kDepth32F))
    builder.Connect(depth_port, to_cloud.depth_image_input_port())
    if noise is None:
        builder.Connect(sensor.body_pose_in_world_output_port(), to_cloud.camera_pose_input_port())
    else:  # the calibrated pose, not the true one
        X_WC_source = builder.AddNamedSystem(f"{cam.name}.calibrated_pose",
                                             ConstantValueSource(AbstractValue.Make(X_WC)))
        builder.Connect(X_WC_source.get_output_port(), to_cloud.camera_pose_input_port())
    builder.ExportOutput(depth_port, f"{cam.name}.depth_image")
    builder.ExportOutput(to_cloud.point_cloud_output_port(), f"{cam.name}.point_cloud")
    builder.ExportOutput(plant.get_body_poses_output_port(), "sim_only.body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "sim_only.contact_results")
    viewer = builder.AddNamedSystem("viewer_camera", viewer_camera(scenario, scene_graph))
    builder.Connect(scene_graph.get_query_output_port(), viewer.query_object_input_port())
    builder.ExportOutput(viewer.color_image_output_port(), "sim_only.viewer_image")
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration, prefix="scene"))
    diagram = builder.Build()
    diagram.set_name("sim_station")
    return SimStation(diagram, plant, scene_graph, instances, obj, X_WC, visualizer, X_WC_true, model,
                      object_points_M(scenario, model))

"""RobotSelfFilter: the camera's points that lie on the robot itself, removed before perception.

At its observe pose the hand hangs over the table in the camera's view. The workspace crop used to keep
it out by height alone (z < 0.23 m), and so cut the top off every taller object: the planner, the IK's
object stand-in and the motion checks never saw the last 2 cm of a 25 cm can, and the thumb swept it
(``pringles``, trial seed 1). This system drops instead every point within ``margin_m`` of the robot's
own collision shapes (the URDFs' spheres, boxes and cylinders; the table is not the robot) at its
measured joint state, as a real robot's perception does, so that the crop can reach above any object.

Ports
  inputs   point_cloud   (abstract pydrake.perception.PointCloud, in W), e.g. ``camera0.point_cloud``
           panda.state   (14) the arm's estimated [q; v]
           allegro.state (32) the hand's estimated [q; v], by joint name
  output   point_cloud   (abstract PointCloud, in W) the finite points in the workspace that are not on the
                         robot
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Capsule, Cylinder, Sphere
from pydrake.multibody.plant import MultibodyPlant
from pydrake.perception import BaseField, Fields, PointCloud

from dexgrasp_system import paths, robot_models
from dexgrasp_system.drake_release import ReleasableLeafSystem, add_plant_and_scene_graph
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.perception.segmentation import SegmentationConfig, crop_to_workspace


class RobotShapes:
    """The robot's collision primitives (Panda, mount, Allegro; not the table), posed at a joint state, and
    the test of points against them inflated by ``margin_m``."""

    def __init__(self, margin_m: float, directives=paths.ROBOT_DIRECTIVES):
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ValueError(f"margin_m={margin_m} must be a finite distance >= 0 (metres)")
        from pydrake.systems.framework import DiagramBuilder

        self.margin_m = float(margin_m)
        builder = DiagramBuilder()
        plant, scene_graph = add_plant_and_scene_graph(builder)
        inst = robot_models.add_robot(plant, directives)
        plant.Finalize()
        self._plant: MultibodyPlant = plant
        self._diagram = builder.Build()
        self._ctx = plant.GetMyMutableContextFromRoot(self._diagram.CreateDefaultContext())
        self._arm = robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)
        self._hand = robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)
        insp = scene_graph.model_inspector()
        self._shapes = []  # (body, X_BG (4, 4), kind, size)
        for model in (inst.panda, inst.mount, inst.allegro):
            for b in plant.GetBodyIndices(model):
                body = plant.get_body(b)
                for gid in plant.GetCollisionGeometriesForBody(body):
                    shape, X_BG = insp.GetShape(gid), insp.GetPoseInFrame(gid).GetAsMatrix4()
                    if isinstance(shape, Sphere):
                        self._shapes.append((body, X_BG, "sphere", np.array([shape.radius()])))
                    elif isinstance(shape, Box):
                        self._shapes.append((body, X_BG, "box", np.array([shape.width(), shape.depth(),
                                                                          shape.height()]) / 2))
                    elif isinstance(shape, Cylinder | Capsule):
                        kind = "cylinder" if isinstance(shape, Cylinder) else "capsule"
                        self._shapes.append((body, X_BG, kind, np.array([shape.radius(), shape.length() / 2])))
                    else:
                        raise ValueError(f"RobotShapes: collision geometry '{insp.GetName(gid)}' of body "
                                         f"'{body.name()}' is a {type(shape).__name__}; only spheres, boxes, "
                                         "cylinders and capsules are handled")

    @property
    def num_shapes(self) -> int:
        return len(self._shapes)

    def on_robot(self, p_WP: np.ndarray, q_panda, q_allegro) -> np.ndarray:
        """(N,) bool: which points p_WP (N, 3) lie within margin_m of a robot shape at (q_panda, q_allegro)."""
        p = np.asarray(p_WP, float).reshape(-1, 3)
        q = self._plant.GetPositions(self._ctx)
        q[self._arm], q[self._hand] = np.asarray(q_panda, float)[:7], np.asarray(q_allegro, float)[:16]
        self._plant.SetPositions(self._ctx, q)
        hit = np.zeros(len(p), bool)
        m = self.margin_m
        for body, X_BG, kind, size in self._shapes:
            X_WG = self._plant.EvalBodyPoseInWorld(self._ctx, body).GetAsMatrix4() @ X_BG
            reach = np.linalg.norm(size) + m  # a bounding sphere first: most points are far from most shapes
            near = np.einsum("ij,ij->i", p - X_WG[:3, 3], p - X_WG[:3, 3]) <= reach * reach
            if not near.any():
                continue
            p_G = (p[near] - X_WG[:3, 3]) @ X_WG[:3, :3]  # the near points in the shape's frame
            if kind == "sphere":
                inside = np.linalg.norm(p_G, axis=1) <= size[0] + m
            elif kind == "box":
                inside = np.linalg.norm(np.maximum(np.abs(p_G) - size, 0.0), axis=1) <= m
            elif kind == "cylinder":  # axis z; distance to the solid cylinder
                radial = np.maximum(np.linalg.norm(p_G[:, :2], axis=1) - size[0], 0.0)
                axial = np.maximum(np.abs(p_G[:, 2]) - size[1], 0.0)
                inside = np.hypot(radial, axial) <= m
            else:  # capsule: distance to its axis segment
                off_axis = p_G.copy()
                off_axis[:, 2] -= np.clip(p_G[:, 2], -size[1], size[1])
                inside = np.linalg.norm(off_axis, axis=1) <= size[0] + m
            hit[np.flatnonzero(near)[inside]] = True
        return hit


class RobotSelfFilter(ReleasableLeafSystem):
    """See the module docstring. ``shapes``: a RobotShapes (its margin is the filter's). ``workspace``: the
    perception config whose crop box is applied first (perception/segmentation.crop_to_workspace, which
    segmentation applies anyway):
    it cuts the points the shapes are tested against from about 130 000 to 52 000 at the home pose, and the
    filter's time from 277 to 40 ms. On the hardware the filter runs when perception takes its observation."""

    def __init__(self, shapes: RobotShapes, workspace: SegmentationConfig | None = None):
        super().__init__()
        self._shapes = shapes
        self._workspace = workspace
        self._cloud = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud(0)))
        self._panda = self.DeclareVectorInputPort("panda.state", 14)
        self._hand = self.DeclareVectorInputPort("allegro.state", 32)
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud(0)), self._calc)

    def _calc(self, context, output):
        p = self._cloud.Eval(context).xyzs().T
        p = p[np.isfinite(p).all(axis=1)] if self._workspace is None else crop_to_workspace(p, self._workspace)
        keep = p[~self._shapes.on_robot(p, self._panda.Eval(context)[:7], self._hand.Eval(context)[:16])]
        cloud = PointCloud(len(keep), Fields(BaseField.kXYZs))
        cloud.mutable_xyzs()[:] = keep.T.astype(np.float32)
        output.set_value(cloud)

"""The Drake grasp-trial simulator: the label source and the success metric of the project.

A MultibodyPlant holds the hand-only Allegro welded at the world origin (so W = H) and the object
free at X_HM = X_MH^-1, with gravity off. The hand starts slightly open, closes towards the grasp's
joints plus a squeeze under PD control, then a disturbance pushes the object along each axis of
its initial frame M in turn. Every parameter comes from a versioned protocol (protocol.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Convex
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import QuaternionFloatingJoint, RotationalInertia, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain

from dexgrasp_system import robot_models
from dexgrasp_system.drake_release import add_plant_and_scene_graph
from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.objects.model import ObjectModel
from dexgrasp_system.sim.contact import assign_contact, contact_properties
from dexgrasp_system.sim.penetration import PenetrationQuery
from dexgrasp_system.sim.protocol import Protocol, load_protocol

FAIL_PENETRATION = "penetration"
FAIL_LOST = "lost_during_closing"


@dataclass
class TrialResults:
    """Per-grasp outcomes. D = number of disturbance directions; NaN where a phase did not run."""

    protocol: str
    protocol_version: int
    directions: tuple[str, ...]
    success: np.ndarray  # (B,) bool
    failure: list[str]  # (B,) "" on success, else "penetration", "lost_during_closing" or a direction
    displacement_m: np.ndarray  # (B, D) object displacement at the end of each push, from its post-closing pose
    rotation_rad: np.ndarray  # (B, D) object rotation angle at the end of each push
    closing_displacement_m: np.ndarray  # (B,) how far the object moved while the hand closed
    initial_penetration_m: np.ndarray  # (B,) deepest hand-surface point inside the object at the grasp
    sim_time_s: np.ndarray  # (B,) simulated seconds
    wall_time_s: np.ndarray  # (B,) wall-clock seconds
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.success)

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success)) if len(self) else float("nan")

    @staticmethod
    def concatenate(parts: list[TrialResults]) -> TrialResults:
        if not parts:
            raise ValueError("nothing to concatenate")
        first = parts[0]
        return TrialResults(
            first.protocol, first.protocol_version, first.directions,
            np.concatenate([p.success for p in parts]), sum((p.failure for p in parts), []),
            np.concatenate([p.displacement_m for p in parts]), np.concatenate([p.rotation_rad for p in parts]),
            np.concatenate([p.closing_displacement_m for p in parts]),
            np.concatenate([p.initial_penetration_m for p in parts]),
            np.concatenate([p.sim_time_s for p in parts]), np.concatenate([p.wall_time_s for p in parts]))


def object_mass(obj: ObjectModel, protocol: Protocol) -> tuple[float, np.ndarray]:
    """(mass kg, inertia about the COM in M) under the protocol's mass rule."""
    if protocol.object_mass == "real":
        return obj.mass_kg, np.asarray(obj.inertia_M)
    mass = protocol.object_density_kg_m3 * obj.volume_m3
    return mass, np.asarray(obj.inertia_M) * (mass / obj.mass_kg)


class GraspTrialSimulator:
    """Builds the trial Diagram once per (object, protocol) and runs any number of grasps on it."""

    def __init__(self, obj: ObjectModel, protocol: Protocol | str, add_extras=None):
        """``add_extras(plant)``: adds more bodies (e.g. a table, sim/table_hold.py) before Finalize()."""
        self.obj = obj
        self.protocol = p = load_protocol(protocol)
        self.mass_kg, self.inertia_M = object_mass(obj, p)
        builder = DiagramBuilder()
        plant, scene_graph = add_plant_and_scene_graph(builder, MultibodyPlantConfig(
            time_step=p.time_step, contact_model=p.contact_model,
            discrete_contact_approximation=p.discrete_contact_approximation))
        plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
        hand = robot_models.add_hand(plant, RigidTransform())
        props = contact_properties(p)
        assign_contact(plant, scene_graph, [plant.get_body(b) for b in plant.GetBodyIndices(hand)], props)
        instance = plant.AddModelInstance("object")
        inertia = RotationalInertia(*np.diag(self.inertia_M), *self.inertia_M[[0, 0, 1], [1, 2, 2]])
        body = plant.AddRigidBody("object", instance,
                                  SpatialInertia.MakeFromCentralInertia(self.mass_kg, np.zeros(3), inertia))
        # Isaac-Gym-style damping (a velocity decay rate c, mass independent) as the floating joint's own
        # damping, which SAP treats implicitly: force -m c_lin v, torque -(mean principal inertia) c_ang w.
        self.root = plant.AddJoint(QuaternionFloatingJoint(
            "object_root", plant.world_frame(), body.body_frame(),
            angular_damping=p.angular_damping_per_s * float(np.trace(self.inertia_M)) / 3,
            translational_damping=p.linear_damping_per_s * self.mass_kg))
        for i, piece in enumerate(obj.convex_pieces_M):
            plant.RegisterCollisionGeometry(body, RigidTransform(), Convex(np.asarray(piece, float).T, f"piece{i}"),
                                            f"piece{i}", props)
        robot_models.apply_pd_gains(plant, hand, {n: (p.hand_kp[i], p.hand_kd[i])
                                                  for i, n in enumerate(ALLEGRO_JOINT_NAMES)})
        if add_extras is not None:
            add_extras(plant)
        plant.Finalize()
        desired = builder.AddSystem(MatrixGain(robot_models.desired_state_selector(plant, hand, ALLEGRO_JOINT_NAMES)))
        builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(hand))
        builder.ExportInput(desired.get_input_port(), "hand_q_desired")
        self.diagram = builder.Build()
        self.plant, self.body, self.hand = plant, body, hand
        self.simulator = Simulator(self.diagram)
        self._ctx = self.simulator.get_mutable_context()
        self._plant_ctx = plant.GetMyContextFromRoot(self._ctx)
        self._q_idx = robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)
        self._penetration = PenetrationQuery(obj.mesh)
        if p.disturbance == "acceleration":
            self.push_newtons = self.mass_kg * p.disturbance_magnitude
        else:
            self.push_newtons = obj.volume_m3 * p.disturbance_magnitude

    def _push(self, f_W) -> None:
        """Applies a constant force f_W (N) at the object's centre of mass (the origin of M)."""
        F = ExternallyAppliedSpatialForce()
        F.body_index = self.body.index()
        F.p_BoBq_B = np.zeros(3)
        F.F_Bq_W = SpatialForce(tau=np.zeros(3), f=np.asarray(f_W, dtype=float))
        self.plant.get_applied_spatial_force_input_port().FixValue(self._plant_ctx, [F])

    @property
    def penetration(self) -> PenetrationQuery:
        """The start-penetration query the trial judges with (``max_initial_penetration_m``), on the same mesh."""
        return self._penetration

    def _object_pose(self) -> RigidTransform:
        return self.plant.EvalBodyPoseInWorld(self._plant_ctx, self.body)

    def run(self, grasps_M) -> TrialResults:
        """Simulates each grasp (B, 25) given in the object frame M."""
        g = check_grasps(grasps_M).double().numpy()
        p = self.protocol
        D = len(p.directions)
        B = g.shape[0]
        out = TrialResults(p.name, p.version, p.directions, np.zeros(B, bool), [""] * B, np.full((B, D), np.nan),
                           np.full((B, D), np.nan), np.full(B, np.nan), self._penetration.penetration_m(g),
                           np.zeros(B), np.zeros(B))
        X_MH = grasp_poses(g)
        for b in range(B):
            t0 = time.perf_counter()
            if p.max_initial_penetration_m is not None and out.initial_penetration_m[b] > p.max_initial_penetration_m:
                out.failure[b] = FAIL_PENETRATION
                out.wall_time_s[b] = time.perf_counter() - t0
                continue
            q_start, q_goal = p.closing_targets(g[b, Q_SLICE])
            X_WM0 = RigidTransform(X_MH[b]).inverse()  # W = H
            self._reset(q_start, q_goal, X_WM0)
            self.simulator.AdvanceTo(p.close_duration_s)
            X_ref = self._object_pose()
            out.closing_displacement_m[b] = np.linalg.norm(X_ref.translation() - X_WM0.translation())
            failure = FAIL_LOST if out.closing_displacement_m[b] > p.lost_during_closing_m else ""
            R_WM0 = X_WM0.rotation().matrix()
            for d, axis_M in enumerate(p.direction_vectors()):
                if failure and p.stop_at_first_failure:
                    break
                self._push(self.push_newtons * (R_WM0 @ axis_M))
                self.simulator.AdvanceTo(self._ctx.get_time() + p.direction_duration_s)
                X = self._object_pose()
                out.displacement_m[b, d] = np.linalg.norm(X.translation() - X_ref.translation())
                out.rotation_rad[b, d] = (X_ref.rotation().inverse() @ X.rotation()).ToAngleAxis().angle()
                moved = out.displacement_m[b, d] > p.max_displacement_m
                turned = p.max_rotation_rad is not None and out.rotation_rad[b, d] > p.max_rotation_rad
                if (moved or turned) and not failure:
                    failure = p.directions[d]
            out.failure[b] = failure
            out.success[b] = not failure
            out.sim_time_s[b] = self._ctx.get_time()
            out.wall_time_s[b] = time.perf_counter() - t0
        return out

    def _reset(self, q_start, q_goal, X_WM0) -> None:
        self._ctx.SetTime(0.0)
        q = self.plant.GetPositions(self._plant_ctx)
        q[self._q_idx] = q_start
        self.plant.SetPositions(self._plant_ctx, q)
        self.root.SetPose(self._plant_ctx, X_WM0)
        self.plant.SetVelocities(self._plant_ctx, np.zeros(self.plant.num_velocities()))
        self.diagram.GetInputPort("hand_q_desired").FixValue(self._ctx, q_goal)
        self._push(np.zeros(3))
        self.simulator.Initialize()


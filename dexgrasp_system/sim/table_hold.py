"""Does a grasp hold an object that stands on a table, under its own weight, for as long as the station
carries it? (simulation only; a check of grasps, not a success judge).

The ``strict`` grasp trial (sim/trial.py) closes the hand on a floating object with gravity off, then
pushes it along each axis for ``direction_duration_s`` (0.3 s). The station closes the hand on an
object that stands on the table under gravity, then holds it for the whole lift, carry and rotation
(about 9 s). Some grasps pass the first and not the second: ``metal_mug``'s most used oracle grasp held
in the hand-only trial, yet hanging in the hand it creeps and turns 16 degrees in 6 s, and it dropped in
4 of 5 station trials.

``TableHoldTrial`` is the same hand-only trial (the same plant, contact, gains, closing targets and
time step of the protocol) with two changes while the hand closes and then settles: the object's weight
(mass x 9.81 along -z of M at the start, as a force at its centre of mass) and a table, a locked box whose
top is the plane of the object's base. Then the table is taken away and the object hangs in the hand for
``hang_s``; it held if, against its pose after settling, it moved less than the protocol's
``max_displacement_m`` and turned less than its ``max_rotation_rad``. Gravity stays along -z of M, so
the rotations of the station's trial, which turn the load in the hand, are not reproduced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import QuaternionFloatingJoint, SpatialInertia, UnitInertia

from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.objects.model import ObjectModel
from dexgrasp_system.sim.protocol import Protocol
from dexgrasp_system.sim.trial import GraspTrialSimulator

GRAVITY_M_S2 = 9.81
# The station's table (models/franka_allegro/table.sdf) sets no friction, so it takes Drake's default, 1.
TABLE_FRICTION = 1.0
_TABLE_SIZE_M = (1.0, 1.0, 0.1)


@dataclass
class TableHoldResults:
    held: np.ndarray  # (B,) bool
    moved_m: np.ndarray  # (B,) how far the object moved while hanging, from its pose after settling
    turned_rad: np.ndarray  # (B,) how far it turned meanwhile
    closing_moved_m: np.ndarray  # (B,) how far closing and settling on the table moved it from the grasp
    diverged: np.ndarray  # (B,) bool: the simulation blew up (e.g. a hand that cuts the locked table); not held


class TableHoldTrial(GraspTrialSimulator):
    """The hand-only grasp trial with the object's weight and a table under it (module docstring)."""

    def __init__(self, obj: ObjectModel, protocol: Protocol | str = "strict", settle_s: float = 0.5):
        if not settle_s >= 0:
            raise ValueError(f"settle_s must be >= 0 seconds, got {settle_s}")
        self._z_base = float(obj.mesh.bounds[0][2])
        self._settle_s = float(settle_s)
        self._table = None
        super().__init__(obj, protocol, add_extras=self._add_table)

    def _add_table(self, plant) -> None:
        body = plant.AddRigidBody("table", plant.AddModelInstance("table"),
                                  SpatialInertia(100.0, np.zeros(3), UnitInertia.SolidBox(*_TABLE_SIZE_M)))
        self._table = plant.AddJoint(QuaternionFloatingJoint("table_root", plant.world_frame(), body.body_frame()))
        plant.RegisterCollisionGeometry(body, RigidTransform([0.0, 0.0, -_TABLE_SIZE_M[2] / 2]), Box(*_TABLE_SIZE_M),
                                        "table", CoulombFriction(TABLE_FRICTION, TABLE_FRICTION))

    def hold(self, grasps_M, hang_s: float) -> TableHoldResults:
        """Closes each grasp (B, 25) in M on the object standing on the table, then lets it hang ``hang_s``."""
        if not np.isfinite(hang_s) or hang_s <= 0:
            raise ValueError(f"hang_s must be a positive number of seconds, got {hang_s}")
        g = check_grasps(grasps_M).double().numpy()
        p = self.protocol
        B = len(g)
        out = TableHoldResults(np.zeros(B, bool), np.full(B, np.nan), np.full(B, np.nan), np.full(B, np.nan),
                               np.zeros(B, bool))
        for b, X_MH in enumerate(grasp_poses(g)):
            q_start, q_goal = p.closing_targets(g[b, Q_SLICE])
            X_WM0 = RigidTransform(X_MH).inverse()  # W = H
            self._reset(q_start, q_goal, X_WM0)
            self._table.SetPose(self._plant_ctx, RigidTransform(X_WM0.rotation(), X_WM0 @ [0.0, 0.0, self._z_base]))
            self._table.Lock(self._plant_ctx)
            self._push(-GRAVITY_M_S2 * self.mass_kg * X_WM0.rotation().matrix()[:, 2])
            try:
                self.simulator.Initialize()
                self.simulator.AdvanceTo(p.close_duration_s + self._settle_s)
                X_ref = self._object_pose()
                out.closing_moved_m[b] = np.linalg.norm(X_ref.translation() - X_WM0.translation())
                self._table.SetPose(self._plant_ctx, RigidTransform([0.0, 0.0, -5.0]))  # the table goes away
                self.simulator.AdvanceTo(self._ctx.get_time() + hang_s)
            except RuntimeError as e:  # Drake refuses non-finite poses: the state blew up
                if "non-finite" not in str(e):
                    raise
                out.diverged[b] = True
                self.plant.SetDefaultState(self._plant_ctx, self._plant_ctx.get_mutable_state())  # finite again
                continue
            X = self._object_pose()
            out.moved_m[b] = np.linalg.norm(X.translation() - X_ref.translation())
            out.turned_rad[b] = (X_ref.rotation().inverse() @ X.rotation()).ToAngleAxis().angle()
            turned_ok = p.max_rotation_rad is None or out.turned_rad[b] < p.max_rotation_rad
            out.held[b] = out.moved_m[b] < p.max_displacement_m and turned_ok
        return out

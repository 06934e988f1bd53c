"""Probe: do an object's oracle grasps (its `strict`-held ones) still hold when the hand closes on the object
standing on a table, as in the station?

The `strict` grasp trial closes the hand on a floating object with gravity off. The station closes it on an
object that stands on the table under gravity. This probe runs the oracle's held grasps of each object
(station/oracle.held_grasps_M, best first) through the same hand-only trial, with two changes while the hand
closes and settles: gravity (as a force on the object, along -z of M at the start) and a table (a locked
box whose top is the plane of the object's base). Then the table is taken away and the object hangs in
the hand for ``--hang-s``; it held if it moved under the protocol's 2 cm and turned under 0.5 rad. With
``--station-contact`` the plant takes the station's time step (1 ms) and SAP near-rigid threshold (0).
It is a measurement of the data, not a judge: nothing in the project reads its result.

  python tools/table_closing_probe.py --objects metal_mug,toy_plane --grasps 12
"""

from __future__ import annotations

import argparse

import numpy as np


def table_trial_class():
    """A GraspTrialSimulator subclass with a lockable table body (built lazily: it imports pydrake)."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import QuaternionFloatingJoint, SpatialInertia, UnitInertia

    import dexgrasp_system.sim.trial as trial
    from dexgrasp_system.grasp.frames import grasp_poses
    from dexgrasp_system.grasp.representation import Q_SLICE

    class TableClosingTrial(trial.GraspTrialSimulator):
        def __init__(self, obj, protocol, table_friction: float = 0.5):
            add_hand = trial.robot_models.add_hand
            self._z_base = float(obj.mesh.bounds[0][2])

            def hand_and_table(plant, X_WH):  # the table is added with the hand, before the plant is finalized
                hand = add_hand(plant, X_WH)
                body = plant.AddRigidBody("table", plant.AddModelInstance("table"),
                                          SpatialInertia(100.0, np.zeros(3), UnitInertia.SolidBox(1.0, 1.0, 0.1)))
                self._table = plant.AddJoint(QuaternionFloatingJoint("table_root", plant.world_frame(),
                                                                     body.body_frame()))
                plant.RegisterCollisionGeometry(body, RigidTransform([0, 0, -0.05]), Box(1.0, 1.0, 0.1), "table",
                                                CoulombFriction(table_friction, table_friction))
                return hand

            trial.robot_models.add_hand = hand_and_table
            try:
                super().__init__(obj, protocol)
            finally:
                trial.robot_models.add_hand = add_hand

        def hold(self, g, hang_s: float) -> tuple[bool, float, float]:
            """(held, moved m, turned rad) for one grasp (25,) in M."""
            p = self.protocol
            q_start, q_goal = p.closing_targets(g[Q_SLICE])
            X_WM0 = RigidTransform(grasp_poses(g[None])[0]).inverse()  # W = H
            self._reset(q_start, q_goal, X_WM0)
            self._table.SetPose(self._plant_ctx, RigidTransform(X_WM0.rotation(), X_WM0 @ [0.0, 0.0, self._z_base]))
            self._table.Lock(self._plant_ctx)
            weight = -9.81 * self.mass_kg * X_WM0.rotation().matrix()[:, 2]
            self._push(weight)
            self.simulator.Initialize()
            self.simulator.AdvanceTo(p.close_duration_s + 0.5)  # close, then settle on the table
            X_ref = self._object_pose()
            self._table.SetPose(self._plant_ctx, RigidTransform([0.0, 0.0, -5.0]))  # the table goes away
            self.simulator.AdvanceTo(self._ctx.get_time() + hang_s)
            X = self._object_pose()
            moved = float(np.linalg.norm(X.translation() - X_ref.translation()))
            turned = float((X_ref.rotation().inverse() @ X.rotation()).ToAngleAxis().angle())
            return moved < p.max_displacement_m and turned < p.max_rotation_rad, moved, turned

    return TableClosingTrial


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="metal_mug,toy_plane")
    ap.add_argument("--grasps", type=int, default=12, help="the first N of each object's oracle grasps")
    ap.add_argument("--hang-s", type=float, default=1.0)
    ap.add_argument("--station-contact", action="store_true", help="the station's 1 ms step and near-rigid 0")
    a = ap.parse_args()

    import dexgrasp_system.sim.trial as trial
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.station.oracle import held_grasps_M

    if a.station_contact:
        config = trial.MultibodyPlantConfig

        def station_config(**kwargs):
            c = config(**{**kwargs, "time_step": 0.001})
            c.sap_near_rigid_threshold = 0.0
            return c

        trial.MultibodyPlantConfig = station_config
    cls = table_trial_class()
    print("| object | grasps | held, `strict` | held, closed on a table |")
    print("|---|---|---|---|")
    for name in a.objects.split(","):
        obj = build_object(find_object(name))
        g = held_grasps_M(name)[: a.grasps]
        plain = trial.GraspTrialSimulator(obj, "strict").run(g)
        table = cls(obj, "strict")
        held = [table.hold(x, a.hang_s)[0] for x in g]
        print(f"| {name} | {len(g)} | {int(plain.success.sum())} | {sum(held)} |", flush=True)


if __name__ == "__main__":
    main()

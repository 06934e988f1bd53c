"""Where a library object comes to rest on the table (simulation only).

``add_library_object`` stands an object on its mesh's lowest point, upright, which is not always a pose
it can rest in: ``toy_plane`` rocks onto its wheels and turns 5 degrees in the first 3 s on its own, after
the camera has seen it and the grasp was planned, so the hand meets an object that is no longer where
the plan put it. ``settled_pose`` lets the object fall onto a table alone (the station's time step,
contact model and the object's contact material; no robot) until it is at rest, and the station starts it
there, as a real object on a real table starts at rest.
"""

from __future__ import annotations

import sys

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system.drake_release import add_plant_and_scene_graph
from dexgrasp_system.station.object_body import add_object_body

SETTLE_S = 4.0  # the object falls and rocks for this long (toy_plane tips onto its wheels after 1.5-3 s);
CHECK_S = 1.0  # then, if it still moves more than this in the next CHECK_S, it is not resting (rolling away):
REST_MOVE_M = 0.005
REST_TURN_RAD = np.radians(3.0)  # (a resting box on point contacts creeps about 0.4 deg/s in place)


def settled_pose(model, X_WM: RigidTransform, config: MultibodyPlantConfig, props=None) -> RigidTransform:
    """The object's pose at rest on the plane z = 0 of W, starting from X_WM at rest.

    ``model``: an ObjectModel (mass, inertia, convex pieces in M); ``config``: the station's plant config;
    ``props``: ProximityProperties for the object (the station's contact material), else friction 1.
    Raises RuntimeError if it is still moving after SETTLE_S."""
    builder = DiagramBuilder()
    plant, _ = add_plant_and_scene_graph(builder, config)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -0.05]), Box(2.0, 2.0, 0.1),
                                    "table", CoulombFriction(1.0, 1.0))
    body = add_object_body(plant, "object", model, props)
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetFreeBodyPose(ctx, body, X_WM)
    sim.AdvanceTo(SETTLE_S)
    X_rest = plant.EvalBodyPoseInWorld(ctx, body)
    sim.AdvanceTo(SETTLE_S + CHECK_S)
    X = plant.EvalBodyPoseInWorld(ctx, body)
    moved = np.linalg.norm(X.translation() - X_rest.translation())
    turned = (X_rest.rotation().inverse() @ X.rotation()).ToAngleAxis().angle()
    if moved < REST_MOVE_M and turned < REST_TURN_RAD:
        return X_rest
    raise RuntimeError(f"the object does not come to rest on the table: after {SETTLE_S} s it still moved "
                       f"{100 * moved:.2f} cm and turned {np.degrees(turned):.2f} deg in {CHECK_S} s")


def resting_up_M(object_name: str) -> np.ndarray:
    """The table's upward normal (3,) in the frame M of a library object as the simulated station starts it
    (station.yaml, yaw 0, settled here): what ``data.oracle_grasps --table-up-M`` takes."""
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station
    from dexgrasp_system.station.trial_runner import TrialSpec, apply_object

    scenario = load_scenario()
    apply_object(scenario, TrialSpec(object=object_name, yaw_deg=0.0))
    station = make_sim_station(scenario)
    body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
    X_WM = station.plant.GetDefaultFloatingBaseBodyPose(body)
    return X_WM.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.station.settle",
                                 description="Where a library object rests on the station's table: the table's "
                                             "upward normal in the object's frame M.")
    ap.add_argument("object", help="a library object, e.g. toy_plane")
    args = ap.parse_args(argv)
    try:
        up = resting_up_M(args.object)
    except (ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    up = np.round(up, 4) + 0.0  # (no "-0.0000")
    tilt = np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0)))
    print(f"{args.object}: rests {tilt:.2f} deg from upright; the table's up in M is {up[0]:.4f},{up[1]:.4f},"
          f"{up[2]:.4f}\n  python -m dexgrasp_system.data.oracle_grasps --objects {args.object} --table-up-M "
          f"{up[0]:.4f},{up[1]:.4f},{up[2]:.4f} --append --seed N --num 1024")
    return 0


if __name__ == "__main__":
    sys.exit(main())

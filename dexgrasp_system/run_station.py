"""``python -m dexgrasp_system.run_station``: one pick-and-rotate trial on the station.

It builds the simulated station (Panda + mount + Allegro on a table, one object, one Azure Kinect),
then observes (segment the object's cloud), plans grasps, checks them with collision-aware IK, and
runs approach, close, lift and a +-90 degree rotation of panda_joint7 before judging whether the
object is still in the hand. ``--hold`` instead holds the home pose for ``--duration`` seconds and
reports joint errors and what the camera sees (the controller smoke test).

Methods: ``heuristic`` (a learning-free stand-in: enclosing grasps on the hull of the observed
cloud) works today; the DexDiffuser methods (``dexs-bps-esr2``, ...) load the shipped weights from
``dexgrasp_system/weights`` and say so clearly when ``make train`` has not produced them yet.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from dexgrasp_system import paths

KNOWN_OBJECTS = ("box",)


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.run_station", description=__doc__.split("\n\n")[0])
    ap.add_argument("--station", default=str(paths.DEFAULT_STATION), help="scenario YAML (default: stations/sim.yaml)")
    ap.add_argument("--object", default=None,
                    help="an object of the library (`python -m dexgrasp_system.objects list`), e.g. cracker_box")
    ap.add_argument("--object-mesh", default=None, help="a user mesh file (OBJ/STL/PLY); lands with the objects issue")
    ap.add_argument("--yaw", type=float, default=None, help="object yaw about W's z, degrees")
    ap.add_argument("--method", default="heuristic",
                    help="grasp planning method: heuristic (default until weights ship) or a DexDiffuser method")
    ap.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    ap.add_argument("--weights", default=None, help="folder of trained checkpoints (default dexgrasp_system/weights)")
    ap.add_argument("--hold", action="store_true", help="hold the home pose instead of running the trial")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of --hold (default 2)")
    ap.add_argument("--meshcat", action="store_true", help="serve the scene live on localhost")
    ap.add_argument("--record", default=None, metavar="FILE.html", help="write a standalone HTML replay")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the text summary")
    args = ap.parse_args(argv)
    if args.object_mesh is not None:
        ap.error("--object-mesh needs the object library (mesh import), which is not built yet")
    if args.object is not None and args.object not in KNOWN_OBJECTS:
        from dexgrasp_system.objects import find_object

        try:
            find_object(args.object)
        except ValueError as e:
            ap.error(f"unknown --object '{args.object}': {e}")
    if not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    if args.record is not None and not args.record.endswith(".html"):
        ap.error(f"--record takes a .html file name, got '{args.record}'")
    return args


def apply_object_args(scenario, args) -> None:
    """--object and --yaw onto the scenario's object (the default box is named 'box')."""
    if args.object is not None and args.object != "box":
        scenario.object.library = args.object
        scenario.object.name = args.object
    if args.yaw is not None:
        scenario.object.yaw_deg = float(args.yaw)


def show_cloud(meshcat, path: str, cloud, max_points: int = 20000, seed: int = 0) -> None:
    """Adds a subsample of a Drake PointCloud (finite points only) to meshcat."""
    from pydrake.perception import PointCloud

    xyz = cloud.xyzs()
    xyz = xyz[:, np.isfinite(xyz).all(axis=0)]
    if xyz.shape[1] > max_points:
        xyz = xyz[:, np.random.default_rng(seed).choice(xyz.shape[1], max_points, replace=False)]
    pc = PointCloud(xyz.shape[1])
    pc.mutable_xyzs()[:] = xyz
    from pydrake.geometry import Rgba

    meshcat.SetObject(path, pc, point_size=0.004, rgba=Rgba(0.1, 0.6, 1.0, 1.0))


def run_hold(args: argparse.Namespace) -> dict:
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.systems.analysis import Simulator

    from dexgrasp_system import robot_models
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario(args.station)
    apply_object_args(scenario, args)
    if args.seed is not None:
        scenario.random_seed = int(args.seed)
    meshcat = None
    if args.meshcat or args.record:
        meshcat = Meshcat(MeshcatParams(host="localhost"))  # never bind beyond loopback
    t0 = time.perf_counter()
    station = make_sim_station(scenario, meshcat=meshcat)
    diagram, plant = station.diagram, station.plant
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q_panda, q_hand = np.array(scenario.q_home_panda), np.array(scenario.q_home_allegro)
    diagram.GetInputPort("panda.position_commanded").FixValue(context, q_panda)
    diagram.GetInputPort("allegro.position_commanded").FixValue(context, q_hand)
    plant_ctx = plant.GetMyContextFromRoot(context)
    hand_root = plant.GetFrameByName("hand_root", station.instances.allegro)
    p_WH0 = plant.CalcRelativeTransform(plant_ctx, plant.world_frame(), hand_root).translation()
    if meshcat is not None:
        meshcat.SetCameraPose(camera_in_world=[1.5, -1.1, 0.9], target_in_world=[0.35, 0.0, 0.3])
        if args.meshcat:
            print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
            simulator.set_target_realtime_rate(1.0)
        if args.record:
            station.visualizer.StartRecording()
    simulator.AdvanceTo(args.duration)
    x_panda = diagram.GetOutputPort("panda.state_estimated").Eval(context)
    x_hand = diagram.GetOutputPort("allegro.state_estimated").Eval(context)
    p_WH = plant.CalcRelativeTransform(plant_ctx, plant.world_frame(), hand_root).translation()
    cloud = diagram.GetOutputPort(f"{scenario.camera.name}.point_cloud").Eval(context)
    xyz = cloud.xyzs()
    finite = np.isfinite(xyz).all(axis=0)
    X_WM = plant.EvalBodyPoseInWorld(plant_ctx, plant.GetBodyByName(scenario.object.name, station.object_instance))
    p_MP = X_WM.inverse().multiply(xyz[:, finite])
    if scenario.object.library:  # within 3 mm of the object's bounding box in M
        from dexgrasp_system.objects import build_object, find_object

        lo, hi = build_object(find_object(scenario.object.library)).mesh.bounds
    else:
        hi = np.asarray(scenario.object.size) / 2
        lo = -hi
    on_object = np.all((p_MP >= lo[:, None] - 0.003) & (p_MP <= hi[:, None] + 0.003), axis=0)
    replay = None
    if args.record:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
        show_cloud(meshcat, f"{scenario.camera.name}/point_cloud_W", cloud)
        replay = Path(args.record)
        replay.parent.mkdir(parents=True, exist_ok=True)
        replay.write_text(meshcat.StaticHtml())
    summary = {
        "success": None,
        "failure_reason": "--hold: the home pose was held, no trial was run",
        "method": args.method,
        "object": scenario.object.name,
        "yaw_deg": scenario.object.yaw_deg,
        "planner_ms": None,
        "ik_ms": None,
        "ik_attempts": 0,
        "trial_wall_s": time.perf_counter() - t0,
        "replay_path": str(replay) if replay else None,
        "sim_time_s": args.duration,
        "panda_max_joint_error_rad": float(np.max(np.abs(x_panda[:7] - q_panda))),
        "allegro_max_joint_error_rad": float(np.max(np.abs(x_hand[:16] - q_hand))),
        "hand_root_drift_mm": float(1000 * np.linalg.norm(p_WH - p_WH0)),
        "camera_points": int(finite.sum()),
        "camera_points_on_object": int(on_object.sum()),
        "num_actuators": plant.num_actuators(),
        "panda_joint_names": list(robot_models.PANDA_JOINT_NAMES),
    }
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat is serving the scene; press Enter to exit. ")
    return summary


def make_planner(method: str, X_WO, seed: int, weights: str | None = None):
    """The planner callable for run_trial: (p_OP) -> (grasps_O best first, planner_ms)."""
    from dexgrasp_system.station.pick_and_rotate import cloud_heuristic_planner

    if method == "heuristic":
        return cloud_heuristic_planner(X_WO, seed=seed)
    from dexgrasp_system.planning import METHODS, GraspPlanner

    if method not in METHODS:
        raise SystemExit(f"unknown --method '{method}'; choose heuristic or one of {', '.join(METHODS)}")
    try:
        planner = GraspPlanner.from_pretrained(weights) if weights else GraspPlanner.from_pretrained()
    except FileNotFoundError as e:
        raise SystemExit(f"{e}\nUntil then, run with --method heuristic.") from e

    def plan(p_OP):
        result = planner.plan(p_OP, num_grasps=200, method=method, seed=seed)
        return result.grasps_O, result.timings_ms["total"]

    return plan


def run_trial_cli(args: argparse.Namespace) -> dict:
    from pydrake.geometry import Meshcat, MeshcatParams

    from dexgrasp_system.station.pick_and_rotate import run_trial
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario(args.station)
    apply_object_args(scenario, args)
    seed = scenario.random_seed if args.seed is None else int(args.seed)
    meshcat = Meshcat(MeshcatParams(host="localhost")) if (args.meshcat or args.record) else None
    station = make_sim_station(scenario, meshcat=meshcat)
    if meshcat is not None:
        meshcat.SetCameraPose(camera_in_world=[1.5, -1.1, 0.9], target_in_world=[0.35, 0.0, 0.3])
        if args.meshcat:
            print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    # None: the heuristic, made inside the trial once the observation frame is known.
    plan = None if args.method == "heuristic" else make_planner(args.method, None, seed, getattr(args, "weights", None))
    summary = run_trial(station, scenario, plan=plan, meshcat=meshcat, seed=seed)
    replay = None
    if args.record:
        replay = Path(args.record)
        replay.parent.mkdir(parents=True, exist_ok=True)
        replay.write_text(meshcat.StaticHtml())
    summary.update({"method": args.method, "object": scenario.object.name, "yaw_deg": scenario.object.yaw_deg,
                    "seed": seed, "replay_path": str(replay) if replay else None})
    return summary


def format_trial(s: dict) -> str:
    verdict = "SUCCESS" if s["success"] else f"FAILURE ({s['failure_reason']})"
    ms = lambda v: "-" if v is None else f"{v:.0f} ms"  # noqa: E731
    return "\n".join([
        f"pick-and-rotate: {verdict}",
        f"  object '{s['object']}' at yaw {s['yaw_deg']:.0f} deg, method {s['method']}, seed {s['seed']}",
        f"  planner {ms(s['planner_ms'])}, IK {ms(s['ik_ms'])} ({s['ik_attempts']} solves), "
        f"{s['num_candidates']} candidates, chosen #{s['chosen_index']}",
        f"  simulated {s.get('sim_time_s', 0):.1f} s in {s['trial_wall_s']:.1f} s wall",
        f"  replay: {s['replay_path']}" if s["replay_path"] else "  replay: (none; pass --record FILE.html)",
    ])


def format_summary(s: dict) -> str:
    return "\n".join([
        f"station: simulated, object '{s['object']}' at yaw {s['yaw_deg']:.0f} deg, {s['num_actuators']} actuators",
        f"held the home pose for {s['sim_time_s']:.1f} s (wall {s['trial_wall_s']:.1f} s)",
        f"  Panda   max |q - q_home| = {s['panda_max_joint_error_rad']:.2e} rad",
        f"  Allegro max |q - q_home| = {s['allegro_max_joint_error_rad']:.2e} rad",
        f"  hand_root drift          = {s['hand_root_drift_mm']:.3f} mm",
        f"camera0 sees {s['camera_points']} points, {s['camera_points_on_object']} of them on the object",
        f"replay: {s['replay_path']}" if s["replay_path"] else "replay: (none; pass --record FILE.html)",
        f"note: {s['failure_reason']}",
    ])


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.hold:
        summary = run_hold(args)
        print(json.dumps(summary) if args.json else format_summary(summary))
    else:
        summary = run_trial_cli(args)
        print(json.dumps(summary, default=float) if args.json else format_trial(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())

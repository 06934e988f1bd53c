"""``python -m dexgrasp_system.run_station``: one pick-and-rotate trial on the station.

With no arguments: the simulated station (stations/sim.yaml: Panda + mount + Allegro on a table, one
Azure Kinect) with the library object ``mustard_bottle`` at yaw 0, planned by ``dexs-bps-esr2`` with
the shipped weights (dexgrasp_system/weights). It observes (segments the object's cloud), plans grasps,
checks them with collision-aware IK, and runs approach, close, lift and a +-90 degree rotation of
panda_joint7 before judging whether the object is still in the hand. ``--hold`` instead holds the
home pose for ``--duration`` seconds and reports joint errors and what the camera sees (the
controller smoke test).

Every run prints a summary and writes ``result.json`` and a standalone Meshcat replay ``replay.html``
(robot, object, segmented cloud, the top grasps as ghost hands, the chosen grasp in green, and the
motion) to ``runs/<UTC timestamp>/`` (``--out DIR`` to choose; ``--record FILE.html`` puts the replay
there instead). A simulated trial also writes ``filmstrip.png`` beside the replay: the scene at the
end of each phase, labelled (station/filmstrip.py). Exit status: 0 when the trial ran, whether or not
the grasp held; 1 with a one-line ``error:`` on stderr when it could not run (missing weights, a bad
mesh, a crash); 2 for bad arguments.

Methods: the DexDiffuser methods (``dexs-bps-esr2``, ...; see planning.planner.METHODS) need the
weights `make train` writes; ``heuristic`` (a learning-free stand-in: enclosing grasps on the hull of
the observed cloud) needs none.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from dexgrasp_system import paths
from dexgrasp_system.station import trial_runner
from dexgrasp_system.station.trial_runner import (  # the trial's library entry point
    DEFAULT_METHOD,
    DEFAULT_OBJECT,
    SCENARIO_OBJECT,
    STATION_PLANNERS,
    TrialSpec,
    apply_object,
    make_meshcat,
    write_replay,
)
from dexgrasp_system.station.trial_runner import TrialSetupError as CliError  # printed as one line, exit 1

__all__ = ["DEFAULT_METHOD", "DEFAULT_OBJECT", "CliError", "main", "parse_args", "spec_from_args"]
KNOWN_OBJECTS = (SCENARIO_OBJECT,)
RUNS_DIR = paths.REPO_DIR / "runs"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.run_station", description=__doc__.split("\n\n")[0])
    ap.add_argument("--station", default=str(paths.DEFAULT_STATION),
                    help="scenario YAML (default: stations/sim.yaml; stations/sim_noisy.yaml: a noisy, "
                         "miscalibrated camera; stations/hardware.yaml: the robot over LCM, see --with-emulator)")
    ap.add_argument("--object", default=None,
                    help=f"an object of the library (`python -m dexgrasp_system.objects list`; default "
                         f"{DEFAULT_OBJECT}), or '{SCENARIO_OBJECT}' for the station YAML's own object")
    ap.add_argument("--object-mesh", default=None, metavar="FILE",
                    help="grasp your own mesh (OBJ/STL/PLY, one watertight body, 1 to 50 cm) instead")
    ap.add_argument("--mesh-scale", type=float, default=1.0,
                    help="factor from the mesh file's units to metres (0.001 for millimetres; default 1)")
    ap.add_argument("--yaw", type=float, default=None, help="object yaw about W's z, degrees (default 0)")
    ap.add_argument("--method", default=DEFAULT_METHOD,
                    help=f"grasp planning method (default {DEFAULT_METHOD}): a DexDiffuser method, which needs "
                         "the shipped weights; heuristic (no weights); or oracle (simulation only: the dataset's "
                         "own strict-held grasps of the object, the execution ceiling; oracle-sustained: those "
                         "that also hold under a sustained load); unidexgrasp[-tta] needs "
                         "--complete-cloud")
    ap.add_argument("--complete-cloud", action="store_true",
                    help="simulation only, for unidexgrasp[-tta]: plan on the object's whole mesh (the true pose) "
                         "instead of the camera's partial view, as UniDexGrasp's paper does")
    ap.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    ap.add_argument("--weights", default=None, help="folder of trained checkpoints (default dexgrasp_system/weights)")
    ap.add_argument("--hold", action="store_true", help="hold the home pose instead of running the trial")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of --hold (default 2)")
    ap.add_argument("--with-emulator", action="store_true",
                    help="with a hardware station YAML: run the hardware path against an in-process "
                         "simulated robot over memq:// LCM")
    ap.add_argument("--faults", default=None, metavar="SPEC",
                    help="with --with-emulator: faults on the robot link, e.g. status.drop=0.2,camera.stop=3 "
                         "(station/link_faults.py lists the kinds)")
    ap.add_argument("--meshcat", action="store_true", help="serve the scene live on localhost")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="folder for result.json and replay.html (default runs/<UTC timestamp>/)")
    ap.add_argument("--record", default=None, metavar="FILE.html", help="write the HTML replay here instead")
    ap.add_argument("--diagram", default=None, metavar="FILE.dot|.png",
                    help="write the trial's Drake diagram (its systems and ports; .png needs Graphviz's dot) "
                         "and exit without running")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the text summary")
    ap.add_argument("--traceback", action="store_true", help="on an error, show the full traceback")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads for the planner (default 1: two intra-op threads that share a core "
                         "with another job run many times slower)")
    args = ap.parse_args(argv)
    if args.object is not None and args.object_mesh is not None:
        ap.error("pass either --object or --object-mesh, not both")
    if args.object is not None and args.object not in KNOWN_OBJECTS:
        from dexgrasp_system.objects import find_object

        try:
            find_object(args.object)
        except ValueError as e:
            ap.error(f"unknown --object '{args.object}': {e}")
    if not (np.isfinite(args.mesh_scale) and args.mesh_scale > 0):
        ap.error(f"--mesh-scale must be > 0, got {args.mesh_scale}")
    if args.threads < 1:
        ap.error(f"--threads must be >= 1, got {args.threads}")
    if args.object_mesh is not None:
        from dexgrasp_system.objects.mesh_import import load_mesh_file

        try:
            load_mesh_file(args.object_mesh, scale=args.mesh_scale)  # cheap checks first; CoACD comes later
        except (FileNotFoundError, ValueError) as e:
            ap.error(f"--object-mesh: {e}")
    if not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    if args.diagram is not None and Path(args.diagram).suffix not in (".dot", ".png", ".svg"):
        ap.error(f"--diagram takes a .dot, .png or .svg file name, got '{args.diagram}'")
    if args.record is not None and not args.record.endswith(".html"):
        ap.error(f"--record takes a .html file name, got '{args.record}'")
    if not Path(args.station).is_file():
        ap.error(f"--station: no such scenario file '{args.station}'")
    from dexgrasp_system.station.scenario import ScenarioError, load_scenario

    try:
        load_scenario(args.station)  # every value checked before any work
    except ScenarioError as e:
        ap.error(f"--station: {e}")
    if args.yaw is not None and not np.isfinite(args.yaw):
        ap.error(f"--yaw must be a finite angle in degrees, got {args.yaw}")
    if args.seed is not None and not 0 <= args.seed < 2**32:
        ap.error(f"--seed must be an integer in [0, 2**32), got {args.seed}")
    if args.out is not None and (problem := _unwritable_folder(Path(args.out))):
        ap.error(f"--out '{args.out}' is not a writable folder: {problem}")
    if args.with_emulator and args.hold:
        ap.error("--with-emulator runs a trial; it does not combine with --hold")
    if args.faults is not None:
        from dexgrasp_system.station.link_faults import FaultSpec, FaultSpecError

        if not args.with_emulator:
            ap.error("--faults acts on the link to the emulator: add --with-emulator (and a hardware station YAML)")
        try:
            args.faults = FaultSpec.parse(args.faults)
        except FaultSpecError as e:
            ap.error(f"--faults: {e}")
    if args.method not in STATION_PLANNERS and not args.hold:
        from dexgrasp_system.station.trial_runner import unknown_method

        if error := unknown_method(args.method, "--method"):
            ap.error(error)
    return args


def _unwritable_folder(path: Path) -> str | None:
    """Why a run folder could not be made at path (checked without making it), or None."""
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            return "no existing parent folder"
        probe = probe.parent
    if not probe.is_dir():
        return f"'{probe}' is not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"'{probe}' is not writable"
    return None


def spec_from_args(args: argparse.Namespace) -> TrialSpec:
    """The TrialSpec of parsed (and checked) arguments."""
    return TrialSpec(station=str(args.station), object=args.object, object_mesh=args.object_mesh,
                     mesh_scale=float(args.mesh_scale), yaw_deg=args.yaw, method=args.method, seed=args.seed,
                     weights=args.weights, with_emulator=bool(args.with_emulator), faults=args.faults,
                     record=args.record, meshcat=bool(args.meshcat), complete_cloud=bool(args.complete_cloud))


def show_cloud(meshcat, path: str, cloud, max_points: int = 20000, seed: int = 0) -> None:
    """Adds a subsample of a Drake PointCloud (finite points only) to meshcat."""
    from dexgrasp_system import viz

    xyz = cloud.xyzs()
    xyz = xyz[:, np.isfinite(xyz).all(axis=0)]
    if xyz.shape[1] > max_points:
        xyz = xyz[:, np.random.default_rng(seed).choice(xyz.shape[1], max_points, replace=False)]
    viz.draw_cloud(meshcat, path, xyz.T, point_size=0.004)


def run_hold(args: argparse.Namespace) -> dict:
    from pydrake.systems.analysis import Simulator

    from dexgrasp_system import robot_models
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario(args.station)
    apply_object(scenario, spec_from_args(args))
    if args.seed is not None:
        scenario.random_seed = int(args.seed)
    meshcat = make_meshcat(spec_from_args(args), scenario)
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
        if args.meshcat:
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
    if station.object_model is not None:  # within 3 mm of the object's bounding box in M
        lo, hi = station.object_model.mesh.bounds
    else:
        hi = np.asarray(scenario.object.size) / 2
        lo = -hi
    on_object = np.all((p_MP >= lo[:, None] - 0.003) & (p_MP <= hi[:, None] + 0.003), axis=0)
    if args.record:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
        show_cloud(meshcat, f"{scenario.camera.name}/point_cloud_W", cloud)
    replay = write_replay(meshcat, args.record)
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
        "replay_path": replay,
        "station": str(args.station),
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


def run_trial_cli(args: argparse.Namespace, meshcat=None) -> dict:
    """One trial from parsed arguments: ``trial_runner.run_trial(spec_from_args(args))``."""
    return trial_runner.run_trial(spec_from_args(args), meshcat=meshcat)


def format_trial(s: dict) -> str:
    verdict = "SUCCESS: the object stayed in the hand" if s["success"] else f"FAILURE ({s['failure_reason']})"
    ms = lambda v: "-" if v is None else f"{v:.0f} ms"  # noqa: E731
    kind = "density relative to the best" if str(s.get("method", "")).startswith("unidexgrasp") else "evaluator score"
    score = "" if s.get("chosen_score") is None else f", {kind} {s['chosen_score']:.2f}"
    lines = [
        f"pick-and-rotate: {verdict}",
        f"  object '{s['object']}' at yaw {s['yaw_deg']:.0f} deg, method {s['method']}, seed {s['seed']}"
        + (" (hardware path, emulated robot)" if s.get("hardware_path") else ""),
        f"  planner {ms(s['planner_ms'])}, IK {ms(s['ik_ms'])} ({s['ik_attempts']} solves), "
        f"{s['num_candidates']} candidates, chosen #{s['chosen_index']}{score}",
        f"  simulated {s.get('sim_time_s') or 0:.1f} s in {s['trial_wall_s']:.1f} s wall",
        f"  replay: {s['replay_path']}" if s["replay_path"] else "  replay: (none)",
    ]
    if s.get("filmstrip_path"):
        lines.append(f"  filmstrip: {s['filmstrip_path']} ({len(s['filmstrip_frames'])} frames)")
    if s.get("result_path"):
        lines.append(f"  result: {s['result_path']}")
    return "\n".join(lines)


def format_summary(s: dict) -> str:
    lines = [
        f"station: simulated, object '{s['object']}' at yaw {s['yaw_deg']:.0f} deg, {s['num_actuators']} actuators",
        f"held the home pose for {s['sim_time_s']:.1f} s (wall {s['trial_wall_s']:.1f} s)",
        f"  Panda   max |q - q_home| = {s['panda_max_joint_error_rad']:.2e} rad",
        f"  Allegro max |q - q_home| = {s['allegro_max_joint_error_rad']:.2e} rad",
        f"  hand_root drift          = {s['hand_root_drift_mm']:.3f} mm",
        f"camera0 sees {s['camera_points']} points, {s['camera_points_on_object']} of them on the object",
        f"replay: {s['replay_path']}" if s["replay_path"] else "replay: (none)",
    ]
    if s.get("result_path"):
        lines.append(f"result: {s['result_path']}")
    lines.append(f"note: {s['failure_reason']}")
    return "\n".join(lines)


def default_out_dir() -> Path:
    """runs/<UTC timestamp>/, made unique with a suffix if two runs start in the same second."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    out = RUNS_DIR / stamp
    k = 1
    while out.exists():
        out = RUNS_DIR / f"{stamp}-{k}"
        k += 1
    return out


def _to_json(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    return float(v)


def write_trial_diagram(args: argparse.Namespace) -> str:
    """--diagram: the simulated trial's diagram (station, supervisor, planner, probe, filmstrip), not run."""
    from dexgrasp_system.station.pick_and_rotate import build_trial_diagram, write_diagram
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario(args.station)
    if scenario.hardware is not None:
        raise CliError("--diagram draws the simulated trial; use a simulated station YAML (e.g. stations/sim.yaml)")
    apply_object(scenario, spec_from_args(args))
    station = make_sim_station(scenario)
    td = build_trial_diagram(station, scenario, plan=lambda p_OP: (np.zeros((0, 25)), 0.0), filmstrip=True)
    try:
        return write_diagram(td, args.diagram)
    except RuntimeError as e:
        raise CliError(str(e)) from e


def _main(args: argparse.Namespace) -> dict:
    if args.diagram:
        return {"diagram_path": write_trial_diagram(args)}
    out = Path(args.out) if args.out else default_out_dir()
    if args.record is None:
        args.record = str(out / "replay.html")
    summary = run_hold(args) if args.hold else run_trial_cli(args)
    out.mkdir(parents=True, exist_ok=True)  # only now: a run that fails to start leaves no folder
    summary["result_path"] = str(out / "result.json")
    Path(summary["result_path"]).write_text(json.dumps(summary, indent=2, default=_to_json) + "\n")
    return summary


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    try:
        summary = _main(args)
    except KeyboardInterrupt:
        print("run_station: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:  # Drake's failed assertions surface as SystemExit with a message
        if args.traceback or not isinstance(e.code, str):
            raise
        print(f"run_station: error: Drake stopped: {' '.join(e.code.split())} (check --station, --yaw and the "
              "object; --traceback for details)", file=sys.stderr)
        return 1
    except Exception as e:  # noqa: BLE001 - every failure to run becomes one line (or a traceback on request)
        if args.traceback:
            raise
        msg = " ".join(str(e).split()) or type(e).__name__
        kind = "" if isinstance(e, CliError) else f"{type(e).__name__}: "
        print(f"run_station: error: {kind}{msg}" + ("" if isinstance(e, CliError) else " (--traceback for details)"),
              file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, default=_to_json))
    elif "diagram_path" in summary:
        print(f"diagram: {summary['diagram_path']}")
    else:
        print(format_trial(summary) if not args.hold else format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())

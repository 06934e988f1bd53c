"""One pick-and-rotate trial from a ``TrialSpec``: the library entry point of ``run_station`` and the benches.

``run_trial(TrialSpec(object="sugar_box", yaw_deg=72, method="dexs-bps-esr2"))`` loads the scenario,
puts the object in it, loads the planner (the shipped weights, kept warm per process), builds the
station (simulated, or the hardware interface against the in-process emulator) and runs the trial
(station/pick_and_rotate.py). It returns the DESIGN summary dict with the spec's fields added.
Errors a user can act on (missing weights, a method the station cannot run) are ``TrialSetupError``,
raised before anything is built.
"""

from __future__ import annotations

import dataclasses as dc
import math
import re
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system import paths
from dexgrasp_system.drake_release import return_freed_memory
from dexgrasp_system.planning.methods import DEFAULT_METHOD as PLANNER_DEFAULT_METHOD
from dexgrasp_system.station.oracle import ORACLE_METHODS

DEFAULT_OBJECT = "mustard_bottle"
DEFAULT_METHOD = PLANNER_DEFAULT_METHOD  # planning/methods.py says why
SCENARIO_OBJECT = "box"  # object="box": the object exactly as the station YAML describes it
# Planners of the station itself, not of GraspPlanner: the learning-free stand-in, and the execution
# ceiling (station/oracle.py: the dataset's own held grasps; simulation only).
STATION_PLANNERS = ("heuristic", *ORACLE_METHODS)


class TrialSetupError(Exception):
    """The trial cannot run as specified; the message says what to change."""


@dc.dataclass(frozen=True)
class TrialSpec:
    """What one trial is. ``object``: a library object, ``"box"`` for the station YAML's own, or None for
    DEFAULT_OBJECT; ``object_mesh`` (a mesh file, ``mesh_scale`` to metres) instead. ``yaw_deg`` / ``seed``:
    None keeps the scenario's. ``faults`` (a link_faults.FaultSpec or its text) needs ``with_emulator``.
    ``record``: the HTML replay's path (the filmstrip goes beside it); ``meshcat``: serve the scene live."""

    station: str = str(paths.DEFAULT_STATION)
    object: str | None = None
    object_mesh: str | None = None
    mesh_scale: float = 1.0
    yaw_deg: float | None = None
    method: str = DEFAULT_METHOD
    seed: int | None = None
    weights: str | None = None
    with_emulator: bool = False
    faults: object = None
    record: str | None = None
    meshcat: bool = False
    complete_cloud: bool = False  # simulation only: plan on the object's whole mesh (unidexgrasp methods)

    def __post_init__(self):
        if self.object is not None and self.object_mesh is not None:
            raise ValueError("TrialSpec takes object or object_mesh, not both")
        if self.yaw_deg is not None and not math.isfinite(self.yaw_deg):
            raise ValueError(f"yaw_deg must be a finite angle in degrees, got {self.yaw_deg}")
        if self.seed is not None and not 0 <= int(self.seed) < 2**32:
            raise ValueError(f"seed must be an integer in [0, 2**32), got {self.seed}")
        if not (math.isfinite(self.mesh_scale) and self.mesh_scale > 0):
            raise ValueError(f"mesh_scale must be > 0, got {self.mesh_scale}")
        if self.faults is not None and not self.with_emulator:
            raise ValueError("faults act on the link to the emulator: set with_emulator (and a hardware station)")


def _mesh_object_name(path: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", Path(path).stem) or "mesh"
    return name if name[0].isalpha() else f"mesh_{name}"


def apply_object(scenario, spec: TrialSpec) -> None:
    """The spec's object (or mesh) and yaw onto the scenario's object; see TrialSpec."""
    obj = scenario.object
    if spec.object_mesh is not None:
        obj.mesh_file = str(Path(spec.object_mesh).resolve())
        obj.mesh_scale = float(spec.mesh_scale)
        obj.library = ""
        obj.name = _mesh_object_name(spec.object_mesh)
    else:
        name = spec.object if spec.object is not None else DEFAULT_OBJECT
        if name != SCENARIO_OBJECT:
            obj.library, obj.name, obj.mesh_file = name, name, ""
    if spec.yaw_deg is not None:
        obj.yaw_deg = float(spec.yaw_deg)


def unknown_method(method: str, what: str = "method") -> str | None:
    """The error for a name that is neither a station planner nor a GraspPlanner method (``what`` names it
    in the message: "method", "--method"); None for a known one."""
    from dexgrasp_system.planning.methods import METHODS, parse_method_variant, unknown_method_hint, variant_base

    if method in STATION_PLANNERS or method in METHODS:
        return None
    if "@" in method and variant_base(method) in METHODS:  # a method with PlannerConfig overrides
        try:
            parse_method_variant(method)
        except ValueError as e:
            return f"{what} '{method}': {e}"
        return None
    return (f"unknown {what} '{method}'{unknown_method_hint(method)}; choose {', '.join(STATION_PLANNERS)} or one "
            f"of {', '.join(METHODS)}")


def make_planner(method: str, seed: int, weights: str | None = None, info: dict | None = None):
    """The planner callable for the trial: (p_OP) -> (grasps_O best first, planner_ms), for a DexDiffuser
    or baseline method of GraspPlanner (the shipped weights by default, loaded once per process and
    kept warm; TrialSetupError saying to run `make train` when they are missing). ``method`` may carry
    PlannerConfig overrides, as in bench grasps: ``dexs-bps-esr2-ddpms@step_noise_scale=0``. ``info``, if
    given, receives the planner's scores and per-stage milliseconds of the last call."""
    from dexgrasp_system.planning import METHODS, GraspPlanner
    from dexgrasp_system.planning.methods import parse_method_variant
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR

    if error := unknown_method(method):
        raise TrialSetupError(error)
    method, overrides = parse_method_variant(method) if "@" in method else (method, {})
    if method not in METHODS:
        raise TrialSetupError(f"'{method}' is a station planner, not a GraspPlanner method")
    try:
        planner = GraspPlanner.shared(weights or DEFAULT_WEIGHTS_DIR).with_config(**overrides)
    except FileNotFoundError as e:
        raise TrialSetupError(f"{e}. Or run with --method heuristic, which needs no weights.") from e
    if method not in planner.available_methods():
        raise TrialSetupError(f"method '{method}' needs weights that are not in "
                              f"{weights or 'dexgrasp_system/weights'} (loaded methods: "
                              f"{', '.join(planner.available_methods()) or 'none'}); run `make train`")
    planner.warm_up(method)  # before the trial's clock: the first plan of a process pays imports and set-up
    table_filter = table_filter_factory() if planner.config.table_rounds > 1 else None

    def plan(p_OP, plane_O=None):
        keep = None if plane_O is None or table_filter is None else table_filter(plane_O).keep
        result = planner.plan(np.asarray(p_OP, dtype=np.float32), num_grasps=200, method=method, seed=seed,
                              support_plane_O=plane_O, candidate_filter=keep)
        if info is not None:
            info["scores"] = result.scores
            info["timings_ms"] = dict(result.timings_ms)
        return result.grasps_O, result.timings_ms["total"]

    plan.takes_support_plane = True  # the -cr and -pg methods keep the hand above the observed table
    return plan


def table_filter_factory():
    """plane_O -> the station selector's own table check (station/grasp_selector.py: the IK config's retreat and
    clearance, the closing protocol's targets) for that plane in O, for PlannerConfig.table_rounds."""
    from dexgrasp_system.planning.grasp_filter import PlaneFilter
    from dexgrasp_system.planning.ik_config import load_ik_config
    from dexgrasp_system.sim.protocol import load_protocol
    from dexgrasp_system.station.trial_motion import load_trial_config

    ik, protocol = load_ik_config(), load_protocol(load_trial_config().closing_protocol)
    return lambda plane_O: PlaneFilter(plane_O, ik.pregrasp_retreat_m, protocol.closing_targets, ik.table_clearance_m)


def make_meshcat(spec: TrialSpec, scenario):
    """A localhost Meshcat aimed at the object when the spec serves or records the scene, else None."""
    if not (spec.meshcat or spec.record):
        return None
    from dexgrasp_system import viz

    meshcat = viz.local_meshcat()  # never bound beyond loopback
    viz.aim_camera(meshcat, *scenario.viewer.pose(scenario.object.p_WO))  # on the object and the hand
    if spec.meshcat:
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    return meshcat


def write_replay(meshcat, path: str | None) -> str | None:
    if meshcat is None or not path:
        return None
    replay = Path(path)
    replay.parent.mkdir(parents=True, exist_ok=True)
    replay.write_text(meshcat.StaticHtml())
    return str(replay)


def run_trial(spec: TrialSpec, meshcat=None) -> dict:
    """Runs the trial the spec describes (module docstring). ``meshcat``: draw in this Meshcat (bench soak
    keeps one for many trials); by default one is made when the spec serves or records the scene.
    When it returns, the trial's memory is given back (drake_release.return_freed_memory), so that many
    trials in one process do not keep the high-water mark of each."""
    try:
        return _run_trial(spec, meshcat)
    finally:
        return_freed_memory()


def _run_trial(spec: TrialSpec, meshcat) -> dict:
    from dexgrasp_system.station import pick_and_rotate
    from dexgrasp_system.station.scenario import load_scenario

    scenario = load_scenario(spec.station)
    apply_object(scenario, spec)
    seed = scenario.random_seed if spec.seed is None else int(spec.seed)
    hardware = scenario.hardware is not None
    if hardware and not spec.with_emulator:
        raise TrialSetupError(f"{spec.station} describes the real robot (a `hardware:` section); this command "
                              "runs trials on it only against the emulator: add --with-emulator (or use "
                              "stations/sim.yaml)")
    if spec.with_emulator and not hardware:
        raise TrialSetupError(f"--with-emulator needs a hardware station YAML (e.g. stations/hardware.yaml); "
                              f"{spec.station} has no `hardware:` section")
    if spec.method in ORACLE_METHODS and hardware:
        raise TrialSetupError(f"--method {spec.method} is simulation only (it replays the dataset's held grasps "
                              "through the true object pose); use a learned method or heuristic on the hardware path")
    from dexgrasp_system.planning.methods import variant_base
    from dexgrasp_system.planning.planner import UNIDEX_METHODS

    base_method = variant_base(spec.method)
    if base_method in UNIDEX_METHODS and not spec.complete_cloud:
        raise TrialSetupError(f"--method {spec.method} plans on a complete object cloud, which no camera observes "
                              "(the station sees one partial view); in simulation, add --complete-cloud to give it "
                              "the true mesh's points, or use a DexDiffuser method")
    if spec.complete_cloud and (hardware or base_method not in UNIDEX_METHODS):
        raise TrialSetupError("--complete-cloud is simulation only and for the methods that plan on complete clouds "
                              f"({', '.join(UNIDEX_METHODS)}); got method {spec.method!r} on "
                              f"{'the hardware path' if hardware else 'the simulated station'}")
    info: dict = {}  # the planner is loaded before anything is built, so that missing weights fail fast
    plan = None if spec.method in STATION_PLANNERS else make_planner(spec.method, seed, spec.weights, info)
    meshcat = meshcat if meshcat is not None else make_meshcat(spec, scenario)
    if hardware:
        summary = pick_and_rotate.run_trial_with_emulator(scenario, plan=plan, meshcat=meshcat, seed=seed,
                                                          faults=spec.faults)
    else:
        from dexgrasp_system.station.sim_station import make_sim_station

        station = make_sim_station(scenario, meshcat=meshcat)
        factory = None
        if spec.method in ORACLE_METHODS or spec.complete_cloud:
            from dexgrasp_system.station.oracle import OracleError, complete_cloud_plan_factory, oracle_plan_factory

            try:
                if spec.complete_cloud:
                    factory, plan = complete_cloud_plan_factory(station, scenario, plan), None
                else:
                    factory = oracle_plan_factory(station, scenario, method=spec.method)
            except OracleError as e:
                raise TrialSetupError(str(e)) from e
        filmstrip = Path(spec.record).with_name("filmstrip.png") if spec.record else None
        summary = pick_and_rotate.run_trial(station, scenario, plan=plan, meshcat=meshcat, seed=seed,
                                            filmstrip_path=filmstrip, plan_factory=factory)
        if summary.get("chosen_grasp_W") is not None:  # the executed grasp in the object's frame, for replaying
            from dexgrasp_system.grasp.frames import transform_grasps  # it in the hand-only grasp trial
            from dexgrasp_system.station.oracle import true_X_WM

            X_MW = np.linalg.inv(true_X_WM(station, scenario, "chosen_grasp_M"))
            summary["chosen_grasp_M"] = transform_grasps(X_MW, np.asarray([summary["chosen_grasp_W"]]))[0].tolist()
    summary.update({"method": spec.method, "object": scenario.object.name, "yaw_deg": scenario.object.yaw_deg,
                    "seed": seed, "replay_path": write_replay(meshcat, spec.record), "station": str(spec.station),
                    "hardware_path": hardware})
    if hardware:
        summary["faults"] = str(spec.faults) if spec.faults else None
    if "scores" in info:
        chosen = summary.get("chosen_index")
        summary["planner_timings_ms"] = info["timings_ms"]
        summary["top_score"] = float(info["scores"][0]) if len(info["scores"]) else None
        summary["chosen_score"] = float(info["scores"][chosen]) if chosen is not None else None
    return summary

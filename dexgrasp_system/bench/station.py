"""``bench station``: the paper's real-robot table (Table IV), on the simulated station.

For the 9 `ycb_like` objects x 5 yaws (0, 72, 144, 216, 288 degrees) and each method, one full
pick-and-rotate trial (``run_station``'s trial: Kinect cloud -> segmentation -> GraspPlanner (200
grasps) -> collision-aware IK (first feasible) -> approach, close, lift, rotate panda_joint7 +-90 deg
-> judged by ground truth). Trials run as Ray tasks on ``--workers`` local CPUs (default all).

Reports (DESIGN's row format): ``station.json/.md`` with one row per trial, ``station_summary.json/.md``
with one row per method (per-object success counts out of the yaws, the average, median planner ms,
IK ms and attempts, trial wall time, sim real-time factor, failure reasons and how many executed grasps
hold when re-run in the hand-only `strict` grasp trial, which tells the grasp's failures from the
execution's: ``replay_in_grasp_trial``), and ``station.png``
(success per object and method, bench/plots.py). ``oracle`` (station/oracle.py, the dataset's own
held grasps) is the execution ceiling, first in every table, with ``oracle-sustained`` (those of them that
also hold the object under a sustained load). The ``unidexgrasp`` methods, when asked
for, plan on the object's complete cloud through its true pose (``run_station --complete-cloud``; no
camera sees one). ``--quick``: 2 objects x 1 yaw. A run that is cut off resumes when the same command
runs again: each finished batch is kept in ``<stem>.partial.jsonl`` until the report is written.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dexgrasp_system.atomic import atomic_write_text
from dexgrasp_system.bench.checkpoint import BatchCheckpoint
from dexgrasp_system.bench.common import RESULTS_DIR, write_report
from dexgrasp_system.bench.plots import plot_station
from dexgrasp_system.planning.methods import bench_methods
from dexgrasp_system.station.oracle import ORACLE_METHODS

OBJECTS = ("cracker_box", "sugar_box", "mustard_bottle", "bleach_cleanser", "spray_bottle", "metal_mug", "goblet",
           "toy_plane", "pringles")
YAWS = (0.0, 72.0, 144.0, 216.0, 288.0)
# The execution ceiling first, then each method family's registered station rows (planning/methods.py).
METHODS = (*ORACLE_METHODS, *bench_methods("station"))
# oracle, oracle-sustained: the execution ceiling (station/oracle.py), first in every table.
TRIAL_KEYS = ("method", "object", "yaw_deg", "success", "failure_reason", "planner_ms", "ik_ms", "ik_attempts",
              "num_candidates", "chosen_index", "chosen_score", "trial_wall_s", "sim_time_s", "table_rejected",
              "grasps_tried", "search_budget_exhausted", "contact_normal_force_N")


def probe_columns(s: dict) -> dict:
    """Flat columns from a trial's probe keys (station/probe.py), so a failure can be read off its row:
    how far the object moved while the hand approached (``moved_approach_cm``, at the end of the grasp
    phase) and closed (``moved_close_cm``), how far the hand was from the executed grasp relative to the
    object at the end of the approach and of closing (``hand_error_grasp_cm``, ``hand_error_close_cm``),
    how many hand bodies touched it after closing, and its highest rise (cm) after closing. None where
    the trial did not get there."""
    moved = s.get("object_moved_cm") or {}
    contacts = s.get("contacts_after_close")
    rise = [z for _, z in s.get("object_rise_cm") or []]
    error = s.get("hand_error_cm") or {}
    return {"moved_approach_cm": moved.get("grasp"), "moved_close_cm": moved.get("close"),
            "hand_error_grasp_cm": error.get("grasp"), "hand_error_close_cm": error.get("close"),
            "hand_bodies_touching": None if contacts is None else len(contacts),
            "max_rise_cm": max(rise) if rise else None}


def ik_failures_column(s: dict) -> str:
    """Why the grasps the IK search tried before the chosen one failed, flat: 'collision 5, unreachable 2'
    (most first; '' when the first one tried worked or no search ran)."""
    fails = s.get("ik_failures") or {}
    return ", ".join(f"{k} {v}" for k, v in sorted(fails.items(), key=lambda kv: (-kv[1], kv[0])))


def one_trial(method: str, obj: str, yaw: float, weights: str | None, seed: int = 0, meshcat=None) -> dict:
    """One trial through the library entry point run_station uses (station/trial_runner.run_trial); errors
    become a row with failure_reason 'error: ...'. ``meshcat``: draw in this Meshcat (bench soak), else none."""
    import torch

    from dexgrasp_system.planning.methods import variant_base
    from dexgrasp_system.planning.planner import UNIDEX_METHODS
    from dexgrasp_system.station import trial_runner
    from dexgrasp_system.station.trial_runner import TrialSetupError, TrialSpec

    torch.set_num_threads(1)
    try:  # the unidexgrasp methods plan on the true mesh's complete cloud (simulation only), as in their paper
        complete = variant_base(method) in UNIDEX_METHODS  # a METHOD@KEY=VALUE name plans as its METHOD
        s = trial_runner.run_trial(TrialSpec(object=obj, yaw_deg=float(yaw), method=method, seed=int(seed),
                                             weights=str(weights) if weights else None,
                                             complete_cloud=complete), meshcat=meshcat)
    except (TrialSetupError, ValueError, RuntimeError) as e:
        return {"method": method, "object": obj, "yaw_deg": yaw, "success": False,
                "failure_reason": f"error: {e}"}
    row = {k: s.get(k) for k in TRIAL_KEYS} | probe_columns(s) | {"ik_failures": ik_failures_column(s),
                                                                   "chosen_grasp_M": s.get("chosen_grasp_M")}
    if s.get("sim_time_s") and s.get("trial_wall_s"):
        row["real_time_factor"] = s["sim_time_s"] / s["trial_wall_s"]
    return row


def split_executed(trials: list[dict]) -> tuple[list[dict], list[dict]]:
    """(the trial rows without their executed grasp, flat as DESIGN's rows are; [{method, object, yaw_deg,
    chosen_grasp_M}] for the trials that executed one), for the report and its ``_grasps.json``."""
    flat, executed = [], []
    for t in trials:
        row = {k: v for k, v in t.items() if k != "chosen_grasp_M"}
        flat.append(row)
        if t.get("chosen_grasp_M") is not None:
            executed.append({k: t[k] for k in ("method", "object", "yaw_deg", "chosen_grasp_M")})
    return flat, executed


def trial_batch(method: str, obj: str, yaws, weights: str | None, seed: int = 0) -> list[dict]:
    """``one_trial`` for each yaw, in one process."""
    return [one_trial(method, obj, y, weights, seed) for y in yaws]


def replay_in_grasp_trial(trials: list[dict], protocol: str = "strict") -> None:
    """Each executed grasp (``chosen_grasp_M``) re-run in the hand-only grasp trial (sim/trial.py) under
    ``protocol``; adds ``strict_held`` (bool) and ``strict_failure`` ('' or the trial's failure) to its row,
    None where no grasp was executed. A station failure whose grasp held there is the execution's; a failure
    whose grasp did not hold is the grasp's. Simulation only: it reads the true mesh."""
    from dexgrasp_system.grasp.representation import check_grasps
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.protocol import load_protocol
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    by_object: dict[str, list[dict]] = {}
    for t in trials:
        t["strict_held"] = t["strict_failure"] = None
        if t.get("chosen_grasp_M") is not None:
            by_object.setdefault(t["object"], []).append(t)
    for obj, mine in by_object.items():
        valid = []
        for t in mine:  # a row that cannot be replayed says why; the others still are
            try:
                check_grasps(np.asarray(t["chosen_grasp_M"], dtype=np.float64)[None], name="executed grasp")
                valid.append(t)
            except ValueError as e:
                t["strict_failure"] = f"not replayed: {e}"
        if not valid:
            continue
        sim = GraspTrialSimulator(build_object(find_object(obj)), load_protocol(protocol))
        out = sim.run(np.array([t["chosen_grasp_M"] for t in valid], dtype=np.float64))
        for t, held, why in zip(valid, out.success, out.failure, strict=True):
            t["strict_held"], t["strict_failure"] = bool(held), why


def reason_class(reason: str) -> str:
    """A failure reason's class: the text before the first ':' ('' for a success)."""
    return reason.split(":", 1)[0].strip() if reason else ""


def summarize(trials: list[dict], methods, objects, yaws) -> list[dict]:
    rows = []
    for m in methods:
        mine = [t for t in trials if t["method"] == m]
        row = {"method": m}
        for o in objects:
            row[o] = sum(bool(t["success"]) for t in mine if t["object"] == o)
        row["avg_%"] = 100 * float(np.mean([bool(t["success"]) for t in mine])) if mine else float("nan")

        def med(key, rows=mine):
            vals = [t[key] for t in rows if t.get(key) is not None]
            return float(np.median(vals)) if vals else None

        row.update(planner_ms=med("planner_ms"), ik_ms=med("ik_ms"), ik_attempts=med("ik_attempts"),
                   trial_wall_s=med("trial_wall_s"), real_time_factor=med("real_time_factor"))
        executed = [t for t in mine if t.get("strict_held") is not None]
        held = [t for t in executed if t["strict_held"]]
        row["strict_held"] = f"{len(held)}/{len(executed)}"  # executed grasps that hold in the hand-only trial

        def rate(ts):
            return 100 * float(np.mean([bool(t["success"]) for t in ts])) if ts else None

        row.update({"success_if_held_%": rate(held),
                    "success_if_not_held_%": rate([t for t in executed if not t["strict_held"]])})
        reasons = Counter(reason_class(t["failure_reason"]) for t in mine if not t["success"])
        row["failures"] = ", ".join(f"{k or '?'} {v}" for k, v in reasons.most_common()) or "none"
        rows.append(row)
    return rows


def run(quick: bool = False, json_path=None, mesh_dir=None, methods: tuple[str, ...] | None = None,
        objects_per_set: int | None = None, yaws: int | None = None, weights: str | None = None,
        workers: int | None = None, seed: int = 0) -> dict:
    """``seed``: every trial's seed (the camera's noise, the planner's samples); another seed is another
    draw of the same 9 objects x yaws."""
    if not 0 <= int(seed) < 2**32:
        raise ValueError(f"--seed {seed} must be in [0, 2**32)")
    if mesh_dir is not None:
        raise ValueError("bench station uses the ycb_like objects; --mesh-dir does not apply")
    methods = tuple(methods or METHODS)
    from dexgrasp_system.station.trial_runner import unknown_method

    for m in methods:  # before any trial: each would only record the same error
        if error := unknown_method(m):
            raise ValueError(error)
    n_obj = objects_per_set or (2 if quick else len(OBJECTS))
    if yaws is not None and not 1 <= yaws <= len(YAWS):
        raise ValueError(f"--yaws {yaws} must be in [1, {len(YAWS)}]")
    objects, yaws = OBJECTS[:n_obj], YAWS[:yaws or (1 if quick else len(YAWS))]
    jobs = [(m, o, y) for o in objects for y in yaws for m in methods]
    batches = [(m, o, yaws) for o in objects for m in methods]
    jp = Path(json_path) if json_path else RESULTS_DIR / "station.json"
    # Each finished (method, object) batch goes to <stem>.partial.jsonl at once: the same command run
    # again after a cut-off skips the batches already there (bench/checkpoint.py).
    ckpt = BatchCheckpoint(jp.with_name(f"{jp.stem}.partial.jsonl"), {
        "methods": methods, "objects": objects, "yaws": yaws, "weights": str(weights) if weights else None,
        **({"seed": int(seed)} if seed else {})})
    done = ckpt.done()
    trials: list[dict] = [r for m, o, _ in batches for r in done.get(ckpt.key((m, o)), [])]
    todo = [b for b in batches if ckpt.key(b[:2]) not in done]
    bar = tqdm(total=len(jobs), initial=len(trials), desc="bench station", unit="trial")
    if done:
        print(f"resuming from {ckpt.path}: {len(batches) - len(todo)} of {len(batches)} batches already done")
    # One fresh process per (method, object), its yaws in turn (max_calls=1 / max_tasks_per_child=1): one
    # process running trial after trial grew by about 100 MB per trial and swapped the 24 GB machine
    # after ~120 trials; batching the yaws keeps the start-up cost (imports, weights) to one per batch.

    def finished(batch, rows):
        ckpt.add(batch[:2], rows)
        trials.extend(rows)
        bar.update(len(rows))

    if workers == 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), max_tasks_per_child=1) as pool:
            for b in todo:
                finished(b, pool.submit(trial_batch, *b, weights, int(seed)).result())
    elif todo:
        from dexgrasp_system.sim.parallel import ensure_ray

        ray = ensure_ray(workers)
        task = ray.remote(num_cpus=1, max_calls=1)(trial_batch)
        pending = {task.remote(*b, weights, int(seed)): b for b in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            finished(pending.pop(ready[0]), ray.get(ready[0]))
    bar.close()
    trials.sort(key=lambda t: (methods.index(t["method"]), objects.index(t["object"]), t["yaw_deg"]))
    replay_in_grasp_trial(trials)
    rows = summarize(trials, methods, objects, yaws)
    trials, executed = split_executed(trials)
    atomic_write_text(jp.with_name(f"{jp.stem}_grasps.json"), json.dumps(executed) + "\n")
    report = write_report("station", trials, jp, "Every trial of `bench station` (per-method summary: "
                          f"`{jp.stem}_summary.md`; each executed grasp in the object's frame M: "
                          f"`{jp.stem}_grasps.json`).")
    plot_station(trials, jp.with_suffix(".png"))
    notes = (f"Trial seed {int(seed)}. "
             f"Columns per object: successes out of {len(yaws)} yaw(s) ({', '.join(f'{y:.0f}' for y in yaws)} deg); "
             "avg_% over all trials. planner_ms: GraspPlanner.plan for 200 grasps, all stages; ik_ms / ik_attempts: "
             "collision-aware IK until the first feasible grasp; medians over trials. real_time_factor: simulated "
             "seconds per wall second of the whole trial. strict_held: executed grasps that hold when re-run in the "
             "hand-only `strict` grasp trial; success_if_held_% / success_if_not_held_%: the station's success "
             "among those and among the rest (a failure of a held grasp is the execution's). Failures are counted "
             "by class. Paper (real robot): "
             "FFHNet 42.22%, DexS-BPS 62.22%, DexS-BPS-ESR-2 68.89%, DexS-BPS-EGD-ESR-2 64.44%. oracle: the "
             "dataset's own strict-held grasps (the execution ceiling); oracle-sustained: those of them that also hold "
             "the object under its weight, closed on a table, for the station's lift-to-judge time.")
    write_report("station_summary", rows, jp.with_name(jp.stem + "_summary.json"), notes)
    ckpt.finish()
    return report

"""``bench faults``: the pick-and-rotate trial on the hardware path under faults on the robot link.

Each row is one whole trial through the hardware station against the in-process emulator (memq:// only)
with one fault spec of station/link_faults.py between them: statuses dropped, delayed, jittered,
duplicated, reordered or corrupted (NaN positions, a wrong joint count, a wrong utime), the camera's
messages dropped, corrupted or stopped, a driver that stops. The planner is the cloud heuristic (no
weights: the link is what is measured), on the hardware scenario's default object; it plans once, on
the first cloud the suite sees, and that plan is replayed in every later trial (the heuristic takes
about 45 s here, and the clouds are the same scene).

What each row says (required: the outcome is ``success`` or a named ``controller error``, never a crash
or a hang; the command stream never jumps):
  outcome, failure_reason      the trial's
  max_step_ratio_panda/allegro the largest step between consecutive commands, as a fraction of one
                               command period at the joint's velocity limit (<= 1: no jump)
  watchdog_tripped, tripped_at_s
  rejected_panda/allegro       status messages the StatusGuards refused; camera_rejected the camera's
  faults_applied               how many messages each fault touched
Writes ``faults.json/.md`` and ``faults.png``. ``--quick``: three faults.
"""

from __future__ import annotations

import time

from tqdm import tqdm

from dexgrasp_system.bench.common import RESULTS_DIR, write_report

FAULTS = (
    ("none", ""),
    ("status: 20 % dropped", "status.drop=0.2"),
    ("status: 90 % dropped", "status.drop=0.9"),
    ("status: 50 ms late", "status.delay=0.05"),
    ("status: 0-30 ms jitter (reorders)", "status.jitter=0.03"),
    ("status: 30 % duplicated", "status.duplicate=0.3"),
    ("status: 20 % swapped with the next", "status.reorder=0.2"),
    ("status: 10 % NaN joint positions", "status.nan=0.1"),
    ("status: 10 % one joint short", "status.joint_count=0.1"),
    ("status: 5 % wrong utime", "status.utime=0.05"),
    ("status: all NaN", "status.nan=1"),
    ("Panda driver stops at 3 s", "panda_status.stop=3"),
    ("Allegro driver stops at 3 s", "allegro_status.stop=3"),
    ("camera: 50 % dropped", "camera.drop=0.5"),
    ("camera: NaN points", "camera.nan=1"),
    ("camera: truncated messages", "camera.joint_count=1"),
    ("camera stops at 0 s", "camera.stop=0"),
    ("camera stops at 3 s", "camera.stop=3"),
    ("everything mild at once", "status.drop=0.2,status.duplicate=0.2,status.reorder=0.1,status.nan=0.05,"
                                "status.joint_count=0.05,status.utime=0.02,camera.drop=0.3"),
)
QUICK = ("none", "status: 10 % NaN joint positions", "camera stops at 0 s")


class ReplayedPlanner:
    """A plan factory: ``cloud_heuristic_planner`` on the first call's cloud, its answer replayed after."""

    def __init__(self, seed: int = 0):
        self._seed, self._answer = seed, None

    def __call__(self, X_WO):
        from dexgrasp_system.planning.heuristic import cloud_heuristic_planner

        inner = cloud_heuristic_planner(X_WO, seed=self._seed)

        def plan(p_OP):
            if self._answer is None:
                self._answer = inner(p_OP)
            return self._answer[0].copy(), self._answer[1]
        return plan


def fault_row(name: str, spec: str, seed: int = 0, planner: ReplayedPlanner | None = None) -> dict:
    """One trial under ``spec``; an exception becomes outcome 'crash' (which the suite must never show)."""
    from pydrake.lcm import DrakeLcm

    from dexgrasp_system import paths
    from dexgrasp_system.station.pick_and_rotate import run_trial_with_emulator
    from dexgrasp_system.station.scenario import load_scenario

    scenario = load_scenario(paths.STATIONS_DIR / "hardware.yaml")
    t0 = time.perf_counter()
    try:
        out = run_trial_with_emulator(scenario, lcm=DrakeLcm("memq://"), seed=seed, faults=spec or None,
                                      plan_factory=planner or ReplayedPlanner(seed))
    except Exception as e:  # noqa: BLE001  (the row records it: the suite's point is that none happens)
        return {"fault": name, "spec": spec, "outcome": "crash", "success": False,
                "failure_reason": f"{type(e).__name__}: {e}", "trial_wall_s": time.perf_counter() - t0}
    # (a trial that never got a valid status ends before its Simulator starts: no status, no guards)
    status, guards, steps = out["hardware_status"] or {}, out["link_guards"] or {}, out["command_steps"]
    hw = scenario.hardware
    return {"fault": name, "spec": spec, "outcome": out["outcome"], "success": out["success"],
            "failure_reason": out["failure_reason"],
            "max_step_ratio_panda": steps["panda"]["max_step_ratio"],
            "max_step_ratio_allegro": steps["allegro"]["max_step_ratio"],
            "non_finite_commands": steps["panda"]["non_finite"] + steps["allegro"]["non_finite"],
            "watchdog_tripped": not status.get("ok", True), "tripped_at_s": status.get("tripped_at_s"),
            "rejected_panda": guards.get(hw.panda_status_channel, {}).get("rejected"),
            "rejected_allegro": guards.get(hw.allegro_status_channel, {}).get("rejected"),
            "camera_rejected": status.get("camera_rejected"),
            "faults_applied": (out.get("link_faults") or {}).get("counts", {}),
            "sim_time_s": out["sim_time_s"], "trial_wall_s": out["trial_wall_s"]}


def run(quick: bool = False, json_path=None, mesh_dir=None) -> dict:
    if mesh_dir:
        raise ValueError("bench faults runs the hardware scenario's own object; it takes no --mesh-dir")
    faults = [f for f in FAULTS if not quick or f[0] in QUICK]
    planner = ReplayedPlanner()
    rows = [fault_row(name, spec, planner=planner) for name, spec in tqdm(faults, desc="bench faults", unit="trial")]
    jp = json_path or RESULTS_DIR / "faults.json"
    notes = ("One trial per fault on stations/hardware.yaml against the emulator (memq://), heuristic planner. "
             "max_step_ratio <= 1: no command step exceeded one command period at the joint's velocity limit.")
    report = write_report("faults", rows, jp, notes=notes,
                          columns=["fault", "outcome", "failure_reason", "max_step_ratio_panda",
                                   "max_step_ratio_allegro", "watchdog_tripped", "rejected_panda",
                                   "rejected_allegro", "camera_rejected", "trial_wall_s"])
    from pathlib import Path

    from dexgrasp_system.bench.plots import plot_faults

    plot_faults(rows, Path(jp).with_suffix(".png"))
    return report

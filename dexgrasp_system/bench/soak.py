"""``bench soak``: many consecutive trials in ONE process. Does memory grow? Does a trial's wall time drift?

Trial i runs method ``METHODS[i % 4]`` on object ``OBJECTS[(i // 4) % 9]`` of bench station's table at
yaw ``YAWS[(i // 36) % 5]`` (so 36 trials visit every method x object pair once), through run_station's
code path (``station.trial_runner.run_trial``), with one Meshcat (localhost) for the whole run that every
trial draws and records in, as a long interactive session does. After each trial it reads the process's
resident memory (``VmRSS``), the Meshcat's size (its static HTML: the scene and the last recording) and the trial's wall
time. The goal: under 50 MB of growth over 100 trials, and no drift.

Rows (``soak.json``): one per trial (``trial``, ``method``, ``object``, ``yaw_deg``, ``success``,
``failure_reason``, ``rss_mb``, ``meshcat_kb``, ``trial_wall_s``); ``soak_summary.json`` one row: memory
growth from after the first trial (the first trial's imports, weights and caches are start-up, not
growth) to the end, its least-squares slope per trial, the Meshcat's growth, and the drift: the median,
over the pairs that ran in both, of (a pair's wall time in the last 36-trial cycle) / (in the first).
``soak.png``: memory, Meshcat size and wall time against the trial number. Not in ``make test``
(about 20 minutes); ``--quick``: 8 trials. ``--trials N`` sets the count.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dexgrasp_system.bench.common import RESULTS_DIR, write_report
from dexgrasp_system.bench.station import OBJECTS, YAWS

METHODS = ("dexs-bps", "ffhnet", "dexs-bps-esr2", "oracle")
CYCLE = len(METHODS) * len(OBJECTS)


def rss_mb() -> float:
    """This process's resident memory (MB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status (bench soak needs Linux)")


def schedule(n: int) -> list[tuple[str, str, float]]:
    return [(METHODS[i % len(METHODS)], OBJECTS[(i // len(METHODS)) % len(OBJECTS)], YAWS[(i // CYCLE) % len(YAWS)])
            for i in range(n)]


def summarize(rows: list[dict]) -> dict:
    rss = np.array([r["rss_mb"] for r in rows])
    kb = np.array([r["meshcat_kb"] for r in rows])
    slope = float(np.polyfit(np.arange(len(rss) - 1), rss[1:], 1)[0]) if len(rss) > 2 else None
    first = {(r["method"], r["object"]): r["trial_wall_s"] for r in rows[:CYCLE]}
    last = {(r["method"], r["object"]): r["trial_wall_s"] for r in rows[-CYCLE:]} if len(rows) >= 2 * CYCLE else {}
    ratios = [last[k] / first[k] for k in last if k in first and first[k] > 0]
    return {"trials": len(rows), "rss_start_mb": float(rss[0]), "rss_end_mb": float(rss[-1]),
            "rss_growth_mb": float(rss[-1] - rss[0]), "rss_slope_mb_per_trial": slope,
            "rss_peak_mb": float(rss.max()), "meshcat_growth_kb": float(kb[-1] - kb[0]),
            "wall_drift_last_over_first_cycle": float(np.median(ratios)) if ratios else None,
            "median_trial_wall_s": float(np.median([r["trial_wall_s"] for r in rows])),
            "successes": int(sum(bool(r["success"]) for r in rows)),
            "errors": int(sum(str(r.get("failure_reason", "")).startswith("error:") for r in rows))}


def run(quick: bool = False, json_path=None, mesh_dir=None, trials: int | None = None,
        weights: str | None = None) -> dict:
    import torch

    from dexgrasp_system import viz
    from dexgrasp_system.bench.station import one_trial
    from dexgrasp_system.figures import pyplot, save_figure

    if mesh_dir is not None:
        raise ValueError("bench soak uses bench station's objects; --mesh-dir does not apply")
    n = trials or (8 if quick else 100)
    if n < 2:
        raise ValueError(f"--trials must be >= 2, got {n}")
    torch.set_num_threads(1)
    meshcat = viz.local_meshcat()
    rows = []
    for i, (method, obj, yaw) in enumerate(tqdm(schedule(n), desc="bench soak", unit="trial")):
        t0 = time.perf_counter()
        row = one_trial(method, obj, yaw, weights, meshcat=meshcat)
        rows.append({"trial": i, "method": method, "object": obj, "yaw_deg": yaw, "success": row["success"],
                     "failure_reason": row["failure_reason"], "rss_mb": rss_mb(),
                     "meshcat_kb": len(meshcat.StaticHtml()) / 1024, "trial_wall_s": time.perf_counter() - t0})
    summary = summarize(rows)
    jp = Path(json_path) if json_path else RESULTS_DIR / "soak.json"
    report = write_report("soak", rows, jp, notes="One process, one Meshcat; see bench/soak.py.")
    write_report("soak", [summary], jp.with_name(jp.stem + "_summary.json"),
                 notes="Growth from after the first trial to the end. Goal: under 50 MB over 100 trials, no drift.")
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    x = [r["trial"] for r in rows]
    for ax, key, label in zip(axes, ("rss_mb", "meshcat_kb", "trial_wall_s"),
                              ("resident memory (MB)", "Meshcat static HTML (kB)", "trial wall time (s)"), strict=True):
        ax.plot(x, [r[key] for r in rows], "-o", ms=3)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("trial (one process)")
    axes[0].set_title(f"bench soak: {n} trials, growth {summary['rss_growth_mb']:.0f} MB after the first")
    save_figure(fig, jp.with_suffix(".png"))
    return report

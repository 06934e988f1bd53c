"""``bench station``: the paper's real-robot protocol on the simulated station.

9 `ycb_like` objects x 5 yaws (0, 72, 144, 216, 288 degrees), one pick-and-rotate trial each
(``station/pick_and_rotate.py``), with the chosen planner method (``heuristic`` until trained weights
ship). ``--quick``: 3 objects at yaw 0.
"""

from __future__ import annotations

import argparse

from tqdm import tqdm

from dexgrasp_system.bench.common import write_report

OBJECTS = ("cracker_box", "sugar_box", "mustard_bottle", "bleach_cleanser", "spray_bottle", "metal_mug", "goblet",
           "toy_plane", "pringles")
YAWS = (0.0, 72.0, 144.0, 216.0, 288.0)


def run(quick: bool = False, json_path=None, mesh_dir=None, method: str = "heuristic") -> dict:
    from dexgrasp_system.run_station import run_trial_cli

    objects, yaws = (OBJECTS[:3], YAWS[:1]) if quick else (OBJECTS, YAWS)
    rows = []
    for obj in tqdm(objects, desc="bench station", unit="object"):
        for yaw in yaws:
            args = argparse.Namespace(station=None, object=obj, yaw=yaw, seed=None, meshcat=False, record=None,
                                      method=method)
            from dexgrasp_system import paths

            args.station = str(paths.DEFAULT_STATION)
            s = run_trial_cli(args)
            rows.append({k: s.get(k) for k in ("method", "object", "yaw_deg", "success", "failure_reason",
                                                 "planner_ms", "ik_ms", "ik_attempts", "trial_wall_s")})
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    notes = (f"{ok}/{n} trials succeeded ({ok / n:.0%}). Planner `{method}`: "
             + ("a learning-free stand-in (close-until-contact grasps on the hull of the observed cloud), "
                "not DexDiffuser." if method == "heuristic" else "shipped weights."))
    return write_report("station", rows, json_path, notes)

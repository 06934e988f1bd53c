"""Probe: do the grasps the station executed hold in the hand-only `strict` grasp trial?

Reads a `bench station` report and, beside it, its executed grasps in the object's frame (REPORT_grasps.json),
replays every executed grasp in the grasp-trial simulator under `strict` on the true mesh, and cross-tabulates
per method: held in the station x held in the hand-only trial. A grasp that holds in the hand-only trial but
not in the station was lost by the execution; one that fails both was a bad grasp.

  python tools/station_strict_probe.py bench_results/station_executed.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report")
    ap.add_argument("--protocol", default="strict")
    a = ap.parse_args()
    from pathlib import Path

    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    report = Path(a.report)
    grasps = report.with_name(f"{report.stem}_grasps.json")
    if not grasps.is_file():
        raise SystemExit(f"{grasps} is missing (bench station writes it beside its report since it records them)")
    success = {(r["method"], r["object"], r["yaw_deg"]): r["success"] for r in json.loads(report.read_text())["rows"]}
    rows = [g | {"success": success[(g["method"], g["object"], g["yaw_deg"])]} for g in json.loads(grasps.read_text())]
    by_obj = defaultdict(list)
    for r in rows:
        by_obj[r["object"]].append(r)
    cells = defaultdict(lambda: defaultdict(int))
    pen = defaultdict(list)  # start penetration (mm) of the grasps held in the station but not hand-only
    for name, mine in by_obj.items():
        sim = GraspTrialSimulator(build_object(find_object(name)), a.protocol)
        res = sim.run(np.asarray([r["chosen_grasp_M"] for r in mine], dtype=float))
        for r, h, d in zip(mine, res.success, res.initial_penetration_m, strict=True):
            cells[r["method"]][(bool(r["success"]), bool(h))] += 1
            if r["success"] and not h:
                pen[r["method"]].append(1000 * float(d))
    print(f"| method | executed | held in the station | held hand-only ({a.protocol}) | held hand-only, lost in the "
          "station | held in the station, not hand-only (median start penetration mm) | failed both |")
    print("|---|---|---|---|---|---|---|")
    for m, c in cells.items():
        n = sum(c.values())
        station = c[(True, True)] + c[(True, False)]
        hand = c[(True, True)] + c[(False, True)]
        med = f" ({np.median(pen[m]):.1f})" if pen[m] else ""
        lost, forgiven, both = c[(False, True)], c[(True, False)], c[(False, False)]
        print(f"| {m} | {n} | {station} | {hand} | {lost} | {forgiven}{med} | {both} |")


if __name__ == "__main__":
    main()

"""Probe: the oracle's most repeated grasp of an object in a `bench station` report, through the hand-only
`strict` grasp trial and closed on a table (sim/table_hold.py). A measurement, not a judge.

  python tools/oracle_repeated_grasp.py toy_plane [bench_results/station_execution_grasps.json]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("object")
    ap.add_argument("grasps", nargs="?", default="bench_results/station_execution_grasps.json",
                    help="a bench station report's _grasps.json")
    a = ap.parse_args()

    import dexgrasp_system.sim.trial as trial
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.table_hold import TableHoldTrial

    chosen = [tuple(np.round(e["chosen_grasp_M"], 5)) for e in json.load(open(a.grasps))  # M round trip: 1e-9
              if e["method"] == "oracle" and e["object"] == a.object]
    if not chosen:
        raise SystemExit(f"no oracle trial of {a.object} executed a grasp in {a.grasps}")
    g, n = Counter(chosen).most_common(1)[0]
    g = np.asarray(g, float)
    obj = build_object(find_object(a.object))
    r = trial.GraspTrialSimulator(obj, "strict").run(g[None])
    t = TableHoldTrial(obj, "strict").hold(g[None], 1.0)
    held, moved, turned = bool(t.held[0]), float(t.moved_m[0]), float(t.turned_rad[0])
    print(f"{a.object}: chosen in {n} of {len(chosen)} trials; hand-only strict: "
          f"{'held' if r.success[0] else 'failed ' + r.failure[0]}, closing moved it "
          f"{100 * r.closing_displacement_m[0]:.2f} cm; closed on a table, then hanging 1 s: "
          f"{'held' if held else 'not held'} (moved {100 * moved:.2f} cm, turned {turned:.2f} rad)")


if __name__ == "__main__":
    main()

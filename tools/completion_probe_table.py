"""Markdown table of completion_probe.py's JSON lines: strict % and mean max penetration per variant and set.

  python tools/completion_probe_table.py /tmp/cp_test.jsonl /tmp/cp_egad.jsonl
"""

from __future__ import annotations

import collections
import json
import sys

import numpy as np


def main(paths):
    rows = [json.loads(line) for p in paths for line in open(p)]
    keys = sorted({(r.get("cr", ""), r.get("hidden_points", 0), r["variant"]) for r in rows})
    sets = sorted({r["set"] for r in rows})
    print("| CR overrides | hidden points | variant | " + " | ".join(f"{s} strict %" for s in sets)
          + " | all strict % | mean max pen cm | grasps | lost in closing or slipped | penetration |")
    print("|---" * (6 + len(sets)) + "|---|")
    for key in keys:
        mine = [r for r in rows if (r.get("cr", ""), r.get("hidden_points", 0), r["variant"]) == key]
        per = []
        for s in sets:
            m = [r for r in mine if r["set"] == s]
            n = sum(r["n"] for r in m)
            per.append(f"{100 * sum(r['strict'] * r['n'] for r in m) / n:.1f}" if n else "")
        n = sum(r["n"] for r in mine)
        fails = collections.Counter()
        for r in mine:
            fails.update(r["failures"])
        slipped = sum(v for k, v in fails.items() if k not in ("", "penetration"))
        pen = np.average([r["pen_cm_mean"] for r in mine], weights=[r["n"] for r in mine])
        print(f"| {key[0] or 'default'} | {key[1] or 'all'} | {key[2]} | " + " | ".join(per)
              + f" | {100 * sum(r['strict'] * r['n'] for r in mine) / n:.1f} | {pen:.2f} | {n} | {slipped} | "
              f"{fails['penetration']} |")
    cham = collections.defaultdict(list)
    for r in rows:
        if r["variant"] == "none":
            for k in ("partial", "sym", "learned"):
                if r.get(f"chamfer_{k}_cm") is not None:
                    cham[k].append(r[f"chamfer_{k}_cm"])
    if cham:
        print("\nChamfer distance to the true complete surface, cm, mean over objects: "
              + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in cham.items()))


if __name__ == "__main__":
    main(sys.argv[1:])

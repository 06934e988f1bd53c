"""Side by side: `bench station` reports as one markdown table, a row per (method, report): successes per
object, the average, the median planning + feasibility milliseconds, and the failure classes.

  python tools/station_compare.py B=bench_results/station_before_wide.json C=bench_results/station_execution.json
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import Counter


def rows_of(path: str) -> list[dict]:
    return json.load(open(path))["rows"]


def main(argv: list[str]) -> int:
    if not argv or any("=" not in a for a in argv):
        print(__doc__, file=sys.stderr)
        return 2
    from dexgrasp_system.bench.station import OBJECTS

    table: dict[str, dict[str, list[dict]]] = {}
    for arg in argv:
        tag, path = arg.split("=", 1)
        for r in rows_of(path):
            table.setdefault(r["method"], {}).setdefault(tag, []).append(r)
    short = [o.split("_")[0] for o in OBJECTS]
    print("| method | run | " + " | ".join(short) + " | avg | plan + feas. ms | failures |")
    print("|---" * (len(OBJECTS) + 5) + "|")
    for method, runs in table.items():
        for tag, rs in runs.items():
            per = [sum(r["success"] for r in rs if r["object"] == o) for o in OBJECTS]
            ms = statistics.median((r.get("planner_ms") or 0) + (r.get("ik_ms") or 0) for r in rs)
            fails = Counter(r["failure_reason"].split(":")[0].split(" (")[0] for r in rs if not r["success"])
            f = ", ".join(f"{k} {v}" for k, v in fails.most_common())
            print(f"| {method} | {tag} | " + " | ".join(map(str, per))
                  + f" | {100 * sum(per) / len(rs):.1f} % ({sum(per)}/{len(rs)}) | {ms:.0f} | {f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""``python -m dexgrasp_system.bench <suite> [--quick] [--json FILE]``: the project's benchmarks."""

from __future__ import annotations

import argparse
import importlib
import sys

SUITES = {
    "trials": "dexgrasp_system.bench.trials",
    "datagen": "dexgrasp_system.bench.datagen",
    "station": "dexgrasp_system.bench.station",
    "planner": "dexgrasp_system.bench.planner",
}
PLANNED = ("evaluator", "grasps")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.bench", description=__doc__)
    ap.add_argument("suite", choices=sorted(set(SUITES) | set(PLANNED)))
    ap.add_argument("--quick", action="store_true", help="a small, fast version of the suite")
    ap.add_argument("--json", default=None, help="where to write the JSON report (markdown goes next to it)")
    ap.add_argument("--mesh-dir", default=None, help="extra user meshes to include, where the suite supports it")
    args = ap.parse_args(argv)
    if args.suite not in SUITES:
        ap.error(f"suite '{args.suite}' is not built yet; available: {', '.join(sorted(SUITES))}")
    module = importlib.import_module(SUITES[args.suite])
    report = module.run(quick=args.quick, json_path=args.json, mesh_dir=args.mesh_dir)
    from dexgrasp_system.bench.common import markdown_table

    print(markdown_table(report["rows"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

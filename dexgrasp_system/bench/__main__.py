"""``python -m dexgrasp_system.bench <suite> [--quick] [--json FILE]``: the project's benchmarks."""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys

SUITES = {
    "trials": "dexgrasp_system.bench.trials",
    "datagen": "dexgrasp_system.bench.datagen",
    "station": "dexgrasp_system.bench.station",
    "planner": "dexgrasp_system.bench.planner",
    "grasps": "dexgrasp_system.bench.grasps",
    "evaluator": "dexgrasp_system.bench.evaluator",
    "fidelity": "dexgrasp_system.bench.fidelity",
    "faults": "dexgrasp_system.bench.faults",
    "soak": "dexgrasp_system.bench.soak",
    "speedups": "dexgrasp_system.bench.speedups",
    "paired": "dexgrasp_system.bench.paired",
}
PLANNED = ()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.bench", description=__doc__)
    ap.add_argument("suite", choices=sorted(set(SUITES) | set(PLANNED)))
    ap.add_argument("--quick", action="store_true", help="a small, fast version of the suite")
    ap.add_argument("--json", default=None, help="where to write the JSON report (markdown goes next to it)")
    ap.add_argument("--mesh-dir", default=None, help="extra user meshes to include, where the suite supports it")
    ap.add_argument("--methods", default=None, help="comma-separated methods (grasps, station, planner)")
    ap.add_argument("--objects", type=int, default=None, help="objects per set (grasps, station)")
    ap.add_argument("--views", type=int, default=None, help="views per object (grasps)")
    ap.add_argument("--yaws", type=int, default=None, help="the first N of the 5 object yaws (station)")
    ap.add_argument("--weights", default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--workers", type=int, default=None, help="local Ray CPUs (default: all)")
    ap.add_argument("--steps", type=int, default=None, help="training steps per model (evaluator)")
    ap.add_argument("--trials", type=int, default=None, help="consecutive trials in one process (soak)")
    ap.add_argument("--seed", type=int, default=None, help="every trial's seed (station; default 0)")
    ap.add_argument("--data", default=None, help="dataset root (evaluator, fidelity; default: data/grasps)")
    ap.add_argument("--runs", default=None, help="comma-separated per-object files of bench grasps, each FILE or "
                    "FILE#METHOD; the first method is the baseline (paired)")
    args = ap.parse_args(argv)
    if args.suite not in SUITES:
        ap.error(f"suite '{args.suite}' is not built yet; available: {', '.join(sorted(SUITES))}")
    module = importlib.import_module(SUITES[args.suite])
    extra = {"methods": tuple(args.methods.split(",")) if args.methods else None, "objects_per_set": args.objects,
             "views": args.views, "yaws": args.yaws, "weights": args.weights, "workers": args.workers,
             "steps": args.steps, "trials": args.trials, "seed": args.seed,
             "runs": tuple(args.runs.split(",")) if args.runs else None, "data": args.data}
    accepted = inspect.signature(module.run).parameters
    given = {k: v for k, v in extra.items() if v is not None}
    unsupported = sorted(k for k in given if k not in accepted)
    if unsupported:
        ap.error(f"suite '{args.suite}' does not take {', '.join(unsupported)}")
    try:
        report = module.run(quick=args.quick, json_path=args.json, mesh_dir=args.mesh_dir, **given)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    from dexgrasp_system.bench.common import markdown_table

    print(markdown_table(report["rows"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

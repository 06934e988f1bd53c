"""Command line: ``python -m dexgrasp_system.objects list [--json]`` and ``... show NAME [--json]``."""

from __future__ import annotations

import argparse
import json
import sys

from dexgrasp_system.objects.build import build_object
from dexgrasp_system.objects.sets import SET_NAMES, find_object, object_set


def set_counts() -> dict[str, int]:
    """{set name: object count} for every set."""
    return {name: len(object_set(name)) for name in SET_NAMES}


def describe(name: str) -> dict:
    """The spec of an object and what its built model measures (extents m, volume m^3, mass kg, pieces)."""
    spec = find_object(name)
    model = build_object(spec)
    return {"spec": json.loads(spec.to_json()), "extents_m": [round(float(e), 5) for e in model.extents_m],
            "volume_m3": float(model.volume_m3), "mass_kg": float(model.mass_kg),
            "convex_pieces": len(model.convex_pieces_M)}


def _print_list(as_json: bool) -> None:
    counts = set_counts()
    if as_json:
        print(json.dumps(counts))
        return
    width = max(map(len, counts))
    print(f"{'set':<{width}}  objects")
    for name, n in counts.items():
        print(f"{name:<{width}}  {n:>7d}")


def _print_show(name: str, as_json: bool) -> None:
    info = describe(name)
    if as_json:
        print(json.dumps(info))
        return
    print(f"spec:          {json.dumps(info['spec'])}")
    print(f"extents (cm):  {' x '.join(f'{100 * e:.1f}' for e in info['extents_m'])}")
    print(f"volume (cm^3): {info['volume_m3'] * 1e6:.1f}")
    print(f"mass (kg):     {info['mass_kg']:.4g}")
    print(f"convex pieces: {info['convex_pieces']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dexgrasp_system.objects", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="print {set name: object count}")
    p_list.add_argument("--json", action="store_true", help="machine-readable output")
    p_show = sub.add_parser("show", help="print an object's spec, extents, volume, mass and convex pieces")
    p_show.add_argument("name", help="an object name, e.g. metal_mug or train_blob_0003")
    p_show.add_argument("--json", action="store_true", help="machine-readable output")
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            _print_list(args.json)
        else:
            _print_show(args.name, args.json)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

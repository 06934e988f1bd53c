"""What a grasp dataset holds: counts, label balance and success rates by source, from its shards.

``python -m dexgrasp_system.data.stats [--root DIR] [--json FILE]`` prints the summary. It reads
every shard (checksums verified; corrupt shards are reported and left out), so the figures are
those of the data as committed, not of the manifest's cached counts.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import LABEL_PROTOCOLS, SOURCE_NAMES, ShardError, find_shards, read_shard


def _with_rates(by_source: dict[str, dict]) -> dict[str, dict]:
    """Each source's counts plus ``success_<protocol>`` = positives / grasps (None without grasps)."""
    return {k: {**v, **{f"success_{P}": v[P] / v["grasps"] if v["grasps"] else None for P in LABEL_PROTOCOLS}}
            for k, v in by_source.items()}


def _fractions(positives: dict[str, int], grasps: int) -> dict[str, float]:
    return {P: positives[P] / max(grasps, 1) for P in LABEL_PROTOCOLS}


def dataset_stats(root: str | Path | None = None) -> dict:
    """Per set and overall: objects, grasps, positives per protocol, positives per object, and for each
    grasp source (synthesised, jittered, random) the count and the success rate under each protocol."""
    root = Path(root if root is not None else default_root())
    paths = find_shards(root)
    if not paths:
        raise FileNotFoundError(f"no grasp shards under '{root}'; run `make data` first")
    per_set: dict[str, dict] = {}
    corrupt = []
    for set_name, path in paths:
        try:
            shard = read_shard(path)
        except (ShardError, OSError, ValueError) as e:
            corrupt.append(f"{path.name}: {e}")
            continue
        s = per_set.setdefault(set_name, {"objects": 0, "grasps": 0, "per_object": {P: [] for P in LABEL_PROTOCOLS},
                                          "by_source": {}})
        s["objects"] += 1
        s["grasps"] += len(shard.grasps_M)
        for P in LABEL_PROTOCOLS:
            s["per_object"][P].append(int(shard.labels[P].sum()))
        for code, name in enumerate(SOURCE_NAMES):
            mask = shard.source == code
            b = s["by_source"].setdefault(name, {"grasps": 0, **{P: 0 for P in LABEL_PROTOCOLS}})
            b["grasps"] += int(mask.sum())
            for P in LABEL_PROTOCOLS:
                b[P] += int(shard.labels[P][mask].sum())
    out = {"root": str(root), "sets": {}, "corrupt": corrupt}
    total = {"objects": 0, "grasps": 0, "positives": {P: 0 for P in LABEL_PROTOCOLS}, "by_source": {}}
    for set_name, s in sorted(per_set.items()):
        pos = {P: int(sum(v)) for P, v in s["per_object"].items()}
        out["sets"][set_name] = {
            "objects": s["objects"], "grasps": s["grasps"], "positives": pos,
            "positive_fraction": _fractions(pos, s["grasps"]),
            "positives_per_object_mean": {P: float(np.mean(v)) for P, v in s["per_object"].items()},
            "by_source": _with_rates(s["by_source"]),
        }
        total["objects"] += s["objects"]
        total["grasps"] += s["grasps"]
        for P in LABEL_PROTOCOLS:
            total["positives"][P] += pos[P]
        for k, v in s["by_source"].items():
            t = total["by_source"].setdefault(k, {"grasps": 0, **{P: 0 for P in LABEL_PROTOCOLS}})
            for f in v:
                t[f] += v[f]
    total["positive_fraction"] = _fractions(total["positives"], total["grasps"])
    total["by_source"] = _with_rates(total["by_source"])
    out["total"] = total
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.stats", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=None, help=f"dataset root (default {default_root()})")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary here")
    args = ap.parse_args(argv)
    try:
        stats = dataset_stats(args.root)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    text = json.dumps(stats, indent=1)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)
    return 1 if stats["corrupt"] else 0


if __name__ == "__main__":
    sys.exit(main())

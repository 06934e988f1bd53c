"""What a grasp dataset holds: counts, label balance and success rates by source, from its shards.

``python -m dexgrasp_system.data.stats [--root DIR] [--json FILE] [--markdown FILE] [--plot PNG]``
prints the summary. It reads every shard (checksums verified; corrupt shards are reported and left
out), so the figures are those of the data as committed, not of the manifest's cached counts.
``--markdown`` writes the tables the README shows (per set, per grasp source, per object family);
``--plot`` draws the per-family figures.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import LABEL_PROTOCOLS, SOURCE_NAMES, ShardError, find_shards, read_shard
from dexgrasp_system.paths import repo_relative


def _with_rates(by_source: dict[str, dict]) -> dict[str, dict]:
    """Each source's counts plus ``success_<protocol>`` = positives / grasps (None without grasps)."""
    return {k: {**v, **{f"success_{P}": v[P] / v["grasps"] if v["grasps"] else None for P in LABEL_PROTOCOLS}}
            for k, v in by_source.items()}


def _fractions(positives: dict[str, int], grasps: int) -> dict[str, float]:
    return {P: positives[P] / max(grasps, 1) for P in LABEL_PROTOCOLS}


def _new_group() -> dict:
    return {"objects": 0, "grasps": 0, "positives": {P: 0 for P in LABEL_PROTOCOLS},
            "by_source": {name: {"grasps": 0, **{P: 0 for P in LABEL_PROTOCOLS}} for name in SOURCE_NAMES}}


def _accumulate(group: dict, shard) -> None:
    """Add one shard to a group's counts (a set, a family or the whole dataset)."""
    group["objects"] += 1
    group["grasps"] += len(shard.grasps_M)
    for P in LABEL_PROTOCOLS:
        group["positives"][P] += int(shard.labels[P].sum())
    for code, name in enumerate(SOURCE_NAMES):
        mask = shard.source == code
        b = group["by_source"][name]
        b["grasps"] += int(mask.sum())
        for P in LABEL_PROTOCOLS:
            b[P] += int(shard.labels[P][mask].sum())


def dataset_stats(root: str | Path | None = None) -> dict:
    """Per set, per object family and overall: objects, grasps, positives per protocol, positives per
    object, and for each grasp source (synthesised, jittered, random) the count and the success rate
    under each protocol."""
    root = Path(root if root is not None else default_root())
    paths = find_shards(root)
    if not paths:
        raise FileNotFoundError(f"no grasp shards under '{root}'; run `make data` first")
    per_set: dict[str, dict] = {}
    per_family: dict[str, dict] = {}
    total = _new_group()
    corrupt = []
    for set_name, path in paths:
        try:
            shard = read_shard(path)
        except (ShardError, OSError, ValueError) as e:
            corrupt.append(f"{path.name}: {e}")
            continue
        family = json.loads(shard.spec_json).get("family", "unknown")
        for group in (per_set.setdefault(set_name, _new_group()), per_family.setdefault(family, _new_group()), total):
            _accumulate(group, shard)
    out = {"root": repo_relative(root), "sets": {}, "corrupt": corrupt}
    for set_name, s in sorted(per_set.items()):
        out["sets"][set_name] = {
            **s, "positive_fraction": _fractions(s["positives"], s["grasps"]),
            "positives_per_object_mean": {P: s["positives"][P] / s["objects"] for P in LABEL_PROTOCOLS},
            "by_source": _with_rates(s["by_source"]),
        }
    out["total"] = {**total, "positive_fraction": _fractions(total["positives"], total["grasps"]),
                    "by_source": _with_rates(total["by_source"])}
    out["families"] = {name: _family_summary(f) for name, f in sorted(per_family.items())}
    return out


def _family_summary(f: dict) -> dict:
    """A family's counts, reported for its synthesised grasps: how many per object and how many succeed."""
    n, syn = f["objects"], _with_rates(f["by_source"])["synthesised"]
    return {"objects": n, "grasps": f["grasps"], "synthesised": syn["grasps"],
            "synthesised_positives": {P: syn[P] for P in LABEL_PROTOCOLS}, "positives": f["positives"],
            "synthesised_per_object": syn["grasps"] / n,
            "synthesised_success": {P: syn[f"success_{P}"] for P in LABEL_PROTOCOLS},
            "positives_per_object": {P: f["positives"][P] / n for P in LABEL_PROTOCOLS}}


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _positives(s: dict, P: str) -> str:
    return f"{s['positives'][P]} ({_pct(s['positive_fraction'][P])})"


def to_markdown(stats: dict) -> str:
    """The summary as three markdown tables: per set, per grasp source, per object family."""
    P0, P1 = LABEL_PROTOCOLS[0], LABEL_PROTOCOLS[-1]
    lines = [f"| set | objects | grasps | positives `{P0}` | positives `{P1}` | `{P1}` positives per object |",
             "|---|---|---|---|---|---|"]
    for name, s in stats["sets"].items():
        lines.append(f"| {name} | {s['objects']} | {s['grasps']} | {_positives(s, P0)} | {_positives(s, P1)} "
                     f"| {s['positives_per_object_mean'][P1]:.0f} |")
    t = stats["total"]
    lines.append(f"| **all** | {t['objects']} | {t['grasps']} | {_positives(t, P0)} | {_positives(t, P1)} | |")
    lines += ["", f"| source | grasps | `{P0}` success | `{P1}` success |", "|---|---|---|---|"]
    for name, b in t["by_source"].items():
        lines.append(f"| {name} | {b['grasps']} | {_pct(b['success_' + P0])} | {_pct(b['success_' + P1])} |")
    lines += ["", f"| family | objects | synthesised grasps per object | synthesised `{P0}` success "
                  f"| synthesised `{P1}` success | `{P1}` positives per object |", "|---|---|---|---|---|---|"]
    for name, f in stats["families"].items():
        lines.append(f"| {name} | {f['objects']} | {f['synthesised_per_object']:.1f} "
                     f"| {_pct(f['synthesised_success'][P0])} | {_pct(f['synthesised_success'][P1])} "
                     f"| {f['positives_per_object'][P1]:.0f} |")
    return "\n".join(lines) + "\n"


def plot_families(stats: dict, path: Path) -> Path:
    """Bar charts per object family: synthesised grasps kept per object, and their success rates."""
    from dexgrasp_system.figures import pyplot, save_figure

    plt = pyplot()
    fams = stats["families"]
    names = list(fams)
    y = np.arange(len(names))
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 0.35 * len(names) + 1.5), sharey=True)
    a0.barh(y, [fams[n]["synthesised_per_object"] for n in names], color="tab:blue")
    a0.set_xlabel("synthesised grasps per object that pass the energy filters")
    a0.set_yticks(y, names)
    a0.invert_yaxis()
    h = 0.4
    for k, (P, c) in enumerate(zip(LABEL_PROTOCOLS, ("tab:red", "tab:green"), strict=True)):
        rates = [fams[n]["synthesised_success"][P] for n in names]
        a1.barh(y + (k - 0.5) * h, [np.nan if r is None else r for r in rates], height=h, color=c, label=P)
    a1.set_xlim(0, 1)
    a1.set_xlabel("sim success of synthesised grasps")
    a1.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08 - 2.0 / (len(names) + 4)), ncol=2)
    fig.suptitle(f"{stats['total']['objects']} objects, {stats['total']['grasps']} grasps")
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.stats", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=None, help=f"dataset root (default {default_root()})")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary here")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the summary tables here")
    ap.add_argument("--plot", type=Path, default=None, help="also draw the per-family figures into this PNG")
    args = ap.parse_args(argv)
    try:
        stats = dataset_stats(args.root)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    text = json.dumps(stats, indent=1)
    if args.json:
        args.json.write_text(text + "\n")
    if args.markdown:
        args.markdown.write_text(to_markdown(stats))
    if args.plot:
        plot_families(stats, args.plot)
    print(text)
    return 1 if stats["corrupt"] else 0


if __name__ == "__main__":
    sys.exit(main())

"""How many clean positives the generators learn, per object and family, by grasp source.

    .venv/bin/python tools/positives_per_family.py [--sets train] [--sources synthesised,jittered,sampled,refined]
                                                   [--markdown bench_results/positives_per_family.md]

Counts the `strict` positives the loader gives for each source (data.loader.GraspDataset: the shards' own
sources, and the sampled / refined / held_jitter files next to them), per object, then the mean and
median per object for each family and for all. Reads labels only: nothing is rendered or simulated.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system.data.loader import LOADER_SOURCES, GraspDataset


def counts(sets: tuple[str, ...], sources: tuple[str, ...], root=None) -> tuple[list[str], np.ndarray]:
    """(object names, (objects, sources) strict positives) over the sets' shards."""
    per = []
    names = None
    for src in sources:
        ds = GraspDataset(root, sets, "strict", sources=(src,))
        names = names or list(ds.object_names)
        if list(ds.object_names) != names:
            raise ValueError("the sources cover different objects")
        per.append([int(ds.object_grasps(n).labels.sum()) for n in names])
    return names, np.array(per).T


def family(name: str) -> str:
    return name.split("_", 1)[1].rsplit("_", 1)[0]


def table(names: list[str], c: np.ndarray, sources: tuple[str, ...]) -> str:
    fams = sorted({family(n) for n in names})
    head = ["family", "objects", *[f"{s} mean" for s in sources], "all mean", "all median", "objects with none"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in [*fams, "all"]:
        rows = np.array([f == "all" or family(n) == f for n in names])
        sub, total = c[rows], c[rows].sum(1)
        lines.append("| " + " | ".join([f, str(int(rows.sum())), *[f"{v:.1f}" for v in sub.mean(0)],
                                        f"{total.mean():.1f}", f"{np.median(total):.0f}",
                                        str(int((total == 0).sum()))]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", default="train")
    ap.add_argument("--sources", default="synthesised,jittered,sampled,refined")
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args(argv)
    sources = tuple(s for s in args.sources.split(",") if s)
    bad = [s for s in sources if s not in LOADER_SOURCES]
    if bad:
        print(f"error: unknown sources {bad}; known: {list(LOADER_SOURCES)}", file=sys.stderr)
        return 2
    names, c = counts(tuple(args.sets.split(",")), sources)
    text = (f"### `strict` positives per object, by source ({args.sets}, {len(names)} objects)\n\n"
            f"`.venv/bin/python tools/positives_per_family.py --sets {args.sets} --sources {','.join(sources)}`\n\n"
            f"{table(names, c, sources)}\n")
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Which held grasps leave room for a table: the object standing as built, on a table at its lowest point.

The dataset's grasps come from a hand-only trial with no table. On a station the object stands on a
table, and the station's GraspSelector drops every grasp whose hand would cut it (planning/grasp_filter.py:
at the grasp with the closing target, halfway along the approach, and at the pre-grasp). This module
applies that same filter to the dataset's positives, with the table the plane z = (lowest vertex) of M,
which is how every object is built and how the station stands it (M's +z up):

  * ``table_clear_mask(obj, grasps_M)``: (N,) bool, True where the hand clears that table everywhere;
  * ``TableClearSource(source)``: a view source (train/data.py) whose labels are the source's AND table-clear,
    so that a generator learns only the positives a station could execute (``train --table-clear``);
  * ``python -m dexgrasp_system.data.table_clear [--sets train] [--sources S,...] [--markdown FILE]
    [--json FILE]``: how many positives per object family clear the table.

The pre-grasp retreat and the table clearance are the station's own (controllers/ik.yaml); the closing
target is the `strict` protocol's, as the station closes.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import functools
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from dexgrasp_system.grasp.representation import P_SLICE

PROTOCOL = "strict"  # the closing the station executes


@functools.lru_cache(maxsize=1)
def _table_filter():
    """The station's filter against the plane z = 0 (built once: it poses the hand's surface samples)."""
    from dexgrasp_system.planning.grasp_filter import TableFilter
    from dexgrasp_system.planning.ik_config import load_ik_config
    from dexgrasp_system.sim.protocol import load_protocol

    ik = load_ik_config()
    return TableFilter((0.0, 0.0, 1.0, 0.0), ik.pregrasp_retreat_m, load_protocol(PROTOCOL).closing_targets,
                       ik.table_clearance_m)


def table_clear_mask(obj, grasps_M) -> np.ndarray:
    """(N,) bool for grasps (N, 25) in M of ``obj`` (an ObjectModel): does the hand clear the table at the
    object's base (z = the mesh's lowest vertex in M) at the grasp, along the approach and at the pre-grasp?"""
    g = np.asarray(grasps_M, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 25:
        raise ValueError(f"grasps_M must have shape (N, 25), got {g.shape}")
    if not len(g):
        return np.zeros(0, bool)
    g = g.copy()
    g[:, P_SLICE.start + 2] -= float(obj.mesh.bounds[0][2])  # the base moved to z = 0, the filter's plane
    return _table_filter().check(g).keep


class TableClearSource:
    """A view source whose positives are the wrapped source's that clear the table (module docstring).

    ``object_grasps(o)`` returns the source's ObjectGrasps with ``labels`` = labels AND table-clear
    (computed once per object, on its positives only); everything else is the source's own."""

    def __init__(self, source):
        self._source = source
        self._cache: dict[str, object] = {}

    def __getattr__(self, name):  # object_names, cloud, grasps_in_O, root, sources, ...
        return getattr(self._source, name)

    def object_grasps(self, key):
        og = self._source.object_grasps(key)
        if og.name not in self._cache:
            from dexgrasp_system.objects.build import build_object

            labels = np.asarray(og.labels, bool).copy()
            if labels.any():
                labels[labels] = table_clear_mask(build_object(og.spec), og.grasps_M[labels])
            self._cache[og.name] = dc.replace(og, labels=labels)
        return self._cache[og.name]


def family_counts(source) -> dict[str, dict]:
    """Per family: {objects, positives, clear, objects_without_clear} over the source's objects."""
    wrapped = TableClearSource(source)
    out: dict[str, dict] = defaultdict(lambda: {"objects": 0, "positives": 0, "clear": 0, "objects_without_clear": 0})
    for name in source.object_names:
        og, clear = source.object_grasps(name), wrapped.object_grasps(name)
        f = out[og.spec.family]
        n_pos, n_clear = int(np.sum(og.labels)), int(np.sum(clear.labels))
        f["objects"] += 1
        f["positives"] += n_pos
        f["clear"] += n_clear
        f["objects_without_clear"] += int(n_clear == 0)
    return dict(sorted(out.items()))


def to_markdown(counts: dict[str, dict], command: str) -> str:
    lines = ["### Held grasps that leave room for a table", "", f"`{command}`", "",
             "| family | objects | strict positives | clear of the table | % | per object | objects with none |",
             "|---|---|---|---|---|---|---|"]
    tot = {k: sum(c[k] for c in counts.values()) for k in ("objects", "positives", "clear", "objects_without_clear")}
    for fam, c in [*counts.items(), ("all", tot)]:
        pct = 100 * c["clear"] / c["positives"] if c["positives"] else 0.0
        lines.append(f"| {fam} | {c['objects']} | {c['positives']} | {c['clear']} | {pct:.1f} | "
                     f"{c['clear'] / max(c['objects'], 1):.1f} | {c['objects_without_clear']} |")
    lines += ["", "A positive is clear when the station's table filter (planning/grasp_filter.py: the hand at the "
              "grasp with the strict closing target, halfway along the approach and at the pre-grasp, the retreat "
              "and clearance of controllers/ik.yaml) keeps it with the table at the object's base, z = its lowest "
              "vertex in M.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.table_clear", description=__doc__.split("\n")[0])
    p.add_argument("--sets", default="train", help="comma-separated object sets (default: %(default)s)")
    p.add_argument("--data", type=Path, default=None, help="dataset root (default: the committed data/grasps)")
    p.add_argument("--sources", default=None,
                   help="comma-separated grasp sources (default: the shards' own; e.g. synthesised,jittered,sampled,"
                        "refined for what train --generator-sources reads)")
    p.add_argument("--markdown", type=Path, default=None, help="write the table here")
    p.add_argument("--json", type=Path, default=None, help="write the counts here")
    args = p.parse_args(argv)
    from dexgrasp_system.data.loader import GraspDataset

    try:
        sources = tuple(s for s in args.sources.split(",") if s) if args.sources else None
        source = GraspDataset(args.data, tuple(s for s in args.sets.split(",") if s), PROTOCOL, sources=sources)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    counts = family_counts(source)
    command = "python -m dexgrasp_system.data.table_clear " + " ".join(argv if argv is not None else sys.argv[1:])
    md = to_markdown(counts, command.strip())
    print(md)
    if args.markdown:
        args.markdown.write_text(md)
    if args.json:
        args.json.write_text(json.dumps({"sets": args.sets, "protocol": PROTOCOL, "families": counts}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

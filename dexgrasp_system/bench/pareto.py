"""Quality against time, from one ``bench grasps`` run: the Pareto table and plot of issue 16.

For every method of the run, the grasp success on the unseen sets (``test`` and ``egad_like``, the mean of
the sets' rates) under each protocol, against the milliseconds the same planner takes for 200 grasps. The
times are measured in the same run, after the grasps are judged: one fixed cloud (a view of the first
object), a warm planner (``GraspPlanner.warm_up``), one torch thread, the median of ``repeats`` plans.
A method is on the front of a protocol when no other method of the run is at least as fast and at least as
good with one of the two strictly better.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dexgrasp_system.bench.plots import pyplot, save_figure

UNSEEN = ("test", "egad_like")
NUM_GRASPS = 200


def time_methods(planners, methods, p_OP, repeats: int = 3, num_grasps: int = NUM_GRASPS) -> dict[str, dict]:
    """{method: {"ms_200": median total ms, "stages": {stage: median ms}}} on the cloud p_OP (N, 3) in O.
    ``planners(method) -> (GraspPlanner, base method name)`` gives each method its planner (its overrides)."""
    if int(repeats) < 1:
        raise ValueError(f"repeats={repeats} must be >= 1")
    torch.set_num_threads(1)
    out = {}
    for m in methods:
        planner, base = planners(m)
        planner.warm_up(base)
        runs = []
        for r in range(int(repeats)):
            t0 = time.perf_counter()
            res = planner.plan(p_OP, num_grasps, base, seed=r)
            runs.append((1e3 * (time.perf_counter() - t0), res.timings_ms))
        stages = {k: float(np.median([t[k] for _, t in runs])) for k in runs[0][1]}
        out[m] = {"ms_200": float(np.median([ms for ms, _ in runs])), "stages": stages}
    return out


def unseen_success(rows: list[dict], method: str, protocol: str) -> float | None:
    """The mean of a method's success rates (fractions) over the UNSEEN sets it has rows for; None if none."""
    vals = [r["success_rate"] for r in rows if r["method"] == method and r["protocol"] == protocol
            and r["set"] in UNSEEN and r.get("success_rate") is not None]
    return float(np.mean(vals)) if vals else None


def front(points: dict[str, tuple[float, float]]) -> set[str]:
    """The names of the non-dominated (ms, success) points: lower ms and higher success are better."""
    keep = set()
    for a, (ta, sa) in points.items():
        dominated = any(tb <= ta and sb >= sa and (tb < ta or sb > sa) for b, (tb, sb) in points.items() if b != a)
        if not dominated:
            keep.add(a)
    return keep


def pareto_rows(rows: list[dict], times: dict[str, dict], protocols=("strict", "dexdiffuser")) -> list[dict]:
    """One row per (method, protocol) with a time and an unseen success: ``success_rate`` (a fraction),
    ``ms_200`` and ``on_front``."""
    out = []
    for p in protocols:
        pts = {m: (t["ms_200"], s) for m, t in times.items()
               if (s := unseen_success(rows, m, p)) is not None}
        best = front(pts)
        out += [{"protocol": p, "method": m, "set": "+".join(UNSEEN), "success_rate": s, "ms_200": t,
                 "on_front": m in best} for m, (t, s) in pts.items()]
    return out


def pareto_table(prows: list[dict]) -> str:
    """Markdown: one line per method, its unseen success per protocol and its ms for 200 grasps, fastest first;
    a * marks the methods on a protocol's front."""
    protocols = list(dict.fromkeys(r["protocol"] for r in prows))
    by = {(r["method"], r["protocol"]): r for r in prows}
    ms_of = {r["method"]: r["ms_200"] for r in prows}
    methods = sorted(ms_of, key=ms_of.get)
    head = ["method", "ms for 200 grasps", *(f"{p} % (test + egad_like)" for p in protocols)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods:
        cells = []
        for p in protocols:
            r = by.get((m, p))
            cells.append("–" if r is None else f"{100 * r['success_rate']:.1f}{' *' if r['on_front'] else ''}")
        lines.append("| " + " | ".join([m, f"{ms_of[m]:.0f}", *cells]) + " |")
    return "\n".join(lines) + "\n\n\\* on that protocol's Pareto front (no method of the run is as fast and as good)."


# Label offsets (points) tried in turn, with the alignment that keeps the text on that side of its marker:
# right-above, right-below, left-above, left-below, then a line and two lines farther up or down.
_LABEL_OFFSETS = [(dx, dy) for dy in (3, -3, 12, -12, 21, -21, 30, -30) for dx in (5, -5)]
_MARKER_PX = 4.0  # half the side of a scatter marker's box in display pixels (default size 36 pt^2 at 100 dpi)


def place_labels(ax, points: list[tuple[float, float, str]]) -> list:
    """Annotate each (x, y, text) of ``points`` in data coordinates with the first offset of ``_LABEL_OFFSETS``
    whose text box overlaps no label placed so far and no other marker, and stays inside the axes; where every
    offset collides, the one with the least overlap; a label moved off its marker gets a leader line to it.
    Labels are placed top to bottom (then left to right).
    Returns the annotations in the order of ``points``."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    to_px = ax.transData.transform
    markers = [to_px((x, y)) for x, y, _ in points]
    frame = ax.get_window_extent(renderer)
    placed_boxes, out = [], [None] * len(points)

    def overlap(a, b) -> float:
        w = min(a.x1, b.x1) - max(a.x0, b.x0)
        h = min(a.y1, b.y1) - max(a.y0, b.y0)
        return max(w, 0.0) * max(h, 0.0)

    for i in sorted(range(len(points)), key=lambda k: (-points[k][1], points[k][0])):
        x, y, text = points[i]
        best = None
        for dx, dy in _LABEL_OFFSETS:
            ann = ax.annotate(text, (x, y), fontsize=7, xytext=(dx, dy), textcoords="offset points",
                              ha="left" if dx > 0 else "right", va="bottom" if dy > 0 else "top")
            box = ann.get_window_extent(renderer)
            cost = sum(overlap(box, b) for b in placed_boxes)
            cost += sum(overlap(box, type(box).from_extents(mx - _MARKER_PX, my - _MARKER_PX, mx + _MARKER_PX,
                                                            my + _MARKER_PX))
                        for j, (mx, my) in enumerate(markers) if j != i)
            outside = box.width * box.height - overlap(box, frame)
            cost += 10.0 * outside
            if best is None or cost < best[0]:
                if best is not None:
                    best[1].remove()
                best = (cost, ann, box, (dx, dy))
            else:
                ann.remove()
            if cost == 0.0:
                break
        placed_boxes.append(best[2])
        out[i] = best[1]
        dx, dy = best[3]
        if abs(dy) > 3:  # moved off its marker: a leader line from the text's corner to it
            ax.annotate("", (x, y), xytext=(dx, dy), textcoords="offset points",
                        arrowprops={"arrowstyle": "-", "color": "0.6", "lw": 0.6, "shrinkA": 0, "shrinkB": 3})
    return out


def plot_pareto(prows: list[dict], path: str | Path) -> Path:
    """Unseen success (%) against ms for 200 grasps (log scale), one panel per protocol, the front joined;
    every point labelled with its method, the labels kept apart (``place_labels``)."""
    from matplotlib.ticker import NullFormatter

    plt = pyplot()
    protocols = list(dict.fromkeys(r["protocol"] for r in prows))
    fig, axes = plt.subplots(1, max(len(protocols), 1), figsize=(6.5 * max(len(protocols), 1), 4.8), squeeze=False)
    for ax, p in zip(axes[0], protocols, strict=True):
        mine = [r for r in prows if r["protocol"] == p]
        for r in mine:
            ax.scatter(r["ms_200"], 100 * r["success_rate"], color="tab:red" if r["on_front"] else "tab:gray",
                       zorder=3)
        f = sorted((r["ms_200"], 100 * r["success_rate"]) for r in mine if r["on_front"])
        if f:
            ax.step([x for x, _ in f], [y for _, y in f], where="post", color="tab:red", alpha=0.6)
        ax.set_xscale("log")
        ax.margins(x=0.25, y=0.12)  # room for the labels of the outermost points
        ax.xaxis.set_minor_formatter(NullFormatter())  # (the minor labels of a short decade overlap)
        ax.set_xlabel("planner ms for 200 grasps (one thread)")
        ax.set_ylabel("grasp success on test + egad_like (%)")
        ax.set_title(f"protocol {p}")
        ax.grid(alpha=0.3)
    fig.suptitle("bench grasps: quality against planning time (red: the Pareto front)")
    fig.tight_layout()
    for ax, p in zip(axes[0], protocols, strict=True):  # after the layout, so that the pixel boxes are final
        ax.set_autoscale_on(False)
        place_labels(ax, [(r["ms_200"], 100 * r["success_rate"], r["method"]) for r in prows if r["protocol"] == p])
    return save_figure(fig, path)


def _same_draw(a: dict, b: dict) -> bool:
    """Whether two reports' ``inputs`` say they planned on the same objects, views and grasps per view."""
    ia, ib = a.get("inputs"), b.get("inputs")
    keys = ("objects", "views", "grasps_per_view")
    return ia is not None and ib is not None and all(ia.get(k) == ib.get(k) for k in keys)


def weight_differences(reports: list[dict]) -> list[str]:
    """The checkpoint files whose sha256 differs between reports that record them (``inputs.weights_sha256``):
    a merged table then mixes those models' versions, which its reader must be told."""
    seen: dict[str, set] = {}
    for rep in reports:
        for f, h in (rep.get("inputs") or {}).get("weights_sha256", {}).items():
            seen.setdefault(f, set()).add(h)
    return sorted(f for f, hs in seen.items() if len(hs) > 1)


@dataclass(frozen=True)
class Merged:
    """What ``merge_runs`` gives: the rows and times as one run would give them, and what tied the runs."""

    rows: list[dict]
    times: dict[str, dict]  # {method: {"ms_200": ms}}
    shared: list[str]  # methods that two or more reports have (their rows agreed exactly): the anchors
    same_inputs: bool  # whether two reports record the same inputs (objects in order, views, grasps per view)


def merge_runs(reports: list[dict]) -> Merged:
    """The grasp rows and the ``{method: {"ms_200": ms}}`` times of several ``bench grasps`` reports run on the
    same objects and views, as one run would give them. Runs are deterministic for a given object list and
    weights, so every (protocol, set, method) that two runs share must have the same ``num_grasps`` and
    ``success_rate``; a ValueError names the first row that differs. The reports must be tied into one group,
    a pair at a time: by such a shared method (an anchor, e.g. ``dexs-bps`` in each) or by the same ``inputs``
    (objects in order, views, grasps per view; bench grasps records them); a ValueError names a report outside
    report 0's group. A method's time is from the first run that has it (its own run's warm planner, one
    thread), and the anchors and whether inputs tied any two runs."""
    if len(reports) < 2:
        raise ValueError("merge_runs needs at least two bench grasps reports")
    seen: dict[tuple, tuple] = {}
    rows, times, shared, same_inputs = [], {}, set(), False
    group = list(range(len(reports)))  # union-find over the ties: every report must end in one group

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    def tie(i: int, j: int) -> None:
        group[root(i)] = root(j)

    for k, rep in enumerate(reports):
        for r in rep["rows"]:
            key = (r["protocol"], r["set"], r["method"])
            val = (r.get("num_grasps"), r.get("success_rate"))
            if key in seen:
                if seen[key][0] != val:
                    raise ValueError(f"report {k} and report {seen[key][1]} disagree on {key}: {val} against "
                                     f"{seen[key][0]}: not the same objects, views or weights")
                tie(k, seen[key][1])
                shared.add(r["method"])
                continue
            seen[key] = (val, k)
            rows.append(r)
            if r.get("ms_200") is not None:
                times.setdefault(r["method"], {"ms_200": float(r["ms_200"])})
    for k, rep in enumerate(reports):
        for j in range(k):
            if _same_draw(rep, reports[j]):
                tie(k, j)
                same_inputs = True
    untied = [k for k in range(len(reports)) if root(k) != root(0)]
    if untied:
        raise ValueError(f"report {untied[0]} shares no method with report 0 or those tied to it, and records no "
                         "inputs (objects, views, grasps per view) that match theirs, so nothing shows it ran on the "
                         "same objects and views")
    return Merged(rows, times, sorted(shared), same_inputs)


def main(argv=None) -> int:
    """``python -m dexgrasp_system.bench.pareto A.json B.json ... --out STEM``: one Pareto table and plot of
    several bench grasps reports on the same objects (merge_runs); writes STEM.md and STEM.png."""
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.bench.pareto", description=main.__doc__)
    ap.add_argument("reports", nargs="+", help="bench grasps JSON reports")
    ap.add_argument("--out", required=True, help="output stem (STEM.md, STEM.png)")
    ap.add_argument("--without", action="append", default=[], metavar="REPORT:METHOD",
                    help="leave a method's rows of one report out (e.g. a row superseded by a rerun with newer "
                         "weights in another report); repeatable")
    args = ap.parse_args(argv)
    try:
        reports = [json.loads(Path(p).read_text()) for p in args.reports]
        left_out = []
        for w in args.without:
            path, _, method = w.rpartition(":")
            if path not in args.reports:
                raise ValueError(f"--without {w!r}: {path!r} is not one of the reports")
            rep = reports[args.reports.index(path)]
            if not any(r["method"] == method for r in rep["rows"]):
                raise ValueError(f"--without {w!r}: {path} has no rows of {method!r}")
            rep["rows"] = [r for r in rep["rows"] if r["method"] != method]
            left_out.append(f"{method} of `{path}`")
        merged = merge_runs(reports)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    from dexgrasp_system.bench.grasps import wide_table  # (grasps imports this module)

    prows = pareto_rows(merged.rows, merged.times)
    out = Path(args.out)
    runs = "; ".join(f"`{p}` at `{r.get('git_commit')}`" for p, r in zip(args.reports, reports, strict=True))
    ties = []
    if merged.shared:
        ties.append(f"shared rows agree exactly ({', '.join(merged.shared)})")
    if merged.same_inputs:
        ties.append("runs that record their inputs list the same objects, views and grasps per view")
    differ = weight_differences(reports)
    weights = (f" Checkpoints that differ between the runs: {', '.join(differ)}; a method's row is from its own "
               "run's." if differ else "")
    if left_out:
        weights += f" Left out (--without): {', '.join(left_out)}."
    cmd = " ".join(["python -m dexgrasp_system.bench.pareto", *(sys.argv[1:] if argv is None else argv)])
    tied = "; ".join(ties)
    text = (f"### Quality against time, merged\n\n`{cmd}`: {runs}. {tied[:1].upper() + tied[1:]}, so the runs "
            f"drew the same objects and views; each method's ms are from its own run.{weights}\n\n"
            f"{pareto_table(prows)}\n\nEvery merged row (success %):\n\n{wide_table(merged.rows)}\n")
    out.with_suffix(".md").write_text(text)
    plot_pareto(prows, out.with_suffix(".png"))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

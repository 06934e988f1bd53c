"""Quality against time, from one ``bench grasps`` run: the Pareto table and plot of issue 16.

For every method of the run, the grasp success on the unseen sets (``test`` and ``egad_like``, the mean of
the sets' rates) under each protocol, against the milliseconds the same planner takes for 200 grasps. The
times are measured in the same run, after the grasps are judged: one fixed cloud (a view of the first
object), a warm planner (``GraspPlanner.warm_up``), one torch thread, the median of ``repeats`` plans.
A method is on the front of a protocol when no other method of the run is at least as fast and at least as
good with one of the two strictly better.
"""

from __future__ import annotations

import math
import time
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


def plot_pareto(prows: list[dict], path: str | Path) -> Path:
    """Unseen success (%) against ms for 200 grasps (log scale), one panel per protocol, the front joined."""
    from matplotlib.ticker import NullFormatter

    plt = pyplot()
    protocols = list(dict.fromkeys(r["protocol"] for r in prows))
    fig, axes = plt.subplots(1, max(len(protocols), 1), figsize=(6.5 * max(len(protocols), 1), 4.8), squeeze=False)
    for ax, p in zip(axes[0], protocols, strict=True):
        mine = [r for r in prows if r["protocol"] == p]
        y_span = max(100 * r["success_rate"] for r in mine) - min(100 * r["success_rate"] for r in mine) or 1.0
        placed = []  # (log10 ms, %) of the labels so far: a label near one moves down a line, not on top of it
        for r in mine:
            x, y = r["ms_200"], 100 * r["success_rate"]
            ax.scatter(x, y, color="tab:red" if r["on_front"] else "tab:gray", zorder=3)
            near = sum(abs(math.log10(x) - a) < 0.15 and abs(y - b) < 0.04 * y_span for a, b in placed)
            placed.append((math.log10(x), y))
            ax.annotate(r["method"], (x, y), fontsize=7, xytext=(4, 3 - 9 * near), textcoords="offset points")
        f = sorted((r["ms_200"], 100 * r["success_rate"]) for r in mine if r["on_front"])
        if f:
            ax.step([x for x, _ in f], [y for _, y in f], where="post", color="tab:red", alpha=0.6)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # (the minor labels of a short decade overlap)
        ax.set_xlabel("planner ms for 200 grasps (one thread)")
        ax.set_ylabel("grasp success on test + egad_like (%)")
        ax.set_title(f"protocol {p}")
        ax.grid(alpha=0.3)
    fig.suptitle("bench grasps: quality against planning time (red: the Pareto front)")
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


def merge_runs(reports: list[dict]) -> tuple[list[dict], dict[str, dict]]:
    """The grasp rows and the ``{method: {"ms_200": ms}}`` times of several ``bench grasps`` reports run on the
    same objects and views, as one run would give them. Runs are deterministic for a given object list and
    weights, so every (protocol, set, method) that two runs share must have the same ``num_grasps`` and
    ``success_rate``; a ValueError names the first row that differs. The reports must be tied into one group,
    a pair at a time: by such a shared method (an anchor, e.g. ``dexs-bps`` in each) or by the same ``inputs``
    (objects in order, views, grasps per view; bench grasps records them); a ValueError names a report outside
    report 0's group. A method's time is from the first run that has it (its own run's warm planner, one
    thread)."""
    if len(reports) < 2:
        raise ValueError("merge_runs needs at least two bench grasps reports")
    seen: dict[tuple, tuple] = {}
    rows, times = [], {}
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
                continue
            seen[key] = (val, k)
            rows.append(r)
            if r.get("ms_200") is not None:
                times.setdefault(r["method"], {"ms_200": float(r["ms_200"])})
    for k, rep in enumerate(reports):
        for j in range(k):
            if _same_draw(rep, reports[j]):
                tie(k, j)
    untied = [k for k in range(len(reports)) if root(k) != root(0)]
    if untied:
        raise ValueError(f"report {untied[0]} shares no method with report 0 or those tied to it, and records no "
                         "inputs (objects, views, grasps per view) that match theirs, so nothing shows it ran on the "
                         "same objects and views")
    return rows, times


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
        rows, times = merge_runs(reports)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    from dexgrasp_system.bench.grasps import wide_table  # (grasps imports this module)

    prows = pareto_rows(rows, times)
    out = Path(args.out)
    runs = "; ".join(f"`{p}` at `{r.get('git_commit')}`" for p, r in zip(args.reports, reports, strict=True))
    methods = [{r["method"] for r in rep["rows"]} for rep in reports]
    shared = sorted({m for i, a in enumerate(methods) for b in methods[i + 1:] for m in a & b})
    ties = []
    if shared:
        ties.append(f"shared rows agree exactly ({', '.join(shared)})")
    if any(_same_draw(a, b) for i, a in enumerate(reports) for b in reports[i + 1:]):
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
            f"{pareto_table(prows)}\n\nEvery merged row (success %):\n\n{wide_table(rows)}\n")
    out.with_suffix(".md").write_text(text)
    plot_pareto(prows, out.with_suffix(".png"))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Figures of the bench reports: success per object and method (``station``); per set, protocol and
method (``grasps``); samples against their training positives (``fidelity``). The suites draw them next
to their JSON; this module also redraws them from reports already written:

    python -m dexgrasp_system.bench.plots bench_results/station.json bench_results/grasps.json

A figure goes next to its report, with the same name and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system.figures import pyplot, save_figure


def _grouped_bars(ax, groups: list[str], series: dict[str, list[float]], ylabel: str,
                  colors: dict[str, str] | None = None) -> None:
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(series))
    for k, (name, values) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, label=name,
               color=(colors or {}).get(name))
    ax.set_xticks(x, groups, rotation=30, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 100)
    ax.grid(axis="y", alpha=0.3)


def plot_station(trials: list[dict], path: str | Path) -> Path:
    """Success (%) per object and method over a ``station`` report's rows (one per trial), plus the average."""
    plt = pyplot()
    methods = list(dict.fromkeys(t["method"] for t in trials))
    objects = list(dict.fromkeys(t["object"] for t in trials))
    series = {}
    for m in methods:
        mine = [t for t in trials if t["method"] == m]
        per = [100 * np.mean([bool(t["success"]) for t in mine if t["object"] == o] or [np.nan]) for o in objects]
        series[f"{m} ({100 * np.mean([bool(t['success']) for t in mine]):.0f}%)"] = per + [
            100 * np.mean([bool(t["success"]) for t in mine])]
    yaws = sorted({t["yaw_deg"] for t in trials})
    fig, ax = plt.subplots(figsize=(max(8, 1.1 * (len(objects) + 1)), 4.6))
    _grouped_bars(ax, [*objects, "average"], series, "pick-and-rotate success (%)")
    ax.set_title(f"bench station: {len(objects)} objects x {len(yaws)} yaw(s), one trial each")
    # Beside the axes, not over them: most bars reach 100 %.
    ax.legend(fontsize=8, bbox_to_anchor=(1.01, 1.0), loc="upper left")
    return save_figure(fig, path)


def plot_grasps(rows: list[dict], path: str | Path) -> Path:
    """Success (%) per set and protocol (one panel each protocol) for every method of a ``grasps`` report
    (DESIGN's rows: one per protocol, set and method)."""
    plt = pyplot()
    rows = [r for r in rows if r.get("success_rate") is not None]
    protocols = list(dict.fromkeys(r["protocol"] for r in rows))
    sets = list(dict.fromkeys(r["set"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by = {(r["protocol"], r["set"], r["method"]): r["success_rate"] for r in rows}
    fig, axes = plt.subplots(1, max(len(protocols), 1), figsize=(max(8, 0.7 * len(methods)) * len(protocols) / 1.4,
                                                                  4.8), squeeze=False)
    for ax, p in zip(axes[0], protocols, strict=True):
        series = {s: [100 * by.get((p, s, m), np.nan) for m in methods] for s in sets}
        _grouped_bars(ax, methods, series, f"grasp success under `{p}` (%)")
        ax.set_title(f"protocol {p}")
    axes[0, -1].legend(title="set", fontsize=8, bbox_to_anchor=(1.01, 1.0), loc="upper left")
    fig.suptitle("bench grasps: simulated grasp success per method, set and protocol")
    return save_figure(fig, path)


def plot_fidelity(rows: list[dict], path: str | Path) -> Path:
    """Per training object: the samples' strict success beside the positives' own (%), and how far both sit
    from the nearest positive (cm), for every method of a ``fidelity`` report."""
    plt = pyplot()
    per = [r for r in rows if r.get("object") != "all"]
    objects = list(dict.fromkeys(r["object"] for r in per))
    methods = list(dict.fromkeys(r["method"] for r in per))
    first = {r["object"]: r for r in per}
    by = {(r["method"], r["object"]): r for r in per}
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(max(10, 1.6 * len(objects)), 5.8))
    positives = "positives (re-simulated)"
    colors = {positives: "0.6"} | {m: f"C{k}" for k, m in enumerate(methods)}  # one colour per method, both panels
    series = {positives: [100 * first[o]["positives_strict_success_rate"] for o in objects]}
    series |= {m: [100 * by[m, o]["strict_success_rate"] for o in objects] for m in methods}
    _grouped_bars(ax1, objects, series, "strict success (%)", colors)
    ax1.set_ylim(0, 105)
    ax1.set_title("samples against their own training positives")
    ax1.legend(fontsize=8, ncol=_legend_columns([positives, *methods], 3), loc="upper center",
               bbox_to_anchor=(0.5, -0.48))
    x = np.arange(len(objects))
    ax2.plot(x, [first[o]["positives_nn_cm"] for o in objects], "k--o", label="distinct positives, leave-one-out")
    for m in methods:
        ax2.plot(x, [by[m, o]["nearest_positive_cm"] for o in objects], "-o", color=colors[m], label=f"{m} samples")
    ax2.set_xticks(x, objects, rotation=30, ha="right")
    ax2.set_ylabel("median distance to nearest positive (cm)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, ncol=_legend_columns([f"{m} samples" for m in methods], 2), loc="upper center",
               bbox_to_anchor=(0.5, -0.48))
    ax2.set_title("how far from the data (and how sparse the data is)")
    fig.suptitle("bench fidelity: does the generator reproduce its training data?")
    return save_figure(fig, path)


def _legend_columns(labels: list[str], most: int, width_chars: int = 60) -> int:
    """Legend columns under a panel: as many as fit about width_chars characters of labels side by side (at most
    ``most``), so that long method names (METHOD@KEY=VALUE) stack instead of running off the figure."""
    return max(1, min(most, width_chars // max(1, max(map(len, labels)))))


def plot_faults(rows: list[dict], path: str | Path) -> Path:
    """Per fault: the largest command step (fraction of the velocity limit per period, Panda and Allegro),
    the bar's colour the outcome, with the velocity limit drawn at 1."""
    plt = pyplot()
    names = [r["fault"] for r in rows]
    outcome_color = {"success": "tab:green", "controller error": "tab:orange"}
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(rows) + 1.6))
    for arm, dy, hatch in (("panda", -0.2, ""), ("allegro", 0.2, "//")):
        ax.barh(y + dy, [r.get(f"max_step_ratio_{arm}") or 0.0 for r in rows], height=0.38, hatch=hatch,
                color=[outcome_color.get(r["outcome"], "tab:red") for r in rows], edgecolor="k", linewidth=0.4,
                label=f"{arm} (hatched)" if hatch else arm)
    for k, r in enumerate(rows):
        if not (r.get("max_step_ratio_panda") or r.get("max_step_ratio_allegro")):
            ax.text(0.01, k, f"no motion: {r['outcome']} before the arm moved", va="center", fontsize=7)
    ax.axvline(1.0, color="k", ls="--", lw=1)
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.15)
    ax.set_xlabel("largest command step / (velocity limit x command period)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in (*outcome_color.values(), "tab:red")]
    ax.legend(handles, [*outcome_color, "other outcome"], fontsize=8, loc="lower right")
    ax.set_title("bench faults: outcome and command smoothness per fault on the robot link\n"
                 "(upper bar Panda, lower hatched bar Allegro)", fontsize=10)
    return save_figure(fig, path)


def plot_speedups(rows: list[dict], path: str | Path) -> Path:
    """Median planning ms per variant, one group per method, of a ``speedups`` report (log scale); hatched bars
    gave different grasps from fp32."""
    plt = pyplot()
    ok = [r for r in rows if r.get("median_ms") is not None]
    methods = list(dict.fromkeys(r["method"] for r in ok))
    variants = list(dict.fromkeys(r["variant"] for r in ok))
    fig, ax = plt.subplots(figsize=(max(6, 2.2 * len(methods)), 4.2))
    x, width = np.arange(len(methods)), 0.8 / max(1, len(variants))
    for k, v in enumerate(variants):
        mine = {r["method"]: r for r in ok if r["variant"] == v}
        for i, m in enumerate(methods):
            if m in mine:
                r = mine[m]
                ax.bar(x[i] + (k - (len(variants) - 1) / 2) * width, r["median_ms"], width, color=f"C{k}",
                       hatch=None if r.get("same_grasps") else "//", label=v)
    ax.set_xticks(x, methods)
    ax.set_yscale("log")
    ax.set_ylabel("median ms for 200 grasps (log)")
    ax.set_title("bench speedups (hatched: not the same grasps as fp32)")
    ax.grid(axis="y", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    seen = dict(zip(labels, handles, strict=True))
    ax.legend(seen.values(), seen.keys(), fontsize=8)
    return save_figure(fig, path)


PLOTTERS = {"station": plot_station, "grasps": plot_grasps, "fidelity": plot_fidelity, "faults": plot_faults,
            "speedups": plot_speedups}


def plot_report(json_path: str | Path) -> Path:
    """Draws the figure of one report file next to it; ValueError for a suite without a figure."""
    json_path = Path(json_path)
    report = json.loads(json_path.read_text())
    suite = report.get("suite")
    if suite not in PLOTTERS:
        raise ValueError(f"'{json_path}': suite {suite!r} has no figure; these do: {', '.join(PLOTTERS)}")
    if not report.get("rows"):
        raise ValueError(f"'{json_path}' has no rows to draw")
    return PLOTTERS[suite](report["rows"], json_path.with_suffix(".png"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.bench.plots", description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", help="bench report JSON files (station, grasps)")
    args = ap.parse_args(argv)
    for r in args.reports:
        try:
            print(plot_report(r))
        except (OSError, ValueError, KeyError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``bench paired``: two or more ``bench grasps`` runs compared object by object, on the objects they share.

A difference of a few points between two methods over 169 objects is within chance unless the same objects
are compared: every object has its own difficulty, and that variation cancels when each method's successes
are subtracted object by object. ``bench grasps`` keeps, beside its report, one line per (object, method) in
``<stem>_objects.jsonl`` (``object_rows``: the grasps, the successes under each protocol and the mean max
penetration). This suite reads such files and reports, for every method against the first (the baseline):
the successes it gains or loses on the objects both ran, the standard error of that sum from the
per-object differences (sd x sqrt(objects)), and on how many objects it did better and worse.

    python -m dexgrasp_system.bench paired --runs A_objects.jsonl#dexs-bps-ddpms,B_objects.jsonl --json OUT.json

Each entry of ``--runs`` is a file, or ``FILE#METHOD`` for one of its methods; the first method named is
the baseline. A method that appears in two files is labelled ``<file stem>:<method>``. Runs on different
views or grasps per object cannot be paired (an error); runs with other weights can, and are. A ``bench
fidelity`` JSON report pairs too, with another one: its per-object rows, as set ``fidelity``, `strict` only.
The per-object files of runs made before this suite existed come from their kept ``.partial.jsonl``
checkpoints: ``python -m dexgrasp_system.bench.paired convert RUN.partial.jsonl OUT_objects.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from dexgrasp_system.atomic import atomic_write_text
from dexgrasp_system.bench.common import PROTOCOLS, RESULTS_DIR, git_commit, write_report
from dexgrasp_system.bench.pareto import UNSEEN
from dexgrasp_system.sim import metrics

COMBINED = "+".join(UNSEEN)  # the pooled set the issues' goals are stated on


def objects_path(json_path: str | Path) -> Path:
    """Where ``bench grasps`` writing ``json_path`` keeps its per-object lines."""
    jp = Path(json_path)
    return jp.with_name(f"{jp.stem}_objects.jsonl")


def object_rows(per_object: list[tuple[str, str, dict]], methods: tuple[str, ...]) -> list[dict]:
    """One row per (set, object, method) that planned: ``num_grasps``, the successes under each protocol
    (``strict``, ``dexdiffuser``, counts) and ``max_penetration_cm`` (the mean over its grasps of the deepest
    hand point inside the object). ``per_object``: (set, object name, bench.grasps.evaluate_object's result)."""
    rows = []
    for s, name, result in per_object:
        for m in methods:
            r = result.get(m)
            if r is None or "error" in r:
                continue
            pen = np.asarray(r["penetration_m"], float)
            rows.append({"set": s, "object": name, "method": m, "num_grasps": int(len(pen)),
                         **{p: int(np.sum(r["success"][p])) for p in PROTOCOLS},
                         "max_penetration_cm": metrics.mean_max_penetration_cm(pen) if len(pen) else None})
    return rows


def write_objects(path: str | Path, rows: list[dict], inputs: dict) -> Path:
    """A header line ({"inputs", "git_commit"}) then one JSON line per row, written atomically."""
    lines = [json.dumps({"inputs": inputs, "git_commit": git_commit()})] + [json.dumps(r) for r in rows]
    atomic_write_text(Path(path), "\n".join(lines) + "\n")
    return Path(path)


def fidelity_rows(report: dict) -> tuple[dict, list[dict]]:
    """(inputs, per-object rows) of a ``bench fidelity`` report: its per-object rows (not the "all" rows), as set
    ``fidelity`` (its `train` objects and their dataset views), judged under `strict` only."""
    rows = [{"set": "fidelity", "object": r["object"], "method": r["method"], "num_grasps": int(r["num_grasps"]),
             "strict": round(r["strict_success_rate"] * r["num_grasps"]), "dexdiffuser": None}
            for r in report["rows"] if r.get("object") != "all" and r.get("strict_success_rate") is not None]
    return {"suite": "fidelity", "views": None, "grasps_per_view": None}, rows


def read_objects(path: str | Path) -> tuple[dict, list[dict]]:
    """(inputs, rows) of a per-object file, or of a ``bench fidelity`` JSON report (``fidelity_rows``); ValueError
    naming the file when it is neither."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no per-object file '{p}' (bench grasps writes <stem>_objects.jsonl)")
    if p.suffix == ".json":
        try:
            report = json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"'{p}' is not a bench report ({e})") from None
        if not isinstance(report, dict) or report.get("suite") != "fidelity":
            raise ValueError(f"'{p}' is not a bench fidelity report; of the reports only fidelity's pair here "
                             "(bench grasps: pass its <stem>_objects.jsonl)")
        return fidelity_rows(report)
    lines = [ln for ln in p.read_text().splitlines() if ln.strip()]
    try:
        head, rows = json.loads(lines[0]), [json.loads(ln) for ln in lines[1:]]
    except (IndexError, json.JSONDecodeError) as e:
        raise ValueError(f"'{p}' is not a per-object file of bench grasps ({e})") from None
    need = {"set", "object", "method", "num_grasps", *PROTOCOLS}
    if not isinstance(head, dict) or "inputs" not in head or any(need - set(r) for r in rows):
        raise ValueError(f"'{p}' is not a per-object file of bench grasps (a header with inputs, then rows "
                         f"with {sorted(need)})")
    return head["inputs"], rows


def convert_partial(partial: str | Path, out: str | Path) -> Path:
    """A bench grasps ``.partial.jsonl`` checkpoint (bench/checkpoint.py) -> its per-object file, for runs whose
    checkpoint was kept. Objects keep the run's order; inputs are the checkpoint's config (views, grasps per
    view, the objects, the weights folder)."""
    lines = Path(partial).read_text().splitlines()
    try:
        config = json.loads(lines[0])["config"]
        done = dict(((e := json.loads(ln))["batch"], e["rows"][0]) for ln in lines[1:] if ln.strip())
        per_object = [(s, o, done[f"{s}|{o}"]) for s, o in config["objects"] if f"{s}|{o}" in done]
        inputs = {"objects": config["objects"], "views": config["views"],
                  "grasps_per_view": config["grasps_per_view"], "weights": config["weights"],
                  "from_checkpoint": Path(partial).name,
                  "objects_missing": [[s, o] for s, o in config["objects"] if f"{s}|{o}" not in done]}
        rows = object_rows(per_object, tuple(config["methods"]))
    except (IndexError, KeyError, TypeError, ValueError, json.JSONDecodeError) as e:
        raise ValueError(f"'{partial}' is not a bench grasps checkpoint ({type(e).__name__}: {e})") from None
    return write_objects(out, rows, inputs)


def _entries(runs: tuple[str, ...]) -> list[tuple[str, dict[tuple[str, str], dict]]]:
    """[(label, {(set, object): row})] for every method the --runs entries name, baseline first."""
    picked, settings = [], {}
    for entry in runs:
        path, _, method = entry.partition("#")
        inputs, rows = read_objects(path)
        key = (inputs.get("views"), inputs.get("grasps_per_view"))
        settings.setdefault(key, path)
        if len(settings) > 1:
            (k0, p0), (k1, p1) = list(settings.items())[:2]
            raise ValueError(f"'{p1}' ran (views, grasps per view) {k1} and '{p0}' {k0}: their objects drew "
                             "other clouds and cannot be paired")
        have = list(dict.fromkeys(r["method"] for r in rows))
        if method and method not in have:
            raise ValueError(f"'{path}' has no method {method!r}; it has {', '.join(have)}")
        for m in [method] if method else have:
            picked.append((Path(path).stem.removesuffix("_objects"), m,
                           {(r["set"], r["object"]): r for r in rows if r["method"] == m}))
    if len(picked) < 2:
        raise ValueError("bench paired needs two or more methods: the baseline, and what to compare with it")
    names = [m for _, m, _ in picked]
    return [(m if names.count(m) == 1 else f"{stem}:{m}", by) for stem, m, by in picked]


def paired_row(base: dict, other: dict, sets: tuple[str, ...], protocol: str) -> dict | None:
    """The paired comparison of two {(set, object): row} over the objects of ``sets`` both ran, or None if none."""
    common = [k for k in other if k in base and k[0] in sets]
    if not common or any(base[k][protocol] is None or other[k][protocol] is None for k in common):
        return None  # no shared object, or a protocol these runs were not judged under
    d = np.array([other[k][protocol] - base[k][protocol] for k in common], float)
    n_b = sum(base[k]["num_grasps"] for k in common)
    n_o = sum(other[k]["num_grasps"] for k in common)
    se = float(d.std(ddof=1) * math.sqrt(len(d))) if len(d) > 1 else float("nan")
    rate_o = sum(other[k][protocol] for k in common) / n_o
    rate_b = sum(base[k][protocol] for k in common) / n_b
    return {"num_objects": len(common), "num_grasps": n_o, "success_rate": rate_o, "baseline_success_rate": rate_b,
            "diff_grasps": int(d.sum()), "diff_se_grasps": se, "diff_points": 100 * (rate_o - rate_b),
            "diff_se_points": 100 * se / n_o, "objects_up": int((d > 0).sum()), "objects_down": int((d < 0).sum())}


def compare(entries: list[tuple[str, dict]]) -> list[dict]:
    """Rows (protocol, set, method, baseline, ...paired_row) of every entry after the first against the first,
    per set and on the pooled unseen sets."""
    (base_label, base), rows = entries[0], []
    sets = list(dict.fromkeys(k[0] for _, by in entries for k in by))
    groups = [(COMBINED, UNSEEN)] + [(s, (s,)) for s in sets]
    for label, by in entries[1:]:
        for protocol in PROTOCOLS:
            for name, members in groups:
                r = paired_row(base, by, members, protocol)
                if r is not None:
                    rows.append({"protocol": protocol, "set": name, "method": label, "baseline": base_label} | r)
    return rows


def reported_set(rows: list[dict]) -> str:
    """The set the notes and the plot report: the pooled unseen sets, or, where the runs have none (a ``bench
    fidelity`` pairing), the first set they share."""
    return COMBINED if any(r["set"] == COMBINED for r in rows) or not rows else rows[0]["set"]


def plot_paired(rows: list[dict], path: str | Path) -> Path:
    """Paired difference (points, +-2 standard errors) of each method against the baseline, per protocol, on
    the pooled unseen sets (or, where the runs have none, the first set they share)."""
    from dexgrasp_system.figures import pyplot, save_figure

    plt = pyplot()
    where = reported_set(rows)
    mine = [r for r in rows if r["set"] == where]
    methods = list(dict.fromkeys(r["method"] for r in mine))
    protocols = [p for p in PROTOCOLS if any(r["protocol"] == p for r in mine)] or list(PROTOCOLS[:1])
    fig, axes = plt.subplots(1, len(protocols), figsize=(5.5 * len(protocols) + 1.5, 1.6 + 0.45 * max(len(methods), 1)),
                             squeeze=False)
    for ax, p in zip(axes[0], protocols, strict=True):
        by = {r["method"]: r for r in mine if r["protocol"] == p}
        y = np.arange(len(methods))
        d = [by[m]["diff_points"] if m in by else np.nan for m in methods]
        e = [2 * by[m]["diff_se_points"] if m in by else np.nan for m in methods]
        ax.barh(y, d, xerr=e, color=["tab:green" if v > 0 else "tab:red" for v in d], alpha=0.8, capsize=3)
        ax.axvline(0, color="k", lw=0.8)
        for yi, v, err in zip(y, d, e, strict=True):  # each value just beyond its error bar, away from 0
            if np.isfinite(v):
                end = v + (np.nan_to_num(err) if v >= 0 else -np.nan_to_num(err))
                ax.annotate(f"{v:+.1f}", (end, yi), xytext=(3 if v >= 0 else -3, 0), textcoords="offset points",
                            ha="left" if v >= 0 else "right", va="center", fontsize=8)
        ax.margins(x=0.15)
        ax.set_yticks(y, methods)
        ax.invert_yaxis()
        ax.set_title(f"protocol {p}")
        ax.set_xlabel("paired difference (points, ±2 s.e.)")
        ax.grid(axis="x", alpha=0.3)
    base = rows[0]["baseline"] if rows else "?"
    fig.suptitle(f"bench paired: each method against {base} on the {where} objects both ran")
    return save_figure(fig, path)


def run(quick: bool = False, json_path=None, mesh_dir=None, runs: tuple[str, ...] | None = None) -> dict:
    if not runs:
        raise ValueError("bench paired needs --runs FILE[#METHOD],FILE[#METHOD],... (bench grasps' "
                         "<stem>_objects.jsonl files; the first method is the baseline)")
    entries = _entries(tuple(runs))
    rows = compare(entries)
    if not rows:
        raise ValueError(f"the runs share no object with the baseline {entries[0][0]} ({', '.join(runs)})")
    jp = Path(json_path) if json_path else RESULTS_DIR / "paired.json"
    where = reported_set(rows)
    lines = [f"- {r['method']} − {r['baseline']}: {r['diff_grasps']:+d} of {r['num_grasps']} grasps on "
             f"{r['num_objects']} objects ({r['diff_points']:+.1f} ± {r['diff_se_points']:.1f} points), better on "
             f"{r['objects_up']}, worse on {r['objects_down']}"
             for r in rows if r["set"] == where and r["protocol"] == "strict"]
    notes = (f"Paired per object against the first method; diff_se is sd(per-object differences) x sqrt(objects). "
             f"Under strict, on {where}:\n\n" + "\n".join(lines))
    report = write_report("paired", rows, jp, notes, inputs={"runs": list(runs)})
    plot_paired(rows, jp.with_suffix(".png"))
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.bench.paired", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("convert", help="a kept .partial.jsonl checkpoint -> its per-object file")
    c.add_argument("partial")
    c.add_argument("out")
    args = ap.parse_args(argv)
    try:
        print(convert_partial(args.partial, args.out))
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

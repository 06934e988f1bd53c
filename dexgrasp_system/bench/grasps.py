"""``bench grasps``: the paper's Tables II and III on our objects and our grasp-trial simulator.

For every object of the `test`, `egad_like` and `ycb_like` sets (and any ``--mesh-dir`` meshes), V
partial views are rendered (perception.views, a seed per object); every method plans G grasps per view
from the view's cloud through ``GraspPlanner.plan`` (shipped weights, or ``--weights DIR``); the grasps
go back to the object frame M (g_M = X_MO g_O) and are simulated under both protocols. The
``unidexgrasp`` methods are given the view's *complete* cloud instead (perception/complete.py: points
from the whole mesh, expressed in the view's O), as in UniDexGrasp's paper and DexDiffuser's Table III. Reported per
method: the success rate per set and protocol, the joint-angle diversity (mean and std over joints of
the per-joint entropy, bits, 100 bins) and the mean max penetration (cm) over all its grasps, and the
median planning milliseconds per view. After the grasps are judged, every method is also timed at 200
grasps on one cloud (bench/pareto.py), and the report gains the quality-against-time table and plot
(``<stem>_pareto.png``).

The published protocol is 10 views x 20 grasps on every object (the default). ``--quick`` takes 2
objects per set and 2 views. A method name may carry planner overrides after ``@``, joined by ``+``:
``dexs-bps-egd@egd_lambda=10`` or ``dexs-bps-esr2@esr_steps=25+esr_delta=0.002`` (the EGD / ESR sweeps).
Objects run as Ray tasks, one per object, on ``--workers`` local CPUs (default all). Each finished object
is kept in ``<stem>.partial.jsonl`` until the report is written, so the same command run again after a
cut-off goes on where it stopped. The report keeps each object's tallies in ``<stem>_objects.jsonl``, which
``bench paired`` reads to compare runs object by object.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.bench import pareto
from dexgrasp_system.bench.checkpoint import BatchCheckpoint
from dexgrasp_system.bench.common import PROTOCOLS, RESULTS_DIR, write_report
from dexgrasp_system.bench.paired import object_rows, objects_path, write_objects
from dexgrasp_system.bench.plots import plot_grasps
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.objects import build_object, import_mesh, object_set
from dexgrasp_system.perception.complete import complete_cloud_O
from dexgrasp_system.perception.views import render_views
from dexgrasp_system.planning.methods import bench_methods, parse_method_variant
from dexgrasp_system.planning.planner import (
    DEFAULT_WEIGHTS_DIR,
    UNIDEX_METHODS,
    GraspPlanner,
)
from dexgrasp_system.sim import metrics
from dexgrasp_system.sim.trial import GraspTrialSimulator

SETS = ("test", "egad_like", "ycb_like")
# Tables II/III's rows, as each method family registers them (planning/methods.py): the baselines, then
# DexS-BPS with every refinement, then its DDIM variants.
DEFAULT_METHODS = bench_methods("grasps")
def object_seed(name: str) -> int:
    return int.from_bytes(hashlib.sha256(f"bench-grasps/{name}".encode()).digest()[:4], "little")


def evaluate_object(obj, methods: tuple[str, ...], num_views: int, grasps_per_view: int,
                    weights_dir: str | Path) -> dict:
    """One object: plan every method on every view, simulate under both protocols.

    Returns {method: {"success": {protocol: (N,) bool}, "penetration_m": (N,), "q": (N, 16), "grasps_M": (N, 25),
    "plan_ms": [per view]}} (N = views x grasps_per_view, view-major); a method that could not plan (e.g. missing
    weights) gets {"error": str}.
    """
    torch.set_num_threads(1)
    planners: dict[tuple, GraspPlanner] = {}
    views = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=num_views, seed=object_seed(obj.spec.name))
    sims = {p: GraspTrialSimulator(obj, p) for p in PROTOCOLS}
    out = {}
    for name in methods:
        base, overrides = parse_method_variant(name)
        try:
            planner = planner_for(planners, weights_dir, overrides)
            g_M, plan_ms = [], []
            for v, view in enumerate(views):
                res = planner.plan(_view_cloud(obj, view, v, base), grasps_per_view, base, seed=v)
                g_M.append(transform_grasps(view.X_MO, res.grasps_O))
                plan_ms.append(res.timings_ms["total"])
        except (FileNotFoundError, ValueError) as e:
            out[name] = {"error": str(e)}
            continue
        g = np.concatenate(g_M)
        results = {p: sims[p].run(g) for p in PROTOCOLS}
        out[name] = {"success": {p: r.success for p, r in results.items()},
                     "penetration_m": results[PROTOCOLS[0]].initial_penetration_m,
                     "q": g[:, 9:], "grasps_M": g, "plan_ms": plan_ms}
    return out


def planner_for(planners: dict, weights_dir, overrides: dict) -> GraspPlanner:
    """The planner for a method's PlannerConfig ``overrides``, built once per override set into ``planners``; every
    override set shares the models loaded once from ``weights_dir`` (GraspPlanner.with_config)."""
    if () not in planners:
        planners[()] = GraspPlanner.from_pretrained(weights_dir)
    key = tuple(sorted(overrides.items()))
    if key not in planners:
        planners[key] = planners[()].with_config(**overrides)
    return planners[key]


def _view_cloud(obj, view, v: int, base: str) -> np.ndarray:
    """What ``base`` plans on for view number v: its cloud, or for the unidexgrasp methods the whole surface
    in the view's O."""
    if base in UNIDEX_METHODS:
        return complete_cloud_O(obj.mesh, view.X_MO, seed=object_seed(obj.spec.name) + v)
    return view.p_OP


def _objects(quick: bool, objects_per_set: int | None, mesh_dir) -> list[tuple[str, object]]:
    from dexgrasp_system.data.generate import interleave_families

    n = 2 if quick and objects_per_set is None else objects_per_set
    picked = [(s, spec) for s in SETS for spec in interleave_families(object_set(s))[:n]]
    out = [(s, build_object(spec)) for s, spec in picked]
    if mesh_dir is not None:
        files = sorted(p for p in Path(mesh_dir).iterdir() if p.suffix.lower() in (".obj", ".stl", ".ply"))
        if not files:
            raise ValueError(f"--mesh-dir {mesh_dir} holds no .obj/.stl/.ply meshes")
        out += [("mesh_dir", import_mesh(p)) for p in files[:n]]
    return out


def run_inputs(objs, num_views: int, grasps_per_view: int, weights_dir) -> dict:
    """What a run planned on, for its report: the (set, object) list in order, views and grasps per object, and
    the sha256 of each checkpoint file in the weights folder. Two runs with the same objects, views and grasps
    drew the same clouds (the views are seeded by object name), which is what bench.pareto.merge_runs checks."""
    from dexgrasp_system.models.checkpoint import sha256_file

    weights = {f.name: sha256_file(f) for f in sorted(Path(weights_dir).glob("*.safetensors"))}
    return {"objects": [[s, obj.spec.name] for s, obj in objs], "views": int(num_views),
            "grasps_per_view": int(grasps_per_view), "weights_sha256": weights}


def summarize(per_object: list[tuple[str, dict]], methods: tuple[str, ...]) -> list[dict]:
    """DESIGN's rows: one per (protocol, set, method), with ``num_grasps``, ``success_rate`` (a fraction),
    ``max_penetration_cm`` (the mean over grasps of the deepest hand point inside the object),
    ``diversity_H_mean`` / ``diversity_H_std`` (joint-angle entropy, bits) and ``plan_ms`` (median per
    view). A method that could not plan gets rows with ``error`` and ``success_rate`` None."""
    lo, hi = (v.numpy() for v in allegro_kinematics().limits(dtype=torch.float64))
    sets = list(dict.fromkeys(s for s, _ in per_object))
    rows = []
    for m in methods:
        errors = [r[m]["error"] for _, r in per_object if "error" in r.get(m, {})]
        for s in sets:
            done = [r[m] for ss, r in per_object if ss == s and m in r and "error" not in r[m]]
            for p in PROTOCOLS:
                row = {"protocol": p, "set": s, "method": m}
                if not done:
                    rows.append(row | {"num_grasps": 0, "success_rate": None,
                                       "error": errors[0] if errors else "not run"})
                    continue
                q = np.concatenate([d["q"] for d in done])
                h_mean, h_std = metrics.diversity(q, lo, hi)
                rows.append(row | {
                    "num_grasps": int(len(q)),
                    "success_rate": metrics.success_rate(np.concatenate([d["success"][p] for d in done])),
                    "max_penetration_cm": metrics.mean_max_penetration_cm(
                        np.concatenate([d["penetration_m"] for d in done])),
                    "diversity_H_mean": h_mean, "diversity_H_std": h_std,
                    "plan_ms": float(np.median(np.concatenate([d["plan_ms"] for d in done])))})
    return rows


UNSEEN = pareto.UNSEEN


def unseen_rate(rows: list[dict], method: str, protocol: str) -> float:
    """The mean of a method's success rates (%) over the sets in UNSEEN that were run (NaN if none)."""
    rate = pareto.unseen_success(rows, method, protocol)
    return float("nan") if rate is None else 100 * rate


def wide_table(rows: list[dict]) -> str:
    """The rows pivoted for reading: one line per method, success % per set and protocol, then the
    method's penetration and diversity over every set."""
    cells = list(dict.fromkeys((r["set"], r["protocol"]) for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    head = ["method"] + [f"{s}/{p} %" for s, p in cells] + ["pen cm", "H", "plan ms"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        by = {(r["set"], r["protocol"]): r for r in mine}
        ok = [r for r in mine if r.get("success_rate") is not None]
        n = sum(r["num_grasps"] for r in ok if r["protocol"] == PROTOCOLS[0]) or 1
        pen = sum(r["max_penetration_cm"] * r["num_grasps"] for r in ok if r["protocol"] == PROTOCOLS[0]) / n
        h = np.mean([r["diversity_H_mean"] for r in ok]) if ok else float("nan")
        plan = np.median([r["plan_ms"] for r in ok]) if ok else float("nan")
        vals = [f"{100 * by[c]['success_rate']:.1f}" if by.get(c, {}).get("success_rate") is not None else "–"
                for c in cells]
        lines.append("| " + " | ".join([m, *vals, f"{pen:.2f}", f"{h:.2f}", f"{plan:.0f}"]) + " |")
    return "\n".join(lines)


def goal_notes(rows: list[dict]) -> str:
    """Issue 15's quality goals on test + egad_like, from the rows: the best DexDiffuser method under strict
    (>= 60 %), its dexdiffuser rate (>= 95 %) and mean max penetration (<= 0.5 cm), dexs-bps against ffhnet
    (>= +9 points under strict) and ESR-2's gain (>= +5)."""
    have = sorted({r["method"] for r in rows if r.get("success_rate") is not None and r["set"] in UNSEEN})
    lines = []
    dexs = [m for m in have if m.startswith("dexs-")]
    if dexs:
        best = max(dexs, key=lambda m: unseen_rate(rows, m, "strict"))
        pen = [r["max_penetration_cm"] for r in rows if r["method"] == best and r["protocol"] == "strict"
               and r["set"] in UNSEEN and r.get("max_penetration_cm") is not None]
        lines += [f"- best DexDiffuser method under strict: {best} {unseen_rate(rows, best, 'strict'):.1f}% "
                  "(goal >= 60%)",
                  f"- {best} under dexdiffuser: {unseen_rate(rows, best, 'dexdiffuser'):.1f}% (goal >= 95%)",
                  f"- {best} mean max penetration: {float(np.mean(pen)):.2f} cm (goal <= 0.5 cm)"]
    for a, b, goal in (("dexs-bps", "ffhnet", 9), ("dexs-bps-esr2", "dexs-bps", 5)):
        if {a, b} <= set(have):
            d = unseen_rate(rows, a, "strict") - unseen_rate(rows, b, "strict")
            lines.append(f"- strict: {a} - {b} = {d:+.1f} points (goal >= +{goal})")
    return "\n".join(lines) or "- (no DexDiffuser method on test or egad_like in this run)"


def _pareto(rows: list[dict], obj, methods: tuple[str, ...], weights_dir) -> list[dict]:
    """Times every method that ran (200 grasps on one view of obj) and returns pareto.pareto_rows; each
    grasps row also gets its method's ``ms_200``."""
    ran = [m for m in methods if any(r["method"] == m and r.get("success_rate") is not None for r in rows)]
    if not ran:
        return []
    view = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=1, seed=object_seed(obj.spec.name))[0]
    planners: dict[tuple, GraspPlanner] = {}
    times = {}
    for m in tqdm(ran, desc="bench grasps: timing 200 grasps", unit="method"):
        base, overrides = parse_method_variant(m)
        planner = planner_for(planners, weights_dir, overrides)
        times |= pareto.time_methods(lambda _m, pb=(planner, base): pb, (m,), _view_cloud(obj, view, 0, base))
    for r in rows:
        if r["method"] in times:
            r["ms_200"] = times[r["method"]]["ms_200"]
    return pareto.pareto_rows(rows, times)


def run(quick: bool = False, json_path=None, mesh_dir=None, methods: tuple[str, ...] | None = None,
        objects_per_set: int | None = None, views: int | None = None, grasps_per_view: int = 20,
        weights: str | Path | None = None, workers: int | None = None) -> dict:
    methods = tuple(methods or DEFAULT_METHODS)
    for m in methods:
        parse_method_variant(m)  # fail before any work
    num_views = views or (2 if quick else 10)
    weights_dir = Path(weights) if weights else DEFAULT_WEIGHTS_DIR
    GraspPlanner.from_pretrained(weights_dir)  # a clear error now if the weights are missing
    objs = _objects(quick, objects_per_set, mesh_dir)
    jp = Path(json_path) if json_path else RESULTS_DIR / "grasps.json"
    # Each finished object goes to <stem>.partial.jsonl at once: the same command run again after a cut-off
    # plans only the objects not there yet (bench/checkpoint.py); the file goes once the report is written.
    ckpt = BatchCheckpoint(jp.with_name(f"{jp.stem}.partial.jsonl"), {
        "methods": methods, "objects": [[s, obj.spec.name] for s, obj in objs], "views": num_views,
        "grasps_per_view": grasps_per_view, "weights": str(weights_dir)})
    done = ckpt.done()
    results = {k: v[0] for k, v in done.items()}  # by checkpoint key: set|object
    todo = [(s, obj) for s, obj in objs if ckpt.key((s, obj.spec.name)) not in results]
    if done:
        print(f"resuming from {ckpt.path}: {len(objs) - len(todo)} of {len(objs)} objects already done")
    bar = tqdm(total=len(objs), initial=len(objs) - len(todo), desc="bench grasps", unit="object")

    def finished(s, obj, result):
        ckpt.add((s, obj.spec.name), [result])
        results[ckpt.key((s, obj.spec.name))] = result
        bar.update()

    if workers == 1:
        for s, obj in todo:
            finished(s, obj, evaluate_object(obj, methods, num_views, grasps_per_view, weights_dir))
    elif todo:
        from dexgrasp_system.sim.parallel import ensure_ray

        ray = ensure_ray(workers)
        task = ray.remote(num_cpus=1)(evaluate_object)
        futures = {task.remote(obj, methods, num_views, grasps_per_view, weights_dir): (s, obj) for s, obj in todo}
        pending = list(futures)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            finished(*futures[ready[0]], ray.get(ready[0]))
    bar.close()
    named = [(s, obj.spec.name, results[ckpt.key((s, obj.spec.name))]) for s, obj in objs]  # in the objects' order
    per_object = [(s, r) for s, _, r in named]
    rows = summarize(per_object, methods)
    prows = _pareto(rows, objs[0][1], methods, weights_dir)
    counts = {s: sum(1 for ss, _ in objs if ss == s) for s in dict.fromkeys(s for s, _ in objs)}
    notes = (f"Objects per set: {counts}; {num_views} views x {grasps_per_view} grasps per object and method; "
             f"weights `{weights_dir}`. One row per (protocol, set, method): success_rate a fraction; "
             "diversity_H_mean/std the joint-angle entropy (bits, 100 bins) over the set's grasps; "
             "max_penetration_cm the mean over grasps of the deepest hand point inside the object; plan_ms the "
             f"median planning time per view (all stages, one thread, {grasps_per_view} grasps).\n\n"
             f"Pivoted (success %):\n\n{wide_table(rows)}\n\nGoals (test + egad_like):\n{goal_notes(rows)}")
    if prows:
        notes += (f"\n\nQuality against time (bench/pareto.py; ms for {pareto.NUM_GRASPS} grasps on "
                  f"one view of {objs[0][1].spec.name}, a warm planner, one thread, median of 3; plot "
                  f"`{jp.stem}_pareto.png`):\n\n{pareto.pareto_table(prows)}")
    inputs = run_inputs(objs, num_views, grasps_per_view, weights_dir)
    report = write_report("grasps", rows, jp, notes, inputs=inputs)
    # kept for `bench paired`: one line per (object, method), so later runs can be compared object by object
    write_objects(objects_path(jp), object_rows(named, methods), inputs)
    plot_grasps(rows, jp.with_suffix(".png"))
    if prows:
        pareto.plot_pareto(prows, jp.with_name(f"{jp.stem}_pareto.png"))
    ckpt.finish()
    return report


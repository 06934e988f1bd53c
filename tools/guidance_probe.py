"""Probe: planner variants (bench grasps' METHOD@KEY=VALUE+... names) on named objects, e.g. held-out train objects,
so that a planner number (physics guidance's pg_lambda, ...) is chosen without looking at test objects.

For each object: bench grasps' own views (its seeds), every method planned and simulated under both protocols
(bench.grasps.evaluate_object). One JSON line per (object, method) to --out; a table of the totals at the end
(also from an existing --out with --table-only).

  python tools/guidance_probe.py --names train_blob_0002,train_box_0022 --views 2 --grasps 20 \
      --methods dexs-bps,dexs-bps@pg_lambda=0.1 --out /tmp/gp.jsonl
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

# Ten of the ShapeCompleter's held-out train objects, one per family (as tools/completion_probe.py's sweep).
HELD_OUT = ("train_blob_0002,train_bottle_0005,train_box_0022,train_capsule_0011,train_convex_hull_0001,"
            "train_cylinder_0002,train_ellipsoid_0004,train_goblet_0002,train_mug_0001,train_sphere_0015")
# Twelve of the shipped DexEvaluator's validation objects (its provenance's val_objects), one per family: ESR and EGD
# numbers (esr_delta, egd_lambda) are chosen here, on objects the evaluator never trained on (the sampler did).
EVALUATOR_HELD_OUT = ("train_blob_0005,train_bottle_0016,train_box_0016,train_capsule_0014,train_convex_hull_0009,"
                      "train_cylinder_0007,train_ellipsoid_0001,train_frustum_0008,train_goblet_0003,train_mug_0011,"
                      "train_sphere_0004,train_spray_bottle_0016")
# Twenty of the shipped DexSampler's validation objects (its provenance's val_objects: it never trained on them),
# HELD_OUT and one more per family: sampling numbers (step_noise_scale, init_noise_scale) are chosen here. A sampler
# trained on another split: --names sampler-val (checkpoint_val_objects) reads its own.
SAMPLER_HELD_OUT = HELD_OUT + (",train_blob_0015,train_bottle_0018,train_capsule_0034,train_convex_hull_0004,"
                               "train_frustum_0002,train_goblet_0004,train_mug_0017,train_plane_0013,"
                               "train_spray_bottle_0005,train_superquadric_0014")


def checkpoint_val_objects(weights: str | None, stem: str = "dexs_bps", num: int = 20) -> str:
    """`num` of the validation objects the sampler in `weights` (default: the shipped folder) records, spread over the
    families: round-robin over the families in name order, each family's objects in name order. So a sampler
    trained on another split is probed on objects it never trained on, picked without looking at any result."""
    from dexgrasp_system.models.checkpoint import load_checkpoint
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR
    from dexgrasp_system.train.starts import recorded_val_objects

    path = Path(weights or DEFAULT_WEIGHTS_DIR) / f"{stem}.safetensors"
    if not path.is_file():
        raise SystemExit(f"--names sampler-val: no {path}")
    val = recorded_val_objects(load_checkpoint(path))
    if not val:
        raise SystemExit(f"--names sampler-val: {path} records no validation objects")
    by_family = defaultdict(list)
    for name in sorted(val):
        by_family[name.rsplit("_", 1)[0]].append(name)
    picked, rank = [], 0
    while len(picked) < min(num, len(val)):
        for family in sorted(by_family):
            if rank < len(by_family[family]) and len(picked) < num:
                picked.append(by_family[family][rank])
        rank += 1
    return ",".join(picked)


def spread(g: np.ndarray, per_view: int) -> tuple[float, float]:
    """How far apart one view's grasps (N, 25) lie: the mean pairwise distance of the hand positions (cm) and of the
    hand orientations (deg), averaged over the views (rows in view-major blocks of per_view)."""
    from dexgrasp_system.bench.fidelity import pose_distances

    cm, deg = [], []
    for v in range(0, len(g), per_view):
        d_cm, d_deg = pose_distances(g[v:v + per_view], g[v:v + per_view])
        iu = np.triu_indices(len(d_cm), 1)
        cm.append(d_cm[iu].mean())
        deg.append(d_deg[iu].mean())
    return float(np.mean(cm)), float(np.mean(deg))


def table(lines: list[dict]) -> str:
    agg = defaultdict(lambda: {"n": 0, "strict": 0, "dexdiffuser": 0, "pen": [], "ms": [], "cm": [], "deg": []})
    for d in lines:
        a = agg[d["method"]]
        a["n"] += d["n"]
        a["strict"] += d["strict"]
        a["dexdiffuser"] += d["dexdiffuser"]
        a["pen"].append(d["pen_cm_mean"] * d["n"])
        a["ms"] += d["plan_ms"]
        if "spread_cm" in d:
            a["cm"].append(d["spread_cm"])
            a["deg"].append(d["spread_deg"])
    out = ["| method | strict % | dexdiffuser % | mean max pen cm | spread within a view cm / deg | "
           "plan ms (median per view) | grasps |", "|---|---|---|---|---|---|---|"]
    for m, a in agg.items():
        n = max(a["n"], 1)
        out.append(f"| {m} | {100 * a['strict'] / n:.1f} | {100 * a['dexdiffuser'] / n:.1f} | "
                   f"{sum(a['pen']) / n:.2f} | "
                   + (f"{np.mean(a['cm']):.1f} / {np.mean(a['deg']):.0f}" if a["cm"] else "") +
                   f" | {np.median(a['ms']):.0f} | {a['n']} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--names", default=HELD_OUT, help="comma-separated object names (default: 10 held-out train), "
                    "or 'evaluator-held-out' for EVALUATOR_HELD_OUT, 'sampler-held-out' for SAMPLER_HELD_OUT, "
                    "'sampler-val' for 20 of the --weights sampler's own recorded validation objects")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--methods", required=True, help="comma-separated bench grasps method names (with @ overrides)")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    if a.names == "sampler-val":
        a.names = checkpoint_val_objects(a.weights)
    a.names = {"evaluator-held-out": EVALUATOR_HELD_OUT, "sampler-held-out": SAMPLER_HELD_OUT}.get(a.names, a.names)
    if not a.table_only:
        import torch
        from tqdm import tqdm

        from dexgrasp_system.bench.grasps import evaluate_object, parse_method_variant
        from dexgrasp_system.objects import build_object, find_object
        from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR

        torch.set_num_threads(1)
        methods = tuple(m for m in a.methods.split(",") if m)
        for m in methods:
            parse_method_variant(m)
        done = set()
        if out.is_file():
            done = {(d["object"], d["method"]) for d in map(json.loads, out.read_text().splitlines())}
        for name in tqdm([n for n in a.names.split(",") if n], desc="guidance probe", unit="object"):
            todo = tuple(m for m in methods if (name, m) not in done)
            if not todo:
                continue
            r = evaluate_object(build_object(find_object(name)), todo, a.views, a.grasps,
                                a.weights or DEFAULT_WEIGHTS_DIR)
            with out.open("a") as f:
                for m in todo:
                    if "error" in r[m]:
                        raise SystemExit(f"{name} {m}: {r[m]['error']}")
                    s = r[m]["success"]
                    f.write(json.dumps({"object": name, "method": m, "n": int(len(s["strict"])),
                                        "strict": int(s["strict"].sum()), "dexdiffuser": int(s["dexdiffuser"].sum()),
                                        "pen_cm_mean": float(100 * np.mean(r[m]["penetration_m"])),
                                        "plan_ms": [float(v) for v in r[m]["plan_ms"]],
                                        **dict(zip(("spread_cm", "spread_deg"),
                                                   spread(r[m]["grasps_M"], a.grasps), strict=True))}) + "\n")
    print(table([json.loads(x) for x in out.read_text().splitlines()]))


if __name__ == "__main__":
    main()

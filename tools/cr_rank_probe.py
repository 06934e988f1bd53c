"""Probe: after CR, which score tells the grasps that hold from those that do not?

For the first N objects of the chosen sets (as bench grasps picks them), V views (bench grasps' views and
seeds), G grasps per view planned by --method (shipped weights), then refined as the planner's -cr does
(planning/cloud_refine.py against the view's cloud and the ShapeCompleter's hidden surface; no table, as in
bench grasps). Per grasp it records the DexEvaluator's score of the refined grasp, CR's energy terms
after refinement, and the grasp's `strict` outcome and initial penetration on the true mesh. Writes one
JSON line per object to --out; ``--report`` reads the lines back and prints, per score, the AUROC against
`strict` success and the success of the top-k grasps per view.

  python tools/cr_rank_probe.py --sets train --skip 450 --objects 12 --out /tmp/crr_train.jsonl
  python tools/cr_rank_probe.py --report /tmp/crr_train.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from dexgrasp_system.bench.grasps import object_seed
from dexgrasp_system.data.generate import interleave_families
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.objects import build_object, object_set
from dexgrasp_system.perception.views import render_views
from dexgrasp_system.planning.planner import GraspPlanner
from dexgrasp_system.sim.trial import GraspTrialSimulator


def run(a):
    torch.set_num_threads(1)
    planner = GraspPlanner.from_pretrained(a.weights) if a.weights else GraspPlanner.from_pretrained()
    refiner = planner._cloud_refiner()
    if a.cr:  # cloud_refine.yaml overrides, KEY=VALUE,...
        from dexgrasp_system.planning.cloud_refine import CloudRefiner, load_cloud_refine_config

        refiner = CloudRefiner(load_cloud_refine_config(**{k: float(v) for k, v in
                                                           (kv.split("=") for kv in a.cr.split(","))}))
    specs = [s for name in a.sets.split(",") for s in interleave_families(object_set(name))[a.skip:a.skip + a.objects]]
    with open(a.out, "a") as f:
        for spec in specs:
            t = time.time()
            obj = build_object(spec)
            views = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=a.views, seed=object_seed(spec.name))
            sim = GraspTrialSimulator(obj, "strict")
            rec = {"object": spec.name, "view": [], "score": [], "score_before": []}
            energies: dict[str, list] = {}
            g_M = []
            for v, view in enumerate(views):
                res = planner.plan(view.p_OP, a.grasps, a.method, seed=v)
                bps = planner.bps.encode(planner.bps.check_cloud(view.p_OP))
                with torch.no_grad():
                    hidden = planner.models["completer"](bps.float())[0].cpu()
                out = refiner.refine(torch.as_tensor(res.grasps_O), view.p_OP, None, hidden)
                x = planner.normalizer.normalize(out.grasps_O).float()
                rec["score"] += planner.models["evaluator"].predict_proba(x, bps).tolist()
                rec["score_before"] += res.scores.tolist()
                rec["view"] += [v] * len(out.grasps_O)
                for k, e in out.after.items():
                    energies.setdefault(k, []).extend(e.tolist())
                g_M.append(transform_grasps(view.X_MO, out.grasps_O.numpy()))
            r = sim.run(np.concatenate(g_M))
            rec.update(energies=energies, success=r.success.tolist(),
                       penetration_m=r.initial_penetration_m.tolist())
            f.write(json.dumps(rec) + "\n")
            f.flush()
            print(f"{spec.name}: strict {np.mean(r.success):.2f} ({time.time() - t:.0f} s)", flush=True)


def auroc(s, y):
    """Rank AUROC of any real score s against bool y (ties share their mean rank); None with one class."""
    from scipy.stats import rankdata

    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if not n_pos or not n_neg:
        return None
    return float((rankdata(s)[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def report(path, ks=(1, 5)):
    recs = [json.loads(line) for line in open(path)]
    y = np.concatenate([r["success"] for r in recs]).astype(bool)
    scores = {"evaluator (refined)": lambda r: np.asarray(r["score"]),
              "evaluator (before CR)": lambda r: np.asarray(r["score_before"])}
    for k in recs[0]["energies"]:
        scores[f"-{k}"] = lambda r, k=k: -np.asarray(r["energies"][k])
    scores["-(pen + contact)"] = lambda r: -(np.asarray(r["energies"]["pen"]) + np.asarray(r["energies"]["contact"]))
    print(f"{len(recs)} objects, {len(y)} grasps, strict success {y.mean():.3f}")
    print("| score | AUROC | " + " | ".join(f"top-{k} per view" for k in ks) + " |")
    print("|---|---|" + "---|" * len(ks))
    for name, fn in scores.items():
        s = np.concatenate([fn(r) for r in recs])
        tops = []
        for k in ks:
            hits = []
            for r in recs:
                sr, yr, vr = fn(r), np.asarray(r["success"], bool), np.asarray(r["view"])
                for v in np.unique(vr):
                    m = vr == v
                    order = np.argsort(-sr[m], kind="stable")[:k]
                    hits.append(yr[m][order].mean())
            tops.append(f"{np.mean(hits):.3f}")
        au = auroc(s, y)
        print(f"| {name} | {'n/a' if au is None else f'{au:.3f}'} | " + " | ".join(tops) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", default="test,egad_like")
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--skip", type=int, default=0)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--method", default="dexs-bps")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--cr", default="", help="cloud_refine.yaml overrides KEY=VALUE,... (numbers)")
    ap.add_argument("--out")
    ap.add_argument("--report")
    a = ap.parse_args()
    if a.report:
        report(a.report)
    elif a.out:
        run(a)
    else:
        ap.error("give --out (to run) or --report (to read)")


if __name__ == "__main__":
    main()

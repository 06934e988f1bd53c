"""Probe: does CR against a *completed* cloud fix what CR against the partial view cannot?

For the first N objects of the chosen sets (as bench grasps picks them), V views, G dexs-bps grasps per
view (shipped weights, the planner's own ranking), then CR (planning/cloud_refine.py) of those grasps
against:
  none      no refinement (the dexs-bps row)
  partial   the view's cloud (today's -cr)
  oracle    the view's cloud + the true complete surface (an upper bound: the hidden side known)
(the observed cloud subsampled as CR does, the added points in full: CloudRefiner.refine's hidden_O)
  sym       the view's cloud + its point reflection through a centre found along the view ray
            (perception/complete.py's symmetric completion)
  learned   the view's cloud + the ShapeCompleter's predicted surface (--completer, models/completion.py)
each with and without CR's contact term. Every grasp simulated under strict on the true mesh.
Writes one JSON line per (object, variant) to --out.

  python tools/completion_probe.py --sets test,egad_like --objects 8 --views 2 --grasps 20 --out /tmp/cp.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import time

import numpy as np
import torch

from dexgrasp_system.bench.grasps import object_seed
from dexgrasp_system.data.generate import interleave_families
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.objects import build_object, object_set
from dexgrasp_system.perception.complete import complete_cloud_O, symmetric_completion_O
from dexgrasp_system.perception.views import render_views
from dexgrasp_system.planning.cloud_refine import CloudRefiner, load_cloud_refine_config
from dexgrasp_system.planning.planner import GraspPlanner
from dexgrasp_system.sim.trial import GraspTrialSimulator


def chamfer(a, b):
    from scipy.spatial import cKDTree
    return float(0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", default="test,egad_like")
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--skip", type=int, default=0)
    ap.add_argument("--names", default="", help="comma-separated object names of --sets' first set instead")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--method", default="dexs-bps")
    ap.add_argument("--variants", default="none,partial,oracle,sym")
    ap.add_argument("--cr", default="", help="cloud_refine overrides KEY=VALUE,...")
    ap.add_argument("--contact-only", action="store_true", help="only CR with its contact term (the -c rows)")
    ap.add_argument("--hidden-points", type=int, default=0, help="keep this many predicted points (0: all)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--completer", default=None, help="a shape_completer checkpoint (for the learned variant)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    overrides = {k: float(v) if "." in v or "e" in v else int(v)
                 for k, v in (kv.split("=") for kv in filter(None, a.cr.split(",")))}
    cfg = load_cloud_refine_config(**overrides)
    refiners = {"c": CloudRefiner(cfg)}
    if not a.contact_only:
        refiners["n"] = CloudRefiner(dc.replace(cfg, w_contact=0.0))
    planner = GraspPlanner.from_pretrained()
    variants = a.variants.split(",")
    completer = None
    if a.completer:
        from dexgrasp_system.models.checkpoint import load_checkpoint
        completer = load_checkpoint(a.completer).model
    for s in a.sets.split(","):
        specs = interleave_families(object_set(s))
        if a.names:
            by_name = {sp.name: sp for sp in specs}
            specs = [by_name[n] for n in a.names.split(",")]
        for spec in specs[a.skip:a.skip + a.objects]:
            t_obj = time.time()
            obj = build_object(spec)
            sim = GraspTrialSimulator(obj, "strict")
            views = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=a.views, seed=object_seed(spec.name))
            g_by = {}
            cham = {"partial": [], "sym": [], "learned": []}
            for v, view in enumerate(views):
                res = planner.plan(view.p_OP, a.grasps, a.method, seed=v)
                full = complete_cloud_O(obj.mesh, view.X_MO, seed=object_seed(spec.name) + v)
                X_OC = np.linalg.inv(view.X_MO) @ view.X_MC
                cam_O = X_OC[:3, 3]
                sym = symmetric_completion_O(view.p_OP, cam_O)
                cham["partial"].append(chamfer(view.p_OP, full))
                cham["sym"].append(chamfer(sym, full))
                clouds = {"partial": None, "oracle": full, "sym": sym[len(view.p_OP)::4]}  # the hidden part
                if completer is not None:
                    with torch.no_grad():
                        hidden = completer(planner.bps.encode(view.p_OP).float())[0].numpy()
                    keep = max(1, len(hidden) // a.hidden_points) if a.hidden_points else 1
                    clouds["learned"] = hidden[::keep]
                    cham["learned"].append(chamfer(hidden, full))
                for var in variants:
                    if var == "none":
                        g_by.setdefault("none", []).append(transform_grasps(view.X_MO, res.grasps_O))
                        continue
                    for tag, ref in refiners.items():
                        g = ref.refine(res.grasps_O, view.p_OP, None, clouds[var]).grasps_O.numpy()
                        g_by.setdefault(f"{var}-{tag}", []).append(transform_grasps(view.X_MO, g))
            for name, parts in g_by.items():
                r = sim.run(np.concatenate(parts))
                row = {"cr": a.cr, "hidden_points": a.hidden_points, "set": s, "object": spec.name,
                       "family": spec.family, "variant": name,
                       "n": int(len(r.success)), "strict": float(np.mean(r.success)),
                       "pen_cm_median": float(100 * np.median(r.initial_penetration_m)),
                       "pen_cm_mean": float(100 * np.mean(r.initial_penetration_m)),
                       "failures": {f: int(sum(1 for x in r.failure if x == f)) for f in set(r.failure)},
                       "chamfer_partial_cm": 100 * float(np.mean(cham["partial"])),
                       "chamfer_sym_cm": 100 * float(np.mean(cham["sym"])),
                       "chamfer_learned_cm": 100 * float(np.mean(cham["learned"])) if cham["learned"] else None}
                with open(a.out, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
            print(spec.name, f"{time.time() - t_obj:.0f}s", flush=True)


if __name__ == "__main__":
    main()

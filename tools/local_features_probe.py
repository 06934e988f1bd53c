"""Probe: which signal ranks a sampled grasp's ESR neighbours by what holds? No simulation: it reuses the labels.

`esr_headroom_probe.py` simulated, for each sampled grasp, K one-step neighbours of ESR's proposal under `strict`
and found the DexEvaluator blind among them (within-group AUROC 0.53). This probe regenerates exactly those grasps
(the same planner seeds and proposal generators; it checks the regenerated evaluator scores against the stored
ones) and scores them with candidate local signals, computed from what the planner has (the observed cloud and
the ShapeCompleter's predicted hidden surface), against the stored `strict` labels:
  evaluator       the shipped DexEvaluator (the stored score, as a check)
  -pen            CR's penetration term: summed depth of cloud points inside the hand (hand SDF)
  -contact        CR's contact term: per finger, the distance of its nearest contact candidate beyond 4 mm
  -pen-contact    CR's two terms with CR's weights (10, 10)
  -cr_total       CR's whole energy without the proximity term (pen, contact, self-collision, joints)
  -depth_max      the deepest cloud point inside the hand
  -pen_count      how many cloud points lie inside the hand
each on the view alone and on the view + the completer's surface (CR's cloud). Prints within- and across-group
AUROC per signal, and the success of each signal's pick among a sample's K + 1.

  python tools/local_features_probe.py --lines ../bench_results/esr_headroom/shipped_evaluator.jsonl \
      --npz ../bench_results/local_features_probe.npz         # then --table-only for the table again
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from esr_headroom_probe import pairwise_auroc, within_group_auroc


def signals(refiner, g_O, cloud, hidden) -> dict[str, np.ndarray]:
    """Candidate scores (higher: more likely to hold) of metric grasps g_O (B, 25) in O."""
    import torch

    from dexgrasp_system.grasp.rotations import rot6d_to_matrix

    g = torch.as_tensor(g_O, dtype=torch.float64)
    t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
    out = {}
    for tag, pts in (("view", cloud), ("view+hidden", torch.cat([cloud, hidden]) if hidden is not None else None)):
        if pts is None:
            continue
        with torch.no_grad():
            e = refiner.energies(g, pts, None)
            p_HQ = (pts[None] - t[:, None]) @ R
            phi = refiner.hand_sdf(q, p_HQ)  # (B, N) signed distances of the points to the hand
        w = refiner.cfg
        out[f"-pen [{tag}]"] = -e["pen"].numpy()
        out[f"-contact [{tag}]"] = -e["contact"].numpy()
        out[f"-pen-contact [{tag}]"] = -(w.w_pen * e["pen"] + w.w_contact * e["contact"]).numpy()
        out[f"-cr_total [{tag}]"] = -(e["total"] - w.w_prox * e["prox"]).numpy()
        out[f"-depth_max [{tag}]"] = np.minimum(phi.min(dim=1).values.numpy(), 0.0)
        out[f"-pen_count [{tag}]"] = -(phi < 0).sum(1).double().numpy()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lines", type=Path, required=True, help="esr_headroom_probe.py's JSON lines")
    ap.add_argument("--method", default="dexs-bps-ddpms", help="the method those lines sampled with")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--npz", type=Path, required=True, help="every signal's scores and the labels, per delta")
    ap.add_argument("--table-only", action="store_true", help="the table from an existing --npz")
    a = ap.parse_args()
    if a.table_only:
        print(table(dict(np.load(a.npz))))
        return
    import torch

    from dexgrasp_system.bench.grasps import object_seed
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.perception.views import render_views
    from dexgrasp_system.planning.cloud_refine import CloudRefiner
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, orthonormalize_rot6d

    torch.set_num_threads(1)
    lines = [json.loads(x) for x in a.lines.read_text().splitlines()]
    planner = GraspPlanner.from_pretrained(a.weights or DEFAULT_WEIGHTS_DIR)
    evaluator, completer = planner.models["evaluator"], planner.models["completer"]
    refiner = CloudRefiner()
    per_signal: dict[str, dict[str, list]] = {}
    max_score_err = 0.0
    by_object: dict[str, list[dict]] = {}
    for ln in lines:
        by_object.setdefault(ln["object"], []).append(ln)
    for name, mine in by_object.items():
        obj = build_object(find_object(name))
        views = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=a.views, seed=object_seed(name))
        for ln in mine:
            v, d, k1 = ln["view"], ln["delta"], ln["neighbours"] + 1
            view = views[v]
            res = planner.plan(view.p_OP, a.grasps, a.method, seed=v)
            bps = planner.bps.encode(planner.bps.check_cloud(view.p_OP))
            x0 = planner.normalizer.normalize(torch.as_tensor(res.grasps_O)).float()
            gen = torch.Generator().manual_seed(1000 * v + int(round(1e4 * d)))
            noise = (2 * torch.rand((len(x0), ln["neighbours"], x0.shape[1]), generator=gen) - 1) * d
            x = orthonormalize_rot6d(torch.cat([x0[:, None], x0[:, None] + noise], dim=1).reshape(-1, x0.shape[1]))
            with torch.no_grad():
                score = evaluator.predict_proba(x, bps).numpy()
                hidden = completer(bps.float())[0].double() if completer is not None else None
            max_score_err = max(max_score_err, float(np.abs(score - np.asarray(ln["score"]).ravel()).max()))
            g_O = planner.normalizer.denormalize(x.double()).numpy()
            cloud, _, _ = refiner.prepare(view.p_OP)
            sig = {"evaluator": score, **signals(refiner, g_O, cloud, hidden)}
            held = np.asarray(ln["held"], bool)
            for sname, s in sig.items():
                per_signal.setdefault(f"{sname} @ delta {d:g}", {"s": [], "h": []})
                per_signal[f"{sname} @ delta {d:g}"]["s"].append(np.asarray(s).reshape(-1, k1))
                per_signal[f"{sname} @ delta {d:g}"]["h"].append(held)
            print(f"{name} view {v} delta {d:g}: score check {max_score_err:.1e}", flush=True)
    arrays = {k: np.concatenate(v["s"]) for k, v in per_signal.items()}
    arrays |= {f"held @ {k.split(' @ ')[1]}": np.concatenate(v["h"]) for k, v in per_signal.items()}
    np.savez_compressed(a.npz, **arrays)
    print(f"regenerated evaluator scores differ from the stored ones by at most {max_score_err:.1e}")
    print(table(arrays))


# ESR's target with the depth term (planner esr_depth_scale_m), at these scales (m)
DEPTH_SCALES = (0.002, 0.005, 0.01, 0.02)


def table(arrays) -> str:
    """The markdown table of every signal (and D exp(-depth / scale) at DEPTH_SCALES) per delta."""
    out = ["| delta | signal | within AUROC (mixed groups) | across AUROC | its pick of K+1 holds | samples hold | "
           "best of K+1 |", "|---|---|---|---|---|---|---|"]
    deltas = sorted({k.split(" @ delta ")[1] for k in arrays if k.startswith("held @")}, key=float)
    for d in deltas:
        h = np.asarray(arrays[f"held @ delta {d}"], bool)
        sig = {k.split(" @ ")[0]: np.asarray(v) for k, v in arrays.items() if k.endswith(f"@ delta {d}")
               and not k.startswith("held")}
        depth = -sig["-depth_max [view+hidden]"]
        for scale in DEPTH_SCALES:
            sig[f"D exp(-depth [view+hidden] / {scale:g} m)"] = sig["evaluator"] * np.exp(-depth / scale)
        for name, s in sig.items():
            within, groups = within_group_auroc(s, h)
            pick = h[np.arange(len(h)), s.argmax(axis=1)].mean()
            out.append(f"| {d} | {name} | {within:.3f} ({groups}) | {pairwise_auroc(s[:, 0], h[:, 0]):.3f} | "
                       f"{100 * pick:.1f} % | {100 * h[:, 0].mean():.1f} % | {100 * h.any(1).mean():.1f} % |")
    return "\n".join(out)


if __name__ == "__main__":
    main()

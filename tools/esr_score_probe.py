"""Probe: what ESR-2's chain does to the evaluator's own score D at several proposal widths delta (no simulation).

For each object and each of bench grasps' views: the plain `dexs-bps-ddpms` grasps x0 (normalised), then ESR-2
(planning/refine.esr2, 25 steps per phase, as PlannerConfig) at each delta from the same seed. Printed per delta:
mean D of x0, mean D at each chain's best state as the chain scored it (rot6d not yet orthonormal), mean D after
orthonormalize_rot6d (what GraspPlanner.plan returns), the mean |change| of rot6d that orthonormalising makes,
and the MH acceptance rate. Set beside tools/guidance_probe.py's simulated success on the same objects, it says
whether a wider chain finds grasps the evaluator prefers but the physics does not.

  python tools/esr_score_probe.py --names evaluator-held-out --deltas 0.001,0.01,0.03,0.1
"""

from __future__ import annotations

import argparse

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--names", default="evaluator-held-out",
                    help="comma-separated object names, or 'evaluator-held-out' (guidance_probe.EVALUATOR_HELD_OUT)")
    ap.add_argument("--deltas", default="0.001,0.01,0.03,0.1")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--weights", default=None)
    a = ap.parse_args()
    import torch
    from guidance_probe import EVALUATOR_HELD_OUT

    from dexgrasp_system.bench.grasps import object_seed
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.perception.views import render_views
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, PlannerConfig, orthonormalize_rot6d
    from dexgrasp_system.planning.refine import esr2

    torch.set_num_threads(1)
    names = (EVALUATOR_HELD_OUT if a.names == "evaluator-held-out" else a.names).split(",")
    deltas = [float(d) for d in a.deltas.split(",")]
    config = PlannerConfig()
    planner = GraspPlanner.from_pretrained(a.weights or DEFAULT_WEIGHTS_DIR, config)
    evaluator = planner.models["evaluator"]
    rows = {d: [] for d in deltas}
    base = []
    for name in names:
        obj = build_object(find_object(name))
        for v, view in enumerate(render_views(obj.mesh.vertices, obj.mesh.faces, num_views=a.views,
                                              seed=object_seed(name))):
            res = planner.plan(view.p_OP, a.grasps, "dexs-bps-ddpms", seed=v)
            bps = planner.bps.encode(planner.bps.check_cloud(view.p_OP))

            def score(xx, bps=bps):
                return evaluator.predict_proba(xx, bps)
            with torch.no_grad():
                x0 = planner.normalizer.normalize(torch.as_tensor(res.grasps_O)).float()
                base.append(score(x0).mean().item())
                for d in deltas:
                    r = esr2(score, x0, config.esr_steps, d, torch.Generator().manual_seed(v))
                    xo = orthonormalize_rot6d(r.x_best)
                    rows[d].append((r.score_best.mean().item(), score(xo).mean().item(),
                                    (xo - r.x_best)[:, 3:9].abs().mean().item(), r.acceptance_rate.mean().item()))
    print(f"{len(names)} objects x {a.views} views x {a.grasps} grasps; "
          f"mean D of the plain samples: {np.mean(base):.3f}")
    print("| delta | D at the chain's best (as scored) | D after orthonormalising | mean abs rot6d change "
          "| acceptance |")
    print("|---|---|---|---|---|")
    for d in deltas:
        m = np.array(rows[d]).mean(axis=0)
        print(f"| {d:g} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.4f} | {m[3]:.2f} |")


if __name__ == "__main__":
    main()

"""Probe: is there local headroom for ESR, and can the evaluator find it? Simulated, on held-out objects.

ESR moves a sampled grasp by small random steps and keeps what the DexEvaluator scores best. That can only raise
`strict` success if (a) some grasp near a failing sample holds, and (b) the evaluator ranks the neighbours of one
sample by what holds. For each object and each of bench grasps' views: the plain `dexs-bps-ddpms` grasps x0
(normalised), and for each, K neighbours x0 + U(-delta, delta)^25 (ESR-1's proposal, one step of half-width
delta; rot6d orthonormalised after), all simulated under `strict` in M and scored by the shipped evaluator.
Per delta it prints:
  base          the samples' own strict success
  neighbours    the neighbours' mean success (how thick the success region is at that scale)
  best-of-K     a grasp counts as held if it or any of its K neighbours holds (the ceiling of a perfect local
                ranker with these K proposals)
  evaluator     the state D scores best among the sample and its neighbours (what an ideal ESR with this
                evaluator and these proposals would keep)
  within AUROC  over the groups (a sample and its neighbours) whose outcomes are mixed: the probability that D
                scores a held member above a failed member of the same group (0.5: blind to what a step does)
  across AUROC  the same over the samples x0 of all groups (how well D ranks different samples)

  python tools/esr_headroom_probe.py --names evaluator-held-out --deltas 0.01,0.03 --neighbours 6 \
      --out bench_results/esr_headroom/heldout.jsonl
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def pairwise_auroc(scores: np.ndarray, held: np.ndarray) -> float | None:
    """P(score of a held item > score of a failed one), ties counted half; None without both classes."""
    pos, neg = scores[held], scores[~held]
    if len(pos) == 0 or len(neg) == 0:
        return None
    diff = pos[:, None] - neg[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def within_group_auroc(scores: np.ndarray, held: np.ndarray) -> tuple[float | None, int]:
    """Pairs (held, failed) within each group (row of scores (N, K+1), held (N, K+1) bool), pooled over the groups
    with mixed outcomes: (P(held scored above failed), number of mixed groups)."""
    wins, pairs, mixed = 0.0, 0, 0
    for s, h in zip(scores, held, strict=True):
        pos, neg = s[h], s[~h]
        if len(pos) == 0 or len(neg) == 0:
            continue
        mixed += 1
        diff = pos[:, None] - neg[None, :]
        wins += float((diff > 0).sum() + 0.5 * (diff == 0).sum())
        pairs += diff.size
    return (wins / pairs if pairs else None), mixed


def summarise(lines: list[dict]) -> dict:
    """Totals over the per-(object, view, delta) lines of one delta: the rates above and the AUROCs."""
    held = np.concatenate([np.asarray(d["held"], bool) for d in lines])      # (N, K+1), column 0 the sample
    score = np.concatenate([np.asarray(d["score"], float) for d in lines])   # (N, K+1)
    within, mixed = within_group_auroc(score, held)
    pick = held[np.arange(len(held)), score.argmax(axis=1)]
    return {"grasps": int(len(held)), "base": float(held[:, 0].mean()), "neighbours": float(held[:, 1:].mean()),
            "best_of_k": float(held.any(axis=1).mean()), "evaluator_pick": float(pick.mean()),
            "within_auroc": within, "mixed_groups": mixed, "across_auroc": pairwise_auroc(score[:, 0], held[:, 0])}


def table(lines: list[dict]) -> str:
    out = ["| delta (normalised) | grasps | base % | neighbours % | best-of-K % | evaluator's pick % | within AUROC "
           "(mixed groups) | across AUROC |", "|---|---|---|---|---|---|---|---|"]
    for delta in sorted({d["delta"] for d in lines}):
        s = summarise([d for d in lines if d["delta"] == delta])
        w = "n/a" if s["within_auroc"] is None else f"{s['within_auroc']:.3f}"
        c = "n/a" if s["across_auroc"] is None else f"{s['across_auroc']:.3f}"
        out.append(f"| {delta:g} | {s['grasps']} | {100 * s['base']:.1f} | {100 * s['neighbours']:.1f} | "
                   f"{100 * s['best_of_k']:.1f} | {100 * s['evaluator_pick']:.1f} | {w} ({s['mixed_groups']}) | {c} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--names", default="evaluator-held-out",
                    help="comma-separated object names, or 'evaluator-held-out' (guidance_probe.EVALUATOR_HELD_OUT)")
    ap.add_argument("--deltas", default="0.01,0.03", help="proposal half-widths, normalised units (0.01: 2 mm)")
    ap.add_argument("--neighbours", type=int, default=6, help="K neighbours per sample")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--method", default="dexs-bps-ddpms")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, one per (object, view, delta); resumes")
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args()
    done = [json.loads(x) for x in a.out.read_text().splitlines()] if a.out.exists() else []
    if a.table_only:
        print(table(done))
        return
    if a.neighbours < 1:
        raise SystemExit("--neighbours must be >= 1")
    import torch
    from guidance_probe import EVALUATOR_HELD_OUT

    from dexgrasp_system.bench.grasps import object_seed
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.perception.views import render_views
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, orthonormalize_rot6d
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    torch.set_num_threads(1)
    names = (EVALUATOR_HELD_OUT if a.names == "evaluator-held-out" else a.names).split(",")
    deltas = [float(d) for d in a.deltas.split(",")]
    planner = GraspPlanner.from_pretrained(a.weights or DEFAULT_WEIGHTS_DIR)
    evaluator = planner.models["evaluator"]
    have = {(d["object"], d["view"], d["delta"]) for d in done}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for name in names:
        obj = build_object(find_object(name))
        sim = GraspTrialSimulator(obj, "strict")
        for v, view in enumerate(render_views(obj.mesh.vertices, obj.mesh.faces, num_views=a.views,
                                              seed=object_seed(name))):
            todo = [d for d in deltas if (name, v, d) not in have]
            if not todo:
                continue
            res = planner.plan(view.p_OP, a.grasps, a.method, seed=v)
            bps = planner.bps.encode(planner.bps.check_cloud(view.p_OP))
            x0 = planner.normalizer.normalize(torch.as_tensor(res.grasps_O)).float()
            for d in todo:
                gen = torch.Generator().manual_seed(1000 * v + int(round(1e4 * d)))
                noise = (2 * torch.rand((len(x0), a.neighbours, x0.shape[1]), generator=gen) - 1) * d
                x = torch.cat([x0[:, None], x0[:, None] + noise], dim=1).reshape(-1, x0.shape[1])  # (N (K+1), G)
                x = orthonormalize_rot6d(x)
                with torch.no_grad():
                    score = evaluator.predict_proba(x, bps).numpy()
                g_O = planner.normalizer.denormalize(x.double()).numpy()
                held = np.asarray(sim.run(transform_grasps(view.X_MO, g_O)).success, bool)
                k1 = a.neighbours + 1
                line = {"object": name, "view": v, "delta": d, "neighbours": a.neighbours,
                        "held": held.reshape(-1, k1).tolist(), "score": np.round(score.reshape(-1, k1), 5).tolist()}
                with a.out.open("a") as f:
                    f.write(json.dumps(line) + "\n")
                done.append(line)
                s = summarise([line])
                print(f"{name} view {v} delta {d:g}: base {s['base']:.2f} best-of-K {s['best_of_k']:.2f} "
                      f"pick {s['evaluator_pick']:.2f}", flush=True)
    print(table(done))


if __name__ == "__main__":
    main()

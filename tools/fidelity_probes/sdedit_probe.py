"""Where along the denoising chain does the sampler lose its training positives? (issue 19, item 11)

For each object of `bench fidelity` and each of its first views, up to N of the object's `strict` positives are
taken into the view's frame O and normalised, noised to a level t by the forward process (x_t = sqrt(abar_t) x0 +
sqrt(1 - abar_t) eps), and denoised by the planner's own sampler from there: the strided posterior-mean steps of
`-ddpms` (t, t - 20, ..., 0; no fresh noise; the planner's classifier-free guidance weight). t = 0 is the control
(the positive itself, through the normaliser and back). The plain sampler (pure noise, steps 80, 60, ..., 0) is
the last row. Every grasp is simulated under `strict` on the true mesh.

Read: if the grasps still hold after denoising from small t but not from large t, the network places a grasp
it is near well and the loss is in choosing where to go from noise (the high-noise steps); if they fail already
from small t, the low-noise steps are too imprecise to keep a grasp that holds.

    python tools/fidelity_probes/sdedit_probe.py [--weights DIR] [--levels 20,40,60,80,99] [--per-view 20]
        [--out bench_results/fidelity_sdedit.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

torch.set_num_threads(1)

from dexgrasp_system.bench.fidelity import DEFAULT_OBJECTS, SOURCES, nearest, pose_distances  # noqa: E402
from dexgrasp_system.data.loader import GraspDataset  # noqa: E402
from dexgrasp_system.grasp.frames import transform_grasps  # noqa: E402
from dexgrasp_system.models.diffusion import (  # noqa: E402
    _scale_step_variance,
    denoiser_output,
    guided_cache,
    make_scheduler,
)
from dexgrasp_system.objects import build_object  # noqa: E402
from dexgrasp_system.planning.methods import guidance_scale  # noqa: E402
from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, _key, orthonormalize_rot6d  # noqa: E402
from dexgrasp_system.sim.trial import GraspTrialSimulator  # noqa: E402

STRIDE = 20  # -ddpms: 5 strided steps of the 100, "leading" spacing: 80, 60, 40, 20, 0


@torch.no_grad()
def denoise_from(model, config, bps: torch.Tensor, x_t: torch.Tensor, t_start: int, w: float) -> torch.Tensor:
    """x_t (B, G) at train step t_start -> x0 by posterior-mean DDPM steps t_start, t_start - 20, ..., >= 0."""
    sched = make_scheduler("ddpm", config)
    _scale_step_variance(sched, 0.0)
    steps = list(range(t_start, -1, -STRIDE))
    if steps[-1] != 0:
        steps.append(0)
    sched.set_timesteps(timesteps=steps)
    cache = guided_cache(model, bps, w)
    index = torch.zeros(x_t.shape[0], dtype=torch.long)
    abar = sched.alphas_cumprod
    x = x_t
    for t in sched.timesteps:
        out = denoiser_output(model, x, int(t), cache, index, 1, w, abar[int(t)], config)
        x = sched.step(out, t, x).prev_sample
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS_DIR)
    ap.add_argument("--levels", default="20,40,60,80,99")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--per-view", type=int, default=20)
    ap.add_argument("--objects", default=",".join(DEFAULT_OBJECTS))
    ap.add_argument("--out", type=Path, default=Path("bench_results/fidelity_sdedit.md"))
    a = ap.parse_args()
    levels = [int(s) for s in a.levels.split(",")]
    planner = GraspPlanner.from_pretrained(a.weights)
    model = planner.models[_key("sampler")].eval()
    cfg = planner.config.diffusion
    w = guidance_scale(model, "ddpms", planner.config)  # the planner's own weight: 1 for a sampler without the null
    abar = make_scheduler("ddpm", cfg).alphas_cumprod.float()
    ds = GraspDataset(None, ("train",), "strict", sources=SOURCES)
    rows = ["control", *[f"t={t}" for t in levels], "plain"]
    tally = {r: {"held": 0, "n": 0, "pen": [], "start_cm": [], "start_deg": [], "nn_cm": []} for r in rows}
    per_obj: dict[str, dict[str, float]] = {}
    for name in a.objects.split(","):
        o = ds.object_grasps(name)
        pos_M = o.grasps_M[o.labels].astype(np.float64)
        sim = GraspTrialSimulator(build_object(o.spec), "strict")
        per_obj[name] = {}
        for v in range(a.views):
            p_OP, X_MO = ds.cloud(name, v)
            rng = np.random.default_rng(v)
            pick = pos_M[rng.choice(len(pos_M), min(a.per_view, len(pos_M)), replace=False)]
            g_O = transform_grasps(np.linalg.inv(X_MO), pick)
            x0 = planner.normalizer.normalize(torch.as_tensor(g_O)).float()
            bps = planner.bps.encode(planner.bps.check_cloud(p_OP)).float()
            gen = torch.Generator().manual_seed(1000 + v)
            eps = torch.randn(x0.shape, generator=gen)
            for r in rows:
                if r == "control":
                    x = x0
                elif r == "plain":
                    res = planner.plan(p_OP, len(pick), "dexs-bps-ddpms", seed=v)
                    x = planner.normalizer.normalize(torch.as_tensor(res.grasps_O)).float()
                else:
                    t = int(r[2:])
                    x = denoise_from(model, cfg, bps, abar[t].sqrt() * x0 + (1 - abar[t]).sqrt() * eps, t, w)
                g = transform_grasps(X_MO, planner.normalizer.denormalize(orthonormalize_rot6d(x).double()).numpy())
                out = sim.run(g)
                d_cm, d_deg = pose_distances(g, pick)
                nn_cm, _ = nearest(g, pos_M)
                k = tally[r]
                k["held"] += int(out.success.sum())
                k["n"] += len(g)
                k["pen"] += list(100 * out.initial_penetration_m)
                if r != "plain":
                    k["start_cm"] += list(np.diag(d_cm))
                    k["start_deg"] += list(np.diag(d_deg))
                k["nn_cm"] += list(nn_cm)
                per_obj[name][r] = per_obj[name].get(r, 0.0) + float(out.success.sum())
        print(name, {r: per_obj[name][r] for r in rows}, flush=True)
    lines = [f"### Denoising the positives from noise level t (`tools/fidelity_probes/sdedit_probe.py --weights "
             f"{a.weights}`)",
             "", f"{len(per_obj)} train objects x {a.views} views x up to {a.per_view} positives; guidance w {w}; "
             "every grasp simulated under `strict`.", "",
             "| start | abar_t | grasps | strict % | median pen cm | moved from its positive: median cm / deg | "
             "nearest positive, median cm |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        k = tally[r]
        ab = "" if r in ("control", "plain") else f"{float(abar[int(r[2:])]):.2f}"
        moved = "" if r == "plain" else f"{np.median(k['start_cm']):.2f} / {np.median(k['start_deg']):.1f}"
        lines.append(f"| {r} | {ab} | {k['n']} | {100 * k['held'] / k['n']:.1f} | {np.median(k['pen']):.2f} | "
                     f"{moved} | {np.median(k['nn_cm']):.2f} |")
    lines += ["", "Held per object (grasps):", "", "| object | " + " | ".join(rows) + " |",
              "|---|" + "---|" * len(rows)]
    for name, d in per_obj.items():
        lines.append(f"| {name} | " + " | ".join(f"{int(d[r])}" for r in rows) + " |")
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

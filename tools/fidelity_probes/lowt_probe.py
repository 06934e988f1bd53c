"""How precisely does a trained sampler denoise its own training positives, per noise level? (issue 19, item 11)

On the `bench fidelity` objects' strict positives in every dataset view (the training table), x_t is drawn by
the forward process at fixed t and the network's one-shot clean-grasp estimate x0_hat(x_t, t) is compared with
x0, beside two references: doing nothing (x_t / sqrt(abar_t), the noise itself) and the exact posterior mean over
the view's own positives (what a denoiser that memorised its data would say). Errors: the hand root's distance
in cm (median over items) and the joints' mean absolute error in degrees (median).

    python tools/fidelity_probes/lowt_probe.py [--weights DIR] [--items 4096] [--out FILE.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

torch.set_num_threads(1)

from dexgrasp_system.bench.fidelity import DEFAULT_OBJECTS, SOURCES  # noqa: E402
from dexgrasp_system.data.loader import GraspDataset  # noqa: E402
from dexgrasp_system.grasp.representation import P_SLICE, Q_SLICE  # noqa: E402
from dexgrasp_system.models.diffusion import denoiser_output, guided_cache, make_scheduler  # noqa: E402
from dexgrasp_system.planning.methods import guidance_scale  # noqa: E402
from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, _key  # noqa: E402
from dexgrasp_system.train.data import build_table  # noqa: E402

LEVELS = (1, 2, 5, 10, 20, 40, 60, 80, 99)


def errors(x_hat: torch.Tensor, x0: torch.Tensor, norm) -> tuple[float, float]:
    """(median hand-root error cm, median of the per-grasp mean joint error deg) between normalised grasps."""
    g_hat, g0 = norm.denormalize(x_hat.double()), norm.denormalize(x0.double())
    cm = 100 * (g_hat[:, P_SLICE] - g0[:, P_SLICE]).norm(dim=1)
    deg = torch.rad2deg((g_hat[:, Q_SLICE] - g0[:, Q_SLICE]).abs().mean(1))
    return float(cm.median()), float(deg.median())


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS_DIR)
    ap.add_argument("--items", type=int, default=4096)
    ap.add_argument("--guidance", type=float, default=None, help="classifier-free weight (default: the planner's)")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    planner = GraspPlanner.from_pretrained(a.weights)
    model = planner.models[_key("sampler")].eval()
    norm = planner.normalizer
    w = a.guidance if a.guidance is not None else guidance_scale(model, "ddpms", planner.config)
    w = w if getattr(model, "null_condition", None) is not None else 1.0  # a sampler without the null is never guided
    ds = GraspDataset(None, ("train",), "strict", sources=SOURCES)
    tab = build_table(ds, list(DEFAULT_OBJECTS), planner.bps, norm, positives_only=True)
    g = torch.Generator().manual_seed(0)
    idx = torch.randint(0, len(tab), (a.items,), generator=g)
    x0, vr = tab.x[idx].float(), tab.view_row[idx]
    eps = torch.randn(x0.shape, generator=g)
    abar = make_scheduler("ddpm", planner.config.diffusion).alphas_cumprod.float()
    bps = tab.bps.float()
    cache = guided_cache(model, bps, w)
    pred = planner.config.diffusion.prediction
    lines = [f"### One-shot denoising of the training positives (`tools/fidelity_probes/lowt_probe.py --weights "
             f"{a.weights}`)", "", f"{len(DEFAULT_OBJECTS)} `bench fidelity` objects, {a.items} (positive, view) "
             f"items of {len(tab)}; guidance w {w}; prediction `{pred}`. Hand-root error cm / "
             "joint error deg, medians.", "",
             "| t | abar_t | noise std, normalised | do nothing | the network | exact posterior mean |",
             "|---|---|---|---|---|---|"]
    for t in LEVELS:
        at = abar[t]
        xt = at.sqrt() * x0 + (1 - at).sqrt() * eps
        out = denoiser_output(model, xt, t, cache, vr, len(bps), w, at, planner.config.diffusion)
        x_hat = (xt - (1 - at).sqrt() * out) / at.sqrt() if pred == "epsilon" else out
        exact = torch.empty_like(x0)
        for r in torch.unique(vr):
            rows = (vr == r).nonzero().squeeze(1)
            pos = tab.x[tab.view_row == r].float()
            d2 = ((xt[rows, None] - at.sqrt() * pos[None]) ** 2).sum(-1)
            exact[rows] = torch.softmax(-d2 / (2 * (1 - at)), 1) @ pos
        cells = [errors(v, x0, norm) for v in (xt / at.sqrt(), x_hat, exact)]
        lines.append(f"| {t} | {float(at):.4f} | {float(((1 - at) / at).sqrt()):.3f} | "
                     + " | ".join(f"{c:.2f} / {d:.1f}" for c, d in cells) + " |")
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if a.out:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()

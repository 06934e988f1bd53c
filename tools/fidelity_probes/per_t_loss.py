"""eps L1 loss per timestep bucket on the four objects' training items: the exact (memorising)
denoiser's (`--ideal`, the floor), or a model trained here for STEPS steps.

    python tools/fidelity_probes/per_t_loss.py --ideal
    python tools/fidelity_probes/per_t_loss.py --steps 3000 --width 256 --dropout 0.1 --blocks 2
"""

import argparse
import time

import torch
from common import by_bucket, noisy_draw, published_abar, table

from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--ideal", action="store_true")
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--width", type=int, default=256)
ap.add_argument("--dropout", type=float, default=0.1)
ap.add_argument("--blocks", type=int, default=2)
args = ap.parse_args()
_, tab, _ = table()
abar = published_abar()
x0, vr, t, eps, xt, a = noisy_draw(tab, abar)
t0 = time.time()
if args.ideal:
    err = torch.zeros(len(t))
    for i in range(len(t)):  # the posterior mean over the view's positives, in closed form
        pos = tab.x[tab.view_row == vr[i]]
        w = torch.softmax(-((xt[i] - a[i].sqrt() * pos) ** 2).sum(-1) / (2 * (1 - a[i])), 0)
        e = (xt[i] - a[i].sqrt() * (w @ pos)) / (1 - a[i]).sqrt()
        err[i] = (e - eps[i]).abs().mean()
else:
    torch.manual_seed(0)
    m = DexSampler(DexSamplerConfig(width=args.width, dropout=args.dropout, num_blocks=args.blocks))
    opt = torch.optim.Adam(m.parameters(), 1e-3)
    sch = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.steps)
    g = torch.Generator().manual_seed(0)
    for _ in range(args.steps):
        _, b_vr, b_t, b_eps, b_xt, _ = noisy_draw(tab, abar, 256, g)
        loss = (m(b_xt, b_t, tab.bps, b_vr) - b_eps).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sch.step()
    m.eval()
    with torch.no_grad():
        err = (m(xt, t, tab.bps, vr) - eps).abs().mean(1)
print("ideal" if args.ideal else vars(args), "eps L1 by t-bucket [0,10) [10,30) [30,60) [60,100):",
      by_bucket(err, t), f"mean {float(err.mean()):.3f}", f"{time.time() - t0:.0f}s", flush=True)

"""Does the noise schedule blur the sampler? DDPM-100 samples from N(0, I) for the exact (memorising)
denoiser (`oracle`) or a model trained here (`learn`), under several schedules; prints the median
distance of the samples to the nearest positive (cm, deg, joints rad).

    python tools/fidelity_probes/schedule_oracle.py OBJECTS STEPS oracle|learn lin01,lin05,lin20,cos
"""

import json
import sys
import time

import numpy as np
import torch

torch.set_num_threads(1)
from common import table
from diffusers import DDPMScheduler

from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

OBJS = sys.argv[1].split(",")
STEPS = int(sys.argv[2])
MODE = sys.argv[3]  # oracle | learn
SCHEDS = sys.argv[4].split(",")
_, tab, norm = table(OBJS)
print("items", len(tab), "views", tab.bps.shape[0], flush=True)


def sched(kind):
    if kind == "lin01":
        return DDPMScheduler(100, 1e-4, 1e-2, "linear", variance_type="fixed_small", clip_sample=False)
    if kind == "lin20":
        return DDPMScheduler(100, 1e-4, 0.2, "linear", variance_type="fixed_small", clip_sample=False)
    if kind == "cos":
        return DDPMScheduler(100, beta_schedule="squaredcos_cap_v2", variance_type="fixed_small", clip_sample=False)
    if kind == "lin05":
        return DDPMScheduler(100, 1e-4, 0.05, "linear", variance_type="fixed_small", clip_sample=False)


def metrics(x, pos):
    """x (S,G), pos (P,G) normalised -> median dp cm, angle deg, dq rad to the nearest positive (L2)."""
    d = torch.cdist(x, pos)
    j = d.argmin(1)
    p = pos[j]
    gx, gp = norm.denormalize(x.double()), norm.denormalize(p.double())
    dp = (gx[:, :3] - gp[:, :3]).norm(dim=1) * 100
    Rx, Rp = rot6d_to_matrix(gx[:, 3:9], check=False), rot6d_to_matrix(gp[:, 3:9], check=False)
    c = ((Rx.transpose(1, 2) @ Rp).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2
    ang = torch.rad2deg(torch.arccos(c.clamp(-1, 1)))
    dq = (gx[:, 9:] - gp[:, 9:]).abs().mean(1)
    return float(dp.median()), float(ang.median()), float(dq.median())


def run_sampler(eps_fn, s, B, gen):
    s.set_timesteps(100)
    x = torch.randn(B, 25, generator=gen)
    for t in s.timesteps:
        e = eps_fn(x, int(t))
        x = s.step(e, t, x, generator=gen).prev_sample
    return x


res = {}
for kind in SCHEDS:
    s = sched(kind)
    abar = s.alphas_cumprod
    rows = []
    if MODE == "learn":
        torch.manual_seed(0)
        m = DexSampler(DexSamplerConfig())
        opt = torch.optim.Adam(m.parameters(), 1e-3)
        g = torch.Generator().manual_seed(0)
        t0 = time.time()
        for step in range(STEPS):
            idx = torch.randint(0, len(tab), (256,), generator=g)
            x0 = tab.x[idx]
            vr = tab.view_row[idx]
            t = torch.randint(0, 100, (256,), generator=g)
            n = torch.randn(x0.shape, generator=g)
            a = abar[t][:, None]
            xt = a.sqrt() * x0 + (1 - a).sqrt() * n
            loss = (m(xt, t, tab.bps, vr) - n).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step % 500 == 0:
                print(kind, step, float(loss), f"{time.time() - t0:.0f}s", flush=True)
        m.eval()
    for r in range(tab.bps.shape[0]):
        pos = tab.x[tab.view_row == r]
        if MODE == "oracle":

            def eps_fn(x, t, pos=pos, abar=abar):
                a = abar[t]
                d2 = ((x[:, None] - a.sqrt() * pos[None]) ** 2).sum(-1) / (2 * (1 - a))
                w = torch.softmax(-d2, 1)
                x0 = w @ pos
                return (x - a.sqrt() * x0) / (1 - a).sqrt()
        else:
            cache = m.encode_condition(tab.bps[r : r + 1])

            def eps_fn(x, t, cache=cache, m=m):
                with torch.no_grad():
                    return m.denoise(x, torch.full((x.shape[0],), t), cache, torch.zeros(x.shape[0], dtype=torch.long))

        x = run_sampler(eps_fn, s, 40, torch.Generator().manual_seed(r))
        rows.append(metrics(x, pos))
    res[kind] = np.median(np.array(rows), 0).round(2).tolist()
    print(kind, f"abar_T={float(abar[-1]):.3g}", "median dp_cm, ang_deg, dq_rad:", res[kind], flush=True)
print(json.dumps(res))

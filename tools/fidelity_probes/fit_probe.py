"""Scratch causal test: does densifying clean positives (strict-held small jitters) make the sampler's
samples hold? 4 objects, same training, strict sim of samples."""

import json
import sys
import time

import numpy as np
import torch

torch.set_num_threads(1)
from diffusers import DDPMScheduler

from dexgrasp_system.data.loader import GraspDataset, rigid_inverse
from dexgrasp_system.data.negatives import jitter_grasps
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.objects import build_object
from dexgrasp_system.sim.trial import GraspTrialSimulator

OBJS = sys.argv[3].split(",")
VIEWS = [int(v) for v in sys.argv[4].split(",")]
STEPS = int(sys.argv[1])
J = int(sys.argv[2])
ds = GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))
bps = BpsBasis.make()
norm = GraspNormalizer.from_kinematics(allegro_kinematics())
sims = {}
posM = {}
for n in OBJS:
    o = ds.object_grasps(n)
    sims[n] = GraspTrialSimulator(build_object(o.spec), "strict")
    P = o.grasps_M[o.labels].astype(np.float64)
    if J:
        t0 = time.time()
        jit = jitter_grasps(P, np.random.default_rng(1), J, 0.004, 0.04, 0.04)
        r = sims[n].run(jit)
        print(n, "dense jitters", len(jit), "held", int(r.success.sum()), f"{time.time() - t0:.0f}s", flush=True)
        P = np.concatenate([P, jit[r.success]])
    posM[n] = P
# table
B_rows, X, VR = [], [], []
for n in OBJS:
    for v in VIEWS:
        p_OP, X_MO = ds.cloud(n, v)
        B_rows.append(bps.encode(np.asarray(p_OP, np.float32))[0])
        g = transform_grasps(rigid_inverse(X_MO), posM[n])
        X.append(norm.normalize(torch.from_numpy(g)).float())
        VR.append(torch.full((len(g),), len(B_rows) - 1))
bpsT = torch.stack(B_rows)
X = torch.cat(X)
VR = torch.cat(VR)
if len(sys.argv) > 5 and sys.argv[5] == "zbps":
    mu, sd = bpsT.mean(0), bpsT.std(0).clamp_min(1e-3)
    bpsT = (bpsT - mu) / sd
    print("z-scored BPS", flush=True)
print("items", len(X), flush=True)
s = DDPMScheduler(100, 1e-4, 1e-2, "linear", variance_type="fixed_small", clip_sample=False)
abar = s.alphas_cumprod
torch.manual_seed(0)
m = DexSampler(DexSamplerConfig())
opt = torch.optim.Adam(m.parameters(), 1e-3)
g = torch.Generator().manual_seed(0)
t0 = time.time()
OBJ_OF = torch.div(VR, len(VIEWS), rounding_mode="floor")
groups = [torch.nonzero(OBJ_OF == i).flatten() for i in range(len(OBJS))]
BAL = "balanced" in sys.argv
for step in range(STEPS):
    if BAL:
        oi = torch.randint(0, len(OBJS), (256,), generator=g)
        idx = torch.stack([groups[o][torch.randint(0, len(groups[o]), (1,), generator=g)][0] for o in oi.tolist()])
    else:
        idx = torch.randint(0, len(X), (256,), generator=g)
    x0 = X[idx]
    vr = VR[idx]
    t = torch.randint(0, 100, (256,), generator=g)
    nz = torch.randn(x0.shape, generator=g)
    a = abar[t][:, None]
    loss = (m(a.sqrt() * x0 + (1 - a).sqrt() * nz, t, bpsT, vr) - nz).abs().mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    if step % 1000 == 0:
        print(step, float(loss), f"{time.time() - t0:.0f}s", flush=True)
m.eval()
out = {}
for i, n in enumerate(OBJS):
    gs = []
    for k, v in enumerate(VIEWS):
        r = i * len(VIEWS) + k
        cache = m.encode_condition(bpsT[r : r + 1])
        s.set_timesteps(100)
        gen = torch.Generator().manual_seed(v)
        x = torch.randn(20, 25, generator=gen)
        with torch.no_grad():
            for t in s.timesteps:
                x = s.step(
                    m.denoise(x, torch.full((20,), int(t)), cache, torch.zeros(20, dtype=torch.long)),
                    t,
                    x,
                    generator=gen,
                ).prev_sample
        _, X_MO = ds.cloud(n, v)
        gs.append(transform_grasps(X_MO, norm.denormalize(x.double()).numpy()))
    res = sims[n].run(np.concatenate(gs))
    out[n] = [float(res.success.mean()), float(np.median(res.initial_penetration_m) * 100)]
    print(n, "strict {:.3f}  median pen {:.2f} cm".format(*tuple(out[n])), flush=True)
print(json.dumps(out))

"""Train a throw-away DexSampler on a few training objects' dataset views, then simulate its samples
under `strict` on the true mesh: how well does it fit its own data?

    python tools/fidelity_probes/fit_probe.py --objects train_box_0001 --views 0-9 --steps 3000
    python tools/fidelity_probes/fit_probe.py --jitters 40 --balanced --width 512 --blocks 4 --dropout 0

Options change one thing at a time: the data (--jitters: strict-held small jitters per positive),
batches (--balanced: objects equally often), the condition (--bps z: z-scored), the model (--width,
--blocks, --dropout, --film), the target (--pred eps | x0 | v), the loss (--loss l1 | l2, --t-weight) and
the learning rate schedule (--lr-decay).
Prints strict success and median initial penetration (cm) per object, and one JSON line.
"""

import argparse
import json
import sys
import time

import numpy as np
import torch

torch.set_num_threads(1)
from common import views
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

FOUR = "train_box_0001,train_bottle_0001,train_sphere_0001,train_mug_0002"


ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--objects", default=FOUR)
ap.add_argument("--views", type=views, default=views("0-9"))
ap.add_argument("--eval-views", type=views, default=None, help="default: --views")
ap.add_argument("--eval-objects", default=None, help="comma-separated, a subset of --objects (default: all of them)")
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--jitters", type=int, default=0)
ap.add_argument("--balanced", action="store_true")
ap.add_argument("--bps", choices=["raw", "z"], default="raw")
ap.add_argument("--width", type=int, default=256)
ap.add_argument("--blocks", type=int, default=2)
ap.add_argument("--dropout", type=float, default=0.1)
ap.add_argument("--film", action="store_true", help="the condition also as FiLM in every residual block")
ap.add_argument("--loss", choices=["l1", "l2"], default="l1")
ap.add_argument("--t-weight", choices=["uniform", "minsnr5"], default="uniform",
                help="loss weight over timesteps: uniform, or min(SNR_t, 5) / 5 (low noise weighs most)")
ap.add_argument("--pred", choices=["eps", "x0", "v"], default="eps")
ap.add_argument("--lr", type=float, default=1e-3)
ap.add_argument("--lr-decay", choices=["none", "cosine"], default="none")
ap.add_argument("--batch", type=int, default=256)
args = ap.parse_args()
OBJS, VIEWS = args.objects.split(","), args.views
EVAL = args.eval_views or VIEWS
EVAL_OBJS = args.eval_objects.split(",") if args.eval_objects else OBJS
if set(EVAL_OBJS) - set(OBJS):
    raise SystemExit(f"--eval-objects {sorted(set(EVAL_OBJS) - set(OBJS))} are not among --objects")

ds = GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))
bps = BpsBasis.make()
norm = GraspNormalizer.from_kinematics(allegro_kinematics())
sims, posM = {}, {}
for n in OBJS:
    o = ds.object_grasps(n)
    sims[n] = GraspTrialSimulator(build_object(o.spec), "strict")
    P = o.grasps_M[o.labels].astype(np.float64)
    if args.jitters:
        jit = jitter_grasps(P, np.random.default_rng(1), args.jitters, 0.004, 0.04, 0.04)
        r = sims[n].run(jit)
        print(n, "held jitters", int(r.success.sum()), "of", len(jit), flush=True)
        P = np.concatenate([P, jit[r.success]])
    posM[n] = P
rows_bps, X, VR, OBJ = [], [], [], []
row_of = {}
for i, n in enumerate(OBJS):
    for v in sorted(set(VIEWS) | set(EVAL)):
        p_OP, X_MO = ds.cloud(n, v)
        row_of[(n, v)] = len(rows_bps)
        rows_bps.append(bps.encode(np.asarray(p_OP, np.float32))[0])
        if v in VIEWS:
            g = transform_grasps(rigid_inverse(X_MO), posM[n])
            X.append(norm.normalize(torch.from_numpy(g)).float())
            VR.append(torch.full((len(g),), len(rows_bps) - 1))
            OBJ.append(torch.full((len(g),), i))
bpsT, X, VR, OBJ = torch.stack(rows_bps), torch.cat(X), torch.cat(VR), torch.cat(OBJ)
if args.bps == "z":
    bpsT = (bpsT - bpsT.mean(0)) / bpsT.std(0).clamp_min(1e-3)
print("items", len(X), "args", vars(args), flush=True)

sched = DDPMScheduler(100, 1e-4, 1e-2, "linear", variance_type="fixed_small", clip_sample=False)
abar = sched.alphas_cumprod
torch.manual_seed(0)
model = DexSampler(DexSamplerConfig(width=args.width, num_blocks=args.blocks, dropout=args.dropout,
                                         film=args.film))
opt = torch.optim.Adam(model.parameters(), args.lr)
lr_sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.steps) if args.lr_decay == "cosine" else None
gen = torch.Generator().manual_seed(0)
groups = [torch.nonzero(OBJ == i).flatten() for i in range(len(OBJS))]
t0 = time.time()
for step in range(args.steps):
    if args.balanced:
        oi = torch.randint(0, len(OBJS), (args.batch,), generator=gen)
        pick = torch.rand(args.batch, generator=gen)
        idx = torch.stack([groups[o][int(p * len(groups[o]))] for o, p in zip(oi.tolist(), pick.tolist(), strict=True)])
    else:
        idx = torch.randint(0, len(X), (args.batch,), generator=gen)
    x0, vr = X[idx], VR[idx]
    t = torch.randint(0, 100, (args.batch,), generator=gen)
    eps = torch.randn(x0.shape, generator=gen)
    a = abar[t][:, None]
    out = model(a.sqrt() * x0 + (1 - a).sqrt() * eps, t, bpsT, vr)
    target = {"eps": eps, "x0": x0, "v": a.sqrt() * eps - (1 - a).sqrt() * x0}[args.pred]
    err = (out - target).abs() if args.loss == "l1" else (out - target).square()
    w = (a / (1 - a)).clamp(max=5.0) / 5.0 if args.t_weight == "minsnr5" else torch.ones_like(a)
    loss = (w * err).mean() / w.mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    if lr_sched is not None:
        lr_sched.step()
    if step % 1000 == 0:
        print(step, f"{float(loss):.3f}", f"{time.time() - t0:.0f}s", flush=True)
model.eval()


def eps_of(out, x, t):
    """The model's output at x_t -> its eps estimate (what the DDPM step takes)."""
    a = abar[t]
    if args.pred == "eps":
        return out
    if args.pred == "x0":
        return (x - a.sqrt() * out) / (1 - a).sqrt()
    return a.sqrt() * out + (1 - a).sqrt() * x  # v: eps = sqrt(abar) v + sqrt(1 - abar) x_t


result = {}
for n in EVAL_OBJS:
    gs = []
    for v in EVAL:
        cache = model.encode_condition(bpsT[row_of[(n, v)]:row_of[(n, v)] + 1])
        sched.set_timesteps(100)
        g = torch.Generator().manual_seed(v)
        x = torch.randn(20, 25, generator=g)
        with torch.no_grad():
            for t in sched.timesteps:
                out = model.denoise(x, torch.full((20,), int(t)), cache, torch.zeros(20, dtype=torch.long))
                x = sched.step(eps_of(out, x, int(t)), t, x, generator=g).prev_sample
        _, X_MO = ds.cloud(n, v)
        gs.append(transform_grasps(X_MO, norm.denormalize(x.double()).numpy()))
    res = sims[n].run(np.concatenate(gs))
    result[n] = [round(float(res.success.mean()), 3), round(float(np.median(res.initial_penetration_m) * 100), 2)]
    print(n, f"strict {result[n][0]:.3f}  median pen {result[n][1]:.2f} cm", flush=True)
print(json.dumps({"args": " ".join(sys.argv[1:]), "result": result, "train_s": round(time.time() - t0)}))

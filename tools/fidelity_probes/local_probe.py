"""Does a denoiser that sees the cloud *at the current hand* fit its own positives better?

The shipped DexSampler reads the cloud only through its BPS (4096 distances from fixed basis points about
1.5 cm apart), and its one-shot clean-grasp estimate at low noise is no better than its input
(lowt_probe.py): it cannot say to below a centimetre where the surface is. CR (planning/cloud_refine.py)
adds exactly that signal by hand, after sampling, and lifts `bench fidelity` from 50 % to 72 %.

This probe trains two throw-away samplers side by side on the same items, noise and seed (x0 target,
FiLM, L1: the recipe's first stage, small): the plain one, and one whose grasp token also receives, at
every step, the local geometry of x_t's hand: for each of the hand's 106 contact candidates
(hand.contact_candidates), the offset to its nearest cloud point in the hand frame H and its length (in units
of 5 cm, clamped). The extra input enters through a zero-initialised MLP, so both start as the same network.
Both are then sampled (100 DDPM steps) on the same views and simulated under `strict`.

    python tools/fidelity_probes/local_probe.py --steps 3000 --objects train_box_0001,train_mug_0002
Prints strict success and median penetration per object and arm, and one JSON line.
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
from torch import nn

from dexgrasp_system.data.loader import GraspDataset
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.grasp.representation import GraspNormalizer, split_grasps
from dexgrasp_system.hand import allegro_kinematics, contact_candidates
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.objects import build_object
from dexgrasp_system.sim.trial import GraspTrialSimulator
from dexgrasp_system.train.data import build_table

FOUR = "train_box_0001,train_bottle_0001,train_sphere_0001,train_mug_0002"
SCALE_M = 0.05  # feature unit
CLAMP = 4.0


class LocalGeometry:
    """x_t (B, 25) normalised, clouds (B, N, 3) in O -> (B, 4 P) features of each contact candidate's nearest
    cloud point: the offset in H and its length, over SCALE_M, clamped to CLAMP."""

    def __init__(self, norm: GraspNormalizer):
        self.kin, self.norm = allegro_kinematics(), norm
        self.cand = contact_candidates(self.kin)
        self.num_features = 4 * len(self.cand)

    @torch.no_grad()
    def __call__(self, x_t: torch.Tensor, clouds: torch.Tensor) -> torch.Tensor:
        g = self.norm.denormalize(x_t.double()).float()
        g[:, 3:9] = g[:, 3:9] + 1e-6  # a rot6d of pure noise is never degenerate, but keep Gram-Schmidt safe
        p, R, q = split_grasps(g)
        p_HC = self.cand.posed(self.kin, q)  # (B, P, 3)
        p_OC = torch.einsum("bij,bpj->bpi", R, p_HC) + p[:, None]
        idx = torch.cdist(p_OC, clouds).argmin(dim=-1)  # (B, P)
        near = torch.gather(clouds, 1, idx[..., None].expand(-1, -1, 3))
        off_H = torch.einsum("bji,bpj->bpi", R, near - p_OC)  # R^T (near - p)
        f = torch.cat([off_H, off_H.norm(dim=-1, keepdim=True)], dim=-1) / SCALE_M
        return f.clamp(-CLAMP, CLAMP).reshape(len(x_t), -1)


class LocalSampler(DexSampler):
    """DexSampler whose first hidden state also gets MLP(local geometry of x_t); the MLP's last layer starts at 0."""

    def __init__(self, config: DexSamplerConfig, num_features: int):
        super().__init__(config)
        w = config.width
        self.local = nn.Sequential(nn.Linear(num_features, 2 * w), nn.SiLU(), nn.Linear(2 * w, w))
        nn.init.zeros_(self.local[2].weight)
        nn.init.zeros_(self.local[2].bias)

    def denoise_local(self, x_t, t, cache, cloud_index, feats):
        h = self.x_in(x_t) + self.local(feats)
        biases = self._time_biases(t)
        for i, (res, tr) in enumerate(zip(self.res_blocks, self.transformers, strict=True)):
            h = res(h, biases[i], None if cache.film is None else cache.film[i].index_select(0, cloud_index))
            h = tr(h, cache.keys[i].index_select(0, cloud_index), cache.values[i].index_select(0, cloud_index))
        return self.out(h)


ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--objects", default=FOUR)
ap.add_argument("--views", type=views, default=views("0-9"))
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--batch", type=int, default=256)
ap.add_argument("--lr", type=float, default=1e-3)
ap.add_argument("--cloud-points", type=int, default=1024, help="cloud points the features search (a fixed subset)")
ap.add_argument("--arms", default="plain,local")
args = ap.parse_args()
OBJS = args.objects.split(",")

ds = GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))
norm = GraspNormalizer.from_kinematics(allegro_kinematics())


class Views:
    """GraspDataset restricted to --views (build_table encodes every view of an object)."""

    object_names = OBJS

    def object_grasps(self, o):
        og = ds.object_grasps(o)
        return type("OG", (), {"labels": og.labels, "X_MC": og.X_MC[: max(args.views) + 1]})()

    def cloud(self, o, v):
        return ds.cloud(o, v)

    def grasps_in_O(self, o, v):
        return ds.grasps_in_O(o, v)


tab = build_table(Views(), OBJS, BpsBasis.make(), norm, positives_only=True, keep_clouds=True)
# the table's rows are (object, view) in order, every view up to max(--views); the items keep --views only
row_key = [(o, v) for o in OBJS for v in range(max(args.views) + 1)
           if np.asarray(ds.object_grasps(o).labels, bool).any()]
sel = torch.tensor([row_key[r][1] in args.views for r in tab.view_row.tolist()])
X, VR = tab.x[sel], tab.view_row[sel]
sub = torch.randperm(tab.clouds.shape[1], generator=torch.Generator().manual_seed(0))[: args.cloud_points]
CLOUDS = tab.clouds[:, sub]
local = LocalGeometry(norm)
print("items", len(X), "views", len(row_key), "args", vars(args), flush=True)

sched = DDPMScheduler(100, 1e-4, 1e-2, "linear", variance_type="fixed_small", clip_sample=False)
abar = sched.alphas_cumprod
cfg = DexSamplerConfig(film=True)
arms = args.arms.split(",")
models, opts = {}, {}
for arm in arms:
    torch.manual_seed(0)  # the same initial weights in both arms (the local MLP is extra, and starts at 0)
    models[arm] = LocalSampler(cfg, local.num_features) if arm == "local" else DexSampler(cfg)
    if arm == "local":
        ref = DexSampler(cfg) if "plain" not in models else models["plain"]
        models[arm].load_state_dict(ref.state_dict(), strict=False)
    opts[arm] = torch.optim.Adam(models[arm].parameters(), args.lr)
gen = torch.Generator().manual_seed(0)
t0 = time.time()
secs = dict.fromkeys(arms, 0.0)
for step in range(args.steps):
    idx = torch.randint(0, len(X), (args.batch,), generator=gen)
    x0, vr = X[idx], VR[idx]
    t = torch.randint(0, 100, (args.batch,), generator=gen)
    eps = torch.randn(x0.shape, generator=gen)
    a = abar[t][:, None]
    x_t = a.sqrt() * x0 + (1 - a).sqrt() * eps
    for arm in arms:
        s = time.time()
        m = models[arm]
        rows, ci = torch.unique(vr, return_inverse=True)
        cache = m.encode_condition(tab.bps[rows])
        if arm == "local":
            out = m.denoise_local(x_t, t, cache, ci, local(x_t, CLOUDS[vr]))
        else:
            out = m.denoise(x_t, t, cache, ci)
        loss = (out - x0).abs().mean()
        opts[arm].zero_grad()
        loss.backward()
        opts[arm].step()
        secs[arm] += time.time() - s
        if step % 500 == 0:
            print(step, arm, f"{float(loss):.4f}", f"{secs[arm]:.0f}s", flush=True)

result = {}
sims = {n: GraspTrialSimulator(build_object(ds.object_grasps(n).spec), "strict") for n in OBJS}
for arm in arms:
    m = models[arm].eval()
    for n in OBJS:
        gs = []
        for v in args.views:
            r = row_key.index((n, v))
            cache = m.encode_condition(tab.bps[r:r + 1])
            sched.set_timesteps(100)
            g = torch.Generator().manual_seed(v)
            x = torch.randn(20, 25, generator=g)
            zero = torch.zeros(20, dtype=torch.long)
            with torch.no_grad():
                for tt in sched.timesteps:
                    tb = torch.full((20,), int(tt))
                    if arm == "local":
                        out = m.denoise_local(x, tb, cache, zero, local(x, CLOUDS[r].expand(20, -1, -1)))
                    else:
                        out = m.denoise(x, tb, cache, zero)
                    ab = abar[int(tt)]
                    e = (x - ab.sqrt() * out) / (1 - ab).sqrt()  # the x0 output's eps
                    x = sched.step(e, tt, x, generator=g).prev_sample
            _, X_MO = ds.cloud(n, v)
            gs.append(transform_grasps(X_MO, norm.denormalize(x.double()).numpy()))
        res = sims[n].run(np.concatenate(gs))
        result[f"{arm}/{n}"] = [round(float(res.success.mean()), 3),
                                round(float(np.median(res.initial_penetration_m) * 100), 2)]
        print(arm, n, f"strict {result[f'{arm}/{n}'][0]:.3f}  median pen {result[f'{arm}/{n}'][1]:.2f} cm", flush=True)
    held = [result[f"{arm}/{n}"][0] for n in OBJS]
    print(arm, "mean strict", f"{np.mean(held):.3f}", flush=True)
print(json.dumps({"args": " ".join(sys.argv[1:]), "result": result, "train_s": {a: round(s) for a, s in secs.items()}}))

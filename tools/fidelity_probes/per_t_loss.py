"""Learned vs ideal eps-loss per timestep bucket, for a model trained in-process (4 objects)."""

import sys
import time

import torch

torch.set_num_threads(1)
from diffusers import DDPMScheduler

from dexgrasp_system.data.loader import GraspDataset
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.train.data import build_table

ds = GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))
tab = build_table(
    ds,
    ["train_box_0001", "train_bottle_0001", "train_sphere_0001", "train_mug_0002"],
    BpsBasis.make(),
    GraspNormalizer.from_kinematics(allegro_kinematics()),
    positives_only=True,
)
abar = DDPMScheduler(100, 1e-4, 1e-2, "linear").alphas_cumprod
STEPS = int(sys.argv[1])
width = int(sys.argv[2])
drop = float(sys.argv[3])
blocks = int(sys.argv[4])
torch.manual_seed(0)
m = DexSampler(DexSamplerConfig(width=width, dropout=drop, num_blocks=blocks))
opt = torch.optim.Adam(m.parameters(), 1e-3)
sch = torch.optim.lr_scheduler.CosineAnnealingLR(opt, STEPS)
g = torch.Generator().manual_seed(0)
t0 = time.time()
for _ in range(STEPS):
    idx = torch.randint(0, len(tab), (256,), generator=g)
    x0 = tab.x[idx]
    vr = tab.view_row[idx]
    t = torch.randint(0, 100, (256,), generator=g)
    n = torch.randn(x0.shape, generator=g)
    a = abar[t][:, None]
    loss = (m(a.sqrt() * x0 + (1 - a).sqrt() * n, t, tab.bps, vr) - n).abs().mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    sch.step()
m.eval()
g = torch.Generator().manual_seed(0)
idx = torch.randint(0, len(tab), (4096,), generator=g)
x0 = tab.x[idx]
vr = tab.view_row[idx]
t = torch.randint(0, 100, (4096,), generator=g)
n = torch.randn(x0.shape, generator=g)
a = abar[t][:, None]
with torch.no_grad():
    err = (m(a.sqrt() * x0 + (1 - a).sqrt() * n, t, tab.bps, vr) - n).abs().mean(1)
out = [f"{float(err[(t >= lo) & (t < hi)].mean()):.3f}" for lo, hi in ((0, 10), (10, 30), (30, 60), (60, 100))]
print(
    sys.argv[1:],
    "learned L1 by t-bucket [0,10) [10,30) [30,60) [60,100):",
    out,
    f"mean {float(err.mean()):.3f}",
    f"{time.time() - t0:.0f}s",
    flush=True,
)
torch.save(m.state_dict(), f"/tmp/m_{'_'.join(sys.argv[1:])}.pt")

import torch

torch.set_num_threads(1)
from diffusers import DDPMScheduler

from dexgrasp_system.data.loader import GraspDataset
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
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
g = torch.Generator().manual_seed(0)
idx = torch.randint(0, len(tab), (4096,), generator=g)
x0 = tab.x[idx]
vr = tab.view_row[idx]
t = torch.randint(0, 100, (4096,), generator=g)
n = torch.randn(x0.shape, generator=g)
a = abar[t][:, None]
xt = a.sqrt() * x0 + (1 - a).sqrt() * n
err = torch.zeros(4096)
for i in range(4096):
    pos = tab.x[tab.view_row == vr[i]]
    d2 = ((xt[i] - a[i].sqrt() * pos) ** 2).sum(-1) / (2 * (1 - a[i]))
    w = torch.softmax(-d2, 0)
    x0h = w @ pos
    e = (xt[i] - a[i].sqrt() * x0h) / (1 - a[i]).sqrt()
    err[i] = (e - n[i]).abs().mean()
for lo, hi in ((0, 10), (10, 30), (30, 60), (60, 100)):
    m = (t >= lo) & (t < hi)
    print(f"t in [{lo},{hi}): ideal L1 {err[m].mean():.3f}")
print("ideal mean L1", float(err.mean()))

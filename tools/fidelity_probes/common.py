"""What the probes share: the four training objects' table (their strict positives, every dataset view
BPS-encoded) and the published noise schedule."""

import torch

torch.set_num_threads(1)
from diffusers import DDPMScheduler

from dexgrasp_system.data.loader import GraspDataset
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.train.data import build_table

FOUR = ("train_box_0001", "train_bottle_0001", "train_sphere_0001", "train_mug_0002")
BUCKETS = ((0, 10), (10, 30), (30, 60), (60, 100))  # timestep ranges of the per-t loss tables


def dataset() -> GraspDataset:
    return GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))


def table(objects=FOUR, ds=None):
    """(dataset, FeatureTable of the objects' strict positives in every view, normaliser)."""
    ds = ds or dataset()
    norm = GraspNormalizer.from_kinematics(allegro_kinematics())
    return ds, build_table(ds, list(objects), BpsBasis.make(), norm, positives_only=True), norm


def published_abar() -> torch.Tensor:
    """abar_t of the published schedule: DDPM, T = 100, linear beta 1e-4 .. 1e-2."""
    return DDPMScheduler(100, 1e-4, 1e-2, "linear").alphas_cumprod


def noisy_draw(tab, abar, n: int = 4096, g: torch.Generator | None = None):
    """n training items noised at uniform timesteps: (x0, view_row, t, eps, x_t, abar_t (n, 1)); draws
    items, then timesteps, then noise from g (default: a fresh generator seeded 0)."""
    g = g if g is not None else torch.Generator().manual_seed(0)
    idx = torch.randint(0, len(tab), (n,), generator=g)
    x0, vr = tab.x[idx], tab.view_row[idx]
    t = torch.randint(0, 100, (n,), generator=g)
    eps = torch.randn(x0.shape, generator=g)
    a = abar[t][:, None]
    return x0, vr, t, eps, a.sqrt() * x0 + (1 - a).sqrt() * eps, a


def by_bucket(err: torch.Tensor, t: torch.Tensor) -> list[str]:
    return [f"{float(err[(t >= lo) & (t < hi)].mean()):.3f}" for lo, hi in BUCKETS]


def views(text: str) -> list[int]:
    """A --views argument: "0-9" (inclusive) or "0,3,5"."""
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",")]

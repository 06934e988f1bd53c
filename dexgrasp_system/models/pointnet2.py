"""PointNet++ (Qi et al. 2017) set-abstraction encoder of a raw cloud into context tokens (DexS-PN2).

Two set-abstraction (SA) levels (farthest point sampling, ball query grouping, a shared MLP on
local coordinates + features, max pool over each group) and a global SA (shared MLP on all
points, max pool), then a linear map of the global feature to T tokens of width D.
Shapes: B batch, N points, S sampled centroids, M points per group, C channels, T tokens, D width.
Clouds are p_OP in metres, in the observation frame O (centred at the object centroid).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dexgrasp_system.models.layers import check_positive


@dataclass(frozen=True)
class PointNet2Config:
    num_centroids: tuple[int, int] = (512, 128)  # S per SA level
    radii: tuple[float, float] = (0.02, 0.04)  # metres: ball-query radius per SA level
    group_size: tuple[int, int] = (32, 64)  # M per SA level
    mlp1: tuple[int, ...] = (64, 64, 128)  # shared MLP widths, SA level 1
    mlp2: tuple[int, ...] = (128, 128, 256)  # SA level 2
    mlp_global: tuple[int, ...] = (256, 512, 1024)  # global SA

    @classmethod
    def compact(cls) -> PointNet2Config:
        """A CPU-sized encoder: 256/64 centroids, groups of 16/32, half-width MLPs; about 1/14 of the
        standard one's multiply-adds per cloud (58M vs 840M), which is what a training step pays per view."""
        return cls(num_centroids=(256, 64), radii=(0.02, 0.04), group_size=(16, 32), mlp1=(32, 32, 64),
                   mlp2=(64, 64, 128), mlp_global=(128, 256, 512))

    def __post_init__(self):
        for name in ("num_centroids", "radii", "group_size"):
            v = getattr(self, name)
            if len(v) != 2:
                raise ValueError(f"{name}={v} must have one entry per SA level (2)")
            check_positive(**{f"{name}[{i}]": x for i, x in enumerate(v)})
        for name in ("mlp1", "mlp2", "mlp_global"):
            v = getattr(self, name)
            if len(v) == 0:
                raise ValueError(f"{name}={v} must have at least one layer")
            check_positive(**{f"{name}[{i}]": x for i, x in enumerate(v)})
        if self.num_centroids[1] > self.num_centroids[0]:
            raise ValueError(f"{self.num_centroids=} must not grow from level 1 to level 2")


def farthest_point_sample(p: torch.Tensor, num: int) -> torch.Tensor:
    """Indices (B, num) by farthest point sampling from point 0, batched; ties go to the lowest index.

    Same rule as dexgrasp_system.perception.sampling.farthest_point_indices (start_index=0), in torch
    so it runs on the model's device.
    """
    B, N, _ = p.shape
    if not 1 <= num <= N:
        raise ValueError(f"farthest point sampling needs 1 <= {num=} <= number of points {N}")
    chosen = torch.zeros(B, num, dtype=torch.long, device=p.device)
    min_sq = torch.full((B, N), float("inf"), dtype=p.dtype, device=p.device)
    i = torch.zeros(B, dtype=torch.long, device=p.device)
    rows = torch.arange(B, device=p.device)
    for k in range(num):
        chosen[:, k] = i
        d_sq = ((p - p[rows, i][:, None]) ** 2).sum(-1)
        min_sq = torch.minimum(min_sq, d_sq)
        i = min_sq.argmax(dim=1)
    return chosen


def ball_query(p: torch.Tensor, centroids: torch.Tensor, radius: float, group_size: int) -> torch.Tensor:
    """Indices (B, S, M) of the first M points (by index) within radius of each centroid.

    Groups with fewer than M points are padded with their first point, as in the reference
    implementation. Each centroid is itself a cloud point, so no group is empty.
    """
    N = p.shape[1]
    d_sq = torch.cdist(centroids, p) ** 2  # (B, S, N)
    idx = torch.arange(N, device=p.device).expand_as(d_sq)
    idx = torch.where(d_sq <= radius**2, idx, N)
    idx = idx.sort(dim=-1).values[..., :group_size]
    if idx.shape[-1] < group_size:  # fewer points than the group size: pad the index set
        idx = torch.cat([idx, idx.new_full((*idx.shape[:2], group_size - idx.shape[-1]), N)], dim=-1)
    first = idx[..., :1]
    return torch.where(idx == N, first, idx)


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, ...) -> (B, ..., C)."""
    B = x.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(x, 1, flat[..., None].expand(-1, -1, x.shape[-1]))
    return out.reshape(*idx.shape, x.shape[-1])


def _shared_mlp(c_in: int, widths: tuple[int, ...]) -> nn.Sequential:
    """1x1 convolutions with BatchNorm + ReLU over (B, C, S, M) groups."""
    layers: list[nn.Module] = []
    for c in widths:
        layers += [nn.Conv2d(c_in, c, 1), nn.BatchNorm2d(c), nn.ReLU()]
        c_in = c
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """(p (B, N, 3), features (B, N, C) | None) -> (centroids (B, S, 3), features (B, S, C'))."""

    def __init__(self, num_centroids: int, radius: float, group_size: int, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        self.num_centroids, self.radius, self.group_size = num_centroids, radius, group_size
        self.mlp = _shared_mlp(c_in + 3, widths)

    def forward(self, p: torch.Tensor, f: torch.Tensor | None):
        S = min(self.num_centroids, p.shape[1])
        c = _gather(p, farthest_point_sample(p.detach(), S))  # (B, S, 3)
        idx = ball_query(p.detach(), c.detach(), self.radius, self.group_size)  # (B, S, M)
        local = _gather(p, idx) - c[:, :, None]  # (B, S, M, 3), metres relative to the centroid
        h = local if f is None else torch.cat([local, _gather(f, idx)], dim=-1)
        h = self.mlp(h.permute(0, 3, 1, 2))  # (B, C', S, M)
        return c, h.max(dim=-1).values.transpose(1, 2)


class PointNet2Encoder(nn.Module):
    """Cloud p_OP (B, N, 3), metres in O -> context tokens (B, T, D)."""

    def __init__(self, config: PointNet2Config, num_tokens: int, width: int):
        super().__init__()
        self.config, self.num_tokens, self.width = config, num_tokens, width
        c = config
        self.sa1 = SetAbstraction(c.num_centroids[0], c.radii[0], c.group_size[0], 0, c.mlp1)
        self.sa2 = SetAbstraction(c.num_centroids[1], c.radii[1], c.group_size[1], c.mlp1[-1], c.mlp2)
        self.sa_global = _shared_mlp(c.mlp2[-1] + 3, c.mlp_global)
        self.to_tokens = nn.Linear(c.mlp_global[-1], num_tokens * width)

    def forward(self, p_OP: torch.Tensor) -> torch.Tensor:
        if p_OP.ndim != 3 or p_OP.shape[2] != 3:
            raise ValueError(f"PointNet++ expects clouds p_OP of shape (B, N, 3), got {tuple(p_OP.shape)}")
        if not torch.isfinite(p_OP).all():
            raise ValueError("cloud p_OP contains NaN or infinite points")
        p1, f1 = self.sa1(p_OP, None)
        p2, f2 = self.sa2(p1, f1)
        h = torch.cat([p2, f2], dim=-1).transpose(1, 2)[..., None]  # (B, C, S, 1)
        g = self.sa_global(h).amax(dim=(2, 3))  # (B, C_global)
        return self.to_tokens(g).reshape(-1, self.num_tokens, self.width)

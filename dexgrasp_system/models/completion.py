"""ShapeCompleter: the hidden side of an object, predicted from one partial view (beyond the paper).

CR (planning/cloud_refine.py) can only keep the hand out of what the camera saw, and the learned grasps'
penetration is mostly into the side it did not see (bench_results/completion_probe.md: CR against the true
complete surface lifts dexs-bps under `strict` from 19 % to 51 %; against the view alone it does not
help). This model gives CR a stand-in for that surface: from the view's BPS encoding (models/bps.py, the
samplers' own input) an MLP regresses P points of the whole object surface in the view's frame O, trained
on our objects' complete clouds (perception/complete.py) with the symmetric Chamfer distance (the mean
nearest-neighbour distance, metres, both ways), as PCN's coarse decoder does.

Shapes: B clouds, K BPS features, P predicted points.
"""

from __future__ import annotations

import dataclasses as dc

import torch
from torch import nn


@dc.dataclass(frozen=True)
class ShapeCompleterConfig:
    num_bps: int = 4096
    hidden: int = 256  # the BPS code's first (and widest) layer
    latent: int = 256
    decoder_hidden: int = 512
    num_points: int = 512  # P
    scale_m: float = 0.2  # BPS distances are divided by it and outputs multiplied: metres <-> unit scale

    def __post_init__(self):
        for name in ("num_bps", "hidden", "latent", "decoder_hidden", "num_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"ShapeCompleterConfig.{name}={v!r} must be a positive integer")
        if not self.scale_m > 0:
            raise ValueError(f"ShapeCompleterConfig.scale_m={self.scale_m} must be > 0")


class ShapeCompleter(nn.Module):
    family = "completion"

    def __init__(self, config: ShapeCompleterConfig | None = None):
        super().__init__()
        self.config = c = config or ShapeCompleterConfig()
        self.net = nn.Sequential(
            nn.Linear(c.num_bps, c.hidden), nn.SiLU(), nn.Linear(c.hidden, c.latent), nn.SiLU(),
            nn.Linear(c.latent, c.decoder_hidden), nn.SiLU(), nn.Linear(c.decoder_hidden, 3 * c.num_points))

    def forward(self, bps: torch.Tensor) -> torch.Tensor:
        """BPS features (B, K), metres -> predicted surface points (B, P, 3), metres in O."""
        if bps.ndim != 2 or bps.shape[1] != self.config.num_bps:
            raise ValueError(f"ShapeCompleter expects BPS features (B, {self.config.num_bps}), got {tuple(bps.shape)}")
        s = self.config.scale_m
        return self.net(bps / s).reshape(len(bps), self.config.num_points, 3) * s

    def loss(self, bps: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Mean symmetric Chamfer distance (metres) between the prediction and target clouds (B, N, 3)."""
        return chamfer_distance(self(bps), target).mean()


def chamfer_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B,) symmetric Chamfer distance of clouds a (B, P, 3) and b (B, N, 3): the mean over a's points of
    the distance to b's nearest, plus the same from b, halved. Metres in, metres out."""
    if a.ndim != 3 or b.ndim != 3 or a.shape[0] != b.shape[0] or a.shape[2] != 3 or b.shape[2] != 3:
        raise ValueError(f"chamfer_distance wants (B, P, 3) and (B, N, 3), got {tuple(a.shape)}, {tuple(b.shape)}")
    with torch.no_grad():  # which point is nearest (squared distances by one matmul); the distances carry the grad
        d2 = (a * a).sum(-1)[:, :, None] + (b * b).sum(-1)[:, None, :] - 2 * a @ b.transpose(1, 2)
        i_ab, i_ba = d2.argmin(dim=2), d2.argmin(dim=1)  # (B, P) into b, (B, N) into a
    near_b = torch.take_along_dim(b, i_ab[..., None], dim=1)
    near_a = torch.take_along_dim(a, i_ba[..., None], dim=1)
    d_ab = torch.linalg.vector_norm(a - near_b, dim=-1)
    d_ba = torch.linalg.vector_norm(b - near_a, dim=-1)
    return 0.5 * (d_ab.mean(dim=1) + d_ba.mean(dim=1))

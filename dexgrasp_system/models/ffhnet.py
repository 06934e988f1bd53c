"""FFHNet baseline (Mayer et al. 2022, FACTS section 5), adapted to our normalised 25-D grasp.

Generator: a CVAE. Encoder [BPS (K) | R_OH (9) | p (3) | q (16)] -> two residual blocks of D ->
latent (mu, logvar) of Z = 5. Decoder [z | BPS] -> two residual blocks -> heads for q (16),
rot6d (6) and p (3). Evaluator: [BPS | R_OH (9) | p (3)] (no joints) -> three residual blocks,
dropout 0.3 -> logit.
Grasps are the normalised ones (translation / translation_scale, joints in [-1, 1]). The loss
measures translation in metres (x translation_scale) so the published x100 weight keeps its
meaning; rotation is compared as 3x3 matrices, joints in normalised units.
Shapes: B grasps, B_c clouds, G = 25, K BPS points, Z latent, D width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from dexgrasp_system.grasp.representation import GRASP_DIM, P_SLICE, Q_SLICE, R_SLICE, TRANSLATION_SCALE_M
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.models.layers import ResidualMLPBlock, check_positive, check_unit_interval


@dataclass(frozen=True)
class FFHNetConfig:
    width: int = 512  # D
    num_blocks: int = 2
    latent_dim: int = 5  # Z
    num_bps: int = 4096  # K
    dropout: float = 0.0
    translation_scale_m: float = TRANSLATION_SCALE_M  # to measure the translation loss in metres
    w_kl: float = 5e-3  # published loss weights
    w_translation: float = 100.0
    w_rotation: float = 1.0
    w_joints: float = 10.0

    def __post_init__(self):
        check_positive(width=self.width, num_blocks=self.num_blocks, latent_dim=self.latent_dim,
                       num_bps=self.num_bps, translation_scale_m=self.translation_scale_m)
        check_unit_interval("dropout", self.dropout)
        for name in ("w_kl", "w_translation", "w_rotation", "w_joints"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 0")


@dataclass(frozen=True)
class FFHNetEvaluatorConfig:
    width: int = 512
    num_blocks: int = 3
    dropout: float = 0.3
    num_bps: int = 4096

    def __post_init__(self):
        check_positive(width=self.width, num_blocks=self.num_blocks, num_bps=self.num_bps)
        check_unit_interval("dropout", self.dropout)


def _pose_features(x: torch.Tensor) -> torch.Tensor:
    """Normalised grasp (B, 25) -> [R_OH flattened row-major (9) | p (3)]."""
    R = rot6d_to_matrix(x[:, R_SLICE], check=False)
    return torch.cat([R.reshape(-1, 9), x[:, P_SLICE]], dim=-1)


def _check(x: torch.Tensor | None, bps: torch.Tensor, num_bps: int) -> None:
    if bps.ndim != 2 or bps.shape[1] != num_bps:
        raise ValueError(f"bps must have shape (B, {num_bps}), got {tuple(bps.shape)}")
    if x is not None and (x.ndim != 2 or x.shape[1] != GRASP_DIM or x.shape[0] != bps.shape[0]):
        raise ValueError(f"grasps must have shape ({bps.shape[0]}, {GRASP_DIM}), got {tuple(x.shape)}")


def _mlp(c_in: int, width: int, num_blocks: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.BatchNorm1d(c_in), nn.Linear(c_in, width),
                         *(ResidualMLPBlock(width, dropout) for _ in range(num_blocks)))


class FFHNet(nn.Module):
    """The CVAE generator. forward(x, bps) -> (x_hat (B, G), mu (B, Z), logvar (B, Z))."""

    family: ClassVar[str] = "ffhnet"

    def __init__(self, config: FFHNetConfig):
        super().__init__()
        c = self.config = config
        self.encoder = _mlp(c.num_bps + 9 + 3 + 16, c.width, c.num_blocks, c.dropout)
        self.to_mu, self.to_logvar = nn.Linear(c.width, c.latent_dim), nn.Linear(c.width, c.latent_dim)
        self.decoder = _mlp(c.latent_dim + c.num_bps, c.width, c.num_blocks, c.dropout)
        self.head_q, self.head_r, self.head_p = nn.Linear(c.width, 16), nn.Linear(c.width, 6), nn.Linear(c.width, 3)

    def encode(self, x: torch.Tensor, bps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        _check(x, bps, self.config.num_bps)
        h = self.encoder(torch.cat([bps, _pose_features(x), x[:, Q_SLICE]], dim=-1))
        return self.to_mu(h), self.to_logvar(h)

    def decode(self, z: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        """z (B, Z), bps (B, K) -> normalised grasp (B, G); rot6d re-orthonormalised (Gram-Schmidt)."""
        _check(None, bps, self.config.num_bps)
        h = self.decoder(torch.cat([z, bps], dim=-1))
        R = rot6d_to_matrix(self.head_r(h), check=False)
        return torch.cat([self.head_p(h), R[..., 0], R[..., 1], self.head_q(h)], dim=-1)

    def forward(self, x: torch.Tensor, bps: torch.Tensor, generator: torch.Generator | None = None):
        mu, logvar = self.encode(x, bps)
        z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=generator, device=mu.device)
        return self.decode(z, bps), mu, logvar

    def loss(self, x: torch.Tensor, bps: torch.Tensor, generator: torch.Generator | None = None):
        """Total loss and its unweighted terms (batch means of per-grasp sums), published weights."""
        c = self.config
        x_hat, mu, logvar = self(x, bps, generator)
        kl = (-0.5 * (1 + logvar - mu**2 - logvar.exp()).sum(-1)).mean()
        dp = (x_hat[:, P_SLICE] - x[:, P_SLICE]) * c.translation_scale_m
        translation = (dp**2).sum(-1).mean()
        dR = rot6d_to_matrix(x_hat[:, R_SLICE], check=False) - rot6d_to_matrix(x[:, R_SLICE], check=False)
        rotation = (dR**2).sum((-1, -2)).mean()
        joints = ((x_hat[:, Q_SLICE] - x[:, Q_SLICE]) ** 2).sum(-1).mean()
        total = c.w_kl * kl + c.w_translation * translation + c.w_rotation * rotation + c.w_joints * joints
        return total, {"kl": kl, "translation": translation, "rotation": rotation, "joints": joints}

    @torch.no_grad()
    def sample(self, bps: torch.Tensor, num_grasps: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """bps (B_c, K) -> (B_c * num_grasps, G) normalised grasps, cloud-major, z ~ N(0, I)."""
        if num_grasps < 1:
            raise ValueError(f"{num_grasps=} must be >= 1")
        _check(None, bps, self.config.num_bps)
        b = bps.repeat_interleave(num_grasps, dim=0)
        z = torch.randn((b.shape[0], self.config.latent_dim), generator=generator, device=bps.device)
        return self.decode(z, b)


class FFHNetEvaluator(nn.Module):
    """logit(x (B, G), bps (B, K)) -> (B,) from BPS and pose only (joints are not an input)."""

    family: ClassVar[str] = "ffhnet_evaluator"

    def __init__(self, config: FFHNetEvaluatorConfig):
        super().__init__()
        c = self.config = config
        self.body = _mlp(c.num_bps + 12, c.width, c.num_blocks, c.dropout)
        self.head = nn.Linear(c.width, 1)

    def forward(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        _check(x, bps, self.config.num_bps)
        return self.head(self.body(torch.cat([bps, _pose_features(x)], dim=-1)))[:, 0]

    def predict_proba(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.sigmoid(self(x, bps))

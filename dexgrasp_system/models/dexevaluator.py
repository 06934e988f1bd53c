"""DexEvaluator: the grasp success classifier D(y=1 | g, f_O) of DexDiffuser (FACTS section 4).

The normalised grasp is frequency-encoded per part, (F_p, F_r, F_q) = (10, 4, 0) by default: the raw
values are kept and [sin(2^j x), cos(2^j x)] for j = 0..F-1 are appended, so p gives 3 -> 63, r gives
6 -> 54 and q stays 16. BPS distances + the encoded grasp go through a linear layer and three
residual MLP blocks (BatchNorm, LeakyReLU 0.2, dropout 0.2) to one logit.
Shapes: B grasps, G = 25, K BPS points, D width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from dexgrasp_system.grasp.representation import GRASP_DIM, P_SLICE, Q_SLICE, R_SLICE
from dexgrasp_system.models.layers import ResidualMLPBlock, check_positive, check_unit_interval


@dataclass(frozen=True)
class DexEvaluatorConfig:
    frequencies: tuple[int, int, int] = (10, 4, 0)  # (F_p, F_r, F_q) octaves
    width: int = 256  # D (512 in the public code; 256 measured 3.3x faster in ESR-2 on CPU, see README)
    num_blocks: int = 3
    dropout: float = 0.2
    num_bps: int = 4096  # K

    def __post_init__(self):
        if len(self.frequencies) != 3 or any(int(f) != f or f < 0 for f in self.frequencies):
            raise ValueError(f"{self.frequencies=} must be three integers >= 0 for (p, r, q)")
        check_positive(width=self.width, num_blocks=self.num_blocks, num_bps=self.num_bps)
        check_unit_interval("dropout", self.dropout)


def frequency_encode(x: torch.Tensor, num_freqs: int) -> torch.Tensor:
    """x (B, C) -> (B, C * (1 + 2F)): [x, sin(2^0 x), cos(2^0 x), ..., sin(2^(F-1) x), cos(2^(F-1) x)]."""
    parts = [x]
    for j in range(num_freqs):
        parts += [torch.sin(x * 2.0**j), torch.cos(x * 2.0**j)]
    return torch.cat(parts, dim=-1)


def encoded_grasp_dim(frequencies: tuple[int, int, int]) -> int:
    return sum(n * (1 + 2 * f) for n, f in zip((3, 6, 16), frequencies, strict=True))


def encode_grasp(x: torch.Tensor, frequencies: tuple[int, int, int]) -> torch.Tensor:
    """Normalised grasp (B, 25) -> [enc(p) | enc(r) | enc(q)] (B, encoded_grasp_dim)."""
    fp, fr, fq = frequencies
    return torch.cat([frequency_encode(x[:, P_SLICE], fp), frequency_encode(x[:, R_SLICE], fr),
                      frequency_encode(x[:, Q_SLICE], fq)], dim=-1)


class DexEvaluator(nn.Module):
    """logit(x (B, G) normalised grasp, bps (B, K)) -> (B,). Differentiable in x (for EGD)."""

    family: ClassVar[str] = "dexevaluator"

    def __init__(self, config: DexEvaluatorConfig):
        super().__init__()
        c = self.config = config
        self.fc_in = nn.Linear(c.num_bps + encoded_grasp_dim(c.frequencies), c.width)
        self.blocks = nn.Sequential(*(ResidualMLPBlock(c.width, c.dropout) for _ in range(c.num_blocks)))
        self.head = nn.Linear(c.width, 1)

    def forward(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        """x (B, G), bps (B, K) or (1, K) (one cloud for every grasp) -> logits (B,).

        fc_in is applied as W_bps @ bps + W_grasp @ enc(x) + b, which is the linear layer on the
        concatenation; with one cloud row the K-wide product is computed once, not per grasp.
        """
        if x.ndim != 2 or x.shape[1] != GRASP_DIM:
            raise ValueError(f"grasps must have shape (B, {GRASP_DIM}), got {tuple(x.shape)}")
        K = self.config.num_bps
        if bps.ndim != 2 or bps.shape[1] != K or bps.shape[0] not in (1, x.shape[0]):
            raise ValueError(f"bps must have shape ({x.shape[0]}, {K}) or (1, {K}), got {tuple(bps.shape)}")
        W = self.fc_in.weight
        h = bps @ W[:, :K].T + nn.functional.linear(encode_grasp(x, self.config.frequencies), W[:, K:],
                                                      self.fc_in.bias)
        return self.head(self.blocks(h))[:, 0]

    def predict_proba(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        """Success probability (B,) in [0, 1]; call in eval() mode for batch-independent results."""
        with torch.no_grad():
            return torch.sigmoid(self(x, bps))

    def log_prob_success_grad(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor:
        """d/dx log D(y=1 | x, bps) (B, G), per grasp (rows are independent in eval() mode)."""
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            logp = nn.functional.logsigmoid(self(x, bps.detach()))
            (grad,) = torch.autograd.grad(logp.sum(), x)
        return grad

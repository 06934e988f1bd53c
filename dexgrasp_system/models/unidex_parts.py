"""The learned parts of UniDexGrasp's grasp proposal (Xu et al. 2023), written from the paper, in torch.

- ``so3_grid(n)``: n near-uniform rotations (super-Fibonacci spirals, Alexa 2022), the support on which
  the rotation density is normalised and sampled.
- ``PointNetEncoder``: a shared per-point MLP and a max pool, cloud (B, N, 3) -> feature (B, F).
- ``Ipdf``: an implicit PDF over SO(3) (Murphy et al. 2021): f(feature, R) -> an unnormalised log
  density; normalised over a grid, p(R_i | x) = softmax_i f * n / pi^2, so that its sum times the
  cell volume pi^2 / n is 1 (pi^2 is the volume of SO(3) under the metric IPDF uses).
- ``ConditionalRealNVP``: affine coupling layers (Dinh et al. 2017) with fixed permutations between
  them, over a D-dimensional vector given a condition; exact log density by the change of variables.
- ``PointNetSegmenter``: per-point outputs from per-point and global features (ContactNet's body).
Shapes: B batch, N points, F features, D flow dimensions, M rotations.
"""

from __future__ import annotations

import math

import torch
from torch import nn

SO3_VOLUME = math.pi ** 2
_PHI = math.sqrt(2.0)
_PSI = 1.533751168755204288118041  # the super-Fibonacci constants (Alexa 2022, eq. 9)


def quaternion_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) as (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    w, x, y, z = torch.unbind(quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True), dim=-1)
    rows = [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]
    return torch.stack(rows, dim=-1).reshape(*quat.shape[:-1], 3, 3)


def so3_grid(n: int, dtype=torch.float32) -> torch.Tensor:
    """n rotations (n, 3, 3) spread near-uniformly over SO(3): Alexa's super-Fibonacci spiral of unit
    quaternions (deterministic; each rotation stands for an equal volume pi^2 / n)."""
    if n < 1:
        raise ValueError(f"{n=} must be >= 1")
    s = torch.arange(n, dtype=torch.float64) + 0.5
    r, big_r = torch.sqrt(s / n), torch.sqrt(1.0 - s / n)
    alpha, beta = 2 * math.pi * s / _PHI, 2 * math.pi * s / _PSI
    quat = torch.stack([r * torch.sin(alpha), r * torch.cos(alpha), big_r * torch.sin(beta),
                        big_r * torch.cos(beta)], dim=-1)
    return quaternion_to_matrix(quat).to(dtype)


def random_rotations(n: int, generator: torch.Generator | None = None, dtype=torch.float32,
                     device=None) -> torch.Tensor:
    """n rotations (n, 3, 3) uniform over SO(3) (normalised Gaussian quaternions)."""
    return quaternion_to_matrix(torch.randn((n, 4), generator=generator, dtype=dtype, device=device))


def small_rotations(n: int, max_angle: float, generator: torch.Generator | None = None, dtype=torch.float32,
                    device=None) -> torch.Tensor:
    """n rotations (n, 3, 3) about uniform random axes by angles uniform in [0, max_angle] radians."""
    axis = torch.randn((n, 3), generator=generator, dtype=dtype, device=device)
    axis = axis / torch.linalg.vector_norm(axis, dim=-1, keepdim=True)
    half = 0.5 * max_angle * torch.rand((n, 1), generator=generator, dtype=dtype, device=device)
    return quaternion_to_matrix(torch.cat([torch.cos(half), torch.sin(half) * axis], dim=-1))


def rotation_encoding(R: torch.Tensor, num_frequencies: int) -> torch.Tensor:
    """R (..., 3, 3) -> (..., 9 (1 + 2 L)): the flattened matrix and its sines and cosines at 2^l pi."""
    r = R.reshape(*R.shape[:-2], 9)
    parts = [r]
    for level in range(num_frequencies):
        parts += [torch.sin((2.0 ** level) * math.pi * r), torch.cos((2.0 ** level) * math.pi * r)]
    return torch.cat(parts, dim=-1)


def _mlp(sizes: list[int], final_activation: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or final_activation:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """cloud (B, N, C) -> (B, F): per-point MLP (ReLU), then the max over points."""

    def __init__(self, in_dim: int, widths: tuple[int, ...]):
        super().__init__()
        self.mlp = _mlp([in_dim, *widths], final_activation=True)
        self.out_dim = widths[-1]

    def forward(self, cloud: torch.Tensor) -> torch.Tensor:
        return self.mlp(cloud).max(dim=-2).values


class PointNetSegmenter(nn.Module):
    """points (B, N, C) -> per-point logits (B, N): per-point features joined with their global max."""

    def __init__(self, in_dim: int, local: tuple[int, ...], global_: tuple[int, ...], head: tuple[int, ...]):
        super().__init__()
        self.local = _mlp([in_dim, *local], final_activation=True)
        self.global_ = _mlp([local[-1], *global_], final_activation=True)
        self.head = _mlp([local[-1] + global_[-1], *head, 1])

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        h = self.local(points)
        g = self.global_(h).max(dim=-2, keepdim=True).values.expand(*h.shape[:-1], -1)
        return self.head(torch.cat([h, g], dim=-1))[..., 0]


class Ipdf(nn.Module):
    """An implicit rotation density: logits(feature (B, F), R (B, M, 3, 3)) -> (B, M)."""

    def __init__(self, feature_dim: int, width: int, num_layers: int, num_frequencies: int):
        super().__init__()
        self.num_frequencies = num_frequencies
        self.from_feature = nn.Linear(feature_dim, width)
        self.from_rotation = nn.Linear(9 * (1 + 2 * num_frequencies), width, bias=False)
        self.body = _mlp([width] * num_layers + [1])

    def rotation_term(self, R: torch.Tensor) -> torch.Tensor:
        """The rotations' share of the first layer, (..., width): computed once for a fixed grid."""
        return self.from_rotation(rotation_encoding(R, self.num_frequencies))

    def logits(self, feature: torch.Tensor, R: torch.Tensor | None = None,
               rotation_term: torch.Tensor | None = None) -> torch.Tensor:
        """feature (B, F) and R (B, M, 3, 3) or (M, 3, 3) (or its rotation_term) -> (B, M)."""
        rt = self.rotation_term(R) if rotation_term is None else rotation_term
        if rt.ndim == 2:
            rt = rt[None]
        h = torch.relu(self.from_feature(feature)[:, None] + rt)
        return self.body(h)[..., 0]

    @staticmethod
    def grid_density(logits: torch.Tensor) -> torch.Tensor:
        """Logits (B, n) on an n-rotation equal-volume grid -> the density (B, n), in 1 / SO(3) volume units:
        p_i = softmax_i * n / pi^2, so sum_i p_i * pi^2 / n = 1."""
        n = logits.shape[-1]
        return torch.softmax(logits, dim=-1) * (n / SO3_VOLUME)


class AffineCoupling(nn.Module):
    """y (B, D) -> z: the dimensions not in ``mask`` pass; the others are scaled and shifted by an MLP of
    the passing ones and the condition. log|det dz/dy| = the sum of the log scales."""

    def __init__(self, dim: int, cond_dim: int, width: int, mask: torch.Tensor, scale_limit: float):
        super().__init__()
        self.register_buffer("mask", mask.to(torch.bool), persistent=False)
        self.scale_limit = scale_limit
        n_in, n_out = int(mask.sum()), int((~mask).sum())
        self.net = _mlp([n_in + cond_dim, width, width, 2 * n_out])
        nn.init.zeros_(self.net[-1].weight)  # starts as the identity
        nn.init.zeros_(self.net[-1].bias)

    def _scale_shift(self, y_a: torch.Tensor, cond: torch.Tensor):
        s, t = self.net(torch.cat([y_a, cond], dim=-1)).chunk(2, dim=-1)
        return self.scale_limit * torch.tanh(s / self.scale_limit), t

    def forward(self, y: torch.Tensor, cond: torch.Tensor):
        s, t = self._scale_shift(y[:, self.mask], cond)
        z = y.clone()
        z[:, ~self.mask] = y[:, ~self.mask] * torch.exp(s) + t
        return z, s.sum(-1)

    def inverse(self, z: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        s, t = self._scale_shift(z[:, self.mask], cond)
        y = z.clone()
        y[:, ~self.mask] = (z[:, ~self.mask] - t) * torch.exp(-s)
        return y


class ConditionalRealNVP(nn.Module):
    """A conditional normalising flow y (B, D) <-> z (B, D) ~ N(0, I), given cond (B, C).

    A learned per-dimension affine first (log-scale and shift, data-free), then ``num_layers`` couplings
    with alternating halves, each followed by a fixed seeded permutation."""

    def __init__(self, dim: int, cond_dim: int, width: int, num_layers: int, scale_limit: float = 3.0,
                 seed: int = 0):
        super().__init__()
        if dim < 2:
            raise ValueError(f"a coupling flow needs dim >= 2, got {dim}")
        self.dim = dim
        self.log_scale = nn.Parameter(torch.zeros(dim))
        self.shift = nn.Parameter(torch.zeros(dim))
        gen = torch.Generator().manual_seed(seed)
        half = torch.arange(dim) < dim // 2
        self.layers = nn.ModuleList(AffineCoupling(dim, cond_dim, width, half if i % 2 == 0 else ~half, scale_limit)
                                    for i in range(num_layers))
        perms = torch.stack([torch.randperm(dim, generator=gen) for _ in range(num_layers)])
        self.register_buffer("perms", perms, persistent=False)
        self.register_buffer("inverse_perms", torch.argsort(perms, dim=1), persistent=False)

    def forward(self, y: torch.Tensor, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """y -> (z, log|det dz/dy|) (B,)."""
        z = (y - self.shift) * torch.exp(-self.log_scale)
        logdet = (-self.log_scale).sum().expand(y.shape[0])
        for layer, perm in zip(self.layers, self.perms, strict=True):
            z, ld = layer(z, cond)
            z = z[:, perm]
            logdet = logdet + ld
        return z, logdet

    def inverse(self, z: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        y = z
        for layer, inv in zip(reversed(self.layers), reversed(self.inverse_perms), strict=True):
            y = layer.inverse(y[:, inv], cond)
        return y * torch.exp(self.log_scale) + self.shift

    def log_prob(self, y: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """(B,) log p(y | cond) under the standard normal base."""
        z, logdet = self(y, cond)
        return -0.5 * (z ** 2).sum(-1) - 0.5 * self.dim * math.log(2 * math.pi) + logdet

    def sample(self, cond: torch.Tensor, temperature: float = 1.0,
               generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(y (B, D), log p(y | cond) (B,)) for z ~ N(0, temperature^2 I)."""
        z = temperature * torch.randn((cond.shape[0], self.dim), generator=generator, dtype=cond.dtype,
                                      device=cond.device)
        y = self.inverse(z, cond)
        return y, self.log_prob(y, cond)

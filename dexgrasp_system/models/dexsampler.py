"""DexSampler: the conditional denoiser eps_theta(x_t, t, condition) of DexDiffuser (FACTS section 4).

The grasp x_t is ONE token of width D. The condition (a cloud's BPS distances, or its raw points
for the PointNet++ variant) becomes T context tokens of width D. Each of num_blocks blocks is a
time-conditioned residual MLP block followed by a transformer block: self-attention (over the one
grasp token), cross-attention to the context tokens, and a GEGLU feed-forward. With `film` (the trained default,
train/recipe.yaml), an MLP on the whole condition also gives every residual block a per-cloud scale and
shift (FiLM): the cross-attention alone reads the BPS only through linear projections of 8 chunks of
random basis points, and fitted the training objects far worse (bench_results/fidelity_probes.md, item 8).

The condition is encoded ONCE per cloud (`encode_condition`): context tokens and every block's
cross-attention keys and values go into a ConditionCache. `denoise` runs only the per-sample path,
so the 200 grasps of one cloud share one cache; `cloud_index` says which cloud each grasp belongs to.
The timestep path (sinusoidal embedding, its MLP, and each block's projection of it) depends only on
t, so it is computed once per distinct t in the batch (once per sampling step).

Shapes: B grasps, B_c clouds, G = 25 grasp dim, K BPS points, N cloud points, T context tokens,
D width, H heads, E head dim (H * E = the attention width), L tokens in self-attention (1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar, Literal

import torch
from torch import nn

from dexgrasp_system.grasp.representation import GRASP_DIM, TRANSLATION_SCALE_M
from dexgrasp_system.models.layers import check_positive, check_unit_interval
from dexgrasp_system.models.pointnet2 import PointNet2Config, PointNet2Encoder

ConditionEncoder = Literal["bps", "pn2"]


@dataclass(frozen=True)
class DexSamplerConfig:
    """Defaults are the compact per-sample path; `paper()` gives the published sizes."""

    width: int = 256  # D
    num_blocks: int = 2
    num_heads: int = 4  # H
    head_dim: int = 64  # E
    ff_mult: int = 2  # GEGLU hidden width = ff_mult * H * E
    time_embed_mult: int = 2  # timestep embedding width = time_embed_mult * D
    dropout: float = 0.1
    encoder: ConditionEncoder = "bps"
    num_bps: int = 4096  # K, for encoder="bps"
    num_context_tokens: int = 8  # T; BPS distances are reshaped into T tokens of K / T
    # FiLM: the condition also enters every residual block as a per-cloud scale and shift, from an
    # MLP on the whole condition (BPS distances over TRANSLATION_SCALE_M; PointNet++: the mean context token).
    film: bool = False
    # Classifier-free guidance (Ho & Salimans 2022): in training, each view's BPS is replaced by a learned null
    # condition with this probability, so the one network also learns p(grasp) unconditioned; sampling may then
    # mix the two (models.diffusion.sample's guidance_scale). 0: no null condition (the published model).
    cond_drop: float = 0.0
    grasp_dim: int = GRASP_DIM  # G
    pn2: PointNet2Config = field(default_factory=lambda: PointNet2Config.compact())  # for encoder="pn2"

    def __post_init__(self):
        check_positive(width=self.width, num_blocks=self.num_blocks, num_heads=self.num_heads,
                       head_dim=self.head_dim, ff_mult=self.ff_mult, time_embed_mult=self.time_embed_mult,
                       num_bps=self.num_bps, num_context_tokens=self.num_context_tokens, grasp_dim=self.grasp_dim)
        check_unit_interval("dropout", self.dropout)
        if self.encoder not in ("bps", "pn2"):
            raise ValueError(f"{self.encoder=} must be 'bps' or 'pn2'")
        if not 0.0 <= self.cond_drop < 1.0:
            raise ValueError(f"{self.cond_drop=} must be in [0, 1)")
        if self.cond_drop and self.encoder != "bps":
            raise ValueError(f"cond_drop={self.cond_drop}: the null condition exists for encoder='bps' only")
        if self.width % 2:
            raise ValueError(f"{self.width=} must be even (sinusoidal timestep embedding)")
        if self.encoder == "bps" and self.num_bps % self.num_context_tokens:
            raise ValueError(f"{self.num_bps=} must be divisible by {self.num_context_tokens=}")

    @classmethod
    def paper(cls, **overrides) -> DexSamplerConfig:
        """Width 512, 4 blocks, 8 heads of 64, GEGLU x4, dropout 0.1 (FACTS section 4); the standard
        PointNet++ sizes for encoder="pn2"."""
        return replace(cls(width=512, num_blocks=4, num_heads=8, head_dim=64, ff_mult=4, pn2=PointNet2Config()),
                       **overrides)


@dataclass(frozen=True)
class ConditionCache:
    """Per-cloud tensors computed once: context (B_c, T, D), per-block keys/values (B_c, H, T, E) and,
    with FiLM, per-block scale and shift (B_c, 2 D)."""

    context: torch.Tensor
    keys: tuple[torch.Tensor, ...]
    values: tuple[torch.Tensor, ...]
    film: tuple[torch.Tensor, ...] | None = None

    @property
    def num_clouds(self) -> int:
        return self.context.shape[0]


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """t (B,) -> (B, dim) [cos | sin] sinusoidal embedding (as in DDPM / latent diffusion)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.to(torch.float32)[:, None] * freqs[None]
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class TimeResBlock(nn.Module):
    """x (B, D) + per-t bias (B, D) [+ per-cloud FiLM scale|shift (B, 2 D)] -> (B, D): the residual MLP block."""

    def __init__(self, width: int, time_width: int, dropout: float, film: bool = False):
        super().__init__()
        self.norm1, self.fc1 = nn.LayerNorm(width), nn.Linear(width, width)
        self.time_proj = nn.Sequential(nn.SiLU(), nn.Linear(time_width, width))
        self.norm2, self.fc2 = nn.LayerNorm(width), nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)
        self.film_proj = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width)) if film else None
        if self.film_proj is not None:  # starts as the identity: scale 0 (1 + 0) and shift 0
            nn.init.zeros_(self.film_proj[1].weight)
            nn.init.zeros_(self.film_proj[1].bias)

    def forward(self, x: torch.Tensor, time_bias: torch.Tensor, film: torch.Tensor | None = None) -> torch.Tensor:
        h = self.norm2(self.fc1(nn.functional.silu(self.norm1(x))) + time_bias)
        if film is not None:
            scale, shift = film.chunk(2, dim=-1)
            h = h * (1 + scale) + shift
        return x + self.fc2(self.drop(nn.functional.silu(h)))


class SelfAttention(nn.Module):
    """Multi-head self-attention over x (B, L, H*E)."""

    def __init__(self, num_heads: int, head_dim: int, dropout: float):
        super().__init__()
        inner = num_heads * head_dim
        self.num_heads, self.head_dim = num_heads, head_dim
        self.to_q, self.to_k, self.to_v = (nn.Linear(inner, inner, bias=False) for _ in range(3))
        self.to_out = nn.Sequential(nn.Linear(inner, inner), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[1] == 1:
            # softmax over a single key is exactly 1, so the output is exactly the value: q and k
            # (kept as parameters, for the published architecture) cannot change it.
            return self.to_out(self.to_v(x))
        B, L, _ = x.shape
        q, k, v = (f(x).view(B, L, self.num_heads, self.head_dim).transpose(1, 2)
                   for f in (self.to_q, self.to_k, self.to_v))
        o = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(self.head_dim), dim=-1) @ v
        return self.to_out(o.transpose(1, 2).reshape(B, L, -1))


class CrossAttention(nn.Module):
    """One query token (B, H*E) attending to T context tokens whose keys/values are precomputed."""

    def __init__(self, context_width: int, num_heads: int, head_dim: int, dropout: float):
        super().__init__()
        inner = num_heads * head_dim
        self.num_heads, self.head_dim = num_heads, head_dim
        self.to_q = nn.Linear(inner, inner, bias=False)
        self.to_k = nn.Linear(context_width, inner, bias=False)
        self.to_v = nn.Linear(context_width, inner, bias=False)
        self.to_out = nn.Sequential(nn.Linear(inner, inner), nn.Dropout(dropout))

    def keys_values(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """context (B_c, T, D) -> keys, values (B_c, H, T, E). Runs once per cloud."""
        B, T, _ = context.shape
        k = self.to_k(context).view(B, T, self.num_heads, self.head_dim).transpose(1, 2)
        v = self.to_v(context).view(B, T, self.num_heads, self.head_dim).transpose(1, 2)
        return k.contiguous(), v.contiguous()

    def forward(self, x: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """x (B, H*E), k and v (B, H, T, E) already gathered per grasp -> (B, H*E)."""
        q = self.to_q(x).view(x.shape[0], self.num_heads, self.head_dim)
        w = torch.softmax(torch.einsum("bhe,bhte->bht", q, k) / math.sqrt(self.head_dim), dim=-1)
        return self.to_out(torch.einsum("bht,bhte->bhe", w, v).reshape(x.shape[0], -1))


class GEGLU(nn.Module):
    """x (B, C) -> (B, C): Linear to 2 * hidden, a * gelu(gate), dropout, Linear back."""

    def __init__(self, width: int, mult: int, dropout: float):
        super().__init__()
        self.proj = nn.Linear(width, 2 * mult * width)
        self.drop, self.out = nn.Dropout(dropout), nn.Linear(mult * width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, gate = self.proj(x).chunk(2, dim=-1)
        return self.out(self.drop(a * nn.functional.gelu(gate)))


class TransformerBlock(nn.Module):
    """Grasp token (B, D) -> (B, D): norm, proj_in, self-attn, cross-attn, GEGLU, proj_out, residual."""

    def __init__(self, c: DexSamplerConfig):
        super().__init__()
        inner = c.num_heads * c.head_dim
        self.norm_in, self.proj_in = nn.LayerNorm(c.width), nn.Linear(c.width, inner)
        self.norm1, self.self_attn = nn.LayerNorm(inner), SelfAttention(c.num_heads, c.head_dim, c.dropout)
        self.norm2, self.cross_attn = nn.LayerNorm(inner), CrossAttention(c.width, c.num_heads, c.head_dim, c.dropout)
        self.norm3, self.ff = nn.LayerNorm(inner), GEGLU(inner, c.ff_mult, c.dropout)
        self.proj_out = nn.Linear(inner, c.width)

    def forward(self, x: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        h = self.proj_in(self.norm_in(x))
        h = h + self.self_attn(self.norm1(h)[:, None])[:, 0]
        h = h + self.cross_attn(self.norm2(h), k, v)
        h = h + self.ff(self.norm3(h))
        return x + self.proj_out(h)


class BpsTokens(nn.Module):
    """BPS distances (B_c, K) -> T tokens of K / T, each projected to D: (B_c, T, D)."""

    def __init__(self, num_bps: int, num_tokens: int, width: int):
        super().__init__()
        self.num_bps, self.num_tokens = num_bps, num_tokens
        self.proj = nn.Linear(num_bps // num_tokens, width)

    def forward(self, bps: torch.Tensor) -> torch.Tensor:
        if bps.ndim != 2 or bps.shape[1] != self.num_bps:
            raise ValueError(f"BPS features must have shape (B_c, {self.num_bps}), got {tuple(bps.shape)}")
        if not torch.isfinite(bps).all():
            raise ValueError("BPS features contain NaN or infinite values")
        return self.proj(bps.reshape(bps.shape[0], self.num_tokens, -1))


class GlobalCondition(nn.Module):
    """The whole condition -> one (B_c, D) embedding for FiLM: BPS distances (B_c, K) in units of
    TRANSLATION_SCALE_M (the grasp's own length scale, 0.2 m, so features of order 1) through an MLP,
    or (encoder="pn2") the mean of the context tokens (B_c, T, D) through an MLP."""

    def __init__(self, c: DexSamplerConfig):
        super().__init__()
        d_in = c.num_bps if c.encoder == "bps" else c.width
        self.from_bps = c.encoder == "bps"
        self.mlp = nn.Sequential(nn.Linear(d_in, 2 * c.width), nn.SiLU(), nn.Linear(2 * c.width, c.width),
                                 nn.SiLU(), nn.Linear(c.width, c.width))

    def forward(self, condition: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        return self.mlp(condition / TRANSLATION_SCALE_M if self.from_bps else context.mean(dim=1))


class DexSampler(nn.Module):
    """eps_theta(x_t (B, G) normalised grasp, t (B,) integer timestep, condition) -> eps (B, G)."""

    family: ClassVar[str] = "dexsampler"

    def __init__(self, config: DexSamplerConfig):
        super().__init__()
        c = self.config = config
        time_width = c.time_embed_mult * c.width
        self.x_in = nn.Linear(c.grasp_dim, c.width)
        self.time_mlp = nn.Sequential(nn.Linear(c.width, time_width), nn.SiLU(), nn.Linear(time_width, time_width))
        if c.encoder == "bps":
            self.condition_encoder: nn.Module = BpsTokens(c.num_bps, c.num_context_tokens, c.width)
        else:
            self.condition_encoder = PointNet2Encoder(c.pn2, c.num_context_tokens, c.width)
        self.global_condition = GlobalCondition(c) if c.film else None
        self.res_blocks = nn.ModuleList(TimeResBlock(c.width, time_width, c.dropout, c.film)
                                        for _ in range(c.num_blocks))
        self.transformers = nn.ModuleList(TransformerBlock(c) for _ in range(c.num_blocks))
        self.out = nn.Sequential(nn.LayerNorm(c.width), nn.SiLU(), nn.Linear(c.width, c.grasp_dim))
        # the learned "no cloud" BPS row of classifier-free guidance (a parameter only when trained with it)
        self.null_condition = nn.Parameter(torch.zeros(c.num_bps)) if c.cond_drop else None

    def null_conditions(self, num: int) -> torch.Tensor:
        """(num, K) copies of the learned null condition; ValueError for a model trained without one."""
        if self.null_condition is None:
            raise ValueError("this sampler was trained without a null condition (cond_drop 0): classifier-free "
                             "guidance needs one (python -m dexgrasp_system.train --cond-drop P)")
        return self.null_condition.expand(num, -1)

    def encode_condition(self, condition: torch.Tensor) -> ConditionCache:
        """BPS (B_c, K) (encoder="bps") or cloud p_OP (B_c, N, 3) metres in O (encoder="pn2") -> cache."""
        context = self.condition_encoder(condition)
        kv = [blk.cross_attn.keys_values(context) for blk in self.transformers]
        film = None
        if self.global_condition is not None:
            g = self.global_condition(condition, context)
            film = tuple(blk.film_proj(g) for blk in self.res_blocks)
        return ConditionCache(context, tuple(k for k, _ in kv), tuple(v for _, v in kv), film)

    def _time_biases(self, t: torch.Tensor) -> list[torch.Tensor]:
        """Per-block (B, D) time biases; computed once when every grasp shares one t (sampling)."""
        tt = t[:1] if t.numel() and bool((t == t[0]).all()) else t
        emb = self.time_mlp(timestep_embedding(tt, self.config.width))
        return [blk.time_proj(emb).expand(t.shape[0], -1) for blk in self.res_blocks]

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, cache: ConditionCache,
                cloud_index: torch.Tensor) -> torch.Tensor:
        """The per-sample path: x_t (B, G), t (B,), cloud_index (B,) long into the cache -> eps (B, G)."""
        B = x_t.shape[0]
        if x_t.ndim != 2 or x_t.shape[1] != self.config.grasp_dim:
            raise ValueError(f"x_t must have shape (B, {self.config.grasp_dim}), got {tuple(x_t.shape)}")
        if t.shape != (B,) or cloud_index.shape != (B,):
            raise ValueError(f"t and cloud_index must have shape ({B},), got {tuple(t.shape)}, "
                             f"{tuple(cloud_index.shape)}")
        if cloud_index.dtype != torch.long:
            raise ValueError(f"cloud_index must be torch.long, got {cloud_index.dtype}")
        if B and (int(cloud_index.min()) < 0 or int(cloud_index.max()) >= cache.num_clouds):
            raise ValueError(f"cloud_index must lie in [0, {cache.num_clouds}), got "
                             f"[{int(cloud_index.min())}, {int(cloud_index.max())}]")
        h = self.x_in(x_t)
        biases = self._time_biases(t)
        for i, (res, tr) in enumerate(zip(self.res_blocks, self.transformers, strict=True)):
            h = res(h, biases[i], None if cache.film is None else cache.film[i].index_select(0, cloud_index))
            h = tr(h, cache.keys[i].index_select(0, cloud_index), cache.values[i].index_select(0, cloud_index))
        return self.out(h)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, condition: torch.Tensor,
                cloud_index: torch.Tensor | None = None) -> torch.Tensor:
        """encode_condition + denoise. Without cloud_index, condition has one row per grasp."""
        cache = self.encode_condition(condition)
        if cloud_index is None:
            cloud_index = torch.arange(x_t.shape[0], device=x_t.device)
        return self.denoise(x_t, t, cache, cloud_index)

    def denoise_uncached(self, x_t: torch.Tensor, t: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        """Reference path with no cache: keys/values computed from each grasp's own context inside
        every block, as a plain transformer would. For tests; condition has one row per grasp."""
        context = self.condition_encoder(condition)
        g = None if self.global_condition is None else self.global_condition(condition, context)
        h = self.x_in(x_t)
        biases = self._time_biases(t)
        for i, (res, tr) in enumerate(zip(self.res_blocks, self.transformers, strict=True)):
            h = res(h, biases[i], None if g is None else res.film_proj(g))
            k, v = tr.cross_attn.keys_values(context)
            h = tr(h, k, v)
        return self.out(h)


def per_sample_macs(model: DexSampler, condition: torch.Tensor) -> int:
    """Multiply-accumulates per grasp of one denoiser step with a cached condition (measured, not modelled).

    Counted with torch's FlopCounterMode as (flops(B=2) - flops(B=1)) / 2 at a shared t, so the
    once-per-step time path and the once-per-cloud condition encoding are excluded.
    """
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad():
        cache = model.encode_condition(condition[:1])
        counts = []
        for B in (1, 2):
            x = torch.zeros(B, model.config.grasp_dim)
            with FlopCounterMode(display=False) as fc:
                model.denoise(x, torch.zeros(B, dtype=torch.long), cache, torch.zeros(B, dtype=torch.long))
            counts.append(fc.get_total_flops())
    return (counts[1] - counts[0]) // 2

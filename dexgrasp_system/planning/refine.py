"""Evaluator-guided refinement of sampled grasps: EGD (during diffusion) and ESR-1 / ESR-2 (after).

Both follow DexDiffuser (FACTS section 4) and work on NORMALISED grasps x (B, G), G = 25.
- EGD: each denoising step adds lam * log(T - t + 1) * d/dx_t log D(y=1 | x_t, f_O) to the update
  (x the posterior variance of step t, as the public code does). `make_egd_guidance` builds the
  `guidance_fn` that `models.diffusion.sample` takes.
- ESR: Metropolis-Hastings on D with a uniform proposal of half-width delta on the normalised grasp:
  accept x' when u <= D(x') / max(D(x), 1e-4), u ~ U(0, 1), and return the best state of the chain.
  ESR-1 moves all dims; ESR-2 moves the pose (p, rot6d) first, then the joints q, `steps` each.
Shapes: B grasps, B_c clouds, G = 25, K BPS points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol

import torch

from dexgrasp_system.grasp.representation import GRASP_DIM, P_SLICE, Q_SLICE, R_SLICE
from dexgrasp_system.models.diffusion import DiffusionConfig, GuidanceFn, make_scheduler, posterior_variance

# D(old) is floored here in the acceptance ratio, so a chain that starts at D = 0 can still move.
MIN_OLD_SCORE = 1e-4
# score_fn(x (B, G) normalised) -> success probabilities D (B,) in [0, 1].
ScoreFn = Callable[[torch.Tensor], torch.Tensor]


class SuccessGradient(Protocol):
    """What EGD needs of an evaluator (DexEvaluator has it): bps is (B, K), or (1, K) for one cloud."""

    def log_prob_success_grad(self, x: torch.Tensor, bps: torch.Tensor) -> torch.Tensor: ...


def _mask(*slices: slice) -> torch.Tensor:
    m = torch.zeros(GRASP_DIM, dtype=torch.bool)
    for s in slices:
        m[s] = True
    return m


POSE_MASK = _mask(P_SLICE, R_SLICE)  # dims 0:9, p and rot6d
JOINT_MASK = _mask(Q_SLICE)  # dims 9:25, q


def rows_per_grasp(cond: torch.Tensor, num_rows: int, keep_single: bool = False) -> torch.Tensor:
    """cond (B, K) or (B_c, K) -> (B, K): per-cloud rows repeated for cloud-major grasps (as `sample`).
    With ``keep_single`` one row is returned as (1, K), for consumers that broadcast it (the evaluator)."""
    if cond.ndim != 2:
        raise ValueError(f"condition must have shape (B, K) or (B_c, K), got {tuple(cond.shape)}")
    if cond.shape[0] == num_rows or (keep_single and cond.shape[0] == 1):
        return cond
    if cond.shape[0] == 0 or num_rows % cond.shape[0]:
        raise ValueError(f"{num_rows} grasps cannot be split evenly over {cond.shape[0]} condition rows")
    return cond.repeat_interleave(num_rows // cond.shape[0], dim=0)


def egd_time_weight(t: int, num_train_timesteps: int) -> float:
    """log(T - t + 1) for train timestep t in [0, T): log 2 at the noisiest step, log(T + 1) at t = 0."""
    if not 0 <= t < num_train_timesteps:
        raise ValueError(f"timestep {t=} must be in [0, {num_train_timesteps})")
    return math.log(num_train_timesteps - t + 1)


def make_egd_guidance(evaluator: SuccessGradient, cond: torch.Tensor, lam: float, num_train_timesteps: int = 100,
                      scale_by_variance: bool = True, scheduler=None) -> GuidanceFn:
    """The EGD guidance_fn(x_t (B, G), t) -> lam * log(T - t + 1) * d/dx_t log D(y=1 | x_t, cond) (B, G).

    cond: the evaluator's BPS features, one row per grasp (B, K) or one per cloud (B_c, K) for
    cloud-major grasps. With scale_by_variance the delta is also multiplied by the DDPM posterior
    variance beta~_t of train step t (public code); that variance is 0 at t = 0, so the last step
    is then unguided. scheduler gives the betas (default: a DDPM one with num_train_timesteps and
    the default betas). The evaluator should be in eval() mode. lam = 0 returns exact zeros.
    """
    if not math.isfinite(lam):
        raise ValueError(f"EGD {lam=} must be finite")
    if scale_by_variance and scheduler is None:
        scheduler = make_scheduler("ddpm", DiffusionConfig(num_train_timesteps=num_train_timesteps,
                                                           ddim_steps=1))

    def guidance_fn(x_t: torch.Tensor, t: int) -> torch.Tensor:
        if lam == 0:
            return torch.zeros_like(x_t)
        scale = lam * egd_time_weight(int(t), num_train_timesteps)
        if scale_by_variance:
            scale *= posterior_variance(scheduler, int(t))
        rows = rows_per_grasp(cond, x_t.shape[0], keep_single=True)  # one cloud's row broadcasts
        grad = evaluator.log_prob_success_grad(x_t, rows.to(x_t.device))
        return scale * grad

    return guidance_fn


class EsrResult(NamedTuple):
    x_best: torch.Tensor  # (B, G) normalised: the best state each chain visited
    score_best: torch.Tensor  # (B,) D at x_best
    acceptance_rate: torch.Tensor  # (B,) fraction of accepted proposals per chain


def esr(score_fn: ScoreFn, x0: torch.Tensor, steps: int = 100, delta: float = 0.001,
        mask: torch.Tensor | None = None, generator: torch.Generator | None = None) -> EsrResult:
    """Metropolis-Hastings on D from x0 (B, G) normalised; B independent chains, vectorised.

    Each step: x' = x + m * U(-delta, delta)^G (m = mask, bool (G,), which dims move; default all),
    u ~ U(0, 1); accept iff u <= D(x') / max(D(x), 1e-4). The best accepted state (x0 included)
    is returned, so score_best >= D(x0). Random draws per step, in order: the proposal noise
    rand(B, G), then u rand(B,), both from generator.
    """
    if x0.ndim != 2:
        raise ValueError(f"x0 must have shape (B, G), got {tuple(x0.shape)}")
    if steps < 0:
        raise ValueError(f"ESR {steps=} must be >= 0")
    if not delta > 0:
        raise ValueError(f"ESR {delta=} must be > 0 (normalised units)")
    B, G = x0.shape
    m = torch.ones(G, dtype=torch.bool) if mask is None else torch.as_tensor(mask, dtype=torch.bool)
    if m.shape != (G,):
        raise ValueError(f"ESR mask must have shape ({G},), got {tuple(m.shape)}")
    m = m.to(device=x0.device, dtype=x0.dtype)
    with torch.no_grad():
        x = x0.clone()
        s = _scores(score_fn, x, B)
        x_best, s_best = x.clone(), s.clone()
        accepted = torch.zeros(B, device=x0.device)
        for _ in range(steps):
            noise = (2 * torch.rand((B, G), generator=generator, device=x0.device, dtype=x0.dtype) - 1) * delta
            x_new = x + noise * m
            s_new = _scores(score_fn, x_new, B)
            u = torch.rand((B,), generator=generator, device=x0.device, dtype=s.dtype)
            acc = u <= s_new / s.clamp(min=MIN_OLD_SCORE)
            x = torch.where(acc[:, None], x_new, x)
            s = torch.where(acc, s_new, s)
            better = acc & (s_new > s_best)
            x_best = torch.where(better[:, None], x_new, x_best)
            s_best = torch.where(better, s_new, s_best)
            accepted += acc.to(accepted.dtype)
    rate = accepted / steps if steps else torch.zeros(B, device=x0.device)
    return EsrResult(x_best, s_best, rate)


def esr1(score_fn: ScoreFn, x0: torch.Tensor, steps: int = 100, delta: float = 0.001,
         generator: torch.Generator | None = None) -> EsrResult:
    """ESR-1: one chain of `steps` moving every dim."""
    return esr(score_fn, x0, steps, delta, None, generator)


def esr2(score_fn: ScoreFn, x0: torch.Tensor, steps: int = 100, delta: float = 0.001,
         generator: torch.Generator | None = None) -> EsrResult:
    """ESR-2: `steps` on the pose (p, rot6d; dims 0:9), then `steps` on the joints (9:25) from the
    pose phase's best state. acceptance_rate is the mean over both phases."""
    pose = esr(score_fn, x0, steps, delta, POSE_MASK, generator)
    joints = esr(score_fn, pose.x_best, steps, delta, JOINT_MASK, generator)
    return EsrResult(joints.x_best, joints.score_best, (pose.acceptance_rate + joints.acceptance_rate) / 2)


def _scores(score_fn: ScoreFn, x: torch.Tensor, B: int) -> torch.Tensor:
    s = score_fn(x)
    if s.shape != (B,):
        raise ValueError(f"ESR score_fn must return shape ({B},), got {tuple(s.shape)}")
    return s.detach()

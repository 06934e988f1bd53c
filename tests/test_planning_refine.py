"""EGD guidance and ESR-1 / ESR-2 on toy evaluators and a tiny random DexSampler (CPU, seconds)."""

from __future__ import annotations

import math

import pytest
import torch

from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.models.diffusion import DiffusionConfig, make_scheduler, posterior_variance, sample
from dexgrasp_system.planning.refine import (
    JOINT_MASK,
    MIN_OLD_SCORE,
    POSE_MASK,
    egd_time_weight,
    esr,
    esr1,
    esr2,
    make_egd_guidance,
    rows_per_grasp,
)

torch.set_num_threads(1)
G, K = 25, 16
T = 10  # train timesteps of the tiny diffusion


class LinearEvaluator:
    """log D(x) = w . x - c, so d/dx log D = w everywhere (a known uphill direction)."""

    def __init__(self, w: torch.Tensor):
        self.w = w

    def log_prob_success_grad(self, x, bps):
        assert bps.shape in ((x.shape[0], K), (1, K))  # a row per grasp, or one cloud row that broadcasts
        return self.w.expand_as(x).clone()


def peaked_score(center: torch.Tensor, width: float = 0.05):
    return lambda x: torch.exp(-((x - center) ** 2).sum(-1) / (2 * width**2))


@pytest.fixture(scope="module")
def tiny_sampler():
    torch.manual_seed(0)
    c = DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8, ff_mult=1, num_bps=K,
                         num_context_tokens=4)
    return DexSampler(c).eval()


def test_egd_moves_samples_along_the_gradient_and_lam0_is_unguided(tiny_sampler):
    cfg = DiffusionConfig(num_train_timesteps=T, ddim_steps=3)
    bps = torch.rand(1, K)
    w = torch.zeros(G)
    w[0] = 1.0
    ev = LinearEvaluator(w)

    def run(lam):
        g = make_egd_guidance(ev, bps, lam, T, scale_by_variance=False)
        return sample(tiny_sampler, bps, 8, "ddpm", None, torch.Generator().manual_seed(3), g, cfg)

    x0 = sample(tiny_sampler, bps, 8, "ddpm", None, torch.Generator().manual_seed(3), None, cfg)
    assert torch.equal(run(0.0), x0)
    shift = run(0.05) - x0
    assert (shift[:, 0] > 0).all()
    # Gradient only along dim 0 -> other dims change only through the (small) model response.
    assert shift[:, 0].mean() > 5 * shift[:, 1:].abs().mean()


def test_egd_time_weight_and_variance_factor():
    bps = torch.rand(2, K)
    w = torch.linspace(-1, 1, G)
    x = torch.randn(6, G)  # 3 grasps per cloud, cloud-major
    plain = make_egd_guidance(LinearEvaluator(w), bps, 0.5, T, scale_by_variance=False)
    for t in (T - 1, 3, 0):
        assert torch.allclose(plain(x, t), 0.5 * math.log(T - t + 1) * w.expand(6, G))
    assert egd_time_weight(T - 1, T) == pytest.approx(math.log(2))
    sched = make_scheduler("ddpm", DiffusionConfig(num_train_timesteps=T, ddim_steps=3))
    scaled = make_egd_guidance(LinearEvaluator(w), bps, 0.5, T, scale_by_variance=True, scheduler=sched)
    d = scaled(x, 4)
    assert torch.allclose(d, plain(x, 4) * posterior_variance(sched, 4))
    assert torch.equal(scaled(x, 0), torch.zeros_like(x))  # beta~_0 = 0: the last step is unguided
    with pytest.raises(ValueError, match="timestep"):
        plain(x, T)


def test_esr_best_score_monotone_and_approaches_peak():
    # A 2-D problem (mask) so the chain's typical set is near the peak at the origin.
    mask = torch.zeros(G, dtype=torch.bool)
    mask[:2] = True

    def score(x):
        return torch.exp(-(x[:, :2] ** 2).sum(-1) / (2 * 0.1**2))

    x0 = torch.zeros(8, G)
    x0[:, 0] = 0.3
    best, x = score(x0), x0
    for i in range(5):  # chained runs: the best never decreases
        r = esr(score, x, steps=100, delta=0.02, mask=mask, generator=torch.Generator().manual_seed(i))
        assert (r.score_best >= best).all()
        assert torch.allclose(score(r.x_best), r.score_best)
        best, x = r.score_best, r.x_best
    assert (x[:, :2].norm(dim=1) < 0.05).all() and (best > 0.85).all()
    assert torch.equal(x[:, 2:], x0[:, 2:])  # masked-out dims never move


def test_esr_returns_best_of_chain_not_last_state():
    # Score 1 at the start, lower elsewhere: every proposal is accepted with prob D(x')/1 < 1 and
    # the chain wanders, but the best state stays x0.
    center = torch.zeros(G)
    score = peaked_score(center, width=0.01)
    x0 = torch.zeros(3, G)
    r = esr1(score, x0, steps=30, delta=0.001, generator=torch.Generator().manual_seed(0))
    assert torch.equal(r.x_best, x0)
    assert torch.allclose(r.score_best, torch.ones(3))
    assert (r.acceptance_rate > 0).all()


def test_esr2_pose_phase_moves_only_pose_then_joints():
    score = peaked_score(torch.zeros(G), width=1.0)
    x0 = torch.rand(5, G, generator=torch.Generator().manual_seed(0))
    pose = esr(score, x0, steps=20, delta=0.01, mask=POSE_MASK, generator=torch.Generator().manual_seed(1))
    moved = (pose.x_best != x0).any(dim=0)
    assert moved[:9].any() and not moved[9:].any()
    joints = esr(score, pose.x_best, steps=20, delta=0.01, mask=JOINT_MASK, generator=torch.Generator().manual_seed(2))
    assert torch.equal(joints.x_best[:, :9], pose.x_best[:, :9])
    # esr2 is exactly the two phases chained on one generator.
    g = torch.Generator().manual_seed(7)
    full = esr2(score, x0, steps=20, delta=0.01, generator=g)
    g = torch.Generator().manual_seed(7)
    p1 = esr(score, x0, 20, 0.01, POSE_MASK, g)
    p2 = esr(score, p1.x_best, 20, 0.01, JOINT_MASK, g)
    assert torch.equal(full.x_best, p2.x_best)
    assert (full.score_best >= p1.score_best).all() and (p1.score_best >= score(x0)).all()


def test_esr_acceptance_rule_matches_reference():
    # A score that is sometimes below the 1e-4 floor, so the max(D(old), 1e-4) matters.
    def score(x):
        return torch.sigmoid(40 * x[:, 0] - 8)

    B, steps, delta = 64, 15, 0.05
    x0 = torch.rand(B, G, generator=torch.Generator().manual_seed(0)) * 0.2
    r = esr(score, x0, steps, delta, generator=torch.Generator().manual_seed(5))
    # Reference: the same draws, one chain at a time, plain Python floats.
    g = torch.Generator().manual_seed(5)
    draws = [((2 * torch.rand((B, G), generator=g) - 1) * delta, torch.rand((B,), generator=g)) for _ in range(steps)]
    for b in range(B):
        x, s = x0[b].clone(), float(score(x0[b:b + 1]))
        best_x, best_s, n_acc = x.clone(), s, 0
        for noise, u in draws:
            xn = x + noise[b]
            sn = float(score(xn[None]))
            if float(u[b]) <= sn / max(s, MIN_OLD_SCORE):
                x, s, n_acc = xn, sn, n_acc + 1
                if sn > best_s:
                    best_x, best_s = xn.clone(), sn
        assert torch.allclose(r.x_best[b], best_x)
        assert r.score_best[b].item() == pytest.approx(best_s, rel=1e-5)
        assert r.acceptance_rate[b].item() == pytest.approx(n_acc / steps)


def test_esr_rejects_bad_arguments():
    score = peaked_score(torch.zeros(G))
    x0 = torch.zeros(2, G)
    with pytest.raises(ValueError, match="delta"):
        esr(score, x0, delta=0.0)
    with pytest.raises(ValueError, match="mask"):
        esr(score, x0, mask=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="score_fn"):
        esr(lambda x: x[:, :2], x0)


def test_rows_per_grasp_repeats_cloud_rows_or_keeps_one_for_broadcast():
    cond = torch.arange(6.0).reshape(2, 3)  # two clouds
    rows = rows_per_grasp(cond, 6)  # cloud-major: grasps 0-2 on cloud 0, 3-5 on cloud 1
    assert torch.equal(rows, torch.stack([cond[0]] * 3 + [cond[1]] * 3))
    assert rows_per_grasp(rows, 6) is rows
    one = cond[:1]
    assert torch.equal(rows_per_grasp(one, 4), one.expand(4, 3))
    assert rows_per_grasp(one, 4, keep_single=True) is one
    with pytest.raises(ValueError, match="cannot be split evenly"):
        rows_per_grasp(cond, 5)
    with pytest.raises(ValueError, match="must have shape"):
        rows_per_grasp(cond[0], 2)


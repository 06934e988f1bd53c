"""Diffusion schedule, loss and the DDPM/DDIM sampling loops: determinism, shapes, golden numbers, guidance."""

from __future__ import annotations

import pytest
import torch
from test_models_dexsampler import K, tiny_sampler

from dexgrasp_system.models.diffusion import (
    FEW_STEP_SCHEDULERS,
    DiffusionConfig,
    make_scheduler,
    posterior_variance,
    sample,
    skip_coefficients,
    training_loss,
)


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


@pytest.fixture(scope="module")
def model_and_bps():
    return tiny_sampler(seed=0), torch.rand(2, K, generator=gen(0))


def test_scheduler_matches_published_schedule():
    s = make_scheduler("ddpm")
    assert s.config.num_train_timesteps == 100 and s.config.prediction_type == "epsilon"
    torch.testing.assert_close(s.betas, torch.linspace(1e-4, 1e-2, 100))
    assert make_scheduler("ddim").config.beta_schedule == "linear"
    with pytest.raises(ValueError, match="scheduler"):
        make_scheduler("euler")
    with pytest.raises(ValueError, match="beta_end"):
        DiffusionConfig(beta_end=1e-5)
    assert posterior_variance(s, 0) == 0.0 and 0 < posterior_variance(s, 50) < s.betas[50]


@pytest.mark.parametrize("loss", ["l1", "l2"])
def test_training_loss_is_deterministic_and_differentiable(model_and_bps, loss):
    m, bps = model_and_bps
    m.train()
    try:
        x0 = torch.randn(6, 25, generator=gen(1))
        idx = torch.tensor([0, 0, 0, 1, 1, 1])
        cfg = DiffusionConfig(loss=loss)
        torch.manual_seed(0)  # dropout
        a = training_loss(m, x0, bps, gen(2), idx, cfg)
        torch.manual_seed(0)
        b = training_loss(m, x0, bps, gen(2), idx, cfg)
        assert a.ndim == 0 and torch.equal(a, b)
        a.backward()
        assert m.x_in.weight.grad is not None
    finally:
        m.zero_grad()
        m.eval()


@pytest.mark.parametrize("scheduler, steps", [("ddpm", 10), ("ddim", 5)])
def test_sample_is_deterministic_and_shaped(model_and_bps, scheduler, steps):
    m, bps = model_and_bps
    a = sample(m, bps, 3, scheduler=scheduler, num_inference_steps=steps, generator=gen(5))
    b = sample(m, bps, 3, scheduler=scheduler, num_inference_steps=steps, generator=gen(5))
    c = sample(m, bps, 3, scheduler=scheduler, num_inference_steps=steps, generator=gen(6))
    assert a.shape == (6, 25) and torch.isfinite(a).all()
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_ddpm_default_runs_all_train_steps(model_and_bps):
    m, bps = model_and_bps
    calls = []
    sample(m, bps[:1], 2, generator=gen(0), guidance_fn=lambda x, t: calls.append(t) or torch.zeros_like(x))
    assert calls == list(range(99, -1, -1))


# Golden numbers: computed once with `tiny_sampler(seed=0)` (torch.manual_seed(0) then default init),
# bps = torch.rand(2, 64, generator=seed 0), sample(..., 2, "ddim", 5 steps, generator seed 0), on
# torch 2.13 CPU + diffusers 0.43.0, printing x[:, :4].tolist() and x.sum(). If torch changes its
# default initialisation these must be recomputed the same way (and the change noted in the commit).
GOLDEN_FIRST4 = [
    [-1.4800375699996948, -1.2103803157806396, -0.4073454439640045, -0.6422577500343323],
    [-0.6995015144348145, -0.2301756739616394, -0.042595766484737396, 1.1130774021148682],
    [0.9417774677276611, 0.055491626262664795, -0.255553662776947, -0.5341995358467102],
    [-0.5321207046508789, -1.0351909399032593, 1.2402106523513794, -0.2727329134941101],
]
GOLDEN_SUM = 4.674121856689453


def test_golden_ddim_loop(model_and_bps):
    m, bps = model_and_bps
    x = sample(m, bps, 2, scheduler="ddim", num_inference_steps=5, generator=gen(0))
    torch.testing.assert_close(x[:, :4], torch.tensor(GOLDEN_FIRST4), rtol=0, atol=1e-4)
    assert abs(float(x.sum()) - GOLDEN_SUM) < 1e-3


@pytest.mark.parametrize("scheduler", ["ddpm", "ddim"])
def test_constant_guidance_shifts_the_result(model_and_bps, scheduler):
    """With delta = c each step, x_{t-1} = step(...).prev_sample + c."""
    m, bps = model_and_bps
    base = sample(m, bps, 2, scheduler=scheduler, num_inference_steps=1, generator=gen(3))
    shifted = sample(m, bps, 2, scheduler=scheduler, num_inference_steps=1, generator=gen(3),
                     guidance_fn=lambda x, t: torch.full_like(x, 0.25))
    torch.testing.assert_close(shifted - base, torch.full_like(base, 0.25))
    many = sample(m, bps, 2, scheduler=scheduler, num_inference_steps=4, generator=gen(3),
                  guidance_fn=lambda x, t: torch.full_like(x, 0.25))
    assert not torch.allclose(many, sample(m, bps, 2, scheduler=scheduler, num_inference_steps=4, generator=gen(3)))
    with pytest.raises(ValueError, match="guidance_fn returned shape"):
        sample(m, bps, 2, scheduler=scheduler, num_inference_steps=1, guidance_fn=lambda x, t: x[:1])


class _ConstantDenoiser(torch.nn.Module):
    """Always outputs `value` (B, G): a stand-in whose loss and samples are known in closed form."""

    def __init__(self, value: torch.Tensor):
        super().__init__()
        self.value = value
        self.config = type("C", (), {"grasp_dim": value.shape[-1]})()

    def forward(self, x_t, t, condition, cloud_index=None):
        return self.value.expand(x_t.shape[0], -1)

    def encode_condition(self, condition):
        from dexgrasp_system.models.dexsampler import ConditionCache

        return ConditionCache(torch.zeros(condition.shape[0], 1, 1), (), ())

    def denoise(self, x_t, t, cache, cloud_index):
        return self.value.expand(x_t.shape[0], -1)


def test_x0_prediction_targets_the_clean_grasp_and_samples_land_on_it():
    x_star = torch.linspace(-0.5, 0.5, 25)[None]
    cond = torch.zeros(2, K)
    x0 = x_star.expand(6, -1).clone()
    exact = _ConstantDenoiser(x_star)
    # predicting the clean grasp exactly costs nothing under "sample", and |x0 - noise| under "epsilon"
    assert float(training_loss(exact, x0, cond[:1].expand(6, -1), torch.Generator().manual_seed(0),
                               config=DiffusionConfig(prediction="sample"))) == pytest.approx(0.0, abs=1e-7)
    zero = _ConstantDenoiser(torch.zeros(1, 25))
    g = torch.Generator().manual_seed(1)
    eps_loss = training_loss(zero, x0, cond[:1].expand(6, -1), g, config=DiffusionConfig(prediction="epsilon"))
    g2 = torch.Generator().manual_seed(1)  # the loss draws t first, then the noise, from one generator
    torch.randint(0, 100, (6,), generator=g2)
    noise = torch.randn((6, 25), generator=g2)
    assert float(eps_loss) == pytest.approx(float(noise.abs().mean()), rel=1e-6)
    # every sampler, with an x0-predicting model that always says x_star, ends exactly there
    for kind in ("ddpm", *FEW_STEP_SCHEDULERS):
        out = sample(exact, cond, 3, kind, generator=torch.Generator().manual_seed(2),
                     config=DiffusionConfig(prediction="sample"))
        # DEIS stops at t = 0, not at sigma = 0: what is left is the t = 0 noise, sigma_0 = sqrt(beta_0) = 0.01
        atol = 6 * DiffusionConfig().beta_start ** 0.5 if kind == "deis" else 1e-5
        torch.testing.assert_close(out, x_star.expand(6, -1), atol=atol, rtol=0)
    with pytest.raises(ValueError, match="prediction"):
        DiffusionConfig(prediction="v")


class _SkipOracle(_ConstantDenoiser):
    """A skip-prediction network that knows the one clean grasp: F = (x_star - a(t) x_t) / c_out(t), so that the
    skip's x0_hat is x_star at every t; `scale` multiplies F (an F error of (scale - 1) F)."""

    def __init__(self, x_star, config, scale=1.0):
        super().__init__(x_star)
        self.abar, self.sigma_data, self.scale = make_scheduler("ddpm", config).alphas_cumprod, config.sigma_data, scale

    def forward(self, x_t, t, condition, cloud_index=None):
        return self.denoise(x_t, t, None, None)

    def denoise(self, x_t, t, cache, cloud_index):
        a, c_out = skip_coefficients(self.abar[t].unsqueeze(1).to(x_t), self.sigma_data)
        return self.scale * (self.value - a * x_t) / c_out


def test_skip_coefficients_follow_karras_preconditioning_in_vp_form():
    # independent reference: for data x0 ~ N(0, sd^2) and y = x_t / sqrt(abar) = x0 + sigma n, the skip makes F's
    # target (x0 - c_skip y) / c_out of unit variance, and c_skip minimises the variance of x0 - c_skip y
    sd = 0.5
    g = gen(4)
    for abar in (0.9997, 0.92, 0.60):
        abar_t = torch.tensor(abar, dtype=torch.float64)
        x0 = sd * torch.randn(200_000, generator=g, dtype=torch.float64)
        x_t = abar_t.sqrt() * x0 + (1 - abar_t).sqrt() * torch.randn(200_000, generator=g, dtype=torch.float64)
        a, c_out = skip_coefficients(abar_t, sd)
        target = (x0 - a * x_t) / c_out
        assert float(target.std()) == pytest.approx(1.0, rel=0.01)
        best = float((x0 * x_t).mean() / (x_t * x_t).mean())  # least squares x0 ~ k x_t
        assert float(a) == pytest.approx(best, rel=0.02)
    # at low noise the skip passes x_t through and F barely matters; at t = 1 of the published schedule c_out ~ 0.017
    a1, c1 = skip_coefficients(make_scheduler("ddpm").alphas_cumprod[1].double(), sd)
    assert float(a1) == pytest.approx(1.0, abs=2e-3) and float(c1) == pytest.approx(0.017, abs=1e-3)
    with pytest.raises(ValueError, match="sigma_data"):
        DiffusionConfig(sigma_data=0.0)


@pytest.mark.parametrize("prediction", ["skip", "skip_edm"])
def test_skip_predictions_train_on_x0_or_F_and_sample_through_the_skip(prediction):
    config = DiffusionConfig(prediction=prediction)
    x_star = torch.linspace(-0.5, 0.5, 25)[None]
    cond = torch.zeros(2, K)
    x0 = x_star.expand(6, -1).clone()
    assert make_scheduler("ddpm", config).config.prediction_type == "sample"  # the scheduler reads x0_hat
    exact = _SkipOracle(x_star, config)
    assert float(training_loss(exact, x0, cond[:1].expand(6, -1), gen(0), config=config)) == pytest.approx(0, abs=1e-6)
    # an F that is 10 % off: "skip" weighs the error as it reaches x0 (c_out |F| / 10), "skip_edm" in F's units
    off = _SkipOracle(x_star, config, scale=1.1)
    g2 = gen(5)
    t = torch.randint(0, 100, (6,), generator=g2)
    noise = torch.randn((6, 25), generator=g2)
    abar_t = make_scheduler("ddpm").alphas_cumprod[t].unsqueeze(1)
    x_t = abar_t.sqrt() * x0 + (1 - abar_t).sqrt() * noise
    F = off.denoise(x_t, t, None, None) / 1.1
    a, c_out = skip_coefficients(abar_t, config.sigma_data)
    expect = (0.1 * F).abs() * (1 if prediction == "skip_edm" else c_out)
    assert float(training_loss(off, x0, cond[:1].expand(6, -1), gen(5), config=config)) == pytest.approx(
        float(expect.mean()), rel=1e-5)
    # every sampler, with the oracle, ends on x_star (through the skip, with and without guidance)
    for kind in ("ddpm", *FEW_STEP_SCHEDULERS):
        out = sample(exact, cond, 3, kind, generator=gen(2), config=config)
        atol = 6 * DiffusionConfig().beta_start ** 0.5 if kind == "deis" else 1e-4
        torch.testing.assert_close(out, x_star.expand(6, -1), atol=atol, rtol=0)


@pytest.mark.parametrize("scheduler", ["dpm", "dpmk", "unipc", "deis", "ddimt", "sde", "ddpms"])
def test_multistep_solvers_are_deterministic_and_take_their_step_count(model_and_bps, scheduler):
    model, bps = model_and_bps
    calls = []

    class Counting(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.inner, self.config = model, model.config

        def encode_condition(self, c):
            return self.inner.encode_condition(c)

        def denoise(self, *a):
            calls.append(1)
            return self.inner.denoise(*a)

    a = sample(Counting(), bps[:1], 3, scheduler, 5, gen(3))
    assert len(calls) == 5 and a.shape == (3, 25) and torch.isfinite(a).all()
    b = sample(model, bps[:1], 3, scheduler, 5, gen(3))
    torch.testing.assert_close(a, b, atol=0, rtol=0)


@pytest.mark.parametrize("scheduler", ["ddpm", *FEW_STEP_SCHEDULERS])
def test_egd_at_lambda_zero_is_bit_identical_to_unguided_for_every_solver(model_and_bps, scheduler):
    from dexgrasp_system.planning.refine import make_egd_guidance

    m, bps = model_and_bps
    never = type("NoEvaluator", (), {"log_prob_success_grad": lambda *a: pytest.fail("evaluated at lambda 0")})()
    guidance = make_egd_guidance(never, bps[:1], 0.0)
    plain = sample(m, bps[:1], 4, scheduler, 6, gen(5))
    guided = sample(m, bps[:1], 4, scheduler, 6, gen(5), guidance_fn=guidance)
    assert torch.equal(plain, guided)


def test_the_stochastic_few_step_samplers_draw_fresh_noise_each_step(model_and_bps):
    """sde and ddpms add noise at every step (as DDPM does); dpm solves the ODE: from the same start x_T, only
    the stochastic ones change when the generator's later draws change."""
    model, bps = model_and_bps

    def run(kind, later):  # the first draw (x_T) is seed 3's; every later draw comes from seeds `later` + i
        g = torch.Generator().manual_seed(3)
        x_T = torch.randn((3, 25), generator=g)
        real = torch.randn
        calls = []

        def randn(*a, generator=None, **k):
            calls.append(1)
            if len(calls) == 1:
                return x_T.clone()
            return real(*a, generator=torch.Generator().manual_seed(later + len(calls)), **k)

        torch.randn, out = randn, None
        try:
            out = sample(model, bps[:1], 3, kind, 5, torch.Generator().manual_seed(0))
        finally:
            torch.randn = real
        return out

    for kind in ("sde", "ddpms"):
        assert not torch.allclose(run(kind, 10), run(kind, 20))
    torch.testing.assert_close(run("dpm", 10), run("dpm", 20), atol=0, rtol=0)


def _reference_ancestral(model, bps, n, steps, seed, step_scale, init_scale, w=1.0):
    """The strided DDPM posterior sampler written out from alphas_cumprod alone (eps prediction, "fixed_small"
    variance), with the same generator draws as `sample`: x_T first, then one draw per step with t > 0.
    w != 1: eps = eps(null) + w (eps(bps) - eps(null)), the null the model's own learned condition."""
    T = DiffusionConfig().num_train_timesteps
    abar = make_scheduler("ddpm").alphas_cumprod.double()
    g = gen(seed)
    x = torch.randn((n, 25), generator=g) * init_scale
    cache = model.encode_condition(bps)
    idx = torch.zeros(n, dtype=torch.long)
    ts = list(range(0, T, T // steps))[::-1]
    for i, t in enumerate(ts):
        prev = ts[i + 1] if i + 1 < len(ts) else -1
        a_t, a_prev = abar[t], (abar[prev] if prev >= 0 else torch.tensor(1.0, dtype=torch.float64))
        tt = torch.full((n,), t, dtype=torch.long)
        eps = model.denoise(x, tt, cache, idx).double()
        if w != 1.0:
            eps_null = model.denoise(x, tt, model.encode_condition(model.null_condition[None]), idx).double()
            eps = eps_null + w * (eps - eps_null)
        x0 = (x.double() - (1 - a_t).sqrt() * eps) / a_t.sqrt()
        alpha = a_t / a_prev
        mean = a_prev.sqrt() * (1 - alpha) / (1 - a_t) * x0 + alpha.sqrt() * (1 - a_prev) / (1 - a_t) * x.double()
        if t > 0:
            var = ((1 - a_prev) / (1 - a_t) * (1 - alpha)).clamp(min=1e-20)
            mean = mean + step_scale * var.sqrt() * torch.randn((n, 25), generator=g).double()
        x = mean.float()
    return x


@pytest.mark.parametrize("step_scale,init_scale", [(1.0, 1.0), (0.5, 0.8), (0.0, 1.0), (0.7, 0.0)])
def test_the_ancestral_temperatures_match_a_written_out_sampler(model_and_bps, step_scale, init_scale):
    model, bps = model_and_bps
    out = sample(model, bps[:1], 4, "ddpms", 5, gen(7), step_noise_scale=step_scale, init_noise_scale=init_scale)
    ref = _reference_ancestral(model, bps[:1], 4, 5, 7, step_scale, init_scale)
    torch.testing.assert_close(out, ref, atol=2e-5, rtol=0)
    if (step_scale, init_scale) == (1.0, 1.0):  # the published sampler, bit for bit
        assert torch.equal(out, sample(model, bps[:1], 4, "ddpms", 5, gen(7)))


def test_without_step_noise_the_ancestral_sampler_ignores_later_draws(model_and_bps):
    model, bps = model_and_bps
    g1, g2 = gen(4), gen(4)
    a = sample(model, bps[:1], 3, "ddpm", 10, g1, step_noise_scale=0.0)
    b = sample(model, bps[:1], 3, "ddpm", 10, g2, step_noise_scale=0.0)
    assert torch.equal(a, b)
    noisy = sample(model, bps[:1], 3, "ddpm", 10, gen(4))
    assert not torch.allclose(a, noisy)


def test_bad_temperatures_are_refused(model_and_bps):
    model, bps = model_and_bps
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="step_noise_scale"):
            sample(model, bps[:1], 2, "ddpms", 5, gen(0), step_noise_scale=bad)
        with pytest.raises(ValueError, match="init_noise_scale"):
            sample(model, bps[:1], 2, "ddpms", 5, gen(0), init_noise_scale=bad)
    with pytest.raises(ValueError, match="ancestral"):  # the ODE solvers add no fresh noise to scale
        sample(model, bps[:1], 2, "dpm", 5, gen(0), step_noise_scale=0.5)
    torch.testing.assert_close(sample(model, bps[:1], 2, "dpm", 5, gen(0), init_noise_scale=0.5),
                               sample(model, bps[:1], 2, "dpm", 5, gen(0), init_noise_scale=0.5))


def _null_trained_sampler():
    from test_models_dexsampler import TINY

    from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

    torch.manual_seed(5)
    m = DexSampler(DexSamplerConfig(**TINY, cond_drop=0.2)).eval()
    with torch.no_grad():  # a null unlike any cloud's BPS, so that guidance has something to push against
        m.null_condition.copy_(torch.rand(K, generator=gen(9)) * 0.3)
    return m


@pytest.mark.parametrize("w", [0.0, 2.0, 3.5])
def test_classifier_free_guidance_matches_a_written_out_sampler(model_and_bps, w):
    model, (_, bps) = _null_trained_sampler(), model_and_bps
    out = sample(model, bps[:1], 4, "ddpms", 5, gen(3), guidance_scale=w)
    torch.testing.assert_close(out, _reference_ancestral(model, bps[:1], 4, 5, 3, 1.0, 1.0, w), atol=3e-5, rtol=0)
    if w == 0.0:  # the unconditioned model alone: the same as conditioning on the null itself
        torch.testing.assert_close(out, sample(model, model.null_condition[None].detach(), 4, "ddpms", 5, gen(3)),
                                   atol=1e-6, rtol=0)
    else:
        assert not torch.allclose(out, sample(model, bps[:1], 4, "ddpms", 5, gen(3)), atol=1e-3)


def test_guidance_scale_1_is_the_unguided_sampler_and_bad_scales_are_refused(model_and_bps):
    model, bps = model_and_bps
    null_model = _null_trained_sampler()
    for m in (model, null_model):  # w = 1 never evaluates the null: bit for bit the conditional sampler
        assert torch.equal(sample(m, bps, 3, "ddpms", 5, gen(1), guidance_scale=1.0),
                           sample(m, bps, 3, "ddpms", 5, gen(1)))
    with pytest.raises(ValueError, match="cond-drop"):  # trained without a null condition
        sample(model, bps, 3, "ddpms", 5, gen(1), guidance_scale=2.0)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="guidance_scale"):
            sample(null_model, bps, 3, "ddpms", 5, gen(1), guidance_scale=bad)

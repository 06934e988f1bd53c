"""The diffusion schedule, training loss and sampling loop of DexDiffuser, on diffusers' schedulers.

DDPM with T = 100 train steps and linear beta 1e-4..1e-2, predicting eps (FACTS section 4); DDIM
(eta = 0) on the same betas for fewer steps. The loop lives here, not in diffusers, so guidance
(EGD) stays visible: see `sample`.
Shapes: B grasps (= B_c clouds x grasps per cloud), G = 25 normalised grasp dim.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from dexgrasp_system.models.layers import check_positive

# ddpm: the published ancestral sampler (T steps); ddim: DDIM, eta 0; ddimt: the same with "trailing"
# timestep spacing (the last step lands on t = T - 1, the pure-noise end); dpm: DPM-Solver++ (2M,
# multistep); dpmk: the same on Karras sigmas; unipc: UniPC (multistep predictor-corrector); deis: DEIS
# (2nd order, multistep); sde: SDE-DPM-Solver++ (2nd order, multistep, fresh noise each step: a stochastic
# sampler, as DDPM is, while the others solve the deterministic ODE); ddpms: the published ancestral sampler
# on fewer, evenly strided steps. All but ddpm take few steps (config.ddim_steps).
SchedulerKind = Literal["ddpm", "ddim", "ddimt", "dpm", "dpmk", "unipc", "deis", "sde", "ddpms"]
FEW_STEP_SCHEDULERS = ("ddim", "ddimt", "dpm", "dpmk", "unipc", "deis", "sde", "ddpms")
ANCESTRAL_SCHEDULERS = ("ddpm", "ddpms")  # the DDPM posterior steps, whose fresh noise step_noise_scale scales
LossKind = Literal["l1", "l2"]
# What the network predicts: the noise eps (published) or the clean grasp x0 ("sample"). x0 fits the
# training objects far better here (tools/fidelity_probes: strict 25-57 % vs 12-39 % per object): at low
# noise an eps target asks the network to amplify millimetre offsets by 1/sigma_t.
# "skip" and "skip_edm": x0 through a skip connection (Karras et al. 2022's preconditioning, written for the VP
# process): x0_hat = c_skip(t) x_t / sqrt(abar_t) + c_out(t) F, F the network's output (`skip_coefficients`). A
# plain x0 network must copy x_t through its layers to say "this grasp is already clean", and it cannot to the
# millimetre: the shipped sampler's one-shot estimate at t = 1 is 0.79 cm from the positive it was handed, worse
# than the noise's own 0.55 (tools/fidelity_probes/lowt_probe.py, bench_results/fidelity_lowt.md). With the skip,
# F's error reaches x0 scaled by c_out, 0.017 at t = 1. "skip" measures the loss on x0 (as "sample" does);
# "skip_edm" on F itself (the error over c_out: every timestep's target of unit variance, EDM's weighting).
# Measured (README "Where the last centimetre is lost"): the skip removes the excess at t 1-2 (0.77 -> 0.52 cm),
# but from t 5 up every network stays about 1 cm off; bench fidelity is level (skip_edm two-stage 47.8 % against
# x0's 46.6 %) and the unseen sets lose 1.4 points, so the recipe keeps "sample".
PredictionKind = Literal["epsilon", "sample", "skip", "skip_edm"]
PREDICTION_KINDS: tuple[str, ...] = ("epsilon", "sample", "skip", "skip_edm")
SKIP_PREDICTIONS: tuple[str, ...] = ("skip", "skip_edm")
# guidance_fn(x_t (B, G), t (int timestep)) -> delta (B, G), added after each step (see `sample`).
GuidanceFn = Callable[[torch.Tensor, int], torch.Tensor]


@dataclass(frozen=True)
class DiffusionConfig:
    num_train_timesteps: int = 100
    beta_start: float = 1e-4
    beta_end: float = 1e-2
    loss: LossKind = "l1"  # the public scripts train with L1; the paper writes L2
    prediction: PredictionKind = "epsilon"
    # the skip predictions' data scale (normalised units): the strict positives' per-coordinate std is 0.35
    # (translation / 0.2 m), 0.57 (rot6d), 0.25-0.45 (joints scaled to [-1, 1]), 0.45 over all (51 train objects,
    # 14380 grasps); 0.5 as in Karras et al.
    sigma_data: float = 0.5
    ddim_steps: int = 20  # default num_inference_steps for scheduler="ddim"
    # Normalised grasps lie roughly in [-1, 1] but translations may exceed it: no clipping by default.
    clip_sample: bool = False

    def __post_init__(self):
        check_positive(num_train_timesteps=self.num_train_timesteps, beta_start=self.beta_start,
                       ddim_steps=self.ddim_steps, sigma_data=self.sigma_data)
        if not self.beta_end > self.beta_start:
            raise ValueError(f"{self.beta_end=} must exceed {self.beta_start=}")
        if self.loss not in ("l1", "l2"):
            raise ValueError(f"{self.loss=} must be 'l1' or 'l2'")
        if self.prediction not in PREDICTION_KINDS:
            raise ValueError(f"{self.prediction=} must be one of {PREDICTION_KINDS}")
        if self.ddim_steps > self.num_train_timesteps:
            raise ValueError(f"{self.ddim_steps=} must be <= {self.num_train_timesteps=}")


def _diffusers():
    try:
        import diffusers
    except ImportError as e:  # heavy optional dependency: import lazily, name the fix
        raise ImportError("the diffusion models need `diffusers`: pip install diffusers") from e
    return diffusers


def make_scheduler(kind: SchedulerKind = "ddpm", config: DiffusionConfig | None = None):
    """A fresh diffusers scheduler of ``kind`` (they are stateful: one per sampling run)."""
    config = config or DiffusionConfig()
    d = _diffusers()
    common = dict(num_train_timesteps=config.num_train_timesteps, beta_start=config.beta_start,
                  beta_end=config.beta_end, beta_schedule="linear",
                  prediction_type="epsilon" if config.prediction == "epsilon" else "sample",
                  clip_sample=config.clip_sample)
    if kind in ("ddpm", "ddpms"):
        return d.DDPMScheduler(variance_type="fixed_small", **common)
    if kind in ("ddim", "ddimt"):
        return d.DDIMScheduler(timestep_spacing="trailing" if kind == "ddimt" else "leading", **common)
    common.pop("clip_sample")  # the multistep solvers have no clipping option (thresholding is off)
    if kind in ("dpm", "dpmk", "sde"):
        return d.DPMSolverMultistepScheduler(algorithm_type="sde-dpmsolver++" if kind == "sde" else "dpmsolver++",
                                             solver_order=2, use_karras_sigmas=kind == "dpmk", **common)
    if kind == "unipc":
        return d.UniPCMultistepScheduler(solver_order=2, **common)
    if kind == "deis":
        return d.DEISMultistepScheduler(solver_order=2, **common)
    raise ValueError(f"scheduler {kind=} must be one of 'ddpm', {', '.join(map(repr, FEW_STEP_SCHEDULERS))}")


def skip_coefficients(abar_t: torch.Tensor, sigma_data: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(a, c_out) with x0_hat = a x_t + c_out F for the skip predictions at abar_t (any shape).

    In the VP process x_t / sqrt(abar) = x0 + sigma n with sigma^2 = (1 - abar) / abar; Karras et al.'s c_skip =
    sigma_d^2 / (sigma^2 + sigma_d^2) and c_out = sigma sigma_d / sqrt(sigma^2 + sigma_d^2) make F's target
    (x0 - c_skip x_t / sqrt(abar)) / c_out of unit variance for data of std sigma_d; a = c_skip / sqrt(abar).
    """
    s2 = (1 - abar_t) / abar_t
    c_skip = sigma_data**2 / (s2 + sigma_data**2)
    c_out = s2.sqrt() * sigma_data / (s2 + sigma_data**2).sqrt()
    return c_skip / abar_t.sqrt(), c_out


def clean_estimate(out: torch.Tensor, x_t: torch.Tensor, abar_t: torch.Tensor, config: DiffusionConfig) -> torch.Tensor:
    """The network's output as the scheduler reads it: x0_hat for the skip predictions (abar_t broadcast
    against x_t), else the output unchanged (eps or x0)."""
    if config.prediction not in SKIP_PREDICTIONS:
        return out
    a, c_out = skip_coefficients(abar_t, config.sigma_data)
    return a * x_t + c_out * out


def training_loss(model, x0: torch.Tensor, condition: torch.Tensor, generator: torch.Generator | None = None,
                  cloud_index: torch.Tensor | None = None, config: DiffusionConfig | None = None) -> torch.Tensor:
    """Mean L1 (or L2) between the true and predicted eps (or x0, for prediction="sample" and "skip"; F's
    target, for "skip_edm") at uniformly drawn timesteps.

    x0 (B, G) normalised grasps; condition: BPS (B_c, K) or clouds (B_c, N, 3); cloud_index (B,)
    long maps each grasp to its condition row (default: one row per grasp).
    """
    config = config or DiffusionConfig()
    sched = make_scheduler("ddpm", config)
    B = x0.shape[0]
    t = torch.randint(0, config.num_train_timesteps, (B,), generator=generator, device=x0.device)
    noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype, device=x0.device)
    x_t = sched.add_noise(x0, noise, t)
    out = model(x_t, t, condition, cloud_index)
    if config.prediction in SKIP_PREDICTIONS:
        abar_t = sched.alphas_cumprod.to(x0)[t].unsqueeze(1)
        err = clean_estimate(out, x_t, abar_t, config) - x0
        if config.prediction == "skip_edm":
            err = err / skip_coefficients(abar_t, config.sigma_data)[1]
    else:
        err = out - (noise if config.prediction == "epsilon" else x0)
    return err.abs().mean() if config.loss == "l1" else (err**2).mean()


@torch.no_grad()
def sample(model, condition: torch.Tensor, num_grasps: int, scheduler: SchedulerKind = "ddpm",
           num_inference_steps: int | None = None, generator: torch.Generator | None = None,
           guidance_fn: GuidanceFn | None = None, config: DiffusionConfig | None = None,
           step_noise_scale: float = 1.0, init_noise_scale: float = 1.0,
           guidance_scale: float = 1.0) -> torch.Tensor:
    """num_grasps normalised grasps per condition row -> x0 (B_c * num_grasps, G), cloud-major order.

    Each step, with x_t the current sample and out = model.denoise(x_t, t, cache, cloud_index) (eps, or
    x0 for prediction="sample": the scheduler knows which; for "skip" and "skip_edm", out is first read as x0
    through the skip, `clean_estimate`):
        x_{t-1} = scheduler.step(out, t, x_t, generator=generator).prev_sample + guidance_fn(x_t, t)
    For DDPM prev_sample = mu_theta(x_t, t) + sigma_t z, so the delta shifts the posterior mean
    (EGD's lambda * g_guide; a guidance_fn that wants the public code's variance factor multiplies
    by `posterior_variance(scheduler, t)` itself). For DDIM (eta = 0) it shifts the deterministic
    update. guidance_fn runs with gradients enabled so it may differentiate an evaluator in x_t.
    The model should be in eval() mode (dropout); the result is deterministic for a fixed generator.

    Two temperatures (1: the published sampler, bit for bit): step_noise_scale multiplies the fresh noise of
    the ancestral steps (ddpm, ddpms: sigma_t z becomes step_noise_scale sigma_t z; 0 makes them deterministic
    posterior-mean steps), init_noise_scale the starting noise x_T ~ N(0, init_noise_scale^2 I).

    guidance_scale w != 1: classifier-free guidance, for a sampler trained with a null condition (its
    config's cond_drop > 0): out = out_null + w (out - out_null), out_null the same network's output for the
    learned null condition at the same x_t and t (eps or x0 alike: both are linear in it). 1: unguided, bit
    for bit; 0: the unconditioned model alone.
    """
    if num_grasps < 1:
        raise ValueError(f"{num_grasps=} must be >= 1")
    for key, value in (("step_noise_scale", step_noise_scale), ("init_noise_scale", init_noise_scale),
                       ("guidance_scale", guidance_scale)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{key}={value} must be finite and >= 0")
    if step_noise_scale != 1.0 and scheduler not in ANCESTRAL_SCHEDULERS:
        raise ValueError(f"step_noise_scale applies to the ancestral schedulers {ANCESTRAL_SCHEDULERS}, "
                         f"not {scheduler=}")
    config = config or DiffusionConfig()
    sched = make_scheduler(scheduler, config)
    if step_noise_scale != 1.0:
        _scale_step_variance(sched, step_noise_scale)
    if num_inference_steps is None:
        num_inference_steps = config.num_train_timesteps if scheduler == "ddpm" else config.ddim_steps
    takes_generator = "generator" in inspect.signature(sched.step).parameters  # UniPC is deterministic
    if not 1 <= num_inference_steps <= config.num_train_timesteps:
        raise ValueError(f"{num_inference_steps=} must be in [1, {config.num_train_timesteps}]")
    C = condition.shape[0]
    cache = guided_cache(model, condition, guidance_scale)
    device = cache.context.device
    cloud_index = torch.arange(C, device=device).repeat_interleave(num_grasps)
    B, G = cloud_index.shape[0], model.config.grasp_dim
    x = torch.randn((B, G), generator=generator, device=device) * sched.init_noise_sigma
    if init_noise_scale != 1.0:
        x = x * init_noise_scale
    sched.set_timesteps(num_inference_steps, device=device)
    abar = sched.alphas_cumprod.to(device)
    for t in sched.timesteps:
        t_int = int(t)
        eps = denoiser_output(model, x, t_int, cache, cloud_index, C, guidance_scale, abar[t_int], config)
        x_prev = (sched.step(eps, t, x, generator=generator) if takes_generator else sched.step(eps, t, x)).prev_sample
        if guidance_fn is not None:
            with torch.enable_grad():
                delta = guidance_fn(x, t_int)
            if delta.shape != x.shape:
                raise ValueError(f"guidance_fn returned shape {tuple(delta.shape)}, expected {tuple(x.shape)}")
            x_prev = x_prev + delta.detach()
        x = x_prev
    return x


def guided_cache(model, condition: torch.Tensor, guidance_scale: float):
    """The condition cache that `denoiser_output` reads: the C rows of ``condition``, and for classifier-free
    guidance (w != 1) C learned null rows after them, so that each step is one denoiser call on 2B grasps."""
    if guidance_scale == 1.0:
        return model.encode_condition(condition)
    return model.encode_condition(torch.cat([condition, model.null_conditions(condition.shape[0])]))


def denoiser_output(model, x: torch.Tensor, t: int, cache, cloud_index: torch.Tensor, num_clouds: int,
                    guidance_scale: float, abar_t: torch.Tensor, config: DiffusionConfig) -> torch.Tensor:
    """One step's network output as the scheduler reads it: x (B, G) at train step t, cloud_index (B,) into the
    first num_clouds rows of ``guided_cache``'s cache; guided (w != 1), out = out_null + w (out - out_null) from one
    call, then read through the skip for the skip predictions (`clean_estimate`; linear in F, so after guidance)."""
    guided = guidance_scale != 1.0
    index = torch.cat([cloud_index, cloud_index + num_clouds]) if guided else cloud_index
    tt = torch.full((len(index),), t, dtype=torch.long, device=x.device)
    out = model.denoise(torch.cat([x, x]) if guided else x, tt, cache, index)
    if guided:
        B = x.shape[0]
        out = out[B:] + guidance_scale * (out[:B] - out[B:])
    return clean_estimate(out, x, abar_t, config)


def _scale_step_variance(sched, scale: float) -> None:
    """Make a diffusers DDPMScheduler add scale * sigma_t z instead of sigma_t z (its step reads the variance
    through _get_variance, for variance_type "fixed_small")."""
    if sched.config.variance_type != "fixed_small":
        raise ValueError(f"step_noise_scale needs variance_type 'fixed_small', not {sched.config.variance_type!r}")
    unscaled = sched._get_variance
    sched._get_variance = lambda t, predicted_variance=None, variance_type=None: (
        scale**2 * unscaled(t, predicted_variance=predicted_variance, variance_type=variance_type))


def posterior_variance(scheduler, t: int) -> float:
    """The DDPM posterior variance beta~_t = (1 - abar_{t-1}) / (1 - abar_t) * beta_t at train step t."""
    abar = scheduler.alphas_cumprod
    abar_prev = abar[t - 1] if t > 0 else torch.tensor(1.0)
    return float((1 - abar_prev) / (1 - abar[t]) * scheduler.betas[t])

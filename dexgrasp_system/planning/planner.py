"""GraspPlanner: object cloud in O -> ranked Allegro grasps in O, by one of the DESIGN method names.

The method names, their grammar and each family's sampling are registered in planning/methods.py; the
models (and their checkpoint files) in models/registry.py. In short, a name is a family (`ffhnet`,
`dexs-pn2`, `dexs-bps`, `unidexgrasp`) with `-egd` (evaluator-guided diffusion), `-esr1` / `-esr2`
(evaluator-sampling refinement), `-tta` (UniDexGrasp's test-time adaptation, planning/tta.py), `-cr` and a
few-step solver suffix (`-ddim`, `-dpm`, ...) where the family allows them; `-pg`: physics guidance
(planning/physics_guidance.py; beyond the paper), CR's energy guiding the last denoising steps.
- `-cr`: the top `PlannerConfig.cr_top_k` grasps refined against the observed cloud and, when given, the
  support plane (planning/cloud_refine.py; beyond the paper), then re-scored. When the planner has a
  ShapeCompleter (models/completion.py; `from_pretrained` loads it when its checkpoint is there) and
  `PlannerConfig.cr_completion` is on, its prediction of the unseen surface joins the observed cloud.
The unidexgrasp methods are given a complete object cloud (perception/complete.py: the whole surface, in
O) where the others get the partial view; they re-centre it at its own centroid (frame U), have no
evaluator, and rank by their own density (its scores are the density relative to the best grasp's).
Every other method refines (ESR) and ranks with the DexEvaluator. FFHNet methods use the DexEvaluator too
when it is loaded, so their scores are comparable with DexS ones, and fall back to the FFHNet
evaluator (pose only) otherwise; EGD always needs the DexEvaluator (it differentiates it).
The models work on normalised grasps (grasp.representation); the planner returns metric grasps.
Shapes: N cloud points, B grasps, G = 25, K BPS points.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from dexgrasp_system.grasp.representation import R_SLICE, GraspNormalizer
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.dexevaluator import DexEvaluator
from dexgrasp_system.models.diffusion import DiffusionConfig, make_scheduler
from dexgrasp_system.models.layers import config_from_dict
from dexgrasp_system.models.registry import BY_PLANNER_ARG, KINDS
from dexgrasp_system.paths import PACKAGE_DIR
from dexgrasp_system.planning.methods import (  # noqa: F401 (re-exported: the planner's public names)
    COMPLETE_CLOUD_METHODS,
    DEFAULT_METHOD,
    FAMILIES,
    FEW_STEPS,
    METHODS,
    MethodSpec,
    parse_method,
)
from dexgrasp_system.planning.refine import esr1, esr2, make_egd_guidance

UNIDEX_METHODS = COMPLETE_CLOUD_METHODS  # they plan on complete clouds
DEFAULT_WEIGHTS_DIR = PACKAGE_DIR / "weights"
# Checkpoint names (NAME.safetensors + NAME.json) in a weights dir by the planner's model keys, written by
# `make train`; the kinds marked required must be there, the others are loaded when present.
CHECKPOINTS = {k.planner_arg: k.checkpoint for k in KINDS.values()}
REQUIRED_CHECKPOINTS = tuple(k.planner_arg for k in KINDS.values() if k.required)


def _key(kind: str) -> str:
    """The planner's model key of a model kind."""
    return KINDS[kind].planner_arg


def generator_checkpoint(method: str) -> str:
    """The checkpoint file stem (in a weights folder) of the model that generates a method's grasps."""
    return KINDS[FAMILIES[parse_method(method).family].generator].checkpoint


TABLE_ROUNDS_STREAM = 0x7AB1E5  # the random stream of PlannerConfig.table_rounds' extra draws (xor the seed)


@dataclass(frozen=True)
class PlannerConfig:
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)  # must match the sampler's training
    ddim_steps: int | None = None  # steps of the few-step solvers (-dpm, -ddim, ...); None: FEW_STEPS
    # Sampling temperatures of the diffusion families (models.diffusion.sample; 1: the published sampler): the
    # ancestral steps' fresh noise (ddpm, ddpms only; None: planning.methods.STEP_NOISE, the paper's 1 on the 100
    # DDPM steps, 0 on the 5 strided ones) and the starting noise x_T.
    step_noise_scale: float | None = None
    init_noise_scale: float = 1.0
    # Classifier-free guidance weight w of the diffusion families (models.diffusion.sample): 1 unguided; other
    # values need a sampler trained with a null condition (train --cond-drop). None: planning.methods.GUIDANCE's
    # weight for the scheduler when the sampler has a null condition, else 1.
    guidance_scale: float | None = None
    # EGD's lambda (dimensionless; FACTS 4 leaves it to tuning). Chosen with the shipped evaluator on 12 of its
    # validation objects (tools/guidance_probe.py --names evaluator-held-out, 2 views x 20 grasps, -ddpms;
    # bench_results/guidance_probe/heldout_esr_egd.md): on the 9 objects every lambda ran, strict 35.6 % at 0.01
    # (unguided 35.8), 39.2 % at 0.1, 34.2 at 0.3, 25.6 at 1. On the unseen sets it then added only +0.1
    # (34.9 % against 34.8, bench_results/grasps_tables24.md). (With the evaluator before 5cc89dd, 0.1 dropped
    # dexdiffuser success to 10-19 % and >= 1 pushed every grasp off the object.)
    egd_lambda: float = 0.1
    egd_scale_by_variance: bool = True  # multiply the guidance by beta~_t, as the public code does
    # MH steps per ESR phase. The public default is 100; 25 measured the same success (bench grasps) in a
    # quarter of the time, with the paper's delta = 0.001, at which a chain moves little either way.
    esr_steps: int = 25
    # ESR proposal half-width, normalised grasp units (the public default; 0.03 is 6 mm of hand position).
    # With D alone as the target, wider chains climb the evaluator and lose in physics (same probe as egd_lambda,
    # 12 objects): strict 44.6 % at 0.001 (unrefined 43.3), 38.3 at 0.01, 28.5 at 0.03, 22.5 at 0.1, while the
    # evaluator's mean score of the kept state rises 0.58 -> 0.71 (tools/esr_score_probe.py). With the depth term
    # below (same probe, bench_results/guidance_probe/heldout_esr_depth.md): 45.0 % at 0.001, 50.4 at 0.01, 51.5
    # at 0.03.
    esr_delta: float = 0.001
    # ESR refines only the esr_top_k best-scored samples (None: all, as the paper does). Its cost is one
    # evaluator pass per MH step over every chain, so this cuts it by B / esr_top_k; the grasps a robot
    # uses are the best-ranked ones, and a chain keeps its grasp's neighbourhood (steps of up to 0.2 mm at the
    # default delta, 6 mm at 0.03), so it rarely lifts one from far below the top. 64 >= the 20 grasps per view
    # of `bench grasps`.
    esr_top_k: int | None = 64
    # ESR's target (beyond the paper; 0: the paper's, D alone): D(x) exp(-depth(x) / esr_depth_scale_m), depth the
    # deepest point (m) of what the camera saw (CR's subsample of the cloud) and of the ShapeCompleter's unseen
    # surface inside the hand (hand SDF), when the completer is loaded. Why: among one sample's small steps the
    # DexEvaluator ranks what holds at chance (within-sample AUROC 0.53, bench_results/esr_headroom.md), that depth
    # at 0.80 (tools/local_features_probe.py, bench_results/local_features_probe.md). Ranking (top-k, pool, the
    # order returned) stays by D alone, which tells samples apart better (across AUROC 0.90 against 0.87). 5 mm
    # was the one scale tried in simulation (the probe above); it costs one hand SDF per chain and MH step
    # (~1.4 s for 20 chains of 2 x 25 steps on one core, against ~0.2 s without). OFF by default: with
    # `@esr_depth_scale_m=0.005+esr_delta=0.03` ESR-2 holds 45.4 % under strict on the unseen sets against 35.0 %
    # (bench_results/grasps_esr_depth24.md), but in the station 63 of 90 trials against 75 (two seeds,
    # bench_results/station_esr_depth_s{0,1}.md) and plans in 2.7 s instead of 0.4: what the hand-only trial gains,
    # the station's straight approach loses (README, Table IV).
    esr_depth_scale_m: float = 0.0
    # plan() draws pool x num_grasps samples and returns the num_grasps the evaluator scores best (before
    # -cr, which refines the best of those). 1: every sample is returned, as the paper's sampler benches do.
    # The station's selector ranks its candidates the same way; `bench grasps` with `METHOD@pool=5` measures
    # what that ranking buys on the grasps themselves.
    pool: int = 1
    # With a candidate filter (plan(candidate_filter=...); the station passes its table check, planning/
    # grasp_filter.PlaneFilter), plan() draws up to table_rounds batches of pool x num_grasps samples and
    # continues with the first pool x num_grasps the filter passes, then (if too few pass) the others, in the
    # order drawn. Why: the sampler's O frame is the camera's and its grasps ignore the table (their hand axes
    # average 0 along the table's normal on toy_plane), so the station's table filter dropped a median 110 of 200
    # candidates after ESR, ranking and CR had been spent on them (195-200 on a low, flat object). With 10,
    # two seeds of bench station (README, Table IV): dexs-bps-esr2-cr-ddpms 74 of 90 against 68, make run's
    # dexs-bps-esr2-ddpms 69 against 69, for about 0.3 s more planning. 1: one batch, the filter unused (the
    # paper's sampler). Without a filter (bench grasps, a bare plan()) it changes nothing.
    table_rounds: int = 10
    cr_top_k: int = 32  # -cr refines this many of the best-scored grasps (the rest follow them, unrefined)
    cr_completion: bool = True  # -cr also keeps the hand out of the ShapeCompleter's unseen surface, when loaded
    # -pg, physics guidance (planning/physics_guidance.py; beyond the paper): CR's energy steers the last
    # pg_t_max denoising steps by -pg_lambda * its gradient, clipped per grasp to pg_max_step (normalised
    # units); pg_lambda 0 is bit-identical to unguided. It uses the completer's surface as -cr does. Chosen on
    # 10 held-out train objects (tools/guidance_probe.py, bench_results/guidance_probe.md): 5 steps beat 20 at
    # a quarter of the cost, a 5x larger step clip hurt.
    pg_lambda: float = 1.0
    pg_t_max: int = 5
    pg_max_step: float = 0.02

    def __post_init__(self):
        if self.ddim_steps is not None and not 1 <= self.ddim_steps <= self.diffusion.num_train_timesteps:
            raise ValueError(f"{self.ddim_steps=} must be in [1, {self.diffusion.num_train_timesteps=}]")
        scale_ok = lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0  # noqa: E731
        if self.step_noise_scale is not None and not scale_ok(self.step_noise_scale):
            raise ValueError(f"step_noise_scale={self.step_noise_scale} must be finite and >= 0 (or None)")
        if not scale_ok(self.init_noise_scale):
            raise ValueError(f"init_noise_scale={self.init_noise_scale} must be finite and >= 0")
        if self.guidance_scale is not None and not scale_ok(self.guidance_scale):
            raise ValueError(f"guidance_scale={self.guidance_scale} must be finite and >= 0 (or None)")
        if not math.isfinite(self.egd_lambda) or self.egd_lambda < 0:
            raise ValueError(f"{self.egd_lambda=} must be finite and >= 0")
        if self.esr_top_k is not None and (isinstance(self.esr_top_k, bool) or self.esr_top_k < 1):
            raise ValueError(f"{self.esr_top_k=} must be None (all grasps) or >= 1")
        if self.esr_steps < 1:
            raise ValueError(f"{self.esr_steps=} must be >= 1")
        if not self.esr_delta > 0:
            raise ValueError(f"{self.esr_delta=} must be > 0")
        if not (math.isfinite(self.esr_depth_scale_m) and self.esr_depth_scale_m >= 0):
            raise ValueError(f"{self.esr_depth_scale_m=} must be finite and >= 0 (0: ESR's target is D alone)")
        if isinstance(self.pool, bool) or not isinstance(self.pool, int) or self.pool < 1:
            raise ValueError(f"{self.pool=} must be an integer >= 1")
        if isinstance(self.table_rounds, bool) or not isinstance(self.table_rounds, int) or self.table_rounds < 1:
            raise ValueError(f"{self.table_rounds=} must be an integer >= 1")
        if self.cr_top_k < 1:
            raise ValueError(f"{self.cr_top_k=} must be >= 1")
        if not math.isfinite(self.pg_lambda) or self.pg_lambda < 0:
            raise ValueError(f"{self.pg_lambda=} must be finite and >= 0")
        if self.pg_t_max < 0:
            raise ValueError(f"{self.pg_t_max=} must be >= 0")
        if not (math.isfinite(self.pg_max_step) and self.pg_max_step > 0):
            raise ValueError(f"{self.pg_max_step=} must be finite and > 0")


@dataclass(frozen=True)
class PlanResult:
    grasps_O: np.ndarray  # (B, 25) [p_OH metres | rot6d(R_OH) | q radians], sorted by score, best first
    scores: np.ndarray  # (B,) evaluator success probability, descending (unidexgrasp: its relative density)
    method: str
    seed: int
    timings_ms: dict[str, float]  # encode, sample, refine, evaluate, total (milliseconds)


class BrokenCheckpointWarning(UserWarning):
    """An optional checkpoint could not be loaded; only the methods that need it are unavailable."""


def _with_trained_schedule(config: PlannerConfig | None, trained: dict | None, where: Path) -> PlannerConfig:
    """The planner config with the noise schedule the sampler was trained under (its provenance's
    "diffusion"; older checkpoints lack it and keep the default). A config that asks for another
    schedule is an error: sampling under a schedule the model never saw gives wrong grasps."""
    config = config or PlannerConfig()
    if trained is None:
        return config
    try:
        schedule = config_from_dict(DiffusionConfig, trained)
    except (TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {where}: unreadable noise schedule in its provenance: {e}") from e
    keys = ("num_train_timesteps", "beta_start", "beta_end", "prediction", "sigma_data")
    asked, default, used = ({k: getattr(c, k) for k in keys} for c in (config.diffusion, DiffusionConfig(), schedule))
    if asked != default and asked != used:
        raise ValueError(f"checkpoint {where} was trained with the noise schedule {used}, the planner config "
                         f"asks for {asked}")
    return dataclasses.replace(config, diffusion=dataclasses.replace(config.diffusion, **used))


class GraspPlanner:
    """Plans grasps with collaborators passed in: any model may be None if no method needs it.

    Models are put in eval() mode here (dropout off, BatchNorm on running stats), which the
    published sampling assumes; bps and normalizer must be the ones the models were trained with.
    """

    def __init__(self, *, bps: BpsBasis, normalizer: GraspNormalizer, config: PlannerConfig | None = None,
                 **models):
        """``models``: by the planner's keys of models/registry.KINDS (sampler, pn2_sampler, evaluator, ffhnet,
        ffhnet_evaluator, unidexgrasp, completer); any may be None or left out."""
        if not isinstance(bps, BpsBasis):
            raise ValueError(f"bps must be a BpsBasis, got {type(bps).__name__}")
        if not isinstance(normalizer, GraspNormalizer):
            raise ValueError(f"normalizer must be a GraspNormalizer, got {type(normalizer).__name__}")
        unknown = sorted(set(models) - set(BY_PLANNER_ARG))
        if unknown:
            raise TypeError(f"GraspPlanner got unknown model(s) {unknown}; known: {', '.join(BY_PLANNER_ARG)}")
        self.models = {name: models.get(name) for name in BY_PLANNER_ARG}
        for name, m in self.models.items():
            if m is None:
                continue
            kind = BY_PLANNER_ARG[name]
            if not isinstance(m, kind.model_cls):
                raise ValueError(f"{name} must be a {kind.model_cls.__name__}, got {type(m).__name__}")
            kind.check_encoder(m.config, name)
            m.eval()
            k = getattr(m.config, "num_bps", None)
            if kind.condition == "bps" and k != bps.num_points:
                raise ValueError(f"{name} expects {k} BPS features but the basis has {bps.num_points} points")
        self.bps, self.normalizer = bps, normalizer
        self.config = config or PlannerConfig()
        self._cr = None  # the CR stage, built on first use (_cloud_refiner)
        self._warm: set[str] = set()  # the methods warm_up() has run
        self._tta = None  # UniDexGrasp's TTA, built on first use

    _shared: dict = {}  # shared(): {(folder, its checkpoint files' (name, size, mtime)): GraspPlanner}

    def with_config(self, **changes) -> GraspPlanner:
        """A planner on the same models (not copied) whose PlannerConfig has ``changes`` (a method name's "@"
        overrides, planning.methods.parse_method_variant); ``self`` when there are none."""
        if not changes:
            return self
        return GraspPlanner(bps=self.bps, normalizer=self.normalizer,
                            config=dataclasses.replace(self.config, **changes), **self.models)

    @classmethod
    def shared(cls, weights_dir=DEFAULT_WEIGHTS_DIR) -> GraspPlanner:
        """``from_pretrained(weights_dir)``, loaded once per process and kept warm for later trials (run_station,
        bench station batches, bench soak); loaded again when a checkpoint file in the folder changes.
        Callers share it: do not change its config."""
        folder = Path(weights_dir).resolve()
        files = tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in sorted(folder.glob("*"))
                      if f.suffix in (".json", ".safetensors")) if folder.is_dir() else ()
        key = (str(folder), files)
        if key not in cls._shared:
            cls._shared.clear()  # one warm planner at a time
            cls._shared[key] = cls.from_pretrained(folder)
        return cls._shared[key]

    @classmethod
    def from_pretrained(cls, weights_dir=DEFAULT_WEIGHTS_DIR, config: PlannerConfig | None = None,
                        map_location: str = "cpu") -> GraspPlanner:
        """Loads the checkpoints in CHECKPOINTS from weights_dir; the BPS basis and normaliser come
        from the BPS sampler's checkpoint. FileNotFoundError names missing required files."""
        from dexgrasp_system.models.checkpoint import load_checkpoint

        d = Path(weights_dir)
        missing = [f"{d / CHECKPOINTS[k]}.{ext}" for k in REQUIRED_CHECKPOINTS for ext in ("safetensors", "json")
                   if not (d / f"{CHECKPOINTS[k]}.{ext}").is_file()]
        if missing:
            optional = ", ".join(v for k, v in CHECKPOINTS.items() if k not in REQUIRED_CHECKPOINTS)
            raise FileNotFoundError(f"pretrained weights missing: {', '.join(missing)}. Run `make train` to "
                                    f"produce them (also loaded when present: {optional})")
        loaded = {}
        for k, name in CHECKPOINTS.items():
            if k in REQUIRED_CHECKPOINTS:
                loaded[k] = load_checkpoint(d / name, map_location=map_location)
            elif (d / f"{name}.safetensors").is_file() or (d / f"{name}.json").is_file():
                try:  # a broken optional checkpoint disables only the methods that need it
                    loaded[k] = load_checkpoint(d / name, map_location=map_location)
                except (FileNotFoundError, ValueError) as e:
                    warnings.warn(f"skipping the optional checkpoint {d / name}: {e}; the methods that need it "
                                  "are unavailable", BrokenCheckpointWarning, stacklevel=2)
        main = loaded["sampler"]
        if main.bps is None or main.normalizer is None:
            raise ValueError(f"checkpoint {d / CHECKPOINTS['sampler']} lacks its BPS basis or normaliser")
        for k, ck in loaded.items():
            if ck.bps is not None and not torch.equal(ck.bps.b_OB, main.bps.b_OB):
                raise ValueError(f"checkpoint {CHECKPOINTS[k]} was trained on another BPS basis than "
                                 f"{CHECKPOINTS['sampler']}: retrain with one basis")
        config = _with_trained_schedule(config, main.provenance.get("diffusion"), d / CHECKPOINTS["sampler"])
        return cls(**{k: ck.model for k, ck in loaded.items()}, bps=main.bps, normalizer=main.normalizer,
                   config=config)

    def available_methods(self) -> tuple[str, ...]:
        """The METHODS whose models are loaded."""
        ok = []
        for m in METHODS:
            try:
                self._check_models(parse_method(m))
                ok.append(m)
            except ValueError:
                pass
        return tuple(ok)

    def _check_models(self, spec: MethodSpec) -> None:
        fam = FAMILIES[spec.family]
        needs = [_key(fam.generator)]
        if fam.evaluator == "required" or spec.egd:
            needs.append("evaluator")
        elif fam.evaluator == "fallback" and self.models[_key(fam.own_evaluator)] is None:
            needs.append("evaluator")
        missing = [n for n in needs if self.models[n] is None]
        if missing:
            raise ValueError(f"method {spec.name!r} needs the {' and '.join(missing)} model(s), which this "
                             "planner was not given (load trained weights, e.g. GraspPlanner.from_pretrained)")

    def plan(self, p_OP, num_grasps: int = 200, method: str = DEFAULT_METHOD, seed: int = 0,
             support_plane_O=None, candidate_filter=None) -> PlanResult:
        """Cloud p_OP (N, 3), metres in O (segmented, centred at its centroid) -> num_grasps grasps.
        ``support_plane_O``: the table [a, b, c, d] in O (a x + b y + c z + d = 0, normal up), which the
        ``-cr`` methods keep the hand above; None: no table term. ``candidate_filter``: grasps_O (B, 25) ->
        keep (B,) bool, what PlannerConfig.table_rounds samples until it has enough of; None: unused."""
        t_start = time.perf_counter()
        spec = parse_method(method)
        self._check_models(spec)
        if isinstance(num_grasps, bool) or not isinstance(num_grasps, int | np.integer) or num_grasps < 1:
            raise ValueError(f"{num_grasps=} must be a positive integer")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= int(seed) < 2**63:
            raise ValueError(f"seed={seed!r} must be an integer in [0, 2**63)")
        if isinstance(p_OP, np.ndarray | torch.Tensor) and p_OP.ndim != 2:
            raise ValueError(f"cloud p_OP must have shape (N, 3) (one object), got {tuple(p_OP.shape)}")
        c = self.config
        fam = FAMILIES[spec.family]
        gen_model = self.models[_key(fam.generator)]
        device = next(gen_model.parameters()).device
        generator = torch.Generator(device=device).manual_seed(int(seed))
        if fam.sample is None:  # a pipeline of its own: UniDexGrasp on a complete cloud
            if c.pool != 1:
                raise ValueError(f"PlannerConfig.pool={c.pool} needs an evaluator to rank by; {spec.name} has none")
            return self._plan_unidexgrasp(p_OP, int(num_grasps), spec, int(seed), generator, t_start)
        evaluator = self.models["evaluator"]  # ESR and ranking; the family's own only as a fallback
        if evaluator is None and fam.own_evaluator is not None:
            evaluator = self.models[_key(fam.own_evaluator)]

        t0 = time.perf_counter()
        cloud = self.bps.check_cloud(p_OP)  # (1, N, 3); ValueError on NaN, too few points, extent, dtype
        bps = self.bps.encode(cloud).to(device)  # (1, K), once per cloud
        t1 = _now(device)

        physics = spec.physics  # -pg
        esr_depth = spec.refinement in ("esr1", "esr2") and c.esr_depth_scale_m > 0
        hidden = None  # the completer's prediction of the unseen surface, for -cr, physics guidance and ESR's depth
        if (spec.cloud_refine or physics or esr_depth) and self.models["completer"] is not None and c.cr_completion:
            with torch.no_grad():
                hidden = self.models["completer"](bps.float())[0].cpu()
        guides = []
        if spec.egd:
            guides.append(make_egd_guidance(self.models["evaluator"], bps, c.egd_lambda,
                                            c.diffusion.num_train_timesteps, c.egd_scale_by_variance,
                                            make_scheduler("ddpm", c.diffusion)))
        if physics:
            from dexgrasp_system.planning.physics_guidance import make_physics_guidance

            guides.append(make_physics_guidance(self._cloud_refiner(), self.normalizer, cloud[0].cpu(), hidden,
                                                support_plane_O, c.pg_lambda, c.pg_t_max, c.pg_max_step))
        guidance = guides[0] if len(guides) == 1 else None
        if len(guides) == 2:
            def guidance(x_t, t):
                return guides[0](x_t, t) + guides[1](x_t, t)
        n_draw = int(num_grasps) * c.pool
        x = fam.sample(gen_model, bps, cloud.to(device), n_draw, spec, generator, guidance, c)
        if candidate_filter is not None and c.table_rounds > 1:  # the extra rounds from a stream of their own,
            extra = torch.Generator(device=device).manual_seed(int(seed) ^ TABLE_ROUNDS_STREAM)  # so ESR's is the same
            x = self._filtered_draws(x, lambda: fam.sample(gen_model, bps, cloud.to(device), n_draw, spec,
                                                            extra, guidance, c), candidate_filter, c.table_rounds)
        t2 = _now(device)

        # DexEvaluator broadcasts one cloud row (its K-wide term is computed once per call); FFHNet's
        # evaluator wants a row per grasp.
        one_row = isinstance(evaluator, DexEvaluator)

        def score_fn(xx: torch.Tensor) -> torch.Tensor:
            return evaluator.predict_proba(xx, bps if one_row else bps.expand(xx.shape[0], -1))

        if spec.refinement in ("esr1", "esr2"):
            target = self._esr_target(score_fn, cloud[0].cpu(), hidden) if esr_depth else score_fn
            x = self._esr(esr1 if spec.refinement == "esr1" else esr2, score_fn, target, x, generator)
        t3 = _now(device)

        x = orthonormalize_rot6d(x)
        scores = score_fn(x)
        order = torch.argsort(scores, descending=True, stable=True)[:int(num_grasps)]  # the pool's best
        grasps_O = self.normalizer.denormalize(x[order].double())
        scores = scores[order]
        t4 = _now(device)
        if spec.cloud_refine:  # the best K, refined against the cloud (and table), re-scored, still first
            k = min(c.cr_top_k, len(grasps_O))
            refined = self._cloud_refiner().refine(grasps_O[:k].cpu(), cloud[0].cpu(), support_plane_O,
                                                   hidden).grasps_O
            x_top = self.normalizer.normalize(refined.to(device=device, dtype=x.dtype))
            s_top = score_fn(x_top)
            top = torch.argsort(s_top, descending=True, stable=True)
            grasps_O = torch.cat([refined.to(grasps_O)[top], grasps_O[k:]])
            scores = torch.cat([s_top[top], scores[k:]])
        t5 = _now(device)
        timings = {"encode": t1 - t0, "sample": t2 - t1, "refine": t3 - t2, "evaluate": t4 - t3,
                   "cloud_refine": t5 - t4, "total": t5 - t_start}
        return PlanResult(grasps_O.cpu().numpy(), scores.double().cpu().numpy(), spec.name, int(seed),
                          {k: 1000.0 * v for k, v in timings.items()})

    def _filtered_draws(self, x: torch.Tensor, draw, keep_fn, rounds: int) -> torch.Tensor:
        """PlannerConfig.table_rounds: from the first batch ``x`` (B, 25, normalised) and up to rounds - 1 more
        from ``draw()``, the first B that ``keep_fn`` passes, then the others, each in the order drawn."""
        n = len(x)
        kept, rest = [], []
        for r in range(rounds):
            batch = x if r == 0 else draw()
            grasps_O = self.normalizer.denormalize(orthonormalize_rot6d(batch).double()).cpu().numpy()
            keep = torch.as_tensor(np.asarray(keep_fn(grasps_O), dtype=bool), device=batch.device)
            if keep.shape != (len(batch),):
                raise ValueError(f"candidate_filter returned shape {tuple(keep.shape)}, expected ({len(batch)},)")
            kept.append(batch[keep])
            rest.append(batch[~keep])
            if sum(len(k) for k in kept) >= n:
                break
        return torch.cat(kept + rest)[:n]

    def warm_up(self, method: str, num_grasps: int = 2) -> float | None:
        """Pays a method's one-time costs now, not in its first real plan: the solver library's import and
        scheduler set-up, the CR stage's hand model, torch's first kernels (the first DPM-Solver++ plan in a
        fresh process measured 5.6 s of "sample", against about 0.1 s warm). One small plan of ``method`` on a
        5 cm sphere. Returns its milliseconds, or None when the method is already warm."""
        spec = parse_method(method)
        if spec.name in self._warm:
            return None
        d = np.random.default_rng(0).standard_normal((512, 3))
        t0 = time.perf_counter()
        self.plan(0.05 * d / np.linalg.norm(d, axis=1, keepdims=True), num_grasps, spec.name, seed=0,
                  support_plane_O=[0.0, 0.0, 1.0, 0.05] if spec.cloud_refine else None)
        self._warm.add(spec.name)
        return 1000.0 * (time.perf_counter() - t0)

    def _esr(self, run, score_fn, target, x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """ESR (``run``: esr1 or esr2) with the chains' ``target`` on the ``esr_top_k`` rows of x (B, G) that
        ``score_fn`` ranks best; the others unchanged."""
        c = self.config
        k = c.esr_top_k
        if k is None or k >= len(x):
            return run(target, x, c.esr_steps, c.esr_delta, generator).x_best
        top = torch.argsort(score_fn(x), descending=True, stable=True)[:k]
        out = x.clone()
        out[top] = run(target, x[top], c.esr_steps, c.esr_delta, generator).x_best
        return out

    def _esr_target(self, score_fn, cloud: torch.Tensor, hidden: torch.Tensor | None):
        """ESR's target with the depth term (PlannerConfig.esr_depth_scale_m): x (B, G) normalised -> (B,)."""
        cr = self._cloud_refiner()
        points, _, _ = cr.prepare(cloud.double().numpy(), None, None if hidden is None else hidden.double().numpy())
        scale = self.config.esr_depth_scale_m

        def target(xx: torch.Tensor) -> torch.Tensor:
            depth = cr.deepest(self.normalizer.denormalize(xx.detach().double().cpu()), points)
            return score_fn(xx) * torch.exp(-depth / scale).to(xx)
        return target

    def _plan_unidexgrasp(self, p_OP, num_grasps: int, spec: MethodSpec, seed: int, generator: torch.Generator,
                          t_start: float) -> PlanResult:
        """UniDexGrasp on a complete cloud in O: re-centred at its centroid (U), sampled, adapted (-tta),
        ranked by the model's log density, and moved back to O."""
        model = self.models[_key(FAMILIES[spec.family].generator)]
        device = next(model.parameters()).device
        cloud = torch.as_tensor(np.asarray(p_OP, dtype=np.float32) if not isinstance(p_OP, torch.Tensor) else p_OP)
        if cloud.ndim != 2 or cloud.shape[1] != 3 or not torch.is_floating_point(cloud):
            raise ValueError(f"cloud p_OP must be a float (N, 3) array, got {tuple(cloud.shape)} {cloud.dtype}")
        if not torch.isfinite(cloud).all():
            raise ValueError("cloud p_OP contains NaN or infinite points; drop invalid pixels first")
        p_OU = cloud.to(torch.float64).mean(dim=0)
        cloud_U = self.bps.check_cloud((cloud.to(torch.float64) - p_OU).to(torch.float32))[0]  # extent, degeneracy
        t0 = time.perf_counter()
        x, log_p = model.sample(cloud_U.to(device), num_grasps, generator)
        x = orthonormalize_rot6d(x)
        g_U = self.normalizer.denormalize(x.double()).cpu()
        lo, hi = (torch.as_tensor(v, dtype=torch.float64) for v in (self.normalizer.q_lower, self.normalizer.q_upper))
        g_U[:, 9:] = torch.minimum(torch.maximum(g_U[:, 9:], lo), hi)
        t1 = time.perf_counter()
        if spec.tta:
            if self._tta is None:
                from dexgrasp_system.planning.tta import TestTimeAdaptation

                self._tta = TestTimeAdaptation(model)
            g_U = self._tta.adapt(g_U, cloud_U.cpu()).grasps_U
        t2 = time.perf_counter()
        order = torch.argsort(log_p.cpu(), descending=True, stable=True)
        g_O = g_U[order].clone()
        g_O[:, :3] += p_OU
        log_p = log_p.cpu().double()[order]
        timings = {"encode": 0.0, "sample": t1 - t0, "refine": t2 - t1, "evaluate": 0.0, "cloud_refine": 0.0,
                   "total": t2 - t_start}
        return PlanResult(g_O.numpy(), torch.exp(log_p - log_p[0]).numpy(), spec.name, seed,
                          {k: 1000.0 * v for k, v in timings.items()})

    def _cloud_refiner(self):
        """The CR stage (planning/cloud_refine.py), built on first use and kept."""
        if self._cr is None:
            from dexgrasp_system.planning.cloud_refine import CloudRefiner

            self._cr = CloudRefiner()
        return self._cr


def orthonormalize_rot6d(x: torch.Tensor) -> torch.Tensor:
    """(B, G) grasps with rot6d replaced by its Gram-Schmidt rotation's first two columns."""
    R = rot6d_to_matrix(x[:, R_SLICE], check=False)
    out = x.clone()
    out[:, R_SLICE] = torch.cat([R[..., 0], R[..., 1]], dim=-1)
    return out


def _now(device: torch.device) -> float:
    """perf_counter after the device's queued work is done (so stage timings are real on GPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter()

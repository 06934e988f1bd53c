"""One place per planning method: the method families, the method-name grammar, and each family's sampling.

A method name is [family][-egd][-pg][-esr1 | -esr2 | -tta][-cr][a solver: -ddim | -ddimt | -dpm | -dpmk | -unipc
| -deis | -sde | -ddpms]:
- family: `ffhnet` (CVAE baseline), `dexs-pn2` (DexSampler on PointNet++), `dexs-bps` (DexSampler on BPS),
  `unidexgrasp` (UniDexGrasp's proposal, Table III's baseline: it wants a *complete* cloud);
- `-egd`: evaluator-guided diffusion; `-pg`: physics guidance, CR's energy guiding the last denoising steps
  (planning/physics_guidance.py; beyond the paper); `-esr1` / `-esr2`: evaluator-sampling refinement; `-tta`:
  UniDexGrasp's test-time adaptation;
- `-cr`: the top grasps refined against the observed cloud (planning/cloud_refine.py; beyond the paper);
- a few-step solver suffix: that solver with `PlannerConfig.ddim_steps` (default FEW_STEPS) steps instead of
  the T DDPM steps (diffusion families only).
Each `MethodFamily` says which of these compose with it, which model kind (models/registry.py) generates its
grasps, how it samples them, whether it wants the evaluator, and which of its methods the benches run by
default. METHODS is every name the grammar allows; `parse_method` is the only parser.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch

from dexgrasp_system.models.diffusion import FEW_STEP_SCHEDULERS, SchedulerKind, sample

Refinement = Literal["none", "esr1", "esr2"]
# Steps of the few-step solvers by default. Measured on the shipped x0-predicting sampler, side by side in
# one run (bench grasps, 8 test + 8 egad_like objects, 2 views x 20 grasps): 5 steps of DPM-Solver++ 2M
# give 17.7 % under strict and 98.8 % under dexdiffuser against DDPM-100's 18.8 % / 99.2 %, in 86 ms
# against 1036 ms per view; 10 steps were worse (10.3 % strict). README "Few steps".
FEW_STEPS = 5
SOLVER_SUFFIXES = tuple(f"-{k}" for k in FEW_STEP_SCHEDULERS)
# The planner's and the station's default: DexS-BPS-ESR-2 on 5 strided ancestral (DDPM) steps. Side by side
# with the paper's 100 steps (bench grasps, 24 test + 24 egad_like objects, 2 views x 20 grasps): 34.8 %
# under strict against 26.1 %, 99.5 % under dexdiffuser against 99.4 %, in 96 ms for 200 grasps against
# 1387 (with the steps' fresh noise; without it, STEP_NOISE below, 38.9 %). In the station (9 objects x 5 yaws
# x 2 seeds) it is level with DDPM-100 within the noise (68 against 66 of 90 trials on the code that made it the
# default). README "Planning time" and "bench station".
DEFAULT_METHOD = "dexs-bps-esr2-ddpms"
# The fresh noise of each ancestral step, scaled (PlannerConfig.step_noise_scale's default per scheduler; 1 where
# absent). DDPM-100 keeps the paper's 1. The 5 strided steps (-ddpms) take posterior means without fresh noise:
# chosen on 20 of the sampler's own validation objects (tools/guidance_probe.py --names sampler-held-out,
# bench_results/guidance_probe/heldout_temperature.md), where strict rose monotonically as the noise fell (1, 0.7,
# 0.5, 0: 46.5, 50.0, 51.6, 54.7 % on the 17 objects every scale ran) and the grasps' spread within a view stayed
# (15.7 cm / 125 deg against 15.6 / 125). README "Sampling temperature".
STEP_NOISE = {"ddpms": 0.0}
# Classifier-free guidance weight per scheduler (PlannerConfig.guidance_scale's default; 1 where absent), used only
# with a sampler that learned a null condition (train --cond-drop; the published sampler has none and is never
# guided). DDPM-100 keeps the paper's unguided sampler. The 5 strided steps: chosen for the shipped sampler (the
# FiLM sampler fine-tuned with condition dropout 0.15, which keeps its base's 50 validation objects out) on 20 of
# those (tools/guidance_probe.py --names sampler-held-out, bench_results/guidance_probe/heldout_cfg.md, the same
# fine-tune command run in an earlier session): strict 48.1 % unguided, 52.8 at w 1.25, 50.2 at 1.5, 41.6 at 2. A
# sampler trained with the null from the start chose 1.5 on its own validation objects (val_cfg_scratch.md).
# README "Classifier-free guidance".
GUIDANCE = {"ddpms": 1.25}


def guidance_scale(model, scheduler: str, config) -> float:
    """The classifier-free guidance weight a diffusion sampler plans with: PlannerConfig.guidance_scale when set,
    else GUIDANCE's for the scheduler if the model has a null condition, else 1 (unguided)."""
    if config.guidance_scale is not None:
        return config.guidance_scale
    return GUIDANCE.get(scheduler, 1.0) if getattr(model, "null_condition", None) is not None else 1.0


@dataclass(frozen=True)
class MethodSpec:
    name: str
    family: str
    egd: bool
    refinement: Refinement
    scheduler: SchedulerKind
    cloud_refine: bool = False  # -cr
    tta: bool = False  # -tta (unidexgrasp only)
    physics: bool = False  # -pg (diffusion families only)


# ------------------------------------------------------------------ how each family samples
# sample(model, bps (1, K), cloud (1, N, 3), num_grasps, spec, generator, guidance, config) -> (B, G)
# normalised grasps; config is the PlannerConfig, guidance EGD's hook or None.


def _sample_cvae(model, bps, cloud, num_grasps, spec, generator, guidance, config) -> torch.Tensor:
    return model.sample(bps, num_grasps, generator=generator)


def _diffusion_sampler(condition: Literal["bps", "cloud"]) -> Callable:
    def run(model, bps, cloud, num_grasps, spec, generator, guidance, config) -> torch.Tensor:
        T = config.diffusion.num_train_timesteps
        steps = (config.ddim_steps or min(FEW_STEPS, T)) if spec.scheduler in FEW_STEP_SCHEDULERS else T
        cond = bps if condition == "bps" else cloud
        step_noise = STEP_NOISE.get(spec.scheduler, 1.0) if config.step_noise_scale is None else config.step_noise_scale
        return sample(model, cond, num_grasps, spec.scheduler, steps, generator, guidance, config.diffusion,
                      step_noise_scale=step_noise, init_noise_scale=config.init_noise_scale,
                      guidance_scale=guidance_scale(model, spec.scheduler, config))
    return run


@dataclass(frozen=True)
class MethodFamily:
    name: str  # the method names' prefix
    generator: str  # the model kind (models/registry.KINDS) that generates its grasps
    variants: tuple[str, ...]  # the refinement suffixes that exist for it ("" for the plain family)
    sample: Callable | None  # how it samples (None: a pipeline of its own in GraspPlanner)
    cloud_refine: bool = True  # `-cr` composes with every variant
    solvers: bool = False  # the few-step solver suffixes compose (diffusion families)
    physics: bool = False  # `-pg` composes with every variant (diffusion families)
    complete_cloud: bool = False  # plans on a complete object cloud, not the partial view (simulation only)
    # "required": ESR, EGD and ranking use the DexEvaluator; "fallback": the DexEvaluator when loaded, else the
    # family's own evaluator model kind; "none": ranks by its own density.
    evaluator: Literal["required", "fallback", "none"] = "required"
    own_evaluator: str | None = None  # the fallback's model kind
    bench_grasps: tuple[str, ...] = ()  # its variants in `bench grasps`' default rows (Tables II/III)
    bench_station: tuple[str, ...] = ()  # ... and in `bench station`'s (Table IV)

    def methods(self) -> tuple[str, ...]:
        plain = tuple(f"{self.name}{v}" for v in self.variants)
        return plain + (tuple(f"{self.name}{_with_pg(v)}" for v in self.variants) if self.physics else ())


def _with_pg(variant: str) -> str:
    """A variant with `-pg` in its place in the grammar: after `-egd`, before the rest."""
    return "-egd-pg" + variant.removeprefix("-egd") if variant.startswith("-egd") else "-pg" + variant


FAMILIES: dict[str, MethodFamily] = {f.name: f for f in (
    MethodFamily("ffhnet", "ffhnet", ("", "-esr1", "-esr2"), _sample_cvae, evaluator="fallback",
                 own_evaluator="ffhnet-evaluator", bench_grasps=("", "-esr1", "-esr2"), bench_station=("", "-esr2")),
    MethodFamily("dexs-pn2", "sampler-pn2", ("",), _diffusion_sampler("cloud"), solvers=True, physics=True,
                 bench_grasps=("",)),
    MethodFamily("dexs-bps", "sampler", ("", "-esr1", "-esr2", "-egd", "-egd-esr1", "-egd-esr2"),
                 _diffusion_sampler("bps"), solvers=True, physics=True,
                 bench_grasps=("", "-esr1", "-esr2", "-egd", "-egd-esr1", "-egd-esr2", "-ddim", "-esr2-ddim"),
                 bench_station=("", "-esr2", "-egd", "-egd-esr2")),
    MethodFamily("unidexgrasp", "unidexgrasp", ("", "-tta"), None, cloud_refine=False, complete_cloud=True,
                 evaluator="none"),
)}


def _all_methods() -> tuple[str, ...]:
    partial = [f for f in FAMILIES.values() if not f.complete_cloud]
    base = [m for f in partial for m in f.methods()]
    base += [f"{m}-cr" for f in partial if f.cloud_refine for m in f.methods()]
    base += [m for f in FAMILIES.values() if f.complete_cloud for m in f.methods()]
    family_of = {m: f for f in FAMILIES.values() for m in f.methods()}
    solved = [f"{m}{sfx}" for sfx in SOLVER_SUFFIXES for m in base if family_of[m.removesuffix("-cr")].solvers]
    return tuple(base + solved)


METHODS: tuple[str, ...] = _all_methods()
# The methods that plan on complete clouds (perception/complete.py; simulation only).
COMPLETE_CLOUD_METHODS = tuple(m for f in FAMILIES.values() if f.complete_cloud for m in f.methods())


_SUFFIX_ORDER = ("egd", "pg", "esr1", "esr2", "tta", "cr", *FEW_STEP_SCHEDULERS)


def suggest_method(name: str) -> str | None:
    """The known method with ``name``'s suffixes in the grammar's order (e.g. dexs-bps-esr2-pg ->
    dexs-bps-pg-esr2), if that differs from ``name`` and exists; else None."""
    family = next((f for f in sorted(FAMILIES, key=len, reverse=True) if name.startswith(f"{f}-")), None)
    if family is None:
        return None
    parts = name.removeprefix(family).strip("-").split("-")
    if len(set(parts)) != len(parts) or not set(parts) <= set(_SUFFIX_ORDER):
        return None
    fixed = "-".join([family, *sorted(parts, key=_SUFFIX_ORDER.index)])
    return fixed if fixed != name and fixed in METHODS else None


def unknown_method_hint(name: str) -> str:
    """' (did you mean X? ...)' for a name whose suffixes are only out of order, else ''."""
    fixed = suggest_method(name)
    return f" (did you mean {fixed!r}? suffixes go in the order -egd -pg -esr -cr -solver)" if fixed else ""


def parse_method(name: str) -> MethodSpec:
    """A DESIGN method name -> its parts; ValueError listing the known names otherwise."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}{unknown_method_hint(name)}; known methods: {', '.join(METHODS)}")
    scheduler = next((sfx[1:] for sfx in SOLVER_SUFFIXES if name.endswith(sfx)), "ddpm")
    base = name.removesuffix(f"-{scheduler}")
    cloud_refine = base.endswith("-cr")
    base = base.removesuffix("-cr")
    family = next(f for f in sorted(FAMILIES, key=len, reverse=True) if base == f or base.startswith(f"{f}-"))
    rest = base.removeprefix(family)
    refinement: Refinement = "esr2" if rest.endswith("-esr2") else ("esr1" if rest.endswith("-esr1") else "none")
    return MethodSpec(name, family, "-egd" in rest, refinement, scheduler, cloud_refine, rest.endswith("-tta"),
                      "-pg" in rest)


# The PlannerConfig numbers a method name may override after "@" (bench grasps, bench station, run_station), and
# how each is read.
PLANNER_OVERRIDES = {"egd_lambda": float, "esr_steps": int, "esr_delta": float, "esr_top_k": int,
                     "esr_depth_scale_m": float, "ddim_steps": int, "cr_top_k": int, "pg_lambda": float,
                     "pg_t_max": int, "pg_max_step": float, "pool": int, "step_noise_scale": float,
                     "init_noise_scale": float, "guidance_scale": float, "table_rounds": int}


def variant_base(name: str) -> str:
    """The method a 'METHOD@KEY=VALUE+...' name plans with (the name itself when it has no overrides); unchecked."""
    return name.partition("@")[0]


def parse_method_variant(name: str) -> tuple[str, dict]:
    """'dexs-bps-egd@egd_lambda=10+esr_steps=25' -> ('dexs-bps-egd', {'egd_lambda': 10.0, 'esr_steps': 25})."""
    base, opts = variant_base(name), name.partition("@")[2]
    parse_method(base)  # ValueError naming the known methods
    overrides = {}
    for item in filter(None, opts.split("+")):
        key, eq, value = item.partition("=")
        if not eq or key not in PLANNER_OVERRIDES:
            raise ValueError(f"bad planner override {item!r} in {name!r}; use KEY=VALUE with KEY one of "
                             f"{', '.join(PLANNER_OVERRIDES)}")
        try:
            overrides[key] = PLANNER_OVERRIDES[key](value)
        except ValueError as e:
            raise ValueError(f"bad planner override {item!r} in {name!r}: {e}") from e
    return base, overrides


def method_family(name: str) -> MethodFamily:
    """The family of a method name (ValueError for an unknown name)."""
    return FAMILIES[parse_method(name).family]


def bench_methods(bench: Literal["grasps", "station"]) -> tuple[str, ...]:
    """The methods a bench runs by default, family by family, from each family's registration."""
    return tuple(f"{f.name}{v}" for f in FAMILIES.values() for v in (f.bench_grasps if bench == "grasps"
                                                                      else f.bench_station))

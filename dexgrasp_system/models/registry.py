"""One place per model kind: what `make train` trains and `GraspPlanner.from_pretrained` loads.

A model kind (the `train --model` value) owns its model and config classes, the default config of a run,
its checkpoint file stem, its role (a diffusion sampler, another generator, a success classifier or the
shape completer), what it is conditioned on, its training defaults and its training loss. Adding a kind
is one `ModelKind` in KINDS (and its steps in train/recipe.yaml); the trainer, the checkpoint loader and
the planner read everything else from here. The planner's *method families* (which generator a method
samples from, and how) are registered next door, in planning/methods.py.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import torch
from torch import nn

from dexgrasp_system.models.completion import ShapeCompleter, ShapeCompleterConfig
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.models.diffusion import training_loss
from dexgrasp_system.models.ffhnet import FFHNet, FFHNetConfig, FFHNetEvaluator, FFHNetEvaluatorConfig
from dexgrasp_system.models.unidexgrasp import UniDexGrasp, UniDexGraspConfig

Role = Literal["diffusion", "generator", "classifier", "completion"]
# What a kind's model reads of a view: its BPS encoding, its partial cloud, or the complete cloud (frame U).
Condition = Literal["bps", "cloud", "complete_cloud"]


@dataclass(frozen=True)
class RunSize:
    """What of a training run sizes its model: the BPS basis and, for the samplers, the denoiser."""

    num_bps: int = 4096
    paper_size: bool = False
    width: int | None = None
    num_blocks: int | None = None
    film: bool = False  # the samplers: the condition also as FiLM in every residual block


def _sampler_config(encoder: str) -> Callable[[RunSize], DexSamplerConfig]:
    def make(run: RunSize) -> DexSamplerConfig:
        base = DexSamplerConfig.paper() if run.paper_size else DexSamplerConfig()
        size = {k: v for k, v in (("width", run.width), ("num_blocks", run.num_blocks)) if v is not None}
        base = replace(base, **size, encoder=encoder, film=run.film)
        return replace(base, num_bps=run.num_bps) if encoder == "bps" else base
    return make


# ------------------------------------------------------------------ losses
# loss(ctx, x (B, G), view_row (B,), label (B,)) -> (loss, {term: value}); ctx (train/loops.LossModule) holds
# the model, the table's per-view bps (V, K) and clouds (V, N, 3), the noise generator, the diffusion
# config, the classifiers' positive weight and the normaliser.


def _per_view(view_row: torch.Tensor):
    return torch.unique(view_row, return_inverse=True)  # (distinct rows, each grasp's index among them)


def _diffusion_loss(ctx, x, view_row, label):
    rows, cloud_index = _per_view(view_row)  # each distinct view encoded once per batch, as when planning
    cond = ctx.bps[rows] if ctx.spec.condition == "bps" else ctx.clouds[rows]
    p_drop = getattr(ctx.model.config, "cond_drop", 0.0)
    if p_drop and ctx.model.training:  # classifier-free guidance: some views learn the null condition instead
        drop = torch.rand(len(rows), generator=ctx.generator, device=cond.device) < p_drop
        cond = torch.where(drop[:, None], ctx.model.null_conditions(len(rows)), cond)
    return training_loss(ctx.model, x, cond, ctx.generator, cloud_index, ctx.diffusion), {}


def _unidexgrasp_loss(ctx, x, view_row, label):
    rows, cloud_index = _per_view(view_row)
    return ctx.model.loss(x, ctx.clouds[rows], cloud_index, ctx.normalizer, ctx.generator)


def _cvae_loss(ctx, x, view_row, label):
    return ctx.model.loss(x, ctx.bps[view_row], ctx.generator)


def _bce_loss(ctx, x, view_row, label):
    logits = ctx.model(x, ctx.bps[view_row])
    pw = None if ctx.pos_weight is None else ctx.pos_weight.to(logits.device)
    return nn.functional.binary_cross_entropy_with_logits(logits, label, pos_weight=pw), {"logits": logits}


@dataclass(frozen=True)
class ModelKind:
    name: str  # the `train --model` value
    checkpoint: str  # file stem in a weights folder: STEM.safetensors + STEM.json
    model_cls: type[nn.Module]
    config_cls: type
    default_config: Callable[[RunSize], object]
    planner_arg: str  # GraspPlanner's keyword (and its `models` key) for this kind
    role: Role
    condition: Condition = "bps"
    required: bool = False  # GraspPlanner.from_pretrained fails without it
    # Training loss; None: the kind has a loop of its own (items that are not grasps; train/loops.train).
    loss: Callable | None = None
    views_per_batch: int | None = None  # batches drawn from this many views ("auto"); None: uniform grasps
    lr_schedule: str = "constant"  # default schedule (FACTS 4-5: plateau for the evaluators and FFHNet)
    weight_decay: float = 0.0  # default Adam weight decay (FACTS 5: 5e-4 for FFHNet's two networks)
    batchnorm: bool = False  # needs batches of >= 2

    @property
    def family(self) -> str:
        """The checkpoint sidecar's "family" (models/checkpoint.py): the model class's own name."""
        return self.model_cls.family

    @property
    def is_classifier(self) -> bool:
        return self.role == "classifier"

    @property
    def encoder(self) -> str | None:
        """The condition encoder the kind's config must name (the samplers' "bps" / "pn2"), or None."""
        return getattr(self.default_config(RunSize()), "encoder", None)

    def check_encoder(self, config, label: str) -> None:
        """ValueError, naming ``label``, when ``config`` names another encoder than the kind's."""
        if self.encoder is not None and config.encoder != self.encoder:
            raise ValueError(f"{label} needs a {self.config_cls.__name__} with encoder='{self.encoder}', "
                             f"got {config.encoder!r}")

    def build(self, run: RunSize | None = None, config=None) -> nn.Module:
        """The kind's model from ``config`` (default: the run's default config), checked against the kind."""
        mc = config if config is not None else self.default_config(run or RunSize())
        if not isinstance(mc, self.config_cls):
            raise ValueError(f"--model {self.name} needs a {self.config_cls.__name__}, got {type(mc).__name__}")
        self.check_encoder(mc, f"--model {self.name}")
        if run is not None and getattr(mc, "encoder", "bps") == "bps" and hasattr(mc, "num_bps") \
                and mc.num_bps != run.num_bps:
            mc = replace(mc, num_bps=run.num_bps)
        return self.model_cls(mc)


KINDS: dict[str, ModelKind] = {k.name: k for k in (
    ModelKind("sampler", "dexs_bps", DexSampler, DexSamplerConfig, _sampler_config("bps"), "sampler",
              "diffusion", required=True, loss=_diffusion_loss),
    ModelKind("sampler-pn2", "dexs_pn2", DexSampler, DexSamplerConfig, _sampler_config("pn2"), "pn2_sampler",
              "diffusion", condition="cloud", loss=_diffusion_loss, views_per_batch=4),
    ModelKind("evaluator", "dexevaluator", DexEvaluator, DexEvaluatorConfig,
              lambda run: DexEvaluatorConfig(num_bps=run.num_bps), "evaluator", "classifier", required=True,
              loss=_bce_loss, lr_schedule="plateau", batchnorm=True),
    ModelKind("ffhnet", "ffhnet", FFHNet, FFHNetConfig, lambda run: FFHNetConfig(num_bps=run.num_bps), "ffhnet",
              "generator", loss=_cvae_loss, lr_schedule="plateau", weight_decay=5e-4, batchnorm=True),
    ModelKind("ffhnet-evaluator", "ffhnet_evaluator", FFHNetEvaluator, FFHNetEvaluatorConfig,
              lambda run: FFHNetEvaluatorConfig(num_bps=run.num_bps), "ffhnet_evaluator", "classifier",
              loss=_bce_loss, lr_schedule="plateau", weight_decay=5e-4, batchnorm=True),
    ModelKind("unidexgrasp", "unidexgrasp", UniDexGrasp, UniDexGraspConfig, lambda run: UniDexGraspConfig(),
              "unidexgrasp", "generator", condition="complete_cloud", loss=_unidexgrasp_loss, views_per_batch=8),
    ModelKind("completion", "shape_completer", ShapeCompleter, ShapeCompleterConfig,
              lambda run: ShapeCompleterConfig(num_bps=run.num_bps), "completer", "completion"),
)}
MODEL_KINDS: tuple[str, ...] = tuple(KINDS)
CLASSIFIER_KINDS: tuple[str, ...] = tuple(k for k, v in KINDS.items() if v.role == "classifier")
SAMPLER_KINDS: tuple[str, ...] = tuple(k for k, v in KINDS.items() if v.role == "diffusion")
# family -> (model class, config class): every model that can be saved.
MODEL_FAMILIES = {v.family: (v.model_cls, v.config_cls) for v in KINDS.values()}
# File stems of the checkpoints in a weights folder, by kind: `make train` writes them, the planner reads them.
CHECKPOINT_NAMES = {k: v.checkpoint for k, v in KINDS.items()}
BY_PLANNER_ARG = {v.planner_arg: v for v in KINDS.values()}


def model_kind(name: str) -> ModelKind:
    """The registered kind ``name``; ValueError listing the known kinds otherwise."""
    if name not in KINDS:
        raise ValueError(f"unknown model kind {name!r}; known kinds: {', '.join(KINDS)}")
    return KINDS[name]

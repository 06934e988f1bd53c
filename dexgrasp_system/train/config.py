"""The schema of one training run, and the model families it can train.

Model kinds (CLI `--model`): `sampler` (DexS-BPS, the compact DexSamplerConfig), `sampler-pn2`
(DexS-PN2), `evaluator` (DexEvaluator), `ffhnet` (the FFHNet CVAE generator), `ffhnet-evaluator`
(FFHNet's own evaluator, used by ffhnet-esr2) and `unidexgrasp` (UniDexGrasp's IPDF, flow and ContactNet,
on complete clouds). Generators train on positive grasps only, evaluators on all grasps with BCE.
Hyperparameters follow FACTS sections 4-5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from dexgrasp_system import paths
from dexgrasp_system.data.shards import LABEL_PROTOCOLS
from dexgrasp_system.models.checkpoint import CHECKPOINT_NAMES  # noqa: F401 (kind -> file stem)
from dexgrasp_system.models.completion import ShapeCompleterConfig
from dexgrasp_system.models.dexevaluator import DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSamplerConfig
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.models.ffhnet import FFHNetConfig, FFHNetEvaluatorConfig
from dexgrasp_system.models.unidexgrasp import UniDexGraspConfig

LR_SCHEDULES = ("constant", "cosine", "plateau")
ModelKind = Literal["sampler", "sampler-pn2", "evaluator", "ffhnet", "ffhnet-evaluator", "unidexgrasp", "completion"]
MODEL_KINDS: tuple[str, ...] = ("sampler", "sampler-pn2", "evaluator", "ffhnet", "ffhnet-evaluator", "unidexgrasp",
                                "completion")
# Kinds whose model is a success classifier (trained on all grasps with BCE).
CLASSIFIER_KINDS = ("evaluator", "ffhnet-evaluator")
SAMPLER_KINDS = ("sampler", "sampler-pn2")  # the diffusion samplers (a width, blocks and a noise schedule)
DEFAULT_OUT = paths.PACKAGE_DIR / "weights"
DEFAULT_RUNS = paths.REPO_DIR / "runs"  # TensorBoard logs and resume state (gitignored)


@dataclass(frozen=True)
class TrainConfig:
    model: ModelKind = "sampler"
    data: Path | None = None  # dataset root; None: the committed data/grasps
    sets: tuple[str, ...] = ("train",)  # object sets to train on
    protocol: str = "strict"  # which label protocol defines a positive grasp (the generators learn clean ones)
    generator_sources: tuple[str, ...] = ("synthesised", "jittered")  # grasp sources generators learn from
    # ... and the classifiers: every shard source, plus the planner's own labelled grasps (data.sampled, where
    # its files exist; `strict` labels only, so under another --evaluator-protocol it is left out)
    classifier_sources: tuple[str, ...] = ("synthesised", "jittered", "random", "sampled")
    out: Path = DEFAULT_OUT  # checkpoints (safetensors + JSON) go here
    runs: Path = DEFAULT_RUNS  # TensorBoard logs and resume state (torch.save) go under runs/<name>/
    steps: int = 10000  # total optimiser steps (a resumed run continues up to this count)
    batch_size: int = 256  # grasps per step per process
    lr: float = 1e-4  # Adam learning rate (FACTS 4-5)
    # "constant", "cosine" (decay to 0 at `steps`, a function of the step, so resumes are exact) or
    # "plateau" (halve on a validation plateau); None: plateau for the evaluators and FFHNet, else constant
    lr_schedule: str | None = None
    dropout: float | None = None  # overrides the model config's dropout (None: the family's default)
    prediction: str = "epsilon"  # samplers: what the denoiser predicts, "epsilon" (published) or "sample" (x0)
    weight_decay: float | None = None  # None: 5e-4 for FFHNet kinds (FACTS 5), 0 otherwise
    # Classifiers: weigh the positives' BCE by (negatives / positives) of the training table, so that a
    # model that always says "fails" no longer scores well (the dataset is about 3 negatives to 1).
    class_balance: bool = False
    seed: int = 0  # model init, object split, batch order, diffusion noise
    val_fraction: float = 0.1  # fraction of OBJECTS held out for validation
    val_every: int = 500  # steps between validations (plateau scheduler steps on val loss)
    save_every: int = 1000  # steps between checkpoints (and one at the end)
    plateau_patience: int = 5  # validations without improvement before the LR is halved
    resume: bool = False  # continue from the checkpoint in `out` and the state under `runs`
    device: Literal["cpu", "cuda"] = "cpu"
    bps_points: int = 4096  # K (DESIGN "Learning"): basis points in a 0.2 m ball from seed 0
    bps_radius: float = 0.2  # metres
    bps_seed: int = 0
    paper_size: bool = False  # sampler kinds: DexSamplerConfig.paper() instead of the compact default
    # Sampler kinds: the denoiser's width D and block count (None: the size's own, compact or paper).
    width: int | None = None
    num_blocks: int | None = None
    # Batches drawn from this many views (train/loops.ViewGroupedStream); None: grasps drawn uniformly.
    # "auto" picks 4 for the PN2 sampler and 8 for UniDexGrasp (their cloud encoders' and IPDF's costs grow
    # with the distinct clouds in a batch).
    views_per_batch: int | None | Literal["auto"] = "auto"
    save_dtype: str = "float16"  # checkpoint storage of the weights (half the size; resume casts back to float32)
    progress: bool = True  # tqdm bars (rank 0 only)
    tensorboard: bool = True  # TensorBoard scalars under runs/<name>/ (rank 0 only)

    def __post_init__(self):
        if self.model not in MODEL_KINDS:
            raise ValueError(f"{self.model=} must be one of {MODEL_KINDS}")
        if self.views_per_batch == "auto":
            auto = {"sampler-pn2": 4, "unidexgrasp": 8}.get(self.model)
            object.__setattr__(self, "views_per_batch", auto)
        if self.views_per_batch is not None and not 1 <= self.views_per_batch <= self.batch_size:
            raise ValueError(f"{self.views_per_batch=} must be in [1, batch_size={self.batch_size}] or None")
        from dexgrasp_system.data.loader import LOADER_SOURCES

        unknown = sorted(set(self.classifier_sources) - set(LOADER_SOURCES))
        if unknown or not self.classifier_sources:
            raise ValueError(f"classifier_sources={self.classifier_sources}: unknown {unknown}; pick from "
                             f"{list(LOADER_SOURCES)}")
        if self.protocol not in LABEL_PROTOCOLS:
            raise ValueError(f"{self.protocol=} must be one of {list(LABEL_PROTOCOLS)}")
        for name in ("steps", "batch_size", "val_every", "save_every", "bps_points", "plateau_patience"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        for name in ("width", "num_blocks"):
            if getattr(self, name) is not None:
                if self.model not in SAMPLER_KINDS:
                    raise ValueError(f"{name}={getattr(self, name)}: only the samplers take a width or block count")
                if not getattr(self, name) > 0:
                    raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if self.model in CLASSIFIER_KINDS or self.model == "ffhnet":
            if self.batch_size < 2:
                raise ValueError(f"{self.batch_size=} must be >= 2: {self.model} uses BatchNorm")
        if not self.lr > 0:
            raise ValueError(f"{self.lr=} must be > 0")
        if self.lr_schedule not in (None, *LR_SCHEDULES):
            raise ValueError(f"{self.lr_schedule=} must be one of {LR_SCHEDULES} or None")
        _ = self.diffusion  # DiffusionConfig checks the prediction target
        if self.dropout is not None and not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"{self.dropout=} must be in [0, 1)")
        if self.weight_decay is not None and self.weight_decay < 0:
            raise ValueError(f"{self.weight_decay=} must be >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"{self.val_fraction=} must be in [0, 1)")
        if not self.bps_radius > 0:
            raise ValueError(f"{self.bps_radius=} must be > 0 (metres)")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"{self.device=} must be 'cpu' or 'cuda'")

    @property
    def name(self) -> str:
        return CHECKPOINT_NAMES[self.model]

    @property
    def is_classifier(self) -> bool:
        return self.model in CLASSIFIER_KINDS

    @property
    def effective_weight_decay(self) -> float:
        if self.weight_decay is not None:
            return self.weight_decay
        return 5e-4 if self.model.startswith("ffhnet") else 0.0

    @property
    def diffusion(self) -> DiffusionConfig:
        """The samplers' noise schedule and target (recorded in the checkpoint's provenance)."""
        return DiffusionConfig(prediction=self.prediction)

    @property
    def effective_lr_schedule(self) -> str:
        """FACTS 4-5: the evaluators and FFHNet use a plateau scheduler; the sampler a constant LR by default."""
        if self.lr_schedule is not None:
            return self.lr_schedule
        return "plateau" if self.model in ("evaluator", "ffhnet", "ffhnet-evaluator") else "constant"

    @property
    def uses_plateau(self) -> bool:
        return self.effective_lr_schedule == "plateau"

    def lr_at(self, step: int) -> float:
        """The learning rate for optimiser step `step` (0-based) under a step-function schedule."""
        if self.effective_lr_schedule == "cosine":
            return self.lr * 0.5 * (1.0 + math.cos(math.pi * min(step, self.steps) / self.steps))
        return self.lr


def default_model_config(config: TrainConfig):
    """The model config for a run: the families' defaults, sized to the run's BPS basis, with the run's
    dropout if it gives one."""
    mc = _family_config(config)
    if config.dropout is not None:
        if not hasattr(mc, "dropout"):
            raise ValueError(f"--dropout: {type(mc).__name__} has no dropout")
        mc = replace(mc, dropout=config.dropout)
    return mc


def _family_config(config: TrainConfig):
    K = config.bps_points
    if config.model in SAMPLER_KINDS:
        base = DexSamplerConfig.paper() if config.paper_size else DexSamplerConfig()
        size = {k: v for k, v in (("width", config.width), ("num_blocks", config.num_blocks)) if v is not None}
        base = replace(base, **size)
        if config.model == "sampler-pn2":
            return replace(base, encoder="pn2")
        return replace(base, num_bps=K)
    if config.model == "evaluator":
        return DexEvaluatorConfig(num_bps=K)
    if config.model == "ffhnet":
        return FFHNetConfig(num_bps=K)
    if config.model == "unidexgrasp":
        return UniDexGraspConfig()
    if config.model == "completion":
        return ShapeCompleterConfig(num_bps=K)
    return FFHNetEvaluatorConfig(num_bps=K)

"""The schema of one training run.

Model kinds (CLI `--model`) are registered in models/registry.py: `sampler` (DexS-BPS, the compact
DexSamplerConfig), `sampler-pn2` (DexS-PN2), `evaluator` (DexEvaluator), `ffhnet` (the FFHNet CVAE
generator), `ffhnet-evaluator` (FFHNet's own evaluator, used by ffhnet-esr2), `unidexgrasp` (UniDexGrasp's
IPDF, flow and ContactNet, on complete clouds) and `completion` (the ShapeCompleter). Generators train on
positive grasps only, evaluators on all grasps with BCE. Hyperparameters follow FACTS sections 4-5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from dexgrasp_system import paths
from dexgrasp_system.data.shards import LABEL_PROTOCOLS
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.models.registry import (  # noqa: F401 (re-exported for the CLI)
    CLASSIFIER_KINDS,
    MODEL_KINDS,
    SAMPLER_KINDS,
    ModelKind,
    RunSize,
    model_kind,
)

LR_SCHEDULES = ("constant", "cosine", "plateau")
DEFAULT_OUT = paths.PACKAGE_DIR / "weights"
DEFAULT_RUNS = paths.REPO_DIR / "runs"  # TensorBoard logs and resume state (gitignored)


@dataclass(frozen=True)
class TrainConfig:
    model: str = "sampler"  # a kind of models/registry.KINDS
    data: Path | None = None  # dataset root; None: the committed data/grasps
    sets: tuple[str, ...] = ("train",)  # object sets to train on
    protocol: str = "strict"  # which label protocol defines a positive grasp (the generators learn clean ones)
    generator_sources: tuple[str, ...] = ("synthesised", "jittered")  # grasp sources generators learn from
    # ... and the classifiers: every shard source, plus the planner's own labelled grasps (data.sampled, where
    # its files exist; `strict` labels only, so under another --evaluator-protocol it is left out)
    classifier_sources: tuple[str, ...] = ("synthesised", "jittered", "random", "sampled")
    # Generators: learn only the positives whose hand clears a table at the object's base, as the station's
    # table filter checks it (data/table_clear.py).
    table_clear: bool = False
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
    # Classifiers: each grasp of the source 'sampled' (the planner's own, labelled) is listed this many times in
    # the training table (validation lists each once): the grasps ESR and EGD must rank are then a larger share
    # of every batch. 1: as often as any other grasp.
    sampled_repeat: int = 1
    seed: int = 0  # model init, object split, batch order, diffusion noise
    val_fraction: float = 0.1  # fraction of OBJECTS held out for validation
    val_every: int = 500  # steps between validations (plateau scheduler steps on val loss)
    save_every: int = 1000  # steps between checkpoints (and one at the end)
    plateau_patience: int = 5  # validations without improvement before the LR is halved
    resume: bool = False  # continue from the checkpoint in `out` and the state under `runs`
    # Start from this checkpoint's weights (its architecture, normaliser and BPS basis) at step 0 with a fresh
    # optimiser: a fine-tune, e.g. one turn of the data flywheel. None: fresh weights.
    init_from: Path | None = None
    device: Literal["cpu", "cuda"] = "cpu"
    bps_points: int = 4096  # K (DESIGN "Learning"): basis points in a 0.2 m ball from seed 0
    bps_radius: float = 0.2  # metres
    bps_seed: int = 0
    paper_size: bool = False  # sampler kinds: DexSamplerConfig.paper() instead of the compact default
    # Sampler kinds: the denoiser's width D and block count (None: the size's own, compact or paper).
    width: int | None = None
    num_blocks: int | None = None
    # sampler kinds (BPS): the probability that a view's condition is the learned null in training, for classifier-free
    # guidance (DexSamplerConfig.cond_drop); None: the model's own (0). With init_from, the fine-tune gains a null.
    cond_drop: float | None = None
    film: bool = False  # sampler kinds: the condition also as FiLM in every residual block (DexSamplerConfig.film)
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
            object.__setattr__(self, "views_per_batch", self.kind.views_per_batch)
        if self.views_per_batch is not None and not 1 <= self.views_per_batch <= self.batch_size:
            raise ValueError(f"{self.views_per_batch=} must be in [1, batch_size={self.batch_size}] or None")
        from dexgrasp_system.data.loader import LOADER_SOURCES

        for name in ("classifier_sources", "generator_sources"):
            given = getattr(self, name)
            unknown = sorted(set(given) - set(LOADER_SOURCES))
            if unknown or not given:
                raise ValueError(f"{name}={given}: unknown {unknown}; pick from {list(LOADER_SOURCES)}")
        if "random" in self.generator_sources:
            raise ValueError("generator_sources: the generators never learn the 'random' baseline poses (two in "
                             "three pass the lenient protocol, so they would learn random grasps)")
        if self.init_from is not None:
            if self.resume:
                raise ValueError("init_from and resume exclude each other: --resume continues the run in --out")
            if self.paper_size or self.width is not None or self.num_blocks is not None or self.film:
                raise ValueError("init_from takes the architecture of its checkpoint; drop --paper-size, --width, "
                                 "--blocks and --film")
        if self.table_clear and self.is_classifier:
            raise ValueError(f"table_clear is for the generators; the {self.model} learns every label")
        if self.protocol not in LABEL_PROTOCOLS:
            raise ValueError(f"{self.protocol=} must be one of {list(LABEL_PROTOCOLS)}")
        if self.sampled_repeat != 1 and not self.is_classifier:
            raise ValueError(f"sampled_repeat={self.sampled_repeat} is for the evaluators; the {self.model} learns "
                             "positives only")
        for name in ("steps", "batch_size", "val_every", "save_every", "bps_points", "plateau_patience",
                     "sampled_repeat"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        for name in ("width", "num_blocks"):
            if getattr(self, name) is not None:
                if self.model not in SAMPLER_KINDS:
                    raise ValueError(f"{name}={getattr(self, name)}: only the samplers take a width or block count")
                if not getattr(self, name) > 0:
                    raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if self.film and self.model not in SAMPLER_KINDS:
            raise ValueError(f"film: only the samplers take FiLM conditioning, not {self.model}")
        if self.cond_drop is not None:
            if self.model not in SAMPLER_KINDS:
                raise ValueError(f"cond_drop: only the samplers learn a null condition, not {self.model}")
            if not 0.0 <= self.cond_drop < 1.0:
                raise ValueError(f"{self.cond_drop=} must be in [0, 1)")
        if self.kind.batchnorm:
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
    def kind(self) -> ModelKind:
        """The registered model kind (models/registry.py)."""
        return model_kind(self.model)

    @property
    def name(self) -> str:
        return self.kind.checkpoint

    @property
    def is_classifier(self) -> bool:
        return self.kind.is_classifier

    @property
    def effective_weight_decay(self) -> float:
        return self.weight_decay if self.weight_decay is not None else self.kind.weight_decay

    @property
    def run_size(self) -> RunSize:
        return RunSize(self.bps_points, self.paper_size, self.width, self.num_blocks, self.film)

    @property
    def diffusion(self) -> DiffusionConfig:
        """The samplers' noise schedule and target (recorded in the checkpoint's provenance)."""
        return DiffusionConfig(prediction=self.prediction)

    @property
    def effective_lr_schedule(self) -> str:
        """The run's schedule, else the kind's (FACTS 4-5: plateau for the evaluators and FFHNet, else constant)."""
        return self.lr_schedule if self.lr_schedule is not None else self.kind.lr_schedule

    @property
    def uses_plateau(self) -> bool:
        return self.effective_lr_schedule == "plateau"

    def lr_at(self, step: int) -> float:
        """The learning rate for optimiser step `step` (0-based) under a step-function schedule."""
        if self.effective_lr_schedule == "cosine":
            return self.lr * 0.5 * (1.0 + math.cos(math.pi * min(step, self.steps) / self.steps))
        return self.lr


def default_model_config(config: TrainConfig):
    """The model config for a run: the kind's default, sized to the run's BPS basis (and denoiser), with the
    run's dropout if it gives one."""
    mc = config.kind.default_config(config.run_size)
    if config.dropout is not None:
        if not hasattr(mc, "dropout"):
            raise ValueError(f"--dropout: {type(mc).__name__} has no dropout")
        mc = replace(mc, dropout=config.dropout)
    if config.cond_drop is not None:
        mc = replace(mc, cond_drop=config.cond_drop)  # DexSamplerConfig refuses it for the PointNet++ encoder
    return mc

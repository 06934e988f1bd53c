"""Where a training run starts when it does not start from scratch: ``--resume`` (the run's own checkpoint and
optimiser state) or ``--init-from`` (another checkpoint's weights, a fine-tune at step 0)."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import torch
from torch import nn

from dexgrasp_system import paths
from dexgrasp_system.models.checkpoint import load_checkpoint, sha256_file
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.models.layers import config_from_dict
from dexgrasp_system.train.config import TrainConfig


def load_resume(ckpt_path: Path, state_path: Path, family: str | None = None):
    """(checkpoint, the step it is at, its optimiser state or None) for ``--resume``. A missing checkpoint is
    an error; a missing or out-of-step state only a warning (the run continues with a fresh optimiser)."""
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"--resume: no checkpoint '{ckpt_path}' to continue from; run without --resume")
    ck = load_checkpoint(ckpt_path, family=family)
    start_step, state = int(ck.provenance.get("steps", 0)), None
    if state_path.is_file():
        state = torch.load(state_path, map_location="cpu", weights_only=True)
        if int(state.get("step", -1)) != start_step:
            warnings.warn(f"resume state '{state_path}' is at step {state.get('step')}, the checkpoint at "
                          f"{start_step}: using the checkpoint with a fresh optimiser", stacklevel=2)
            state = None
    else:
        warnings.warn(f"no resume state at '{state_path}': continuing with a fresh optimiser", stacklevel=2)
    return ck, start_step, state


def load_init(config: TrainConfig):
    """(model, normaliser, BPS basis, provenance note, validation objects) of ``init_from``: a fine-tune starts
    from these weights and keeps the checkpoint's validation objects (None when it records none) out of its
    training. The checkpoint must be of the run's model family and, for the samplers, trained under the same
    noise schedule and target."""
    path = Path(config.init_from)
    ck = load_checkpoint(path, family=config.kind.family)
    if ck.normalizer is None or ck.bps is None:
        raise ValueError(f"--init-from: checkpoint '{path}' lacks its normaliser or BPS basis")
    if config.kind.role == "diffusion":
        theirs = ck.provenance.get("diffusion")
        if isinstance(theirs, dict):  # an older checkpoint lacks the newer fields: they take their defaults
            theirs = dataclasses.asdict(config_from_dict(DiffusionConfig, theirs))
        ours = dataclasses.asdict(config.diffusion)
        if theirs != ours:
            raise ValueError(f"--init-from: checkpoint '{path}' was trained under the diffusion {theirs}, this run "
                             f"uses {ours}; pass the matching --prediction")
    weights = path.with_suffix(".safetensors")
    note = {"path": paths.repo_relative(weights), "weights_sha256": sha256_file(weights),
            "steps": ck.provenance.get("steps"), "dataset_hash": ck.provenance.get("dataset_hash"),
            "git_commit": ck.provenance.get("git_commit")}
    model = ck.model
    cd = config.cond_drop
    if cd is not None and cd != getattr(model.config, "cond_drop", None):  # a fine-tune that gains the null
        model = _with_cond_drop(model, cd)
    return model.train(), ck.normalizer, ck.bps, note, recorded_val_objects(ck)


def resumed_stage(config: TrainConfig, resume: bool) -> TrainConfig:
    """A recipe's fine-tune stage (``init_from`` its first stage's weights) under ``--resume``: continued when
    its checkpoint in ``out`` started from those weights as they are now (the same SHA-256), else started afresh
    from them. Any other run is returned as it is."""
    if not (resume and config.init_from is not None):
        return config
    ckpt = Path(config.out) / f"{config.name}.safetensors"
    if not ckpt.exists():
        return config
    started = load_checkpoint(ckpt, family=config.kind.family).provenance.get("init_from") or {}
    if started.get("weights_sha256") != sha256_file(Path(config.init_from)):
        return config
    return dataclasses.replace(config, init_from=None, resume=True)


def recorded_val_objects(ck) -> list[str] | None:
    """The validation objects a checkpoint's provenance records, or None when it records none."""
    val = (ck.provenance.get("dataset") or {}).get("val_objects")
    return list(val) if val is not None else None


def _with_cond_drop(model: nn.Module, cond_drop: float) -> nn.Module:
    """``model`` rebuilt with config.cond_drop = ``cond_drop``: every weight kept, the null condition (new) at 0."""
    new = type(model)(dataclasses.replace(model.config, cond_drop=cond_drop))
    missing, unexpected = new.load_state_dict(model.state_dict(), strict=False)
    if unexpected or set(missing) - {"null_condition"}:
        raise ValueError(f"--cond-drop on --init-from: weights do not carry over (missing {missing}, "
                         f"unexpected {unexpected})")
    return new

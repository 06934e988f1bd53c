"""Checkpoints: safetensors weights + a JSON sidecar, loaded without pickle.

`NAME.safetensors` holds the model's state dict, plus the normaliser ("normalizer.*") and BPS basis
("bps.*") tensors when given. `NAME.json` holds {"format", "family", "config", "provenance",
"weights_sha256"}; provenance is free-form JSON (command, git_commit, dataset_hash, steps, metrics).
Both files are written to temporary files first and moved into place with os.replace, so a failed
save never damages an existing checkpoint; the sidecar's hash ties the pair together.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.layers import config_from_dict, config_to_dict
from dexgrasp_system.models.registry import CHECKPOINT_NAMES, MODEL_FAMILIES

__all__ = ["CHECKPOINT_NAMES", "MODEL_FAMILIES", "Checkpoint", "load_checkpoint", "save_checkpoint"]

FORMAT = "dexgrasp_system.checkpoint/1"
_EXTRA_PREFIXES = ("normalizer.", "bps.")


@dataclass
class Checkpoint:
    model: torch.nn.Module  # in eval() mode
    normalizer: GraspNormalizer | None
    bps: BpsBasis | None
    provenance: dict


def _paths(path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix == ".json":
        p = p.with_suffix(".safetensors")
    return p.with_suffix(".safetensors"), p.with_suffix(".json")


def sha256_file(path: str | Path) -> str:
    """The sha256 hex digest of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(path, model: torch.nn.Module, normalizer: GraspNormalizer | None = None,
                    bps: BpsBasis | None = None, provenance: dict | None = None,
                    weights_dtype: str = "float32") -> Path:
    """Writes PATH.safetensors and PATH.json atomically; returns the weights path.

    weights_dtype "float16" stores the model's floating-point tensors at half precision (half the
    file; loading casts them back to the model's float32 parameters). The normaliser and the BPS
    basis always stay float32/float64, integer buffers keep their type.
    """
    if weights_dtype not in ("float32", "float16"):
        raise ValueError(f"{weights_dtype=} must be 'float32' or 'float16'")
    from safetensors.torch import save_file

    family = getattr(model, "family", None)
    if family not in MODEL_FAMILIES:
        raise ValueError(f"cannot save {type(model).__name__}: not one of the families {sorted(MODEL_FAMILIES)}")
    weights_path, json_path = _paths(path)
    half = weights_dtype == "float16"
    tensors = {k: (v.detach().cpu().half() if half and v.is_floating_point() else v.detach().cpu()).contiguous()
               for k, v in model.state_dict().items()}
    if any(k.startswith(_EXTRA_PREFIXES) for k in tensors):
        raise ValueError(f"model state keys must not start with {_EXTRA_PREFIXES}")
    if normalizer is not None:
        tensors.update(normalizer.state_dict())
    if bps is not None:
        tensors.update(bps.state_dict())
    sidecar = {"format": FORMAT, "family": family, "config": config_to_dict(model.config),
               "weights_dtype": weights_dtype,
               "provenance": dict(provenance or {})}
    json.dumps(sidecar)  # fail on non-JSON provenance before touching any file
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    tmps = []
    try:
        fd, tmp_w = tempfile.mkstemp(prefix=weights_path.name + ".", suffix=".tmp", dir=weights_path.parent)
        os.close(fd)
        tmps.append(tmp_w)
        save_file(tensors, tmp_w, metadata={"format": FORMAT, "family": family})
        sidecar["weights_sha256"] = sha256_file(tmp_w)
        fd, tmp_j = tempfile.mkstemp(prefix=json_path.name + ".", suffix=".tmp", dir=json_path.parent)
        tmps.append(tmp_j)
        with os.fdopen(fd, "w") as f:
            json.dump(sidecar, f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        for t in (tmp_w, tmp_j):
            os.chmod(t, 0o644)  # mkstemp makes 0600 files; shipped weights must be readable by all
        # The pair is replaced in two renames. A kill between them would leave new weights beside the
        # old sidecar, so the old weights stay as PATH.safetensors.prev until the new sidecar is in place;
        # load_checkpoint falls back to them if the pair does not match (a consistent, older checkpoint).
        prev = _prev_path(weights_path)
        if weights_path.exists() and json_path.exists():
            tmp_prev = prev.with_name(prev.name + ".tmp")
            if tmp_prev.exists():
                tmp_prev.unlink()
            os.link(weights_path, tmp_prev)
            os.replace(tmp_prev, prev)
        os.replace(tmp_w, weights_path)
        os.replace(tmp_j, json_path)
        if prev.exists():
            prev.unlink()
    finally:
        for t in tmps:
            if os.path.exists(t):
                os.remove(t)
    return weights_path


def _prev_path(weights_path: Path) -> Path:
    return weights_path.with_name(weights_path.name + ".prev")


def load_checkpoint(path, family: str | None = None, map_location: str = "cpu") -> Checkpoint:
    """Reads a checkpoint written by save_checkpoint; the model comes back in eval() mode.

    Raises FileNotFoundError for a missing file and ValueError (naming the file) for a corrupt or
    truncated file, a hash mismatch, an unknown or unexpected family, or config/weights mismatches.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    weights_path, json_path = _paths(path)
    for p in (weights_path, json_path):
        if not p.is_file():
            raise FileNotFoundError(f"checkpoint file {p} does not exist (a checkpoint is .safetensors + .json)")
    try:
        sidecar = json.loads(json_path.read_text())
        if not isinstance(sidecar, dict) or sidecar.get("format") != FORMAT:
            raise ValueError(f"format is not {FORMAT}")
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"checkpoint sidecar {json_path} is corrupt or not a checkpoint: {e}") from e
    got = sidecar.get("family")
    if got not in MODEL_FAMILIES:
        raise ValueError(f"checkpoint {json_path} has unknown model family {got!r}; known: {sorted(MODEL_FAMILIES)}")
    if family is not None and got != family:
        raise ValueError(f"checkpoint {json_path} holds a {got!r} model, expected {family!r}")
    if sidecar.get("weights_sha256") != sha256_file(weights_path):
        prev = _prev_path(weights_path)
        if not (prev.is_file() and sidecar.get("weights_sha256") == sha256_file(prev)):
            raise ValueError(f"weights {weights_path} do not match the hash in {json_path}: corrupt, truncated, "
                             "or from another save")
        warnings.warn(f"{weights_path} is newer than {json_path} (a save was interrupted between its two "
                      f"files): loading the previous, consistent checkpoint from {prev}", stacklevel=2)
        weights_path = prev
    try:
        tensors = load_file(str(weights_path), device=map_location)
    except (SafetensorError, OSError, ValueError) as e:
        raise ValueError(f"weights file {weights_path} is corrupt or truncated: {e}") from e
    model_cls, config_cls = MODEL_FAMILIES[got]
    try:
        model = model_cls(config_from_dict(config_cls, sidecar["config"]))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {json_path} has an invalid {config_cls.__name__}: {e}") from e
    state = {k: v for k, v in tensors.items() if not k.startswith(_EXTRA_PREFIXES)}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"weights {weights_path} do not fit the config in {json_path}: {e}") from e
    extras = {k: v for k, v in tensors.items() if k.startswith(_EXTRA_PREFIXES)}
    normalizer = GraspNormalizer.from_state_dict(extras) if "normalizer.q_lower" in extras else None
    bps = BpsBasis.from_state_dict(extras) if "bps.b_OB" in extras else None
    return Checkpoint(model.eval(), normalizer, bps, sidecar.get("provenance", {}))

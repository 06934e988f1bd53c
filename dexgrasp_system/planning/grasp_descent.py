"""Gradient descent on metric grasps, shared by the refinements that move grasps on an energy (CR, TTA).

Adam on the hand position, its rot6d and the joints, each with its own step size, cosine-decayed to 0
over the steps (so a grasp moves at most ``steps x lr`` per coordinate). After: rot6d re-orthonormalised
(Gram-Schmidt), joints clipped to their limits. Shapes: B grasps, G = 25.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from dexgrasp_system.grasp.rotations import rot6d_to_matrix


def descend(g0: torch.Tensor, energy: Callable[[torch.Tensor], torch.Tensor], steps: int,
            lrs: tuple[float, float, float], q_lo: torch.Tensor, q_hi: torch.Tensor) -> torch.Tensor:
    """Metric grasps g0 (B, 25) -> (B, 25) after ``steps`` Adam steps on ``energy(g) -> (B,)`` (summed over B);
    ``lrs`` = (translation m, rot6d, joints rad)."""
    params = [g0[:, :3].clone().requires_grad_(), g0[:, 3:9].clone().requires_grad_(),
              g0[:, 9:].clone().requires_grad_()]
    opt = torch.optim.Adam([{"params": [p], "lr": lr} for p, lr in zip(params, lrs, strict=True)])
    for k in range(int(steps)):
        for group, lr in zip(opt.param_groups, lrs, strict=True):
            group["lr"] = lr * 0.5 * (1 + math.cos(math.pi * k / steps))
        opt.zero_grad()
        energy(torch.cat(params, dim=1)).sum().backward()
        opt.step()
    with torch.no_grad():
        g = torch.cat([p.detach() for p in params], dim=1)
        R = rot6d_to_matrix(g[:, 3:9], check=False)
        g[:, 3:9] = torch.cat([R[..., 0], R[..., 1]], dim=-1)
        g[:, 9:] = torch.minimum(torch.maximum(g[:, 9:], q_lo), q_hi)
    return g


def check_config_numbers(config, label: str) -> None:
    """Every field of a refinement's config dataclass is a finite number >= 0 (ValueError naming it)."""
    import dataclasses

    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{label}: {f.name}={v!r} must be a finite number >= 0")


def load_config(cls, path, label: str, **overrides):
    """A refinement's config dataclass from its YAML (every field, no others), with overrides."""
    import dataclasses
    from pathlib import Path

    import yaml

    raw = yaml.safe_load(Path(path).read_text())
    if not isinstance(raw, dict):
        raise ValueError(f"{label} '{path}' must be a mapping")
    raw.update(overrides)
    names = {f.name for f in dataclasses.fields(cls)}
    if set(raw) != names:
        raise ValueError(f"{label} '{path}': unknown {sorted(set(raw) - names)}, missing {sorted(names - set(raw))}")
    return cls(**raw)

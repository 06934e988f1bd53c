"""Small building blocks shared by the MLP model families (DexEvaluator, FFHNet), and config helpers.

Shapes: B batch, D width.
"""

from __future__ import annotations

import dataclasses
import typing

import torch
from torch import nn


class ResidualMLPBlock(nn.Module):
    """x (B, D) -> act(x + BN(Linear(drop(act(BN(Linear(x))))))), the FFHNet / DexEvaluator block."""

    def __init__(self, width: int, dropout: float, negative_slope: float = 0.2):
        super().__init__()
        self.fc1, self.bn1 = nn.Linear(width, width), nn.BatchNorm1d(width)
        self.fc2, self.bn2 = nn.Linear(width, width), nn.BatchNorm1d(width)
        self.act = nn.LeakyReLU(negative_slope)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.drop(self.act(self.bn1(self.fc1(x))))
        return self.act(x + self.bn2(self.fc2(h)))


def check_unit_interval(name: str, value: float) -> None:
    if not 0.0 <= value < 1.0:
        raise ValueError(f"{name}={value} must be in [0, 1)")


def check_positive(**values) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{name}={value} must be > 0")


def config_to_dict(config) -> dict:
    """A config dataclass (possibly nested) as JSON-ready dict."""
    return dataclasses.asdict(config)


def config_from_dict(cls, d: dict):
    """Inverse of config_to_dict: rebuilds nested dataclasses and turns JSON lists back into tuples.

    Unknown keys raise a ValueError naming them, so a checkpoint from a different code version fails
    loudly instead of silently dropping settings.
    """
    if not isinstance(d, dict):
        raise ValueError(f"config for {cls.__name__} must be a JSON object, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {}
    for k, v in d.items():
        hint = hints[k]
        if dataclasses.is_dataclass(hint):
            kwargs[k] = config_from_dict(hint, v)
        else:
            kwargs[k] = _tuplify(v)
    return cls(**kwargs)


def _tuplify(v):
    return tuple(_tuplify(x) for x in v) if isinstance(v, list) else v

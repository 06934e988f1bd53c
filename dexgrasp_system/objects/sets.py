"""Fixed, seeded object sets: specs only (cheap to list), identical on every call and every machine.

- ``train``: every family, TRAIN_PER_FAMILY objects each (blobs twice as many, all complexity levels);
- ``test``: the same families, TEST_PER_FAMILY each, with seeds disjoint from train;
- ``egad_like``: 49 blobs on a 7 x 7 grid of complexity level x size (EGAD's role), seeds of their own;
- ``ycb_like``: analogues of the 9 objects of the paper's real-robot test, with published sizes and
  masses (FACTS section 7).

Seeds: each object's seed is SET_SEED_BASE[set] + 10000 * family index + k, unique across sets. Its
parameters are drawn from a generator seeded with (seed, PARAMS_STREAM), its random structure
(hull points, blob harmonics) from ``seed`` itself.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
from functools import cache, lru_cache

import numpy as np

from dexgrasp_system.objects.blobs import MAX_COMPLEXITY, sample_blob
from dexgrasp_system.objects.families import FAMILY_NAMES, sample_params
from dexgrasp_system.objects.model import ObjectSpec

SET_NAMES: tuple[str, ...] = ("train", "test", "egad_like", "ycb_like")
TRAIN_PER_FAMILY = 36
TEST_PER_FAMILY = 8
BLOB_WEIGHT = 2  # blobs carry the shape-complexity range, so the random sets hold twice as many
SET_SEED_BASE = {"train": 1_000_000, "test": 2_000_000, "egad_like": 3_000_000}
PARAMS_STREAM = 1
EGAD_SIZES_M = tuple(round(0.08 + 0.02 * k, 3) for k in range(7))  # largest extent per grid column

# FACTS section 7: published sizes (metres) and masses (kg) of the paper's real-robot test objects.
YCB_LIKE: tuple[tuple[str, str, dict, float], ...] = (
    ("cracker_box", "box", {"size": [0.16, 0.07, 0.21]}, 0.411),
    ("sugar_box", "box", {"size": [0.09, 0.044, 0.175]}, 0.514),
    ("mustard_bottle", "bottle", {"width": 0.095, "depth": 0.058, "height": 0.19, "neck_radius": 0.012,
                                  "neck_height": 0.03, "shoulder_height": 0.03}, 0.603),
    ("bleach_cleanser", "bottle", {"width": 0.10, "depth": 0.065, "height": 0.25, "neck_radius": 0.015,
                                   "neck_height": 0.03, "shoulder_height": 0.04}, 1.131),
    ("spray_bottle", "spray_bottle", {"body_width": 0.08, "body_depth": 0.07, "body_height": 0.17,
                                      "shoulder_height": 0.02, "neck_radius": 0.014, "neck_height": 0.02,
                                      "head_length": 0.067, "head_width": 0.03, "head_height": 0.04,
                                      "nozzle_length": 0.012, "nozzle_radius": 0.004, "trigger_length": 0.03}, 0.4),
    ("metal_mug", "mug", {"radius": 0.04, "height": 0.08, "wall": 0.004, "bottom": 0.005, "handle_reach": 0.025,
                          "handle_thickness": 0.008, "handle_width": 0.012}, 0.12),
    ("goblet", "goblet", {"base_radius": 0.035, "base_height": 0.006, "stem_radius": 0.005, "stem_height": 0.074,
                          "bowl_bottom_radius": 0.022, "bowl_radius": 0.04, "bowl_height": 0.09, "wall": 0.003}, 0.2),
    ("toy_plane", "plane", {"length": 0.2, "fuselage_radius": 0.015, "span": 0.2, "chord": 0.05,
                            "wing_thickness": 0.008, "fin_height": 0.045, "fin_chord": 0.04, "tail_span": 0.08}, 0.1),
    ("pringles", "cylinder", {"radius": 0.0375, "height": 0.25}, 0.2),
)


def _params_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng((seed, PARAMS_STREAM))


def _random_set(set_name: str, per_family: int) -> tuple[ObjectSpec, ...]:
    specs = []
    for f, family in enumerate(FAMILY_NAMES):
        count = per_family * (BLOB_WEIGHT if family == "blob" else 1)
        for k in range(count):
            seed = SET_SEED_BASE[set_name] + 10_000 * f + k
            rng = _params_rng(seed)
            # Blobs cycle through the complexity levels so each level is equally represented.
            params = sample_blob(rng, complexity=k % (MAX_COMPLEXITY + 1)) if family == "blob" \
                else sample_params(family, rng)
            specs.append(ObjectSpec(name=f"{set_name}_{family}_{k:04d}", family=family, params=params, seed=seed))
    return tuple(specs)


def _egad_like() -> tuple[ObjectSpec, ...]:
    specs = []
    for c in range(MAX_COMPLEXITY + 1):
        for k, size in enumerate(EGAD_SIZES_M):
            seed = SET_SEED_BASE["egad_like"] + 10 * c + k
            params = sample_blob(_params_rng(seed), complexity=c) | {"size": size}
            specs.append(ObjectSpec(name=f"egad_{c}_{k}", family="blob", params=params, seed=seed))
    return tuple(specs)


def _ycb_like() -> tuple[ObjectSpec, ...]:
    return tuple(ObjectSpec(name=name, family=family, params=copy.deepcopy(params), mass_kg=mass)
                 for name, family, params, mass in YCB_LIKE)


@cache
def _specs(name: str) -> tuple[ObjectSpec, ...]:
    if name == "train":
        return _random_set("train", TRAIN_PER_FAMILY)
    if name == "test":
        return _random_set("test", TEST_PER_FAMILY)
    if name == "egad_like":
        return _egad_like()
    if name == "ycb_like":
        return _ycb_like()
    raise ValueError(f"unknown object set '{name}'; known sets: {', '.join(SET_NAMES)}")


def _copy(spec: ObjectSpec) -> ObjectSpec:
    # Specs are frozen but their params dicts are not: hand out copies so the sets never change.
    return dataclasses.replace(spec, params=copy.deepcopy(spec.params))


def object_set(name: str) -> list[ObjectSpec]:
    """The specs of a named set (see SET_NAMES), in a fixed order. No meshes are built."""
    return [_copy(s) for s in _specs(name)]


@lru_cache(maxsize=1)
def _by_name() -> dict[str, ObjectSpec]:
    return {s.name: s for set_name in SET_NAMES for s in _specs(set_name)}


def find_object(name: str) -> ObjectSpec:
    """The spec named ``name`` in any set, or a ValueError suggesting close names."""
    index = _by_name()
    if name not in index:
        close = difflib.get_close_matches(name, list(index), n=3)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise ValueError(f"no object named '{name}' in the sets {', '.join(SET_NAMES)}; {hint}"
                         "list them with `python -m dexgrasp_system.objects list`")
    return _copy(index[name])

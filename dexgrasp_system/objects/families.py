"""The registry of procedural object families: a generator and a parameter sampler per family name.

``make_mesh(family, params, seed) -> (mesh, pieces)`` regenerates an object's geometry in frame M
(origin at the centre of mass); ``pieces`` lists the vertices (n, 3) of convex collision pieces, or is
None for non-convex families without natural parts (blobs), which the collision module decomposes.
``sample_params(family, rng)`` draws parameters sized for an Allegro hand (extents about 4 to 25 cm).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dexgrasp_system.objects import blobs, composites, primitives
from dexgrasp_system.objects.meshing import MeshAndPieces


@dataclass(frozen=True)
class Family:
    make: Callable[[dict, int], MeshAndPieces]  # (params, seed) -> (mesh in M, convex pieces or None)
    sample: Callable[[np.random.Generator], dict]  # rng -> params
    convex: bool  # whether the mesh itself is convex
    upright: bool  # whether +z of M is the object's natural "up"


FAMILIES: dict[str, Family] = {
    "box": Family(primitives.make_box, primitives.sample_box, convex=True, upright=True),
    "cylinder": Family(primitives.make_cylinder, primitives.sample_cylinder, convex=True, upright=True),
    "sphere": Family(primitives.make_sphere, primitives.sample_sphere, convex=True, upright=False),
    "capsule": Family(primitives.make_capsule, primitives.sample_capsule, convex=True, upright=True),
    "ellipsoid": Family(primitives.make_ellipsoid, primitives.sample_ellipsoid, convex=True, upright=False),
    "frustum": Family(primitives.make_frustum, primitives.sample_frustum, convex=True, upright=True),
    "superquadric": Family(primitives.make_superquadric, primitives.sample_superquadric, convex=True, upright=False),
    "convex_hull": Family(primitives.make_convex_hull, primitives.sample_convex_hull, convex=True, upright=False),
    "blob": Family(blobs.make_blob, blobs.sample_blob, convex=False, upright=False),
    "mug": Family(composites.make_mug, composites.sample_mug, convex=False, upright=True),
    "bottle": Family(composites.make_bottle, composites.sample_bottle, convex=False, upright=True),
    "goblet": Family(composites.make_goblet, composites.sample_goblet, convex=False, upright=True),
    "plane": Family(composites.make_plane, composites.sample_plane, convex=False, upright=True),
    "spray_bottle": Family(composites.make_spray_bottle, composites.sample_spray_bottle, convex=False, upright=True),
}
FAMILY_NAMES: tuple[str, ...] = tuple(FAMILIES)


def get_family(name: str) -> Family:
    """The registered family, or a ValueError that lists the known ones."""
    if name not in FAMILIES:
        raise ValueError(f"unknown object family '{name}'; known families: {', '.join(FAMILY_NAMES)} "
                         f"(and 'mesh' for a user mesh file, see objects.import_mesh)")
    return FAMILIES[name]


def make_mesh(family: str, params: dict, seed: int = 0) -> MeshAndPieces:
    """Regenerates (mesh in M, convex pieces in M or None) for a family; deterministic in (params, seed)."""
    return get_family(family).make(params, seed)


def sample_params(family: str, rng: np.random.Generator) -> dict:
    """Random parameters for a family (JSON-serialisable, metres), drawn from rng."""
    return get_family(family).sample(rng)

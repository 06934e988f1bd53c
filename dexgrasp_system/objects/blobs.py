"""Smooth non-convex blobs: a sphere whose radius is displaced by random low-order spherical harmonics.

This family plays the role of EGAD's shape-complexity grid. ``complexity`` (an integer level
0..MAX_COMPLEXITY) sets the highest harmonic order (2 + level) and the displacement amplitude, from
near-ellipsoids at level 0 to lumpy, clearly non-convex shapes at the top level.

Why it is always a valid solid: every vertex of an icosphere moves along its own direction d to
radius r(d) = 1 + amplitude * f(d) with |f| <= 1 and amplitude < 1, so r > 0. The surface is then
star-shaped about the origin, each triangle keeps a positive signed volume with the origin (no
flips, consistent outward winding), and triangles of different faces lie in disjoint cones (no
self-intersection). A positive per-axis scaling (``aspect``) keeps all three properties.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.special import sph_harm_y

from dexgrasp_system.objects.meshing import MeshAndPieces, centre_on_com, positive, positive3, uniform

MAX_COMPLEXITY = 6
BLOB_SUBDIVISIONS = 4  # icosphere level: 2562 vertices, >= 10 edges per wavelength at the top order


def blob_order(complexity: int) -> int:
    """Highest spherical-harmonic order l used at a complexity level."""
    return 2 + int(complexity)


def blob_amplitude(complexity: int) -> float:
    """Largest relative radius change at a complexity level (0.15 .. 0.45; always < 1)."""
    return 0.15 + 0.05 * int(complexity)


def real_spherical_harmonic(l: int, m: int, polar: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    """The real, orthonormal spherical harmonic Y_lm at polar angle (from +z) and azimuth (radians)."""
    if m == 0:
        return np.real(sph_harm_y(l, 0, polar, azimuth))
    y = sph_harm_y(l, abs(m), polar, azimuth)
    return np.sqrt(2) * (-1) ** m * (np.real(y) if m > 0 else np.imag(y))


def radial_displacement(d: np.ndarray, complexity: int, seed: int) -> np.ndarray:
    """f(d) (N,) in [-1, 1] on unit directions d (N, 3): random harmonics of order 1..blob_order, scaled
    so that max |f| = 1. Coefficients ~ N(0, 1/l^2), so low orders dominate and the surface stays smooth."""
    rng = np.random.default_rng(seed)
    polar = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    azimuth = np.arctan2(d[:, 1], d[:, 0])
    f = np.zeros(len(d))
    for l in range(1, blob_order(complexity) + 1):
        for m in range(-l, l + 1):
            f += rng.normal() / l * real_spherical_harmonic(l, m, polar, azimuth)
    return f / np.abs(f).max()


def _complexity(params: dict) -> int:
    c = params.get("complexity", 0)
    if not (float(c).is_integer() and 0 <= int(c) <= MAX_COMPLEXITY):
        raise ValueError(f"blob: complexity={c!r} must be an integer level 0..{MAX_COMPLEXITY}")
    return int(c)


def make_blob(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: size (largest extent, metres), aspect = [ax, ay, az] relative axis scales (default 1),
    complexity (0..MAX_COMPLEXITY). The shape is drawn from ``seed``. Returns (mesh, None): a blob is
    not convex, so its collision pieces come from a convex decomposition."""
    size = positive(params, "size", "blob")
    aspect = positive3(params, "aspect", "blob") if "aspect" in params else np.ones(3)
    complexity = _complexity(params)
    unit = trimesh.creation.icosphere(subdivisions=BLOB_SUBDIVISIONS, radius=1.0)
    d = unit.vertices / np.linalg.norm(unit.vertices, axis=1, keepdims=True)
    r = 1.0 + blob_amplitude(complexity) * radial_displacement(d, complexity, seed)
    vertices = d * r[:, None] * aspect
    vertices *= size / np.ptp(vertices, axis=0).max()
    return centre_on_com(trimesh.Trimesh(vertices, unit.faces, process=False), None)


def sample_blob(rng: np.random.Generator, complexity: int | None = None) -> dict:
    """A blob of 8 to 20 cm with a random aspect; complexity is drawn uniformly unless given."""
    if complexity is None:
        complexity = int(rng.integers(0, MAX_COMPLEXITY + 1))
    return {"size": uniform(rng, 0.08, 0.20), "aspect": [1.0, uniform(rng, 0.7, 1.0, 3), uniform(rng, 0.7, 1.0, 3)],
            "complexity": int(complexity)}

"""Convex families: box, cylinder, sphere, capsule, ellipsoid, frustum, superquadric and random hulls.

Every generator is ``make_<family>(params, seed) -> (mesh, [vertices])``: a convex, watertight mesh in
frame M (origin at the centre of mass, +z up for upright shapes) whose single convex collision piece
is its own vertices (n, 3). Parameters are metres. Samplers ``sample_<family>(rng) -> params`` draw
sizes an Allegro hand can grasp: every extent 4 to 25 cm, with one "grip" extent of at most about 12 cm.
"""

from __future__ import annotations

import numpy as np
import trimesh

from dexgrasp_system.objects.meshing import (
    MeshAndPieces,
    convex_result,
    frustum_points,
    hull,
    positive,
    positive3,
    uniform,
)

ROUND_SECTIONS = 64  # polygon sides of round primitives: inertia within 0.2% of the true solid's
SPHERE_SUBDIVISIONS = 3  # icosphere level: 642 vertices
SUPERQUADRIC_SUBDIVISIONS = 4  # finer, so that boxy superquadrics keep their edges
EXPONENT_RANGE = (0.3, 2.0)  # superquadric exponents: 0.3 is nearly a box, 2 a double cone; <= 2 stays convex


def _grip_sizes(rng: np.random.Generator, grip: tuple[float, float] = (0.04, 0.10),
                other: tuple[float, float] = (0.04, 0.25)) -> list[float]:
    """Three full extents (metres) in random axis order: one graspable across, two free."""
    sizes = [uniform(rng, *grip), uniform(rng, *other), uniform(rng, *other)]
    return [sizes[i] for i in rng.permutation(3)]


def make_box(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: size = [x, y, z] full edge lengths."""
    size = positive3(params, "size", "box")
    return convex_result(trimesh.creation.box(extents=size))


def sample_box(rng: np.random.Generator) -> dict:
    return {"size": _grip_sizes(rng)}


def make_cylinder(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: radius, height; axis +z."""
    r, h = positive(params, "radius", "cylinder"), positive(params, "height", "cylinder")
    return convex_result(hull(frustum_points(r, r, -h / 2, h / 2, ROUND_SECTIONS)))


def sample_cylinder(rng: np.random.Generator) -> dict:
    return {"radius": uniform(rng, 0.02, 0.05), "height": uniform(rng, 0.04, 0.25)}


def make_sphere(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: radius."""
    r = positive(params, "radius", "sphere")
    return convex_result(trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=r))


def sample_sphere(rng: np.random.Generator) -> dict:
    return {"radius": uniform(rng, 0.025, 0.06)}


def make_capsule(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: radius, length (total, tip to tip, along +z; at least 2 radius)."""
    r, length = positive(params, "radius", "capsule"), positive(params, "length", "capsule")
    if length < 2 * r:
        raise ValueError(f"capsule: length={length} must be at least 2 * radius = {2 * r}")
    mesh = trimesh.creation.capsule(height=length - 2 * r, radius=r, count=[ROUND_SECTIONS // 2] * 2)
    return convex_result(hull(mesh.vertices))


def sample_capsule(rng: np.random.Generator) -> dict:
    r = uniform(rng, 0.02, 0.045)
    return {"radius": r, "length": uniform(rng, max(0.06, 2 * r + 0.01), 0.25)}


def make_ellipsoid(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: radii = [a, b, c] semi-axes along x, y, z."""
    radii = positive3(params, "radii", "ellipsoid")
    unit = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=1.0)
    return convex_result(trimesh.Trimesh(unit.vertices * radii, unit.faces))


def sample_ellipsoid(rng: np.random.Generator) -> dict:
    return {"radii": [s / 2 for s in _grip_sizes(rng, other=(0.04, 0.22))]}


def make_frustum(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: bottom_radius, top_radius (0 makes a cone), height; axis +z."""
    r0, h = positive(params, "bottom_radius", "frustum"), positive(params, "height", "frustum")
    r1 = float(params.get("top_radius", 0.0))
    if not np.isfinite(r1) or r1 < 0:
        raise ValueError(f"frustum: top_radius={params.get('top_radius')!r} must be >= 0 (0 makes a cone)")
    return convex_result(hull(frustum_points(r0, r1, -h / 2, h / 2, ROUND_SECTIONS)))


def sample_frustum(rng: np.random.Generator) -> dict:
    r0 = uniform(rng, 0.025, 0.06)
    r1 = min(round(r0 * float(rng.uniform(0.0, 1.3)), 4), 0.06)
    return {"bottom_radius": r0, "top_radius": r1 if r1 >= 0.005 else 0.0, "height": uniform(rng, 0.04, 0.22)}


def superquadric_radius(d: np.ndarray, radii: np.ndarray, e1: float, e2: float) -> np.ndarray:
    """Distance (N,) from the centre to the superquadric surface along unit directions d (N, 3).

    The inside-outside function F = (|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) is homogeneous
    of degree 2/e1, so the surface point along d is d * F(d)^(-e1/2).
    """
    q = np.abs(d) / radii
    with np.errstate(divide="ignore"):
        F = (q[:, 0] ** (2 / e2) + q[:, 1] ** (2 / e2)) ** (e2 / e1) + q[:, 2] ** (2 / e1)
    return F ** (-e1 / 2)


def make_superquadric(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: radii = [a, b, c] semi-axes, e1 (vertical exponent), e2 (horizontal), both in EXPONENT_RANGE.

    Small exponents are boxy, 1 is an ellipsoid, 2 a double pyramid; the mesh is the hull of
    surface points along icosphere directions (plus the 6 axis directions, so extents are exact).
    """
    radii = positive3(params, "radii", "superquadric")
    e1, e2 = positive(params, "e1", "superquadric"), positive(params, "e2", "superquadric")
    lo, hi = EXPONENT_RANGE
    if not (lo <= e1 <= hi and lo <= e2 <= hi):
        raise ValueError(f"superquadric: exponents e1={e1}, e2={e2} must lie in [{lo}, {hi}] (convex, well meshed)")
    d = trimesh.creation.icosphere(subdivisions=SUPERQUADRIC_SUBDIVISIONS, radius=1.0).vertices
    d = np.concatenate([d / np.linalg.norm(d, axis=1, keepdims=True), np.eye(3), -np.eye(3)])
    return convex_result(hull(d * superquadric_radius(d, radii, e1, e2)[:, None]))


def sample_superquadric(rng: np.random.Generator) -> dict:
    return {"radii": [s / 2 for s in _grip_sizes(rng, other=(0.04, 0.22))],
            "e1": uniform(rng, *EXPONENT_RANGE, digits=3), "e2": uniform(rng, *EXPONENT_RANGE, digits=3)}


def make_convex_hull(params: dict, seed: int = 0) -> MeshAndPieces:
    """params: size = [x, y, z] full extents, num_points (>= 5). The hull of num_points Gaussian points
    (drawn from ``seed``), scaled per axis to the given extents."""
    size = positive3(params, "size", "convex_hull")
    n = int(params.get("num_points", 20))
    if n < 5:
        raise ValueError(f"convex_hull: num_points={n} must be >= 5")
    points = np.random.default_rng(seed).normal(size=(n, 3))
    points = (points - points.min(axis=0)) / np.ptp(points, axis=0) * size
    return convex_result(hull(points))


def sample_convex_hull(rng: np.random.Generator) -> dict:
    return {"size": _grip_sizes(rng, other=(0.04, 0.22)), "num_points": int(rng.integers(8, 41))}

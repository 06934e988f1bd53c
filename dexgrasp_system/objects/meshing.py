"""Small mesh helpers shared by the family generators: convex parts, unions, centring, parameter checks.

All lengths are metres. A "part" is a convex solid given by its points; its convex hull is both a
piece of the object's visual mesh (through a boolean union) and one of its convex collision pieces.
"""

from __future__ import annotations

import numpy as np
import trimesh

MeshAndPieces = tuple[trimesh.Trimesh, list[np.ndarray] | None]  # (watertight mesh, convex pieces or None)


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """The convex hull of points (n, 3) as a watertight, outward-wound mesh."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise ValueError(f"a convex part needs at least 4 points of shape (n, 3), got {points.shape}")
    return trimesh.convex.convex_hull(points)


def ring(radius_x: float, radius_y: float, z: float, n: int, phase: float = 0.0) -> np.ndarray:
    """n points (n, 3) on the ellipse with semi-axes (radius_x, radius_y) at height z, starting at angle phase."""
    t = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([radius_x * np.cos(t), radius_y * np.sin(t), np.full(n, z)], axis=1)


def frustum_points(r0: float, r1: float, z0: float, z1: float, n: int = 48, aspect: float = 1.0) -> np.ndarray:
    """Points of an n-gon frustum: radius r0 at z0, r1 at z1 (r1 = 0 gives a cone); y radii times aspect."""
    bottom = ring(r0, r0 * aspect, z0, n)
    top = ring(r1, r1 * aspect, z1, n) if r1 > 0 else np.array([[0.0, 0.0, z1]])
    return np.concatenate([bottom, top])


def ring_staves(r_in: tuple[float, float], r_out: tuple[float, float], z0: float, z1: float,
                n: int) -> list[np.ndarray]:
    """A hollow (frustum-shaped) wall as n convex staves, each the hull of 8 points.

    r_in, r_out = (radius at z0, radius at z1) of the inner and outer surfaces. Neighbouring staves
    share a face, so their union is a closed ring without gaps.
    """
    if not (0 < r_in[0] < r_out[0] and 0 < r_in[1] < r_out[1]):
        raise ValueError(f"wall radii must satisfy 0 < inner < outer, got inner={r_in}, outer={r_out}")
    t = 2 * np.pi * np.arange(n + 1) / n
    staves = []
    for a, b in zip(t[:-1], t[1:], strict=True):
        pts = [(r * np.cos(ang), r * np.sin(ang), z)
               for ang in (a, b) for r, z in ((r_in[0], z0), (r_out[0], z0), (r_in[1], z1), (r_out[1], z1))]
        staves.append(np.array(pts))
    return staves


def box_points(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """The 8 corners (8, 3) of the axis-aligned box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float)
    return lo + corners * (hi - lo)


SLIVER_VOLUME_M3 = 1e-9  # 1 mm^3: union components below this are flat slivers where parts share a face


def union_of_parts(parts: list[np.ndarray]) -> MeshAndPieces:
    """The boolean union of the parts' hulls and the hulls' vertices as convex pieces (not yet centred).

    Where neighbouring parts share a face whose hull triangulations differ by rounding, the union
    can contain zero-volume sheets as separate components; those are dropped.
    """
    meshes = [hull(p) for p in parts]
    mesh = trimesh.boolean.union(meshes, engine="manifold") if len(meshes) > 1 else meshes[0]
    if mesh.body_count > 1:
        with np.errstate(divide="ignore", invalid="ignore"):  # a sliver's centre of mass is 0 / 0
            bodies = [b for b in mesh.split(only_watertight=False) if abs(b.volume) > SLIVER_VOLUME_M3]
        mesh = bodies[0] if len(bodies) == 1 else trimesh.util.concatenate(bodies)
    return mesh, [np.asarray(m.vertices, dtype=float) for m in meshes]


def centre_on_com(mesh: trimesh.Trimesh, pieces: list[np.ndarray] | None) -> MeshAndPieces:
    """Moves mesh (and pieces, by the same offset) so that frame M's origin is the centre of mass.

    Raises RuntimeError if the mesh is not a closed, outward-wound solid: a generator bug, not user error.
    """
    if not mesh.is_volume or mesh.body_count != 1:
        raise RuntimeError(f"generated mesh is not one valid solid (watertight={mesh.is_watertight}, winding "
                           f"consistent={mesh.is_winding_consistent}, volume={mesh.volume:.3g}, "
                           f"bodies={mesh.body_count})")
    p_MC = np.asarray(mesh.center_mass, dtype=float)
    mesh = mesh.copy()
    mesh.apply_translation(-p_MC)
    if pieces is not None:
        pieces = [np.asarray(p, dtype=float) - p_MC for p in pieces]
    return mesh, pieces


def convex_result(mesh: trimesh.Trimesh) -> MeshAndPieces:
    """A convex mesh, centred, whose single collision piece is its own vertices."""
    return centre_on_com(mesh, [np.asarray(mesh.vertices, dtype=float)])


def positive(params: dict, key: str, family: str) -> float:
    """params[key] as a float > 0, or a ValueError naming the family and key."""
    if key not in params:
        raise ValueError(f"family '{family}' needs parameter '{key}' (metres); got keys {sorted(params)}")
    value = float(params[key])
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"family '{family}': {key}={params[key]!r} must be a finite number > 0")
    return value


def positive3(params: dict, key: str, family: str) -> np.ndarray:
    """params[key] as three floats > 0, or a ValueError naming the family and key."""
    if key not in params:
        raise ValueError(f"family '{family}' needs parameter '{key}' = [x, y, z] (metres); got keys {sorted(params)}")
    value = np.asarray(params[key], dtype=float)
    if value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value <= 0):
        raise ValueError(f"family '{family}': {key}={params[key]!r} must be three finite numbers > 0")
    return value


def uniform(rng: np.random.Generator, lo: float, hi: float, digits: int = 4) -> float:
    """A uniform sample rounded to `digits` decimals (0.1 mm for metres), as a plain float for JSON."""
    return round(float(rng.uniform(lo, hi)), digits)

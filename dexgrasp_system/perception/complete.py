"""Complete object clouds: points from the whole mesh surface, not a camera view.

UniDexGrasp (models/unidexgrasp.py) is given these, as in its paper and in DexDiffuser's Table III;
every other method sees a partial view. They are expressed in a view's observation frame O (axes of
the camera, origin at the *visible* points' centroid), so the method faces the same rotations as the
others; the planner re-centres them (frame U). Simulation only: no sensor observes them.
"""

from __future__ import annotations

import numpy as np
import trimesh

COMPLETE_POINTS = 1024


def complete_cloud_M(mesh: trimesh.Trimesh, num_points: int = COMPLETE_POINTS, seed: int = 0) -> np.ndarray:
    """(num_points, 3) float64 points uniform over the mesh surface (area-weighted), in M. Seeded."""
    if num_points < 1:
        raise ValueError(f"{num_points=} must be >= 1")
    if len(mesh.faces) == 0 or not mesh.area > 0:
        raise ValueError("the mesh has no surface to sample a complete cloud from")
    points, _ = trimesh.sample.sample_surface(mesh, int(num_points), seed=int(seed))
    return np.asarray(points, np.float64)


def points_in_O(p_MP: np.ndarray, X_MO) -> np.ndarray:
    """Points (N, 3) in M re-expressed in O: p_OP = X_OM p_MP = R_MO^T (p_MP - p_MO), float32 metres."""
    X_MO = np.asarray(X_MO, np.float64)
    if X_MO.shape != (4, 4):
        raise ValueError(f"X_MO must be a 4x4 transform, got shape {X_MO.shape}")
    return ((np.asarray(p_MP, np.float64) - X_MO[:3, 3]) @ X_MO[:3, :3]).astype(np.float32)


def complete_cloud_O(mesh: trimesh.Trimesh, X_MO, num_points: int = COMPLETE_POINTS, seed: int = 0) -> np.ndarray:
    """The complete cloud in a view's frame O: p_OP = X_OM p_MP, (num_points, 3) float32 metres."""
    if np.asarray(X_MO).shape != (4, 4):
        raise ValueError(f"X_MO must be a 4x4 transform, got shape {np.asarray(X_MO).shape}")
    return points_in_O(complete_cloud_M(mesh, num_points, seed), X_MO)


def _ray_coordinates(p, cam, u, e1, e2):
    """Image-plane coordinates (tangents of the ray's angle from u) and depth along u of points p."""
    r = p - cam
    depth = r @ u
    return np.stack([(r @ e1) / depth, (r @ e2) / depth], axis=1), depth


def symmetric_completion_O(p_OP, p_OC, depth_tolerance_m: float = 0.002, max_violation: float = 0.002,
                           max_shift_m: float = 0.3, num_candidates: int = 301):
    """The visible cloud completed by point symmetry: p_OP plus its reflection 2c - p through a centre c
    on the view ray (from the camera at p_OC through O's origin, the visible centroid).

    The hidden side of a point-symmetric object (boxes, cylinders, spheres, ellipsoids, bottles roughly)
    is the reflection of the visible side through the object's centre, which lies behind the visible
    centroid along the ray. c is the nearest candidate along it at which the reflection hides behind the
    observed surface: at most ``max_violation`` of the reflected points that project onto the observed
    silhouette lie more than ``depth_tolerance_m`` in front of the observed point they project onto (a
    reflected point in front of what the camera saw would have been seen instead). Returns (2N, 3) float32
    in O. A flat face seen square-on bounds nothing (any c hides behind it): c is then the visible centroid.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(p_OP, np.float64).reshape(-1, 3)
    cam = np.asarray(p_OC, np.float64).reshape(3)
    if not (np.isfinite(p).all() and np.isfinite(cam).all()) or len(p) < 3:
        raise ValueError("symmetric_completion_O: the cloud (>= 3 points) and the camera position must be finite")
    dist = np.linalg.norm(cam)
    if not dist > 0:
        raise ValueError("symmetric_completion_O: the camera must not sit at the visible centroid")
    u = -cam / dist  # the view ray's direction, camera -> centroid
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    ab, depth = _ray_coordinates(p, cam, u, e1, e2)
    tree = cKDTree(ab)
    spacing = np.median(tree.query(ab, k=2)[0][:, 1])  # the cloud's angular point spacing
    for s in np.linspace(0.0, max_shift_m, num_candidates):
        q = 2 * s * u - p
        ab_q, depth_q = _ray_coordinates(q, cam, u, e1, e2)
        d, i = tree.query(ab_q, distance_upper_bound=2 * spacing)
        on = np.isfinite(d)
        if not on.any() or np.mean(depth_q[on] < depth[i[on]] - depth_tolerance_m) <= max_violation:
            break
    return np.concatenate([p, q]).astype(np.float32)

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

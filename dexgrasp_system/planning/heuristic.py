"""The learning-free stand-in planner and the solid it plans on: what the camera saw, closed to the table."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import trimesh

from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec


def cloud_object(p_OP: np.ndarray, X_WO: np.ndarray, name: str = "observed") -> ObjectModel:
    """A solid stand-in for the seen object, in O: the hull of the cloud and its shadow on the table (z = 0 in W).

    Used for collision checks in IK and by the heuristic planner; never for judging.
    """
    R_WO, p_WO = X_WO[:3, :3], X_WO[:3, 3]
    p_WP = p_OP @ R_WO.T + p_WO
    shadow_W = p_WP.copy()
    shadow_W[:, 2] = 0.0
    pts_O = (np.concatenate([p_WP, shadow_W]) - p_WO) @ R_WO
    hull = trimesh.convex.convex_hull(pts_O)
    mass = 0.3
    return ObjectModel(ObjectSpec(name, "observed_hull"), hull, [np.asarray(hull.vertices)], mass,
                       hull.moment_inertia * (mass / hull.mass) if hull.volume > 0 else np.eye(3) * 1e-4)


def cloud_heuristic_planner(X_WO: np.ndarray, num_grasps: int = 8, seed: int = 0) -> Callable:
    """A learning-free stand-in planner: enclosing grasps on the cloud's hull, from above and the sides.

    Grasps whose palm would face upwards (approach from below the table) are dropped; the rest are
    ordered by how much the approach points down, then by height of the hand.
    """
    from dexgrasp_system.sim.sanity import heuristic_grasps

    def plan(p_OP):
        t0 = time.perf_counter()
        obj = cloud_object(p_OP, X_WO)
        g_O = heuristic_grasps(obj, num_grasps, np.random.default_rng(seed))
        X_WH = X_WO[None] @ grasp_poses(g_O)
        down = -X_WH[:, 2, 0]  # approach (+x of H) . (-z of W)
        keep = (down > -0.2) & (X_WH[:, 2, 3] > 0.03)
        order = np.argsort(-down[keep])
        return g_O[keep][order], 1000 * (time.perf_counter() - t0)

    return plan

"""Before any IK: drop the grasps whose hand would cut the table, and order the rest for the IK search.

``TableFilter`` poses the hand's collision surface (hand/geometry.py surface points, by our batched
torch FK, no IK) for every candidate at once, in three places:
  grasp     at X_WH with the closing target (the fingers' deepest reach while squeezing)
  approach  halfway back along the approach line, with the grasp's preshape
  pregrasp  at the pre-grasp H' (``retreat_m`` back along -x of H), with the grasp's preshape
and keeps a grasp only if every point stays ``clearance_m`` above the support plane (the RANSAC table
plane perception found, in W). The preshape (``closing(q)[0]``) is the first hand the station tries
to approach with; the more open ones it may take instead are table-checked by
planning.preshape.ClearingPreshape, which knows the same plane.

``PlaneFilter`` is the same check for a plane given in any frame (the planner's O, whose axes are the
camera's, so the table's normal points anywhere): it rotates the grasps into a frame whose +z is the
plane's normal and asks a TableFilter there.

``rank_for_ik`` orders what is left: by evaluator score (rounded to ``score_resolution``, so that near
ties do not decide), then by reachability: the hand's distance from the arm's workspace centre, plus
a penalty for approaching from below the horizontal. Without scores the planner's order stands first.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import torch

from dexgrasp_system.grasp.frames import grasp_poses, transform_grasps
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.hand.geometry import sample_surface_points
from dexgrasp_system.hand.kinematics import allegro_kinematics


@dc.dataclass(frozen=True)
class TableCheck:
    keep: np.ndarray  # (B,) bool
    min_height_m: np.ndarray  # (B, 3) lowest hand point above the plane: grasp, approach, pregrasp
    PLACES = ("grasp", "approach", "pregrasp")

    def reasons(self, clearance_m: float) -> list[str]:
        """Per grasp, '' if kept, else the first place where the hand cuts the table."""
        return ["" if k else f"hand {100 * h[np.argmax(h < clearance_m)]:.1f} cm from the table at the "
                f"{self.PLACES[int(np.argmax(h < clearance_m))]}" for k, h in zip(self.keep, self.min_height_m,
                                                                                 strict=True)]


class TableFilter:
    """See the module docstring. ``plane_W`` [a, b, c, d] (unit normal, c > 0); ``closing``: q -> q_goal."""

    def __init__(self, plane_W, retreat_m: float, closing, clearance_m: float = 0.0, num_points: int = 400):
        n = np.asarray(plane_W, dtype=np.float64)
        if n.shape != (4,) or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n[:3]) - 1) > 1e-6 or n[2] <= 0:
            raise ValueError(f"plane_W must be [a, b, c, d] with a unit normal pointing up (c > 0), got {plane_W}")
        self.plane_W, self.retreat_m, self.clearance_m = n, float(retreat_m), float(clearance_m)
        self._closing = closing
        self._kin = allegro_kinematics()
        self._points = sample_surface_points(self._kin, num_points)

    def lowest(self, X_WH: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Lowest surface point above the plane (B,) for hands q (B, 16) at X_WH (B, 4, 4)."""
        return self._lowest(X_WH, self._posed(q))

    def _posed(self, q: np.ndarray) -> np.ndarray:
        """The hand's surface points in H (B, N, 3) for hands q (B, 16): the FK, the costly part."""
        with torch.no_grad():
            return self._points.posed(self._kin, torch.as_tensor(q, dtype=torch.float64)).numpy()

    def _lowest(self, X_WH: np.ndarray, p_HP: np.ndarray) -> np.ndarray:
        # n.(R p + t) + d = (R^T n).p + (n.t + d): the plane's normal in each H, not every point in W
        n = self.plane_W[:3]
        n_H = np.einsum("bij,i->bj", X_WH[:, :3, :3], n)
        return np.einsum("bnj,bj->bn", p_HP, n_H).min(axis=1) + X_WH[:, :3, 3] @ n + self.plane_W[3]

    def check(self, grasps_W) -> TableCheck:
        g = check_grasps(grasps_W, name="grasps_W").double().numpy()
        B = len(g)
        if B == 0:
            return TableCheck(np.zeros(0, bool), np.zeros((0, 3)))
        X = grasp_poses(g)
        q_start, q_goal = self._closing(g[:, Q_SLICE])
        at_goal, at_start = self._posed(np.asarray(q_goal)), self._posed(np.asarray(q_start))  # FK once per hand
        h = np.stack([self._lowest(retreated(X, fraction * self.retreat_m), p_HP)  # TableCheck.PLACES
                      for fraction, p_HP in ((0.0, at_goal), (0.5, at_start), (1.0, at_start))], axis=1)
        return TableCheck((h >= self.clearance_m).all(axis=1), h)


class PlaneFilter:
    """TableFilter for ``plane_F`` [a, b, c, d] (unit normal, the side the hand must stay on) in any frame F;
    ``check(grasps_F)`` and ``keep(grasps_F)`` take grasps (B, 25) in F. The other arguments are TableFilter's."""

    def __init__(self, plane_F, retreat_m: float, closing, clearance_m: float = 0.0, num_points: int = 400):
        n = np.asarray(plane_F, dtype=np.float64)
        if n.shape != (4,) or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n[:3]) - 1) > 1e-6:
            raise ValueError(f"plane_F must be [a, b, c, d] with a unit normal, got {plane_F}")
        self.X_UF = np.eye(4)
        self.X_UF[:3, :3] = rotation_onto_z(n[:3])  # U: F turned so that the plane's normal is +z
        self._table = TableFilter([0.0, 0.0, 1.0, n[3]], retreat_m, closing, clearance_m, num_points)

    def check(self, grasps_F) -> TableCheck:
        g = check_grasps(grasps_F, name="grasps_F").double().numpy()
        return self._table.check(transform_grasps(self.X_UF, g) if len(g) else g)

    def keep(self, grasps_F) -> np.ndarray:
        return self.check(grasps_F).keep


def rotation_onto_z(n: np.ndarray) -> np.ndarray:
    """A rotation R (3, 3) with R n = +z for a unit vector n (about the axis n x z; a half turn about x for -z)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(n @ z)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(n, z)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def retreated(X_WH: np.ndarray, distance_m: float) -> np.ndarray:
    """Hand poses (B, 4, 4) moved ``distance_m`` back along -x of H (towards the pre-grasp)."""
    out = np.array(X_WH, dtype=np.float64, copy=True)
    out[..., :3, 3] -= distance_m * out[..., :3, 0]
    return out


def rank_for_ik(grasps_W, scores=None, workspace_centre_W=(0.5, 0.0, 0.25), below_penalty_m: float = 0.3,
                score_resolution: float = 0.05) -> np.ndarray:
    """The order (indices) in which to try grasps (B, 25) in W with IK; see the module docstring."""
    g = check_grasps(grasps_W, name="grasps_W").double().numpy()
    X = grasp_poses(g) if len(g) else np.zeros((0, 4, 4))
    distance = np.linalg.norm(X[:, :3, 3] - np.asarray(workspace_centre_W, float), axis=1)
    from_below = np.clip(X[:, 2, 0], 0.0, None)  # approach (+x of H) . (+z of W) > 0: coming up from below
    reach = distance + below_penalty_m * from_below
    first = np.arange(len(g)) if scores is None else -np.round(np.asarray(scores, float) / score_resolution)
    return np.lexsort((reach, first))

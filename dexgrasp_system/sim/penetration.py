"""How deep the hand starts inside an object: the deepest hand-surface point inside the mesh.

Signed distances come from open3d's RaycastingScene on the watertight object mesh (negative
inside). Hand surface points are sampled on the collision primitives; points that lie inside
another primitive of the hand (hidden, not on the outer surface) are ignored.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import torch

from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.hand import HandSdf, allegro_kinematics, sample_surface_points


class PenetrationQuery:
    """penetration_m(grasps_M) -> (B,) metres >= 0, for one object mesh in its frame M."""

    def __init__(self, mesh, num_hand_points: int = 2048, seed: int = 0):
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                                  o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        self._kin = allegro_kinematics()
        self._sdf = HandSdf(self._kin)
        self._points = sample_surface_points(self._kin, num_hand_points, seed=seed)

    def signed_distance_M(self, p_MQ: np.ndarray) -> np.ndarray:
        """Signed distance (N,) of points in M to the object surface; negative inside."""
        d = self._scene.compute_signed_distance(o3d.core.Tensor(np.asarray(p_MQ, dtype=np.float32)))
        return d.numpy().astype(np.float64)

    def hand_points_M(self, grasps_M) -> tuple[np.ndarray, np.ndarray]:
        """Outer hand-surface points in M (B, P, 3) and a mask (B, P) of those on the outer surface."""
        g = check_grasps(grasps_M).to(torch.float64)
        q = g[:, Q_SLICE]
        with torch.no_grad():
            p_HP = self._points.posed(self._kin, q)
            outer = self._sdf(q, p_HP) > -1e-6
        X_MH = grasp_poses(g.numpy())
        p_MP = np.einsum("bij,bpj->bpi", X_MH[:, :3, :3], p_HP.numpy()) + X_MH[:, None, :3, 3]
        return p_MP, outer.numpy()

    def penetration_m(self, grasps_M) -> np.ndarray:
        p_MP, outer = self.hand_points_M(grasps_M)
        B, P, _ = p_MP.shape
        sd = self.signed_distance_M(p_MP.reshape(-1, 3)).reshape(B, P)
        sd = np.where(outer, sd, np.inf)
        return np.maximum(0.0, -sd.min(axis=1))

"""Frame changes of grasps: X_AH = X_AB . X_BH, and conversions to Drake RigidTransforms.

A grasp's pose part [p_BH | rot6d(R_BH)] is X_BH; its joint part does not depend on the frame.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from dexgrasp_system.grasp.representation import NUM_JOINTS, P_SLICE, Q_SLICE, R_SLICE, check_grasps
from dexgrasp_system.grasp.rotations import matrix_to_rot6d, rot6d_to_matrix
from dexgrasp_system.transforms import as_matrix


def grasp_poses(g) -> np.ndarray:
    """(B, 25) -> X_BH (B, 4, 4), with R_BH re-orthonormalised by Gram-Schmidt."""
    g = check_grasps(g).numpy()
    X = np.tile(np.eye(4), (g.shape[0], 1, 1))
    X[:, :3, :3] = rot6d_to_matrix(g[:, R_SLICE])
    X[:, :3, 3] = g[:, P_SLICE]
    return X


def grasp_to_rigid_transform(g_row) -> RigidTransform:
    """One grasp (25,) -> X_BH as a Drake RigidTransform."""
    X = grasp_poses(np.asarray(g_row, dtype=np.float64)[None])[0]
    return RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])


def rigid_transform_to_grasp(X_BH: RigidTransform, q) -> np.ndarray:
    """X_BH and joint angles q (16,) -> one grasp (25,)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (NUM_JOINTS,):
        raise ValueError(f"q must have shape (16,), got {q.shape}")
    R = X_BH.rotation().matrix()
    return np.concatenate([X_BH.translation(), matrix_to_rot6d(R), q])


def transform_grasps(X_AB, g_B) -> np.ndarray:
    """Re-expresses grasps from frame B in frame A: X_AH = X_AB . X_BH. (B, 25) -> (B, 25)."""
    X_AB = as_matrix(X_AB)
    X_BH = grasp_poses(g_B)
    X_AH = X_AB[None] @ X_BH
    out = np.empty((X_AH.shape[0], 25))
    out[:, P_SLICE] = X_AH[:, :3, 3]
    out[:, R_SLICE] = matrix_to_rot6d(X_AH[:, :3, :3], check=False)
    out[:, Q_SLICE] = np.asarray(g_B, dtype=np.float64)[:, Q_SLICE]
    return out

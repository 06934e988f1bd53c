"""Poses at module boundaries: accept a Drake RigidTransform or a 4x4 array, hand back a checked 4x4."""

from __future__ import annotations

import numpy as np


def as_matrix(X) -> np.ndarray:
    """A 4x4 float64 homogeneous transform from a RigidTransform or a 4x4 array-like.

    Raises ValueError for another shape, non-finite entries or a bottom row other than [0, 0, 0, 1].
    """
    X = X.GetAsMatrix4() if hasattr(X, "GetAsMatrix4") else np.asarray(X, dtype=np.float64)
    if X.shape != (4, 4):
        raise ValueError(f"expected a 4x4 transform or a RigidTransform, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("transform has non-finite entries")
    if not np.allclose(X[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"a 4x4 homogeneous transform has the bottom row [0, 0, 0, 1], got {X[3].tolist()}")
    return X

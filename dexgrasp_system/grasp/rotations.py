"""rot6d <-> rotation matrices (Zhou et al.'s continuous 6-D representation), batched, in torch.

rot6d(R) is the first two *columns* of R, concatenated: [R[:, 0], R[:, 1]] (6,).
Functions accept (..., 6) or (..., 3, 3) tensors and numpy arrays (returned as numpy).
"""

from __future__ import annotations

import numpy as np
import torch

# Below this norm, or with columns this close to parallel, a rot6d has no well-defined rotation.
DEGENERATE_EPS = 1e-6


def _as_tensor(x):
    if isinstance(x, torch.Tensor):
        return x, False
    return torch.as_tensor(np.asarray(x, dtype=np.float64)), True


def _finite(x: torch.Tensor, what: str) -> None:
    if not torch.isfinite(x).all():
        raise ValueError(f"{what} contains NaN or infinite values")


def rot6d_to_matrix(r6d, check: bool = True):
    """Gram-Schmidt: (..., 6) -> (..., 3, 3) proper rotations.

    Raises ValueError on a wrong shape, non-finite values, or a degenerate rot6d (a zero column,
    or two parallel columns), when ``check`` is True.
    """
    r, was_np = _as_tensor(r6d)
    if r.shape[-1:] != (6,):
        raise ValueError(f"rot6d must have shape (..., 6), got {tuple(r.shape)}")
    a1, a2 = r[..., 0:3], r[..., 3:6]
    if check:
        _finite(r, "rot6d")
        n1 = torch.linalg.vector_norm(a1, dim=-1)
        cross = torch.linalg.vector_norm(torch.cross(a1, a2, dim=-1), dim=-1)
        bad = (n1 < DEGENERATE_EPS) | (cross < DEGENERATE_EPS * torch.clamp(n1, min=1.0))
        if bad.any():
            idx = torch.nonzero(bad.reshape(-1))[:5].flatten().tolist()
            raise ValueError(f"degenerate rot6d (zero or parallel columns) at flat indices {idx}")
    b1 = a1 / torch.linalg.vector_norm(a1, dim=-1, keepdim=True).clamp(min=1e-12)
    a2p = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2p / torch.linalg.vector_norm(a2p, dim=-1, keepdim=True).clamp(min=1e-12)
    b3 = torch.cross(b1, b2, dim=-1)
    R = torch.stack([b1, b2, b3], dim=-1)
    return R.numpy() if was_np else R


def matrix_to_rot6d(R, check: bool = True):
    """(..., 3, 3) -> (..., 6), the first two columns. Rejects non-rotations when ``check``."""
    m, was_np = _as_tensor(R)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {tuple(m.shape)}")
    if check:
        _finite(m, "rotation matrix")
        eye = torch.eye(3, dtype=m.dtype)
        orth = (m.transpose(-1, -2) @ m - eye).abs().amax(dim=(-1, -2))
        det = torch.linalg.det(m)
        if (orth > 1e-4).any() or (det < 0).any():
            raise ValueError("matrix is not a proper rotation (R^T R != I or det(R) < 0)")
    r = torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)
    return r.numpy() if was_np else r

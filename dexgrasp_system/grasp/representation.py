"""The 25-D grasp and its normaliser.

A grasp g = [p_OH (3, metres) | rot6d(R_OH) (6) | q (16, radians, joint_0..joint_15 by name)]:
the pose of the Allegro ``hand_root`` H in a reference frame (usually O, the observation frame)
and the hand's joint angles. Shape letters: B batch, G = 25.

The network sees a normalised grasp: joints min-max scaled to [-1, 1] from the URDF limits, and
translation divided by TRANSLATION_SCALE_M. rot6d is left as is (its columns are unit vectors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dexgrasp_system.grasp.rotations import rot6d_to_matrix

GRASP_DIM = 25
P_SLICE = slice(0, 3)
R_SLICE = slice(3, 9)
Q_SLICE = slice(9, 25)
NUM_JOINTS = 16
# Hand-root positions relative to the cloud centroid lie within about +-0.2 m (the BPS ball radius)
# for graspable objects; dividing by 0.2 maps them to roughly [-1, 1], like the joints.
TRANSLATION_SCALE_M = 0.2


def check_grasps(g, name: str = "grasps", check_rotation: bool = True) -> torch.Tensor:
    """Validates a (B, 25) batch and returns it as a tensor. Raises ValueError naming the problem."""
    if not isinstance(g, torch.Tensor):
        arr = np.asarray(g)
        if arr.dtype.kind in "iub":
            arr = arr.astype(np.float64)
        if arr.dtype.kind != "f":
            raise ValueError(f"{name} must be a float array, got dtype {arr.dtype}")
        g = torch.as_tensor(np.ascontiguousarray(arr))
    t = g
    if t.ndim != 2 or t.shape[1] != GRASP_DIM:
        raise ValueError(f"{name} must have shape (B, {GRASP_DIM}) = [p | rot6d | q], got {tuple(t.shape)}")
    if not torch.is_floating_point(t):
        raise ValueError(f"{name} must be floating point, got {t.dtype}")
    bad = ~torch.isfinite(t).all(dim=1)
    if bad.any():
        rows = torch.nonzero(bad).flatten()[:5].tolist()
        raise ValueError(f"{name} contain NaN or infinite values in rows {rows}")
    if check_rotation and t.shape[0]:
        rot6d_to_matrix(t[:, R_SLICE], check=True)
    return t


def make_grasps(p, R, q):
    """Packs p (B, 3), R (B, 3, 3) and q (B, 16) into (B, 25). Numpy in, numpy out."""
    p, R, q = np.asarray(p, dtype=np.float64), np.asarray(R, dtype=np.float64), np.asarray(q, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or R.shape != (p.shape[0], 3, 3) or q.shape != (p.shape[0], NUM_JOINTS):
        raise ValueError(f"expected p (B,3), R (B,3,3), q (B,16); got {p.shape}, {R.shape}, {q.shape}")
    return np.concatenate([p, R[:, :, 0], R[:, :, 1], q], axis=1)


def split_grasps(g):
    """(B, 25) -> p (B, 3), R (B, 3, 3) (re-orthonormalised), q (B, 16)."""
    check_grasps(g)
    return g[:, P_SLICE], rot6d_to_matrix(g[:, R_SLICE]), g[:, Q_SLICE]


@dataclass(frozen=True)
class GraspNormalizer:
    """Maps grasps to the network's scale and back. Lives inside every checkpoint."""

    q_lower: np.ndarray  # (16,) radians, from the URDF
    q_upper: np.ndarray  # (16,)
    translation_scale: float = TRANSLATION_SCALE_M  # metres

    def __post_init__(self):
        lo, hi = np.asarray(self.q_lower, float), np.asarray(self.q_upper, float)
        if lo.shape != (NUM_JOINTS,) or hi.shape != (NUM_JOINTS,):
            raise ValueError(f"joint limits must have shape (16,), got {lo.shape} and {hi.shape}")
        if not np.all(hi > lo):
            raise ValueError(f"every upper joint limit must exceed its lower limit: {lo=}, {hi=}")
        if not self.translation_scale > 0:
            raise ValueError(f"{self.translation_scale=} must be > 0")

    @classmethod
    def from_kinematics(cls, kin) -> GraspNormalizer:
        lo, hi = kin.limits(dtype=torch.float64)
        return cls(lo.numpy(), hi.numpy())

    def _lohi(self, like: torch.Tensor):
        return (torch.as_tensor(self.q_lower, dtype=like.dtype, device=like.device),
                torch.as_tensor(self.q_upper, dtype=like.dtype, device=like.device))

    def normalize(self, g: torch.Tensor) -> torch.Tensor:
        """Metric grasp (B, 25) -> normalised grasp (B, 25). Differentiable."""
        lo, hi = self._lohi(g)
        return torch.cat([g[:, P_SLICE] / self.translation_scale, g[:, R_SLICE],
                          2 * (g[:, Q_SLICE] - lo) / (hi - lo) - 1], dim=1)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised grasp (B, 25) -> metric grasp (B, 25). Differentiable."""
        lo, hi = self._lohi(x)
        return torch.cat([x[:, P_SLICE] * self.translation_scale, x[:, R_SLICE],
                          (x[:, Q_SLICE] + 1) / 2 * (hi - lo) + lo], dim=1)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Tensors for a safetensors checkpoint (no pickle)."""
        return {"normalizer.q_lower": torch.as_tensor(self.q_lower, dtype=torch.float64),
                "normalizer.q_upper": torch.as_tensor(self.q_upper, dtype=torch.float64),
                "normalizer.translation_scale": torch.tensor([self.translation_scale], dtype=torch.float64)}

    @classmethod
    def from_state_dict(cls, sd: dict[str, torch.Tensor]) -> GraspNormalizer:
        try:
            return cls(sd["normalizer.q_lower"].numpy(), sd["normalizer.q_upper"].numpy(),
                       float(sd["normalizer.translation_scale"][0]))
        except KeyError as e:
            raise ValueError(f"checkpoint lacks normaliser entry {e}") from e

"""An object's contact map under a hand: for every object point, how close the hand's surface is.

c_i = 2 - 2 sigmoid(d_i / tau), d_i the distance (m) from object point i to the nearest of the hand's
sampled surface points: 1 where the hand touches, 0.5 at d = 1.1 tau, falling to 0 (GraspTTA's form,
Jiang et al. 2021). UniDexGrasp's ContactNet learns it and its test-time adaptation matches it
(models/unidexgrasp.py, planning/tta.py). Shapes: B grasps, N object points, P hand points.
"""

from __future__ import annotations

import torch

from dexgrasp_system.hand.geometry import sample_surface_points
from dexgrasp_system.hand.kinematics import HandKinematics


class HandSurface:
    """The hand's sampled surface points, posed in an object frame by (t, R, q)."""

    def __init__(self, kin: HandKinematics, num_points: int = 256, seed: int = 0):
        self.kin = kin
        pts = sample_surface_points(kin, num_points, seed=seed)
        self.link_idx, self.p_LP = pts.link_idx, pts.p_LP

    def points(self, t: torch.Tensor, R: torch.Tensor, q: torch.Tensor,
               X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """t (B, 3), R (B, 3, 3) (the hand H in the object's frame), q (B, 16) -> p (B, P, 3) in that frame."""
        p_HP = self.kin.transform_points(q, self.link_idx, self.p_LP.to(q), X_HL)
        return torch.einsum("bij,bpj->bpi", R, p_HP) + t[:, None]

    def distances(self, p: torch.Tensor, t: torch.Tensor, R: torch.Tensor, q: torch.Tensor,
                  X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """Object points p (B, N, 3) -> (B, N) distance to the nearest posed hand point (m)."""
        return torch.cdist(p, self.points(t, R, q, X_HL)).min(dim=-1).values


def contact_map(d: torch.Tensor, tau_m: float) -> torch.Tensor:
    """Distances (m) -> contact values in (0, 1]: 2 - 2 sigmoid(d / tau)."""
    if not tau_m > 0:
        raise ValueError(f"{tau_m=} must be > 0")
    return 2.0 - 2.0 * torch.sigmoid(d / tau_m)

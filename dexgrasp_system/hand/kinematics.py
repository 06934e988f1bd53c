"""Batched, differentiable forward kinematics of the Allegro hand in torch, read from its URDF.

Shapes: B batch, L links, J = 16 joints. All poses are X_HL: link L in the hand root frame H
(``hand_root``), as 4x4 homogeneous matrices.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from dexgrasp_system import paths
from dexgrasp_system.hand.urdf import UrdfModel, read_urdf

NUM_JOINTS = 16
ALLEGRO_JOINT_NAMES = tuple(f"joint_{i}" for i in range(NUM_JOINTS))
FINGER_TIP_LINKS = ("link_3_tip", "link_7_tip", "link_11_tip", "link_15_tip")


def axis_angle_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula. axis (3,) unit, angle (B,) -> (B, 3, 3)."""
    x, y, z = axis
    K = torch.stack([torch.stack([0 * x, -z, y]), torch.stack([z, 0 * x, -x]),
                     torch.stack([-y, x, 0 * x])]).to(angle)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    eye = torch.eye(3, dtype=angle.dtype, device=angle.device)
    return eye + s * K + (1 - c) * (K @ K)


class HandKinematics:
    """Forward kinematics of a tree of revolute and fixed joints (the Allegro hand by default).

    q is ordered by joint *name* (``joint_0`` ... ``joint_15``), never by Drake's internal order.
    """

    def __init__(self, model: UrdfModel, joint_names=ALLEGRO_JOINT_NAMES):
        self.model = model
        by_name = {j.name: j for j in model.revolute}
        missing = [n for n in joint_names if n not in by_name]
        if missing:
            raise ValueError(f"URDF '{model.name}' lacks joints {missing}")
        self.joint_names = tuple(joint_names)
        self._q_index = {n: i for i, n in enumerate(self.joint_names)}
        self.links = (model.root,) + tuple(j.child for j in model.joints)
        self.link_index = {name: i for i, name in enumerate(self.links)}
        self._lower = np.array([by_name[n].lower for n in self.joint_names])
        self._upper = np.array([by_name[n].upper for n in self.joint_names])

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def limits(self, dtype=torch.float32, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Lower and upper joint limits (J,), radians, in name order."""
        return (torch.as_tensor(self._lower, dtype=dtype, device=device),
                torch.as_tensor(self._upper, dtype=dtype, device=device))

    def check_q(self, q: torch.Tensor) -> torch.Tensor:
        if not isinstance(q, torch.Tensor):
            q = torch.as_tensor(np.asarray(q, dtype=np.float64))
        if q.ndim != 2 or q.shape[1] != self.num_joints:
            raise ValueError(f"q must have shape (B, {self.num_joints}), got {tuple(q.shape)}")
        if not torch.isfinite(q).all():
            raise ValueError("q contains NaN or infinite joint angles")
        return q

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """q (B, J) radians -> X_HL (B, L, 4, 4), links ordered as ``self.links``."""
        q = self.check_q(q)
        B = q.shape[0]
        eye = torch.eye(4, dtype=q.dtype, device=q.device).expand(B, 4, 4)
        poses = {self.model.root: eye}
        for j in self.model.joints:
            X_PJ = torch.as_tensor(j.X_PJ, dtype=q.dtype, device=q.device)
            X_HJ = poses[j.parent] @ X_PJ
            if j.kind == "revolute":
                axis = torch.as_tensor(j.axis_J, dtype=q.dtype, device=q.device)
                R = axis_angle_matrix(axis, q[:, self._q_index[j.name]])
                X_JC = torch.zeros(B, 4, 4, dtype=q.dtype, device=q.device)
                X_JC[:, :3, :3] = R
                X_JC[:, 3, 3] = 1
                X_HJ = X_HJ @ X_JC
            poses[j.child] = X_HJ
        return torch.stack([poses[name] for name in self.links], dim=1)

    def transform_points(self, q: torch.Tensor, link_idx: torch.Tensor, p_LP: torch.Tensor) -> torch.Tensor:
        """Points fixed to links, in H. link_idx (P,) long, p_LP (P, 3) -> p_HP (B, P, 3)."""
        X_HL = self.forward(q)[:, link_idx]  # (B, P, 4, 4)
        p_LP = p_LP.to(q)
        return (X_HL[..., :3, :3] @ p_LP[None, :, :, None])[..., 0] + X_HL[..., :3, 3]


@lru_cache(maxsize=4)
def _cached(path: str) -> HandKinematics:
    return HandKinematics(read_urdf(path))


def allegro_kinematics(urdf: str | Path = paths.ALLEGRO_URDF) -> HandKinematics:
    """The (cached) kinematics of our Allegro right hand URDF."""
    return _cached(str(Path(urdf).resolve()))

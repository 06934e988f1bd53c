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
        self._levels, self._out_perm = self._tree_levels()
        self._constants: dict = {}  # (dtype, device) -> the levels' constants as tensors

    def _tree_levels(self) -> tuple[list[dict], np.ndarray]:
        """The joints grouped by their child's depth in the tree, so that forward() poses a whole level
        (e.g. the same joint of every finger) with one batched op. A level's parents are all on the
        level before. Fixed joints read a zero angle (index J) through a zero axis. Also returns the
        permutation from level order to ``self.links`` order."""
        depth = {self.model.root: 0}
        for j in self.model.joints:
            depth[j.child] = depth[j.parent] + 1
        order = [[self.model.root]]
        levels = []
        for d in range(1, max(depth.values()) + 1):
            joints = [j for j in self.model.joints if depth[j.child] == d]
            parent_pos = [order[-1].index(j.parent) for j in joints]
            K = np.zeros((len(joints), 3, 3))
            for k, j in enumerate(joints):
                x, y, z = j.axis_J if j.kind == "revolute" else np.zeros(3)
                K[k] = [[0, -z, y], [z, 0, -x], [-y, x, 0]]
            q_idx = [self._q_index[j.name] if j.kind == "revolute" else self.num_joints for j in joints]
            levels.append({"parent_pos": np.array(parent_pos), "q_idx": np.array(q_idx), "K": K, "K2": K @ K,
                           "R_PJ": np.stack([j.X_PJ[:3, :3] for j in joints]),
                           "p_PJ": np.stack([j.X_PJ[:3, 3] for j in joints])})
            order.append([j.child for j in joints])
        flat = sum(order, [])
        return levels, np.array([flat.index(name) for name in self.links])

    def _tensors(self, dtype, device) -> tuple[list[dict], torch.Tensor]:
        key = (dtype, device)
        if key not in self._constants:
            levels = [{k: torch.as_tensor(v, dtype=torch.long if k in ("parent_pos", "q_idx") else dtype,
                                          device=device) for k, v in lv.items()} for lv in self._levels]
            self._constants[key] = levels, torch.as_tensor(self._out_perm, device=device)
        return self._constants[key]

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
        """q (B, J) radians -> X_HL (B, L, 4, 4), links ordered as ``self.links``.

        Level by level: R_HC = R_HP R_PJ Rot(axis, q) (Rodrigues: I + sin q K + (1 - cos q) K^2) and
        p_HC = R_HP p_PJ + p_HP, batched over the joints of a level."""
        q = self.check_q(q)
        B = q.shape[0]
        levels, perm = self._tensors(q.dtype, q.device)
        q_ext = torch.cat([q, q.new_zeros(B, 1)], dim=1)  # column J: the fixed joints' angle
        R = torch.eye(3, dtype=q.dtype, device=q.device).expand(B, 1, 3, 3)
        p = q.new_zeros(B, 1, 3)
        Rs, ps = [R], [p]
        for lv in levels:
            a = q_ext[:, lv["q_idx"], None, None]  # (B, n, 1, 1)
            R_JC = torch.sin(a) * lv["K"] + (1 - torch.cos(a)) * lv["K2"]  # Rodrigues minus the identity
            R_PC = lv["R_PJ"] + lv["R_PJ"] @ R_JC
            R_HP, p_HP = R[:, lv["parent_pos"]], p[:, lv["parent_pos"]]
            R = R_HP @ R_PC
            p = (R_HP @ lv["p_PJ"][..., None])[..., 0] + p_HP
            Rs.append(R)
            ps.append(p)
        R, p = torch.cat(Rs, 1)[:, perm], torch.cat(ps, 1)[:, perm]
        bottom = q.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(B, R.shape[1], 1, 4)
        return torch.cat([torch.cat([R, p[..., None]], -1), bottom], -2)

    def transform_points(self, q: torch.Tensor, link_idx: torch.Tensor, p_LP: torch.Tensor,
                         X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """Points fixed to links, in H. link_idx (P,) long, p_LP (P, 3) -> p_HP (B, P, 3).
        ``X_HL`` (B, L, 4, 4) reuses forward kinematics already computed for q."""
        X_HL = (self.forward(q) if X_HL is None else X_HL)[:, link_idx]  # (B, P, 4, 4)
        p_LP = p_LP.to(X_HL)
        return (X_HL[..., :3, :3] @ p_LP[None, :, :, None])[..., 0] + X_HL[..., :3, 3]


@lru_cache(maxsize=4)
def _cached(path: str) -> HandKinematics:
    return HandKinematics(read_urdf(path))


def allegro_kinematics(urdf: str | Path = paths.ALLEGRO_URDF) -> HandKinematics:
    """The (cached) kinematics of our Allegro right hand URDF."""
    return _cached(str(Path(urdf).resolve()))

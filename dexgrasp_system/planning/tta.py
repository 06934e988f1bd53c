"""UniDexGrasp's test-time adaptation (TTA; method suffix ``-tta``), on the complete cloud in frame U.

ContactNet (models/unidexgrasp.py) predicts, once, from the sampled grasp, the contact value c^_i the hand
should make at each of the model's object points. Then a few tens of batched Adam steps move the grasp
(hand position, rot6d, joints) on
  cmap   sum_i (c_i(g) - c^_i)^2, c_i(g) the hand's actual contact map (hand/contact_map.py)
  pen    object points inside the hand: sum relu(-phi_hand(p)), the hand SDF (as CR and the trial's metric)
  spen   keypoints of different fingers closer than a threshold (FingerKeypoints, as synthesis and CR)
  joints joint-limit violation (rad)
E = w_contact_map cmap + w_pen pen + w_spen spen + w_joints joints, every number in ``tta.yaml``. Step
sizes decay (cosine) to 0; joints are clipped to their limits and rot6d re-orthonormalised after
(planning/grasp_descent.py, shared with CR).
Shapes: B grasps, N cloud points, n ContactNet points, G = 25.
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import torch

from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import HandSdf
from dexgrasp_system.hand.contact_map import contact_map
from dexgrasp_system.hand.geometry import FingerKeypoints
from dexgrasp_system.planning.grasp_descent import check_config_numbers, descend, load_config

CONFIG_PATH = Path(__file__).with_name("tta.yaml")
ENERGY_NAMES = ("cmap", "pen", "spen", "joints", "total")


@dc.dataclass(frozen=True)
class TtaConfig:
    version: int
    steps: int
    lr_translation_m: float
    lr_rot6d: float
    lr_joints_rad: float
    cloud_points: int
    w_contact_map: float
    w_pen: float
    w_spen: float
    spen_threshold_m: float
    w_joints: float

    def __post_init__(self):
        check_config_numbers(self, "tta config")
        if not self.cloud_points >= 1:
            raise ValueError(f"tta config: cloud_points={self.cloud_points} must be >= 1")


def load_tta_config(path: str | Path = CONFIG_PATH, **overrides) -> TtaConfig:
    return load_config(TtaConfig, path, "tta config", **overrides)


@dc.dataclass(frozen=True)
class TtaResult:
    grasps_U: torch.Tensor  # (B, 25) metric, adapted
    before: dict[str, torch.Tensor]  # energy terms (B,) of the input grasps
    after: dict[str, torch.Tensor]


class TestTimeAdaptation:
    """See the module docstring. ``model``: a trained UniDexGrasp (its ContactNet and hand surface)."""

    __test__ = False  # not a pytest class

    def __init__(self, model, config: TtaConfig | None = None):
        self.model = model.eval()
        self.cfg = config or load_tta_config()
        self.kin = model.hand().kin
        self.hand_sdf = HandSdf(self.kin)
        self.keypoints = FingerKeypoints(self.kin)
        self.q_lo, self.q_hi = self.kin.limits(dtype=torch.float64)

    def predicted_map(self, g: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """ContactNet's contact values (B, n) for metric grasps g (B, 25) at object points (n, 3)."""
        t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
        with torch.no_grad():
            f = torch.float32
            logits = self.model.contact_logits(points[None].expand(len(g), -1, -1).to(f), t.to(f), R.to(f), q.to(f))
        return torch.sigmoid(logits).to(g.dtype)

    def energies(self, g: torch.Tensor, cloud: torch.Tensor, points: torch.Tensor,
                 target: torch.Tensor) -> dict[str, torch.Tensor]:
        """Energy terms (B,) of metric grasps g (B, 25) against the cloud (N, 3) and the predicted map
        ``target`` (B, n) at ``points`` (n, 3), all in U."""
        c = self.cfg
        t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
        X_HL = self.kin.forward(q)
        pen = self.hand_sdf.penetration(q, (cloud[None] - t[:, None]) @ R, X_HL)
        d = self.model.hand().distances(points[None].expand(len(g), -1, -1), t, R, q, X_HL)
        cmap = ((contact_map(d, self.model.config.contact_tau_m) - target) ** 2).sum(1)
        spen = self.keypoints.self_penetration(q, c.spen_threshold_m, X_HL)
        joints = (torch.relu(q - self.q_hi) + torch.relu(self.q_lo - q)).sum(1)
        total = c.w_contact_map * cmap + c.w_pen * pen + c.w_spen * spen + c.w_joints * joints
        return {"cmap": cmap, "pen": pen, "spen": spen, "joints": joints, "total": total}

    def adapt(self, grasps_U, cloud_U) -> TtaResult:
        """Adapts metric grasps (B, 25) to the complete cloud (N, 3), both in U."""
        c = self.cfg
        g0 = torch.as_tensor(np.asarray(grasps_U), dtype=torch.float64).reshape(-1, 25)
        cloud = torch.as_tensor(np.asarray(cloud_U), dtype=torch.float64).reshape(-1, 3)
        if not (torch.isfinite(g0).all() and torch.isfinite(cloud).all()) or not len(cloud):
            raise ValueError("TestTimeAdaptation.adapt: grasps and cloud must be finite, and the cloud non-empty")
        points = self.model.fixed_subset(cloud)
        if len(cloud) > c.cloud_points:
            cloud = cloud[torch.randperm(len(cloud), generator=torch.Generator().manual_seed(0))[:c.cloud_points]]
        target = self.predicted_map(g0, points)
        with torch.no_grad():
            before = self.energies(g0, cloud, points, target)
        g = descend(g0, lambda gg: self.energies(gg, cloud, points, target)["total"], c.steps,
                    (c.lr_translation_m, c.lr_rot6d, c.lr_joints_rad), self.q_lo, self.q_hi)
        with torch.no_grad():
            after = self.energies(g, cloud, points, target)
        return TtaResult(g, before, after)

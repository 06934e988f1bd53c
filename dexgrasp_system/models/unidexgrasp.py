"""UniDexGrasp's grasp proposal (Xu et al., CVPR 2023), the baseline of DexDiffuser's Table III, on our hand.

It sees a *complete* object cloud, not a partial view. Frame U: the axes of the observation frame O,
origin at the complete cloud's centroid (so its rotations are the same camera-relative ones the other
methods face). A grasp is the project's normalised 25-D grasp in U (grasp.representation).
Three learned parts, one module, one checkpoint:
1. rotation: ``Ipdf`` on a PointNet feature of the cloud; sampled from an equal-volume SO(3) grid by
   its density, then jittered within the grid cell;
2. translation and joints: ``ConditionalRealNVP`` over y = [R^T p / s (3) | q (16)] (the hand position
   in the hand's rotated frame), conditioned on a PointNet feature of the cloud canonicalised by the
   rotation, R^T p_U;
3. ContactNet: per object point, the contact value the hand should make (hand/contact_map.py), from
   the canonicalised cloud and its distances to a hand near the grasp. Trained on jittered positives
   with the unjittered grasp's map as the target; test-time adaptation (planning/tta.py) uses it.
The training loss is the sum of the three: IPDF's negative log density of the true rotation against
``ipdf_negatives`` uniform rotations, the flow's negative log likelihood, and ContactNet's binary
cross-entropy against the soft target map. Shapes: B grasps, B_c clouds, N points, G = 25.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from dexgrasp_system.grasp.representation import GRASP_DIM, P_SLICE, Q_SLICE, R_SLICE, TRANSLATION_SCALE_M
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand.contact_map import HandSurface, contact_map
from dexgrasp_system.models.layers import check_positive
from dexgrasp_system.models.unidex_parts import (
    SO3_VOLUME,
    ConditionalRealNVP,
    Ipdf,
    PointNetEncoder,
    PointNetSegmenter,
    random_rotations,
    small_rotations,
    so3_grid,
)

FLOW_DIM = 3 + 16


@dataclass(frozen=True)
class UniDexGraspConfig:
    num_points: int = 256  # cloud points each encoder sees (a random subset while training, a fixed one after)
    encoder_widths: tuple[int, ...] = (32, 64, 128)  # PointNet layers (CPU-sized: a step is ~0.5 s on one core)
    ipdf_width: int = 256
    ipdf_layers: int = 2
    ipdf_frequencies: int = 3  # the rotation's positional encoding: sin / cos at 2^0..2^(L-1) pi
    ipdf_negatives: int = 512  # uniform rotations per training step beside the true one
    grid_size: int = 32768  # the sampling grid (about 4.8 degrees between neighbours)
    flow_width: int = 256
    flow_layers: int = 8
    flow_temperature: float = 1.0  # z ~ N(0, T^2 I) when sampling
    contact_local: tuple[int, ...] = (32, 64)  # ContactNet: per-point layers, global layers, head
    contact_global: tuple[int, ...] = (128,)
    contact_head: tuple[int, ...] = (64, 32)
    contact_tau_m: float = 0.01  # hand/contact_map.py
    contact_hand_points: int = 256
    jitter_translation_m: float = 0.01  # ContactNet's training hands: the positive moved by these
    jitter_rotation_rad: float = 0.1
    jitter_joints_rad: float = 0.1
    translation_scale_m: float = TRANSLATION_SCALE_M  # the normaliser's (grasp.representation)

    def __post_init__(self):
        check_positive(num_points=self.num_points, ipdf_width=self.ipdf_width, ipdf_layers=self.ipdf_layers,
                       ipdf_negatives=self.ipdf_negatives, grid_size=self.grid_size, flow_width=self.flow_width,
                       flow_layers=self.flow_layers, flow_temperature=self.flow_temperature,
                       contact_tau_m=self.contact_tau_m, contact_hand_points=self.contact_hand_points,
                       translation_scale_m=self.translation_scale_m)
        for name in ("encoder_widths", "contact_local", "contact_global", "contact_head"):
            widths = getattr(self, name)
            if not widths or min(widths) < 1:
                raise ValueError(f"{name}={widths} must be a non-empty tuple of positive widths")
        if self.ipdf_frequencies < 0:
            raise ValueError(f"{self.ipdf_frequencies=} must be >= 0")
        for name in ("jitter_translation_m", "jitter_rotation_rad", "jitter_joints_rad"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 0")

    @property
    def grid_cell_angle(self) -> float:
        """The angle (rad) of a rotation ball whose volume is one grid cell, pi^2 / grid_size."""
        return 2.0 * (3.0 * math.pi / (4.0 * self.grid_size)) ** (1.0 / 3.0)


def canonical(points: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """points (B, N, 3) in U, R (B, 3, 3) = R_UH -> R^T p (B, N, 3): the cloud in the hand's rotated axes."""
    return points @ R


class UniDexGrasp(nn.Module):
    family: ClassVar[str] = "unidexgrasp"

    def __init__(self, config: UniDexGraspConfig):
        super().__init__()
        c = self.config = config
        w = tuple(c.encoder_widths)
        self.rotation_encoder = PointNetEncoder(3, w)
        self.ipdf = Ipdf(w[-1], c.ipdf_width, c.ipdf_layers, c.ipdf_frequencies)
        self.flow_encoder = PointNetEncoder(3, w)
        self.flow = ConditionalRealNVP(FLOW_DIM, w[-1], c.flow_width, c.flow_layers)
        self.contact = PointNetSegmenter(4, tuple(c.contact_local), tuple(c.contact_global), tuple(c.contact_head))
        self._grid: torch.Tensor | None = None
        self._hand: HandSurface | None = None

    # ---- pieces -----------------------------------------------------------------------------------

    def hand(self) -> HandSurface:
        if self._hand is None:
            from dexgrasp_system.hand.kinematics import allegro_kinematics

            self._hand = HandSurface(allegro_kinematics(), self.config.contact_hand_points)
        return self._hand

    def grid(self) -> torch.Tensor:
        if self._grid is None:
            self._grid = so3_grid(self.config.grid_size)
        return self._grid

    def flow_target(self, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """Normalised grasps (B, G) and their R (B, 3, 3) -> y (B, 19) = [R^T p | q]."""
        return torch.cat([(x[:, None, P_SLICE] @ R)[:, 0], x[:, Q_SLICE]], dim=-1)

    def contact_logits(self, points: torch.Tensor, t_m: torch.Tensor, R: torch.Tensor, q_rad: torch.Tensor):
        """Object points (B, N, 3) in U and a hand (t metres, R, q radians) -> per-point logits (B, N) of the
        contact value the hand should make there."""
        d = self.hand().distances(points, t_m, R, q_rad)
        p_H = (points - t_m[:, None]) @ R
        feats = torch.cat([p_H / 0.1, torch.clamp(d, max=0.1)[..., None] / 0.02], dim=-1)
        return self.contact(feats)

    # ---- training ---------------------------------------------------------------------------------

    def loss(self, x: torch.Tensor, clouds: torch.Tensor, cloud_index: torch.Tensor, normalizer,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict]:
        """x (B, G) normalised grasps in U, clouds (B_c, N_all, 3) metres in U, cloud_index (B,) -> loss."""
        c = self.config
        if x.ndim != 2 or x.shape[1] != GRASP_DIM or clouds.ndim != 3 or clouds.shape[2] != 3:
            raise ValueError(f"grasps must be (B, {GRASP_DIM}) and clouds (B_c, N, 3), got {tuple(x.shape)} and "
                             f"{tuple(clouds.shape)}")
        dev = x.device
        n = min(c.num_points, clouds.shape[1])
        pick = torch.rand(clouds.shape[:2], generator=generator, device=dev).argsort(dim=1)[:, :n]
        pts = torch.gather(clouds, 1, pick[..., None].expand(-1, -1, 3))  # (B_c, n, 3)
        R = rot6d_to_matrix(x[:, R_SLICE], check=False)
        # 1. IPDF: -log p(R | cloud), p normalised over the true rotation and the negatives
        feat = self.rotation_encoder(pts)
        negatives = random_rotations(c.ipdf_negatives, generator, x.dtype, dev)
        l_neg = self.ipdf.logits(feat, rotation_term=self.ipdf.rotation_term(negatives))[cloud_index]  # (B, M)
        l_true = self.ipdf.logits(feat[cloud_index], R[:, None])  # (B, 1)
        log_norm = torch.logsumexp(torch.cat([l_true, l_neg], dim=1), dim=1)
        ipdf = -(l_true[:, 0] - log_norm + math.log((c.ipdf_negatives + 1) / SO3_VOLUME)).mean()
        # 2. the flow: -log p(y | canonical cloud)
        cond = self.flow_encoder(canonical(pts[cloud_index], R))
        flow = -self.flow.log_prob(self.flow_target(x, R), cond).mean()
        # 3. ContactNet: the map of the true hand, predicted from a hand jittered about it
        g = normalizer.denormalize(x)
        t, q = g[:, P_SLICE], g[:, Q_SLICE]
        with torch.no_grad():
            target = contact_map(self.hand().distances(pts[cloud_index], t, R, q), c.contact_tau_m)
            B = x.shape[0]
            t_j = t + c.jitter_translation_m * torch.randn((B, 3), generator=generator, dtype=x.dtype, device=dev)
            R_j = R @ small_rotations(B, 2 * c.jitter_rotation_rad, generator, x.dtype, dev)
            q_j = q + c.jitter_joints_rad * torch.randn((B, 16), generator=generator, dtype=x.dtype, device=dev)
        logits = self.contact_logits(pts[cloud_index], t_j, R_j, q_j)
        contact = nn.functional.binary_cross_entropy_with_logits(logits, target)
        return ipdf + flow + contact, {"ipdf_nll": ipdf.detach(), "flow_nll": flow.detach(),
                                       "contact_bce": contact.detach()}

    # ---- sampling ---------------------------------------------------------------------------------

    def fixed_subset(self, cloud: torch.Tensor) -> torch.Tensor:
        """(N, 3) -> (min(N, num_points), 3): a seeded subset, the same for the same cloud."""
        n = min(self.config.num_points, cloud.shape[0])
        pick = torch.randperm(cloud.shape[0], generator=torch.Generator().manual_seed(0))[:n]
        return cloud[pick.to(cloud.device)]

    @torch.no_grad()
    def rotation_density(self, cloud: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(grid (n, 3, 3), density (n,)) of one cloud (N, 3) in U: p_i = softmax_i * n / pi^2."""
        grid = self.grid().to(cloud)
        feat = self.rotation_encoder(self.fixed_subset(cloud)[None])
        return grid, Ipdf.grid_density(self.ipdf.logits(feat, rotation_term=self.ipdf.rotation_term(grid)))[0]

    @torch.no_grad()
    def sample(self, cloud: torch.Tensor, num_grasps: int, generator: torch.Generator | None = None,
               temperature: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One cloud (N, 3) metres in U -> (x (num_grasps, G) normalised grasps in U, log density (num_grasps,)).
        The log density is log p_IPDF(R) + log p_flow(y | R), the rotation's before its in-cell jitter."""
        if num_grasps < 1:
            raise ValueError(f"{num_grasps=} must be >= 1")
        c = self.config
        grid, density = self.rotation_density(cloud)
        idx = torch.multinomial(density, num_grasps, replacement=True, generator=generator)
        R = grid[idx] @ small_rotations(num_grasps, c.grid_cell_angle, generator, cloud.dtype, cloud.device)
        pts = self.fixed_subset(cloud)[None].expand(num_grasps, -1, -1)
        cond = self.flow_encoder(canonical(pts, R))
        y, log_p = self.flow.sample(cond, c.flow_temperature if temperature is None else temperature, generator)
        p = (y[:, None, :3] @ R.transpose(1, 2))[:, 0]
        x = torch.cat([p, R[..., 0], R[..., 1], y[:, 3:]], dim=-1)
        return x, log_p + torch.log(density[idx])

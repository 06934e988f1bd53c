"""CR: refinement of planned grasps against what the camera sees (beyond the paper; method suffix ``-cr``).

After sampling (and ESR), the planner's grasps are moved by a few tens of batched gradient steps on an
energy that knows only the observed cloud p_OP (in O) and, when given, the support plane. On the
project's own hand model (hand/: torch FK, the hand SDF, contact candidates), per grasp:
  pen      observed points inside the hand: sum over points of relu(-phi_hand(p))      (m)
  inside   hand-surface points inside the object: for each, its nearest cloud point p and that point's
           outward normal n (``surface_normals``: the observed points' turned to the camera, the predicted
           ones' away from the centroid); depth relu(-(h - p).n - tolerance), summed over the
           hand points within ``inside_max_m`` of the cloud. ``pen`` alone cannot see a hand sunk deep
           into a large object: no surface point lies inside the hand there                    (m)
  contact  per finger, its contact candidate nearest to the cloud: its distance beyond a tolerance,
           summed over the four fingers                                               (m)
  table    hand-surface points closer to the support plane than a clearance, at the grasp and at the
           pre-grasp (the same hand ``pregrasp_retreat_m`` back along its approach, +x of H)   (m)
  spen     keypoints of different fingers closer than a threshold (as grasp synthesis)  (m)
  joints   joint-limit violation                                                          (rad)
  prox     (|t - t0| / prox_scale)^2: the sample's position is evidence too
E = w_pen pen + w_inside inside + w_contact contact + w_table table + w_spen spen + w_joints joints
+ w_prox prox, every
number in ``cloud_refine.yaml``. Adam from the sample, step sizes cosine-decayed to 0, so a grasp moves
at most ``steps x lr`` and one whose energy terms are all zero (in contact, clear of the cloud and the
table) does not move at all. Joints are clipped to their limits and rot6d re-orthonormalised after.
What the view alone cannot fix: penetration into the object's unobserved side. ``hidden_O`` gives the refinement
a prediction of that side (models/completion.py), which the planner passes when its ShapeCompleter is loaded.
Shapes: B grasps, N cloud points, G = 25.
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import HandSdf, allegro_kinematics, contact_candidates, sample_surface_points
from dexgrasp_system.hand.geometry import FingerKeypoints
from dexgrasp_system.hand.joint_roles import FINGER_LINKS, FINGERS
from dexgrasp_system.planning.grasp_descent import check_config_numbers, descend, load_config

CONFIG_PATH = Path(__file__).with_name("cloud_refine.yaml")
ENERGY_NAMES = ("pen", "inside", "contact", "table", "spen", "joints", "prox", "total")


def surface_normals(p: torch.Tensor, k: int, num_observed: int = 0, grazing: float = 0.0) -> torch.Tensor:
    """Unit outward normals (N, 3) of surface points p (N, 3) in O, by PCA of each point's k nearest.

    O's axes are the camera's, which looks along +z of O (perception/views.py, perception/segmentation.py), so
    the first ``num_observed`` points (what the camera saw) are turned to face it (n_z < 0). That holds on
    concave shapes too (a cup's inside wall seen through its mouth faces the camera), where "away from the
    centroid" does not. The others (the ShapeCompleter's points, which cover the whole object, seen side
    included), and observed ones seen edge-on (|n_z| < ``grazing``, where the camera cannot tell the side),
    are turned away from the centroid of all the points."""
    k = min(int(k), len(p))
    idx = torch.cdist(p, p).topk(k, largest=False).indices  # (N, k)
    nb = p[idx] - p[idx].mean(dim=1, keepdim=True)
    n = torch.linalg.eigh(nb.transpose(1, 2) @ nb).eigenvectors[:, :, 0]  # the least-variance direction
    away = torch.sign((n * (p - p.mean(dim=0))).sum(dim=1))
    by_camera = (torch.arange(len(p)) < int(num_observed)) & (n[:, 2].abs() >= grazing)
    sign = torch.where(by_camera, -torch.sign(n[:, 2]), away)
    return n * torch.where(sign == 0, torch.ones_like(sign), sign)[:, None]


def nearest_indices(queries: torch.Tensor, points: torch.Tensor, k: int = 1) -> torch.Tensor:
    """Indices into points (N, 3) of each query's (..., 3) nearest point, (...), or its k nearest, nearest first,
    (..., k); exact, by a KD-tree on the points (no autograd). It replaces a brute-force cdist + argmin that
    was three quarters of CR's time: 32 hands x 106 contact candidates x 2048 points at each of 60 steps."""
    k = int(k)
    if not 1 <= k <= len(points):
        raise ValueError(f"nearest_indices: k={k} must be in [1, {len(points)}] (the number of points)")
    _, idx = cKDTree(points.detach().cpu().numpy()).query(queries.detach().reshape(-1, 3).cpu().numpy(), k=k)
    shape = queries.shape[:-1] if k == 1 else (*queries.shape[:-1], k)
    return torch.as_tensor(np.asarray(idx), dtype=torch.long).reshape(shape)


@dc.dataclass(frozen=True)
class CloudRefineConfig:
    version: int
    steps: int
    lr_translation_m: float
    lr_rot6d: float
    lr_joints_rad: float
    cloud_points: int
    hand_points: int
    w_pen: float
    w_inside: float
    inside_tolerance_m: float
    inside_max_m: float
    inside_neighbours: int
    normal_neighbours: int
    normal_grazing: float
    w_contact: float
    contact_tolerance_m: float
    w_table: float
    table_clearance_m: float
    pregrasp_retreat_m: float
    w_spen: float
    spen_threshold_m: float
    w_joints: float
    w_prox: float
    prox_scale_m: float

    def __post_init__(self):
        check_config_numbers(self, "cloud_refine config")
        for name in ("cloud_points", "hand_points", "prox_scale_m", "inside_max_m", "inside_neighbours",
                     "normal_neighbours"):
            if not getattr(self, name) > 0:
                raise ValueError(f"cloud_refine config: {name}={getattr(self, name)} must be > 0")


def load_cloud_refine_config(path: str | Path = CONFIG_PATH, **overrides) -> CloudRefineConfig:
    """The YAML's fields; ``pregrasp_retreat_m`` is the station's own (controllers/ik.yaml), so that the table
    term guards the pre-grasp the arm will really pass through."""
    if "pregrasp_retreat_m" not in overrides:
        from dexgrasp_system.planning.ik_config import load_ik_config

        overrides["pregrasp_retreat_m"] = load_ik_config().pregrasp_retreat_m
    return load_config(CloudRefineConfig, path, "cloud_refine config", **overrides)


@dc.dataclass(frozen=True)
class CloudRefineResult:
    grasps_O: torch.Tensor  # (B, 25) metric, refined
    before: dict[str, torch.Tensor]  # energy terms (B,) of the input grasps
    after: dict[str, torch.Tensor]  # ... of the refined grasps


class CloudRefiner:
    """See the module docstring. ``config``: a CloudRefineConfig (default: cloud_refine.yaml)."""

    def __init__(self, config: CloudRefineConfig | None = None, seed: int = 0):
        self.cfg = config or load_cloud_refine_config()
        self.kin = allegro_kinematics()
        self.hand_sdf = HandSdf(self.kin)
        self.q_lo, self.q_hi = self.kin.limits(dtype=torch.float64)
        cand = contact_candidates(self.kin)
        self.cand_link, self.cand_p = cand.link_idx, cand.p_LP.double()
        link_of = {i: name for name, i in self.kin.link_index.items()}
        finger_of_link = {link: f for f, links in FINGER_LINKS.items() for link in links}
        finger = [FINGERS.index(finger_of_link[link_of[int(i)]]) if link_of[int(i)] in finger_of_link else -1
                  for i in cand.link_idx]
        self.cand_finger = torch.as_tensor(finger)  # -1: the palm's candidates (no finger term)
        hand = sample_surface_points(self.kin, self.cfg.hand_points, seed=seed)
        self.hand_link, self.hand_p = hand.link_idx, hand.p_LP.double()
        self.keypoints = FingerKeypoints(self.kin)
        self._seed = int(seed)

    # ---- the energy -------------------------------------------------------------------------------

    def energies(self, g: torch.Tensor, p_OP: torch.Tensor, plane_O: torch.Tensor | None,
                 t0: torch.Tensor | None = None, normals_O: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Energy terms (B,) of metric grasps g (B, 25) against the cloud p_OP (N, 3) and plane_O (4,) or None;
        ``normals_O`` (N, 3): the cloud's outward normals (``prepare``), for the inside term (0 without them)."""
        c = self.cfg
        t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
        X_HL = self.kin.forward(q)
        p_HQ = (p_OP[None] - t[:, None]) @ R  # R^T (p - t): the cloud in each hand's frame
        pen = self.hand_sdf.penetration(q, p_HQ, X_HL)
        p_HC = self.kin.transform_points(q, self.cand_link, self.cand_p, X_HL)
        p_OC = torch.einsum("bij,bcj->bci", R, p_HC) + t[:, None]
        nearest = nearest_indices(p_OC, p_OP)  # (B, C): the distance to it carries the gradient
        d = torch.linalg.vector_norm(p_OC - p_OP[nearest], dim=-1)  # (B, C)
        contact = torch.zeros(len(g), dtype=g.dtype)
        for f in range(len(FINGERS)):
            mine = self.cand_finger == f
            contact = contact + torch.relu(d[:, mine].min(dim=1).values - c.contact_tolerance_m)
        table, inside = torch.zeros(len(g), dtype=g.dtype), torch.zeros(len(g), dtype=g.dtype)
        use_inside = normals_O is not None and c.w_inside > 0
        if plane_O is not None or use_inside:
            p_HP = self.kin.transform_points(q, self.hand_link, self.hand_p, X_HL)
            p_OP_hand = torch.einsum("bij,bpj->bpi", R, p_HP) + t[:, None]
        if use_inside:
            near = nearest_indices(p_OP_hand, p_OP, min(int(c.inside_neighbours), len(p_OP)))  # (B, P, k)
            off_surface = p_OP_hand[:, :, None] - p_OP[near]  # (B, P, k, 3)
            # behind every one of its k nearest points' tangent planes: one point on the far side of a thin
            # wall, or a stray normal, is enough to call the hand point outside
            depth = (-(off_surface * normals_O[near]).sum(dim=-1)).min(dim=2).values
            close = torch.linalg.vector_norm(off_surface[:, :, 0], dim=-1) < c.inside_max_m
            inside = (torch.relu(depth - c.inside_tolerance_m) * close).sum(1)
        if plane_O is not None:
            n, off = plane_O[:3], plane_O[3]
            for back in (0.0, c.pregrasp_retreat_m):  # the grasp, then the pre-grasp along -x of H
                h = (p_OP_hand - back * R[:, None, :, 0]) @ n + off
                table = table + torch.relu(c.table_clearance_m - h).sum(1)
        spen = self.keypoints.self_penetration(q, c.spen_threshold_m, X_HL)
        joints = (torch.relu(q - self.q_hi) + torch.relu(self.q_lo - q)).sum(1)
        prox = torch.zeros(len(g), dtype=g.dtype) if t0 is None else ((t - t0) ** 2).sum(1) / c.prox_scale_m ** 2
        total = (c.w_pen * pen + c.w_inside * inside + c.w_contact * contact + c.w_table * table
                 + c.w_spen * spen + c.w_joints * joints + c.w_prox * prox)
        return {"pen": pen, "inside": inside, "contact": contact, "table": table, "spen": spen, "joints": joints,
                "prox": prox, "total": total}

    def deepest(self, g: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """(B,) the depth (m) of the deepest of ``points`` (N, 3) in O inside each hand g (B, 25) metric; 0 when
        none is inside. ESR's local term (planner ``esr_depth_scale_m``): among a sample's small steps it ranks
        what holds where the DexEvaluator is blind (tools/local_features_probe.py)."""
        t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
        return self.hand_sdf.deepest(q, (points[None].to(g) - t[:, None]) @ R)

    # ---- the refinement ---------------------------------------------------------------------------

    def prepare(self, p_OP, plane_O=None, hidden_O=None) -> tuple[torch.Tensor, torch.Tensor | None,
                                                                  torch.Tensor | None]:
        """(the points the energy tests, (N', 3) float64: a fixed subsample of ``cloud_points`` of the observed
        cloud, then every ``hidden_O`` point; the unit-normal plane (4,) or None; the points' outward normals
        (N', 3), ``surface_normals``, for the inside term, or None when it is off). ValueError for non-finite
        points, an empty cloud or a plane without a normal."""
        n = self.cfg.cloud_points
        cloud = torch.as_tensor(np.asarray(p_OP), dtype=torch.float64).reshape(-1, 3)
        hidden = torch.as_tensor(np.asarray(hidden_O if hidden_O is not None else np.zeros((0, 3))),
                                 dtype=torch.float64).reshape(-1, 3)
        if not (torch.isfinite(cloud).all() and torch.isfinite(hidden).all()) or not len(cloud):
            raise ValueError("CloudRefiner.refine: grasps and clouds must be finite, and the cloud non-empty")
        if len(cloud) > n:
            pick = np.random.default_rng(self._seed).choice(len(cloud), n, replace=False)
            cloud = cloud[torch.as_tensor(np.sort(pick))]
        plane = None if plane_O is None else torch.as_tensor(np.asarray(plane_O), dtype=torch.float64).reshape(4)
        if plane is not None:
            norm = torch.linalg.vector_norm(plane[:3])
            if not norm > 0:
                raise ValueError(f"CloudRefiner.refine: plane_O={plane.tolist()} has no normal")
            plane = plane / norm
        points = torch.cat([cloud, hidden])
        c = self.cfg
        normals = surface_normals(points, c.normal_neighbours, len(cloud), c.normal_grazing) if c.w_inside > 0 else None
        return points, plane, normals

    def refine(self, grasps_O, p_OP, plane_O=None, hidden_O=None) -> CloudRefineResult:
        """Refines metric grasps (B, 25) in O against the cloud (N, 3) in O and the plane [a, b, c, d] in O
        (a x + b y + c z + d = 0, (a, b, c) the unit normal pointing up; None: no table term).
        ``hidden_O`` (M, 3): predicted points of the surface the camera did not see (the ShapeCompleter's),
        used in full beside the observed cloud's subsample, in every term that the cloud enters."""
        c = self.cfg
        g0 = torch.as_tensor(np.asarray(grasps_O), dtype=torch.float64).reshape(-1, 25)
        if not torch.isfinite(g0).all():
            raise ValueError("CloudRefiner.refine: grasps and clouds must be finite, and the cloud non-empty")
        cloud, plane, normals = self.prepare(p_OP, plane_O, hidden_O)
        t0 = g0[:, :3].clone()
        with torch.no_grad():
            before = self.energies(g0, cloud, plane, t0, normals)
        g = descend(g0, lambda gg: self.energies(gg, cloud, plane, t0, normals)["total"], c.steps,
                    (c.lr_translation_m, c.lr_rot6d, c.lr_joints_rad), self.q_lo, self.q_hi)
        with torch.no_grad():
            after = self.energies(g, cloud, plane, t0, normals)
        return CloudRefineResult(g, before, after)

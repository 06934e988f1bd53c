"""Grasp synthesis by annealed energy optimisation, in the style of DexGraspNet (FACTS §6).

Batched and differentiable in torch, on our own hand kinematics, contact candidates and hand SDF,
and a grid SDF of the object. Every weight and schedule lives in ``synthesis.yaml``.
Shapes: B grasps, n contacts per grasp, C contact candidates, P object points, K hand keypoints.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import torch
import trimesh
import yaml

from dexgrasp_system.data.object_sdf import ObjectSdf
from dexgrasp_system.grasp.representation import GraspNormalizer, make_grasps
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import HandSdf, allegro_kinematics, contact_candidates, sample_surface_points
from dexgrasp_system.hand.geometry import FingerKeypoints
from dexgrasp_system.objects.model import ObjectModel
from dexgrasp_system.sim.sanity import palm_facing_pose

CONFIG_PATH = Path(__file__).resolve().parent / "synthesis.yaml"
SYNTHESIS_VERSION = 2  # bump when the energy or optimiser changes (the YAML has its own version)
ENERGY_NAMES = ("fc", "dis", "pen", "spen", "joints", "total")
# A canonical open hand to start from: fingers slightly flexed, thumb half opposed.
Q_OPEN = np.array([0.0, 0.3, 0.3, 0.3] * 3 + [0.9, 0.3, 0.3, 0.3])


@dc.dataclass(frozen=True)
class SynthesisConfig:
    version: int
    batch_size: int
    iterations: int
    num_contacts: int
    contact_switch_prob: float
    w_dis: float
    w_pen: float
    w_spen: float
    w_joints: float
    step_size: float
    step_decay: float
    step_decay_every: int
    rmsprop_mu: float
    starting_temperature: float
    temperature_decay: float
    temperature_decay_every: int
    spen_threshold_m: float
    init_standoff_m: tuple[float, float]
    init_angle_rad: float
    init_joint_noise_rad: float
    object_points: int
    hand_points: int
    sdf_resolution: int
    sdf_margin_m: float
    filter_fc: float
    filter_dis: float
    filter_pen: float

    def __post_init__(self):
        for f in ("batch_size", "iterations", "num_contacts", "object_points", "step_decay_every",
                  "temperature_decay_every"):
            if getattr(self, f) < 1:
                raise ValueError(f"synthesis config: {f}={getattr(self, f)} must be >= 1")
        if not 0 <= self.contact_switch_prob <= 1:
            raise ValueError(f"synthesis config: {self.contact_switch_prob=} must lie in [0, 1]")


def load_synthesis_config(path: str | Path = CONFIG_PATH, **overrides) -> SynthesisConfig:
    raw = yaml.safe_load(Path(path).read_text())
    raw["init_standoff_m"] = tuple(raw["init_standoff_m"])
    raw.update(overrides)
    names = {f.name for f in dc.fields(SynthesisConfig)}
    if set(raw) != names:
        raise ValueError(f"synthesis config '{path}': unknown {sorted(set(raw) - names)}, "
                         f"missing {sorted(names - set(raw))}")
    return SynthesisConfig(**raw)


@dc.dataclass
class SynthesisResult:
    grasps_M: np.ndarray  # (B, 25) float64, in the object frame M
    energies: dict[str, np.ndarray]  # each (B,)
    passed: np.ndarray  # (B,) bool, the FACTS §6 filters


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([torch.stack([z, -v[..., 2], v[..., 1]], -1), torch.stack([v[..., 2], z, -v[..., 0]], -1),
                        torch.stack([-v[..., 1], v[..., 0], z], -1)], -2)


class GraspEnergy:
    """E(x, contacts) for normalised grasps x (B, 25) and contact indices (B, n) into the candidates."""

    def __init__(self, obj: ObjectModel, cfg: SynthesisConfig, seed: int = 0, culled_penetration: bool = True,
                 table_z_M: float | None = None, table_closing_rad=None):
        """``table_z_M``: a table plane z = table_z_M in M that the hand must stay above (its depth below the
        plane, summed over hand-surface points, joins E_pen); None: no table (the dataset's setting).
        ``table_closing_rad`` (16,) rad: the hand must also clear the table at q + this, clipped to the joint
        limits: the closing target a station squeezes the grasp to (sim.protocol's closing_targets), whose
        fingers curl lower than the grasp's own. None: at the grasp only."""
        self.cfg = cfg
        self.table_z_M = None if table_z_M is None else float(table_z_M)
        self.table_closing = None
        if table_closing_rad is not None:
            if self.table_z_M is None:
                raise ValueError("table_closing_rad needs a table (table_z_M)")
            off = torch.as_tensor(np.asarray(table_closing_rad, dtype=np.float32))
            if off.shape != (16,) or not torch.isfinite(off).all():
                raise ValueError(f"table_closing_rad must be 16 finite joint offsets, got shape {tuple(off.shape)}")
            self.table_closing = off
        self.culled_penetration = culled_penetration  # False: the dense reference (every point, every primitive)
        self.kin = allegro_kinematics()
        self.hand_sdf = HandSdf(self.kin)
        self.norm = GraspNormalizer.from_kinematics(self.kin)
        self.obj_sdf = ObjectSdf(obj.mesh, cfg.sdf_resolution, cfg.sdf_margin_m)
        pts, _ = trimesh.sample.sample_surface(obj.mesh, cfg.object_points, seed=seed)
        self.p_MQ = torch.as_tensor(np.asarray(pts), dtype=torch.float32)
        self.cand = contact_candidates(self.kin)
        self.hand_pts = sample_surface_points(self.kin, cfg.hand_points, seed=seed)
        self.keypoints = FingerKeypoints(self.kin)  # self-penetration: the fingers' link centres
        lo, hi = self.kin.limits(dtype=torch.float32)
        self.q_lo, self.q_hi = lo, hi

    def __call__(self, x: torch.Tensor, contacts: torch.Tensor) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        g = self.norm.denormalize(x)
        t, R, q = g[:, :3], rot6d_to_matrix(g[:, 3:9], check=False), g[:, 9:]
        X_HL = self.kin.forward(q)
        p_MC = self._contact_points(X_HL, R, t, contacts)
        d = self.obj_sdf(p_MC)
        e_dis = d.abs().sum(1)
        n_M = self.obj_sdf.normals(p_MC).detach()
        G = torch.cat([torch.eye(3, dtype=x.dtype).expand(*p_MC.shape[:2], 3, 3), _skew(p_MC)], dim=-2)  # (B,n,6,3)
        wrench = (G @ n_M[..., None])[..., 0].sum(1)  # (B, 6): net wrench of unit normal forces
        e_fc = torch.linalg.vector_norm(wrench, dim=-1)
        # Penetration, both ways: object points inside the hand (hand SDF, exact but costly per point, so
        # on a sparse set) and hand-surface points inside the object (object grid SDF, cheap, dense), so
        # that a finger cannot slip between sparse object points.
        p_HQ = ((self.p_MQ.to(x)[None] - t[:, None]) @ R)  # R^T (p - t), row-vector form
        if self.culled_penetration:  # = relu(-phi).sum(1), culled by bounding spheres; 2-3x faster in synthesis
            e_pen = self.hand_sdf.penetration(q, p_HQ, X_HL) + self._hand_points_inside(q, X_HL, R, t)
        else:
            p_MP = self._place_hand_points(q, X_HL, R, t)
            e_pen = torch.relu(-self.hand_sdf(q, p_HQ)).sum(1) + torch.relu(-self.obj_sdf(p_MP)).sum(1)
        if self.table_z_M is not None:  # the table as one more thing the hand may not enter
            z = self._place_hand_points(q, X_HL, R, t)[..., 2]
            e_pen = e_pen + torch.relu(self.table_z_M - z).sum(1)
            if self.table_closing is not None:  # ... and at the closing target the fingers squeeze to
                q_goal = torch.minimum(torch.maximum(q + self.table_closing.to(x), self.q_lo.to(x)), self.q_hi.to(x))
                z = self._place_hand_points(q_goal, self.kin.forward(q_goal), R, t)[..., 2]
                e_pen = e_pen + torch.relu(self.table_z_M - z).sum(1)
        e_spen = self.keypoints.self_penetration(q, cfg.spen_threshold_m, X_HL)  # between fingers
        e_joints = (torch.relu(q - self.q_hi.to(x)) + torch.relu(self.q_lo.to(x) - q)).sum(1)
        total = e_fc + cfg.w_dis * e_dis + cfg.w_pen * e_pen + cfg.w_spen * e_spen + cfg.w_joints * e_joints
        return {"fc": e_fc, "dis": e_dis, "pen": e_pen, "spen": e_spen, "joints": e_joints, "total": total}

    def _contact_points(self, X_HL, R, t, contacts: torch.Tensor) -> torch.Tensor:
        """The contact candidates ``contacts`` (B, n) of each grasp, placed in M: (B, n, 3)."""
        idx = self.cand.link_idx[contacts]  # (B, n)
        X = torch.gather(X_HL, 1, idx[..., None, None].expand(-1, -1, 4, 4))
        p_HC = (X[..., :3, :3] @ self.cand.p_LP.to(R)[contacts][..., None])[..., 0] + X[..., :3, 3]
        return (R[:, None] @ p_HC[..., None])[..., 0] + t[:, None]

    @torch.no_grad()
    def nearest_contacts(self, x: torch.Tensor) -> torch.Tensor:
        """(B, n) indices of each grasp's n contact candidates nearest the object's surface (by |SDF|): where a
        grasp that already touches the object starts its contacts."""
        g = self.norm.denormalize(x)
        R = rot6d_to_matrix(g[:, 3:9], check=False)
        every = torch.arange(len(self.cand)).expand(len(x), -1)
        d = self.obj_sdf(self._contact_points(self.kin.forward(g[:, 9:]), R, g[:, :3], every)).abs()
        return torch.argsort(d, dim=1)[:, : self.cfg.num_contacts]

    def _place_hand_points(self, q, X_HL, R, t, b=None, p=None) -> torch.Tensor:
        """The hand-surface points in M, (B, P, 3); or only the pairs (grasp b[k], point p[k]), (K, 3)."""
        if b is None:
            p_HP = self.kin.transform_points(q, self.hand_pts.link_idx, self.hand_pts.p_LP, X_HL)
            return torch.einsum("bij,bpj->bpi", R, p_HP) + t[:, None]
        X = X_HL[b, self.hand_pts.link_idx[p]]  # (K, 4, 4)
        p_HP = (X[:, :3, :3] @ self.hand_pts.p_LP.to(R)[p, :, None])[..., 0] + X[:, :3, 3]
        return torch.einsum("kij,kj->ki", R[b], p_HP) + t[b]

    def _hand_points_inside(self, q, X_HL, R, t) -> torch.Tensor:
        """(B,) sum over hand points of relu(-phi_object), equal (values and gradients) to the dense sum:
        the points are placed and tested without autograd, and only those inside are placed again with it."""
        with torch.no_grad():
            b, p = torch.nonzero(self.obj_sdf(self._place_hand_points(q, X_HL, R, t)) < 0, as_tuple=True)
        depth = torch.relu(-self.obj_sdf(self._place_hand_points(q, X_HL, R, t, b, p)))
        return torch.zeros(len(R), dtype=R.dtype).index_add(0, b, depth)


def initial_grasps(obj: ObjectModel, num: int, cfg: SynthesisConfig, rng: np.random.Generator,
                   min_normal_z: float | None = None) -> np.ndarray:
    """Palms facing random surface points from a small standoff, within init_angle of the normal.

    ``min_normal_z``: only surface points whose outward normal has at least this z component in M (e.g.
    -0.2: the top and the sides of an object standing on its base, never its underside)."""
    pts, faces = trimesh.sample.sample_surface(obj.mesh, num if min_normal_z is None else 8 * num,
                                               seed=int(rng.integers(2**31)))
    normals = obj.mesh.face_normals[faces]
    if min_normal_z is not None:
        keep = np.flatnonzero(normals[:, 2] >= min_normal_z)
        if len(keep) < num:
            raise ValueError(f"initial_grasps: only {len(keep)} of {len(normals)} surface samples of "
                             f"'{obj.spec.name}' have normal z >= {min_normal_z}; need {num}")
        pts, normals = np.asarray(pts)[keep[:num]], normals[keep[:num]]
    out = []
    kin = allegro_kinematics()
    lo, hi = (v.numpy() for v in kin.limits(dtype=torch.float64))
    for p, n in zip(np.asarray(pts), normals, strict=True):
        axis = np.cross(n, rng.normal(size=3))
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, cfg.init_angle_rad)
        approach = -(n * math.cos(angle) + np.cross(axis, n) * math.sin(angle))
        up = np.cross(approach, rng.normal(size=3))
        X = palm_facing_pose(p, approach, up, rng.uniform(*cfg.init_standoff_m))
        q = np.clip(Q_OPEN + rng.normal(scale=cfg.init_joint_noise_rad, size=16), lo, hi)
        out.append(make_grasps(X[None, :3, 3], X[None, :3, :3], q[None])[0])
    return np.stack(out)


def synthesize(obj: ObjectModel, num_grasps: int, seed: int, config: SynthesisConfig | None = None,
               progress: bool = False, min_normal_z: float | None = None,
               table_z_M: float | None = None, table_closing_rad=None) -> SynthesisResult:
    """Optimises ``num_grasps`` grasps (in batches) and returns them with their final energies.
    ``min_normal_z``: where the palms start (see ``initial_grasps``); None: anywhere on the surface.
    ``table_z_M``: keep the hand above this plane (see ``GraspEnergy``); None: no table. ``table_closing_rad``:
    and at that closing target (see ``GraspEnergy``)."""
    cfg = config or load_synthesis_config()
    if num_grasps < 1:
        raise ValueError(f"{num_grasps=} must be >= 1")
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    energy = GraspEnergy(obj, cfg, seed=seed, table_z_M=table_z_M, table_closing_rad=table_closing_rad)

    def starts():  # drawn batch by batch, as each is optimised
        for start in range(0, num_grasps, cfg.batch_size):
            B = min(cfg.batch_size, num_grasps - start)
            g0 = torch.as_tensor(initial_grasps(obj, B, cfg, rng, min_normal_z), dtype=torch.float32)
            yield energy.norm.normalize(g0), None

    return _optimise_batches(energy, cfg, gen, progress, starts())


def refine(obj: ObjectModel, grasps_M: np.ndarray, seed: int, config: SynthesisConfig,
           progress: bool = False) -> SynthesisResult:
    """The same annealed optimisation, started from given grasps (N, 25) in M instead of random poses near the
    surface, with each grasp's contacts on the candidates nearest the surface. ``config`` carries the
    (shorter, colder) schedule; the energy and the filters are the synthesis's own. For grasps that start
    close, such as a sampler's, this needs a fraction of the from-scratch iterations."""
    grasps_M = np.asarray(grasps_M, np.float64)
    if grasps_M.ndim != 2 or grasps_M.shape[1] != 25 or not len(grasps_M) or not np.isfinite(grasps_M).all():
        raise ValueError(f"refine: grasps_M must be a finite (N, 25) array with N >= 1, got shape {grasps_M.shape}")
    energy = GraspEnergy(obj, config, seed=seed)

    def starts():
        for start in range(0, len(grasps_M), config.batch_size):
            x0 = energy.norm.normalize(torch.as_tensor(grasps_M[start:start + config.batch_size], dtype=torch.float32))
            yield x0, energy.nearest_contacts(x0)

    return _optimise_batches(energy, config, torch.Generator().manual_seed(seed), progress, starts())


def _optimise_batches(energy: GraspEnergy, cfg: SynthesisConfig, gen: torch.Generator, progress: bool,
                      batches) -> SynthesisResult:
    """Optimises each (normalised start (B, 25), contacts (B, n) or None: random) batch in turn; the results
    joined, back in M, with the FACTS §6 filters on their final energies."""
    parts, energies = [], {k: [] for k in ENERGY_NAMES}
    for x0, contacts in batches:
        x, e = _optimise(energy, x0, cfg, gen, progress, contacts=contacts)
        g = energy.norm.denormalize(x).double().numpy()
        parts.append(make_grasps(g[:, :3], rot6d_to_matrix(g[:, 3:9]), g[:, 9:]))
        for k in ENERGY_NAMES:
            energies[k].append(e[k].double().numpy())
    e = {k: np.concatenate(v) for k, v in energies.items()}
    passed = (e["fc"] < cfg.filter_fc) & (e["dis"] < cfg.filter_dis) & (e["pen"] < cfg.filter_pen)
    return SynthesisResult(np.concatenate(parts), e, passed)


def _optimise(energy: GraspEnergy, x: torch.Tensor, cfg: SynthesisConfig, gen: torch.Generator, progress: bool,
              contacts: torch.Tensor | None = None):
    B, C = x.shape[0], len(energy.cand)
    if contacts is None:
        contacts = torch.randint(C, (B, cfg.num_contacts), generator=gen)

    def evaluate(x_, c_):
        x_ = x_.detach().requires_grad_(True)
        e_ = energy(x_, c_)
        (grad_,) = torch.autograd.grad(e_["total"].sum(), x_)
        return {k: v.detach() for k, v in e_.items()}, grad_

    e, grad = evaluate(x, contacts)
    ema = torch.zeros_like(x)
    steps = range(cfg.iterations)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="synthesis", unit="step", leave=False)
    for it in steps:
        step = cfg.step_size * cfg.step_decay ** (it // cfg.step_decay_every)
        temperature = cfg.starting_temperature * cfg.temperature_decay ** (it // cfg.temperature_decay_every)
        ema = cfg.rmsprop_mu * ema + (1 - cfg.rmsprop_mu) * grad**2
        x_new = x - step * grad / (ema.sqrt() + 1e-6)
        switch = torch.rand(B, generator=gen) < cfg.contact_switch_prob
        slot = torch.randint(cfg.num_contacts, (B,), generator=gen)
        c_new = contacts.clone()
        c_new[switch, slot[switch]] = torch.randint(C, (int(switch.sum()),), generator=gen)
        e_new, grad_new = evaluate(x_new, c_new)
        accept = torch.rand(B, generator=gen) < torch.exp((e["total"] - e_new["total"]) / temperature)
        a = accept[:, None]
        x = torch.where(a, x_new, x)
        grad = torch.where(a, grad_new, grad)
        contacts = torch.where(a, c_new, contacts)
        e = {k: torch.where(accept, e_new[k], e[k]) for k in e}
    return x.detach(), e

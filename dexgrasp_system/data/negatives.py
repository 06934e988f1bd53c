"""Negative and baseline grasps: jittered copies of synthesised grasps, and random hand poses near an object.

Jittered negatives follow DexDiffuser: a successful grasp is perturbed in translation, rotation and
joints, and the copy is labelled by the simulator like any other grasp (most copies fail, some still
hold, so the evaluator learns where the boundary lies). Random baseline grasps put the palm in front
of the object's surface along a random approach, with random joints within the URDF limits.
All grasps are 25-D [p_MH | rot6d(R_MH) | q] in the object frame M.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dexgrasp_system.grasp.representation import P_SLICE, Q_SLICE, R_SLICE, check_grasps, make_grasps
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.sim.sanity import palm_facing_pose

NEGATIVES_VERSION = 1  # bump when jittering or random-grasp sampling changes what they produce


@dataclass(frozen=True)
class JitterConfig:
    """How jittered negatives are drawn from a grasp (one Gaussian draw per copy and component)."""

    num_per_grasp: int = 1  # jittered copies per source grasp
    sigma_p_m: float = 0.01  # std of the translation offset per axis of M, metres
    sigma_r_rad: float = 0.1  # std of the rotation angle about a uniformly random axis, radians
    sigma_q_rad: float = 0.1  # std of the offset per joint, radians (then clipped to the URDF limits)

    def __post_init__(self):
        if not (isinstance(self.num_per_grasp, int | np.integer) and self.num_per_grasp >= 0):
            raise ValueError(f"{self.num_per_grasp=} must be an integer >= 0")
        for name in ("sigma_p_m", "sigma_r_rad", "sigma_q_rad"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"JitterConfig.{name}={value!r} must be finite and >= 0")


@dataclass(frozen=True)
class RandomGraspConfig:
    """Random baseline grasps: palm facing the surface along a random approach, joints uniform in the limits."""

    standoff_range_m: tuple[float, float] = (0.0, 0.04)  # palm front to the surface point along the approach, m
    ray_start_m: float = 0.5  # approach rays start this far from M's origin (beyond any object), metres
    max_attempts_per_grasp: int = 50  # rays that miss the mesh are redrawn at most this many times per grasp

    def __post_init__(self):
        lo, hi = self.standoff_range_m
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"{self.standoff_range_m=} must be finite with min <= max (metres)")
        if not self.ray_start_m > 0:
            raise ValueError(f"{self.ray_start_m=} must be > 0 m")
        if not self.max_attempts_per_grasp >= 1:
            raise ValueError(f"{self.max_attempts_per_grasp=} must be >= 1")


_DEFAULT_JITTER = JitterConfig()


@lru_cache(maxsize=1)
def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Allegro joint limits (16,) lower and upper, radians, read from the URDF."""
    lo, hi = allegro_kinematics().limits(dtype=torch.float64)
    return lo.numpy().copy(), hi.numpy().copy()


def random_rotations(num: int, rng: np.random.Generator, sigma_rad: float) -> np.ndarray:
    """(num, 3, 3) rotations about uniformly random axes by angles ~ N(0, sigma_rad^2)."""
    axis = rng.normal(size=(num, 3))
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    angle = rng.normal(scale=sigma_rad, size=num) if sigma_rad > 0 else np.zeros(num)
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()


def jitter_parents(num_grasps: int, num_per_grasp: int) -> np.ndarray:
    """Row i of jitter_grasps' output came from source grasp jitter_parents(...)[i]: (num_grasps * J,) int."""
    return np.repeat(np.arange(num_grasps), num_per_grasp)


def jitter_grasps(grasps_M, rng: np.random.Generator, num_per_grasp: int = _DEFAULT_JITTER.num_per_grasp,
                  sigma_p_m: float = _DEFAULT_JITTER.sigma_p_m, sigma_r_rad: float = _DEFAULT_JITTER.sigma_r_rad,
                  sigma_q_rad: float = _DEFAULT_JITTER.sigma_q_rad) -> np.ndarray:
    """Jittered copies (N * J, 25) float64 of grasps (N, 25) in M; copies of grasp i are rows i*J .. i*J+J-1.

    p_MH' = p_MH + N(0, sigma_p_m^2 I) (metres, axes of M); R_MH' = R_delta @ R_MH with R_delta a turn
    about a random axis by N(0, sigma_r_rad^2) (the hand turns about its own origin, in M's axes);
    q' = clip(q + N(0, sigma_q_rad^2 I), URDF limits). Defaults are JitterConfig's.
    """
    config = JitterConfig(num_per_grasp, sigma_p_m, sigma_r_rad, sigma_q_rad)  # validates
    g = check_grasps(grasps_M, name="grasps to jitter").double().numpy()
    src = g[jitter_parents(len(g), config.num_per_grasp)]
    M = len(src)
    if M == 0:
        return np.zeros((0, 25))
    R_MH = rot6d_to_matrix(src[:, R_SLICE])
    R_new = random_rotations(M, rng, config.sigma_r_rad) @ R_MH
    p_new = src[:, P_SLICE] + rng.normal(scale=config.sigma_p_m, size=(M, 3))
    lo, hi = joint_limits()
    q_new = np.clip(src[:, Q_SLICE] + rng.normal(scale=config.sigma_q_rad, size=(M, 16)), lo, hi)
    return make_grasps(p_new, R_new, q_new)


def jitter_with(grasps_M, rng: np.random.Generator, config: JitterConfig) -> np.ndarray:
    """jitter_grasps with the parameters of a JitterConfig."""
    return jitter_grasps(grasps_M, rng, config.num_per_grasp, config.sigma_p_m, config.sigma_r_rad,
                         config.sigma_q_rad)


class SurfaceRays:
    """Where rays aimed at M's origin first meet an object's surface (open3d ray casting on its mesh)."""

    def __init__(self, mesh):
        import open3d as o3d

        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                                  o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))

    def hit(self, approach_M: np.ndarray, start_m: float) -> np.ndarray | None:
        """The first surface point p_MS (3,) along the ray from -start_m * approach towards +approach, or None."""
        start = -start_m * approach_M
        ray = self._o3d.core.Tensor(np.concatenate([start, approach_M])[None].astype(np.float32))
        t = float(self._scene.cast_rays(ray)["t_hit"].numpy()[0])
        return start + t * approach_M if np.isfinite(t) else None


def random_palm_poses(mesh, num: int, rng: np.random.Generator, standoff_range_m: tuple[float, float],
                      ray_start_m: float = 0.5, max_attempts_per_grasp: int = 50) -> np.ndarray:
    """X_MH (num, 4, 4): the palm faces a random approach direction towards M's origin, its front
    face a uniform standoff in standoff_range_m (metres) before the first surface point on that ray,
    the fingers along a random direction orthogonal to the approach."""
    rays = SurfaceRays(mesh)
    out, misses = [], 0
    while len(out) < num:
        approach = rng.normal(size=3)
        approach /= max(np.linalg.norm(approach), 1e-12)
        up = np.cross(approach, rng.normal(size=3))
        p_MS = rays.hit(approach, ray_start_m) if np.linalg.norm(up) > 1e-6 else None
        if p_MS is None:
            misses += 1
            if misses > max_attempts_per_grasp * max(num, 1):
                raise ValueError(f"{misses} approach rays missed the object mesh; is it centred on M's origin "
                                 f"and smaller than ray_start_m={ray_start_m} m?")
            continue
        out.append(palm_facing_pose(p_MS, approach, up, float(rng.uniform(*standoff_range_m))))
    return np.stack(out) if out else np.zeros((0, 4, 4))


def random_grasps(mesh, num: int, rng: np.random.Generator, config: RandomGraspConfig | None = None) -> np.ndarray:
    """Random baseline grasps (num, 25) float64 in M: random palm poses near the surface (random_palm_poses)
    and joints uniform within the URDF limits."""
    config = config or RandomGraspConfig()
    if num < 0:
        raise ValueError(f"{num=} random grasps must be >= 0")
    X_MH = random_palm_poses(mesh, num, rng, config.standoff_range_m, config.ray_start_m,
                             config.max_attempts_per_grasp)
    lo, hi = joint_limits()
    q = rng.uniform(lo, hi, size=(num, 16))
    return make_grasps(X_MH[:, :3, 3], X_MH[:, :3, :3], q)

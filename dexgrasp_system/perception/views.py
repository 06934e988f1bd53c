"""Partial views of an object: sample camera poses, render, back-project, centre, resample.

Frames: M the object's mesh frame (+z up, the table's normal), C the camera's optical frame,
O the observation frame: origin at the centroid of the visible points, axes parallel to C
(so R_MO = R_MC). All learning happens in O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel, look_at
from dexgrasp_system.perception.noise import DepthNoise, apply_depth_noise
from dexgrasp_system.perception.render import render_depth
from dexgrasp_system.perception.sampling import SamplingMethod, resample
from dexgrasp_system.transforms import as_matrix


@dataclass
class View:
    """One partial view of an object."""

    p_OP: np.ndarray  # (num_points, 3) float32, metres: the resampled visible cloud in O
    X_MO: np.ndarray  # (4, 4): pose of O in M; R_MO = R_MC, p_MO = centroid of the visible points
    X_MC: np.ndarray  # (4, 4): pose of the camera C in M
    num_visible: int  # valid depth pixels on the object, before resampling


def sample_camera_poses(num_views: int, rng: np.random.Generator,
                        distance_range_m: tuple[float, float] = (0.6, 1.0),
                        elevation_range_deg: tuple[float, float] = (10.0, 70.0),
                        target_jitter_m: float = 0.02,
                        p_MT=(0.0, 0.0, 0.0)) -> list[np.ndarray]:
    """Camera poses X_MC (4x4) around an object, each looking at it as a Kinect above a table would.

    Per view: azimuth uniform in [0, 360) degrees about +z of M; elevation above M's xy-plane uniform
    in elevation_range_deg; distance to the target uniform in distance_range_m; the look-at target is
    p_MT plus Gaussian jitter of target_jitter_m per axis. Images have no roll: +x of C is horizontal
    (the up vector is +z of M). Views are drawn one after another, so the first k poses do not
    depend on num_views.

    Note the Kinect sees nothing nearer than 0.5 m: parts of an object nearer than that are cut out
    of the depth image, as on the real camera.
    """
    if num_views < 1:
        raise ValueError(f"{num_views=} must be >= 1")
    d0, d1 = distance_range_m
    if not 0 < d0 <= d1:
        raise ValueError(f"{distance_range_m=} must satisfy 0 < min <= max (metres)")
    e0, e1 = elevation_range_deg
    if not -90 < e0 <= e1 < 90:
        raise ValueError(f"{elevation_range_deg=} must satisfy -90 < min <= max < 90 degrees "
                         "(straight down is degenerate with a +z up vector)")
    if not target_jitter_m >= 0:
        raise ValueError(f"{target_jitter_m=} must be >= 0")
    p_MT = np.asarray(p_MT, dtype=np.float64).reshape(3)
    poses = []
    for _ in range(num_views):
        azimuth = rng.uniform(0.0, 2 * np.pi)
        elevation = np.radians(rng.uniform(e0, e1))
        distance = rng.uniform(d0, d1)
        target = p_MT + target_jitter_m * rng.standard_normal(3)
        direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                              np.sin(elevation)])
        poses.append(look_at(target + distance * direction, target, up_W=(0.0, 0.0, 1.0)).GetAsMatrix4())
    return poses


def render_view(vertices_M, faces, X_MC, rng: np.random.Generator, num_points: int = 2048,
                method: SamplingMethod = "fps", noise: DepthNoise | None = None,
                camera: CameraModel = AZURE_KINECT_NFOV, min_visible_points: int = 64) -> View:
    """Render the object from X_MC and return its visible cloud in O, resampled to num_points.

    Steps: depth image (perception.render) -> optional noise -> back-projection to C with the camera
    model -> O at the centroid, axes parallel to C -> resample (perception.sampling; with
    replacement when fewer than num_points are visible). Raises ValueError when fewer than
    min_visible_points pixels see the object.
    """
    X_MC = as_matrix(X_MC)
    depth = render_depth(vertices_M, faces, X_MC, camera)
    depth = apply_depth_noise(depth, noise, rng)
    p_CP = camera.depth_to_points_C(depth)
    if len(p_CP) < min_visible_points:
        raise ValueError(f"object not visible from this camera pose: {len(p_CP)} valid depth pixels, "
                         f"need at least {min_visible_points}; check X_MC (camera position "
                         f"{np.round(X_MC[:3, 3], 3).tolist()} in M) and the depth range "
                         f"[{camera.min_depth_m}, {camera.max_depth_m}] m")
    p_CO = p_CP.mean(axis=0)
    X_CO = np.eye(4)
    X_CO[:3, 3] = p_CO
    p_OP = resample(p_CP - p_CO, num_points, method=method, rng=rng)
    return View(p_OP=p_OP.astype(np.float32), X_MO=X_MC @ X_CO, X_MC=X_MC, num_visible=len(p_CP))


def render_views(vertices_M, faces, num_views: int = 10, seed: int = 0,
                 pose_options: dict | None = None, **render_options) -> list[View]:
    """num_views views of one object from poses sampled by seed (deterministic).

    pose_options go to sample_camera_poses (distance_range_m, elevation_range_deg, ...), render_options
    to render_view (num_points, method, noise, camera, ...). View k uses its own generator derived from
    (seed, k), so its noise and resampling do not depend on the other views.
    """
    poses = sample_camera_poses(num_views, np.random.default_rng([seed, 0]), **(pose_options or {}))
    return [render_view(vertices_M, faces, X_MC, np.random.default_rng([seed, 1, k]), **render_options)
            for k, X_MC in enumerate(poses)]

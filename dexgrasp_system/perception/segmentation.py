"""Segmentation of a station point cloud in W into the object cloud in O.

Steps: drop non-finite points -> crop to a workspace box in W -> fit the table plane with open3d's
RANSAC and drop its inliers and everything below it -> cluster the rest with DBSCAN -> choose the
object cluster (the largest, or the nearest to a hint point) -> express it in O -> resample.

Frames: W world (+z up, the table top is z = 0), C the camera's optical frame, O the observation
frame: origin at the centroid of the segmented object points, axes parallel to C (R_WO = R_WC), as
for the training views (perception.views). So p_OP = R_CW (p_WP - p_WO).

Every failure raises `SegmentationError` (a ValueError) with a message that says what happened.
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import yaml

from dexgrasp_system import paths
from dexgrasp_system.perception.sampling import SamplingMethod, resample
from dexgrasp_system.transforms import as_matrix

DEFAULT_PERCEPTION_CONFIG = paths.STATIONS_DIR / "perception.yaml"


class SegmentationError(ValueError):
    """The object could not be segmented from the cloud; the message says why."""


@dc.dataclass(frozen=True)
class SegmentationConfig:
    """Every field is documented, with its units, in ``stations/perception.yaml``."""

    crop_min_W: tuple[float, float, float]  # workspace box corner in W, m
    crop_max_W: tuple[float, float, float]  # workspace box corner in W, m
    plane_distance_threshold_m: float  # RANSAC inlier distance, m
    plane_ransac_n: int  # points per RANSAC hypothesis
    plane_num_iterations: int  # RANSAC iterations
    plane_max_tilt_deg: float  # max angle between the plane normal and +z of W, degrees
    plane_min_inliers: int  # fewer: no table plane found
    table_z_W: float  # expected table height in W, m
    table_z_tolerance_m: float  # allowed error of the fitted plane's height, m
    dbscan_eps_m: float  # DBSCAN neighbourhood radius, m
    dbscan_min_points: int  # DBSCAN core-point neighbours
    min_object_points: int  # smallest cluster that counts as an object
    ambiguity_ratio: float  # in (0, 1]: second/largest cluster size at or above this is ambiguous
    num_points: int  # output cloud size
    sampling_method: SamplingMethod = "fps"
    random_seed: int = 0  # of the RNG when none is passed in
    robot_margin_m: float = 0.015  # the station's self-filter: points this near the robot's shapes are its own, m

    def __post_init__(self):
        for name in ("crop_min_W", "crop_max_W"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not np.all(np.isfinite(v)):
                raise ValueError(f"SegmentationConfig.{name}={getattr(self, name)!r} must be 3 finite numbers (m)")
            object.__setattr__(self, name, v)
        if not np.all(np.array(self.crop_min_W) < np.array(self.crop_max_W)):
            raise ValueError(f"SegmentationConfig: need {self.crop_min_W=} < {self.crop_max_W=} on every axis")
        for name in ("plane_distance_threshold_m", "table_z_tolerance_m", "dbscan_eps_m"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"SegmentationConfig.{name}={getattr(self, name)!r} must be > 0")
        for name, low in (("plane_ransac_n", 3), ("plane_num_iterations", 1), ("plane_min_inliers", 3),
                          ("dbscan_min_points", 1), ("min_object_points", 1), ("num_points", 1)):
            value = getattr(self, name)
            if int(value) != value or value < low:
                raise ValueError(f"SegmentationConfig.{name}={value!r} must be an integer >= {low}")
        if not 0 < self.plane_max_tilt_deg < 90:
            raise ValueError(f"SegmentationConfig.{self.plane_max_tilt_deg=} must lie in (0, 90) degrees")
        if not 0 < self.ambiguity_ratio <= 1:
            raise ValueError(f"SegmentationConfig.{self.ambiguity_ratio=} must lie in (0, 1]")
        if self.sampling_method not in ("fps", "random"):
            raise ValueError(f"SegmentationConfig.{self.sampling_method=} must be 'fps' or 'random'")
        if not (np.isfinite(self.robot_margin_m) and self.robot_margin_m >= 0):
            raise ValueError(f"SegmentationConfig.{self.robot_margin_m=} must be a finite distance >= 0 (m)")
        if not np.isfinite(self.table_z_W):
            raise ValueError(f"SegmentationConfig.{self.table_z_W=} must be finite (m)")


def load_segmentation_config(path: str | Path = DEFAULT_PERCEPTION_CONFIG) -> SegmentationConfig:
    """Reads and validates a perception config YAML (by default ``stations/perception.yaml``)."""
    path = paths.require_file(path, "perception config")
    raw = yaml.safe_load(Path(path).read_text())
    fields = {f.name for f in dc.fields(SegmentationConfig)}
    required = {f.name for f in dc.fields(SegmentationConfig) if f.default is dc.MISSING}
    got = set(raw) if isinstance(raw, dict) else set()
    if not isinstance(raw, dict) or not required <= got or not got <= fields:
        raise ValueError(f"'{path}' must set the SegmentationConfig fields; missing {sorted(required - got)}, "
                         f"unknown {sorted(got - fields)}")
    return SegmentationConfig(**raw)


@dc.dataclass(frozen=True)
class ObjectCloud:
    """The segmented object, ready for the grasp planner."""

    p_OP: np.ndarray  # (num_points_out, 3) float32, m: the resampled object cloud in O
    X_WO: np.ndarray  # (4, 4): pose of O in W; R_WO = R_WC, p_WO = centroid of the object points
    num_points: int  # object points before resampling (their mean is p_WO)
    cluster_sizes: tuple[int, ...]  # sizes of all DBSCAN clusters above the table, largest first
    plane_W: tuple[float, float, float, float]  # table plane [a, b, c, d] in W, a x + b y + c z + d = 0, c > 0
    num_table_inliers: int  # RANSAC inliers of the table plane
    num_in_workspace: int  # finite points inside the crop box

    @property
    def X_WO_rigid(self):
        """X_WO as a Drake RigidTransform."""
        from pydrake.math import RigidTransform

        return RigidTransform(self.X_WO)


def _o3d_cloud(p):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(p, dtype=np.float64)))


def crop_to_workspace(p_WP: np.ndarray, config: SegmentationConfig) -> np.ndarray:
    """The finite points of p_WP (N, 3), in W, that lie inside the workspace box."""
    p_WP = np.asarray(p_WP, dtype=np.float64)
    if p_WP.ndim != 2 or p_WP.shape[1] != 3:
        raise ValueError(f"the point cloud must have shape (N, 3) in W, got {p_WP.shape}")
    p_WP = p_WP[np.isfinite(p_WP).all(axis=1)]
    inside = np.all((p_WP >= config.crop_min_W) & (p_WP <= config.crop_max_W), axis=1)
    return p_WP[inside]


def fit_table_plane(p_WP: np.ndarray, config: SegmentationConfig, seed: int) -> tuple[np.ndarray, int]:
    """The table plane [a, b, c, d] in W (unit normal, c > 0) and its number of RANSAC inliers.

    Raises SegmentationError when no plane has enough inliers, or the best one is not the table (tilted
    more than plane_max_tilt_deg, or away from table_z_W). ``seed`` seeds open3d's global RNG, which
    its RANSAC draws from, so a result is reproducible.
    """
    import open3d as o3d

    if len(p_WP) < config.plane_min_inliers:
        raise SegmentationError(f"no table plane found: only {len(p_WP)} points in the workspace, need at least "
                                f"plane_min_inliers={config.plane_min_inliers}; is the table in view?")
    o3d.utility.random.seed(int(seed))
    plane, inliers = _o3d_cloud(p_WP).segment_plane(config.plane_distance_threshold_m, config.plane_ransac_n,
                                                    config.plane_num_iterations)
    plane = np.asarray(plane, dtype=np.float64)
    plane = plane / np.linalg.norm(plane[:3])
    if plane[2] < 0:
        plane = -plane
    if len(inliers) < config.plane_min_inliers:
        raise SegmentationError(f"no table plane found: the best plane has {len(inliers)} inliers within "
                                f"{config.plane_distance_threshold_m} m, need plane_min_inliers="
                                f"{config.plane_min_inliers}")
    tilt_deg = np.degrees(np.arccos(np.clip(plane[2], -1.0, 1.0)))
    if tilt_deg > config.plane_max_tilt_deg:
        raise SegmentationError(f"no table plane found: the dominant plane's normal {np.round(plane[:3], 3).tolist()} "
                                f"is {tilt_deg:.1f} degrees from +z of W (max {config.plane_max_tilt_deg}); "
                                "check the camera pose X_WC and the crop box")
    x_c, y_c = (np.array(config.crop_min_W[:2]) + config.crop_max_W[:2]) / 2
    z_plane = -(plane[0] * x_c + plane[1] * y_c + plane[3]) / plane[2]
    if abs(z_plane - config.table_z_W) > config.table_z_tolerance_m:
        raise SegmentationError(f"no table plane found: the dominant horizontal plane lies at z = {z_plane:.3f} m in "
                                f"W, expected the table at {config.table_z_W} +- {config.table_z_tolerance_m} m; "
                                "check the camera calibration X_WC or the crop box")
    return plane, len(inliers)


def cluster_points(p_WP: np.ndarray, config: SegmentationConfig) -> np.ndarray:
    """DBSCAN labels (N,) of p_WP: 0, 1, ... per cluster, -1 for noise."""
    if len(p_WP) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(_o3d_cloud(p_WP).cluster_dbscan(config.dbscan_eps_m, config.dbscan_min_points), dtype=np.int64)


def choose_cluster(p_WP: np.ndarray, labels: np.ndarray, config: SegmentationConfig,
                   hint_p_W=None) -> tuple[np.ndarray, tuple[int, ...]]:
    """The points of the object cluster, and all cluster sizes (largest first).

    Candidates are the clusters with at least min_object_points points. With a hint point p_W (3,),
    the candidate whose centroid is nearest to it wins; without one, the largest wins, unless the
    second-largest has at least ambiguity_ratio of its points (then SegmentationError: pass a hint).
    """
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    order = np.argsort(-counts, kind="stable")
    ids, counts = ids[order], counts[order]
    sizes = tuple(int(c) for c in counts)
    candidates = ids[counts >= config.min_object_points]
    if len(candidates) == 0:
        largest = sizes[0] if sizes else 0
        raise SegmentationError(f"object not visible: {len(p_WP)} points above the table, largest cluster has "
                                f"{largest} points, need min_object_points={config.min_object_points}")
    if hint_p_W is not None:
        hint_p_W = np.asarray(hint_p_W, dtype=np.float64).reshape(3)
        distances = [np.linalg.norm(p_WP[labels == i].mean(axis=0) - hint_p_W) for i in candidates]
        chosen = candidates[int(np.argmin(distances))]
    else:
        if len(candidates) > 1 and counts[1] >= config.ambiguity_ratio * counts[0]:
            centroids = [np.round(p_WP[labels == i].mean(axis=0), 3).tolist() for i in candidates[:2]]
            raise SegmentationError(f"ambiguous object: the two largest clusters have {counts[0]} and {counts[1]} "
                                    f"points (ratio >= ambiguity_ratio={config.ambiguity_ratio}), centroids "
                                    f"{centroids[0]} and {centroids[1]} m in W; pass a hint point near the object")
        chosen = candidates[0]
    return p_WP[labels == chosen], sizes


def segment_object(p_WP, X_WC, config: SegmentationConfig, rng: np.random.Generator,
                   hint_p_W=None) -> ObjectCloud:
    """The object cloud in O from a station cloud p_WP (N, 3) in W (NaN rows allowed, as for invalid pixels).

    X_WC (RigidTransform or 4x4) is the camera pose; it fixes the axes of O (R_WO = R_WC). hint_p_W
    (3,), optional, picks the cluster nearest to it. rng seeds RANSAC and the resampling.
    Raises SegmentationError when there are no points in the workspace, no table plane, no object
    cluster (or too few points), or two similar clusters and no hint.
    """
    if rng is None:
        raise ValueError("pass a numpy Generator as rng (e.g. np.random.default_rng(0)) for reproducible results")
    X_WC = as_matrix(X_WC)
    p_WP = crop_to_workspace(p_WP, config)
    if len(p_WP) == 0:
        raise SegmentationError(f"no points in the workspace box {list(config.crop_min_W)} .. "
                                f"{list(config.crop_max_W)} m in W (empty or all-invalid cloud, or the camera "
                                "does not see the workspace)")
    num_in_workspace = len(p_WP)
    plane, num_inliers = fit_table_plane(p_WP, config, seed=int(rng.integers(2**31 - 1)))
    height = p_WP @ plane[:3] + plane[3]  # signed distance above the table, m
    above = p_WP[height > config.plane_distance_threshold_m]
    labels = cluster_points(above, config)
    p_WP_object, sizes = choose_cluster(above, labels, config, hint_p_W)

    R_WC = X_WC[:3, :3]
    p_WO = p_WP_object.mean(axis=0)
    p_OP = (p_WP_object - p_WO) @ R_WC  # rows: R_CW (p_WP - p_WO), as R_WO = R_WC
    X_WO = np.eye(4)
    X_WO[:3, :3], X_WO[:3, 3] = R_WC, p_WO
    p_OP = resample(p_OP, config.num_points, method=config.sampling_method, rng=rng)
    return ObjectCloud(p_OP=p_OP.astype(np.float32), X_WO=X_WO, num_points=len(p_WP_object), cluster_sizes=sizes,
                       plane_W=tuple(float(x) for x in plane),
                       num_table_inliers=num_inliers, num_in_workspace=num_in_workspace)

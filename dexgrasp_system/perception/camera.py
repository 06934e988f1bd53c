"""One camera model, shared by the station's Drake RgbdSensor and the offline renderers.

Frame C is the camera's optical frame: +z forward, +x right, +y down (Drake's convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix


@dataclass(frozen=True)
class CameraModel:
    """A pinhole depth camera. Focal lengths and centre in pixels, range in metres."""

    width: int
    height: int
    fov_x_deg: float
    fov_y_deg: float
    min_depth_m: float
    max_depth_m: float

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"{self.width=} and {self.height=} must be > 0")
        if not (0 < self.fov_x_deg < 180 and 0 < self.fov_y_deg < 180):
            raise ValueError(f"fields of view must lie in (0, 180) degrees: {self.fov_x_deg=}, {self.fov_y_deg=}")
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ValueError(f"need 0 < {self.min_depth_m=} < {self.max_depth_m=}")

    @property
    def fx(self) -> float:
        return self.width / 2 / math.tan(math.radians(self.fov_x_deg) / 2)

    @property
    def fy(self) -> float:
        return self.height / 2 / math.tan(math.radians(self.fov_y_deg) / 2)

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2

    def intrinsic_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def drake_camera_info(self):
        """CameraInfo for back-projection (e.g. Drake's DepthImageToPointCloud), which, like
        `depth_to_points_C`, puts the centre of pixel (u, v) at the integer coordinates (u, v)."""
        from pydrake.systems.sensors import CameraInfo

        return CameraInfo(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def drake_render_camera_info(self):
        """CameraInfo for Drake's renderers, so that the images they make follow this model.

        RenderEngineVtk (Drake 1.51) casts pixel (u, v) through ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy):
        it measures the principal point from the image's corner, not from the first pixel's centre.
        Shifting it by half a pixel makes the rendered pixel (u, v) look along ((u - cx) / fx, ...), the
        ray that `depth_to_points_C` and perception.render assume. tests/test_perception.py checks this.
        """
        from pydrake.systems.sensors import CameraInfo

        return CameraInfo(self.width, self.height, self.fx, self.fy, self.cx + 0.5, self.cy + 0.5)

    def drake_depth_camera(self, renderer_name: str = "vtk"):
        """A DepthRenderCamera with these intrinsics; its sensor body frame is C."""
        from pydrake.geometry import ClippingRange, DepthRange, DepthRenderCamera, RenderCameraCore

        core = RenderCameraCore(renderer_name, self.drake_render_camera_info(),
                                ClippingRange(0.05, self.max_depth_m + 1.0), RigidTransform())
        return DepthRenderCamera(core, DepthRange(self.min_depth_m, self.max_depth_m))

    def depth_to_points_C(self, depth: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres -> p_CP (N, 3) for the valid pixels (finite, within range)."""
        depth = np.asarray(depth, dtype=np.float64).reshape(self.height, self.width)
        v, u = np.nonzero(np.isfinite(depth) & (depth >= self.min_depth_m) & (depth <= self.max_depth_m))
        z = depth[v, u]
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=1)


# Azure Kinect depth, NFOV unbinned (shared/FACTS.md section 3).
AZURE_KINECT_NFOV = CameraModel(width=640, height=576, fov_x_deg=75.0, fov_y_deg=65.0,
                                min_depth_m=0.5, max_depth_m=3.86)


def look_at(p_WC, p_WT, up_W=(0.0, 0.0, 1.0)) -> RigidTransform:
    """X_WC for a camera at p_WC whose optical axis (+z of C) points at the target p_WT."""
    p_WC, p_WT, up = (np.asarray(v, dtype=np.float64) for v in (p_WC, p_WT, up_W))
    z = p_WT - p_WC
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("camera position and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # image right
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("camera looks along the up vector; choose another up_W")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down
    return RigidTransform(RotationMatrix(np.stack([x, y, z], axis=1)), p_WC)

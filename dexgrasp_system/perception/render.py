"""Offline depth rendering of meshes with open3d's ray-casting scene.

This is the fast path used to make partial views for the dataset; the station uses Drake's
RgbdSensor. Both follow the one `CameraModel`, and tests/test_perception.py checks that they agree
to well under a millimetre.

Depth is the z coordinate of the hit point in the camera frame C (+z forward, +x right, +y down),
not the length of the ray, the same as Drake's depth images. Pixel (u, v) is the ray through
((u - cx) / fx, (v - cy) / fy, 1) in C, the inverse of `CameraModel.depth_to_points_C`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel
from dexgrasp_system.transforms import as_matrix


@functools.lru_cache(maxsize=8)
def pixel_rays_C(camera: CameraModel) -> np.ndarray:
    """Ray directions d_C (H, W, 3) float32 with unit z, one per pixel centre (integer pixel coordinates).

    Cached per camera (CameraModel is frozen, so hashable); the array is read-only.
    """
    u = np.arange(camera.width, dtype=np.float64)
    v = np.arange(camera.height, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)  # (H, W): uu[v, u] = u
    d_C = np.stack([(uu - camera.cx) / camera.fx, (vv - camera.cy) / camera.fy, np.ones_like(uu)], axis=-1)
    d_C = d_C.astype(np.float32)
    d_C.flags.writeable = False
    return d_C


def _check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ValueError(f"mesh vertices must have shape (V, 3) with V > 0, got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"mesh faces must have shape (F, 3) with F > 0, got {faces.shape}")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh vertices contain NaN or inf")
    if not np.issubdtype(faces.dtype, np.integer) or faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"mesh faces must be integer indices in [0, {len(vertices)})")
    return vertices, faces.astype(np.uint32)


def render_depth(vertices_M, faces, X_MC, camera: CameraModel = AZURE_KINECT_NFOV,
                 extra_meshes: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> np.ndarray:
    """Render a depth image of a mesh seen from a camera at X_MC.

    Args:
        vertices_M: (V, 3) mesh vertices in the mesh frame M, metres.
        faces: (F, 3) triangle vertex indices.
        X_MC: pose of the camera frame C in M (4x4 array or RigidTransform).
        camera: intrinsics and depth range.
        extra_meshes: further (vertices_M, faces) pairs in the same frame M that occlude and are seen
            (e.g. a table plane). They are rendered like the object; segmentation is up to the caller.

    Returns:
        depth (H, W) float32, metres: z of the first hit in C; NaN where the ray hits nothing or the
        depth lies outside [camera.min_depth_m, camera.max_depth_m].
    """
    import open3d as o3d

    X_MC = as_matrix(X_MC)
    meshes = [_check_mesh(v, f) for v, f in [(vertices_M, faces), *extra_meshes]]
    scene = o3d.t.geometry.RaycastingScene()
    for v, f in meshes:
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))

    R_MC, p_MC = X_MC[:3, :3], X_MC[:3, 3]
    rows, cols = _image_window(np.concatenate([v for v, _ in meshes]), R_MC, p_MC, camera)
    depth = np.full((camera.height, camera.width), np.nan, dtype=np.float32)
    if rows.start >= rows.stop or cols.start >= cols.stop:
        return depth
    d_C = pixel_rays_C(camera)[rows, cols]
    x_C, y_C = d_C[..., 0].ravel(), d_C[..., 1].ravel()
    rays = np.empty((len(x_C), 6), dtype=np.float32)  # [p_MC, d_M] per pixel
    rays[:, :3] = p_MC
    # d_M = R_MC d_C with d_C = (x, y, 1), column by column: numpy's (N,3)@(3,3) is ~30x slower here.
    for j in range(3):
        d_M_j = rays[:, 3 + j]
        np.multiply(x_C, np.float32(R_MC[j, 0]), out=d_M_j)
        d_M_j += y_C * np.float32(R_MC[j, 1])
        d_M_j += np.float32(R_MC[j, 2])
    # With unit-z directions, open3d's t_hit (in units of the direction's length) is the depth z in C.
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    window = t_hit.reshape(rows.stop - rows.start, cols.stop - cols.start)
    window[~np.isfinite(window) | (window < camera.min_depth_m) | (window > camera.max_depth_m)] = np.nan
    depth[rows, cols] = window
    return depth


def _image_window(vertices_M: np.ndarray, R_MC: np.ndarray, p_MC: np.ndarray,
                  camera: CameraModel) -> tuple[slice, slice]:
    """Rows and columns of the image that can see the meshes: the box around their projected vertices.

    Only rays inside it are cast, which makes a small object ~20x cheaper than the whole image. If any
    vertex is behind (or nearly at) the camera plane the projection is unbounded, so use the full image.
    """
    p_CV = (vertices_M - p_MC) @ R_MC
    full = slice(0, camera.height), slice(0, camera.width)
    if np.any(p_CV[:, 2] < 1e-3):
        return full
    u = camera.cx + camera.fx * p_CV[:, 0] / p_CV[:, 2]
    v = camera.cy + camera.fy * p_CV[:, 1] / p_CV[:, 2]
    # One pixel of margin covers rounding; triangles project inside their vertices' convex hull.
    u0, u1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, camera.width)
    v0, v1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, camera.height)
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))

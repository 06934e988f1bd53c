"""A Kinect-like noise model for rendered depth images (optional; off means the clean render).

Three effects, each seen on time-of-flight cameras such as the Azure Kinect:
- range-dependent Gaussian noise on every valid pixel, sigma(z) = a + b (z - z0)^2;
- edge dropout: pixels at depth discontinuities (silhouettes, occlusion boundaries, grazing
  surfaces) are lost with some probability;
- flying pixels: other edge pixels get a depth between the foreground and the background, as when
  one pixel's footprint straddles the edge.
The defaults give sigma = 2 mm at 1 m (shared/FACTS.md section 3: "a few millimetres at 1 m").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of the depth noise model. Depths in metres, probabilities in [0, 1]."""

    enabled: bool = True
    sigma_min_m: float = 0.0015  # a: the noise standard deviation at the reference depth z0
    sigma_quadratic_m_per_m2: float = 0.002  # b: growth of sigma with (z - z0)^2; 2 mm at 1 m, 14 mm at 3 m
    sigma_reference_depth_m: float = 0.5  # z0: depth of the smallest noise (the Kinect's near range)
    edge_jump_m: float = 0.02  # a pixel is at an edge if depths in its 3x3 neighbourhood differ by more
    edge_dropout_prob: float = 0.5  # chance that an edge pixel is lost (set to NaN)
    flying_pixel_prob: float = 0.1  # chance that an edge pixel (not dropped) becomes a flying pixel
    flying_pixel_max_behind_m: float = 0.05  # at a silhouette against nothing: how far behind it may fly

    def __post_init__(self):
        for name in ("sigma_min_m", "sigma_quadratic_m_per_m2", "sigma_reference_depth_m", "edge_jump_m",
                     "flying_pixel_max_behind_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DepthNoise.{name}={getattr(self, name)} must be >= 0")
        for name in ("edge_dropout_prob", "flying_pixel_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"DepthNoise.{name}={getattr(self, name)} must lie in [0, 1]")
        if self.edge_dropout_prob + self.flying_pixel_prob > 1:
            raise ValueError(f"{self.edge_dropout_prob=} + {self.flying_pixel_prob=} must be <= 1")

    def sigma(self, z) -> np.ndarray:
        """Standard deviation (m) of the Gaussian depth noise at depth z (m)."""
        z = np.asarray(z, dtype=np.float64)
        return self.sigma_min_m + self.sigma_quadratic_m_per_m2 * (z - self.sigma_reference_depth_m) ** 2


def _near_far(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest and farthest valid depth in each pixel's 3x3 neighbourhood (+inf / -inf if none)."""
    from scipy import ndimage

    valid = np.isfinite(depth)
    near = ndimage.minimum_filter(np.where(valid, depth, np.inf), size=3, mode="nearest")
    far = ndimage.maximum_filter(np.where(valid, depth, -np.inf), size=3, mode="nearest")
    return near, far


def edge_mask(depth: np.ndarray, jump_m: float) -> np.ndarray:
    """Valid pixels at a depth discontinuity: a NaN 8-neighbour, or 3x3 depths spanning more than jump_m."""
    from scipy import ndimage

    valid = np.isfinite(depth)
    near, far = _near_far(depth)
    touches_invalid = ndimage.minimum_filter(valid.view(np.uint8), size=3, mode="nearest") == 0
    span = np.zeros_like(depth)
    span[valid] = far[valid] - near[valid]  # finite wherever the pixel itself is valid
    return valid & (touches_invalid | (span > jump_m))


def apply_depth_noise(depth: np.ndarray, noise: DepthNoise | None, rng: np.random.Generator) -> np.ndarray:
    """A noisy copy of a depth image (H, W) in metres, NaN = no return. None or disabled: a plain copy.

    Edges are found on the clean image. Each edge pixel is dropped with edge_dropout_prob, or else
    becomes a flying pixel with flying_pixel_prob: its depth is drawn uniformly between the nearest
    and farthest valid depth of its 3x3 neighbourhood, or up to flying_pixel_max_behind_m behind the
    nearest when the neighbourhood has no background (a silhouette against empty space). All other
    valid pixels get Gaussian noise of standard deviation sigma(z). Callers re-apply the camera's
    depth range (CameraModel.depth_to_points_C does).
    """
    depth = np.array(depth, dtype=np.float32, copy=True)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image, got shape {depth.shape}")
    if noise is None or not noise.enabled:
        return depth
    valid = np.isfinite(depth)
    if not valid.any():
        return depth
    # Work on the box around the valid pixels (plus a margin for the 3x3 filters): objects are small.
    rows, cols = np.nonzero(valid.any(axis=1))[0], np.nonzero(valid.any(axis=0))[0]
    win = (slice(max(rows[0] - 2, 0), rows[-1] + 3), slice(max(cols[0] - 2, 0), cols[-1] + 3))
    d = depth[win]
    ok = np.isfinite(d)
    edges = edge_mask(d, noise.edge_jump_m)

    u = rng.random(d.shape)
    drop = edges & (u < noise.edge_dropout_prob)
    fly = edges & ~drop & (u < noise.edge_dropout_prob + noise.flying_pixel_prob)
    out = d + (rng.standard_normal(d.shape) * noise.sigma(np.where(ok, d, 0.0))).astype(np.float32)

    t = rng.random(d.shape)
    near, far = (a[fly] for a in _near_far(d))  # finite: flying pixels are valid pixels
    no_background = far - near <= noise.edge_jump_m
    far = np.where(no_background, near + noise.flying_pixel_max_behind_m, far)
    out[fly] = near + t[fly] * (far - near)
    out[drop] = np.nan
    out[~ok] = np.nan
    depth[win] = out
    return depth

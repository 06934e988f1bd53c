"""Resampling point clouds to a fixed size: farthest-point sampling (FPS) or uniform random.

Shapes: N input points, n output points. Points are (N, 3) in whatever frame the caller uses; the
frame is unchanged (a cloud p_OP stays in O).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

SamplingMethod = Literal["fps", "random"]


def check_points(points, name: str = "points") -> np.ndarray:
    """The cloud as a float64 (N, 3) array with N > 0 and finite entries, or a ValueError saying why not."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {points.shape}")
    if len(points) == 0:
        raise ValueError(f"{name} is empty: nothing to sample (is the object visible?)")
    if not np.issubdtype(points.dtype, np.number) or np.issubdtype(points.dtype, np.complexfloating):
        raise ValueError(f"{name} must be real numbers, got dtype {points.dtype}")
    points = points.astype(np.float64, copy=False)
    if not np.all(np.isfinite(points)):
        bad = int(np.count_nonzero(~np.isfinite(points).all(axis=1)))
        raise ValueError(f"{name} has {bad} rows with NaN or inf; drop invalid pixels before sampling")
    return points


def farthest_point_indices(points, n: int, start_index: int = 0) -> np.ndarray:
    """Indices (n,) of n points chosen by farthest-point sampling, starting from points[start_index].

    Each next point is the one farthest from all points chosen so far, so the result is deterministic
    given start_index (ties go to the lowest index). Requires 1 <= n <= N; see `resample` for n > N.
    Distances are computed in float32 about the centroid (~0.03 mm resolution for clouds of tens of
    centimetres), with one matrix-vector product per chosen point: 2048 of 30k points in ~60 ms.
    """
    points = check_points(points)
    N = len(points)
    if not 1 <= n <= N:
        raise ValueError(f"farthest-point sampling needs 1 <= {n=} <= number of points {N}")
    if not 0 <= start_index < N:
        raise ValueError(f"{start_index=} must index one of the {N} points")
    x = points - points.mean(axis=0)
    sq = np.einsum("ij,ij->i", x, x)
    # |x_j - x_i|^2 = [-2 x_j, |x_j|^2, 1] . [x_i, 1, |x_i|^2]: one product per step, no temporaries.
    A = np.empty((5, N), dtype=np.float32)
    A[:3], A[3], A[4] = -2 * x.T, sq, 1.0
    B = np.empty((N, 5), dtype=np.float32)
    B[:, :3], B[:, 3], B[:, 4] = x, 1.0, sq
    min_sq = np.full(N, np.inf, dtype=np.float32)  # squared distance to the nearest chosen point
    d_sq = np.empty(N, dtype=np.float32)
    chosen = np.empty(n, dtype=np.int64)
    i = start_index
    for k in range(n):
        chosen[k] = i
        np.dot(B[i], A, out=d_sq)
        np.minimum(min_sq, d_sq, out=min_sq)
        i = int(min_sq.argmax())
    return chosen


def resample(points, n: int = 2048, method: SamplingMethod = "fps",
             rng: np.random.Generator | None = None) -> np.ndarray:
    """A cloud of exactly n points drawn from points (N, 3); same frame, same dtype family (float64).

    method="fps": farthest-point sampling from a random first point (drawn with rng).
    method="random": n distinct points uniformly at random.
    When N < n, all N points are kept and the other n - N are drawn uniformly with replacement
    (duplicates), for either method, so the output always has n rows. The order is shuffled then, so
    the duplicates are not all at the end.

    rng is required for reproducibility: pass np.random.default_rng(seed).
    """
    points = check_points(points)
    if n < 1:
        raise ValueError(f"{n=} must be >= 1")
    if method not in ("fps", "random"):
        raise ValueError(f"{method=} must be 'fps' or 'random'")
    if rng is None:
        raise ValueError("pass a numpy Generator as rng (e.g. np.random.default_rng(0)) so sampling is reproducible")
    N = len(points)
    if N < n:
        idx = np.concatenate([np.arange(N), rng.integers(0, N, size=n - N)])
        return points[rng.permutation(idx)]
    if method == "random":
        return points[rng.choice(N, size=n, replace=False)]
    return points[farthest_point_indices(points, n, start_index=int(rng.integers(N)))]

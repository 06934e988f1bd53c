"""Grasp-set metrics: success rate, penetration depth, and joint-angle diversity.

Shapes: N grasps, J = 16 joints. Angles in radians, limits from the URDF (joint_0..joint_15).
"""

from __future__ import annotations

import numpy as np


def success_rate(success) -> float:
    """Fraction in [0, 1] of successful trials; NaN for an empty set."""
    s = np.asarray(success, dtype=bool)
    return float(s.mean()) if s.size else float("nan")


def mean_max_penetration_cm(penetration_m) -> float:
    """The paper's Table III metric: per grasp the deepest hand point inside the object, averaged, in cm."""
    d = np.asarray(penetration_m, dtype=float)
    if d.ndim != 1 or (d < 0).any() or not np.isfinite(d).all():
        raise ValueError("penetration depths must be a 1-D array of finite values >= 0 (metres)")
    return float(100 * d.mean()) if d.size else float("nan")


def joint_entropy_bits(q, lower, upper, bins: int = 100) -> np.ndarray:
    """Per joint, the entropy (bits) of a ``bins``-bin histogram of its angle over [lower, upper]. -> (J,)

    Angles outside the limits are counted in the edge bins. Maximum log2(bins) for a uniform spread.
    """
    q = np.asarray(q, dtype=float)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if q.ndim != 2 or q.shape[1] != lower.shape[0] or upper.shape != lower.shape:
        raise ValueError(f"q must be (N, J) with J = {lower.shape[0]} limits, got {q.shape}")
    if q.shape[0] == 0:
        return np.full(q.shape[1], np.nan)
    out = np.empty(q.shape[1])
    for j in range(q.shape[1]):
        counts, _ = np.histogram(np.clip(q[:, j], lower[j], upper[j]), bins=bins, range=(lower[j], upper[j]))
        p = counts[counts > 0] / q.shape[0]
        out[j] = float(-(p * np.log2(p)).sum())
    return out


def diversity(q, lower, upper, bins: int = 100) -> tuple[float, float]:
    """(mean, std) over joints of the per-joint entropy, in bits: the paper's diversity figure."""
    h = joint_entropy_bits(q, lower, upper, bins)
    return float(np.mean(h)), float(np.std(h))


def per_object_joint_std(q_by_object) -> float:
    """Mean over objects of the mean over joints of the std of joint angles (radians).

    The spread figure of DexDiffuser's public evaluation code, computed per object, then averaged.
    Objects with fewer than two grasps are skipped.
    """
    stds = [np.asarray(q, float).std(axis=0).mean() for q in q_by_object if len(q) >= 2]
    return float(np.mean(stds)) if stds else float("nan")

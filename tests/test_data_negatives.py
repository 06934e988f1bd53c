"""Jittered negatives and random baseline grasps: validity, statistics, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from dexgrasp_system.data.negatives import (
    JitterConfig,
    RandomGraspConfig,
    jitter_grasps,
    jitter_parents,
    jitter_with,
    joint_limits,
    random_grasps,
)
from dexgrasp_system.grasp import check_grasps, make_grasps, rot6d_to_matrix
from dexgrasp_system.objects import build_object, find_object


def _sources(rng, n):
    lo, hi = joint_limits()
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    R *= np.sign(np.linalg.det(R))[:, None, None]
    q = (lo + hi) / 2 + 0.1 * rng.normal(size=(n, 16))  # mid-range: far from the limits
    return make_grasps(rng.normal(scale=0.1, size=(n, 3)), R, q)


def _orthonormal_rot6d(g):
    a, b = g[:, 3:6], g[:, 6:9]
    return (np.allclose(np.linalg.norm(a, axis=1), 1, atol=1e-9) and np.allclose(np.linalg.norm(b, axis=1), 1,
                                                                                   atol=1e-9)
            and np.allclose((a * b).sum(1), 0, atol=1e-9))


def test_jittered_grasps_are_valid_and_ordered_by_parent(rng):
    g = _sources(rng, 7)
    g[:, 9:] = np.where(rng.random((7, 16)) < 0.5, joint_limits()[0], joint_limits()[1])  # at the limits
    out = jitter_grasps(g, rng, num_per_grasp=3)
    assert out.shape == (21, 25)
    check_grasps(out)
    assert _orthonormal_rot6d(out)
    lo, hi = joint_limits()
    assert np.all(out[:, 9:] >= lo) and np.all(out[:, 9:] <= hi)  # clipped to the URDF limits
    parents = jitter_parents(7, 3)
    assert list(parents[:6]) == [0, 0, 0, 1, 1, 1]
    assert np.all(np.linalg.norm(out[:, :3] - g[parents, :3], axis=1) < 0.1)  # each copy stays by its source


def test_jitter_statistics_match_the_configured_sigmas(rng):
    g = _sources(rng, 4)
    J = 4000
    out = jitter_grasps(g, rng, num_per_grasp=J, sigma_p_m=0.01, sigma_r_rad=0.1, sigma_q_rad=0.05)
    src = g[jitter_parents(4, J)]
    dp = out[:, :3] - src[:, :3]
    assert np.allclose(dp.std(axis=0), 0.01, rtol=0.05) and np.all(np.abs(dp.mean(axis=0)) < 1e-3)
    # R_new = R_delta R  =>  R_delta = R_new R^T, whose angle is |N(0, sigma^2)|: mean sigma sqrt(2/pi).
    R_delta = rot6d_to_matrix(out[:, 3:9]) @ np.swapaxes(rot6d_to_matrix(src[:, 3:9]), 1, 2)
    angle = np.arccos(np.clip((np.trace(R_delta, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert angle.mean() == pytest.approx(0.1 * np.sqrt(2 / np.pi), rel=0.05)
    dq = out[:, 9:] - src[:, 9:]
    assert np.allclose(dq.std(axis=0), 0.05, rtol=0.07)


def test_zero_sigmas_copy_the_source_and_config_validates(rng):
    g = _sources(rng, 3)
    out = jitter_with(g, rng, JitterConfig(num_per_grasp=2, sigma_p_m=0, sigma_r_rad=0, sigma_q_rad=0))
    assert np.allclose(out, np.repeat(g, 2, axis=0), atol=1e-12)
    assert jitter_grasps(g, rng, num_per_grasp=0).shape == (0, 25)
    with pytest.raises(ValueError, match="sigma_p_m"):
        JitterConfig(sigma_p_m=-0.01)
    with pytest.raises(ValueError, match="num_per_grasp"):
        JitterConfig(num_per_grasp=-1)
    with pytest.raises(ValueError, match=r"shape \(B, 25\)"):
        jitter_grasps(np.zeros((3, 24)), rng)


def test_random_grasps_are_valid_near_the_object_and_seeded():
    obj = build_object(find_object("train_box_0000"))
    g = random_grasps(obj.mesh, 20, np.random.default_rng(3))
    check_grasps(g)
    assert _orthonormal_rot6d(g)
    lo, hi = joint_limits()
    assert np.all(g[:, 9:] >= lo) and np.all(g[:, 9:] <= hi)
    assert g[:, 9:].std(axis=0).min() > 0.05  # joints drawn over the range, not a fixed preshape
    assert np.all(np.linalg.norm(g[:, :3], axis=1) < np.linalg.norm(obj.extents_m) / 2 + 0.15)
    assert np.array_equal(g, random_grasps(obj.mesh, 20, np.random.default_rng(3)))
    with pytest.raises(ValueError, match="standoff_range_m"):
        RandomGraspConfig(standoff_range_m=(0.05, 0.01))

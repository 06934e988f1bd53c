"""The 25-D grasp: rot6d, the normaliser, frame changes and files (property-based where it fits)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from dexgrasp_system.grasp import (
    GRASP_DIM,
    GraspNormalizer,
    check_grasps,
    load_grasps,
    make_grasps,
    matrix_to_rot6d,
    rot6d_to_matrix,
    save_grasps,
    split_grasps,
)
from dexgrasp_system.grasp.frames import (
    grasp_poses,
    grasp_to_rigid_transform,
    rigid_transform_to_grasp,
    transform_grasps,
)
from dexgrasp_system.hand import allegro_kinematics

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quat = arrays(np.float64, 4, elements=finite).filter(lambda v: np.linalg.norm(v) > 1e-3)


def rotation_from(qv) -> np.ndarray:
    qv = qv / np.linalg.norm(qv)
    return RotationMatrix(Quaternion(qv)).matrix()


def random_grasps(rng, n):
    kin = allegro_kinematics()
    lo, hi = kin.limits(dtype=torch.float64)
    R = np.stack([rotation_from(rng.normal(size=4)) for _ in range(n)])
    return make_grasps(rng.uniform(-0.2, 0.2, size=(n, 3)), R, rng.uniform(lo.numpy(), hi.numpy(), size=(n, 16)))


@settings(max_examples=200, deadline=None)
@given(quat)
def test_rot6d_round_trip_recovers_any_rotation(qv):
    R = rotation_from(qv)
    assert np.allclose(rot6d_to_matrix(matrix_to_rot6d(R[None]))[0], R, atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 6, elements=finite))
def test_gram_schmidt_gives_proper_rotations_or_a_clear_error(r6):
    try:
        R = rot6d_to_matrix(r6[None])[0]
    except ValueError as e:
        assert "degenerate" in str(e)
        return
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R[:, 0], r6[:3] / np.linalg.norm(r6[:3]))  # the first column keeps its direction


@settings(max_examples=100, deadline=None)
@given(quat, quat, arrays(np.float64, 3, elements=st.floats(-1, 1)), arrays(np.float64, 3, elements=st.floats(-1, 1)))
def test_frame_change_matches_drake_and_inverts(qa, qb, pa, pb):
    X_AB = RigidTransform(RotationMatrix(rotation_from(qa)), pa)
    X_BH = RigidTransform(RotationMatrix(rotation_from(qb)), pb)
    q = np.linspace(0.1, 0.5, 16)
    g_B = rigid_transform_to_grasp(X_BH, q)[None]
    g_A = transform_grasps(X_AB, g_B)
    assert grasp_to_rigid_transform(g_A[0]).IsNearlyEqualTo(X_AB.multiply(X_BH), 1e-9)
    assert np.allclose(g_A[0, 9:], q)
    assert np.allclose(transform_grasps(X_AB.inverse(), g_A), g_B, atol=1e-9)


def test_normalizer_maps_limits_to_unit_box_and_round_trips(rng):
    kin = allegro_kinematics()
    norm = GraspNormalizer.from_kinematics(kin)
    g = torch.as_tensor(random_grasps(rng, 64))
    x = norm.normalize(g)
    assert x[:, 9:].abs().max() <= 1.0 and x[:, :3].abs().max() <= 1.0
    assert torch.allclose(norm.denormalize(x), g, atol=1e-12)
    lo, hi = kin.limits(dtype=torch.float64)
    edges = torch.cat([torch.zeros(2, 9), torch.stack([lo, hi])], dim=1).double()
    assert torch.allclose(norm.normalize(edges)[:, 9:], torch.tensor([[-1.0], [1.0]]).double().expand(2, 16))
    again = GraspNormalizer.from_state_dict(norm.state_dict())
    assert np.array_equal(again.q_lower, norm.q_lower) and again.translation_scale == norm.translation_scale
    with pytest.raises(ValueError, match="lacks normaliser entry"):
        GraspNormalizer.from_state_dict({})
    with pytest.raises(ValueError, match="upper joint limit must exceed"):
        GraspNormalizer(norm.q_upper, norm.q_lower)


def test_split_and_make_are_inverse(rng):
    g = random_grasps(rng, 10)
    p, R, q = split_grasps(g)
    assert np.allclose(make_grasps(p, R, q), g)
    assert np.allclose(grasp_poses(g)[:, :3, :3], R)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((3, 24)), r"shape \(B, 25\)"),
    (np.zeros(25), r"shape \(B, 25\)"),
    (np.full((2, 25), np.nan), "NaN"),
    (np.zeros((2, 25)), "degenerate rot6d"),
    (np.array([[0, 0, 0, 1, 0, 0, 2, 0, 0] + [0] * 16]), "degenerate rot6d"),  # parallel columns
])
def test_bad_grasps_raise_value_errors(bad, message):
    with pytest.raises(ValueError, match=message):
        check_grasps(bad)


def test_non_rotation_matrix_is_rejected():
    with pytest.raises(ValueError, match="not a proper rotation"):
        matrix_to_rot6d(np.diag([1.0, 1.0, -1.0])[None])


def test_save_load_round_trip_and_bad_files(tmp_path, rng):
    g = random_grasps(rng, 20).astype(np.float32)
    path = save_grasps(tmp_path / "g.npz", g, frame="M", metadata={"object": "box_0"})
    g2, frame, meta = load_grasps(path)
    assert np.array_equal(g2, g) and g2.dtype == np.float32 and frame == "M" and meta["object"] == "box_0"
    assert g2.shape[1] == GRASP_DIM
    # A failed save (bad input) leaves the file that was already written untouched.
    before = path.read_bytes()
    bad = g.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        save_grasps(path, bad, frame="M")
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]
    with pytest.raises(ValueError, match="monogram"):
        save_grasps(tmp_path / "h.npz", g, frame="object")
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(before[: len(before) // 2])
    with pytest.raises(ValueError, match="corrupt or truncated"):
        load_grasps(truncated)
    with pytest.raises(FileNotFoundError):
        load_grasps(tmp_path / "missing.npz")

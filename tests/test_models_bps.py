"""BPS encoder: against a brute-force numpy reference, determinism, and input errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexgrasp_system.models.bps import BpsBasis, nearest_distances_cdist, nearest_distances_kdtree, sample_ball


def test_basis_is_uniform_in_the_ball_and_seeded():
    b = BpsBasis.make(num_points=2000, radius=0.2, seed=0)
    r = b.b_OB.norm(dim=1).numpy()
    assert b.b_OB.shape == (2000, 3) and b.b_OB.dtype == torch.float32
    assert r.max() <= 0.2
    # Uniform in volume: P(|b| < r/2) = 1/8.
    assert abs(np.mean(r < 0.1) - 0.125) < 0.03
    assert torch.equal(b.b_OB, BpsBasis.make(2000, 0.2, 0).b_OB)
    assert not torch.equal(b.b_OB, BpsBasis.make(2000, 0.2, 1).b_OB)
    np.testing.assert_allclose(b.b_OB.numpy(), sample_ball(2000, 0.2, 0), atol=1e-7)


def test_encode_matches_brute_force_numpy():
    b = BpsBasis.make(num_points=300, radius=0.2, seed=3)
    rng = np.random.default_rng(0)
    clouds = rng.normal(scale=0.05, size=(2, 100, 3)).astype(np.float32)
    got = b.encode(clouds).numpy()
    basis = b.b_OB.numpy().astype(np.float64)
    ref = np.linalg.norm(basis[None, :, None] - clouds[:, None].astype(np.float64), axis=-1).min(-1)
    assert got.shape == (2, 300)
    np.testing.assert_allclose(got, ref, atol=1e-6)
    np.testing.assert_array_equal(b.encode(clouds[0]).numpy(), got[:1])


@pytest.mark.parametrize("cloud, match", [
    (np.full((100, 3), np.nan, np.float32), "NaN"),
    (np.zeros((10, 3), np.float32), "at least 64"),
    (np.zeros((100, 2), np.float32), "shape"),
    (np.zeros((100, 3), np.int64), "float"),
    (np.full((100, 3), 0.5, np.float32), "centre it"),
])
def test_bad_clouds_raise(cloud, match):
    with pytest.raises(ValueError, match=match):
        BpsBasis.make(num_points=64).encode(cloud)


def test_state_dict_round_trip():
    b = BpsBasis.make(num_points=128, radius=0.15, seed=7)
    b2 = BpsBasis.from_state_dict(b.state_dict())
    assert torch.equal(b.b_OB, b2.b_OB) and b2.radius == 0.15 and b2.seed == 7
    with pytest.raises(ValueError, match="bps.b_OB"):
        BpsBasis.from_state_dict({})



def test_cdist_path_matches_kdtree_path():
    """The non-CPU path (chunked torch.cdist), checked here on CPU with several chunks."""
    b = BpsBasis.make(num_points=2500, seed=1)
    cloud = torch.randn(2, 80, 3) * 0.05
    torch.testing.assert_close(nearest_distances_cdist(b.b_OB, cloud, chunk=1000),
                               nearest_distances_kdtree(b.b_OB, cloud), rtol=0, atol=1e-6)


@pytest.mark.parametrize("rows, grid", [(15, False), (16, False), (27, True), (8, True)])
def test_distinct_point_check_matches_a_row_wise_reference(rows, grid):
    """The check counts distinct points through per-coordinate uniques first; on clouds where those cannot
    decide (a 3 x 3 x 3 grid has 27 distinct points but 3 values per axis) it must still agree with
    numpy's row-wise unique: at least 16 distinct points pass, fewer are refused."""
    from dexgrasp_system.models.bps import MIN_DISTINCT_POINTS, check_observation_frame

    rng = np.random.default_rng(rows)
    if grid:
        n = round(rows ** (1 / 3))
        axis = np.linspace(-0.03, 0.03, n)
        base = np.stack(np.meshgrid(axis, axis, axis), -1).reshape(-1, 3)
    else:
        base = rng.uniform(-0.03, 0.03, size=(rows, 3))
    cloud = torch.from_numpy(base[rng.integers(0, len(base), 2048)].astype(np.float32))
    cloud[: len(base)] = torch.from_numpy(base.astype(np.float32))  # every base point present
    expected = len(np.unique(cloud.numpy(), axis=0))
    assert expected == len(base)
    if expected >= MIN_DISTINCT_POINTS:
        check_observation_frame(cloud)
    else:
        with pytest.raises(ValueError, match=f"only {expected} distinct points"):
            check_observation_frame(cloud)


def test_kdtree_distances_equal_float64_brute_force_on_a_surface_cloud():
    """The tuned tree (big unbalanced leaves) must stay exact: a cloud on a sphere's cap, the basis around it."""
    b = BpsBasis.make(num_points=1000, radius=0.2, seed=2)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(2048, 3))
    d[:, 2] = np.abs(d[:, 2])
    cloud = (0.04 * d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    got = nearest_distances_kdtree(b.b_OB, torch.from_numpy(cloud)[None]).numpy()[0]
    basis = b.b_OB.numpy().astype(np.float64)
    ref = np.sqrt(((basis[:, None] - cloud[None].astype(np.float64)) ** 2).sum(-1)).min(1).astype(np.float32)
    np.testing.assert_array_equal(got, ref)

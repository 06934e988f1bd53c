"""GraspDataset: clouds in O, grasps in O consistent with M, labels, the cloud cache, torch batching."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexgrasp_system.data import loader
from dexgrasp_system.data.generate import view_poses
from dexgrasp_system.data.loader import GraspDataset, RenderSettings, rigid_inverse
from dexgrasp_system.data.negatives import random_grasps
from dexgrasp_system.data.shards import (
    ENERGY_NAMES,
    LABEL_PROTOCOLS,
    SOURCE_RANDOM,
    SOURCE_SYNTHESISED,
    Shard,
    shard_path,
    write_shard,
)
from dexgrasp_system.grasp.frames import grasp_poses, transform_grasps
from dexgrasp_system.objects import build_object, find_object

NAME, N, V = "train_box_0000", 6, 2


@pytest.fixture
def root(tmp_path, monkeypatch):
    """One real object's shard (random grasps and labels, no simulation) and a private cloud cache."""
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    spec = find_object(NAME)
    obj = build_object(spec)
    rng = np.random.default_rng(0)
    g = random_grasps(obj.mesh, N, rng)
    source = np.array([SOURCE_SYNTHESISED] * 4 + [SOURCE_RANDOM] * 2, np.uint8)
    labels = {"strict": np.array([1, 0, 0, 1, 0, 0], bool), "dexdiffuser": np.array([1, 1, 0, 1, 0, 1], bool)}
    nan6 = np.full((N, 6), np.nan)
    shard = Shard(spec.to_json(), view_poses(obj, V, rng), g, source, np.full(N, -1, np.int32), labels,
                  {P: nan6 for P in LABEL_PROTOCOLS}, {P: nan6 for P in LABEL_PROTOCOLS},
                  {P: np.zeros(N, np.uint8) for P in LABEL_PROTOCOLS}, np.zeros(N),
                  {e: np.zeros(N) for e in ENERGY_NAMES}, {"format_version": 1})
    write_shard(shard_path(tmp_path / "data", "train", NAME), shard)
    return tmp_path


def test_items_are_centred_clouds_and_grasps_in_O(root):
    ds = GraspDataset(root / "data", sets=("train",), protocol="dexdiffuser")
    assert len(ds) == V * N and ds.object_names == [NAME]
    obj = ds.object_grasps(NAME)
    mesh = build_object(obj.spec).mesh
    for index in (0, N + 3):
        p_OP, g_O, label = ds[index]
        _, view, row = ds.locate(index)
        assert p_OP.shape == (2048, 3) and p_OP.dtype == np.float32 and g_O.shape == (25,) and g_O.dtype == np.float32
        # O sits at the centroid of the visible pixels; FPS resampling favours the rim, so the mean of the
        # resampled cloud is off by up to about a tenth of its size.
        assert np.linalg.norm(p_OP.mean(axis=0)) < 0.15 * np.ptp(p_OP, axis=0).max()
        assert label == bool(obj.labels[row])
        _, X_MO = ds.cloud(NAME, view)
        # Back to M: the cloud lies on the object's surface, and the grasp is the stored one.
        p_MP = p_OP @ X_MO[:3, :3].T + X_MO[:3, 3]
        assert np.all(np.abs(p_MP) <= mesh.extents / 2 + 2e-3)
        g_M = transform_grasps(X_MO, g_O[None].astype(np.float64))[0]
        assert np.allclose(grasp_poses(g_M[None]), grasp_poses(obj.grasps_M[row:row + 1].astype(np.float64)),
                           atol=1e-5)
        assert np.allclose(g_M[9:], obj.grasps_M[row, 9:])
        assert np.allclose(ds.grasps_in_O(NAME, view)[row], g_O, atol=1e-6)
    assert np.allclose(rigid_inverse(X_MO) @ X_MO, np.eye(4), atol=1e-12)


def test_labels_follow_the_protocol_and_sources_filter(root):
    strict = GraspDataset(root / "data", protocol="strict")
    assert list(strict.object_grasps(0).labels) == [1, 0, 0, 1, 0, 0]
    random_only = GraspDataset(root / "data", sources=("random",))
    assert len(random_only) == V * 2 and list(random_only.object_grasps(0).labels) == [0, 1]
    with pytest.raises(ValueError, match="unknown protocol"):
        GraspDataset(root / "data", protocol="isaac")
    with pytest.raises(ValueError, match="no valid shards"):
        GraspDataset(root / "data", sets=("test",))
    with pytest.raises(IndexError):
        strict[len(strict)]


def test_clouds_are_cached_outside_git_and_reused(root, monkeypatch):
    ds = GraspDataset(root / "data")
    first = ds[0][0]
    files = sorted((root / "cache" / "clouds").glob("*.npz"))
    assert len(files) == 1
    ds[N]  # the second view
    assert len(sorted((root / "cache" / "clouds").glob("*.npz"))) == 2

    def no_render(*args, **kwargs):
        raise AssertionError("rendered although the cloud was cached")

    monkeypatch.setattr(loader, "render_view", no_render)
    again = GraspDataset(root / "data")  # a new instance: empty memory cache, so the disk cache must serve it
    assert np.array_equal(again[0][0], first)
    with pytest.raises(AssertionError, match="rendered"):  # other settings are another key
        GraspDataset(root / "data", render=RenderSettings(num_points=512))[0]


def test_renders_are_deterministic_without_the_cache(root):
    a = GraspDataset(root / "data", use_cache=False)[N]
    b = GraspDataset(root / "data", use_cache=False)[N]
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not (root / "cache" / "clouds").exists()


def test_works_with_a_torch_dataloader(root):
    ds = GraspDataset(root / "data")
    assert isinstance(ds, torch.utils.data.Dataset)
    clouds, grasps, labels = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)))
    assert clouds.shape == (4, 2048, 3) and grasps.shape == (4, 25) and labels.dtype == torch.bool

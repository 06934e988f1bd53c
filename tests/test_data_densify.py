"""data.densify: strict-held small jitters of held grasps, written next to the shards and offered by the
loader as the source `held_jitter`."""

import warnings

import numpy as np
import pytest

from dexgrasp_system.data import densify
from dexgrasp_system.data.loader import DENSE_CODE, GraspDataset
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import SOURCE_SYNTHESISED, read_shard

OBJECT = "train_sphere_0001"  # conftest.sphere_shard_root's: 5 strict-held synthesised grasps, a small job


def test_config_rejects_bad_values(tmp_path):
    base = densify.load_config()
    assert base.num_per_grasp >= 1
    for key, value in (("num_per_grasp", 0), ("sigma_p_m", -0.1), ("sigma_r_rad", float("nan")), ("parents", "x")):
        with pytest.raises(ValueError, match=key):
            densify.load_config(**{key: value})
    bad = tmp_path / "d.yaml"
    bad.write_text("version: 1\nnum_per_grasps: 3\n")
    with pytest.raises(ValueError, match="unknown keys"):
        densify.load_config(bad)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_kept_jitters_hold_when_simulated_again_and_name_their_parents():
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    path = default_root() / "shards" / "train" / f"{OBJECT}.npz"
    cfg = densify.load_config(num_per_grasp=4)
    arrays, stats = densify.densify_object(str(path), cfg)
    shard = read_shard(path)
    parents = np.flatnonzero(shard.labels["strict"] & (shard.source == SOURCE_SYNTHESISED))
    assert stats["parents"] == len(parents) and stats["tried"] == 4 * len(parents)
    g = arrays["grasps_M"]
    assert stats["held"] == len(g) > 0
    assert set(arrays["parent"]) <= set(parents)
    # each jitter is near its parent (a few sigma), not a copy
    d = np.linalg.norm(g[:, :3] - shard.grasps_M[arrays["parent"], :3], axis=1)
    assert (d > 0).all() and (d < 8 * cfg.sigma_p_m * np.sqrt(3)).all()
    again = GraspTrialSimulator(build_object(shard.spec), "strict").run(g.astype(np.float64))
    assert again.success.all()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_job_writes_resumes_and_the_loader_offers_the_source(sphere_shard_root):
    cfg = densify.load_config(num_per_grasp=2)
    s1 = densify.run_densify(sphere_shard_root, config=cfg, progress=False)
    assert s1["done"] == 1 and s1["skipped"] == 0 and not s1["failed"]
    path = densify.dense_path(sphere_shard_root, "train", OBJECT)
    d = densify.read_dense(path)
    assert len(d["grasps_M"]) == s1["held"]
    s2 = densify.run_densify(sphere_shard_root, config=cfg, progress=False)
    assert s2["done"] == 0 and s2["skipped"] == 1  # up to date: nothing redone
    s3 = densify.run_densify(sphere_shard_root, config=densify.load_config(num_per_grasp=3), progress=False)
    assert s3["done"] == 1  # another config: redone

    plain = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("synthesised", "jittered"))
    dense = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("synthesised", "jittered", "held_jitter"))
    a, b = plain.object_grasps(OBJECT), dense.object_grasps(OBJECT)
    n = len(densify.read_dense(path)["grasps_M"])
    assert len(b.grasps_M) == len(a.grasps_M) + n
    assert b.labels[-n:].all() and (b.source[-n:] == DENSE_CODE).all()
    np.testing.assert_array_equal(b.grasps_M[:len(a.grasps_M)], a.grasps_M)
    with pytest.raises(ValueError, match="strict"):
        GraspDataset(sphere_shard_root, ("train",), "dexdiffuser", sources=("held_jitter",))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_corrupt_and_stale_dense_files_are_named_not_used(sphere_shard_root):
    cfg = densify.load_config(num_per_grasp=2)
    densify.run_densify(sphere_shard_root, config=cfg, progress=False)
    path = densify.dense_path(sphere_shard_root, "train", OBJECT)
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=str(path.name)):
        densify.read_dense(path)
    s = densify.run_densify(sphere_shard_root, config=cfg, progress=False)
    assert s["done"] == 1  # the corrupt file was redone
    # a dense file made from another shard version is ignored by the loader, with a warning
    arrays = dict(np.load(path, allow_pickle=False))
    meta = arrays["meta_json"].item().replace(densify.read_dense(path)["meta"]["shard_sha256"], "0" * 64)
    arrays["meta_json"] = np.array(meta)
    densify.write_dense(path, arrays)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ds = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("synthesised", "jittered", "held_jitter"))
    assert any("stale dense file" in str(x.message) for x in w)
    assert not (ds.object_grasps(OBJECT).source == DENSE_CODE).any()

"""data.relax: every strict positive with its fingers opened to start clear of the object where that still holds,
written next to the shards and offered by the loader as the source `relaxed`."""


import numpy as np
import pytest
import torch

from dexgrasp_system.data import relax
from dexgrasp_system.data.loader import RELAXED_CODE, GraspDataset
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import SOURCE_NAMES, read_shard
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.sim.protocol import load_protocol

OBJECT = "train_sphere_0001"  # conftest.sphere_shard_root's: a few strict positives, a small job


def limits():
    return tuple(t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))


def test_config_rejects_bad_values(tmp_path):
    base = relax.load_config()
    assert base.open_rad and base.sources
    for key, value in (("open_rad", []), ("open_rad", [0.1, 0.05]), ("open_rad", [-0.1]),
                       ("target_penetration_m", float("nan")), ("target_penetration_m", -1.0), ("sources", ["x"])):
        with pytest.raises(ValueError, match=key):
            relax.load_config(**{key: value})
    bad = tmp_path / "r.yaml"
    bad.write_text("version: 1\nopen: [0.1]\n")
    with pytest.raises(ValueError, match="unknown keys"):
        relax.load_config(bad)


def test_opened_moves_only_the_squeeze_joints_within_their_limits():
    mask = load_protocol("strict").squeeze_mask
    lo, hi = limits()
    q = (lo + hi) / 2
    g = np.concatenate([[0.1, 0.0, 0.0, 1, 0, 0, 0, 1, 0], q])[None].repeat(2, 0)
    out = relax.opened(g, np.array([0.05, 10.0]), mask, lo, hi)
    np.testing.assert_array_equal(out[:, :9], g[:, :9])  # the pose is unchanged
    m = mask.astype(bool)
    np.testing.assert_allclose(out[0, 9:][m], q[m] - 0.05)
    np.testing.assert_array_equal(out[:, 9:][:, ~m], g[:, 9:][:, ~m])
    np.testing.assert_allclose(out[1, 9:][m], lo[m])  # a huge opening stops at the limit


def test_choose_opening_takes_the_least_one_under_the_target_else_the_shallowest():
    pen = np.array([[0.004, 0.0008, 0.0001],   # the second is the least under 1 mm
                    [0.0005, 0.0002, 0.0],     # already under at the first
                    [0.006, 0.003, 0.004]])    # never under: the shallowest
    np.testing.assert_allclose(relax.choose_opening(pen, (0.02, 0.05, 0.1), 0.001), [0.05, 0.02, 0.05])


def test_every_positive_is_kept_once_and_the_opened_ones_hold_and_start_shallower():
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    path = default_root() / "shards" / "train" / f"{OBJECT}.npz"
    cfg = relax.load_config()
    arrays, stats = relax.relax_object(str(path), cfg)
    shard = read_shard(path)
    codes = [SOURCE_NAMES.index(s) for s in cfg.sources]
    rows = np.flatnonzero(shard.labels["strict"] & np.isin(shard.source, codes))
    np.testing.assert_array_equal(arrays["parent"], rows)
    assert stats["positives"] == len(rows) > 0
    r = arrays["open_rad"]
    opened = r > 0
    assert stats["opened_held"] == opened.sum() > 0
    # the rows not opened are the positives as they were; the opened ones differ in the squeeze joints only
    np.testing.assert_array_equal(arrays["grasps_M"][~opened], shard.grasps_M[rows][~opened])
    mask = load_protocol("strict").squeeze_mask
    lo, hi = limits()
    again = relax.opened(shard.grasps_M[rows][opened], r[opened], mask, lo, hi)
    np.testing.assert_allclose(arrays["grasps_M"][opened], again, atol=1e-6)
    sim = GraspTrialSimulator(build_object(shard.spec), "strict")
    g = arrays["grasps_M"][opened].astype(np.float64)
    res = sim.run(g)
    assert res.success.all()  # an independent run of the same trial agrees that they hold
    before = sim.penetration.penetration_m(shard.grasps_M[rows][opened].astype(np.float64))
    np.testing.assert_allclose(arrays["pen_m"][opened], res.initial_penetration_m, atol=1e-6)
    assert (res.initial_penetration_m <= before + 1e-9).all() and res.initial_penetration_m.mean() < before.mean()


def test_job_writes_resumes_and_the_loader_offers_the_source(sphere_shard_root):
    cfg = relax.load_config(open_rad=[0.05])
    s1 = relax.run_relax(sphere_shard_root, config=cfg, progress=False)
    assert s1["done"] == 1 and s1["skipped"] == 0 and not s1["failed"]
    path = relax.relaxed_path(sphere_shard_root, "train", OBJECT)
    d = relax.read_relaxed(path)
    assert len(d["grasps_M"]) == s1["positives"] and (d["open_rad"][d["open_rad"] > 0] == np.float32(0.05)).all()
    s2 = relax.run_relax(sphere_shard_root, config=cfg, progress=False)
    assert s2["done"] == 0 and s2["skipped"] == 1  # up to date: nothing redone
    s3 = relax.run_relax(sphere_shard_root, config=relax.load_config(open_rad=[0.05, 0.1]), progress=False)
    assert s3["done"] == 1  # another config: redone

    plain = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("synthesised", "jittered"))
    relaxed = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("relaxed",))
    a, b = plain.object_grasps(OBJECT), relaxed.object_grasps(OBJECT)
    d = relax.read_relaxed(path)
    assert len(b.grasps_M) == len(d["grasps_M"]) == a.labels.sum()  # every positive once, nothing else
    assert b.labels.all() and (b.source == RELAXED_CODE).all()
    np.testing.assert_array_equal(b.parent, d["parent"])
    with pytest.raises(ValueError, match="strict"):
        GraspDataset(sphere_shard_root, ("train",), "dexdiffuser", sources=("relaxed",))


def test_corrupt_file_is_named(sphere_shard_root):
    path = relax.relaxed_path(sphere_shard_root, "train", OBJECT)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="relax"):
        relax.read_relaxed(path)


def test_command_line_refuses_bad_input(capsys, tmp_path):
    assert relax.main(["--data", str(tmp_path), "--no-progress"]) == 2
    assert "no shards" in capsys.readouterr().err

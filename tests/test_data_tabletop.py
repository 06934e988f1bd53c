"""data.tabletop: strict-held grasps from the top of an object standing on a table, written next to the shards
and offered by the loader as the source `tabletop`. Checked against the station's own table filter and an
independent run of the strict trial."""

import numpy as np
import pytest

from dexgrasp_system.data import tabletop
from dexgrasp_system.data.loader import TABLETOP_CODE, GraspDataset

OBJECT = "train_sphere_0001"  # conftest.sphere_shard_root's


def test_config_rejects_bad_values(tmp_path):
    base = tabletop.load_config()
    assert base.families and base.num >= 1
    for key, value in (("families", []), ("families", ["teapot"]), ("num", 0), ("num", True),
                       ("min_normal_z", 1.0), ("min_normal_z", -2.0)):
        with pytest.raises(ValueError, match=key):
            tabletop.load_config(**{key: value})
    bad = tmp_path / "t.yaml"
    bad.write_text("version: 1\nfamily: [plane]\n")
    with pytest.raises(ValueError, match="unknown keys"):
        tabletop.load_config(bad)


def test_job_writes_held_table_clear_grasps_resumes_and_the_loader_offers_them(sphere_shard_root):
    from dexgrasp_system.data.shards import read_shard
    from dexgrasp_system.data.table_clear import table_clear_mask
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    # a small run picked so that some grasps hold (2 of 32 at this seed), so that the checks below check something
    cfg = tabletop.load_config(families=["sphere"], num=32, seed=1, min_normal_z=0.3)
    none = tabletop.run_tabletop(sphere_shard_root, config=tabletop.load_config(families=["box"]), progress=False)
    assert none["objects"] == 0 and none["done"] == 0  # no box among the shards: nothing to do
    s1 = tabletop.run_tabletop(sphere_shard_root, config=cfg, progress=False)
    assert s1["objects"] == s1["done"] == 1 and not s1["failed"] and s1["synthesised"] == 32
    path = tabletop.tabletop_path(sphere_shard_root, "train", OBJECT)
    d = tabletop.read_tabletop(path)
    g = d["grasps_M"].astype(np.float64)
    assert len(g) == s1["held"] == d["meta"]["held"] >= 1 and d["meta"]["clear_of_table"] >= len(g)
    obj = build_object(read_shard(sphere_shard_root / "shards" / "train" / f"{OBJECT}.npz").spec)
    # every kept grasp clears the station's table at the object's base and holds in a fresh trial
    assert table_clear_mask(obj, g).all()
    res = GraspTrialSimulator(obj, "strict").run(g)
    assert res.success.all()
    np.testing.assert_allclose(d["pen_m"], res.initial_penetration_m, atol=1e-6)
    s2 = tabletop.run_tabletop(sphere_shard_root, config=cfg, progress=False)
    assert s2["done"] == 0 and s2["skipped"] == 1  # up to date: nothing redone
    ds = GraspDataset(sphere_shard_root, ("train",), "strict", sources=("tabletop",))
    b = ds.object_grasps(OBJECT)
    np.testing.assert_array_equal(b.grasps_M, d["grasps_M"])
    assert b.labels.all() and (b.source == TABLETOP_CODE).all() and (b.parent == -1).all()
    with pytest.raises(ValueError, match="strict"):
        GraspDataset(sphere_shard_root, ("train",), "dexdiffuser", sources=("tabletop",))


def test_corrupt_file_is_named_and_the_command_line_refuses_bad_input(sphere_shard_root, tmp_path, capsys):
    path = tabletop.tabletop_path(sphere_shard_root, "train", OBJECT)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="tabletop"):
        tabletop.read_tabletop(path)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert tabletop.main(["--data", str(empty), "--no-progress"]) == 2
    assert "no shards" in capsys.readouterr().err

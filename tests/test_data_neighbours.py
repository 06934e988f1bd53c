"""Neighbours of the sampler's own grasps (data.neighbours): small steps around each sampled grasp, labelled under
strict, and offered by the loader as `neighbours` (and repeated like `sampled` in the evaluator's table)."""


import numpy as np
import pytest
import torch

from dexgrasp_system.data import neighbours, sampled
from dexgrasp_system.data.loader import NEIGHBOURS_CODE, GraspDataset
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.hand import allegro_kinematics

OBJECT = "train_sphere_0001"


def _two_held_two_failed(d):
    held, failed = np.flatnonzero(d["strict"]), np.flatnonzero(~d["strict"].astype(bool))
    assert len(held) >= 2 and len(failed) >= 2  # the committed file has both; the test needs both
    return np.r_[held[:2], failed[:2]]


@pytest.fixture
def small_root(sampled_cut_root):
    """One shard and a 4-grasp cut of its committed sampled file, held and failed grasps both in it."""
    return sampled_cut_root(OBJECT, _two_held_two_failed)


def test_steps_stay_within_delta_of_their_parent_on_valid_grasps():
    """Each neighbour is within delta of its parent on every normalised coordinate (so within delta x 0.2 m of
    hand position), its rotation is a rotation, its joints within the URDF's limits; rows are delta-major and
    the draw is seeded. Measured against an independent normaliser built from the hand's kinematics."""
    torch.set_num_threads(1)
    kin = allegro_kinematics()
    lo, hi = (t.numpy() for t in kin.limits(dtype=torch.float64))
    rng = np.random.default_rng(0)
    g = np.zeros((5, 25))
    g[:, :3] = rng.uniform(-0.1, 0.1, (5, 3))
    g[:, 3:9] = [1, 0, 0, 0, 1, 0]
    g[:, 9:] = lo + rng.uniform(0, 1, (5, 16)) * (hi - lo)
    g[0, 9:] = hi  # at the limits: a step outwards must be clipped back
    out, parent, delta = neighbours.step_grasps(g, [0.01, 0.03], seed=4)
    assert out.shape == (10, 25) and list(parent) == [0, 1, 2, 3, 4] * 2
    assert list(delta) == pytest.approx([0.01] * 5 + [0.03] * 5)
    norm = GraspNormalizer(lo, hi)
    x, x0 = (norm.normalize(torch.as_tensor(a)).numpy() for a in (out, g[parent]))
    assert (np.abs(x - x0)[:, :3] <= delta[:, None] + 1e-9).all()
    assert (np.abs(x - x0)[:, 9:] <= delta[:, None] + 1e-9).all()
    assert np.abs(out[:, :3] - g[parent, :3]).max() <= 0.03 * 0.2 + 1e-9
    assert (out[:, 9:] >= lo - 1e-9).all() and (out[:, 9:] <= hi + 1e-9).all()
    R = rot6d_to_matrix(torch.as_tensor(out[:, 3:9])).numpy()
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    assert np.abs(out - g[parent]).max() > 0  # they moved
    again, _, _ = neighbours.step_grasps(g, [0.01, 0.03], seed=4)
    np.testing.assert_array_equal(out, again)
    with pytest.raises(ValueError, match="grasps_M"):
        neighbours.step_grasps(g[:, :24], [0.01], seed=0)


def test_the_job_labels_resumes_redoes_stale_and_the_loader_offers_them(small_root):
    """A step too small to change any contact gets the sampled file's own strict labels back (the reference is
    data.sampled's simulation); the files resume, redo on other settings, and load as `neighbours`, strict only."""
    tiny = {"version": 1, "deltas": [1e-7], "seed": 0}
    s = neighbours.run_neighbours(small_root, settings=tiny, progress=False)
    assert (s["done"], s["grasps"], s["failed"]) == (1, 4, {})
    d = neighbours.read_neighbours(neighbours.neighbours_path(small_root, "train", OBJECT))
    src = sampled.read_sampled(sampled.sampled_path(small_root, "train", OBJECT))
    np.testing.assert_array_equal(d["strict"], src["strict"].astype(bool))
    assert list(d["parent"]) == [0, 1, 2, 3] and s["flipped_to_held"] == s["flipped_to_failed"] == 0
    assert neighbours.run_neighbours(small_root, settings=tiny, progress=False)["skipped"] == 1  # up to date
    two = {"version": 1, "deltas": [1e-7, 0.03], "seed": 0}
    s = neighbours.run_neighbours(small_root, settings=two, progress=False)
    assert s["done"] == 1 and s["grasps"] == 8
    d = neighbours.read_neighbours(neighbours.neighbours_path(small_root, "train", OBJECT))
    assert d["meta"]["deltas"] == [1e-7, 0.03] and d["meta"]["sampled_held"] == int(src["strict"].sum())
    was_held = src["strict"].astype(bool)[d["parent"]]
    assert s["held"] == int(d["strict"].sum()) and s["flipped_to_held"] == int((d["strict"] & ~was_held).sum())
    # the loader: the shard's grasps, then the neighbours with their strict labels; strict only
    plain = GraspDataset(small_root, ("train",), "strict", sources=("synthesised",))
    both = GraspDataset(small_root, ("train",), "strict", sources=("synthesised", "neighbours"))
    n0 = len(plain.object_grasps(OBJECT).grasps_M)
    o = both.object_grasps(OBJECT)
    assert np.array_equal(o.grasps_M[n0:], d["grasps_M"]) and np.array_equal(o.labels[n0:], d["strict"])
    assert (o.source[n0:] == NEIGHBOURS_CODE).all() and (o.parent[n0:] == -1).all()
    with pytest.raises(ValueError, match="under `strict` only"):
        GraspDataset(small_root, ("train",), "dexdiffuser", sources=("neighbours",))


def test_the_evaluator_table_repeats_neighbours_like_sampled_grasps(small_root):
    from dexgrasp_system.data.loader import SAMPLED_CODE
    from dexgrasp_system.models.bps import BpsBasis
    from dexgrasp_system.train.data import build_table

    neighbours.run_neighbours(small_root, settings={"version": 1, "deltas": [0.01], "seed": 0}, progress=False)
    ds = GraspDataset(small_root, ("train",), "strict", sources=("synthesised", "sampled", "neighbours"))
    o = ds.object_grasps(OBJECT)
    extra = int(np.isin(o.source, (SAMPLED_CODE, NEIGHBOURS_CODE)).sum())
    assert extra == 8
    bps, norm = BpsBasis.make(64, 0.2, 0), GraspNormalizer.from_kinematics(allegro_kinematics())
    once = build_table(ds, [OBJECT], bps, norm, positives_only=False)
    thrice = build_table(ds, [OBJECT], bps, norm, positives_only=False, sampled_repeat=3)
    views = len(o.X_MC)
    assert len(thrice.label) - len(once.label) == 2 * extra * views


def test_bad_settings_and_missing_inputs_are_named(small_root, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    for text, match in (("version: 1\ndeltas: [0.01]\n", "exactly"), ("version: 1\ndeltas: []\nseed: 0\n", "deltas"),
                        ("version: 1\ndeltas: [-0.01]\nseed: 0\n", "deltas"),
                        ("version: 1\ndeltas: [0.01]\nseed: x\n", "seed")):
        bad.write_text(text)
        with pytest.raises(ValueError, match=match):
            neighbours.load_settings(bad)
    assert neighbours.load_settings()["deltas"]  # the shipped settings load
    sampled.sampled_path(small_root, "train", OBJECT).unlink()
    assert neighbours.main(["--data", str(small_root), "--no-progress"]) == 2
    assert "data.sampled" in capsys.readouterr().err
    assert neighbours.main(["--data", str(tmp_path / "nowhere"), "--no-progress"]) == 2

"""The data flywheel: the sampler's own grasps refined by the synthesis energy on the full mesh
(data.synthesis.refine), labelled under strict (data.flywheel), and offered by the loader as `refined`."""

import json

import numpy as np
import pytest
import torch
import trimesh

from dexgrasp_system.data import flywheel, sampled
from dexgrasp_system.data.densify import write_dense
from dexgrasp_system.data.loader import REFINED_CODE, GraspDataset
from dexgrasp_system.data.synthesis import GraspEnergy, initial_grasps, load_synthesis_config, refine
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec

OBJECT = "train_sphere_0001"
FAST = {"version": 1, "iterations": 8, "step_size": 0.003, "step_decay_every": 4, "starting_temperature": 1.0,
        "temperature_decay_every": 2}


def _box_model(size=(0.06, 0.08, 0.12), mass=0.3):
    mesh = trimesh.creation.box(size)
    return ObjectModel(ObjectSpec("box", "box"), mesh, [np.asarray(mesh.vertices)], mass,
                       mesh.moment_inertia * mass / mesh.mass)


def test_nearest_contacts_are_the_candidates_nearest_the_exact_surface():
    torch.set_num_threads(1)
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=4)
    energy = GraspEnergy(obj, cfg)
    g = torch.as_tensor(initial_grasps(obj, 4, cfg, np.random.default_rng(1)), dtype=torch.float32)
    got = energy.nearest_contacts(energy.norm.normalize(g))
    assert got.shape == (4, cfg.num_contacts) and all(len(set(r.tolist())) == cfg.num_contacts for r in got)
    # the reference: every candidate placed by the kinematics, its exact distance to the box
    X_HL = energy.kin.forward(g[:, 9:])
    R = rot6d_to_matrix(g[:, 3:9], check=False)
    for b in range(4):
        X = X_HL[b, energy.cand.link_idx]
        p_H = (X[:, :3, :3] @ energy.cand.p_LP.to(X)[..., None])[..., 0] + X[:, :3, 3]
        p_M = (R[b] @ p_H.T).T + g[b, :3]
        q = np.abs(p_M.numpy().astype(np.float64)) - np.array([0.03, 0.04, 0.06])  # the box's analytic distance
        d = np.abs(np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0))
        bound = np.sort(d)[cfg.num_contacts - 1] + 2e-3  # the grid SDF's error: a few tenths of a cell
        assert (d[got[b].numpy()] <= bound).all()


def test_refine_takes_grasps_out_of_the_object_and_rejects_bad_input():
    torch.set_num_threads(1)
    obj = _box_model()
    cfg = load_synthesis_config(batch_size=8, iterations=60, step_size=0.003, step_decay_every=8,
                                starting_temperature=1.0, temperature_decay_every=5)
    g = initial_grasps(obj, 8, cfg, np.random.default_rng(2))
    g[:, :3] += 0.03 * g[:, 3:6]  # 3 cm along each palm's normal (+x of H): into the box
    energy = GraspEnergy(obj, cfg)
    x0 = energy.norm.normalize(torch.as_tensor(g, dtype=torch.float32))
    before = energy(x0, energy.nearest_contacts(x0))
    res = refine(obj, g, 0, cfg)
    assert res.grasps_M.shape == (8, 25) and res.passed.shape == (8,)
    assert np.median(res.energies["pen"]) < 0.25 * np.median(before["pen"].numpy())
    assert np.median(res.energies["total"]) < np.median(before["total"].numpy())
    again = refine(obj, g, 0, cfg)
    np.testing.assert_array_equal(res.grasps_M, again.grasps_M)  # seeded
    for bad in (g[:, :24], np.zeros((0, 25)), np.where(np.arange(25) == 3, np.nan, g)):
        with pytest.raises(ValueError, match="grasps_M"):
            refine(obj, bad, 0, cfg)


@pytest.fixture
def small_root(sampled_cut_root):
    """One shard and a 4-grasp cut of its committed sampled file (the sampler's own grasps)."""
    return sampled_cut_root(OBJECT, lambda d: np.r_[0:2, 20:22])  # two of each view


def test_the_job_refines_labels_resumes_and_the_loader_offers_the_held(small_root):
    from dexgrasp_system.data.shards import read_shard
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    s = flywheel.run_flywheel(small_root, schedule=FAST, progress=False)
    assert (s["done"], s["grasps"], s["failed"]) == (1, 4, {}) and s["held_per_core_min"] is not None
    d = flywheel.read_refined(flywheel.refined_path(small_root, "train", OBJECT))
    # the same by hand: refine the sampled grasps under the schedule, simulate them under strict
    obj = build_object(read_shard(small_root / "shards" / "train" / f"{OBJECT}.npz").spec)
    src = sampled.read_sampled(sampled.sampled_path(small_root, "train", OBJECT))
    cfg = load_synthesis_config(**{k: FAST[k] for k in flywheel.SCHEDULE_KEYS})
    ref = refine(obj, src["grasps_M"], 0, cfg)
    np.testing.assert_allclose(d["grasps_M"], ref.grasps_M, atol=1e-6)
    np.testing.assert_array_equal(d["passed"], ref.passed)
    sim = GraspTrialSimulator(obj, "strict").run(d["grasps_M"].astype(float))
    np.testing.assert_array_equal(d["strict"], sim.success)
    assert list(d["parent"]) == [0, 1, 2, 3] and d["meta"]["sampled_held"] == int(src["strict"].sum())
    assert flywheel.run_flywheel(small_root, schedule=FAST, progress=False)["skipped"] == 1  # up to date
    assert flywheel.run_flywheel(small_root, schedule={**FAST, "iterations": 9}, progress=False)["done"] == 1
    # the loader: the shard's grasps, then the refined ones with their strict labels; strict only
    plain = GraspDataset(small_root, ("train",), "strict", sources=("synthesised",))
    both = GraspDataset(small_root, ("train",), "strict", sources=("synthesised", "refined"))
    n0 = len(plain.object_grasps(OBJECT).grasps_M)
    o = both.object_grasps(OBJECT)
    d = flywheel.read_refined(flywheel.refined_path(small_root, "train", OBJECT))
    assert np.array_equal(o.grasps_M[n0:], d["grasps_M"]) and np.array_equal(o.labels[n0:], d["strict"])
    assert (o.source[n0:] == REFINED_CODE).all() and both.extra_files_sha256()
    with pytest.raises(ValueError, match="under `strict` only"):
        GraspDataset(small_root, ("train",), "dexdiffuser", sources=("refined",))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_changed_sampled_file_or_a_corrupt_refined_one_is_redone(small_root):
    flywheel.run_flywheel(small_root, schedule=FAST, progress=False)
    path = flywheel.refined_path(small_root, "train", OBJECT)
    sp = sampled.sampled_path(small_root, "train", OBJECT)
    arrays = dict(np.load(sp, allow_pickle=False))
    arrays["grasps_M"] = arrays["grasps_M"][:3]
    for k in ("strict", "pen_m", "view"):
        arrays[k] = arrays[k][:3]
    write_dense(sp, arrays)
    s = flywheel.run_flywheel(small_root, schedule=FAST, progress=False)
    assert s["done"] == 1 and len(flywheel.read_refined(path)["grasps_M"]) == 3
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=path.name):
        flywheel.read_refined(path)
    assert flywheel.run_flywheel(small_root, schedule=FAST, progress=False)["done"] == 1


def test_bad_arguments_and_missing_inputs_are_named(small_root, tmp_path, capsys):
    with pytest.raises(SystemExit):
        flywheel.main(["--data", str(small_root), "--num-workers", "0"])
    assert "--num-workers 0" in capsys.readouterr().err
    sampled.sampled_path(small_root, "train", OBJECT).unlink()
    assert flywheel.main(["--data", str(small_root), "--no-progress"]) == 2
    assert "data.sampled" in capsys.readouterr().err
    assert flywheel.main(["--data", str(tmp_path / "nowhere"), "--no-progress"]) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\niterations: 5\n")
    with pytest.raises(ValueError, match="exactly"):
        flywheel.load_schedule(bad)
    bad.write_text(json.dumps({**FAST, "step_size": -1}))
    with pytest.raises(ValueError, match="step_size"):
        flywheel.load_schedule(bad)
    assert flywheel.load_schedule()["iterations"] >= 1


def test_bench_datagen_measures_the_flywheel_beside_synthesis_on_the_same_objects():
    from dexgrasp_system.bench.datagen import _flywheel_rows, _pick_objects

    torch.set_num_threads(1)
    spec = _pick_objects(1)[0]
    rows = _flywheel_rows([spec], {"held": 3, "core_s": 60.0}, None, views=1, grasps=2)
    by = {(r["stage"], r["source"]): r for r in rows}
    for key in ("planned", "refined"):
        r = by[("flywheel", f"dexs-bps, {key}")]
        assert r["num_grasps"] == 2 and 0 <= r["success_rate"] <= 1 and r["max_penetration_cm"] >= 0
    base = by[("strict-held per core-minute", "synthesis from random poses")]
    fly = by[("strict-held per core-minute", "flywheel (plan, refine, label)")]
    assert base["grasps_per_core_min"] == pytest.approx(3.0)
    assert fly["speedup"] == pytest.approx(fly["grasps_per_core_min"] / 3.0)
    held = round(by[("flywheel", "dexs-bps, refined")]["success_rate"] * 2)
    assert (fly["grasps_per_core_min"] > 0) == (held > 0)
    assert _flywheel_rows([], {"held": 0, "core_s": 0.0}, None) == []  # nothing to measure: no rows

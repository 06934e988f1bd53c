"""The execution ceiling: the oracle replays a shard's strict-held grasps through the true object pose."""

from __future__ import annotations

import numpy as np
import pytest

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.oracle_grasps import merge_oracle_grasps, read_oracle_grasps, write_oracle_grasps
from dexgrasp_system.data.shards import find_shards, read_shard
from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.station.oracle import OracleError, held_grasps_M, oracle_plan_factory
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.sim_station import make_sim_station


def _shard(name):
    return read_shard([p for _, p in find_shards(default_root()) if p.stem == name][0])


def test_held_grasps_are_the_shards_strict_positives_best_energy_first(tmp_path):
    shard = _shard("cracker_box")
    root = tmp_path / "grasps"  # the committed shard, without any oracle supplement
    (root / "shards" / "ycb_like").mkdir(parents=True)
    for suffix in ("", ".sha256"):
        src = default_root() / "shards" / "ycb_like" / f"cracker_box.npz{suffix}"
        (root / "shards" / "ycb_like" / src.name).write_bytes(src.read_bytes())
    g = held_grasps_M("cracker_box", root)
    held = shard.grasps_M[shard.labels["strict"]]
    assert len(g) == len(held) > 0
    match = np.abs(g[:, None, :] - held[None, :, :].astype(np.float64)).max(axis=2) < 1e-6  # (N, N)
    assert match.any(axis=1).all() and match.any(axis=0).all()  # the same grasps, reordered
    # The lowest-energy synthesised held grasp comes first.
    synth = shard.labels["strict"] & (shard.source == 0)
    best = shard.grasps_M[synth][np.argmin(shard.energies["total"][synth])]
    assert np.allclose(g[0], best, atol=1e-6)
    # A supplement joins them, ordered by its energies among the synthesised ones.
    extra = {"grasps_M": held[:1] + 0.001, "energy_total": np.array([-1e9], np.float32),
             "pen_m": np.zeros(1, np.float32), "counts": np.array([1, 1, 1, 1], np.int32)}
    write_oracle_grasps("cracker_box", extra, root)
    assert read_oracle_grasps("cracker_box", root)["grasps_M"].shape == (1, 25)
    g2 = held_grasps_M("cracker_box", root)
    assert len(g2) == len(held) + 1 and np.allclose(g2[0], held[0] + 0.001, atol=1e-6)


def _supplement(g, energy):
    return {"grasps_M": np.asarray(g, np.float32), "energy_total": np.asarray(energy, np.float32),
            "pen_m": np.zeros(len(g), np.float32), "counts": np.array([8, 4, 2, len(g)], np.int32)}


def test_an_appended_synthesis_run_adds_to_the_supplement_and_loses_nothing(tmp_path):
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 25)), rng.normal(size=(2, 25))
    old, new = _supplement(a, [1.0, 2.0, 3.0]), _supplement(np.concatenate([b, a[:1]]), [0.5, 0.7, 1.0])
    merged = merge_oracle_grasps(old, new)
    # the old grasps first, in their order; the new ones after; the repeated one once
    np.testing.assert_array_equal(merged["grasps_M"], np.concatenate([a, b]).astype(np.float32))
    np.testing.assert_array_equal(merged["energy_total"], np.float32([1.0, 2.0, 3.0, 0.5, 0.7]))
    np.testing.assert_array_equal(merged["counts"], [16, 8, 4, 6])
    assert merge_oracle_grasps(None, new) == new
    with pytest.raises(ValueError, match="fields"):
        merge_oracle_grasps(old, {k: v for k, v in new.items() if k != "pen_m"})
    write_oracle_grasps("cracker_box", merged, tmp_path)
    back = read_oracle_grasps("cracker_box", tmp_path)
    assert all(np.array_equal(back[k], merged[k]) for k in merged)


def test_the_oracle_names_what_it_cannot_do(tmp_path):
    with pytest.raises(OracleError, match="'nonexistent' has no dataset shard"):
        held_grasps_M("nonexistent")

    class _Hardware:  # a station without simulation ground truth
        class diagram:  # noqa: N801
            @staticmethod
            def HasOutputPort(name):
                return False

    with pytest.raises(OracleError, match="simulation only"):
        oracle_plan_factory(_Hardware(), load_scenario())


def test_oracle_grasps_reach_o_through_the_true_object_pose():
    sc = load_scenario()
    sc.object.library = sc.object.name = "cracker_box"
    sc.object.yaw_deg = 72.0
    station = make_sim_station(sc)
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.5, 0.05, 0.1]  # any observation frame
    g_O, _ = oracle_plan_factory(station, sc)(X_WO)(np.zeros((10, 3)))
    body = station.plant.GetBodyByName("cracker_box", station.object_instance)
    X_WM = station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4()
    g_M = held_grasps_M("cracker_box")
    assert np.allclose(X_WO @ grasp_poses(g_O), X_WM @ grasp_poses(g_M), atol=1e-9)
    assert np.array_equal(g_O[:, 9:], g_M[:, 9:])


def test_the_complete_cloud_reaches_o_through_the_true_object_pose_and_the_box_is_refused():
    from dexgrasp_system.perception.complete import complete_cloud_M
    from dexgrasp_system.station.oracle import complete_cloud_plan_factory

    sc = load_scenario()
    sc.object.library = sc.object.name = "cracker_box"
    sc.object.yaw_deg = 72.0
    station = make_sim_station(sc)
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.5, 0.05, 0.1]
    seen = []
    plan = complete_cloud_plan_factory(station, sc, lambda p, plane=None: seen.append((p, plane)))(X_WO)
    plan(np.zeros((10, 3)), "plane")
    (p_O, plane), = seen
    body = station.plant.GetBodyByName("cracker_box", station.object_instance)
    X_WM = station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4()
    p_M = complete_cloud_M(station.object_model.mesh)
    assert plane == "plane" and np.allclose(p_O @ X_WO[:3, :3].T + X_WO[:3, 3], p_M @ X_WM[:3, :3].T + X_WM[:3, 3],
                                            atol=1e-5)  # the same world points, not the camera's
    with pytest.raises(OracleError, match="simulation only"):
        class _Hardware:
            class diagram:  # noqa: N801
                @staticmethod
                def HasOutputPort(name):
                    return False
        complete_cloud_plan_factory(_Hardware(), sc, print)
    box = load_scenario()
    with pytest.raises(OracleError, match="needs the object's mesh"):
        complete_cloud_plan_factory(make_sim_station(box), box, print)


def test_the_trial_records_its_executed_grasp_in_the_objects_frame(monkeypatch):
    """chosen_grasp_M: the executed grasp through the true object pose, X_WM X_MH = X_WH (for replaying it in
    the hand-only grasp trial, tools/station_strict_probe.py)."""
    from dexgrasp_system.station import pick_and_rotate, trial_runner

    g_W = held_grasps_M("cracker_box")[:1].copy()
    g_W[0, :3] += [0.55, 0.02, 0.12]  # any grasp in W
    poses = []

    def fake_trial(station, scenario, **kw):
        body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
        poses.append(station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4())
        return {"success": False, "failure_reason": "", "chosen_grasp_W": g_W[0].tolist()}

    monkeypatch.setattr(pick_and_rotate, "run_trial", fake_trial)
    s = trial_runner.run_trial(trial_runner.TrialSpec(object="cracker_box", yaw_deg=72.0, method="heuristic"))
    g_M = np.asarray([s["chosen_grasp_M"]])
    assert np.allclose(poses[0] @ grasp_poses(g_M), grasp_poses(g_W), atol=1e-9)
    assert np.array_equal(g_M[:, 9:], g_W[:, 9:])
    assert not np.allclose(g_M[:, :3], g_W[:, :3])  # the object is not at W's origin

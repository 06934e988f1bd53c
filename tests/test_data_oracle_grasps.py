"""data/oracle_grasps: synthesis for the oracle on the table the object rests on, upright or tipped."""

from __future__ import annotations

import numpy as np
import pytest

from dexgrasp_system.data import oracle_grasps
from dexgrasp_system.data.synthesis import SynthesisResult
from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import make_grasps
from dexgrasp_system.objects import build_object, find_object
from dexgrasp_system.sim.protocol import load_protocol

TIPPED = (0.0, -0.0848, 0.9964)  # toy_plane's resting normal (station.settle)


@pytest.mark.parametrize("up", [(0, 0, 1), TIPPED, (0.3, 0.2, 0.9), (0, 0, 5)])
def test_rotation_to_up_takes_the_normal_to_plus_z(up):
    R = oracle_grasps.rotation_to_up(up)
    u = np.asarray(up, float) / np.linalg.norm(up)
    np.testing.assert_allclose(R @ u, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # the smallest such rotation: its angle is the tilt
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(np.degrees(np.arccos(u[2])), abs=1e-6)


@pytest.mark.parametrize("bad, match", [((0, 0, 0), "not all 0"), ((0, 0, -1), "deg from"), ((1, 0, 0.1), "deg"),
                                        ((np.nan, 0, 1), "finite"), ((0, 1), "3 finite")])
def test_a_bad_table_normal_is_named(bad, match):
    with pytest.raises(ValueError, match=match):
        oracle_grasps.rotation_to_up(bad)


def test_tipped_synthesis_runs_in_the_resting_frame_and_its_grasps_come_back_to_m(monkeypatch):
    """With a fake synthesis (a hand 10 cm above the resting frame's origin, its z axis down) and simulator, the
    frame bookkeeping alone: the table sits at the mesh's lowest point along the normal, the grasps are
    the resting frame's rotated back to M, simulated on the object itself, each with its normal."""
    obj = build_object(find_object("toy_plane"))
    seen = {}
    R_S = np.diag([1.0, -1.0, -1.0])
    g_S = make_grasps(np.array([[0.0, 0.0, 0.1], [0.02, 0.0, 0.1]]), np.stack([R_S, R_S]), np.zeros((2, 16)))

    def fake_synthesize(o, num, seed, min_normal_z=None, table_z_M=None, table_closing_rad=None):
        seen.update(obj=o, table=table_z_M, min_normal_z=min_normal_z, closing=table_closing_rad)
        return SynthesisResult(g_S, {"total": np.array([0.1, 0.2])}, np.array([True, True]))

    class FakeSim:
        def __init__(self, o, protocol):
            seen["sim_obj"] = o

        def run(self, g):
            seen["sim_grasps"] = g
            return type("R", (), {"success": np.array([True, False]), "initial_penetration_m": np.zeros(2)})()

    monkeypatch.setattr("dexgrasp_system.data.synthesis.synthesize", fake_synthesize)
    monkeypatch.setattr("dexgrasp_system.sim.trial.GraspTrialSimulator", FakeSim)
    monkeypatch.setattr("dexgrasp_system.data.table_clear.table_clear_mask", lambda o, g: np.ones(len(g), bool))
    out = oracle_grasps.table_ready_grasps(obj, 2, 0, TIPPED)
    u = np.asarray(TIPPED) / np.linalg.norm(TIPPED)
    lowest = float((np.asarray(obj.mesh.vertices) @ u).min())  # the table along the normal, from the mesh in M
    assert seen["table"] == pytest.approx(lowest + oracle_grasps.TABLE_MARGIN_M, abs=1e-9)
    assert seen["sim_obj"] is obj and seen["obj"] is not obj
    strict = load_protocol("strict")  # the table kept clear at the strict closing target too, by default
    np.testing.assert_allclose(seen["closing"], strict.squeeze_rad * strict.squeeze_mask)
    X_MH = grasp_poses(seen["sim_grasps"])
    np.testing.assert_allclose(X_MH[0, :3, 3], 0.1 * u, atol=1e-9)  # 10 cm above M's origin along the normal
    np.testing.assert_allclose(X_MH[0, :3, :3] @ [0, 0, 1], -u, atol=1e-9)  # H's +z points down the normal, as in S
    assert out["grasps_M"].shape == (1, 25) and np.allclose(out["grasps_M"][0], seen["sim_grasps"][0], atol=1e-6)
    np.testing.assert_allclose(out["table_up_M"], [u], atol=1e-6)
    np.testing.assert_array_equal(out["counts"], [2, 2, 2, 1])
    upright = oracle_grasps.table_ready_grasps(obj, 2, 0)  # default: no rotation, the object itself
    assert seen["obj"] is obj and seen["table"] == pytest.approx(obj.mesh.bounds[0][2] + oracle_grasps.TABLE_MARGIN_M)
    np.testing.assert_allclose(upright["grasps_M"], g_S[:1], atol=1e-6)
    oracle_grasps.table_ready_grasps(obj, 2, 0, table_at_closing=False)
    assert seen["closing"] is None


def test_a_supplement_from_before_the_table_field_merges_as_upright():
    old = {"grasps_M": np.zeros((2, 25), np.float32), "energy_total": np.zeros(2, np.float32),
           "pen_m": np.zeros(2, np.float32), "counts": np.array([8, 4, 2, 2], np.int32)}
    new = {"grasps_M": np.ones((1, 25), np.float32), "energy_total": np.zeros(1, np.float32),
           "pen_m": np.zeros(1, np.float32), "table_up_M": np.float32([TIPPED]),
           "counts": np.array([8, 4, 2, 1], np.int32)}
    merged = oracle_grasps.merge_oracle_grasps(old, new)
    np.testing.assert_allclose(merged["table_up_M"], [[0, 0, 1], [0, 0, 1], TIPPED], atol=1e-7)
    assert len(merged["grasps_M"]) == 3 and merged["counts"].tolist() == [16, 8, 4, 3]


def test_the_cli_refuses_a_bad_table_normal(capsys):
    with pytest.raises(SystemExit):
        oracle_grasps.main(["--objects", "toy_plane", "--table-up-M", "0,0,-1"])
    assert "--table-up-M 0,0,-1" in capsys.readouterr().err

"""The sustained-hold check: a grasp closed on an object standing on a table, then hanging under its weight
(sim/table_hold.py), and the oracle that keeps the grasps which pass it (station/oracle.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.objects import build_object, find_object, object_set
from dexgrasp_system.sim.table_hold import GRAVITY_M_S2, TableHoldTrial
from dexgrasp_system.station.oracle import (
    OracleError,
    grasps_fingerprint,
    held_grasps_M,
    oracle_plan_factory,
    sustained_grasps_M,
    sustained_path,
)
from dexgrasp_system.station.oracle_sustained import check_object, write_check


@pytest.fixture(scope="module")
def box_trial():
    return TableHoldTrial(build_object(find_object("cracker_box")), "strict", settle_s=0.2)


def _root_with_cracker_shard(tmp_path):
    root = tmp_path / "grasps"  # the committed shard, without any oracle supplement or check
    (root / "shards" / "ycb_like").mkdir(parents=True)
    for suffix in ("", ".sha256"):
        src = default_root() / "shards" / "ycb_like" / f"cracker_box.npz{suffix}"
        (root / "shards" / "ycb_like" / src.name).write_bytes(src.read_bytes())
    return root


def test_an_untouched_object_rests_on_the_table_then_falls_freely(box_trial):
    g = held_grasps_M("cracker_box")[:1].copy()
    g[0, 2] += 0.5  # the hand 50 cm above the box: nothing touches it but the table
    hang_s = 0.3
    r = box_trial.hold(g, hang_s)
    assert r.closing_moved_m[0] < 0.005  # it stood on the table while the hand closed
    # Then free fall, against the closed form 1/2 g t^2 (0.44 m); SAP's discrete steps are within a few %.
    assert r.moved_m[0] == pytest.approx(0.5 * GRAVITY_M_S2 * hang_s ** 2, rel=0.05)
    assert not r.held[0]


def test_a_held_box_grasp_holds_the_box_hanging(box_trial):
    g = held_grasps_M("cracker_box")[:1]
    r = box_trial.hold(g, 1.0)
    assert r.held[0] and r.moved_m[0] < 0.02 and r.turned_rad[0] < 0.5


def test_a_simulation_that_blows_up_is_not_held_and_the_next_grasp_still_runs(box_trial, monkeypatch):
    real = box_trial.simulator
    calls = []

    class _BlowsUpOnce:  # Drake's own refusal of a NaN pose, on the first grasp's first advance
        def __getattr__(self, name):
            return getattr(real, name)

        def AdvanceTo(self, t):  # noqa: N802
            calls.append(t)
            if len(calls) == 1:  # the state is NaN, as after a real blow-up
                state = box_trial._plant_ctx.get_mutable_discrete_state_vector()
                state.SetFromVector(np.full(state.size(), np.nan))
                raise RuntimeError("SceneGraph encountered a non-finite value (e.g., NaN or infinity)")
            return real.AdvanceTo(t)

    monkeypatch.setattr(box_trial, "simulator", _BlowsUpOnce())
    r = box_trial.hold(held_grasps_M("cracker_box")[:2], 0.5)
    assert r.diverged.tolist() == [True, False] and r.held.tolist() == [False, True]
    assert np.isnan(r.moved_m[0]) and np.isfinite(r.moved_m[1])


def test_the_table_hold_refuses_bad_durations(box_trial):
    g = held_grasps_M("cracker_box")[:1]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="hang_s must be a positive number"):
            box_trial.hold(g, bad)
    with pytest.raises(ValueError, match="settle_s must be >= 0"):
        TableHoldTrial(build_object(find_object("cracker_box")), "strict", settle_s=-0.1)


def test_the_sustained_oracle_keeps_the_grasps_that_passed_and_notices_stale_checks(tmp_path):
    root = _root_with_cracker_shard(tmp_path)
    g = held_grasps_M("cracker_box", root)
    with pytest.raises(OracleError, match="no sustained-hold check.*oracle_sustained --objects cracker_box"):
        sustained_grasps_M("cracker_box", root)
    keep = np.arange(len(g)) % 2 == 0
    rec = {"object": "cracker_box", "grasps_sha256": grasps_fingerprint(g), "held": keep.tolist()}
    path = write_check(rec, root)
    assert path == sustained_path("cracker_box", root) and json.loads(path.read_text())["held"] == keep.tolist()
    assert np.array_equal(sustained_grasps_M("cracker_box", root), g[keep])
    write_check({**rec, "grasps_sha256": grasps_fingerprint(g[::-1])}, root)  # checked other grasps
    with pytest.raises(OracleError, match="checked other grasps"):
        sustained_grasps_M("cracker_box", root)
    write_check({**rec, "held": [False] * len(g)}, root)
    with pytest.raises(OracleError, match="none of the .* held under a sustained load"):
        sustained_grasps_M("cracker_box", root)
    with pytest.raises(OracleError, match="unknown oracle method 'oracle-typo'"):
        oracle_plan_factory(None, None, root, method="oracle-typo")


def test_check_object_writes_a_record_the_oracle_reads(tmp_path):
    root = _root_with_cracker_shard(tmp_path)
    g = held_grasps_M("cracker_box", root)
    rec = check_object("cracker_box", root, hang_s=0.2)
    assert rec["grasps_sha256"] == grasps_fingerprint(g) and len(rec["held"]) == len(g) and rec["hang_s"] == 0.2
    assert rec["diverged"] == [False] * len(g)  # box grasps: none of them blows up
    assert all(np.isfinite(rec["moved_cm"])) and all(np.isfinite(rec["turned_rad"]))
    write_check(rec, root)
    assert np.array_equal(sustained_grasps_M("cracker_box", root), g[np.asarray(rec["held"])])


def test_the_committed_checks_match_the_grasps_they_checked():
    """Each ycb_like object's committed check covers exactly its current held grasps (a changed shard or
    supplement needs the check run again)."""
    for spec in object_set("ycb_like"):
        path = sustained_path(spec.name)
        assert path.is_file(), f"{path} missing: python -m dexgrasp_system.station.oracle_sustained"
        rec = json.loads(path.read_text())
        assert {"held", "diverged", "moved_cm", "turned_rad", "hang_s", "grasps_sha256"} <= set(rec), spec.name
        g = held_grasps_M(spec.name)
        assert rec["grasps_sha256"] == grasps_fingerprint(g) and len(rec["held"]) == len(g), spec.name
        assert 0 < sum(rec["held"]) <= len(g)


def test_run_trial_plans_oracle_sustained_with_only_the_checked_grasps(monkeypatch):
    """Through the library entry point: the station's planner is handed the sustained grasps of the object,
    in O (checked back in M through the true pose), and none that the check dropped."""
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.station import pick_and_rotate, trial_runner

    seen = {}

    def fake_trial(station, scenario, plan_factory=None, **kw):
        body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
        X_WM = station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4()
        X_WO = np.eye(4)
        X_WO[:3, 3] = X_WM[:3, 3] + [0.01, -0.02, 0.0]  # any observation frame
        g_O, _ = plan_factory(X_WO)(np.zeros((2048, 3)))
        seen["g_M"] = transform_grasps(np.linalg.inv(X_WM) @ X_WO, g_O)
        return {"success": False, "failure_reason": ""}

    monkeypatch.setattr(pick_and_rotate, "run_trial", fake_trial)
    trial_runner.run_trial(trial_runner.TrialSpec(object="toy_plane", yaw_deg=72.0, method="oracle-sustained"))
    held, kept = held_grasps_M("toy_plane"), sustained_grasps_M("toy_plane")
    assert len(kept) < len(held)  # the check drops some of toy_plane's held grasps
    assert np.allclose(seen["g_M"], kept, atol=1e-9)
    with pytest.raises(trial_runner.TrialSetupError, match="--method oracle-sustained is simulation only"):
        trial_runner.run_trial(trial_runner.TrialSpec(station="stations/hardware.yaml", with_emulator=True,
                                                      method="oracle-sustained"))

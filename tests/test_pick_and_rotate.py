"""The pick-and-rotate trial on the simulated station: the observed-object stand-in, outcomes, a whole trial.

The hardware path (LCM + emulator, the watchdog) is tested in test_hardware_trial.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexgrasp_system import run_station
from dexgrasp_system.station.pick_and_rotate import cloud_object, load_trial_config, run_trial
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.sim_station import make_sim_station


def test_cloud_object_covers_the_cloud_and_reaches_the_table(rng):
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.5, 0.0, 0.08]
    p_OP = rng.uniform(-0.03, 0.03, size=(500, 3))
    obj = cloud_object(p_OP, X_WO)
    assert obj.mesh.is_watertight
    from dexgrasp_system.sim.penetration import PenetrationQuery

    sd = PenetrationQuery(obj.mesh).signed_distance_M(p_OP)
    assert sd.max() < 1e-6  # every observed point is inside or on the stand-in
    z_W = obj.mesh.vertices[:, 2] + X_WO[2, 3]
    assert z_W.min() == pytest.approx(0.0, abs=1e-9)  # the shadow on the table closes it from below


def test_trial_reports_a_missing_object_as_a_perception_failure():
    sc = load_scenario()
    sc.object.p_WO = [3.0, 3.0]  # off the table, outside the camera's workspace crop
    out = run_trial(make_sim_station(sc), sc)
    assert out["success"] is False and out["failure_reason"].startswith("perception:")
    assert out["outcome"] == "no object"
    assert out["planner_ms"] is None and out["ik_attempts"] == 0


def test_trial_with_no_candidates_or_none_feasible_is_no_feasible_grasp():
    sc = load_scenario()  # (a station is used by one trial: its diagram becomes part of the trial's)
    out = run_trial(make_sim_station(sc), sc, plan=lambda p_OP: (np.zeros((0, 25)), 1.0))
    assert (out["outcome"], out["failure_reason"]) == ("no feasible grasp",
                                                       "no feasible grasp: the planner gave no candidates")
    far = np.zeros((1, 25))
    far[0, :3] = [3.0, -1.0, 0.0]  # 3 m aside and 1 m up (O has the camera's axes, +y down): out of reach
    far[0, 3:9] = [1, 0, 0, 0, 1, 0]
    out = run_trial(make_sim_station(sc), sc, plan=lambda p_OP: (far, 1.0))
    assert out["success"] is False and out["outcome"] == "no feasible grasp"
    assert out["failure_reason"].startswith("no feasible grasp: none of 1 grasps is feasible (0 more cut the "
                                            "table; unreachable 1)")
    assert out["ik_failures"] == {"unreachable": 1} and out["ik_blocking"] == {}
    assert out["ik_attempts"] > 0 and out["ik_ms"] > 0 and out["chosen_index"] is None
    assert set(out["phases_s"]) == {"observe", "plan", "feasibility"}
    assert out["table_rejected"] == 0 and out["grasps_tried"] == 1 and out["search_budget_exhausted"] is False


def test_grasps_that_cut_the_table_never_reach_ik():
    sc = load_scenario()
    low = np.zeros((2, 25))
    low[:, :3] = [0.0, 0.3, 0.0]  # 30 cm below the object's centre (O's +y is the camera's down): in the table
    low[:, 3:9] = [1, 0, 0, 0, 1, 0]
    out = run_trial(make_sim_station(sc), sc, plan=lambda p_OP: (low, 1.0))
    assert out["outcome"] == "no feasible grasp" and out["ik_attempts"] == 0 and out["table_rejected"] == 2
    assert "all 2 grasps cut the table" in out["failure_reason"]


def test_trial_reports_a_planner_error_as_an_outcome():
    sc = load_scenario()

    def broken(p_OP):
        raise FileNotFoundError("no checkpoint")

    out = run_trial(make_sim_station(sc), sc, plan=broken)
    assert out["outcome"] == "planner error" and "no checkpoint" in out["failure_reason"]


def test_the_configs_joint7_limit_is_the_urdfs(robot_plant):
    from dexgrasp_system.station.trial_motion import PANDA_JOINT7_LIMIT

    _, plant, _, _ = robot_plant
    j7 = plant.GetJointByName("panda_joint7")
    assert j7.position_upper_limits()[0] == pytest.approx(PANDA_JOINT7_LIMIT)
    assert j7.position_lower_limits()[0] == pytest.approx(-PANDA_JOINT7_LIMIT)


def test_trial_config_validates(tmp_path):
    cfg = load_trial_config()
    assert cfg.rotate_rad == pytest.approx(np.pi / 2, abs=1e-4) and cfg.lift_height_m > 0
    bad = tmp_path / "trial.yaml"
    text = (load_trial_config.__globals__["TRIAL_CONFIG"]).read_text().replace("lift_s: 2.0", "lift_s: 0.0")
    bad.write_text(text)
    with pytest.raises(ValueError, match="lift_s"):
        load_trial_config(bad)
    bad.write_text(text.replace("lift_s: 0.0", "lift_s: 2.0").replace("carry_q_panda: [0.0, ", "carry_q_panda: ["))
    with pytest.raises(ValueError, match="carry_q_panda"):
        load_trial_config(bad)


@pytest.mark.slow
def test_whole_pick_and_rotate_trial_succeeds_on_the_default_box(tmp_path, capsys):
    """observe -> heuristic plan -> IK -> approach -> close -> lift -> rotate -> judge (about a minute)."""
    assert run_station.main(["--object", "box", "--method", "heuristic", "--json",
                             "--record", str(tmp_path / "trial.html")]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("success", "failure_reason", "method", "object", "yaw_deg", "planner_ms", "ik_ms", "ik_attempts",
                "trial_wall_s", "replay_path"):
        assert key in out
    assert out["success"] is True, out["failure_reason"]
    assert out["ik_attempts"] >= 3 and (tmp_path / "trial.html").stat().st_size > 100_000


def test_the_trial_diagram_is_written_without_running(tmp_path, capsys):
    dot = tmp_path / "trial.dot"
    assert run_station.main(["--object", "box", "--diagram", str(dot)]) == 0
    text = dot.read_text()
    for system in ("station", "supervisor", "planner", "probe", "filmstrip"):
        assert f"name={system}" in text
    assert "diagram:" in capsys.readouterr().out and not (tmp_path / "result.json").exists()
    with pytest.raises(SystemExit):
        run_station.main(["--diagram", str(tmp_path / "trial.txt")])


def test_the_supervisors_hand_height_is_forward_kinematics_of_the_robot(robot_plant):
    from dexgrasp_system import robot_models
    from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
    from dexgrasp_system.station.supervisor import _RobotFk

    _, plant, _, instances = robot_plant
    sc = load_scenario()
    q_arm, q_hand = np.array(sc.q_home_panda), np.array(sc.q_home_allegro)
    ctx = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    q[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = q_arm
    q[robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)] = q_hand
    plant.SetPositions(ctx, q)
    expected = min(plant.EvalBodyPoseInWorld(ctx, plant.get_body(b)).translation()[2]
                   for b in plant.GetBodyIndices(instances.allegro))
    fk = _RobotFk()
    assert fk.lowest_hand_z(q_arm, q_hand) == pytest.approx(expected, abs=1e-12)
    assert fk.lowest_hand_z(q_arm, q_hand) == fk.lowest_hand_z(q_arm, q_hand)  # no state between calls

"""The simulated station at this stage: structure, a held pose, the camera, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from dexgrasp_system import robot_models, run_station
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel, look_at
from dexgrasp_system.station.scenario import Scenario, load_scenario
from dexgrasp_system.station.sim_station import make_sim_station


@pytest.fixture(scope="module")
def station():
    return make_sim_station(load_scenario())


def test_station_exports_the_design_port_names(station):
    d = station.diagram
    inputs = {d.get_input_port(i).get_name() for i in range(d.num_input_ports())}
    outputs = {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}
    assert inputs == {"panda.position_commanded", "allegro.position_commanded"}
    assert {"panda.state_estimated", "allegro.state_estimated", "camera0.point_cloud",
            "camera0.depth_image", "sim_only.body_poses"} <= outputs


def _hold(station, q_panda, q_hand, duration, q_start_panda=None):
    sim = Simulator(station.diagram)
    ctx = sim.get_mutable_context()
    plant, pctx = station.plant, station.plant.GetMyContextFromRoot(ctx)
    station.diagram.GetInputPort("panda.position_commanded").FixValue(ctx, q_panda)
    station.diagram.GetInputPort("allegro.position_commanded").FixValue(ctx, q_hand)
    H = plant.GetFrameByName("hand_root")
    q_full = plant.GetPositions(pctx)
    q_full[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = q_panda
    p_WH_goal = plant.CalcRelativeTransform(pctx, plant.world_frame(), H).translation()
    if q_start_panda is not None:
        q_full[robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)] = q_start_panda
        plant.SetPositions(pctx, q_full)
    sim.AdvanceTo(duration)
    x_panda = station.diagram.GetOutputPort("panda.state_estimated").Eval(ctx)
    x_hand = station.diagram.GetOutputPort("allegro.state_estimated").Eval(ctx)
    p_WH = plant.CalcRelativeTransform(pctx, plant.world_frame(), H).translation()
    return x_panda, x_hand, np.linalg.norm(p_WH - p_WH_goal)


def test_robot_holds_home_pose_within_1mm_for_half_a_second(station):
    sc = load_scenario()
    x_panda, x_hand, drift = _hold(station, np.array(sc.q_home_panda), np.array(sc.q_home_allegro), 0.5)
    assert drift < 1e-3
    assert np.abs(x_panda[:7] - sc.q_home_panda).max() < 1e-3
    assert np.abs(x_hand[:16] - sc.q_home_allegro).max() < 1e-3
    assert np.abs(x_hand[16:]).max() < 1e-2  # at rest


def test_controller_pulls_a_displaced_arm_back_and_names_map_correctly(station):
    """Start 0.05 rad off on every joint: the PD + gravity compensation must converge, and each
    commanded hand joint (by name) must move the joint of that name."""
    sc = load_scenario()
    q_hand = np.array(sc.q_home_allegro)
    q_hand[5] = 0.8  # middle finger proximal flexion only
    q_panda = np.array(sc.q_home_panda)
    x_panda, x_hand, drift = _hold(station, q_panda, q_hand, 1.5, q_start_panda=q_panda + 0.05)
    assert drift < 1e-3
    assert abs(x_hand[5] - 0.8) < 0.02
    others = np.delete(x_hand[:16] - q_hand, 5)
    assert np.abs(others).max() < 0.02


def test_camera_sees_the_object_in_world_frame(station):
    sim = Simulator(station.diagram)
    ctx = sim.get_mutable_context()
    sc = load_scenario()
    station.diagram.GetInputPort("panda.position_commanded").FixValue(ctx, sc.q_home_panda)
    station.diagram.GetInputPort("allegro.position_commanded").FixValue(ctx, sc.q_home_allegro)
    xyz = station.diagram.GetOutputPort("camera0.point_cloud").Eval(ctx).xyzs()
    xyz = xyz[:, np.isfinite(xyz).all(axis=0)]
    assert xyz.shape[1] > 10000
    # The table top is z = 0 in W: many points lie on it, none far below it.
    assert np.mean(np.abs(xyz[2]) < 2e-3) > 0.3 and xyz[2].min() > -0.06
    half = np.asarray(sc.object.size) / 2
    on_box = np.all(np.abs(xyz - np.array([*sc.object.p_WO, half[2]])[:, None]) < half[:, None] + 2e-3, axis=0)
    assert on_box.sum() > 500


def test_camera_model_intrinsics_and_back_projection():
    cam = AZURE_KINECT_NFOV
    assert (cam.width, cam.height) == (640, 576)
    assert 2 * np.degrees(np.arctan(cam.width / 2 / cam.fx)) == pytest.approx(75.0)
    assert 2 * np.degrees(np.arctan(cam.height / 2 / cam.fy)) == pytest.approx(65.0)
    depth = np.full((cam.height, cam.width), 1.0)
    depth[0, 0] = np.nan
    depth[1, 1] = 0.2  # closer than the minimum range
    p_CP = cam.depth_to_points_C(depth)
    assert p_CP.shape == (cam.width * cam.height - 2, 3) and np.allclose(p_CP[:, 2], 1.0)
    X_WC = look_at([1, 0, 1], [0, 0, 0])
    R = X_WC.rotation().matrix()
    assert np.allclose(R[:, 2], -np.array([1, 0, 1]) / np.sqrt(2))  # +z of C looks at the target
    assert R[2, 1] < 0  # image down (+y of C) points downwards in W
    with pytest.raises(ValueError, match="fields of view"):
        CameraModel(640, 576, 190, 65, 0.5, 3.86)
    with pytest.raises(ValueError, match="coincide"):
        look_at([0, 0, 0], [0, 0, 0])


def test_scenario_validates_itself(tmp_path):
    with pytest.raises(ValueError, match="time_step"):
        Scenario(time_step=0.0)
    with pytest.raises(ValueError, match="home poses"):
        Scenario(q_home_panda=[0.0] * 6)
    with pytest.raises(FileNotFoundError, match="station scenario"):
        load_scenario(tmp_path / "nope.yaml")


def test_run_station_hold_json_and_replay(tmp_path, capsys):
    replay = tmp_path / "replay.html"
    assert run_station.main(["--hold", "--duration", "0.05", "--json", "--record", str(replay), "--yaw", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("success", "failure_reason", "method", "object", "yaw_deg", "planner_ms", "ik_ms",
                "ik_attempts", "trial_wall_s", "replay_path"):
        assert key in out
    assert out["yaw_deg"] == 30 and out["camera_points_on_object"] > 500
    assert out["panda_max_joint_error_rad"] < 1e-3
    html = replay.read_text()
    assert "meshcat" in html.lower() and len(html) > 100_000


@pytest.mark.parametrize("argv, message", [
    (["--object", "teapot"], "unknown --object"),
    (["--object-mesh", "x.obj"], "object library"),
    (["--duration", "0"], "--duration must be > 0"),
    (["--record", "out.png"], ".html"),
])
def test_run_station_rejects_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit):
        run_station.parse_args(argv)
    assert message in capsys.readouterr().err


def test_allegro_state_is_reported_by_joint_name(station):
    S = robot_models.instance_state_selector(station.plant, station.instances.allegro, ALLEGRO_JOINT_NAMES)
    assert np.array_equal(S @ S.T, np.eye(32))  # a permutation

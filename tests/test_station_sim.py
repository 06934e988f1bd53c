"""The simulated station at this stage: structure, a held pose, the camera, and the command line."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from dexgrasp_system import paths, robot_models, run_station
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
    with pytest.raises(ValueError, match="q_home_panda"):
        Scenario(q_home_panda=[0.0] * 6)
    with pytest.raises(FileNotFoundError, match="station scenario"):
        load_scenario(tmp_path / "nope.yaml")


def test_run_station_hold_json_and_replay(tmp_path, capsys):
    """--hold on the default object (mustard_bottle): JSON keys, result.json and the replay in --out."""
    out_dir = tmp_path / "run"
    assert run_station.main(["--hold", "--duration", "0.05", "--json", "--out", str(out_dir), "--yaw", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("success", "failure_reason", "method", "object", "yaw_deg", "planner_ms", "ik_ms",
                "ik_attempts", "trial_wall_s", "replay_path"):
        assert key in out
    assert out["object"] == run_station.DEFAULT_OBJECT == "mustard_bottle"
    assert out["method"] == run_station.DEFAULT_METHOD == "dexs-bps-esr2-ddpms"
    assert out["yaw_deg"] == 30 and out["camera_points_on_object"] > 500
    assert out["panda_max_joint_error_rad"] < 1e-3
    assert out["replay_path"] == str(out_dir / "replay.html") and out["result_path"] == str(out_dir / "result.json")
    assert json.loads((out_dir / "result.json").read_text()) == out
    html = (out_dir / "replay.html").read_text()
    assert "meshcat" in html.lower() and len(html) > 100_000


def test_run_station_record_overrides_the_replay_path_and_box_keeps_the_yaml_object(tmp_path, capsys):
    replay = tmp_path / "elsewhere" / "r.html"
    argv = ["--hold", "--duration", "0.02", "--object", "box", "--record", str(replay), "--out", str(tmp_path / "o")]
    assert run_station.main(argv) == 0
    text = capsys.readouterr().out
    assert "object 'box'" in text and f"replay: {replay}" in text
    assert replay.stat().st_size > 100_000 and not (tmp_path / "o" / "replay.html").exists()
    assert json.loads((tmp_path / "o" / "result.json").read_text())["object"] == "box"


def test_run_station_default_out_dir_is_a_fresh_timestamped_runs_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(run_station, "RUNS_DIR", tmp_path)
    first = run_station.default_out_dir()
    assert first.parent == tmp_path and re.fullmatch(r"\d{8}T\d{6}Z", first.name)
    first.mkdir()
    second = run_station.default_out_dir()
    assert second != first and second.name.startswith(first.name)


def _write_mesh(path, extents=(0.05, 0.07, 0.15)):
    import trimesh

    trimesh.creation.box(extents=extents).export(path)
    return path


def test_run_station_grasps_a_user_mesh(tmp_path, capsys):
    """--object-mesh: the file is imported (frame M at its centre of mass), stands on the table, and
    the camera sees it; the mesh name becomes the object's name."""
    mesh = _write_mesh(tmp_path / "my-part.stl")
    argv = ["--hold", "--duration", "0.02", "--object-mesh", str(mesh), "--json", "--out", str(tmp_path / "o")]
    assert run_station.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["object"] == "my_part" and out["camera_points_on_object"] > 500
    # Millimetres with --mesh-scale 0.001 is the same object.
    mesh_mm = tmp_path / "part_mm.obj"
    import trimesh

    trimesh.creation.box(extents=(50.0, 70.0, 150.0)).export(mesh_mm)
    argv = ["--hold", "--duration", "0.02", "--object-mesh", str(mesh_mm), "--mesh-scale", "0.001", "--json",
            "--out", str(tmp_path / "o2")]
    assert run_station.main(argv) == 0
    assert json.loads(capsys.readouterr().out)["camera_points_on_object"] > 500


def test_sim_station_places_a_mesh_object_on_the_table(tmp_path):
    sc = load_scenario()
    sc.object.mesh_file, sc.object.name, sc.object.yaw_deg = str(_write_mesh(tmp_path / "m.obj")), "m", 90.0
    st = make_sim_station(sc)
    ctx = st.diagram.CreateDefaultContext()
    X_WM = st.plant.EvalBodyPoseInWorld(st.plant.GetMyContextFromRoot(ctx), st.plant.GetBodyByName("m"))
    lo, hi = st.object_model.mesh.bounds
    # Resting on the table top (station/settle.py: where it comes to rest, sunk into the compliant point
    # contact by its weight, less than a millimetre), upright at the scenario's place and yaw.
    assert -1e-3 < X_WM.translation()[2] + lo[2] <= 1e-6
    assert X_WM.translation()[2] == pytest.approx(0.075, abs=1e-3)  # a 15 cm tall box, M at its centre
    np.testing.assert_allclose(X_WM.translation()[:2], sc.object.p_WO, atol=1e-3)
    rpy = RollPitchYaw(X_WM.rotation())
    assert abs(rpy.roll_angle()) < 0.01 and abs(rpy.pitch_angle()) < 0.01
    assert rpy.yaw_angle() == pytest.approx(np.radians(90.0), abs=0.01)


@pytest.mark.parametrize("argv, message", [
    (["--object", "teapot"], "unknown --object"),
    (["--object-mesh", "x.obj"], "mesh file not found"),
    (["--object", "box", "--object-mesh", "x.obj"], "either --object or --object-mesh"),
    (["--mesh-scale", "0"], "--mesh-scale must be > 0"),
    (["--duration", "0"], "--duration must be > 0"),
    (["--threads", "0"], "--threads must be >= 1"),
    (["--record", "out.png"], ".html"),
    (["--method", "dexs-nope"], "unknown --method"),
    (["--station", "nope.yaml"], "no such scenario file"),
    (["--with-emulator", "--hold"], "does not combine with --hold"),
    (["--faults", "status.drop=0.2"], "--faults acts on the link to the emulator: add --with-emulator"),
    (["--with-emulator", "--faults", "status.drop=2"], "--faults: fault 'status.drop=2': drop is a fraction"),
    (["--with-emulator", "--faults", "arm.drop=0.1"], "unknown target 'arm'"),
])
def test_run_station_rejects_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        run_station.parse_args(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_run_station_rejects_a_bad_mesh_with_advice(tmp_path, capsys):
    import trimesh

    open_box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)  # two triangles gone: a hole
    open_box.export(tmp_path / "holey.stl")
    with pytest.raises(SystemExit):
        run_station.parse_args(["--object-mesh", str(tmp_path / "holey.stl")])
    assert "not watertight" in capsys.readouterr().err
    trimesh.creation.box(extents=(50.0, 50.0, 50.0)).export(tmp_path / "mm.stl")
    with pytest.raises(SystemExit):
        run_station.parse_args(["--object-mesh", str(tmp_path / "mm.stl")])
    assert "millimetres" in capsys.readouterr().err


def test_run_station_missing_weights_is_a_one_line_error_naming_make_train(tmp_path, capsys):
    out_dir = tmp_path / "o"
    assert run_station.main(["--weights", str(tmp_path / "no_weights"), "--out", str(out_dir)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("run_station: error:")
    assert "make train" in err[0] and "--method heuristic" in err[0]
    assert not out_dir.exists()  # nothing was run, so no run folder


def test_run_station_crash_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    def boom(args):
        raise RuntimeError("simulated failure\nover two lines")

    monkeypatch.setattr(run_station, "run_trial_cli", boom)
    assert run_station.main(["--method", "heuristic", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["run_station: error: RuntimeError: simulated failure over two lines (--traceback for details)"]
    with pytest.raises(RuntimeError):
        run_station.main(["--method", "heuristic", "--out", str(tmp_path), "--traceback"])


def test_run_station_with_emulator_needs_a_hardware_station(tmp_path, capsys):
    assert run_station.main(["--with-emulator", "--method", "heuristic", "--out", str(tmp_path)]) == 1
    assert "needs a hardware station YAML" in capsys.readouterr().err
    assert run_station.main(["--station", "stations/hardware.yaml", "--method", "heuristic",
                             "--out", str(tmp_path)]) == 1
    assert "--with-emulator" in capsys.readouterr().err


def test_run_station_with_emulator_runs_the_hardware_path_trial(tmp_path, capsys, monkeypatch):
    """--station stations/hardware.yaml --with-emulator hands the hardware scenario (object overrides
    applied) to station.pick_and_rotate.run_trial_with_emulator; the real trial is tested in
    tests/test_hardware_trial.py, and end to end in the slow test below."""
    from dexgrasp_system.station import pick_and_rotate

    seen = {}

    def fake(scenario, plan=None, meshcat=None, seed=0, **kw):
        seen.update(hardware=scenario.hardware, object=scenario.object.name, yaw=scenario.object.yaw_deg,
                    plan=plan, meshcat=meshcat, seed=seed)
        return {"success": False, "failure_reason": "dropped during lift", "planner_ms": 1.0, "ik_ms": 2.0,
                "ik_attempts": 3, "num_candidates": 8, "chosen_index": 0, "trial_wall_s": 4.0, "sim_time_s": 5.0}

    monkeypatch.setattr(pick_and_rotate, "run_trial_with_emulator", fake)
    argv = ["--station", str(paths.STATIONS_DIR / "hardware.yaml"), "--with-emulator", "--method", "heuristic",
            "--yaw", "45", "--out", str(tmp_path)]
    assert run_station.main(argv) == 0  # a dropped object is a result, not an error
    text = capsys.readouterr().out
    assert "FAILURE (dropped during lift)" in text and "hardware path, emulated robot" in text
    assert seen["hardware"] is not None and seen["object"] == "mustard_bottle" and seen["yaw"] == 45
    assert seen["plan"] is None and seen["meshcat"] is not None  # heuristic; the replay is recorded
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["hardware_path"] is True and result["replay_path"] == str(tmp_path / "replay.html")


def _require_weights():
    from dexgrasp_system.planning.planner import CHECKPOINTS, DEFAULT_WEIGHTS_DIR, REQUIRED_CHECKPOINTS

    if not all((DEFAULT_WEIGHTS_DIR / f"{CHECKPOINTS[k]}.safetensors").is_file() for k in REQUIRED_CHECKPOINTS):
        pytest.skip("no shipped weights in dexgrasp_system/weights: run `make train`")


@pytest.mark.slow
def test_run_station_with_emulator_end_to_end(tmp_path, capsys):
    """The default object and method through the hardware interface, against the emulated robot."""
    _require_weights()
    argv = ["--station", str(paths.STATIONS_DIR / "hardware.yaml"), "--with-emulator", "--json",
            "--out", str(tmp_path)]
    assert run_station.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["hardware_path"] is True and isinstance(out["success"], bool)
    hw = load_scenario(paths.STATIONS_DIR / "hardware.yaml").hardware
    assert out["lcm_messages"][hw.panda_status_channel] > 0 and out["lcm_messages"][hw.point_cloud_channel] > 0
    assert out["num_candidates"] > 0


@pytest.mark.slow
def test_run_station_default_trial_runs_and_writes_its_results(tmp_path, capsys):
    """The no-argument command (mustard_bottle, dexs-bps-esr2, shipped weights), into --out only. Exit 0
    whether or not the grasp held; the replay holds the trial's drawings and its recording."""
    _require_weights()
    assert run_station.main(["--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["object"] == "mustard_bottle" and out["method"] == "dexs-bps-esr2" and out["yaw_deg"] == 0
    assert isinstance(out["success"], bool) and (out["success"] or out["failure_reason"])
    assert out["num_candidates"] == 200 and out["planner_ms"] > 0
    assert json.loads((tmp_path / "result.json").read_text())["success"] == out["success"]
    assert (tmp_path / "replay.html").stat().st_size > 100_000


def _camera_outputs(scenario):
    st = make_sim_station(scenario)
    ctx = st.diagram.CreateDefaultContext()
    st.diagram.GetInputPort("panda.position_commanded").FixValue(ctx, scenario.q_home_panda)
    st.diagram.GetInputPort("allegro.position_commanded").FixValue(ctx, scenario.q_home_allegro)
    depth = np.array(st.diagram.GetOutputPort("camera0.depth_image").Eval(ctx).data[:, :, 0], dtype=np.float64)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    p_WP = st.diagram.GetOutputPort("camera0.point_cloud").Eval(ctx).xyzs().T.copy()  # pixel order
    return st, depth, p_WP


@pytest.fixture(scope="module")
def clean_and_noisy():
    return _camera_outputs(load_scenario()), _camera_outputs(load_scenario(paths.STATIONS_DIR / "sim_noisy.yaml"))


def test_noisy_station_depth_noise_has_the_model_magnitude(clean_and_noisy):
    from dexgrasp_system.perception.noise import edge_mask

    (_, d0, _), (st, d1, _) = clean_and_noisy
    noise = load_scenario(paths.STATIONS_DIR / "sim_noisy.yaml").camera_noise.depth_noise_model()
    edges = edge_mask(d0, noise.edge_jump_m)
    inner = np.isfinite(d0) & ~edges
    both = inner & np.isfinite(d1)
    assert both.sum() > 0.99 * inner.sum()  # away from edges nothing is lost
    z = (d1 - d0)[both] / noise.sigma(d0[both])  # standardised: N(0, 1) if the noise has the model's sigma
    assert abs(z.mean()) < 0.02 and 0.95 < z.std() < 1.05
    assert np.median(np.abs(d1 - d0)[both]) > 1e-3  # millimetres, not a rounding difference
    lost = (np.isfinite(d0) & edges & ~np.isfinite(d1)).sum() / (np.isfinite(d0) & edges).sum()
    assert 0.4 < lost < 0.6  # edge_dropout_prob = 0.5
    # The same station gives the same noise for the same time (reproducible trials).
    ctx = st.diagram.CreateDefaultContext()
    again = np.array(st.diagram.GetOutputPort("camera0.depth_image").Eval(ctx).data[:, :, 0], dtype=np.float64)
    again[~np.isfinite(again)] = np.nan
    np.testing.assert_array_equal(np.isnan(again), np.isnan(d1))


def test_noisy_station_cloud_uses_the_miscalibrated_camera_pose(clean_and_noisy):
    """The camera renders from the true X_WC; the cloud in W is made with X_WC' = X_WC X_CC', so
    every point lies on the ray of its pixel in C' exactly as the clean point does in C."""
    from dexgrasp_system.perception.segmentation import load_segmentation_config, segment_object

    (st0, d0, p0_W), (st1, d1, p1_W) = clean_and_noisy
    X_CCp = load_scenario(paths.STATIONS_DIR / "sim_noisy.yaml").camera_noise.X_CCbelieved()
    assert st1.X_WC_true.IsExactlyEqualTo(st0.X_WC) and st0.X_WC_true.IsExactlyEqualTo(st0.X_WC)
    assert st1.X_WC.IsNearlyEqualTo(st0.X_WC.multiply(X_CCp), 1e-12)
    assert np.linalg.norm(X_CCp.translation()) > 5e-3
    both = np.isfinite(p0_W).all(axis=1) & np.isfinite(p1_W).all(axis=1)
    p0_C = st0.X_WC.inverse().multiply(p0_W[both].T).T  # clean: in the true C
    p1_C = st1.X_WC.inverse().multiply(p1_W[both].T).T  # noisy: in the believed C'
    np.testing.assert_allclose(p1_C[:, :2] / p1_C[:, 2:], p0_C[:, :2] / p0_C[:, 2:], atol=1e-5)
    # In W, the clouds differ by the calibration error (about a centimetre here), far beyond the noise.
    shift_W = np.linalg.norm(p1_W[both] - p0_W[both], axis=1)
    assert np.median(shift_W) > 8e-3
    # Perception (the self-filter at the home pose, then segmentation) still finds the object, offset in W
    # by about that much.
    from dexgrasp_system.station.self_filter import RobotShapes

    cfg, sc = load_segmentation_config(), load_scenario()
    shapes = RobotShapes(cfg.robot_margin_m)

    def off_robot(p):
        p = p[np.isfinite(p).all(axis=1)]
        return p[~shapes.on_robot(p, sc.q_home_panda, sc.q_home_allegro)]

    o0 = segment_object(off_robot(p0_W), st0.X_WC, cfg, np.random.default_rng(0))
    o1 = segment_object(off_robot(p1_W), st1.X_WC, cfg, np.random.default_rng(0))
    offset = np.linalg.norm(o1.X_WO[:3, 3] - o0.X_WO[:3, 3])
    assert 3e-3 < offset < 3e-2
    np.testing.assert_allclose(o1.X_WO[:3, :3], st1.X_WC.rotation().matrix(), atol=1e-12)  # O is parallel to C'


def test_camera_noise_config_validates():
    from dexgrasp_system.station.scenario import CameraNoiseConfig

    with pytest.raises(ValueError, match="edge_dropout_prob"):
        Scenario(camera_noise=CameraNoiseConfig(edge_dropout_prob=1.5))
    assert CameraNoiseConfig(depth_noise=False).depth_noise_model() is None


@pytest.mark.slow
def test_a_trial_runs_on_the_noisy_station(tmp_path, capsys):
    argv = ["--station", str(paths.STATIONS_DIR / "sim_noisy.yaml"), "--object", "box", "--method", "heuristic",
            "--json", "--out", str(tmp_path)]
    assert run_station.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert not out["failure_reason"].startswith("perception"), out["failure_reason"]
    assert out["num_candidates"] > 0 and out["ik_attempts"] > 0


def test_allegro_state_is_reported_by_joint_name(station):
    S = robot_models.instance_state_selector(station.plant, station.instances.allegro, ALLEGRO_JOINT_NAMES)
    assert np.array_equal(S @ S.T, np.eye(32))  # a permutation


def test_hand_and_object_touch_with_the_grasp_trial_material_and_no_near_rigid_softening(station):
    """The station's hand and object carry the contact material of the closing protocol (its YAML is the
    reference), every other body keeps its own, and SAP's near-rigid softening is off (stations/sim.yaml)."""
    from dexgrasp_system.sim.protocol import load_protocol

    scenario = load_scenario()
    p = load_protocol(scenario.contact_protocol)
    plant, inspector = station.plant, station.scene_graph.model_inspector()
    assert plant.get_sap_near_rigid_threshold() == scenario.sap_near_rigid_threshold == 0.0

    def material(body):
        out = []
        for gid in plant.GetCollisionGeometriesForBody(body):
            props = inspector.GetProximityProperties(gid)
            k = props.GetPropertyOrDefault("material", "point_contact_stiffness", None)
            d = props.GetPropertyOrDefault("material", "hunt_crossley_dissipation", None)
            mu = props.GetPropertyOrDefault("material", "coulomb_friction", None)
            out.append((k, d, None if mu is None else (mu.static_friction(), mu.dynamic_friction())))
        return out

    hand = [plant.get_body(b) for b in plant.GetBodyIndices(station.instances.allegro)]
    obj = plant.GetBodyByName(scenario.object.name, station.object_instance)
    expected = (p.point_contact_stiffness, p.hunt_crossley_dissipation, (p.friction, p.friction))
    touched = [m for b in hand + [obj] for m in material(b)]
    assert len(touched) >= 17 and all(m == expected for m in touched)  # 16 links' boxes/tips and the palm
    panda = [m for b in plant.GetBodyIndices(station.instances.panda) for m in material(plant.get_body(b))]
    assert all(m[0] != p.point_contact_stiffness for m in panda)


def test_contact_protocol_none_keeps_drakes_defaults_and_a_bad_one_is_refused():
    s = Scenario(contact_protocol=None)
    st = make_sim_station(s)
    gid = st.plant.GetCollisionGeometriesForBody(st.plant.GetBodyByName(s.object.name, st.object_instance))[0]
    props = st.scene_graph.model_inspector().GetProximityProperties(gid)
    assert props.GetPropertyOrDefault("material", "point_contact_stiffness", None) is None
    from dexgrasp_system.station.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="contact_protocol"):
        Scenario(contact_protocol="rubbery")

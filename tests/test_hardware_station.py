"""The hardware interface over LCM, tested against the emulator (simulation only) on memq:// LCM.

Never multicast: every DrakeLcm here is "memq://" (in-process).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from drake import lcmt_allegro_command, lcmt_allegro_status, lcmt_point_cloud, lcmt_point_cloud_field
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem
from pydrake.systems.primitives import ConstantVectorSource

from dexgrasp_system import paths
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.perception.camera import look_at
from dexgrasp_system.station import lcm_allegro
from dexgrasp_system.station.builder import make_station
from dexgrasp_system.station.camera_lcm import decode_point_cloud
from dexgrasp_system.station.emulator import make_station_emulator
from dexgrasp_system.station.hardware_station import HardwareStation, make_hardware_station
from dexgrasp_system.station.scenario import HardwareConfig, load_scenario
from dexgrasp_system.station.sim_station import SimStation

HARDWARE_YAML = paths.STATIONS_DIR / "hardware.yaml"
LOOP_DURATION = 0.2  # s


def _port_names(diagram):
    return ({diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())},
            {diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())})


@pytest.fixture(scope="module")
def hw_scenario():
    return load_scenario(HARDWARE_YAML)


def test_hardware_yaml_loads_and_its_camera_pose_is_the_simulated_one(hw_scenario):
    hw = hw_scenario.hardware
    assert hw is not None and hw.lcm_url.startswith("udpm://")  # for the robot only; never opened here
    assert load_scenario().hardware is None  # stations/sim.yaml stays a simulation
    X_WC = hw.X_WC.GetDeterministicValue()
    X_WC_sim = look_at(hw_scenario.camera.p_WC, hw_scenario.camera.p_WT)
    assert X_WC.IsNearlyEqualTo(X_WC_sim, 1e-9)
    assert lcm_allegro.PORT_JOINT_NAMES == ALLEGRO_JOINT_NAMES


def test_hardware_config_validates_itself():
    with pytest.raises(ValueError, match="command_period"):
        HardwareConfig(command_period=0.0)
    with pytest.raises(ValueError, match="allegro_message_joint_names"):
        HardwareConfig(allegro_message_joint_names=["joint_0"] * 16)


def test_hardware_station_exports_the_sim_port_names_and_no_sim_only_port(hw_scenario):
    sim_in, sim_out = _port_names(make_station(load_scenario()).diagram)
    hw_in, hw_out = _port_names(make_hardware_station(hw_scenario, DrakeLcm("memq://")).diagram)
    assert hw_in == sim_in
    # The camera driver sends clouds, so the hardware has no depth image (documented); the watchdog's
    # report is hardware-only.
    expected = {n for n in sim_out if not n.startswith("sim_only.")} - {"camera0.depth_image"}
    assert hw_out - {"hardware.status"} == expected
    assert "hardware.status" in hw_out
    assert not any(n.startswith("sim_only") for n in hw_in | hw_out)


def test_builder_dispatches_and_rejects_hardware_without_lcm(hw_scenario):
    assert isinstance(make_station(hw_scenario, lcm=DrakeLcm("memq://")), HardwareStation)
    with pytest.raises(ValueError, match="needs an LCM instance"):
        make_station(hw_scenario)
    with pytest.raises(ValueError, match="hardware"):
        make_hardware_station(dc.replace(hw_scenario, hardware=None), DrakeLcm("memq://"))
    # (make_station(sim scenario) -> SimStation: see the port-name test, which builds it.)


def test_builder_makes_the_sim_station_without_a_hardware_section():
    assert isinstance(make_station(load_scenario()), SimStation)


def _eval_message(system, *inputs):
    ctx = system.CreateDefaultContext()
    for i, value in enumerate(inputs):
        system.get_input_port(i).FixValue(ctx, value)
    return system.get_output_port(0).Eval(ctx)


def test_allegro_sender_and_receiver_round_trip_by_joint_name_over_memq_lcm():
    names = list(reversed(ALLEGRO_JOINT_NAMES))  # a driver that orders its joints differently
    q = 0.01 * (1 + np.arange(16))  # distinct values, our order
    v = -0.1 * (1 + np.arange(16))
    lcm = DrakeLcm("memq://")
    received = {}
    lcm.Subscribe("ALLEGRO_COMMAND", lambda data: received.__setitem__("cmd", lcmt_allegro_command.decode(data)))
    lcm.Subscribe("ALLEGRO_STATUS", lambda data: received.__setitem__("status", lcmt_allegro_status.decode(data)))
    lcm.Publish("ALLEGRO_COMMAND", _eval_message(lcm_allegro.AllegroCommandSender(names), q).encode())
    lcm.Publish("ALLEGRO_STATUS", _eval_message(lcm_allegro.AllegroStatusSender(names), np.r_[q, v], q).encode())
    assert lcm.HandleSubscriptions(0) == 2

    assert np.allclose(received["cmd"].joint_position, q[::-1])  # message order is the driver's
    assert received["cmd"].num_torques == 0
    q_cmd = lcm_allegro.AllegroCommandReceiver(np.zeros(16), names)
    ctx = q_cmd.CreateDefaultContext()
    q_cmd.get_input_port().FixValue(ctx, lcmt_allegro_command())  # what a subscriber gives before a message
    assert np.array_equal(q_cmd.get_output_port().Eval(ctx), np.zeros(16))  # holds its initial position
    q_cmd.get_input_port().FixValue(ctx, received["cmd"])
    assert np.allclose(q_cmd.get_output_port().Eval(ctx), q)

    assert np.allclose(received["status"].joint_position_measured, q[::-1])
    x = _eval_message(lcm_allegro.AllegroStatusReceiver(names), received["status"])
    assert np.allclose(x, np.r_[q, v])
    assert np.array_equal(_eval_message(lcm_allegro.AllegroStatusReceiver(names), lcmt_allegro_status()),
                          np.zeros(32))  # zeros until a status arrives
    with pytest.raises(ValueError, match="16 distinct names"):
        lcm_allegro.AllegroCommandSender(["joint_0"] + names[1:-1] + ["thumb"])


def _cloud_message(p, frame_name, point_step=16):
    msg = lcmt_point_cloud()
    msg.frame_name, msg.width, msg.height, msg.point_step = frame_name, p.shape[1], 1, point_step
    msg.row_step = point_step * p.shape[1]
    for k, axis in enumerate("xyz"):
        f = lcmt_point_cloud_field()
        f.name, f.byte_offset, f.datatype, f.count = axis, 4 * k, lcmt_point_cloud_field.FLOAT32, 1
        msg.fields.append(f)
    msg.num_fields = 3
    rows = np.zeros((p.shape[1], point_step // 4), np.float32)
    rows[:, :3] = p.T
    msg.data = rows.tobytes()
    msg.data_size = len(msg.data)
    return msg


def test_point_cloud_decoding_frames_and_padding():
    p = np.array([[0.1, 0.2, np.nan], [0.0, -0.5, 1.0], [1.0, 2.0, 3.0]])
    X_WC = RigidTransform([1.0, 2.0, 3.0])
    assert np.allclose(decode_point_cloud(_cloud_message(p, "world"), X_WC), p[:, :2], atol=1e-6)
    assert np.allclose(decode_point_cloud(_cloud_message(p, "camera0"), X_WC), p[:, :2] + [[1], [2], [3]],
                       atol=1e-6)


@pytest.fixture(scope="module")
def loop(hw_scenario):
    """Emulator + hardware station in one diagram on one memq LCM (one LcmInterfaceSystem pumps it)."""
    sc = hw_scenario
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(DrakeLcm("memq://")))
    emulator = builder.AddSystem(make_station_emulator(sc, bus).diagram)
    station = builder.AddSystem(make_hardware_station(sc, bus).diagram)
    q_panda = np.array(sc.q_home_panda)
    q_panda[6] += 0.05
    q_hand = np.array(sc.q_home_allegro) + 0.01 * (1 + np.arange(16))  # distinct per joint
    for name, q in (("panda.position_commanded", q_panda), ("allegro.position_commanded", q_hand)):
        builder.Connect(builder.AddSystem(ConstantVectorSource(q)).get_output_port(), station.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(LOOP_DURATION)
    ctx = simulator.get_context()

    def read(system, name):
        return system.GetOutputPort(name).Eval(system.GetMyContextFromRoot(ctx))

    return sc, q_panda, q_hand, read, emulator, station


def test_commands_move_the_emulated_robot_and_status_reports_it_back(loop):
    sc, q_panda, q_hand, read, emulator, station = loop
    x_hand, x_hand_sim = read(station, "allegro.state_estimated"), read(emulator, "sim_only.allegro.state_estimated")
    x_panda, x_panda_sim = read(station, "panda.state_estimated"), read(emulator, "sim_only.panda.state_estimated")
    # The report is the simulated state, at most one status period old: within what each joint moves in a
    # period at its current speed (the rate-limited hand command is still being tracked here).
    lag = sc.hardware.emulator_status_period * np.abs(x_hand_sim[16:])
    assert (np.abs(x_hand[:16] - x_hand_sim[:16]) < 1.2 * lag + 1e-3).all()
    assert np.abs(x_panda[:7] - x_panda_sim[:7]).max() < 1e-3
    # Each hand joint moved most of the way to its own (distinct) command: the names map through.
    moved = (x_hand[:16] - sc.q_home_allegro) / (q_hand - sc.q_home_allegro)
    assert np.all((moved > 0.7) & (moved < 1.15)), moved
    # The arm moved joint 7 toward its command and held the others.
    assert 0.5 < (x_panda[6] - sc.q_home_panda[6]) / 0.05 < 1.15
    assert np.abs(x_panda[:6] - q_panda[:6]).max() < 2e-3


def test_point_cloud_arrives_through_lcm_in_world_frame(loop):
    sc, _, _, read, emulator, station = loop
    p_hw = read(station, "camera0.point_cloud").xyzs()
    p_sim = read(emulator, "sim_only.camera0.point_cloud").xyzs()
    p_sim = p_sim[:, np.isfinite(p_sim).all(axis=0)]
    assert p_hw.shape[1] > 10000
    assert abs(p_hw.shape[1] - p_sim.shape[1]) < 0.02 * p_sim.shape[1]
    assert np.allclose(np.median(p_hw, axis=1), np.median(p_sim, axis=1), atol=2e-3)
    assert np.mean(np.abs(p_hw[2]) < 2e-3) > 0.3  # the table top, z = 0 in W


def _status_messages(t, q_arm):
    from drake import lcmt_panda_status

    panda = lcmt_panda_status()
    panda.utime, panda.num_joints, panda.joint_position = int(round(t * 1e6)), 7, list(q_arm)
    hand = lcmt_allegro_status()
    hand.utime, hand.num_joints, hand.joint_position_measured = int(round(t * 1e6)), 16, [0.0] * 16
    return panda, hand


def test_watchdog_passes_commands_until_the_status_stops_then_holds_the_last_measured_position():
    from dexgrasp_system.station.watchdog import StatusWatchdog

    wd = StatusWatchdog(timeout_s=0.1, startup_timeout_s=0.5, period=0.01)
    simulator = Simulator(wd)
    ctx = simulator.get_mutable_context()
    q_cmd, q_hand = np.full(7, 0.1), np.full(16, 0.2)
    wd.GetInputPort("panda.position_commanded").FixValue(ctx, q_cmd)
    wd.GetInputPort("allegro.position_commanded").FixValue(ctx, q_hand)
    for k in range(1, 21):  # status every 10 ms, the arm measured a little behind its command
        panda, hand = _status_messages(0.01 * k, q_cmd - 0.001 * k)
        wd.GetInputPort("panda_status").FixValue(ctx, panda)
        wd.GetInputPort("allegro_status").FixValue(ctx, hand)
        simulator.AdvanceTo(0.01 * k)
        assert wd.GetOutputPort("status").Eval(ctx).ok
        np.testing.assert_array_equal(wd.GetOutputPort("panda.position").Eval(ctx), q_cmd)
    simulator.AdvanceTo(0.35)  # no new message since t = 0.2
    status = wd.GetOutputPort("status").Eval(ctx)
    assert not status.ok and 0.28 < status.tripped_at_s <= 0.32  # 0.1 s after the last message, to a tick
    assert status.reason.startswith("status stale (PANDA_STATUS 0.1") and "ALLEGRO_STATUS" in status.reason
    wd.GetInputPort("panda.position_commanded").FixValue(ctx, q_cmd + 1.0)  # later commands are ignored
    np.testing.assert_array_equal(wd.GetOutputPort("panda.position").Eval(ctx), q_cmd - 0.02)
    np.testing.assert_array_equal(wd.GetOutputPort("allegro.position").Eval(ctx), q_hand)
    # Latched: a status that comes back does not release it.
    panda, hand = _status_messages(0.4, q_cmd)
    wd.GetInputPort("panda_status").FixValue(ctx, panda)
    wd.GetInputPort("allegro_status").FixValue(ctx, hand)
    simulator.AdvanceTo(0.45)
    assert wd.GetOutputPort("status").Eval(ctx).reason == status.reason


def test_watchdog_trips_when_no_status_ever_arrives():
    from drake import lcmt_panda_status

    from dexgrasp_system.station.watchdog import StatusWatchdog

    wd = StatusWatchdog(timeout_s=0.1, startup_timeout_s=0.5, period=0.01)
    simulator = Simulator(wd)
    ctx = simulator.get_mutable_context()
    wd.GetInputPort("panda.position_commanded").FixValue(ctx, np.zeros(7))
    wd.GetInputPort("allegro.position_commanded").FixValue(ctx, np.zeros(16))
    wd.GetInputPort("panda_status").FixValue(ctx, lcmt_panda_status())
    wd.GetInputPort("allegro_status").FixValue(ctx, lcmt_allegro_status())
    simulator.AdvanceTo(0.45)
    assert wd.GetOutputPort("status").Eval(ctx).ok
    simulator.AdvanceTo(0.6)
    assert "no PANDA_STATUS message in 0.5" in wd.GetOutputPort("status").Eval(ctx).reason


def test_emulate_hardware_cli_smoke_test_on_memq(capsys):
    from dexgrasp_system import emulate_hardware

    assert emulate_hardware.main(["--lcm-url", "memq://", "--duration", "0.05", "--realtime-rate", "0"]) == 0
    captured = capsys.readouterr()
    assert "memq:// is in-process" in captured.err and "PANDA_STATUS': 11" in captured.out
    assert emulate_hardware.main(["--station", str(paths.STATIONS_DIR / "sim.yaml"), "--lcm-url", "memq://",
                                  "--duration", "0.05"]) == 2
    assert emulate_hardware.parse_args([]).lcm_url is None  # i.e. the scenario's hardware.lcm_url

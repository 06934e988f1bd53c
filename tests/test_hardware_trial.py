"""The pick-and-rotate trial through the hardware interface against the in-process emulator.

Never multicast: every DrakeLcm here is "memq://" (in-process). The planner is a fixed list of two
grasps in O on the default box (what cloud_heuristic_planner gives for it, rounded): the first is not
feasible, the second is, so the feasibility search and its attempt count are exercised as well.
"""

from __future__ import annotations

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.lcm import DrakeLcm

from dexgrasp_system import paths
from dexgrasp_system.robot_models import PANDA_JOINT_NAMES, joint_velocity_limits
from dexgrasp_system.station.pick_and_rotate import run_trial, run_trial_with_emulator
from dexgrasp_system.station.planner_system import GraspPlannerSystem, ObservedCloud
from dexgrasp_system.station.scenario import load_scenario

BOX_GRASPS_O = np.array([
    [-0.04008, -0.07205, 0.05851, 0.36486, 0.92406, -0.11393, 0.91713, -0.33561, 0.21502,
     0.0, 1.08, 1.08, 1.08, 0.0, 1.02, 1.02, 1.02, 0.0, 1.16, 1.16, 1.16, 0.70, 0.0, 0.40, 0.40],
    [-0.08657, -0.00433, -0.04390, 0.85261, 0.49496, 0.16753, -0.42004, 0.45846, 0.78319,
     0.0, 0.84, 0.84, 0.84, 0.0, 0.82, 0.82, 0.82, 0.0, 0.84, 0.84, 0.84, 0.76, 0.0, 0.46, 0.46],
])
STALL_AT_S = 1.0  # trial time at which the emulator stops (during the move to above the pre-grasp)


def fixed_plan(p_OP):
    return BOX_GRASPS_O.copy(), 0.5


def no_grasps(p_OP):
    return np.zeros((0, 25)), 0.5


@pytest.fixture(scope="module")
def hw_scenario():
    return load_scenario(paths.STATIONS_DIR / "hardware.yaml")


def _record(lcm, channel, lcm_type):
    seen = []
    lcm.Subscribe(channel, lambda data: seen.append(lcm_type.decode(data)))
    return seen


def test_planner_system_plans_once_per_trigger():
    from pydrake.systems.analysis import Simulator

    calls = []

    def plan(p_OP):
        calls.append(len(p_OP))
        return BOX_GRASPS_O, 1.25, np.array([0.9, 0.1])

    system = GraspPlannerSystem(plan, period=0.01)
    simulator = Simulator(system)
    ctx = simulator.get_mutable_context()
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.5, 0.1, 0.08]
    system.GetInputPort("cloud").FixValue(ctx, ObservedCloud(np.zeros((7, 3)), X_WO, 7))
    trigger = system.GetInputPort("trigger")
    trigger.FixValue(ctx, [0.0])
    simulator.AdvanceTo(0.05)
    assert calls == [] and system.GetOutputPort("grasps").Eval(ctx).request == 0
    trigger.FixValue(ctx, [1.0])
    simulator.AdvanceTo(0.2)
    for _ in range(5):
        out = system.GetOutputPort("grasps").Eval(ctx)
    assert calls == [7]  # once for the trigger, not per step or evaluation
    assert out.request == 1 and out.planner_ms == 1.25 and np.allclose(out.scores, [0.9, 0.1])
    np.testing.assert_allclose(out.grasps_W[:, :3], BOX_GRASPS_O[:, :3] + X_WO[:3, 3])  # R_WO = I here
    trigger.FixValue(ctx, [2.0])
    simulator.AdvanceTo(0.3)
    assert calls == [7, 7] and system.GetOutputPort("grasps").Eval(ctx).request == 2


def test_planner_system_in_the_background_answers_later_and_the_simulation_goes_on():
    """On the hardware the planner runs on a worker thread: simulated time (the control loop) advances while
    it works, the answer stays the old one until it is done, and then arrives exactly once."""
    import threading

    from pydrake.systems.analysis import Simulator

    release, started, calls = threading.Event(), threading.Event(), []

    def plan(p_OP):
        started.set()
        assert release.wait(10.0)
        calls.append(len(p_OP))
        return BOX_GRASPS_O, 2.0

    system = GraspPlannerSystem(plan, period=0.01, background=True)
    simulator = Simulator(system)
    ctx = simulator.get_mutable_context()
    system.GetInputPort("cloud").FixValue(ctx, ObservedCloud(np.zeros((5, 3)), np.eye(4), 5))
    system.GetInputPort("trigger").FixValue(ctx, [1.0])
    simulator.AdvanceTo(0.02)
    assert started.wait(10.0)
    simulator.AdvanceTo(0.5)  # 50 updates while the planner is still working
    assert system.busy(ctx) and system.GetOutputPort("grasps").Eval(ctx).request == 0 and calls == []
    release.set()
    for _ in range(200):  # the worker finishes in wall time; the update picks it up at the next period
        simulator.AdvanceTo(ctx.get_time() + 0.01)
        if not system.busy(ctx):
            break
    out = system.GetOutputPort("grasps").Eval(ctx)
    assert out.request == 1 and len(out.grasps_O) == 2 and out.planner_ms == 2.0 and calls == [5]
    simulator.AdvanceTo(ctx.get_time() + 0.2)
    assert calls == [5]  # answered once
    system.shutdown()


def test_planner_system_reports_a_failing_planner():
    from pydrake.systems.analysis import Simulator

    def plan(p_OP):
        raise RuntimeError("no weights")

    system = GraspPlannerSystem(plan)
    simulator = Simulator(system)
    ctx = simulator.get_mutable_context()
    system.GetInputPort("cloud").FixValue(ctx, ObservedCloud())
    system.GetInputPort("trigger").FixValue(ctx, [1.0])
    simulator.AdvanceTo(0.05)
    out = system.GetOutputPort("grasps").Eval(ctx)
    assert out.request == 1 and out.error == "RuntimeError: no weights" and len(out.grasps_O) == 0
    with pytest.raises(ValueError, match="exactly one"):
        GraspPlannerSystem()


def test_hardware_trial_without_candidates_reports_it_and_the_lcm_traffic_flows(hw_scenario):
    lcm = DrakeLcm("memq://")
    out = run_trial_with_emulator(hw_scenario, plan=no_grasps, lcm=lcm)
    assert out["success"] is False and out["outcome"] == "no feasible grasp", out["failure_reason"]
    assert out["failure_reason"] == "no feasible grasp: the planner gave no candidates"
    assert out["object_points"] > 1000 and out["num_candidates"] == 0 and out["ik_attempts"] == 0
    counts = out["lcm_messages"]
    hw = hw_scenario.hardware
    for channel in (hw.panda_command_channel, hw.panda_status_channel, hw.allegro_command_channel,
                    hw.allegro_status_channel, hw.point_cloud_channel):
        assert counts[channel] >= 1, counts
    assert out["hardware_status"]["ok"] is True


def test_commands_keep_flowing_while_a_slow_planner_works_and_the_watchdog_never_trips(hw_scenario):
    """On the hardware path the planner runs off the control loop: while a planner that takes 2 s of wall
    time works, PANDA_COMMAND and ALLEGRO_COMMAND keep arriving, one per command period, and the status
    watchdog stays quiet. (Planning inside the control loop's update would send none in that window.)"""
    import time

    lcm = DrakeLcm("memq://")
    hw = hw_scenario.hardware
    seen = {hw.panda_command_channel: [], hw.allegro_command_channel: []}
    types = {hw.panda_command_channel: lcmt_panda_command}
    from drake import lcmt_allegro_command

    types[hw.allegro_command_channel] = lcmt_allegro_command
    for channel, got in seen.items():
        lcm.Subscribe(channel, lambda data, c=channel, got=got: got.append(
            (time.perf_counter(), types[c].decode(data).utime)))
    window = {}

    def slow_plan(p_OP):
        window["start"] = time.perf_counter()
        time.sleep(2.0)
        window["end"] = time.perf_counter()
        return np.zeros((0, 25)), 2000.0

    out = run_trial_with_emulator(hw_scenario, plan=slow_plan, lcm=lcm)
    lcm.HandleSubscriptions(0)
    assert out["outcome"] == "no feasible grasp", out["failure_reason"]  # not a controller error
    assert out["hardware_status"]["ok"] is True and out["hardware_status"]["tripped_at_s"] is None
    assert out["phases_s"]["plan"]["wall_s"] >= 2.0
    period_us = round(hw.command_period * 1e6)
    for channel, got in seen.items():
        during = [u for t, u in got if window["start"] < t < window["end"]]
        assert len(during) >= 10, (channel, len(during))  # the stream went on while the planner slept
        utime = np.array([u for _, u in got])
        assert (np.abs(np.diff(utime) - period_us) <= 1).all(), channel  # one per period (1 us: rounding), none missing


def test_stale_status_aborts_the_trial_and_the_arm_holds_its_last_measured_position(hw_scenario):
    lcm = DrakeLcm("memq://")
    hw = hw_scenario.hardware
    commands = _record(lcm, hw.panda_command_channel, lcmt_panda_command)
    statuses = _record(lcm, hw.panda_status_channel, lcmt_panda_status)
    out = run_trial_with_emulator(hw_scenario, plan=fixed_plan, lcm=lcm, stall_emulator_at=STALL_AT_S)
    lcm.HandleSubscriptions(0)
    assert out["success"] is False and out["outcome"] == "controller error"
    assert out["failure_reason"].startswith("controller error: status stale ("), out["failure_reason"]
    assert hw.panda_status_channel in out["failure_reason"]
    assert out["chosen_index"] == 1  # the motion had started
    tripped = out["hardware_status"]["tripped_at_s"]
    assert tripped is not None and STALL_AT_S < tripped < STALL_AT_S + 2 * hw.status_timeout_s
    assert out["sim_time_s"] >= tripped
    # After the trip the commands go to the last measured position, at most one period's velocity limit
    # per step (CommandRateLimiter), and end there exactly: the arm holds where it was last seen.
    last_measured = np.array(statuses[-1].joint_position)
    q = np.array([c.joint_position for c in commands])
    utime = np.array([c.utime for c in commands])
    after = q[utime > round(tripped * 1e6)]
    assert len(after) >= 5 and (utime <= round(tripped * 1e6)).sum() > 100
    np.testing.assert_array_equal(after[-1], last_measured)
    dist = np.abs(after - last_measured).max(axis=1)
    assert (np.diff(dist) <= 1e-12).all()  # never away from the hold
    v_max = joint_velocity_limits(PANDA_JOINT_NAMES)
    assert (np.abs(np.diff(q, axis=0)) <= v_max * hw.command_period + 1e-9).all()  # the whole stream: no jump


@pytest.mark.slow
def test_hardware_trial_matches_a_direct_sim_trial(hw_scenario):
    """The whole trial through LCM + emulator, and the same trial on the simulated station (about 2 min)."""
    from dexgrasp_system.station.sim_station import make_sim_station

    lcm = DrakeLcm("memq://")
    hw_out = run_trial_with_emulator(hw_scenario, plan=fixed_plan, lcm=lcm)
    sim_scenario = load_scenario()
    sim_out = run_trial(make_sim_station(sim_scenario), sim_scenario, plan=fixed_plan)
    for out in (hw_out, sim_out):
        assert out["success"] is True, out["failure_reason"]
        assert out["outcome"] == "success" and out["chosen_index"] == 1 and out["num_candidates"] == 2
        assert set(out["phases_s"]) >= {"observe", "plan", "feasibility", "to_above", "approach", "grasp", "close",
                                        "lift", "carry", "rotate_up", "rotate_down", "hold"}
    assert hw_out["ik_attempts"] == sim_out["ik_attempts"]
    np.testing.assert_allclose(hw_out["chosen_grasp_W"], sim_out["chosen_grasp_W"], atol=2e-3)
    # The motion (every phase after feasibility) is the same trajectory on both. On the hardware station
    # observe waits for the emulator's next cloud and plan / feasibility run off the control loop while
    # the hold is commanded, so how much simulated time they take follows the wall time they take
    # (machine load): those phases only must not be shorter than the direct simulation's.
    waiting = ("observe", "plan", "feasibility")
    assert list(hw_out["phases_s"]) == list(sim_out["phases_s"])
    for name, hw_phase in hw_out["phases_s"].items():
        sim_s = sim_out["phases_s"][name]["sim_s"]
        if name in waiting:
            assert hw_phase["sim_s"] >= sim_s - 1e-9, name
        else:
            assert hw_phase["sim_s"] == pytest.approx(sim_s, abs=hw_scenario.hardware.command_period), name
    counts = hw_out["lcm_messages"]
    hw = hw_scenario.hardware
    steps = hw_out["sim_time_s"] / hw.command_period
    for channel in (hw.panda_command_channel, hw.allegro_command_channel, hw.panda_status_channel,
                    hw.allegro_status_channel):
        assert counts[channel] > 0.9 * steps, counts
    assert counts[hw.point_cloud_channel] > 0.9 * hw_out["sim_time_s"] / hw.emulator_camera_period
    assert hw_out["hardware_status"]["ok"] is True


def _cloud(p_W):
    from pydrake.perception import PointCloud

    cloud = PointCloud(len(p_W))
    cloud.mutable_xyzs()[:] = np.asarray(p_W, np.float32).T
    return cloud


def test_vision_judge_decides_from_the_cloud_after_the_rotation(hw_scenario, rng):
    from dexgrasp_system.station.judges import VisionJudge

    judge = VisionJudge(hw_scenario.hardware.X_WC.GetDeterministicValue(), min_points=200, radius_m=0.08)
    q_grasp = np.array(hw_scenario.q_home_panda)
    q_after = q_grasp.copy()
    q_after[[0, 6]] += [0.3, 1.5]  # turned: the held object goes with the hand
    memo = judge.start(None, q_grasp)
    assert judge.check("rotation", _cloud(np.zeros((1, 3))), q_after, memo) == "no grasp was recorded"
    p_WO = judge._X_WH(q_grasp).multiply([0.08, 0.0, 0.05])  # in front of the palm (the IK plant's FK)
    memo = judge.grasped(memo, p_WO, q_grasp)
    g = np.arange(-0.3, 0.3, 0.005)
    table = np.stack(np.meshgrid(g + 0.55, g, [0.0]), axis=-1).reshape(-1, 3)
    assert judge.check("lift", _cloud(table), q_after, memo) == ""  # only the verdict looks
    p_HO = judge._X_WH(q_grasp).inverse().multiply(p_WO)
    held = judge._X_WH(q_after).multiply(p_HO) + rng.normal(scale=0.02, size=(500, 3))
    assert judge.check("rotation", _cloud(np.concatenate([table, held])), q_after, memo) == ""
    assert judge.check("rotation", _cloud(table), q_after, memo).startswith("the camera sees 0 points near the hand")
    box = rng.uniform([0.52, -0.045, 0.01], [0.58, 0.045, 0.12], size=(3000, 3))  # fell back onto the table
    assert judge.check("rotation", _cloud(np.concatenate([table, box])), q_after, memo) == \
        "the camera sees an object on the table"


def test_hardware_trial_without_a_robot_is_a_controller_error(hw_scenario):
    import dataclasses as dc

    from dexgrasp_system.station.hardware_station import make_hardware_station

    sc = dc.replace(hw_scenario, hardware=dc.replace(hw_scenario.hardware, status_startup_timeout_s=0.2))
    out = run_trial(make_hardware_station(sc, DrakeLcm("memq://")), sc, plan=fixed_plan)  # nobody publishes
    assert out["success"] is False and out["outcome"] == "controller error"
    assert out["failure_reason"].startswith("controller error: no robot status within 0.2 s")


@pytest.mark.parametrize("clearance_m, outcome", [(1.0, "collision with the table"), (1e-3, "controller error")])
def test_tracking_error_aborts_as_a_table_collision_near_the_table_else_a_controller_error(clearance_m, outcome):
    """A tracking bound far below the normal lag trips at once; where the hand is decides the outcome."""
    import dataclasses as dc

    from dexgrasp_system.station.pick_and_rotate import load_trial_config
    from dexgrasp_system.station.sim_station import make_sim_station

    sc = load_scenario()
    cfg = dc.replace(load_trial_config(), max_tracking_error_rad=0.01, table_clearance_m=clearance_m)
    out = run_trial(make_sim_station(sc), sc, plan=fixed_plan, config=cfg)
    assert out["outcome"] == outcome and "panda_joint" in out["failure_reason"], out["failure_reason"]
    assert out["failure_reason"].endswith("to_above") and out["sim_time_s"] < 1.0

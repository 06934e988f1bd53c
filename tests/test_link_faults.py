"""The robot link's guards and the fault-injecting link (simulation only, memq:// only).

References are independent of the code under test: hand-built messages with known defects, the URDF's
velocity limits times the command period, and message sequences whose delivered order is known.
"""

from __future__ import annotations

import numpy as np
import pytest
from drake import lcmt_allegro_status, lcmt_panda_command, lcmt_panda_status
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from dexgrasp_system import paths
from dexgrasp_system.station.link_faults import FaultSpec, FaultSpecError, FaultyLink
from dexgrasp_system.station.link_guard import PANDA_ARRAYS, CommandRateLimiter, StatusGuard, status_problem
from dexgrasp_system.station.scenario import load_scenario


@pytest.fixture(scope="module")
def hw():
    return load_scenario(paths.STATIONS_DIR / "hardware.yaml").hardware


def panda_status(utime, q=None, n=7):
    msg = lcmt_panda_status()
    msg.utime, msg.num_joints = int(utime), n
    for name in PANDA_ARRAYS:
        setattr(msg, name, [0.0] * n)
    msg.joint_position = list(np.full(n, 0.1) if q is None else q)
    return msg


# --- StatusGuard ---------------------------------------------------------------------------------

def test_status_problem_names_each_defect():
    ok = panda_status(1000)
    assert status_problem(ok, 7, PANDA_ARRAYS) == ""
    assert "num_joints 6" in status_problem(panda_status(1000, n=6), 7, PANDA_ARRAYS)
    short = panda_status(1000)
    short.joint_velocity = [0.0] * 6
    assert status_problem(short, 7, PANDA_ARRAYS) == "joint_velocity has 6 values, expected 7"
    assert status_problem(panda_status(1000, q=[np.nan] + [0.0] * 6), 7, PANDA_ARRAYS) == "non-finite joint_position"
    inf_v = panda_status(1000)
    inf_v.joint_velocity = [np.inf] + [0.0] * 6
    assert status_problem(inf_v, 7, PANDA_ARRAYS) == "non-finite joint_velocity"
    assert "not positive" in status_problem(panda_status(0), 7, PANDA_ARRAYS)
    assert "not newer" in status_problem(ok, 7, PANDA_ARRAYS, last_utime=1000)
    assert "jumps" in status_problem(panda_status(1000 + 2_000_000), 7, PANDA_ARRAYS, last_utime=1000)


def test_status_guard_keeps_the_last_accepted_message_and_counts_rejections():
    guard = StatusGuard(lcmt_panda_status, 7, PANDA_ARRAYS, period=0.01)
    sim = Simulator(guard)
    ctx = sim.get_mutable_context()
    port = guard.GetInputPort("raw")
    port.FixValue(ctx, lcmt_panda_status())  # nothing received yet
    sim.AdvanceTo(0.015)
    assert guard.GetOutputPort("message").Eval(ctx).num_joints == 0
    assert guard.GetOutputPort("accepted").Eval(ctx)[0] == 0
    good = panda_status(5000, q=np.arange(7) * 0.1)
    port.FixValue(ctx, good)
    sim.AdvanceTo(0.025)
    assert guard.GetOutputPort("accepted").Eval(ctx)[0] == 1
    bad = [panda_status(6000, q=[np.nan] * 7), panda_status(7000, n=6), panda_status(4000), panda_status(0)]
    for k, msg in enumerate(bad):
        port.FixValue(ctx, msg)
        sim.AdvanceTo(0.035 + 0.01 * k)
        np.testing.assert_array_equal(guard.GetOutputPort("message").Eval(ctx).joint_position, good.joint_position)
    report = guard.report(ctx)
    assert report["rejected"] == 4 and "not positive" in report["last_reason"]
    newer = panda_status(8000, q=np.ones(7))
    port.FixValue(ctx, newer)
    assert guard.GetOutputPort("message").Eval(ctx).utime == 8000  # a newer valid message passes at once


# --- CommandRateLimiter --------------------------------------------------------------------------

def _limiter(v_max, period, q_measured, valid=1.0):
    lim = CommandRateLimiter(v_max, period)
    sim = Simulator(lim)
    ctx = sim.get_mutable_context()
    lim.GetInputPort("state").FixValue(ctx, np.concatenate([q_measured, np.zeros(len(q_measured))]))
    lim.GetInputPort("valid").FixValue(ctx, [valid])
    return lim, sim, ctx


def test_rate_limiter_starts_at_the_measured_position_and_ramps_at_the_velocity_limit():
    v, dt = np.array([1.0, 2.0]), 0.01
    lim, sim, ctx = _limiter(v, dt, np.array([0.3, -0.2]))
    lim.GetInputPort("command").FixValue(ctx, [1.305, -0.2])  # a 1.005 rad step on joint 0
    sim.Initialize()
    np.testing.assert_allclose(lim.GetOutputPort("command").Eval(ctx), [0.3, -0.2])  # where the arm is
    outs = []
    for k in range(0, 120):
        sim.AdvanceTo(k * dt + 1e-9)
        outs.append(lim.GetOutputPort("command").Eval(ctx).copy())
    outs = np.array(outs)
    assert (np.abs(np.diff(outs, axis=0)) <= v * dt + 1e-12).all()
    np.testing.assert_allclose(outs[0], [0.31, -0.2])  # the period at t = 0
    np.testing.assert_allclose(outs[99], [1.3, -0.2])  # 100 periods of 0.01 rad
    np.testing.assert_allclose(outs[100], [1.305, -0.2])  # then the last 5 mm
    assert lim.limited_steps(ctx) == 100
    lim.GetInputPort("command").FixValue(ctx, [np.nan, 0.0])  # never send NaN: hold
    sim.AdvanceTo(1.3)
    np.testing.assert_allclose(lim.GetOutputPort("command").Eval(ctx), [1.305, -0.2])


def test_rate_limiter_passes_commands_until_a_status_is_accepted():
    lim, sim, ctx = _limiter([1.0], 0.01, np.array([0.0]), valid=0.0)
    lim.GetInputPort("command").FixValue(ctx, [0.7])
    sim.AdvanceTo(0.02)
    assert lim.GetOutputPort("command").Eval(ctx)[0] == pytest.approx(0.7)
    with pytest.raises(ValueError, match="positive, finite"):
        CommandRateLimiter([1.0, 0.0], 0.01)


# --- FaultSpec and FaultyLink --------------------------------------------------------------------

@pytest.mark.parametrize("spec, match", [("status.drop", "TARGET.KIND=VALUE"), ("arm.drop=0.1", "unknown target"),
                                          ("status.melt=1", "unknown kind"), ("status.drop=x", "not a number"),
                                          ("status.drop=1.5", r"fraction in \[0, 1\]"),
                                          ("camera.stop=-1", "seconds >= 0"), ("status.delay=nan", "seconds >= 0")])
def test_fault_spec_errors_name_the_part(spec, match):
    with pytest.raises(FaultSpecError, match=match):
        FaultSpec.parse(spec)


def test_fault_spec_round_trips():
    spec = FaultSpec.parse("status.drop=0.2, camera.stop=3")
    assert [(f.target, f.kind, f.value) for f in spec.faults] == [("status", "drop", 0.2), ("camera", "stop", 3.0)]
    assert FaultSpec.parse(str(spec)) == spec


def _link(hw, spec, seed=0):
    robot, station = DrakeLcm("memq://"), DrakeLcm("memq://")
    link = FaultyLink(robot, station, hw, FaultSpec.parse(spec), seed)
    link.trial_offset = 0.0
    got = []
    station.Subscribe(hw.panda_status_channel, lambda data: got.append(lcmt_panda_status.decode(data)))
    station.Subscribe(hw.allegro_status_channel, lambda data: got.append(lcmt_allegro_status.decode(data)))

    def send(utimes, t=None):
        for u in utimes:
            link.now = u / 1e6 if t is None else t
            robot.Publish(hw.panda_status_channel, panda_status(u).encode())
            robot.HandleSubscriptions(0)
            link.deliver()
            station.HandleSubscriptions(0)
    return link, robot, station, got, send


def test_link_without_faults_passes_everything_in_order(hw):
    link, robot, station, got, send = _link(hw, "")
    send(range(1000, 11000, 1000))
    assert [m.utime for m in got] == list(range(1000, 11000, 1000))
    seen = []
    robot.Subscribe(hw.panda_command_channel, lambda data: seen.append(lcmt_panda_command.decode(data).utime))
    cmd = lcmt_panda_command()
    cmd.utime = 77
    station.Publish(hw.panda_command_channel, cmd.encode())
    link.forward_commands()
    robot.HandleSubscriptions(0)
    assert seen == [77]  # commands cross unchanged


@pytest.mark.parametrize("spec, expected", [
    ("status.drop=1", []),
    ("panda_status.duplicate=1", [1000, 1000, 2000, 2000, 3000, 3000, 4000, 4000]),
    ("status.reorder=1", [2000, 1000, 4000, 3000]),
    ("all.stop=0.0025", [1000, 2000]),  # (trial_offset 0 below: trial time = the emulator's)
    ("allegro_status.drop=1", [1000, 2000, 3000, 4000]),  # another channel's fault
    ("camera.drop=1", [1000, 2000, 3000, 4000]),
])
def test_link_faults_change_the_delivered_sequence_as_specified(hw, spec, expected):
    _, _, _, got, send = _link(hw, spec)
    send([1000, 2000, 3000, 4000])
    assert [m.utime for m in got] == expected


def test_link_delay_holds_messages_until_due(hw):
    link, _, station, got, send = _link(hw, "status.delay=0.05")
    send([1000], t=0.0)
    assert got == []
    link.now = 0.049
    link.deliver()
    station.HandleSubscriptions(0)
    assert got == []
    link.now = 0.05
    link.deliver()
    station.HandleSubscriptions(0)
    assert [m.utime for m in got] == [1000]


def test_link_corruptions(hw):
    _, _, _, got, send = _link(hw, "status.nan=1")
    send([1000])
    assert np.isnan(got[0].joint_position).all()
    _, _, _, got, send = _link(hw, "status.joint_count=1")
    send([1000])
    assert got[0].num_joints == 6 and len(got[0].joint_position) == 6 and len(got[0].joint_torque) == 6
    _, _, _, got, send = _link(hw, "status.utime=1")
    send([1000, 2000])
    assert [m.utime for m in got] == [0, 2000 + 10**12]


# --- Whole trials on the hardware path -----------------------------------------------------------

@pytest.fixture(scope="module")
def hw_scenario():
    return load_scenario(paths.STATIONS_DIR / "hardware.yaml")


def _trial(hw_scenario, spec):
    import sys
    from pathlib import Path

    from dexgrasp_system.station.pick_and_rotate import run_trial_with_emulator

    sys.path.insert(0, str(Path(__file__).parent))
    from test_hardware_trial import fixed_plan

    return run_trial_with_emulator(hw_scenario, plan=fixed_plan, lcm=DrakeLcm("memq://"), faults=spec)


def test_a_trial_through_many_mild_faults_succeeds_with_a_smooth_command_stream(hw_scenario):
    spec = ("status.drop=0.2,status.duplicate=0.2,status.reorder=0.1,status.nan=0.05,status.joint_count=0.05,"
            "status.utime=0.02,camera.drop=0.3")
    out = _trial(hw_scenario, spec)
    assert out["success"] is True, out["failure_reason"]
    hw = hw_scenario.hardware
    guards = out["link_guards"]
    assert guards[hw.panda_status_channel]["rejected"] > 50 and guards[hw.allegro_status_channel]["rejected"] > 50
    for arm in ("panda", "allegro"):
        assert out["command_steps"][arm]["max_step_ratio"] <= 1.0 + 1e-9
        assert out["command_steps"][arm]["non_finite"] == 0
    counts = out["link_faults"]["counts"]
    assert all(counts.get(k, 0) > 0 for k in ("drop", "duplicate", "reorder", "nan", "joint_count", "utime"))


def test_status_that_is_never_valid_is_a_controller_error_before_any_motion(hw_scenario):
    out = _trial(hw_scenario, "status.nan=1")
    assert out["outcome"] == "controller error"
    assert "latest message rejected: non-finite" in out["failure_reason"], out["failure_reason"]


def test_a_camera_that_never_delivers_is_a_named_controller_error(hw_scenario):
    out = _trial(hw_scenario, "camera.stop=0")
    assert out["outcome"] == "controller error" and out["chosen_index"] is None
    assert out["failure_reason"].startswith("controller error: camera: no point cloud accepted"), out["failure_reason"]
    assert out["command_steps"]["panda"]["max_step_ratio"] <= 1.0 + 1e-9


@pytest.mark.slow
def test_every_fault_of_the_bench_table_ends_in_success_or_a_controller_error():
    """The whole ``bench faults`` table (about 10 min): no crash, no hang, no jump, no NaN command."""
    from dexgrasp_system.bench.faults import FAULTS, ReplayedPlanner, fault_row

    planner = ReplayedPlanner()
    for name, spec in FAULTS:
        row = fault_row(name, spec, planner=planner)
        assert row["outcome"] in ("success", "controller error"), row
        assert row["max_step_ratio_panda"] <= 1.0 + 1e-9 and row["max_step_ratio_allegro"] <= 1.0 + 1e-9, row
        assert row["non_finite_commands"] == 0, row


@pytest.mark.parametrize("spec", ["", "camera.stop=3"])
def test_the_camera_judge_never_judges_from_a_stale_cloud(hw_scenario, spec):
    """The robot's own judge (VisionJudge, the camera cloud): with the camera stopped after the observation,
    the first check is a named controller error instead of a verdict from an old cloud."""
    import sys
    from pathlib import Path

    from dexgrasp_system.station.judges import VisionJudge
    from dexgrasp_system.station.pick_and_rotate import run_trial_with_emulator

    sys.path.insert(0, str(Path(__file__).parent))
    from test_hardware_trial import fixed_plan

    judge = VisionJudge(hw_scenario.hardware.X_WC.GetDeterministicValue())
    out = run_trial_with_emulator(hw_scenario, plan=fixed_plan, lcm=DrakeLcm("memq://"), judge=judge,
                                  faults=spec or None)
    if spec:
        assert out["outcome"] == "controller error", out["failure_reason"]
        assert out["failure_reason"].startswith("controller error: camera: the last cloud is ")
        assert out["failure_reason"].endswith("s old at the lift check")
    else:  # a live camera is judged from: the verdict is the judge's, whatever it is
        assert "camera" not in out["failure_reason"] and out["outcome"] != "controller error", out["failure_reason"]

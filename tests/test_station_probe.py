"""TrialProbe (station/probe.py) against hand-made poses: where the object went, and where the hand was
relative to the object, phase by phase."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import ContactResults

from dexgrasp_system.grasp.frames import rigid_transform_to_grasp
from dexgrasp_system.station.probe import TrialProbe, hand_errors
from dexgrasp_system.station.supervisor import TrialProgress

X_WM0 = RigidTransform(RollPitchYaw(0, 0, 0.3), [0.55, 0.0, 0.05])
X_MH_PLANNED = RigidTransform(RollPitchYaw(0.2, -0.4, 1.0), [0.0, -0.12, 0.06])
GRASP_W = rigid_transform_to_grasp(X_WM0 @ X_MH_PLANNED, np.zeros(16))


def test_hand_errors_against_a_known_offset():
    # measured: 1 cm along the object's y and 10 degrees about an arbitrary axis, both in M
    turn = RigidTransform(RollPitchYaw(np.radians(10), 0, 0), np.zeros(3))
    measured = RigidTransform([0.0, 0.01, 0.0]) @ X_MH_PLANNED @ turn
    errors = hand_errors(X_WM0.GetAsMatrix4(), GRASP_W, [("close", measured.GetAsMatrix4()),
                                                          ("grasp", X_MH_PLANNED.GetAsMatrix4())])
    assert errors["grasp"] == pytest.approx((0.0, 0.0), abs=1e-6)
    assert errors["close"] == pytest.approx((1.0, 10.0), abs=1e-6)


def _probe_at(simulator, t, phases, X_WM, X_WH):
    """Inputs as given for the probe's update at time t (its period is 1 s)."""
    probe, context = simulator.get_system(), simulator.get_mutable_context()
    probe.GetInputPort("body_poses").FixValue(context, [X_WM, X_WH])
    probe.GetInputPort("progress").FixValue(context, TrialProgress(phases_done=phases))
    simulator.AdvanceTo(t + 0.5)


def _simulator(**kwargs):
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(TrialProbe(object_body=0, hand_bodies={1: "hand_root"}, period=1.0, **kwargs))
    simulator.get_system().GetInputPort("contact_results").FixValue(simulator.get_mutable_context(), ContactResults())
    return simulator


def test_probe_records_hand_errors_and_hand_motion_per_phase():
    simulator = _simulator(hand_root=1)
    probe, context = simulator.get_system(), simulator.get_context()
    X_WH = X_WM0 @ X_MH_PLANNED
    _probe_at(simulator, 0.0, (), X_WM0, X_WH)
    _probe_at(simulator, 1.0, ("observe", "grasp"), X_WM0, X_WH)  # the hand where planned
    # while closing the object slides 2 cm along W's x and the hand is pushed 0.5 cm up
    X_WM1, X_WH1 = RigidTransform([0.02, 0, 0]) @ X_WM0, RigidTransform([0, 0, 0.005]) @ X_WH
    _probe_at(simulator, 2.0, ("observe", "grasp", "close"), X_WM1, X_WH1)
    s = probe.summary(context, GRASP_W)
    assert s["hand_error_cm"]["grasp"] == pytest.approx(0.0, abs=1e-6)
    # relative to the object, the hand moved by (-2 cm along x, +0.5 cm along z): sqrt(4.25) cm
    assert s["hand_error_cm"]["close"] == pytest.approx(np.sqrt(4.25), abs=0.01)
    assert s["hand_error_deg"]["close"] == pytest.approx(0.0, abs=0.05)
    assert s["hand_moved_cm"] == {"close": 0.5}
    assert s["object_moved_cm"]["close"] == 2.0 and s["contacts_after_close"] == {}
    assert set(probe.summary(context)) >= {"hand_error_cm", "hand_moved_cm"}
    assert probe.summary(context)["hand_error_cm"] == {}  # no grasp given: no errors


def test_probe_without_a_hand_root_reports_no_hand_errors():
    simulator = _simulator()
    _probe_at(simulator, 0.0, ("grasp",), X_WM0, X_WM0 @ X_MH_PLANNED)
    s = simulator.get_system().summary(simulator.get_context(), GRASP_W)
    assert s["hand_error_cm"] == {} and s["hand_moved_cm"] == {}


def test_first_touch_is_the_first_robot_contact_before_the_grasp_phase_ends(monkeypatch):
    simulator = _simulator(robot_bodies={1: "hand_root", 2: "panda_link7"})
    probe, context = simulator.get_system(), simulator.get_context()
    touching = iter([(), ("panda_link7",), ("hand_root", "panda_link7")])
    monkeypatch.setattr(probe, "_robot_touching", lambda ctx: next(touching))
    X_WH = X_WM0 @ X_MH_PLANNED
    _probe_at(simulator, 0.0, (), X_WM0, X_WH)  # observing: nothing touches
    _probe_at(simulator, 1.0, ("observe", "plan", "feasibility"), X_WM0, X_WH)  # during to_above: the arm
    _probe_at(simulator, 2.0, ("observe", "plan", "feasibility", "to_above"), X_WM0, X_WH)  # later: kept
    assert probe.summary(context)["first_touch"] == {"phase": "to_above", "t_s": 1.0, "bodies": ["panda_link7"]}


def test_touches_once_the_hand_reached_the_grasp_are_no_knock(monkeypatch):
    simulator = _simulator()
    probe = simulator.get_system()
    monkeypatch.setattr(probe, "_robot_touching", lambda ctx: ("hand_root",))
    done = ("observe", "plan", "feasibility", "to_above", "approach", "grasp")
    _probe_at(simulator, 0.0, done, X_WM0, X_WM0 @ X_MH_PLANNED)
    _probe_at(simulator, 1.0, (*done, "close"), X_WM0, X_WM0 @ X_MH_PLANNED)
    assert probe.summary(simulator.get_context())["first_touch"] is None

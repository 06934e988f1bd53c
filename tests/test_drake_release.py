"""A finished trial's Diagram is freed (drake_release.py), so long runs in one process do not grow.

pydrake keeps Python LeafSystems that declare ports alive (drake#23930); these tests notice when a
Drake upgrade changes that, in either direction, and that run_trial frees its whole diagram.
"""

from __future__ import annotations

import gc
import weakref

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from dexgrasp_system.drake_release import release_python_systems


class _Holder(LeafSystem):
    def __init__(self, payload):
        super().__init__()
        self.payload = payload
        self.DeclareVectorInputPort("u", 1)
        self.DeclareVectorOutputPort("y", 1, lambda context, output: output.SetFromVector([0.0]))


class _Payload:
    pass


def _diagram(payload):
    builder = DiagramBuilder()
    a = builder.AddSystem(_Holder(payload))
    b = builder.AddSystem(_Holder(None))
    builder.Connect(a.get_output_port(), b.get_input_port())
    builder.ExportInput(a.get_input_port())
    return builder.Build()


def test_release_frees_what_python_systems_hold():
    payload = _Payload()
    ref = weakref.ref(payload)
    diagram = _diagram(payload)
    del payload
    assert release_python_systems(diagram) == 2
    del diagram
    gc.collect()
    assert ref() is None


def test_without_release_pydrake_still_keeps_python_systems_alive():
    """If this fails, Drake frees Python systems by itself now: drake_release.py may be retired."""
    payload = _Payload()
    ref = weakref.ref(payload)
    diagram = _diagram(payload)
    del payload, diagram
    gc.collect()
    assert ref() is not None


def test_run_trial_frees_the_trial_and_station_diagrams():
    from dexgrasp_system.station.pick_and_rotate import run_trial
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario()
    station = make_sim_station(scenario)
    plant = weakref.ref(station.plant)
    out = run_trial(station, scenario, plan=lambda p_OP: (np.zeros((0, 25)), 0.1))
    assert out["outcome"] == "no feasible grasp"
    del station
    gc.collect()
    assert plant() is None

"""A finished trial's Diagram is freed (drake_release.py), so long runs in one process do not grow.

pydrake keeps Python LeafSystems that declare ports alive (drake#23930); these tests notice when a
Drake upgrade changes that, in either direction, and that run_trial frees its whole diagram.
"""

from __future__ import annotations

import gc
import weakref

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from dexgrasp_system.drake_release import ReleasableLeafSystem, release_python_systems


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


class _Callbacks(ReleasableLeafSystem):
    """Each way a system of the package hands C++ a callback: a bound method, a lambda on self, an event."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("u", 1)
        self.DeclareVectorOutputPort("y", 1, self._calc)
        self.DeclareVectorOutputPort("z", 1, lambda context, output: output.SetFromVector([self.gain]))
        self.DeclarePeriodicPublishEvent(0.1, 0.0, self._publish)
        self.gain, self.published = 2.0, 0

    def _calc(self, context, output):
        output.SetFromVector(self.get_input_port().Eval(context) * self.gain)

    def _publish(self, context):
        self.published += 1


def _callbacks_diagram():
    builder = DiagramBuilder()
    a, b = builder.AddSystem(_Callbacks()), builder.AddSystem(_Callbacks())
    builder.Connect(a.get_output_port(0), b.get_input_port())
    builder.ExportInput(a.get_input_port())
    return builder.Build(), a, b


def test_releasable_systems_work_as_leaf_systems():
    from pydrake.systems.analysis import Simulator

    diagram, a, b = _callbacks_diagram()
    simulator = Simulator(diagram)
    diagram.get_input_port().FixValue(simulator.get_mutable_context(), [1.5])
    simulator.AdvanceTo(0.35)
    context = simulator.get_context()
    np.testing.assert_allclose(b.get_output_port(0).Eval(b.GetMyContextFromRoot(context)), [6.0])  # 1.5 * 2 * 2
    np.testing.assert_allclose(a.get_output_port(1).Eval(a.GetMyContextFromRoot(context)), [2.0])
    assert a.published == b.published == 4  # t = 0, 0.1, 0.2, 0.3


def test_release_frees_releasable_systems_whole_but_not_plain_ones():
    """A plain LeafSystem's shell outlives release (its callbacks hold it: 0.5 MB per trial); a
    ReleasableLeafSystem's does not. If the second half fails, Drake frees them by itself now."""
    diagram, a, b = _callbacks_diagram()
    refs = [weakref.ref(a), weakref.ref(b), weakref.ref(diagram)]
    assert release_python_systems(diagram) == 2
    del diagram, a, b
    gc.collect()
    assert [r() for r in refs] == [None, None, None]

    plain = weakref.ref(_diagram(None).GetSystems()[0])
    gc.collect()
    assert plain() is not None


def test_a_released_system_says_so_when_it_is_used_again():
    import pytest

    diagram, a, _ = _callbacks_diagram()
    context = diagram.CreateDefaultContext()
    diagram.get_input_port().FixValue(context, [1.0])
    release_python_systems(diagram)
    with pytest.raises(RuntimeError, match="released"):
        a.get_output_port(0).Eval(a.GetMyContextFromRoot(context))


def test_run_trial_frees_the_trial_and_station_diagrams():
    from dexgrasp_system.station.pick_and_rotate import run_trial
    from dexgrasp_system.station.scenario import load_scenario
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario()
    station = make_sim_station(scenario)
    plant = weakref.ref(station.plant)
    before = _live_python_systems()
    out = run_trial(station, scenario, plan=lambda p_OP: (np.zeros((0, 25)), 0.1))
    assert out["outcome"] == "no feasible grasp"
    del station
    gc.collect()
    assert plant() is None
    assert _live_python_systems() <= before  # the trial's own systems are gone too, not only their diagram


def _live_python_systems() -> int:
    gc.collect()
    return sum(issubclass(type(o), LeafSystem) and not type(o).__module__.startswith("pydrake")
               for o in gc.get_objects())


def _rss_growth_per_build(add_plant, builds: int = 16) -> float:
    """Resident-memory growth (MB) per Panda + Allegro plant Diagram built with ``add_plant(builder)`` and
    dropped, after two warm-up builds; freed heap is returned to the OS before each reading."""
    import ctypes

    from dexgrasp_system import robot_models
    from dexgrasp_system.bench.soak import rss_mb

    libc = ctypes.CDLL("libc.so.6")

    def one():
        builder = DiagramBuilder()
        plant, _ = add_plant(builder)
        robot_models.add_robot(plant)
        plant.Finalize()
        builder.Build().CreateDefaultContext()
        gc.collect()
        libc.malloc_trim(0)

    one(), one()
    start = rss_mb()
    for _ in range(builds):
        one()
    return (rss_mb() - start) / builds


def test_add_plant_and_scene_graph_frees_its_diagram_where_pydrakes_helper_does_not():
    """Every plant in the package is made by add_plant_and_scene_graph. Its Diagram is freed (under 0.05
    MB per build); pydrake's AddMultibodyPlantSceneGraph keeps about 0.44 MB of each (drake 1.51). If the
    second assertion fails, Drake frees it by itself now and the helper may be retired."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    from dexgrasp_system.drake_release import add_plant_and_scene_graph

    assert _rss_growth_per_build(add_plant_and_scene_graph) < 0.05
    assert _rss_growth_per_build(lambda b: AddMultibodyPlantSceneGraph(b, 0.0)) > 0.2


def test_add_plant_and_scene_graph_applies_the_config_and_connects_geometry():
    from pydrake.geometry import Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction, MultibodyPlantConfig
    from pydrake.multibody.tree import SpatialInertia

    from dexgrasp_system.drake_release import add_plant_and_scene_graph

    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=0.002, contact_model="point", discrete_contact_approximation="sap",
                                  sap_near_rigid_threshold=0.25)
    plant, scene_graph = add_plant_and_scene_graph(builder, config)
    ball = plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(0.1, 0.02))
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(0.02), "ball", CoulombFriction(1.0, 1.0))
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.5]), Sphere(0.5), "ground",
                                    CoulombFriction(1.0, 1.0))
    plant.Finalize()
    diagram = builder.Build()
    assert (plant.get_name(), scene_graph.get_name()) == ("plant", "scene_graph")
    assert plant.time_step() == 0.002 and plant.get_sap_near_rigid_threshold() == 0.25
    assert plant.get_contact_model().name == "kPoint"
    context = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), ball, RigidTransform([0, 0, 0.019]))
    # the geometry query is wired: the ball, 1 mm into the ground, is one contact pair
    query = plant.get_geometry_query_input_port().Eval(plant.GetMyContextFromRoot(context))
    assert len(query.ComputePointPairPenetration()) == 1


def test_return_freed_memory_collects_garbage_cycles():
    """The per-trial hand-back runs Python's collector (the C heap's trim is glibc's and is not observable
    here): an unreachable reference cycle is gone after it."""
    from dexgrasp_system.drake_release import return_freed_memory

    a, b = _Payload(), _Payload()
    a.other, b.other = b, a
    ref = weakref.ref(a)
    gc.disable()
    try:
        del a, b
        assert ref() is not None
        return_freed_memory()
        assert ref() is None
    finally:
        gc.enable()


def test_trial_runner_gives_memory_back_after_a_trial_even_when_it_fails(monkeypatch):
    import pytest

    from dexgrasp_system.station import trial_runner

    def broken_trial(spec, meshcat):
        raise RuntimeError("the trial broke")

    calls = []
    monkeypatch.setattr(trial_runner, "return_freed_memory", lambda: calls.append(1))
    monkeypatch.setattr(trial_runner, "_run_trial", broken_trial)
    with pytest.raises(RuntimeError, match="the trial broke"):
        trial_runner.run_trial(trial_runner.TrialSpec())
    assert calls == [1]


def test_every_system_of_the_package_is_releasable():
    import importlib
    import pkgutil

    import dexgrasp_system

    for module in pkgutil.walk_packages(dexgrasp_system.__path__, "dexgrasp_system."):
        if module.name.endswith("__main__"):
            continue
        importlib.import_module(module.name)
    ours, stack = [], [LeafSystem]
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        if cls.__module__.startswith("dexgrasp_system.") and cls is not ReleasableLeafSystem:
            ours.append(cls)
    assert len(ours) >= 15
    assert [c.__qualname__ for c in ours if not issubclass(c, ReleasableLeafSystem)] == []

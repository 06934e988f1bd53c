"""Freeing a finished Drake Diagram whose Python systems pydrake would otherwise keep alive forever.

In drake 1.51 a Python ``LeafSystem`` that declares a port or an event is never freed: the C++ side
holds references (its stored callbacks, a hidden reference per port) that Python's garbage collector
cannot see (RobotLocomotion/drake#23930, #24162, #22515). Through pydrake's ref-cycle peers each such
system still reaches its DiagramBuilder and Diagram, so one finished trial kept its whole diagram alive:
the MultibodyPlant, the SceneGraph, the render engine and cameras, and whatever the systems hold (a
GraspPlanner with its weights). Measured: 34 MB per trial with the heuristic planner, 111 MB with a
learned one, in one process (``bench soak``).

``release_python_systems(diagram)`` clears the attributes of every Python-defined system in it (and in
its sub-diagrams), which drops those references. What then stays is the system itself, kept alive by the
callbacks it gave the C++ side (a bound method or a lambda holds ``self``): 0.5 MB per trial. So every
system of the package derives from ``ReleasableLeafSystem``, whose Declare* calls hand C++ a
``_Relay`` instead of the callback, and release empties the relays too; then the whole system is freed.
The diagram must not be used afterwards. tests/test_drake_release.py checks that it still frees a
diagram, so that a Drake upgrade that changes this is noticed.
"""

from __future__ import annotations

import functools
import types

from pydrake.systems.framework import Diagram, LeafSystem

# The LeafSystem methods that store a callback on the C++ side.
_CALLBACK_DECLARATIONS = (
    "DeclareVectorOutputPort", "DeclareAbstractOutputPort", "DeclareStateOutputPort",
    "DeclarePeriodicDiscreteUpdateEvent", "DeclarePeriodicUnrestrictedUpdateEvent", "DeclarePeriodicPublishEvent",
    "DeclareInitializationDiscreteUpdateEvent", "DeclareInitializationUnrestrictedUpdateEvent",
    "DeclareInitializationPublishEvent", "DeclarePerStepDiscreteUpdateEvent", "DeclarePerStepUnrestrictedUpdateEvent",
    "DeclarePerStepPublishEvent", "DeclareForcedPublishEvent", "DeclareForcedDiscreteUpdateEvent",
    "DeclareForcedUnrestrictedUpdateEvent",
)
_CALLBACK_TYPES = (types.FunctionType, types.MethodType, functools.partial)


class _Relay:
    """What C++ holds in place of a Python callback: calls it until ``release`` drops it."""

    __slots__ = ("fn",)

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, *args):
        if self.fn is None:
            raise RuntimeError("this system was released (drake_release.release_python_systems); its diagram "
                               "cannot be used again")
        return self.fn(*args)


def _relayed(name: str):
    base = getattr(LeafSystem, name)

    def declare(self, *args, **kwargs):
        relays = self.__dict__.setdefault("_drake_release_relays", [])

        def relay(a):
            if isinstance(a, _CALLBACK_TYPES):
                relays.append(_Relay(a))
                return relays[-1]
            return a

        return base(self, *map(relay, args), **{k: relay(v) for k, v in kwargs.items()})

    declare.__name__ = declare.__qualname__ = name
    declare.__doc__ = f"LeafSystem.{name}, with its callbacks relayed (drake_release.py)."
    return declare


class ReleasableLeafSystem(LeafSystem):
    """A LeafSystem that ``release_python_systems`` frees whole: its declared callbacks reach C++ through
    relays that release empties (see the module docstring). Use it as LeafSystem."""


for _name in _CALLBACK_DECLARATIONS:
    if hasattr(LeafSystem, _name):
        setattr(ReleasableLeafSystem, _name, _relayed(_name))


def release_python_systems(root) -> int:
    """Empties the relays and clears the ``__dict__`` of every Python-defined system in the Diagram
    ``root`` (recursively); returns how many. The diagram is unusable afterwards."""

    n, stack = 0, [root]
    while stack:
        system = stack.pop()
        if isinstance(system, Diagram):
            stack.extend(system.GetSystems())
        if not type(system).__module__.startswith("pydrake"):
            for relay in system.__dict__.get("_drake_release_relays", ()):
                relay.fn = None
            system.__dict__.clear()
            n += 1
    return n


def return_freed_memory() -> None:
    """Collects Python's garbage and hands the C heap's free pages back to the OS (glibc's malloc_trim;
    elsewhere only the collection). A finished trial frees tens of MB in pieces between live ones;
    without this the process's resident memory keeps that high-water mark (``bench soak``)."""
    import gc

    gc.collect()
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim():
    """glibc's malloc_trim, looked up once (find_library runs ldconfig), or None elsewhere."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):  # not glibc
        return None


def add_plant_and_scene_graph(builder, config=None):
    """``AddMultibodyPlant(config, builder)`` without its leak: returns (plant, scene_graph), added to
    ``builder`` and connected, named "plant" and "scene_graph". ``config``: a MultibodyPlantConfig
    (default: a continuous plant).

    In drake 1.51 a Diagram whose plant came from pydrake's AddMultibodyPlant or
    AddMultibodyPlantSceneGraph is never freed (0.44 MB per Panda + Allegro IK scene, measured in a loop);
    adding a SceneGraph and a MultibodyPlant made in Python with ``builder.AddSystem`` frees it
    (tests/test_drake_release.py)."""
    from pydrake.geometry import SceneGraph
    from pydrake.multibody.plant import ApplyMultibodyPlantConfig, MultibodyPlant, MultibodyPlantConfig

    config = config if config is not None else MultibodyPlantConfig(time_step=0.0)
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.set_name("scene_graph")
    plant = builder.AddSystem(MultibodyPlant(config.time_step))
    plant.set_name("plant")
    ApplyMultibodyPlantConfig(config, plant)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    builder.Connect(plant.get_geometry_pose_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    builder.Connect(scene_graph.get_query_output_port(), plant.get_geometry_query_input_port())
    return plant, scene_graph

"""Freeing a finished Drake Diagram whose Python systems pydrake would otherwise keep alive forever.

In drake 1.51 a Python ``LeafSystem`` that declares a port or an event is never freed: the C++ side
holds references (its stored callbacks, a hidden reference per port) that Python's garbage collector
cannot see (RobotLocomotion/drake#23930, #24162, #22515). Through pydrake's ref-cycle peers each such
system still reaches its DiagramBuilder and Diagram, so one finished trial kept its whole diagram alive:
the MultibodyPlant, the SceneGraph, the render engine and cameras, and whatever the systems hold (a
GraspPlanner with its weights). Measured: 34 MB per trial with the heuristic planner, 111 MB with a
learned one, in one process (``bench soak``).

``release_python_systems(diagram)`` clears the attributes of every Python-defined system in it (and in
its sub-diagrams), which drops those references; the C++ shells that stay behind are small. The
diagram must not be used afterwards. tests/test_drake_release.py checks that it still frees a
diagram, so that a Drake upgrade that changes this is noticed.
"""

from __future__ import annotations


def release_python_systems(root) -> int:
    """Clears the ``__dict__`` of every Python-defined system in the Diagram ``root`` (recursively);
    returns how many. The diagram is unusable afterwards."""
    from pydrake.systems.framework import Diagram

    n, stack = 0, [root]
    while stack:
        system = stack.pop()
        if isinstance(system, Diagram):
            stack.extend(system.GetSystems())
        if not type(system).__module__.startswith("pydrake"):
            system.__dict__.clear()
            n += 1
    return n

"""Handles an LCM bus's subscriptions from Python, with the GIL held: the hardware diagrams' LCM pump.

Drake's ``LcmInterfaceSystem`` handles an LCM's subscriptions inside ``Simulator.AdvanceTo``, which
pydrake runs with the Python GIL released. A Python handler (``DrakeLcm.Subscribe``) is then handed
its message as a Python ``bytes`` made without the GIL. When no other Python thread runs, nothing
notices. When one does, the two threads use the interpreter's allocator at once and the process
crashes: the hardware trial's planner and grasp selector run on worker threads (station/background.py)
while the trial's own message counters, the command-step meter, the fault-injecting link and the tests'
recorders are Python handlers. ``python tools/lcm_gil_race.py --pump interface`` reproduces it (a
segmentation fault within a few seconds, every time); ``--pump python`` (this module) runs clean.

``LcmPump`` handles the subscriptions from a per-step publish event of a Python system instead, so the
handlers run with the GIL held. Drake dispatches per-step publishes at the end of every step, before
the next step's event times are computed, so an ``LcmSubscriberSystem`` sees a message in the step
after the one in which it was handled, as it does with ``LcmInterfaceSystem``. A loop that runs the
Simulator in pieces (``AdvanceTo``) also calls ``lcm.HandleSubscriptions(0)`` itself before each piece
(station/pick_and_rotate.py), so that what arrived between pieces is seen from the piece's first step.
"""

from __future__ import annotations

from pydrake.systems.framework import EventStatus

from dexgrasp_system.drake_release import ReleasableLeafSystem


class LcmPump(ReleasableLeafSystem):
    """Calls ``lcm.HandleSubscriptions(0)`` at the end of every simulator step (see the module docstring).

    ``lcm``: a DrakeLcmInterface (DrakeLcm). The diagram's LcmPublisherSystems and LcmSubscriberSystems
    are given the same ``lcm``."""

    def __init__(self, lcm):
        super().__init__()
        if not hasattr(lcm, "HandleSubscriptions"):
            raise TypeError(f"LcmPump needs a DrakeLcmInterface, got {type(lcm).__name__}")
        self.lcm = lcm
        self.DeclarePerStepPublishEvent(self._pump)

    def handle(self) -> int:
        """Handles what is waiting now; returns how many messages were handled."""
        return int(self.lcm.HandleSubscriptions(0))

    def _pump(self, context):
        self.handle()
        return EventStatus.Succeeded()

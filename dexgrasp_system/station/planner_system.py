"""The grasp planner as a Drake system: plan once per trigger, hold the result.

``GraspPlannerSystem`` wraps any planner callable ``plan(p_OP (N, 3)) -> (grasps_O (B, 25) best first,
planner_ms)`` (or ``(grasps_O, planner_ms, scores (B,))``), e.g. ``GraspPlanner.plan`` wrapped as
trial_runner.make_planner does (a callable with ``takes_support_plane = True`` is called as
``plan(p_OP, plane_O)``, the observed table plane in O, for the ``-cr`` methods), or the learning-free
``cloud_heuristic_planner``. A planner that needs
the observation frame (the heuristic does) comes as ``plan_factory(X_WO) -> plan`` instead.

Ports
  inputs   ``cloud``    an ObservedCloud (the segmented cloud in O and X_WO)
           ``trigger``  (1,) a request counter: each time it changes to a new value > 0, the planner
                        runs once, on the cloud of that moment
  output   ``grasps``   a PlannedGrasps: the last result (``request == 0`` until the first one)
Planning happens in a periodic unrestricted update (every ``period`` s) that sees the trigger change,
never in an output calculation, so evaluating ``grasps`` is free and never re-plans. With
``background`` (the hardware station) the planner runs on a worker thread and the update polls it
(station/background.py): the trial keeps commanding the robot meanwhile.
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable

import numpy as np
from pydrake.common.value import AbstractValue

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.station.background import RequestSystem
from dexgrasp_system.station.cloud_source import ObservedCloud

__all__ = ["GraspPlannerSystem", "ObservedCloud", "PlannedGrasps"]


@dc.dataclass(frozen=True)
class PlannedGrasps:
    """Ranked grasps (best first) of one planning request, in O and in W (X_WH = X_WO . X_OH)."""

    grasps_O: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 25)))
    grasps_W: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 25)))
    X_WO: np.ndarray = dc.field(default_factory=lambda: np.eye(4))
    scores: np.ndarray | None = None  # (B,) when the planner gives them
    planner_ms: float | None = None  # as the planner reports it
    wall_ms: float | None = None  # the whole call, measured here
    request: int = 0  # the trigger value it answers; 0: nothing planned yet
    error: str = ""  # the planner raised: its message (grasps are then empty)


def _unpack(result):
    if isinstance(result, tuple) and len(result) in (2, 3):
        grasps, ms = result[0], result[1]
        scores = result[2] if len(result) == 3 else None
    else:  # a PlanResult-like object
        grasps, ms = result.grasps_O, result.timings_ms.get("total")
        scores = getattr(result, "scores", None)
    grasps = np.asarray(grasps, dtype=np.float64).reshape(-1, 25)
    scores = None if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
    return grasps, (None if ms is None else float(ms)), scores


class GraspPlannerSystem(RequestSystem, ReleasableLeafSystem):
    """See the module docstring. Exactly one of ``plan`` and ``plan_factory`` is given."""

    def __init__(self, plan: Callable | None = None, plan_factory: Callable | None = None, period: float = 0.01,
                 background: bool = False):
        ReleasableLeafSystem.__init__(self)
        if (plan is None) == (plan_factory is None):
            raise ValueError("GraspPlannerSystem takes exactly one of plan(p_OP) and plan_factory(X_WO)")
        self._plan, self._factory = plan, plan_factory
        self._cloud = self.DeclareAbstractInputPort("cloud", AbstractValue.Make(ObservedCloud()))
        self._trigger = self.DeclareVectorInputPort("trigger", 1)
        self._declare_requests("grasps", PlannedGrasps(), period, background)

    def _request(self, context) -> int:
        return int(round(self._trigger.Eval(context)[0]))

    def _work(self, context, request):
        cloud = self._cloud.Eval(context)
        plan, factory = self._plan, self._factory

        def work():
            t0 = time.perf_counter()
            fn = plan if plan is not None else factory(cloud.X_WO)
            result = fn(cloud.p_OP, cloud.plane_O) if getattr(fn, "takes_support_plane", False) else fn(cloud.p_OP)
            return cloud.X_WO, _unpack(result), 1000 * (time.perf_counter() - t0)
        return work

    def _answer(self, request, payload, error):
        if error:  # reported as an outcome by the supervisor, never a crash of the trial
            return PlannedGrasps(request=request, error=error)
        X_WO, (grasps_O, ms, scores), wall_ms = payload
        grasps_W = transform_grasps(X_WO, grasps_O) if len(grasps_O) else np.zeros((0, 25))
        return PlannedGrasps(grasps_O, grasps_W, np.asarray(X_WO), scores, ms if ms is not None else wall_ms,
                             wall_ms, request)

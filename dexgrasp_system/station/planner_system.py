"""The grasp planner as a Drake system: plan once per trigger, hold the result.

``GraspPlannerSystem`` wraps any planner callable ``plan(p_OP (N, 3)) -> (grasps_O (B, 25) best first,
planner_ms)`` (or ``(grasps_O, planner_ms, scores (B,))``), e.g. ``GraspPlanner.plan`` wrapped as
run_station.make_planner does, or the learning-free ``cloud_heuristic_planner``. A planner that needs
the observation frame (the heuristic does) comes as ``plan_factory(X_WO) -> plan`` instead.

Ports
  inputs   ``cloud``    an ObservedCloud (the segmented cloud in O and X_WO)
           ``trigger``  (1,) a request counter: each time it changes to a new value > 0, the planner
                        runs once, on the cloud of that moment
  output   ``grasps``   a PlannedGrasps: the last result (``request == 0`` until the first one)
Planning happens in a periodic unrestricted update (every ``period`` s) that sees the trigger change,
never in an output calculation, so evaluating ``grasps`` is free and never re-plans.
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from dexgrasp_system.grasp.frames import transform_grasps


@dc.dataclass(frozen=True)
class ObservedCloud:
    """The segmented object: p_OP (N, 3) in O, and X_WO (4, 4). ``num_points`` before resampling; ``plane_W``
    the support (table) plane perception found, [a, b, c, d] with a x + b y + c z + d = 0 in W, c > 0."""

    p_OP: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    X_WO: np.ndarray = dc.field(default_factory=lambda: np.eye(4))
    num_points: int = 0
    plane_W: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)

    @property
    def p_WP(self) -> np.ndarray:
        """The cloud in W (N, 3): p_WP = X_WO p_OP."""
        return self.p_OP @ self.X_WO[:3, :3].T + self.X_WO[:3, 3]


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


class GraspPlannerSystem(LeafSystem):
    """See the module docstring. Exactly one of ``plan`` and ``plan_factory`` is given."""

    def __init__(self, plan: Callable | None = None, plan_factory: Callable | None = None, period: float = 0.01):
        super().__init__()
        if (plan is None) == (plan_factory is None):
            raise ValueError("GraspPlannerSystem takes exactly one of plan(p_OP) and plan_factory(X_WO)")
        self._plan, self._factory = plan, plan_factory
        self.num_plans = 0  # calls made (a check that planning happens once per trigger)
        self._cloud = self.DeclareAbstractInputPort("cloud", AbstractValue.Make(ObservedCloud()))
        self._trigger = self.DeclareVectorInputPort("trigger", 1)
        self._state = self.DeclareAbstractState(AbstractValue.Make(PlannedGrasps()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort("grasps", lambda: AbstractValue.Make(PlannedGrasps()), self._calc,
                                       prerequisites_of_calc={self.abstract_state_ticket(self._state)})

    def _update(self, context, state):
        request = int(round(self._trigger.Eval(context)[0]))
        last = context.get_abstract_state(self._state).get_value()
        if request <= 0 or request == last.request:
            return
        cloud = self._cloud.Eval(context)
        t0 = time.perf_counter()
        self.num_plans += 1
        try:
            plan = self._plan if self._plan is not None else self._factory(cloud.X_WO)
            grasps_O, ms, scores = _unpack(plan(cloud.p_OP))
            error = ""
        except Exception as e:  # reported as an outcome by the supervisor, never a crash of the trial
            grasps_O, ms, scores, error = np.zeros((0, 25)), None, None, f"{type(e).__name__}: {e}"
        wall_ms = 1000 * (time.perf_counter() - t0)
        grasps_W = transform_grasps(cloud.X_WO, grasps_O) if len(grasps_O) else np.zeros((0, 25))
        state.get_mutable_abstract_state(self._state).set_value(PlannedGrasps(
            grasps_O, grasps_W, np.asarray(cloud.X_WO), scores, ms if ms is not None else wall_ms, wall_ms,
            request, error))

    def _calc(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value())

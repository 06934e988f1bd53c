"""GraspSelector: from ranked grasps to the one the robot will execute, and its joint-space motion.

For each new answer of the planner it runs, best first (planning/ does the work):
  1. the table filter (planning.grasp_filter.TableFilter: batched FK of the hand, no IK) against the
     support plane perception found, at the grasp and along the approach;
  2. the ranking for IK (score, then reachability: planning.grasp_filter.rank_for_ik);
  3. collision-aware IK (planning.ik.GraspFeasibility, with the preshape that clears the observed
     cloud, planning.preshape) and the trial's waypoints (planning.motion.plan_motion), grasp by grasp
     within the search budget of controllers/ik.yaml.
It answers with a ``SelectedGrasp``: the chosen grasp and its ``TrialMotion``, or why there is none.

Ports
  inputs   grasps      (PlannedGrasps) the planner's answer; each new ``request`` is selected once
           cloud       (ObservedCloud) the observation the grasps were planned on
           q_arm       (7,) where the arm's motion starts (the supervisor's held command)
           q_hand      (16,) where the hand's motion starts
  output   selection   (SelectedGrasp) the last answer (``request == 0`` until the first)
Like the planner, it works inline in simulation and on a worker thread on the hardware (``background``).
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections import Counter

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.planning.motion import TrialMotion
from dexgrasp_system.station.background import RequestSystem
from dexgrasp_system.station.cloud_source import ObservedCloud
from dexgrasp_system.station.planner_system import PlannedGrasps


@dc.dataclass(frozen=True)
class SelectedGrasp:
    """The selection for one planner answer. ``motion`` is None when no grasp works; ``failure_reason``
    then says why ("no feasible grasp: ..."). ``report``: the search's figures for the trial report
    (ik_ms, ik_attempts, grasps_tried, table_rejected, table_filter_ms, search_budget_exhausted and, with
    a grasp, chosen_index, chosen_grasp_O/W, chosen_score, motion_duration_s, pregrasp_q_allegro)."""

    request: int = 0
    motion: TrialMotion | None = None
    index: int | None = None
    failure_reason: str = ""
    report: dict = dc.field(default_factory=dict)
    wall_ms: float | None = None


def select_grasp(g: PlannedGrasps, obs: ObservedCloud, q_arm, q_hand, q_home_panda, cfg, ik=None,
                 protocol=None) -> SelectedGrasp:
    """Table filter -> rank -> IK and waypoints, best first, within the search budget (module docstring).
    ``cfg``: the TrialConfig; ``ik`` / ``protocol``: the IK config and closing protocol (default: loaded)."""
    from dexgrasp_system.planning.grasp_filter import TableFilter, rank_for_ik
    from dexgrasp_system.planning.heuristic import cloud_object
    from dexgrasp_system.planning.ik import GraspFeasibility
    from dexgrasp_system.planning.ik_config import load_ik_config
    from dexgrasp_system.planning.motion import plan_motion
    from dexgrasp_system.planning.preshape import ClearingPreshape
    from dexgrasp_system.sim.protocol import load_protocol

    t0 = time.perf_counter()
    ik = ik or load_ik_config()
    protocol = protocol or load_protocol(cfg.closing_protocol)
    n = len(g.grasps_O)
    if not n:
        return SelectedGrasp(g.request, failure_reason="no feasible grasp: the planner gave no candidates",
                             report={"ik_attempts": 0}, wall_ms=0.0)
    table_filter = TableFilter(obs.plane_W, ik.pregrasp_retreat_m, protocol.closing_targets, ik.table_clearance_m)
    table = table_filter.check(g.grasps_W)
    order = [int(i) for i in rank_for_ik(g.grasps_W, g.scores) if table.keep[i]]
    filter_ms = 1000 * (time.perf_counter() - t0)
    preshape = ClearingPreshape(obs.p_WP, protocol, ik.pregrasp_retreat_m, ik.pregrasp_q_allegro,
                                clearance_m=ik.pregrasp_min_distance_m, table=table_filter,
                                min_open_rad=ik.approach_min_open_rad)
    feas = GraspFeasibility(RigidTransform(obs.X_WO), cloud_object(obs.p_OP, obs.X_WO), ik,
                            q_home_panda=np.asarray(q_home_panda, float), pregrasp_hands=preshape.iter_hands)
    attempts, tried, motion, idx, exhausted = 0, 0, None, None, False
    failures, blocking = Counter(), Counter()  # why each grasp tried failed; what a 'collision' could not clear
    motion_error = ""  # the last grasp whose IK held but whose waypoints did not
    for i in order:
        if attempts >= ik.search_budget_solves or time.perf_counter() - t0 >= ik.search_budget_s:
            exhausted = True
            break
        res = feas.check(g.grasps_O[i], q_panda_current=q_arm)
        attempts, tried = attempts + res.attempts, tried + 1
        if not res.feasible:
            failures[res.reason] += 1
            if res.blocking:
                blocking["-".join(res.blocking)] += 1
            continue
        motion = plan_motion(feas, res, q_arm, q_hand, cfg, protocol)
        if isinstance(motion, TrialMotion):
            idx = i
            break
        failures["motion"] += 1
        motion_error, motion = f"grasp #{i}: {motion}", None
    wall_ms = 1000 * (time.perf_counter() - t0)
    report = {"ik_ms": wall_ms, "ik_attempts": attempts, "grasps_tried": tried,
              "table_rejected": int((~table.keep).sum()), "table_filter_ms": filter_ms,
              "search_budget_exhausted": exhausted, "ik_failures": dict(failures), "ik_blocking": dict(blocking)}
    if motion is None:
        tally = _tally(failures, blocking) + (f"; last motion failure: {motion_error}" if motion_error else "")
        if exhausted:
            why = (f"the IK search budget ({ik.search_budget_solves} solves, {ik.search_budget_s:.0f} s) ran "
                   f"out after {tried} of {len(order)} grasps ({tally})")
        elif not order:
            why = f"all {n} grasps cut the table ({table.reasons(ik.table_clearance_m)[0]} for the first)"
        else:
            why = f"none of {len(order)} grasps is feasible ({n - len(order)} more cut the table; {tally})"
        return SelectedGrasp(g.request, None, None, f"no feasible grasp: {why}", report, wall_ms)
    report.update(chosen_index=int(idx), chosen_grasp_O=g.grasps_O[idx].tolist(),
                  chosen_grasp_W=g.grasps_W[idx].tolist(), motion_duration_s=motion.duration,
                  pregrasp_q_allegro=motion.knots["hand_pregrasp"].tolist())
    if g.scores is not None:
        report["chosen_score"] = float(g.scores[idx])
    return SelectedGrasp(g.request, motion, int(idx), "", report, wall_ms)


def _tally(failures: Counter, blocking: Counter) -> str:
    """'collision 15 (panda_link6-table 9, ...), unreachable 3': the failures of a search, most common first,
    with the body pairs the collisions could not clear."""
    parts = []
    for reason, k in failures.most_common():
        pairs = ", ".join(f"{p} {c}" for p, c in blocking.most_common(3)) if reason == "collision" else ""
        parts.append(f"{reason} {k}" + (f" ({pairs})" if pairs else ""))
    return ", ".join(parts) or "none tried"


class GraspSelector(RequestSystem, ReleasableLeafSystem):
    """See the module docstring. ``config``: the TrialConfig; ``q_home_panda`` (7,): the arm's home."""

    def __init__(self, config, q_home_panda, period: float = 0.01, background: bool = False):
        from dexgrasp_system.planning.ik_config import load_ik_config
        from dexgrasp_system.sim.protocol import load_protocol

        ReleasableLeafSystem.__init__(self)
        self._cfg, self._q_home = config, np.array(q_home_panda, float)
        # read once, not per answer (they are part of the wait between the observation and the motion)
        self._ik, self._protocol = load_ik_config(), load_protocol(config.closing_protocol)
        self._grasps = self.DeclareAbstractInputPort("grasps", AbstractValue.Make(PlannedGrasps()))
        self._cloud = self.DeclareAbstractInputPort("cloud", AbstractValue.Make(ObservedCloud()))
        self._q_arm = self.DeclareVectorInputPort("q_arm", 7)
        self._q_hand = self.DeclareVectorInputPort("q_hand", 16)
        self._declare_requests("selection", SelectedGrasp(), period, background)

    def _request(self, context) -> int:
        g = self._grasps.Eval(context)
        return 0 if g.error else g.request  # a planner error is the supervisor's to report

    def _work(self, context, request):
        g, obs = self._grasps.Eval(context), self._cloud.Eval(context)
        q_arm, q_hand = self._q_arm.Eval(context).copy(), self._q_hand.Eval(context).copy()
        return lambda: select_grasp(g, obs, q_arm, q_hand, self._q_home, self._cfg, self._ik, self._protocol)

    def _answer(self, request, payload, error):
        if error:
            return SelectedGrasp(request, failure_reason=f"no feasible grasp: the grasp search failed: {error}")
        return payload

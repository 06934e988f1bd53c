"""The pick-and-rotate trial supervisor: a state machine that sequences the trial and commands the robot.

It does no heavy work itself: perception, planning and grasp selection are systems of their own,
which it asks by raising request counters and whose numbered answers it waits for. The data flow:
camera0.point_cloud -> CloudSource -> GraspPlannerSystem -> GraspSelector -> TrialSupervisor -> the
station's command ports. Meanwhile it keeps commanding the held position at every tick, so the command
stream never stops, however long they take (on the hardware they run on worker threads).

Stages (``Stage``, in the Context; a periodic unrestricted update every ``tick_s`` advances them):
  START        latch the measured arm and hand positions (the commands hold them until the motion)
  OBSERVE      raise ``observe_trigger`` and wait for the CloudSource's observation; while the camera
               has given no finite point yet, ask again, up to ``observe_timeout_s``
  PLAN         raise ``plan_trigger`` and wait for the GraspPlannerSystem's answer
  SELECT       wait for the GraspSelector's answer to those grasps: the grasp and its motion, or none
  MOTION       follow the trial's trajectories (phases in trial_motion); the judge checks after the
               lift, at the carry pose and after the rotation (the verdict)
  DONE         the report is final; the commands hold (frozen where a failure happened)
Outcomes (``report["outcome"]``; ``failure_reason`` carries the detail):
  "success", "no object" (reason "perception: ..."), "no feasible grasp", "planner error",
  "dropped during lift" (after the lift or at the carry pose), "dropped during rotation",
  "collision with the table", "controller error" (a stale robot status from the hardware watchdog, or
  an arm tracking error beyond ``max_tracking_error_rad`` away from the table).
A tracking error beyond that bound while a hand body is within ``table_clearance_m`` of the table top
is "collision with the table".

The judge's memory (where the object started, where it sits in the hand) is part of the state too:
a judge's ``start`` returns it and its ``check`` reads it (station/judges.py).

Ports
  inputs   panda.state (14), allegro.state (32), cloud (ObservedCloud), grasps (PlannedGrasps),
           selection (SelectedGrasp), status (watchdog.StatusReport; optional: unconnected on the
           simulated station), judge (only when the judge names an ``input_port``; its type is that port's)
  outputs  panda.position_commanded (7), allegro.position_commanded (16), observe_trigger (1),
           plan_trigger (1), progress (TrialProgress: the phases finished so far and the outcome, for
           observers such as the filmstrip recorder)
One supervisor runs one trial; ``report(context)`` reads the result.
"""

from __future__ import annotations

import copy
import dataclasses as dc
import enum
import time

import numpy as np
from pydrake.common.value import AbstractValue

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.planning.motion import TrialMotion
from dexgrasp_system.station.cloud_source import ObservedCloud
from dexgrasp_system.station.grasp_selector import SelectedGrasp
from dexgrasp_system.station.planner_system import PlannedGrasps
from dexgrasp_system.station.trial_motion import TrialConfig
from dexgrasp_system.station.watchdog import StatusReport

CHECKS = {"lift": ("lift", "dropped during lift"), "carry": ("carry", "dropped during lift"),
          "hold": ("rotation", "dropped during rotation")}


class Stage(enum.Enum):
    START = "start"
    OBSERVE = "observe"
    PLAN = "plan"
    SELECT = "select"
    MOTION = "motion"
    DONE = "done"


@dc.dataclass
class _State:
    stage: Stage = Stage.START
    t_stage: float = 0.0  # sim time the stage began
    wall_stage: float = 0.0  # perf_counter when the stage (or motion phase) began
    q_arm: np.ndarray | None = None  # held commands outside the motion
    q_hand: np.ndarray | None = None
    observed: ObservedCloud = dc.field(default_factory=ObservedCloud)
    observe_request: int = 0
    request: int = 0  # the planning request (the selector answers the same number)
    motion: TrialMotion | None = None
    t_motion: float = 0.0
    phase: int = 0
    t_freeze: float | None = None
    judge_memo: object = None  # what the judge's start() returned, updated by its grasped()
    report: dict = dc.field(default_factory=dict)


@dc.dataclass(frozen=True)
class TrialProgress:
    """What an observer of the trial may know: the phases finished (in order), the outcome once there is
    one ("" before), the observed cloud and the chosen grasp in W (None before the feasibility phase)."""

    phases_done: tuple[str, ...] = ()
    outcome: str = ""
    failure_reason: str = ""
    done: bool = False
    t_end: float | None = None  # sim time the trial ended (None while it runs)
    t_last_phase_end: float = 0.0  # sim time the last of phases_done finished
    observed: ObservedCloud = dc.field(default_factory=ObservedCloud)
    chosen_grasp_W: np.ndarray | None = None


def new_report() -> dict:
    return {"success": False, "failure_reason": "", "outcome": "", "planner_ms": None, "ik_ms": None,
            "ik_attempts": 0, "num_candidates": 0, "chosen_index": None, "object_points": None,
            "phases_s": {}, "max_tracking_error_rad": {}, "sim_time_s": 0.0}


class TrialSupervisor(ReleasableLeafSystem):
    """See the module docstring. ``judge``: a judges.* object; ``judge_model``: an AbstractValue of the
    type of the station port the judge reads (``port.Allocate()``), needed when it names one."""

    def __init__(self, config: TrialConfig, judge=None, judge_model=None):
        super().__init__()
        self._cfg, self._judge = config, judge
        self._fk = _RobotFk()  # a constant kinematic model (no trial state): the hand's height for the table check
        self._panda = self.DeclareVectorInputPort("panda.state", 14)
        self._hand = self.DeclareVectorInputPort("allegro.state", 32)
        self._cloud = self.DeclareAbstractInputPort("cloud", AbstractValue.Make(ObservedCloud()))
        self._grasps = self.DeclareAbstractInputPort("grasps", AbstractValue.Make(PlannedGrasps()))
        self._selection = self.DeclareAbstractInputPort("selection", AbstractValue.Make(SelectedGrasp()))
        self._status = self.DeclareAbstractInputPort("status", AbstractValue.Make(StatusReport()))
        self._judge_in = None
        if judge is not None and judge.input_port is not None:
            if judge_model is None:
                raise ValueError(f"the judge reads '{judge.input_port}': pass judge_model (that port's Allocate())")
            self._judge_in = self.DeclareAbstractInputPort("judge", judge_model)
        self._s = self.DeclareAbstractState(AbstractValue.Make(_State(report=new_report())))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.tick_s, 0.0, self._tick)
        state = {self.abstract_state_ticket(self._s)}
        cmd = state | {self.time_ticket()}
        self.DeclareVectorOutputPort("panda.position_commanded", 7, self._calc_arm,
                                     prerequisites_of_calc=cmd | {self.input_port_ticket(self._panda.get_index())})
        self.DeclareVectorOutputPort("allegro.position_commanded", 16, self._calc_hand,
                                     prerequisites_of_calc=cmd | {self.input_port_ticket(self._hand.get_index())})
        self.DeclareVectorOutputPort("observe_trigger", 1, lambda c, o: o.SetFromVector(
            [self._get(c).observe_request]), prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("plan_trigger", 1, lambda c, o: o.SetFromVector([self._get(c).request]),
                                     prerequisites_of_calc=state)
        self.DeclareAbstractOutputPort("progress", lambda: AbstractValue.Make(TrialProgress()), self._calc_progress,
                                       prerequisites_of_calc=state)

    # ---- public -----------------------------------------------------------------------------------

    def state(self, root_context) -> _State:
        """The supervisor's state in the trial diagram's (root) Context."""
        return self._get(self.GetMyContextFromRoot(root_context))

    def report(self, root_context) -> dict:
        return copy.deepcopy(self.state(root_context).report)

    def done(self, root_context) -> bool:
        return self.state(root_context).stage is Stage.DONE

    # ---- outputs ----------------------------------------------------------------------------------

    def _get(self, context) -> _State:
        return context.get_abstract_state(self._s).get_value()

    def _command(self, context, which):
        s = self._get(context)
        if s.motion is not None:
            t = context.get_time() if s.t_freeze is None else s.t_freeze
            traj = s.motion.arm if which == "arm" else s.motion.hand
            return traj.value(t - s.t_motion)[:, 0]
        held = s.q_arm if which == "arm" else s.q_hand
        if held is not None:
            return held
        # Before the first tick: hold where the robot is (no jump, on any station).
        return self._panda.Eval(context)[:7] if which == "arm" else self._hand.Eval(context)[:16]

    def _calc_arm(self, context, output):
        output.SetFromVector(self._command(context, "arm"))

    def _calc_hand(self, context, output):
        output.SetFromVector(self._command(context, "hand"))

    def _calc_progress(self, context, output):
        s = self._get(context)
        r = s.report
        chosen = r.get("chosen_grasp_W")
        done = s.stage is Stage.DONE
        output.set_value(TrialProgress(tuple(r["phases_s"]), r["outcome"], r["failure_reason"], done,
                                       r["sim_time_s"] if done else None, s.t_stage, s.observed,
                                       None if chosen is None else np.asarray(chosen)))

    # ---- the state machine ------------------------------------------------------------------------

    def _tick(self, context, state):
        s = self._get(context)
        if s.stage is Stage.DONE:
            return
        new = copy.copy(s)
        new.report = copy.deepcopy(s.report)
        t = context.get_time()
        # A stale or bad robot status (the hardware watchdog) ends the trial in any stage.
        if self._status_failure(context, new, t) or getattr(self, f"_{s.stage.value}")(context, new, t):
            state.get_mutable_abstract_state(self._s).set_value(new)

    def _phase_done(self, s: _State, name: str, t: float):
        now = time.perf_counter()
        s.report["phases_s"][name] = {"sim_s": t - s.t_stage, "wall_s": now - s.wall_stage}
        s.t_stage, s.wall_stage = t, now

    def _fail(self, s: _State, t: float, outcome: str, reason: str) -> bool:
        s.stage, s.t_freeze = Stage.DONE, t
        s.report.update(success=False, outcome=outcome, failure_reason=reason, sim_time_s=t)
        return True

    def _status_failure(self, context, s, t) -> bool:
        if self._status.HasValue(context):
            status = self._status.Eval(context)
            if not status.ok:
                return self._fail(s, t, "controller error", f"controller error: {status.reason}")
        return False

    def _judge_reads_a_stale_camera(self, context) -> bool:
        """The judge decides from the camera cloud and the hardware says that cloud is stale."""
        port = getattr(self._judge, "input_port", None) or ""
        return port.endswith(".point_cloud") and self._status.HasValue(context) and \
            self._status.Eval(context).camera_stale

    def _judge_value(self, context):
        return self._judge_in.Eval(context) if self._judge_in is not None else None

    def _start(self, context, s, t) -> bool:
        s.q_arm, s.q_hand = self._panda.Eval(context)[:7].copy(), self._hand.Eval(context)[:16].copy()
        s.stage, s.t_stage, s.wall_stage = Stage.OBSERVE, t, time.perf_counter()
        s.observe_request += 1
        return True

    def _observe(self, context, s, t) -> bool:
        obs: ObservedCloud = self._cloud.Eval(context)
        if obs.request != s.observe_request:
            return False  # the CloudSource answers at its next update
        if obs.error and obs.camera_points == 0:
            if t - s.t_stage < self._cfg.observe_timeout_s:
                s.observe_request += 1  # the camera driver has not sent a cloud yet: look again
                return True
            if self._status.HasValue(context) and not self._status.Eval(context).camera_accepted:
                status = self._status.Eval(context)  # on the hardware: the camera link, not the scene
                why = f" ({status.camera_rejected} rejected: {status.camera_reason})" if status.camera_rejected else ""
                return self._fail(s, t, "controller error", f"controller error: camera: no point cloud accepted "
                                  f"within {self._cfg.observe_timeout_s} s{why}")
            return self._fail(s, t, "no object", f"perception: no camera points within "
                              f"{self._cfg.observe_timeout_s} s")
        if obs.error:
            self._phase_done(s, "observe", t)
            return self._fail(s, t, "no object", obs.error)
        s.report["object_points"] = obs.num_points
        s.observed = obs
        if self._judge is not None:
            s.judge_memo = self._judge.start(self._judge_value(context), s.q_arm)
        self._phase_done(s, "observe", t)
        s.stage, s.request = Stage.PLAN, s.request + 1
        return True

    def _plan(self, context, s, t) -> bool:
        g: PlannedGrasps = self._grasps.Eval(context)
        if g.request != s.request:
            return False  # the planner answers at its next update
        self._phase_done(s, "plan", t)
        s.report["phases_s"]["plan"]["wall_s"] = (g.wall_ms or 0.0) / 1000
        s.report.update(planner_ms=g.planner_ms, num_candidates=len(g.grasps_O))
        if g.error:
            return self._fail(s, t, "planner error", f"planner error: {g.error}")
        s.stage = Stage.SELECT
        return True

    def _select(self, context, s, t) -> bool:
        sel: SelectedGrasp = self._selection.Eval(context)
        if sel.request != s.request:
            return False  # the selector answers at its next update
        s.report.update(sel.report)
        self._phase_done(s, "feasibility", t)
        if sel.wall_ms is not None:
            s.report["phases_s"]["feasibility"]["wall_s"] = sel.wall_ms / 1000
        if sel.motion is None:
            return self._fail(s, t, "no feasible grasp", sel.failure_reason)
        s.stage, s.motion, s.t_motion, s.phase = Stage.MOTION, sel.motion, t, 0
        return True

    def _motion(self, context, s, t) -> bool:
        t_rel = t - s.t_motion
        name = s.motion.phases[s.phase][0]
        q_meas = self._panda.Eval(context)[:7]
        err = np.abs(q_meas - s.motion.arm.value(t_rel)[:, 0])
        track = s.report["max_tracking_error_rad"]
        changed = err.max() > track.get(name, 0.0)
        if changed:
            track[name] = float(err.max())
        if err.max() > self._cfg.max_tracking_error_rad:
            j = int(err.argmax())
            detail = f"panda_joint{j + 1} is {err[j]:.2f} rad off its command (> {self._cfg.max_tracking_error_rad})"
            z = self._lowest_hand_z(q_meas, s.motion.hand.value(t_rel)[:, 0])
            if z < self._cfg.table_clearance_m:
                return self._fail(s, t, "collision with the table", f"collision with the table: {detail}, the hand "
                                  f"{100 * z:.1f} cm above it during {name}")
            return self._fail(s, t, "controller error", f"controller error: tracking: {detail} during {name}")
        while s.phase < len(s.motion.phases) and t_rel >= s.motion.phases[s.phase][1] - 1e-9:
            name = s.motion.phases[s.phase][0]
            self._phase_done(s, name, t)
            s.phase += 1
            changed = True
            if name == "close" and hasattr(self._judge, "grasped"):
                s.judge_memo = self._judge.grasped(s.judge_memo, s.observed.X_WO[:3, 3], q_meas)
            if name in CHECKS and self._judge is not None:
                phase, outcome = CHECKS[name]
                if self._judge_reads_a_stale_camera(context):
                    age = self._status.Eval(context).camera_age_s
                    return self._fail(s, t, "controller error", f"controller error: camera: the last cloud is "
                                      f"{'missing' if age is None else f'{age:.2f} s old'} at the {phase} check")
                why = self._judge.check(phase, self._judge_value(context), q_meas, s.judge_memo)
                if why:
                    where = " (at the carry pose)" if name == "carry" else ""
                    return self._fail(s, t, outcome, f"{outcome}{where}: {why}")
        if s.phase == len(s.motion.phases):
            s.stage = Stage.DONE
            s.report.update(success=True, outcome="success", failure_reason="", sim_time_s=t)
        return changed

    def _lowest_hand_z(self, q_arm, q_hand) -> float:
        """Lowest origin of an Allegro body (forward kinematics of the robot model), m above the table."""
        return self._fk.lowest_hand_z(q_arm, q_hand)


class _RobotFk:
    """Forward kinematics of the robot model alone (Panda + mount + Allegro + table), built once."""

    def __init__(self):
        from pydrake.multibody.plant import MultibodyPlant

        from dexgrasp_system import robot_models
        from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES

        self.plant = MultibodyPlant(0.0)
        self.instances = robot_models.add_robot(self.plant)
        self.plant.Finalize()
        self.arm = robot_models.position_indices(self.plant, robot_models.PANDA_JOINT_NAMES)
        self.hand = robot_models.position_indices(self.plant, ALLEGRO_JOINT_NAMES)
        self.bodies = [self.plant.get_body(b) for b in self.plant.GetBodyIndices(self.instances.allegro)]

    def lowest_hand_z(self, q_arm, q_hand) -> float:
        ctx = self.plant.CreateDefaultContext()  # per call: the model keeps no state between calls
        q = self.plant.GetPositions(ctx)
        q[self.arm], q[self.hand] = q_arm, q_hand
        self.plant.SetPositions(ctx, q)
        return min(self.plant.EvalBodyPoseInWorld(ctx, b).translation()[2] for b in self.bodies)

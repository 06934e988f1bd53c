"""The hardware station's status watchdog: stale robot status -> hold still and say so.

It sits between the station's exported command inputs and the Panda / Allegro command senders
(station/hardware_station.py). Every ``period`` it looks at the latest Panda and Allegro status
messages; a message is *new* when its ``utime`` differs from the last one seen, and a status's age is
the time since its last new message on this diagram's clock (the trial's simulator time, which runs
at real time on the robot; the robot's own clock in ``utime`` is never compared with ours). Until the
first message arrives the age counts from t = 0.

When either age exceeds ``timeout_s`` (``hardware.status_timeout_s``; before the first message,
``startup_timeout_s``) the watchdog trips, for good (latched until a new Context):
  * the arm command becomes the last *measured* Panda position (``joint_position`` (measured) of the
    last status received), so the arm holds where it was last seen, never a jump;
  * the hand command freezes at its last commanded value (the grip is kept; also no jump);
  * the ``status`` output reports ``ok = False`` and the reason, which the trial supervisor turns into
    the outcome "controller error: status stale (...)".
Before it trips, commands pass through unchanged.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from drake import lcmt_allegro_status, lcmt_panda_status
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector

from dexgrasp_system.drake_release import ReleasableLeafSystem

NUM_PANDA = 7
NUM_ALLEGRO = 16
# Discrete state layout.
_TRIPPED, _TRIP_T, _P_UTIME, _P_ARRIVAL, _A_UTIME, _A_ARRIVAL = range(6)
_Q_HOLD = slice(6, 6 + NUM_PANDA)
_HAND_HOLD = slice(6 + NUM_PANDA, 6 + NUM_PANDA + NUM_ALLEGRO)
_SIZE = 6 + NUM_PANDA + NUM_ALLEGRO
_NEVER = -1.0  # utime before any message


@dc.dataclass(frozen=True)
class StatusReport:
    """What the watchdog says about the robot's status messages (the ``hardware.status`` port)."""

    ok: bool = True
    reason: str = ""  # e.g. "status stale (PANDA_STATUS 0.105 s old > 0.100 s)"; empty when ok
    panda_age_s: float = 0.0
    allegro_age_s: float = 0.0
    tripped_at_s: float | None = None  # this diagram's time when it tripped
    # The camera (camera_lcm.CameraReport, passed on; a stale camera does not trip the watchdog, as the
    # arm can hold without it: the supervisor names it where a cloud is needed).
    camera_accepted: int = 0
    camera_rejected: int = 0
    camera_reason: str = ""  # why its last rejected message was rejected
    camera_age_s: float | None = None  # since its last accepted message; None before the first
    camera_stale: bool = False  # camera connected and no accepted message within camera_timeout_s


class StatusWatchdog(ReleasableLeafSystem):
    """Inputs ``panda.position_commanded`` (7), ``allegro.position_commanded`` (16), ``panda_status``
    (Python ``lcmt_panda_status``), ``allegro_status`` (Python ``lcmt_allegro_status``), ``camera``
    (optional: the camera receiver's CameraReport, passed on in ``status``);
    outputs ``panda.position`` (7), ``allegro.position`` (16), ``status`` (StatusReport). See the module docstring.
    """

    def __init__(self, timeout_s: float, startup_timeout_s: float, period: float,
                 panda_channel: str = "PANDA_STATUS", allegro_channel: str = "ALLEGRO_STATUS",
                 camera_timeout_s: float = 0.5):
        super().__init__()
        if not (timeout_s > 0 and startup_timeout_s > 0 and period > 0):
            raise ValueError(f"watchdog needs positive times, got {timeout_s=}, {startup_timeout_s=}, {period=}")
        self._timeout, self._startup, self._period = float(timeout_s), float(startup_timeout_s), float(period)
        self._names = (panda_channel, allegro_channel)
        self._camera_timeout = float(camera_timeout_s)
        x0 = np.zeros(_SIZE)
        x0[[_P_UTIME, _A_UTIME]] = _NEVER
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self._panda_cmd = self.DeclareVectorInputPort("panda.position_commanded", NUM_PANDA)
        self._hand_cmd = self.DeclareVectorInputPort("allegro.position_commanded", NUM_ALLEGRO)
        self._panda_status = self.DeclareAbstractInputPort("panda_status", AbstractValue.Make(lcmt_panda_status()))
        self._hand_status = self.DeclareAbstractInputPort("allegro_status",
                                                          AbstractValue.Make(lcmt_allegro_status()))
        from dexgrasp_system.station.camera_lcm import CameraReport

        self._camera = self.DeclareAbstractInputPort("camera", AbstractValue.Make(CameraReport()))  # optional
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareVectorOutputPort("panda.position", NUM_PANDA, self._calc_panda)
        self.DeclareVectorOutputPort("allegro.position", NUM_ALLEGRO, self._calc_hand)
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(StatusReport()), self._calc_status,
                                       prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})

    # ---- events -----------------------------------------------------------------------------------

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        if x[_TRIPPED]:
            return  # latched: state (and so the reason) stays as it was when it tripped
        t = context.get_time()
        p_msg = self._panda_status.Eval(context)
        a_msg = self._hand_status.Eval(context)
        for utime, arrival, msg in ((_P_UTIME, _P_ARRIVAL, p_msg), (_A_UTIME, _A_ARRIVAL, a_msg)):
            if msg.num_joints > 0 and msg.utime != x[utime]:
                x[utime], x[arrival] = msg.utime, t
        if self._stale(x, t):
            x[_TRIPPED], x[_TRIP_T] = 1.0, t
            if len(p_msg.joint_position) == NUM_PANDA:
                x[_Q_HOLD] = p_msg.joint_position
            else:  # no Panda status ever: the best we have is what was commanded
                x[_Q_HOLD] = self._panda_cmd.Eval(context)
            x[_HAND_HOLD] = self._hand_cmd.Eval(context)
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    # ---- outputs ----------------------------------------------------------------------------------

    def _ages(self, x, t) -> tuple[float, float]:
        return tuple(t - x[arrival] if x[utime] != _NEVER else t
                     for utime, arrival in ((_P_UTIME, _P_ARRIVAL), (_A_UTIME, _A_ARRIVAL)))

    def _stale(self, x, t) -> str:
        out = []
        for name, age, utime in zip(self._names, self._ages(x, t), (_P_UTIME, _A_UTIME), strict=True):
            if x[utime] == _NEVER and age > self._startup:
                out.append(f"no {name} message in {age:.3f} s > {self._startup:.3f} s")
            elif x[utime] != _NEVER and age > self._timeout:
                out.append(f"{name} {age:.3f} s old > {self._timeout:.3f} s")
        return "; ".join(out)

    def _calc_panda(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(x[_Q_HOLD] if x[_TRIPPED] else self._panda_cmd.Eval(context))

    def _calc_hand(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        output.SetFromVector(x[_HAND_HOLD] if x[_TRIPPED] else self._hand_cmd.Eval(context))

    def _calc_status(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        t_trip = float(x[_TRIP_T])
        p_age, a_age = self._ages(x, t_trip if x[_TRIPPED] else context.get_time())
        camera = {}
        if self._camera.HasValue(context):
            c = self._camera.Eval(context)
            age = None if c.last_accepted_s is None else context.get_time() - c.last_accepted_s
            camera = dict(camera_accepted=c.accepted, camera_rejected=c.rejected, camera_reason=c.last_reason,
                          camera_age_s=age, camera_stale=age is None or age > self._camera_timeout)
        if x[_TRIPPED]:
            why = self._stale(x, t_trip)
            output.set_value(StatusReport(False, f"status stale ({why})", float(p_age), float(a_age), t_trip,
                                          **camera))
        else:
            output.set_value(StatusReport(True, "", float(p_age), float(a_age), None, **camera))

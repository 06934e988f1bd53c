"""The hardware station's guards on the robot link: status that is checked before use, commands that never jump.

``StatusGuard`` sits between a status LcmSubscriberSystem and everything that reads the status (the
state estimate, the watchdog). A message is *accepted* when ``status_problem`` finds nothing wrong:
  * the joint count is the robot's, in ``num_joints`` and in every per-joint array;
  * every position and velocity is finite;
  * its ``utime`` is positive, newer than the last accepted message's (an old, reordered or repeated
    message is never used), and at most ``MAX_UTIME_JUMP_S`` ahead of it (a corrupt clock would
    otherwise hide every later message).
Otherwise it is *rejected*: the guard's ``message`` output stays the last accepted message, so a rejected
message is never used and never counts as fresh for the watchdog (station/watchdog.py), which trips on
status that is only ever rejected as it does on status that stops. Each distinct rejected message is
counted once, with its reason, in the guard's Context (``GuardReport``, read by ``report``).

``CommandRateLimiter`` sits between the watchdog and a command sender. Every ``period`` (the command
period) its output moves towards its input by at most ``v_max * period`` per joint, so the command stream
never jumps: not when the watchdog switches to the last measured position, and not when a controller
asks for a step. A non-finite command is never sent: the output holds. It starts from the measured
position at initialisation (the trial starts only once a valid status has arrived: ``wait_for_status``).
The limits are the URDFs' joint velocity limits, read from the plant (``robot_models.joint_velocity_limits``).
"""

from __future__ import annotations

import copy
import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector

from dexgrasp_system.drake_release import ReleasableLeafSystem

MAX_UTIME_JUMP_S = 1.0
# Per-joint arrays of each status type, by name; the first is the position, the second the velocity.
PANDA_ARRAYS = ("joint_position", "joint_velocity", "joint_position_desired", "joint_velocity_desired",
                "joint_acceleration_desired", "joint_torque", "joint_torque_desired", "joint_torque_external")
ALLEGRO_ARRAYS = ("joint_position_measured", "joint_velocity_estimated", "joint_position_commanded",
                  "joint_torque_commanded")


def status_problem(msg, num_joints: int, arrays: tuple[str, ...], last_utime: int | None = None) -> str:
    """Why a status message must not be used ("" when it may); see the module docstring."""
    if msg.num_joints != num_joints:
        return f"num_joints {msg.num_joints}, expected {num_joints}"
    bad = [name for name in arrays if len(getattr(msg, name)) != num_joints]
    if bad:
        return f"{bad[0]} has {len(getattr(msg, bad[0]))} values, expected {num_joints}"
    for name in arrays[:2]:
        if not np.isfinite(np.asarray(getattr(msg, name), float)).all():
            return f"non-finite {name}"
    if msg.utime <= 0:
        return f"utime {msg.utime} is not positive"
    if last_utime is not None:
        if msg.utime <= last_utime:
            return f"utime {msg.utime} is not newer than the last accepted {last_utime}"
        if msg.utime - last_utime > MAX_UTIME_JUMP_S * 1e6:
            return f"utime {msg.utime} jumps {(msg.utime - last_utime) / 1e6:.3g} s past the last accepted"
    return ""


@dc.dataclass(frozen=True)
class GuardReport:
    """A guard's Context state: the last accepted message, and what was rejected."""

    message: object = None  # the last accepted message (None before the first)
    last_seen_utime: int | None = None  # of the last message looked at, accepted or not
    rejected: int = 0
    last_reason: str = ""


class StatusGuard(ReleasableLeafSystem):
    """Input ``raw`` (a Python status lcmtype) -> outputs ``message`` (the newest accepted one; a default
    message, ``num_joints`` 0, before the first) and ``accepted`` (1 once a message has been accepted, else
    0). See the module docstring."""

    def __init__(self, lcm_type, num_joints: int, arrays: tuple[str, ...], period: float):
        super().__init__()
        self._type, self._n, self._arrays = lcm_type, int(num_joints), tuple(arrays)
        self._raw = self.DeclareAbstractInputPort("raw", AbstractValue.Make(lcm_type()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(GuardReport()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort("message", lambda: AbstractValue.Make(lcm_type()), self._calc)
        self.DeclareVectorOutputPort("accepted", 1, self._calc_accepted)

    def _problem(self, msg, g: GuardReport) -> str:
        return status_problem(msg, self._n, self._arrays, None if g.message is None else g.message.utime)

    def _update(self, context, state):
        g: GuardReport = context.get_abstract_state(self._state).get_value()
        raw = self._raw.Eval(context)
        if raw.num_joints == 0 and raw.utime == 0 or raw.utime == g.last_seen_utime:
            return  # nothing yet (the subscriber's default), or already looked at
        why = self._problem(raw, g)
        g = dc.replace(g, last_seen_utime=raw.utime, message=copy.copy(raw) if not why else g.message,
                       rejected=g.rejected + bool(why), last_reason=why or g.last_reason)
        state.get_mutable_abstract_state(self._state).set_value(g)

    def _newest(self, context):
        """The newest accepted message: the input itself when it is valid and newer than the stored one
        (no period of lag), else the stored one (None before the first)."""
        g: GuardReport = context.get_abstract_state(self._state).get_value()
        raw = self._raw.Eval(context)
        return raw if raw.num_joints and not self._problem(raw, g) else g.message

    def _calc(self, context, output):
        msg = self._newest(context)
        output.set_value(msg if msg is not None else self._type())

    def _calc_accepted(self, context, output):
        output.SetFromVector([float(self._newest(context) is not None)])

    def report(self, context) -> dict:
        g: GuardReport = context.get_abstract_state(self._state).get_value()
        return {"rejected": g.rejected, "last_reason": g.last_reason}


class PandaStateFromStatus(ReleasableLeafSystem):
    """Input ``lcmt_panda_status`` (guarded) -> output ``state_estimated`` (14: [q; v]); zeros before the
    first message, as Drake's PandaStatusReceiver."""

    def __init__(self, num_joints: int = 7):
        super().__init__()
        self._n = num_joints
        from drake import lcmt_panda_status

        self._in = self.DeclareAbstractInputPort("lcmt_panda_status", AbstractValue.Make(lcmt_panda_status()))
        self.DeclareVectorOutputPort("state_estimated", 2 * num_joints, self._calc)

    def _calc(self, context, output):
        msg = self._in.Eval(context)
        x = np.zeros(2 * self._n)
        if msg.num_joints == self._n:
            x[:self._n], x[self._n:] = msg.joint_position, msg.joint_velocity
        output.SetFromVector(x)


class CommandRateLimiter(ReleasableLeafSystem):
    """Inputs ``command`` (n), ``state`` ([q; v], 2n: the measured position it starts from) and ``valid``
    (1: whether ``state`` comes from an accepted status, StatusGuard's ``accepted``) -> output ``command``
    (n). See the module docstring. Until a status is accepted there is nothing to limit against and the
    command passes (the trial never gets here: it starts after ``wait_for_status``); from the first
    accepted status on, the output starts at the measured position. ``limited_steps`` counts the
    periods in which it clamped."""

    def __init__(self, v_max, period: float):
        super().__init__()
        self._dq = np.asarray(v_max, float) * float(period)
        if not (period > 0 and self._dq.ndim == 1 and (self._dq > 0).all() and np.isfinite(self._dq).all()):
            raise ValueError(f"CommandRateLimiter needs positive, finite velocity limits and period, got "
                             f"v_max={v_max}, period={period}")
        n = self._n = len(self._dq)
        self._cmd = self.DeclareVectorInputPort("command", n)
        self._measured = self.DeclareVectorInputPort("state", 2 * n)
        self._valid = self.DeclareVectorInputPort("valid", 1)
        self._x = self.DeclareDiscreteState(n + 2)  # [command sent; periods clamped; started]
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("command", BasicVector(n), self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _start(self, context, discrete_state):
        x = np.zeros(self._n + 2)
        u = self._cmd.Eval(context)
        if self._valid.Eval(context)[0]:
            x[:self._n], x[-1] = self._measured.Eval(context)[:self._n], 1.0
        elif np.isfinite(u).all():
            x[:self._n] = u
        discrete_state.get_mutable_vector(self._x).SetFromVector(x)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._x).get_value().copy()
        n, u = self._n, self._cmd.Eval(context)
        if not x[n + 1]:
            if not self._valid.Eval(context)[0]:
                if np.isfinite(u).all():
                    x[:n] = u  # nothing measured yet: nothing to limit against
                discrete_state.get_mutable_vector(self._x).SetFromVector(x)
                return
            x[:n], x[n + 1] = self._measured.Eval(context)[:n], 1.0
        last = x[:n].copy()
        if not np.isfinite(u).all():
            u = last  # never send a non-finite command: hold
        x[:n] = last + np.clip(u - last, -self._dq, self._dq)
        x[n] += float(np.any(np.abs(u - last) > self._dq))
        discrete_state.get_mutable_vector(self._x).SetFromVector(x)

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._x).get_value()[:self._n])

    def limited_steps(self, context) -> int:
        return int(context.get_discrete_state(self._x).get_value()[self._n])

"""Allegro hand <-> LCM: small systems that map our joint order to the driver's message order by name.

Our ports order the hand joints as ``ALLEGRO_JOINT_NAMES`` (joint_0..joint_15, as the stations do).
The driver's messages order them as ``message_joint_names`` (by default the same names, the Allegro
driver's own order: index, middle, ring, thumb, four joints each from the palm outwards).

Message fields used (Drake's ``drake.lcmt_allegro_command`` / ``drake.lcmt_allegro_status``):
  lcmt_allegro_command  utime (us), num_joints, joint_position[num_joints] (rad),
                        num_torques = 0, joint_torque[] (empty: position control)
  lcmt_allegro_status   utime (us), num_joints, joint_position_measured (rad),
                        joint_velocity_estimated (rad/s), joint_position_commanded (rad),
                        joint_torque_commanded (N m, sent as zeros by the emulator)

``AllegroCommandSender`` and ``AllegroStatusReceiver`` face the robot (hardware station);
``AllegroCommandReceiver`` and ``AllegroStatusSender`` stand in for the driver (emulator, simulation only).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from drake import lcmt_allegro_command, lcmt_allegro_status
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector

from dexgrasp_system.drake_release import ReleasableLeafSystem

NUM_ALLEGRO_JOINTS = 16
# Our port order (the same as dexgrasp_system.hand.kinematics.ALLEGRO_JOINT_NAMES, which is not
# imported here to keep this module free of torch).
PORT_JOINT_NAMES = tuple(f"joint_{i}" for i in range(NUM_ALLEGRO_JOINTS))


def message_order(message_joint_names: Sequence[str] = ()) -> np.ndarray:
    """Index array ``m`` with ``message[k] = port[m[k]]``. Empty names: the same order as our ports."""
    names = list(message_joint_names) or list(PORT_JOINT_NAMES)
    unknown = sorted(set(names) - set(PORT_JOINT_NAMES))
    if len(names) != NUM_ALLEGRO_JOINTS or len(set(names)) != NUM_ALLEGRO_JOINTS or unknown:
        raise ValueError(f"Allegro message joint names must be the 16 distinct names {PORT_JOINT_NAMES}; "
                         f"got {names} (unknown: {unknown})")
    return np.array([PORT_JOINT_NAMES.index(n) for n in names])


def _utime(context) -> int:
    return int(round(context.get_time() * 1e6))


class AllegroCommandSender(ReleasableLeafSystem):
    """Input ``position`` (16, rad, our joint order) -> output ``lcmt_allegro_command`` (message order)."""

    def __init__(self, message_joint_names: Sequence[str] = ()):
        super().__init__()
        self._m = message_order(message_joint_names)
        self.DeclareVectorInputPort("position", NUM_ALLEGRO_JOINTS)
        self.DeclareAbstractOutputPort("lcmt_allegro_command", lambda: AbstractValue.Make(lcmt_allegro_command()),
                                       self._calc)

    def _calc(self, context, output):
        q = self.get_input_port(0).Eval(context)
        msg = lcmt_allegro_command()
        msg.utime = _utime(context)
        msg.num_joints = NUM_ALLEGRO_JOINTS
        msg.joint_position = [float(x) for x in q[self._m]]
        msg.num_torques = 0
        msg.joint_torque = []
        output.set_value(msg)


class AllegroStatusReceiver(ReleasableLeafSystem):
    """Input ``lcmt_allegro_status`` -> output ``state_estimated`` (32: [q; v], rad and rad/s, our order).

    Until a status message with 16 joints arrives, the output is all zeros (as Drake's Panda receiver).
    """

    def __init__(self, message_joint_names: Sequence[str] = ()):
        super().__init__()
        self._m = message_order(message_joint_names)
        self.DeclareAbstractInputPort("lcmt_allegro_status", AbstractValue.Make(lcmt_allegro_status()))
        self.DeclareVectorOutputPort("state_estimated", 2 * NUM_ALLEGRO_JOINTS, self._calc)

    def _calc(self, context, output):
        msg = self.get_input_port(0).Eval(context)
        x = np.zeros(2 * NUM_ALLEGRO_JOINTS)
        if msg.num_joints == NUM_ALLEGRO_JOINTS:
            x[self._m] = msg.joint_position_measured
            x[NUM_ALLEGRO_JOINTS + self._m] = msg.joint_velocity_estimated
        elif msg.num_joints != 0:
            raise RuntimeError(f"lcmt_allegro_status has num_joints={msg.num_joints}; expected "
                               f"{NUM_ALLEGRO_JOINTS}. Is the driver configured for a 16-joint hand?")
        output.SetFromVector(x)


class AllegroCommandReceiver(ReleasableLeafSystem):
    """Simulation only (the emulator's stand-in for the driver).

    Input ``lcmt_allegro_command`` -> output ``position`` (16, rad, our order). Until a command with
    16 joints arrives it outputs ``initial_position`` (our order), so the hand holds still.
    """

    def __init__(self, initial_position: Sequence[float], message_joint_names: Sequence[str] = ()):
        super().__init__()
        self._m = message_order(message_joint_names)
        self._q0 = np.asarray(initial_position, float)
        if self._q0.shape != (NUM_ALLEGRO_JOINTS,):
            raise ValueError(f"initial_position needs {NUM_ALLEGRO_JOINTS} angles, got {self._q0.shape}")
        self.DeclareAbstractInputPort("lcmt_allegro_command", AbstractValue.Make(lcmt_allegro_command()))
        self.DeclareVectorOutputPort("position", BasicVector(NUM_ALLEGRO_JOINTS), self._calc)

    def _calc(self, context, output):
        msg = self.get_input_port(0).Eval(context)
        q = self._q0.copy()
        if msg.num_joints == NUM_ALLEGRO_JOINTS:
            q[self._m] = msg.joint_position
        elif msg.num_joints != 0:
            raise RuntimeError(f"lcmt_allegro_command has num_joints={msg.num_joints}; expected "
                               f"{NUM_ALLEGRO_JOINTS}")
        output.SetFromVector(q)


class AllegroStatusSender(ReleasableLeafSystem):
    """Simulation only (the emulator's stand-in for the driver).

    Inputs ``state`` (32: [q; v], our order) and ``position_commanded`` (16, our order) ->
    output ``lcmt_allegro_status`` (message order; torques sent as zeros).
    """

    def __init__(self, message_joint_names: Sequence[str] = ()):
        super().__init__()
        self._m = message_order(message_joint_names)
        self.DeclareVectorInputPort("state", 2 * NUM_ALLEGRO_JOINTS)
        self.DeclareVectorInputPort("position_commanded", NUM_ALLEGRO_JOINTS)
        self.DeclareAbstractOutputPort("lcmt_allegro_status", lambda: AbstractValue.Make(lcmt_allegro_status()),
                                       self._calc)

    def _calc(self, context, output):
        x = self.get_input_port(0).Eval(context)
        q_cmd = self.get_input_port(1).Eval(context)
        n = NUM_ALLEGRO_JOINTS
        msg = lcmt_allegro_status()
        msg.utime = _utime(context)
        msg.num_joints = n
        msg.joint_position_measured = [float(v) for v in x[:n][self._m]]
        msg.joint_velocity_estimated = [float(v) for v in x[n:][self._m]]
        msg.joint_position_commanded = [float(v) for v in q_cmd[self._m]]
        msg.joint_torque_commanded = [0.0] * n
        output.set_value(msg)

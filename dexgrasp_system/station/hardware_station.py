"""The hardware station: the real Panda, Allegro hand and camera behind LCM, as one Diagram.

Exported ports (the same names as the simulated station, station/sim_station.py; never ``sim_only.*``):
  inputs   panda.position_commanded (7, rad), allegro.position_commanded (16, rad, joint_0..15)
  outputs  panda.state_estimated (14: [q; v]), allegro.state_estimated (32: [q; v] by joint name),
           camera0.point_cloud (a Drake PointCloud in W)
           hardware.status (a watchdog.StatusReport: are the robot's status messages fresh?)
``camera0.depth_image`` is not exported: the camera driver sends point clouds, not images.

Watchdog (station/watchdog.py): the command inputs reach the senders through a ``StatusWatchdog``. If
the Panda or Allegro status goes older than ``hardware.status_timeout_s`` (no new message), the arm
command holds the last measured position, the hand its last command, and ``hardware.status`` says why.

Messages (channels from ``scenario.hardware``):
  Panda    lcmt_panda_command / lcmt_panda_status through pydrake's PandaCommandSender (position mode)
           and PandaStatusReceiver; state = [position_measured; velocity_measured].
  Allegro  lcmt_allegro_command / lcmt_allegro_status through station/lcm_allegro.py, by joint name.
  Camera   lcmt_point_cloud with float32 fields x, y, z (any point_step; other fields are ignored,
           non-finite points dropped). A message whose frame_name is "world" is already in W; any
           other frame_name is the camera frame C and is moved into W with ``hardware.X_WC``.
Until the first status message arrives the robot states are zeros and the cloud is empty, and the
command senders publish from the first step: start the Simulator only once a status has arrived
(``wait_for_status``), so that nothing commands zeros.

The LCM instance is a collaborator. If it is an ``LcmInterfaceSystem`` (already in a parent
diagram), this diagram uses it as is; otherwise an ``LcmInterfaceSystem`` is added here to pump it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from drake import (
    lcmt_allegro_command,
    lcmt_allegro_status,
    lcmt_panda_command,
    lcmt_panda_status,
    lcmt_point_cloud,
    lcmt_point_cloud_field,
)
from pydrake.common.value import AbstractValue
from pydrake.manipulation import PandaCommandSender, PandaControlMode, PandaStatusReceiver
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer

from dexgrasp_system.station.lcm_allegro import AllegroCommandSender, AllegroStatusReceiver
from dexgrasp_system.station.scenario import HardwareConfig, Scenario
from dexgrasp_system.station.watchdog import StatusWatchdog

NUM_PANDA_JOINTS = 7
WORLD_FRAME_NAME = "world"


@dataclass
class HardwareStation:
    diagram: object
    X_WC: RigidTransform  # the camera pose from the scenario (calibration)
    watchdog: StatusWatchdog | None = None
    status_subscribers: tuple = ()  # the Panda and Allegro status LcmSubscriberSystems (see wait_for_status)
    lcm: object = None  # the LCM it was built on (a DrakeLcmInterface or an LcmInterfaceSystem)


def wait_for_status(station: HardwareStation, timeout_s: float, pump=None) -> None:
    """Blocks until every status subscriber of ``station`` has received a message (or raises).

    ``pump()`` (optional) is called between waits, e.g. to advance an in-process emulator; without it,
    the LCM is handled here (``HandleSubscriptions``) as a robot's drivers publish on their own.
    """
    import time

    t0 = time.monotonic()
    while True:
        waiting = [s.get_name() for s in station.status_subscribers if s.WaitForMessage(0, timeout=1e-6) < 1]
        if not waiting:
            return
        if time.monotonic() - t0 > timeout_s:
            raise RuntimeError(f"no robot status within {timeout_s:.1f} s on {waiting}: are the Panda and Allegro "
                               "drivers running on this LCM bus (hardware.lcm_url)?")
        if pump is not None:
            pump()
        station.lcm.HandleSubscriptions(10)  # a DrakeLcm or an LcmInterfaceSystem: both have it


def decode_point_cloud(msg, X_WC: RigidTransform) -> np.ndarray:
    """p_WP (3, N) float64 of an lcmt_point_cloud's finite points; see the module docstring for frames."""
    n = msg.width * msg.height
    if n == 0:
        return np.zeros((3, 0))
    fields = {f.name: f for f in msg.fields}
    missing = [a for a in "xyz" if a not in fields or fields[a].datatype != lcmt_point_cloud_field.FLOAT32]
    if missing:
        raise ValueError(f"lcmt_point_cloud needs float32 fields x, y, z; missing or not float32: {missing} "
                         f"(fields: {[(f.name, f.datatype) for f in msg.fields]})")
    raw = np.frombuffer(bytes(msg.data[:msg.data_size]), np.uint8)
    if raw.size < n * msg.point_step:
        raise ValueError(f"lcmt_point_cloud has {raw.size} bytes for {n} points of {msg.point_step} bytes")
    rows = raw[:n * msg.point_step].reshape(n, msg.point_step)
    p = np.stack([rows[:, fields[a].byte_offset:fields[a].byte_offset + 4].copy().view(np.float32)[:, 0]
                  for a in "xyz"]).astype(float)
    p = p[:, np.isfinite(p).all(axis=0)]
    if msg.frame_name != WORLD_FRAME_NAME:
        p = X_WC.multiply(p)  # p_WP = X_WC p_CP
    return p


class PointCloudReceiver(LeafSystem):
    """Input ``lcmt_point_cloud`` (Python lcmtype) -> output ``point_cloud`` (Drake PointCloud in W, xyz)."""

    def __init__(self, X_WC: RigidTransform):
        super().__init__()
        self._X_WC = X_WC
        self.DeclareAbstractInputPort("lcmt_point_cloud", AbstractValue.Make(lcmt_point_cloud()))
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

    def _calc(self, context, output):
        p_WP = decode_point_cloud(self.get_input_port(0).Eval(context), self._X_WC)
        cloud = PointCloud(p_WP.shape[1], Fields(BaseField.kXYZs))
        cloud.mutable_xyzs()[:] = p_WP
        output.set_value(cloud)


def pumped_lcm(builder: DiagramBuilder, lcm):
    """The LCM interface for this diagram's publishers and subscribers (see the module docstring)."""
    if isinstance(lcm, LcmInterfaceSystem):
        return lcm
    return builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))


def make_hardware_station(scenario: Scenario, lcm) -> HardwareStation:
    """Builds the hardware interface Diagram from ``scenario.hardware``; ``lcm`` is a DrakeLcmInterface."""
    hw: HardwareConfig = scenario.hardware
    if hw is None:
        raise ValueError("make_hardware_station needs a scenario with a `hardware:` section "
                         "(see stations/hardware.yaml); use make_sim_station for simulation")
    builder = DiagramBuilder()
    bus = pumped_lcm(builder, lcm)

    # Panda.
    panda_cmd = builder.AddNamedSystem("panda.command_sender",
                                       PandaCommandSender(NUM_PANDA_JOINTS, PandaControlMode.kPosition))
    panda_pub = builder.AddNamedSystem("panda.command_publisher", LcmPublisherSystem.Make(
        hw.panda_command_channel, lcmt_panda_command, bus, publish_period=hw.command_period,
        use_cpp_serializer=True))
    builder.Connect(panda_cmd.get_output_port(), panda_pub.get_input_port())
    watchdog = builder.AddNamedSystem("watchdog", StatusWatchdog(
        hw.status_timeout_s, hw.status_startup_timeout_s, hw.watchdog_period,
        hw.panda_status_channel, hw.allegro_status_channel))
    builder.ExportInput(watchdog.GetInputPort("panda.position_commanded"), "panda.position_commanded")
    builder.Connect(watchdog.GetOutputPort("panda.position"), panda_cmd.get_input_port())
    panda_sub = builder.AddNamedSystem("panda.status_subscriber", LcmSubscriberSystem.Make(
        hw.panda_status_channel, lcmt_panda_status, bus, use_cpp_serializer=True))
    panda_status = builder.AddNamedSystem("panda.status_receiver", PandaStatusReceiver(NUM_PANDA_JOINTS))
    builder.Connect(panda_sub.get_output_port(), panda_status.get_input_port())
    panda_x = builder.AddNamedSystem("panda.state_mux", Multiplexer([NUM_PANDA_JOINTS, NUM_PANDA_JOINTS]))
    builder.Connect(panda_status.GetOutputPort("position_measured"), panda_x.get_input_port(0))
    builder.Connect(panda_status.GetOutputPort("velocity_measured"), panda_x.get_input_port(1))
    builder.ExportOutput(panda_x.get_output_port(), "panda.state_estimated")
    # The watchdog reads utime and the measured position from the Python message (a second subscriber).
    panda_sub_py = builder.AddNamedSystem("panda.status_subscriber_py", LcmSubscriberSystem.Make(
        hw.panda_status_channel, lcmt_panda_status, bus))
    builder.Connect(panda_sub_py.get_output_port(), watchdog.GetInputPort("panda_status"))

    # Allegro (Python lcmtypes: our systems are Python).
    hand_cmd = builder.AddNamedSystem("allegro.command_sender",
                                      AllegroCommandSender(hw.allegro_message_joint_names))
    hand_pub = builder.AddNamedSystem("allegro.command_publisher", LcmPublisherSystem.Make(
        hw.allegro_command_channel, lcmt_allegro_command, bus, publish_period=hw.command_period))
    builder.Connect(hand_cmd.get_output_port(), hand_pub.get_input_port())
    builder.ExportInput(watchdog.GetInputPort("allegro.position_commanded"), "allegro.position_commanded")
    builder.Connect(watchdog.GetOutputPort("allegro.position"), hand_cmd.get_input_port())
    hand_sub = builder.AddNamedSystem("allegro.status_subscriber", LcmSubscriberSystem.Make(
        hw.allegro_status_channel, lcmt_allegro_status, bus))
    hand_status = builder.AddNamedSystem("allegro.status_receiver",
                                         AllegroStatusReceiver(hw.allegro_message_joint_names))
    builder.Connect(hand_sub.get_output_port(), hand_status.get_input_port())
    builder.Connect(hand_sub.get_output_port(), watchdog.GetInputPort("allegro_status"))
    builder.ExportOutput(watchdog.GetOutputPort("status"), "hardware.status")
    builder.ExportOutput(hand_status.get_output_port(), "allegro.state_estimated")

    # Camera.
    X_WC = hw.X_WC.GetDeterministicValue()
    cam = scenario.camera.name
    cloud_sub = builder.AddNamedSystem(f"{cam}.point_cloud_subscriber", LcmSubscriberSystem.Make(
        hw.point_cloud_channel, lcmt_point_cloud, bus))
    cloud = builder.AddNamedSystem(f"{cam}.point_cloud_receiver", PointCloudReceiver(X_WC))
    builder.Connect(cloud_sub.get_output_port(), cloud.get_input_port())
    builder.ExportOutput(cloud.get_output_port(), f"{cam}.point_cloud")

    diagram = builder.Build()
    diagram.set_name("hardware_station")
    return HardwareStation(diagram, X_WC, watchdog, (panda_sub, hand_sub), bus)

"""The hardware station: the real Panda, Allegro hand and camera behind LCM, as one Diagram.

Exported ports (the same names as the simulated station, station/sim_station.py; never ``sim_only.*``):
  inputs   panda.position_commanded (7, rad), allegro.position_commanded (16, rad, joint_0..15)
  outputs  panda.state_estimated (14: [q; v]), allegro.state_estimated (32: [q; v] by joint name),
           camera0.point_cloud (a Drake PointCloud in W)
           hardware.status (a watchdog.StatusReport: are the robot's status messages fresh?)
``camera0.depth_image`` is not exported, whatever the camera source: the port set is the same for all
three (below), and perception reads the cloud.

Watchdog (station/watchdog.py): the command inputs reach the senders through a ``StatusWatchdog``. If
the Panda or Allegro status goes older than ``hardware.status_timeout_s`` (no new message), the arm
command holds the last measured position, the hand its last command, and ``hardware.status`` says why.

Messages (channels from ``scenario.hardware``):
  Panda    lcmt_panda_command / lcmt_panda_status through pydrake's PandaCommandSender (position mode)
           and PandaStatusReceiver; state = [position_measured; velocity_measured].
  Allegro  lcmt_allegro_command / lcmt_allegro_status through station/lcm_allegro.py, by joint name.
  Camera   by ``hardware.camera_source``:
           "point_cloud" (default): lcmt_point_cloud on ``point_cloud_channel`` with float32 fields
             x, y, z (any point_step; other fields are ignored, non-finite points dropped). A message
             whose frame_name is "world" is already in W; any other frame_name is the camera frame C
             and is moved into W with ``hardware.X_WC``.
           "depth_image": lcmt_image_array (Drake's camera-driver message, e.g. from
             ImageToLcmImageArrayT) on ``depth_image_channel``; its first PIXEL_FORMAT_DEPTH image,
             16U millimetres or 32F metres, uncompressed, zlib or (16U) PNG, any row_stride and byte
             order, is back-projected with the Azure Kinect NFOV model (perception/camera.py; the image
             must be its 640 x 576) in C and moved into W with ``hardware.X_WC``. Pixels that are not
             finite or not > 0 (the driver's "no depth") are dropped. A malformed message raises a
             ValueError naming the problem (``decode_depth_image``). Color and label images are ignored.
           "pyk4a": an Azure Kinect read in this process (station/azure_kinect.py, AzureKinectSource;
             needs the optional ``pyk4a`` package and the Azure Kinect SDK); no camera LCM.
Until the first status message arrives the robot states are zeros and the cloud is empty, and the
command senders publish from the first step: start the Simulator only once a status has arrived
(``wait_for_status``), so that nothing commands zeros.

The LCM instance is a collaborator. If it is an ``LcmInterfaceSystem`` (already in a parent
diagram), this diagram uses it as is; otherwise an ``LcmPump`` is added here to pump it
(station/lcm_pump.py: Python handlers on the bus, such as a message counter, are then safe beside the
planner's worker thread; under Drake's own ``LcmInterfaceSystem`` they crash the process).
"""

from __future__ import annotations

import dataclasses as dc
from dataclasses import dataclass

from drake import (
    lcmt_allegro_command,
    lcmt_allegro_status,
    lcmt_image_array,
    lcmt_panda_command,
    lcmt_panda_status,
    lcmt_point_cloud,
)
from pydrake.manipulation import PandaCommandSender, PandaControlMode
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem

from dexgrasp_system.robot_models import PANDA_JOINT_NAMES, joint_velocity_limits
from dexgrasp_system.station.camera_lcm import DepthImageReceiver, PointCloudReceiver
from dexgrasp_system.station.lcm_allegro import (
    NUM_ALLEGRO_JOINTS,
    PORT_JOINT_NAMES,
    AllegroCommandSender,
    AllegroStatusReceiver,
)
from dexgrasp_system.station.lcm_pump import LcmPump
from dexgrasp_system.station.link_guard import (
    ALLEGRO_ARRAYS,
    PANDA_ARRAYS,
    CommandRateLimiter,
    PandaStateFromStatus,
    StatusGuard,
    status_problem,
)
from dexgrasp_system.station.scenario import HardwareConfig, Scenario
from dexgrasp_system.station.watchdog import StatusWatchdog

NUM_PANDA_JOINTS = 7
_STATUS_CHECKS = {lcmt_panda_status: lambda m: status_problem(m, NUM_PANDA_JOINTS, PANDA_ARRAYS),
                  lcmt_allegro_status: lambda m: status_problem(m, NUM_ALLEGRO_JOINTS, ALLEGRO_ARRAYS)}


@dataclass
class HardwareStation:
    diagram: object
    X_WC: RigidTransform  # the camera pose from the scenario (calibration)
    watchdog: StatusWatchdog | None = None
    status_subscribers: tuple = ()  # the Panda and Allegro status LcmSubscriberSystems (see wait_for_status)
    lcm: object = None  # the LCM it was built on (a DrakeLcmInterface or an LcmInterfaceSystem)
    guards: dict = dc.field(default_factory=dict)  # {status channel: its StatusGuard} (link_report)


def wait_for_status(station: HardwareStation, timeout_s: float, pump=None) -> None:
    """Blocks until every status subscriber of ``station`` holds a message its StatusGuard would accept
    (or raises). ``pump()`` (optional) is called between waits, e.g. to advance an in-process emulator;
    without it, the LCM is handled here (``HandleSubscriptions``) as a robot's drivers publish on their own.
    """
    import time

    t0 = time.monotonic()
    checks = {s.get_name(): (s, _STATUS_CHECKS[type(s.get_output_port().Allocate().get_value())])
              for s in station.status_subscribers}
    while True:
        waiting = {}
        for name, (sub, check) in checks.items():
            if sub.WaitForMessage(0, timeout=1e-6) < 1:
                waiting[name] = "no message"
                continue
            ctx = sub.CreateDefaultContext()
            sub.ExecuteInitializationEvents(ctx)  # copies the latest message into ctx
            why = check(sub.get_output_port().Eval(ctx))
            if why:
                waiting[name] = f"latest message rejected: {why}"
        if not waiting:
            return
        if time.monotonic() - t0 > timeout_s:
            raise RuntimeError(f"no robot status within {timeout_s:.1f} s ({waiting}): are the Panda and Allegro "
                               "drivers running on this LCM bus (hardware.lcm_url)?")
        if pump is not None:
            pump()
        station.lcm.HandleSubscriptions(10)  # a DrakeLcm or an LcmInterfaceSystem: both have it


def link_report(station: HardwareStation, context) -> dict:
    """{status channel: {"rejected": messages its guard refused, "last_reason": why}} plus
    ``limited_steps`` ({"panda", "allegro"}: command periods the rate limiters clamped), from the trial
    Context ``context`` of the diagram that holds ``station.diagram``."""
    out = {ch: g.report(g.GetMyContextFromRoot(context)) for ch, g in station.guards.items()}
    out["limited_steps"] = {}
    for name in ("panda", "allegro"):
        limiter = station.diagram.GetSubsystemByName(f"{name}.rate_limiter")
        out["limited_steps"][name] = limiter.limited_steps(limiter.GetMyContextFromRoot(context))
    return out


def pumped_lcm(builder: DiagramBuilder, lcm):
    """The LCM interface for this diagram's publishers and subscribers (see the module docstring)."""
    if isinstance(lcm, LcmInterfaceSystem):
        return lcm
    builder.AddNamedSystem("lcm", LcmPump(lcm))
    return lcm


def make_hardware_station(scenario: Scenario, lcm) -> HardwareStation:
    """Builds the hardware interface Diagram from ``scenario.hardware``; ``lcm`` is a DrakeLcmInterface."""
    hw: HardwareConfig = scenario.hardware
    if hw is None:
        raise ValueError("make_hardware_station needs a scenario with a `hardware:` section "
                         "(see stations/hardware.yaml); use make_sim_station for simulation")
    builder = DiagramBuilder()
    bus = pumped_lcm(builder, lcm)

    # Status: each subscriber's message passes a StatusGuard (station/link_guard.py) before anything reads
    # it; commands pass the watchdog, then a CommandRateLimiter, then the sender.
    v = joint_velocity_limits(PANDA_JOINT_NAMES + PORT_JOINT_NAMES)  # one plant for both
    v_panda, v_hand = v[:NUM_PANDA_JOINTS], v[NUM_PANDA_JOINTS:]
    guards = {}

    def guarded(channel, lcm_type, n, arrays, name):
        sub = builder.AddNamedSystem(f"{name}.status_subscriber", LcmSubscriberSystem.Make(channel, lcm_type, bus))
        guard = guards[channel] = builder.AddNamedSystem(f"{name}.status_guard", StatusGuard(
            lcm_type, n, arrays, hw.watchdog_period))
        builder.Connect(sub.get_output_port(), guard.GetInputPort("raw"))
        return sub, guard

    def limited(name, v_max, command_input, state_output, guard):
        limiter = builder.AddNamedSystem(f"{name}.rate_limiter", CommandRateLimiter(v_max, hw.command_period))
        builder.Connect(command_input, limiter.GetInputPort("command"))
        builder.Connect(state_output, limiter.GetInputPort("state"))
        builder.Connect(guard.GetOutputPort("accepted"), limiter.GetInputPort("valid"))
        return limiter.GetOutputPort("command")

    watchdog = builder.AddNamedSystem("watchdog", StatusWatchdog(
        hw.status_timeout_s, hw.status_startup_timeout_s, hw.watchdog_period,
        hw.panda_status_channel, hw.allegro_status_channel, hw.camera_timeout_s))

    # Panda.
    panda_sub, panda_guard = guarded(hw.panda_status_channel, lcmt_panda_status, NUM_PANDA_JOINTS, PANDA_ARRAYS,
                                     "panda")
    panda_state = builder.AddNamedSystem("panda.status_receiver", PandaStateFromStatus(NUM_PANDA_JOINTS))
    builder.Connect(panda_guard.GetOutputPort("message"), panda_state.get_input_port())
    builder.Connect(panda_guard.GetOutputPort("message"), watchdog.GetInputPort("panda_status"))
    builder.ExportOutput(panda_state.get_output_port(), "panda.state_estimated")
    panda_cmd = builder.AddNamedSystem("panda.command_sender",
                                       PandaCommandSender(NUM_PANDA_JOINTS, PandaControlMode.kPosition))
    panda_pub = builder.AddNamedSystem("panda.command_publisher", LcmPublisherSystem.Make(
        hw.panda_command_channel, lcmt_panda_command, bus, publish_period=hw.command_period,
        use_cpp_serializer=True))
    builder.Connect(panda_cmd.get_output_port(), panda_pub.get_input_port())
    builder.ExportInput(watchdog.GetInputPort("panda.position_commanded"), "panda.position_commanded")
    builder.Connect(limited("panda", v_panda, watchdog.GetOutputPort("panda.position"),
                            panda_state.get_output_port(), panda_guard), panda_cmd.get_input_port())

    # Allegro (Python lcmtypes: our systems are Python).
    hand_sub, hand_guard = guarded(hw.allegro_status_channel, lcmt_allegro_status, NUM_ALLEGRO_JOINTS,
                                   ALLEGRO_ARRAYS, "allegro")
    hand_status = builder.AddNamedSystem("allegro.status_receiver",
                                         AllegroStatusReceiver(hw.allegro_message_joint_names))
    builder.Connect(hand_guard.GetOutputPort("message"), hand_status.get_input_port())
    builder.Connect(hand_guard.GetOutputPort("message"), watchdog.GetInputPort("allegro_status"))
    builder.ExportOutput(hand_status.get_output_port(), "allegro.state_estimated")
    hand_cmd = builder.AddNamedSystem("allegro.command_sender",
                                      AllegroCommandSender(hw.allegro_message_joint_names))
    hand_pub = builder.AddNamedSystem("allegro.command_publisher", LcmPublisherSystem.Make(
        hw.allegro_command_channel, lcmt_allegro_command, bus, publish_period=hw.command_period))
    builder.Connect(hand_cmd.get_output_port(), hand_pub.get_input_port())
    builder.ExportInput(watchdog.GetInputPort("allegro.position_commanded"), "allegro.position_commanded")
    builder.Connect(limited("allegro", v_hand, watchdog.GetOutputPort("allegro.position"),
                            hand_status.get_output_port(), hand_guard), hand_cmd.get_input_port())
    builder.ExportOutput(watchdog.GetOutputPort("status"), "hardware.status")

    # Camera.
    X_WC = hw.X_WC.GetDeterministicValue()
    cam = scenario.camera.name
    if hw.camera_source == "pyk4a":
        from dexgrasp_system.station.azure_kinect import AzureKinectSource

        cloud = builder.AddNamedSystem(f"{cam}.azure_kinect", AzureKinectSource(
            X_WC, device_id=hw.pyk4a_device_id, period=hw.pyk4a_period, timeout_s=hw.pyk4a_timeout_s,
            intrinsics=hw.pyk4a_intrinsics))
    else:
        if hw.camera_source == "depth_image":
            sub = LcmSubscriberSystem.Make(hw.depth_image_channel, lcmt_image_array, bus)
            receiver = DepthImageReceiver(X_WC, period=hw.watchdog_period)
            names = (f"{cam}.depth_image_subscriber", f"{cam}.depth_image_receiver")
        else:
            sub = LcmSubscriberSystem.Make(hw.point_cloud_channel, lcmt_point_cloud, bus)
            receiver = PointCloudReceiver(X_WC, period=hw.watchdog_period)
            names = (f"{cam}.point_cloud_subscriber", f"{cam}.point_cloud_receiver")
        cloud_sub = builder.AddNamedSystem(names[0], sub)
        cloud = builder.AddNamedSystem(names[1], receiver)
        builder.Connect(cloud_sub.get_output_port(), cloud.get_input_port())
        builder.Connect(cloud.GetOutputPort("report"), watchdog.GetInputPort("camera"))
    builder.ExportOutput(cloud.GetOutputPort("point_cloud"), f"{cam}.point_cloud")

    diagram = builder.Build()
    diagram.set_name("hardware_station")
    return HardwareStation(diagram, X_WC, watchdog, (panda_sub, hand_sub), bus, guards)

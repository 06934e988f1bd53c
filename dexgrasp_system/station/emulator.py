"""SIMULATION ONLY: the simulated station behind the hardware's LCM messages (a robot emulator).

It stands in for the Panda driver, the Allegro driver and the camera driver on the channels of
``scenario.hardware``, so that the hardware station (station/hardware_station.py) and everything above
it run unchanged against a simulation:
  subscribes  lcmt_panda_command (position mode; PandaCommandReceiver; before the first command the
              arm holds its initial measured position), lcmt_allegro_command (before the first command
              the hand holds ``scenario.q_home_allegro``)
  publishes   lcmt_panda_status (commanded and measured positions, measured velocities; the other
              fields zeros) and lcmt_allegro_status every ``hardware.emulator_status_period``;
              lcmt_point_cloud (Drake's PointCloudToLcm: x, y, z float32 in the camera frame C,
              frame_name = the camera's name, unorganised, the finite points of the depth image only;
              about 130k points, 1.6 MB, for the 640 x 576 camera at the default scene: not subsampled,
              which in-process memq:// handles easily) every ``hardware.emulator_camera_period``;
              or, when ``hardware.camera_source`` is "depth_image", lcmt_image_array instead (Drake's
              ImageToLcmImageArrayT: the one ImageDepth32F depth image in metres, frame name the
              camera's, zlib-compressed if ``hardware.emulator_depth_image_zlib``; 1.5 MB raw) on
              ``hardware.depth_image_channel`` at the same period. (For "pyk4a" the hardware side reads
              a real Azure Kinect: the emulator still publishes point clouds, which nobody reads.)
The simulated camera's pose comes from ``scenario.camera``; ``hardware.X_WC`` should equal it (it does
in stations/hardware.yaml) for the hardware station's clouds to land where the simulated ones are.

The emulator's diagram has no inputs. It exports the simulated station's outputs, prefixed
``sim_only.`` (e.g. ``sim_only.panda.state_estimated``, ``sim_only.body_poses``), for tests and judging.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from drake import (
    lcmt_allegro_command,
    lcmt_allegro_status,
    lcmt_image_array,
    lcmt_panda_command,
    lcmt_panda_status,
    lcmt_point_cloud,
)
from pydrake.manipulation import PandaCommandReceiver, PandaControlMode, PandaStatusSender
from pydrake.perception import DepthImageToPointCloud, PointCloudToLcm
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer
from pydrake.systems.sensors import ImageToLcmImageArrayT, PixelType

from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV
from dexgrasp_system.station.hardware_station import NUM_PANDA_JOINTS, pumped_lcm
from dexgrasp_system.station.lcm_allegro import AllegroCommandReceiver, AllegroStatusSender
from dexgrasp_system.station.scenario import Scenario
from dexgrasp_system.station.sim_station import SimStation, make_sim_station


@dataclass
class StationEmulator:
    diagram: object
    sim: SimStation  # the simulated station inside (its plant, X_WC, ...)
    simulator: object = None  # the Simulator advancing it, once a trial has made one (pick_and_rotate.run_trial)
    link: object = None  # a link_faults.FaultyLink between it and the hardware station, when faults are injected


def make_station_emulator(scenario: Scenario, lcm, meshcat=None) -> StationEmulator:
    """Simulation only. Builds the emulator Diagram; ``lcm`` is a DrakeLcmInterface (memq:// in tests)."""
    hw = scenario.hardware
    if hw is None:
        raise ValueError("make_station_emulator needs a scenario with a `hardware:` section for its "
                         "channels (see stations/hardware.yaml)")
    builder = DiagramBuilder()
    bus = pumped_lcm(builder, lcm)
    sim = make_sim_station(scenario, meshcat)
    station = builder.AddNamedSystem("sim_station", sim.diagram)

    # Panda driver stand-in.
    panda_sub = builder.AddNamedSystem("panda.command_subscriber", LcmSubscriberSystem.Make(
        hw.panda_command_channel, lcmt_panda_command, bus, use_cpp_serializer=True))
    panda_cmd = builder.AddNamedSystem("panda.command_receiver",
                                       PandaCommandReceiver(NUM_PANDA_JOINTS, PandaControlMode.kPosition))
    x_panda = builder.AddNamedSystem("panda.state_demux", Demultiplexer([NUM_PANDA_JOINTS, NUM_PANDA_JOINTS]))
    builder.Connect(station.GetOutputPort("panda.state_estimated"), x_panda.get_input_port())
    builder.Connect(panda_sub.get_output_port(), panda_cmd.GetInputPort("lcmt_panda_command"))
    builder.Connect(x_panda.get_output_port(0), panda_cmd.GetInputPort("position_measured"))
    builder.Connect(panda_cmd.GetOutputPort("position"), station.GetInputPort("panda.position_commanded"))
    panda_status = builder.AddNamedSystem("panda.status_sender", PandaStatusSender(NUM_PANDA_JOINTS))
    builder.Connect(panda_cmd.GetOutputPort("position"), panda_status.GetInputPort("position_commanded"))
    builder.Connect(x_panda.get_output_port(0), panda_status.GetInputPort("position_measured"))
    builder.Connect(x_panda.get_output_port(1), panda_status.GetInputPort("velocity_measured"))
    # The simulation does not report these: they are sent as zeros.
    zeros = builder.AddNamedSystem("panda.unmeasured", ConstantVectorSource(np.zeros(NUM_PANDA_JOINTS)))
    for name in ("velocity_commanded", "acceleration_commanded", "torque_commanded", "torque_measured",
                 "torque_external"):
        builder.Connect(zeros.get_output_port(), panda_status.GetInputPort(name))
    panda_pub = builder.AddNamedSystem("panda.status_publisher", LcmPublisherSystem.Make(
        hw.panda_status_channel, lcmt_panda_status, bus, publish_period=hw.emulator_status_period,
        use_cpp_serializer=True))
    builder.Connect(panda_status.get_output_port(), panda_pub.get_input_port())

    # Allegro driver stand-in.
    hand_sub = builder.AddNamedSystem("allegro.command_subscriber", LcmSubscriberSystem.Make(
        hw.allegro_command_channel, lcmt_allegro_command, bus))
    hand_cmd = builder.AddNamedSystem("allegro.command_receiver", AllegroCommandReceiver(
        scenario.q_home_allegro, hw.allegro_message_joint_names))
    builder.Connect(hand_sub.get_output_port(), hand_cmd.get_input_port())
    builder.Connect(hand_cmd.get_output_port(), station.GetInputPort("allegro.position_commanded"))
    hand_status = builder.AddNamedSystem("allegro.status_sender",
                                         AllegroStatusSender(hw.allegro_message_joint_names))
    builder.Connect(station.GetOutputPort("allegro.state_estimated"), hand_status.GetInputPort("state"))
    builder.Connect(hand_cmd.get_output_port(), hand_status.GetInputPort("position_commanded"))
    hand_pub = builder.AddNamedSystem("allegro.status_publisher", LcmPublisherSystem.Make(
        hw.allegro_status_channel, lcmt_allegro_status, bus, publish_period=hw.emulator_status_period))
    builder.Connect(hand_status.get_output_port(), hand_pub.get_input_port())

    # Camera driver stand-in.
    cam = scenario.camera.name
    if hw.camera_source == "depth_image":  # the depth image itself
        to_lcm = builder.AddNamedSystem(f"{cam}.to_lcm_image_array",
                                        ImageToLcmImageArrayT(do_compress=hw.emulator_depth_image_zlib))
        depth_in = to_lcm.DeclareImageInputPort[PixelType.kDepth32F](cam)
        builder.Connect(station.GetOutputPort(f"{cam}.depth_image"), depth_in)
        image_pub = builder.AddNamedSystem(f"{cam}.depth_image_publisher", LcmPublisherSystem.Make(
            hw.depth_image_channel, lcmt_image_array, bus, publish_period=hw.emulator_camera_period,
            use_cpp_serializer=True))
        builder.Connect(to_lcm.get_output_port(), image_pub.get_input_port())
    else:  # the depth image back-projected in C (no camera pose input: X_CC)
        to_cloud = builder.AddNamedSystem(f"{cam}.to_point_cloud_C", DepthImageToPointCloud(
            AZURE_KINECT_NFOV.drake_camera_info(), PixelType.kDepth32F))
        builder.Connect(station.GetOutputPort(f"{cam}.depth_image"), to_cloud.depth_image_input_port())
        to_lcm = builder.AddNamedSystem(f"{cam}.to_lcm", PointCloudToLcm(frame_name=cam))
        builder.Connect(to_cloud.point_cloud_output_port(), to_lcm.get_input_port())
        cloud_pub = builder.AddNamedSystem(f"{cam}.point_cloud_publisher", LcmPublisherSystem.Make(
            hw.point_cloud_channel, lcmt_point_cloud, bus, publish_period=hw.emulator_camera_period,
            use_cpp_serializer=True))
        builder.Connect(to_lcm.get_output_port(), cloud_pub.get_input_port())

    for i in range(sim.diagram.num_output_ports()):
        name = sim.diagram.get_output_port(i).get_name()
        builder.ExportOutput(station.GetOutputPort(name), name if name.startswith("sim_only.") else f"sim_only.{name}")
    diagram = builder.Build()
    diagram.set_name("station_emulator")
    return StationEmulator(diagram, sim)

"""The hardware station's camera sources: point clouds, depth images (lcmt_image_array) and pyk4a.

Never multicast: every DrakeLcm here is "memq://" (in-process). pyk4a is never installed here: its
tests inject a fake module through sys.modules.
"""

from __future__ import annotations

import dataclasses as dc
import io
import re
import sys
import types
import zlib

import numpy as np
import pytest
from drake import lcmt_image, lcmt_image_array, lcmt_point_cloud
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import DepthImageToPointCloud, PointCloudToLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F, ImageToLcmImageArrayT, PixelType

from dexgrasp_system import paths
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV
from dexgrasp_system.station import azure_kinect
from dexgrasp_system.station.camera_lcm import (
    DepthImageReceiver,
    PointCloudReceiver,
    back_project_depth,
    decode_depth_image,
)
from dexgrasp_system.station.emulator import make_station_emulator
from dexgrasp_system.station.hardware_station import (
    make_hardware_station,
)
from dexgrasp_system.station.scenario import HardwareConfig, load_scenario

HARDWARE_YAML = paths.STATIONS_DIR / "hardware.yaml"
W, H = AZURE_KINECT_NFOV.width, AZURE_KINECT_NFOV.height
X_WC = RigidTransform(RollPitchYaw(-2.2, 0.1, 0.9), [1.25, -0.55, 0.75])


@pytest.fixture(scope="module")
def hw_scenario():
    return load_scenario(HARDWARE_YAML)


def _with_hardware(scenario, **fields):
    return dc.replace(scenario, hardware=dc.replace(scenario.hardware, **fields))


def _depth_m(seed=0):
    """A 640 x 576 depth image in metres: a tilted plane with holes (0), too-far (inf) and NaN pixels."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W]
    depth = (0.8 + 0.002 * u + 0.001 * v + 0.001 * rng.standard_normal((H, W))).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0.0
    depth[:20, :] = np.inf
    depth[-5:, :30] = np.nan
    return depth


def _lcm_image(raw: bytes, channel_type, width=W, height=H, row_stride=None, bigendian=False,
               compression=lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED, pixel_format=lcmt_image.PIXEL_FORMAT_DEPTH):
    im = lcmt_image()
    im.header.frame_name = "camera0"
    im.width, im.height, im.bigendian = width, height, bigendian
    im.row_stride = row_stride if row_stride is not None else width * (4 if channel_type ==
                                                                       lcmt_image.CHANNEL_TYPE_FLOAT32 else 2)
    im.pixel_format, im.channel_type, im.compression_method = pixel_format, channel_type, compression
    im.data, im.size = raw, len(raw)
    return im


def _array(*images):
    msg = lcmt_image_array()
    msg.images, msg.num_images = list(images), len(images)
    return lcmt_image_array.decode(msg.encode())  # as a subscriber would hand it over


def _publish_depth_over_memq(depth: np.ndarray, channel: str, lcm_type, add_converter):
    """``depth`` as a constant ImageDepth32F, through the systems ``add_converter(builder, image_port)``
    adds (returning their message output port), published once on a memq LCM; the decoded message."""
    lcm = DrakeLcm("memq://")
    got = []
    lcm.Subscribe(channel, lambda data: got.append(lcm_type.decode(data)))
    builder = DiagramBuilder()
    image = ImageDepth32F(W, H)
    image.mutable_data[:, :, 0] = depth
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    message_port = add_converter(builder, source.get_output_port())
    pub = builder.AddSystem(LcmPublisherSystem.Make(channel, lcm_type, lcm, use_cpp_serializer=True))
    builder.Connect(message_port, pub.get_input_port())
    diagram = builder.Build()
    diagram.ForcedPublish(diagram.CreateDefaultContext())
    assert lcm.HandleSubscriptions(0) == 1
    return got[0]


def _drake_image_array(depth: np.ndarray, do_compress: bool) -> lcmt_image_array:
    """``depth`` through Drake's ImageToLcmImageArrayT and a memq LCM, as the Python message."""
    def convert(builder, image_port):
        to_lcm = builder.AddSystem(ImageToLcmImageArrayT(do_compress=do_compress))
        builder.Connect(image_port, to_lcm.DeclareImageInputPort[PixelType.kDepth32F]("camera0"))
        return to_lcm.get_output_port()

    return _publish_depth_over_memq(depth, "IMAGES", lcmt_image_array, convert)


def _drake_point_cloud_message(depth: np.ndarray) -> lcmt_point_cloud:
    """``depth`` the emulator's way: DepthImageToPointCloud (in C) + PointCloudToLcm, over memq."""
    def convert(builder, image_port):
        to_cloud = builder.AddSystem(DepthImageToPointCloud(AZURE_KINECT_NFOV.drake_camera_info(),
                                                            PixelType.kDepth32F))
        builder.Connect(image_port, to_cloud.depth_image_input_port())
        to_lcm = builder.AddSystem(PointCloudToLcm(frame_name="camera0"))
        builder.Connect(to_cloud.point_cloud_output_port(), to_lcm.get_input_port())
        return to_lcm.get_output_port()

    return _publish_depth_over_memq(depth, "CLOUD", lcmt_point_cloud, convert)


def _receive(system, msg):
    ctx = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(ctx, msg)
    system.ExecuteInitializationEvents(ctx)  # the receiver looks at its input
    return system.GetOutputPort("point_cloud").Eval(ctx).xyzs()


# --- Configuration -------------------------------------------------------------------------------

def test_camera_source_defaults_to_point_cloud_and_is_validated(hw_scenario):
    assert HardwareConfig().camera_source == "point_cloud"
    hw = hw_scenario.hardware
    assert hw.camera_source == "point_cloud" and hw.depth_image_channel == "DRAKE_RGBD_CAMERA_IMAGES_camera0"
    with pytest.raises(ValueError, match="hardware.camera_source='kinect': must be one of"):
        HardwareConfig(camera_source="kinect")
    with pytest.raises(ValueError, match="pyk4a_intrinsics"):
        HardwareConfig(pyk4a_intrinsics="mine")
    with pytest.raises(ValueError, match="pyk4a_period"):
        HardwareConfig(pyk4a_period=0.0)


def test_every_camera_source_exports_the_same_ports(hw_scenario, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(np.zeros((H, W), np.uint16)))

    def outputs(source):
        d = make_hardware_station(_with_hardware(hw_scenario, camera_source=source), DrakeLcm("memq://")).diagram
        return {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}

    assert outputs("depth_image") == outputs("point_cloud") == outputs("pyk4a")
    assert "camera0.point_cloud" in outputs("point_cloud")


# --- Depth images --------------------------------------------------------------------------------

def test_depth_image_decoding_handles_what_lcmt_image_allows():
    depth = _depth_m()
    # 32F metres, uncompressed and zlib, as Drake's ImageToLcmImageArrayT makes them.
    for compress in (False, True):
        msg = _drake_image_array(depth, compress)
        assert msg.images[0].compression_method == (lcmt_image.COMPRESSION_METHOD_ZLIB if compress else
                                                    lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED)
        np.testing.assert_array_equal(decode_depth_image(msg), depth.astype(np.float64))
    # 16U millimetres: little- and big-endian, padded rows, zlib, PNG.
    mm = np.where(np.isfinite(depth), np.round(depth * 1000), 0).astype(np.uint16)
    m = mm * 1e-3
    u16 = lcmt_image.CHANNEL_TYPE_UINT16
    np.testing.assert_array_equal(decode_depth_image(_array(_lcm_image(mm.astype("<u2").tobytes(), u16))), m)
    np.testing.assert_array_equal(decode_depth_image(_array(_lcm_image(mm.astype(">u2").tobytes(), u16,
                                                                       bigendian=True))), m)
    padded = np.zeros((H, W + 3), "<u2")
    padded[:, :W] = mm
    np.testing.assert_array_equal(decode_depth_image(_array(_lcm_image(padded.tobytes(), u16,
                                                                       row_stride=2 * (W + 3)))), m)
    np.testing.assert_array_equal(decode_depth_image(_array(_lcm_image(
        zlib.compress(mm.tobytes()), u16, compression=lcmt_image.COMPRESSION_METHOD_ZLIB))), m)
    pil = pytest.importorskip("PIL.Image")
    png = io.BytesIO()
    pil.fromarray(mm).save(png, format="PNG")
    np.testing.assert_array_equal(decode_depth_image(_array(_lcm_image(
        png.getvalue(), u16, compression=lcmt_image.COMPRESSION_METHOD_PNG))), m)
    # The depth image is found among other images; an empty array (no message yet) is None.
    rgba = _lcm_image(bytes(4 * W * H), lcmt_image.CHANNEL_TYPE_UINT8, row_stride=4 * W,
                      pixel_format=lcmt_image.PIXEL_FORMAT_RGBA)
    np.testing.assert_array_equal(decode_depth_image(_array(rgba, _lcm_image(mm.tobytes(), u16))), m)
    assert decode_depth_image(lcmt_image_array()) is None


def test_depth_image_path_gives_the_point_cloud_path_cloud_from_the_same_image():
    depth = _depth_m(1)
    p_cloud = _receive(PointCloudReceiver(X_WC), _drake_point_cloud_message(depth))
    for compress in (False, True):
        p_depth = _receive(DepthImageReceiver(X_WC), _drake_image_array(depth, compress))
        assert p_depth.shape == p_cloud.shape and p_depth.shape[1] > 0.8 * W * H
        np.testing.assert_allclose(p_depth, p_cloud, atol=1e-5)  # float32 in Drake's back-projection
    # ... and the camera model's back-projection (valid pixels in range here: the same set).
    p_model = X_WC.multiply(AZURE_KINECT_NFOV.depth_to_points_C(np.where(np.isfinite(depth), depth, 0)).T)
    np.testing.assert_allclose(back_project_depth(depth, X_WC), p_model, atol=1e-12)
    assert back_project_depth(np.zeros((H, W)), X_WC).shape == (3, 0)


@pytest.mark.parametrize("image, match", [
    (_lcm_image(bytes(W * H), lcmt_image.CHANNEL_TYPE_UINT8), "channel type UINT8"),
    (_lcm_image(bytes(4 * W * H), lcmt_image.CHANNEL_TYPE_UINT8, pixel_format=lcmt_image.PIXEL_FORMAT_RGBA),
     r"no depth image .*'RGBA'"),
    (_lcm_image(bytes(2 * 320 * 288), lcmt_image.CHANNEL_TYPE_UINT16, width=320, height=288),
     "is 320 x 288 .* 640 x 576"),
    (_lcm_image(bytes(2 * W * H - 2), lcmt_image.CHANNEL_TYPE_UINT16), f"{2 * W * H - 2} bytes .* needs {2 * W * H}"),
    (_lcm_image(bytes(4 * W * H), lcmt_image.CHANNEL_TYPE_FLOAT32, row_stride=W), "row_stride 640 <"),
    (_lcm_image(b"not zlib", lcmt_image.CHANNEL_TYPE_UINT16, compression=lcmt_image.COMPRESSION_METHOD_ZLIB),
     "zlib decompression failed"),
    (_lcm_image(b"\xff\xd8", lcmt_image.CHANNEL_TYPE_UINT16, compression=lcmt_image.COMPRESSION_METHOD_JPEG),
     "compression method JPEG"),
    (_lcm_image(b"", lcmt_image.CHANNEL_TYPE_FLOAT32, compression=lcmt_image.COMPRESSION_METHOD_PNG),
     "PNG depth must be UINT16"),
])
def test_malformed_depth_images_raise_an_error_naming_the_problem(image, match):
    with pytest.raises(ValueError, match=match):
        decode_depth_image(_array(image))


def test_malformed_depth_image_over_memq_is_rejected_and_reported_not_raised(hw_scenario):
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(lcm))
    station = builder.AddSystem(make_hardware_station(_with_hardware(hw_scenario, camera_source="depth_image"),
                                                      bus).diagram)
    for name, n in (("panda.position_commanded", 7), ("allegro.position_commanded", 16)):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(n))).get_output_port(),
                        station.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.01)
    ctx = station.GetMyContextFromRoot(simulator.get_context())
    assert station.GetOutputPort("camera0.point_cloud").Eval(ctx).size() == 0  # nothing received yet
    bad = _array(_lcm_image(bytes(2 * 320 * 288), lcmt_image.CHANNEL_TYPE_UINT16, width=320, height=288))
    lcm.Publish(hw_scenario.hardware.depth_image_channel, bad.encode())
    simulator.AdvanceTo(0.02)  # one corrupt message must not stop the trial: kept out, counted, explained
    ctx = station.GetMyContextFromRoot(simulator.get_context())
    assert station.GetOutputPort("camera0.point_cloud").Eval(ctx).size() == 0
    status = station.GetOutputPort("hardware.status").Eval(ctx)
    assert (status.camera_accepted, status.camera_rejected) == (0, 1)
    assert re.search("320 x 288 .* NFOV unbinned", status.camera_reason), status.camera_reason


def test_emulated_depth_images_over_memq_match_the_point_cloud_path(hw_scenario):
    """Emulator publishing depth images (zlib) + the hardware station's depth-image path, and beside it
    the point-cloud path fed from the same emulated depth image, all on one memq bus."""
    sc = _with_hardware(hw_scenario, camera_source="depth_image", emulator_depth_image_zlib=True)
    hw = sc.hardware
    builder = DiagramBuilder()
    bus = builder.AddSystem(LcmInterfaceSystem(DrakeLcm("memq://")))
    emulator = builder.AddSystem(make_station_emulator(sc, bus).diagram)
    station = builder.AddSystem(make_hardware_station(sc, bus).diagram)
    for name, q in (("panda.position_commanded", sc.q_home_panda), ("allegro.position_commanded", sc.q_home_allegro)):
        builder.Connect(builder.AddSystem(ConstantVectorSource(q)).get_output_port(), station.GetInputPort(name))
    # The point-cloud path: the emulator's old camera driver, and the hardware station's receiver.
    to_cloud = builder.AddSystem(DepthImageToPointCloud(AZURE_KINECT_NFOV.drake_camera_info(), PixelType.kDepth32F))
    builder.Connect(emulator.GetOutputPort("sim_only.camera0.depth_image"), to_cloud.depth_image_input_port())
    to_lcm = builder.AddSystem(PointCloudToLcm(frame_name="camera0"))
    builder.Connect(to_cloud.point_cloud_output_port(), to_lcm.get_input_port())
    pub = builder.AddSystem(LcmPublisherSystem.Make(hw.point_cloud_channel, lcmt_point_cloud, bus,
                                                    publish_period=hw.emulator_camera_period, use_cpp_serializer=True))
    builder.Connect(to_lcm.get_output_port(), pub.get_input_port())
    sub = builder.AddSystem(LcmSubscriberSystem.Make(hw.point_cloud_channel, lcmt_point_cloud, bus))
    receiver = builder.AddSystem(PointCloudReceiver(hw.X_WC.GetDeterministicValue()))
    builder.Connect(sub.get_output_port(), receiver.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.05)
    ctx = simulator.get_context()
    p_depth = station.GetOutputPort("camera0.point_cloud").Eval(station.GetMyContextFromRoot(ctx)).xyzs()
    p_cloud = receiver.GetOutputPort("point_cloud").Eval(receiver.GetMyContextFromRoot(ctx)).xyzs()
    assert p_depth.shape[1] > 10000
    assert p_depth.shape == p_cloud.shape
    np.testing.assert_allclose(p_depth, p_cloud, atol=1e-5)
    # The simulated station's own cloud in W (same image; its X_WC is the camera's, = hardware.X_WC).
    p_sim = emulator.GetOutputPort("sim_only.camera0.point_cloud").Eval(emulator.GetMyContextFromRoot(ctx)).xyzs()
    p_sim = p_sim[:, np.isfinite(p_sim).all(axis=0)]
    assert abs(p_depth.shape[1] - p_sim.shape[1]) < 0.02 * p_sim.shape[1]
    assert np.allclose(np.median(p_depth, axis=1), np.median(p_sim, axis=1), atol=2e-3)
    assert np.mean(np.abs(p_depth[2]) < 2e-3) > 0.3  # the table top, z = 0 in W


# --- pyk4a ---------------------------------------------------------------------------------------

def _fake_pyk4a(depth_mm: np.ndarray, xyz_mm: np.ndarray | None = None):
    """A stand-in for the pyk4a module: PyK4A devices whose captures hold ``depth_mm``."""
    mod = types.ModuleType("pyk4a")
    mod.devices = []
    mod.ColorResolution = types.SimpleNamespace(OFF="color off")
    mod.DepthMode = types.SimpleNamespace(NFOV_UNBINNED="nfov unbinned")
    mod.FPS = types.SimpleNamespace(FPS_30="30 fps")

    class Config:
        def __init__(self, **kwargs):
            self.kwargs = kwargs

    class Capture:
        depth = depth_mm
        depth_point_cloud = xyz_mm

    class PyK4A:
        def __init__(self, config=None, device_id=0):
            self.config, self.device_id, self.is_running, self.timeouts = config, device_id, False, []
            mod.devices.append(self)

        def start(self):
            self.is_running = True

        def stop(self):
            self.is_running = False

        def get_capture(self, timeout=-1):
            assert self.is_running
            self.timeouts.append(timeout)
            return Capture()

    mod.Config, mod.PyK4A = Config, PyK4A
    return mod


def test_missing_pyk4a_says_how_to_install_it(hw_scenario, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyk4a", None)  # `import pyk4a` raises ImportError
    with pytest.raises(ImportError, match=r"pip install pyk4a.*Azure Kinect Sensor SDK"):
        azure_kinect.AzureKinectSource(X_WC)
    with pytest.raises(ImportError, match="pip install pyk4a"):
        make_hardware_station(_with_hardware(hw_scenario, camera_source="pyk4a"), DrakeLcm("memq://"))
    # The other sources do not need it.
    make_hardware_station(_with_hardware(hw_scenario, camera_source="depth_image"), DrakeLcm("memq://"))


def _depth_mm(seed=2):
    rng = np.random.default_rng(seed)
    depth = rng.integers(600, 2500, size=(H, W)).astype(np.uint16)
    depth[rng.random((H, W)) < 0.2] = 0  # no depth
    return depth


def test_azure_kinect_source_back_projects_captures_with_the_camera_model(monkeypatch):
    depth = _depth_mm()
    fake = _fake_pyk4a(depth)
    monkeypatch.setitem(sys.modules, "pyk4a", fake)
    source = azure_kinect.AzureKinectSource(X_WC, device_id=1, period=0.1, timeout_s=0.5)
    (device,) = fake.devices
    assert device.is_running and device.device_id == 1
    assert device.config.kwargs["depth_mode"] == "nfov unbinned"
    assert device.config.kwargs["color_resolution"] == "color off"
    simulator = Simulator(source)
    ctx = simulator.get_context()
    assert source.get_output_port().Eval(ctx).size() == 0  # before the first capture
    simulator.AdvanceTo(0.15)  # captures at t = 0 and 0.1
    assert device.timeouts == [500, 500]
    p_W = source.get_output_port().Eval(ctx).xyzs()
    p_model = X_WC.multiply(AZURE_KINECT_NFOV.depth_to_points_C(depth * 1e-3).T)
    assert p_W.shape == p_model.shape == (3, np.count_nonzero(depth))
    np.testing.assert_allclose(p_W, p_model, atol=1e-6)  # PointCloud stores float32
    source.close()
    assert not device.is_running


def test_azure_kinect_source_factory_intrinsics_and_wrong_mode(monkeypatch):
    depth = _depth_mm(3)
    xyz = np.random.default_rng(4).integers(-2000, 2000, size=(H, W, 3)).astype(np.int16)
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(depth, xyz))
    source = azure_kinect.AzureKinectSource(X_WC, intrinsics="factory")
    valid = depth.reshape(-1) > 0
    np.testing.assert_allclose(source.capture_points_W(), X_WC.multiply(xyz.reshape(-1, 3)[valid].T * 1e-3),
                               atol=1e-12)
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(np.zeros((288, 320), np.uint16)))
    with pytest.raises(ValueError, match="320 x 288 .* NFOV unbinned"):
        azure_kinect.AzureKinectSource(X_WC).capture_points_W()
    with pytest.raises(ValueError, match="intrinsics"):
        azure_kinect.AzureKinectSource(X_WC, intrinsics="mine")


def test_hardware_station_with_pyk4a_source_outputs_the_capture_cloud(hw_scenario, monkeypatch):
    depth = _depth_mm(5)
    monkeypatch.setitem(sys.modules, "pyk4a", _fake_pyk4a(depth))
    sc = _with_hardware(hw_scenario, camera_source="pyk4a")
    diagram = make_hardware_station(sc, DrakeLcm("memq://")).diagram
    ctx = diagram.CreateDefaultContext()
    source = diagram.GetSubsystemByName("camera0.azure_kinect")
    X = sc.hardware.X_WC.GetDeterministicValue()
    # One capture by hand into the state the port reads (a Simulator would do it every pyk4a_period).
    source_ctx = source.GetMyMutableContextFromRoot(ctx)
    source_ctx.get_mutable_abstract_state(0).set_value(
        azure_kinect.points_cloud(source.capture_points_W()))
    p_W = diagram.GetOutputPort("camera0.point_cloud").Eval(ctx).xyzs()
    np.testing.assert_allclose(p_W, X.multiply(AZURE_KINECT_NFOV.depth_to_points_C(depth * 1e-3).T), atol=1e-6)

"""The camera over LCM: decoding its messages (the formats are in station/hardware_station.py's docstring)
and the hardware station's guarded receivers.

A receiver keeps the last *accepted* cloud. Every ``period`` it looks at its subscriber's message; a new
one (by utime and size) is decoded, and a message that cannot be decoded is rejected, counted and its
reason kept, never raised into the trial: one corrupt message must not stop the robot. The ``report``
output (``CameraReport``) says how many were accepted and rejected, why the last was rejected, and when
the last was accepted; the watchdog passes it on in ``hardware.status`` and the trial supervisor names
a camera that never delivered ("controller error: camera: ...").
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from drake import lcmt_image, lcmt_image_array, lcmt_point_cloud, lcmt_point_cloud_field
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel

WORLD_FRAME_NAME = "world"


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


def points_cloud(p_WP: np.ndarray) -> PointCloud:
    """A Drake PointCloud (xyz) of p_WP (3, N)."""
    cloud = PointCloud(p_WP.shape[1], Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = p_WP
    return cloud


def back_project_depth(depth_m: np.ndarray, X_WC: RigidTransform, model: CameraModel = AZURE_KINECT_NFOV) -> np.ndarray:
    """Depth image (H, W) in metres -> p_WP (3, N) of its valid pixels (finite and > 0), row by row.

    The pinhole of ``model`` (pixel centres at integer (u, v), as ``CameraModel.depth_to_points_C`` and
    Drake's DepthImageToPointCloud with ``model.drake_camera_info()``), then p_WP = X_WC p_CP. Unlike
    ``depth_to_points_C`` it does not clip to the model's nominal range: a driver's own "no depth" is
    0 (16U) or non-finite (32F), and those are what it drops.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.shape != (model.height, model.width):
        raise ValueError(f"depth image is {depth.shape[1]} x {depth.shape[0]} (W x H) but the camera model is "
                         f"{model.width} x {model.height}: run the camera in NFOV unbinned mode")
    with np.errstate(invalid="ignore"):
        v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[v, u]
    p_CP = np.stack([(u - model.cx) * z / model.fx, (v - model.cy) * z / model.fy, z])
    return X_WC.multiply(p_CP) if p_CP.shape[1] else np.zeros((3, 0))


_DEPTH_CHANNEL_TYPES = {lcmt_image.CHANNEL_TYPE_UINT16: ("u2", 1e-3, "16U millimetres"),
                        lcmt_image.CHANNEL_TYPE_FLOAT32: ("f4", 1.0, "32F metres")}


def _constant_names(prefix: str) -> dict:
    return {getattr(lcmt_image, n): n[len(prefix):] for n in dir(lcmt_image) if n.startswith(prefix)}


def decode_depth_image(msg, model: CameraModel = AZURE_KINECT_NFOV) -> np.ndarray | None:
    """The depth image (H, W) float64 in metres of an lcmt_image_array (see the module docstring).

    None for an empty array (what a subscriber holds before its first message); a ValueError naming
    the problem for an array without a depth image or with one this cannot read.
    """
    if msg.num_images == 0:
        return None
    formats, channels, methods = (_constant_names(p) for p in ("PIXEL_FORMAT_", "CHANNEL_TYPE_",
                                                                "COMPRESSION_METHOD_"))
    depth = [im for im in msg.images[:msg.num_images] if im.pixel_format == lcmt_image.PIXEL_FORMAT_DEPTH]
    if not depth:
        raise ValueError(f"lcmt_image_array has no depth image (PIXEL_FORMAT_DEPTH); its pixel formats are "
                         f"{[formats.get(im.pixel_format, im.pixel_format) for im in msg.images[:msg.num_images]]}")
    im = depth[0]
    what = f"lcmt_image depth image '{im.header.frame_name}'"
    if im.channel_type not in _DEPTH_CHANNEL_TYPES:
        raise ValueError(f"{what} has channel type {channels.get(im.channel_type, im.channel_type)}; a depth image "
                         "must be UINT16 (millimetres) or FLOAT32 (metres)")
    code, scale, kind = _DEPTH_CHANNEL_TYPES[im.channel_type]
    if (im.width, im.height) != (model.width, model.height):
        raise ValueError(f"{what} is {im.width} x {im.height} (W x H) but the camera model (Azure Kinect NFOV "
                         f"unbinned) is {model.width} x {model.height}: set the camera driver to NFOV unbinned")
    dtype = np.dtype(code).newbyteorder(">" if im.bigendian else "<")
    data = bytes(im.data[:im.size])
    method = im.compression_method
    if method == lcmt_image.COMPRESSION_METHOD_ZLIB:
        import zlib

        try:
            data = zlib.decompress(data)
        except zlib.error as e:
            raise ValueError(f"{what}: zlib decompression failed ({e})") from e
    elif method == lcmt_image.COMPRESSION_METHOD_PNG:
        return _decode_png_depth(data, im, what, scale)
    elif method != lcmt_image.COMPRESSION_METHOD_NOT_COMPRESSED:
        raise ValueError(f"{what} has compression method {methods.get(method, method)}; supported are "
                         "NOT_COMPRESSED, ZLIB and PNG (JPEG is lossy: no good for depth)")
    row_bytes = im.width * dtype.itemsize
    stride = im.row_stride if im.row_stride > 0 else row_bytes
    if stride < row_bytes:
        raise ValueError(f"{what} has row_stride {im.row_stride} < {row_bytes} bytes per row of {im.width} {kind}")
    needed = stride * (im.height - 1) + row_bytes
    if len(data) < needed:
        raise ValueError(f"{what} has {len(data)} bytes of pixel data (after decompression) but {im.width} x "
                         f"{im.height} {kind} with row_stride {stride} needs {needed}")
    rows = np.frombuffer(data[:needed] + bytes(stride - row_bytes), np.uint8).reshape(im.height, stride)
    return rows[:, :row_bytes].copy().view(dtype).astype(np.float64) * scale


def _decode_png_depth(data: bytes, im, what: str, scale: float) -> np.ndarray:
    if im.channel_type != lcmt_image.CHANNEL_TYPE_UINT16:
        raise ValueError(f"{what}: PNG depth must be UINT16 (millimetres), not FLOAT32")
    try:
        import io

        from PIL import Image
    except ImportError as e:
        raise ImportError(f"{what} is PNG-compressed; decoding it needs Pillow (pip install pillow)") from e
    try:
        png = np.asarray(Image.open(io.BytesIO(data)))
    except Exception as e:  # Pillow raises several kinds for a corrupt stream
        raise ValueError(f"{what}: PNG decoding failed ({e})") from e
    if png.shape != (im.height, im.width):
        raise ValueError(f"{what}: the PNG is {png.shape} (rows, cols[, channels]); the header says "
                         f"{im.height} x {im.width} single-channel")
    return png.astype(np.float64) * scale


@dc.dataclass(frozen=True)
class CameraReport:
    """What a camera receiver has seen (its ``report`` output; also in ``hardware.status``)."""

    accepted: int = 0
    rejected: int = 0
    last_reason: str = ""  # why the last rejected message was rejected
    last_accepted_s: float | None = None  # this diagram's time of the last accepted message


@dc.dataclass(frozen=True)
class _ReceiverState:
    p_WP: np.ndarray = dc.field(default_factory=lambda: np.zeros((3, 0)))
    signature: tuple = ()
    report: CameraReport = CameraReport()


class _GuardedCloudReceiver(ReleasableLeafSystem):
    """Input ``lcm_type`` message -> outputs ``point_cloud`` (Drake PointCloud in W, the last accepted one;
    empty before the first) and ``report`` (CameraReport). See the module docstring."""

    def __init__(self, port_name: str, lcm_type, period: float):
        super().__init__()
        self._in = self.DeclareAbstractInputPort(port_name, AbstractValue.Make(lcm_type()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_ReceiverState()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        state_only = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc_cloud,
                                       prerequisites_of_calc=state_only)
        self.DeclareAbstractOutputPort("report", lambda: AbstractValue.Make(CameraReport()), self._calc_report,
                                       prerequisites_of_calc=state_only)

    def _signature(self, msg) -> tuple:
        raise NotImplementedError

    def _decode(self, msg) -> np.ndarray | None:
        raise NotImplementedError

    def _update(self, context, state):
        s: _ReceiverState = context.get_abstract_state(self._state).get_value()
        msg = self._in.Eval(context)
        sig = self._signature(msg)
        if not sig or sig == s.signature:
            return  # nothing yet, or already looked at
        r = s.report
        try:
            p = self._decode(msg)
        except ValueError as e:
            s = dc.replace(s, signature=sig, report=dc.replace(r, rejected=r.rejected + 1, last_reason=str(e)))
        else:
            s = _ReceiverState(np.zeros((3, 0)) if p is None else p, sig,
                               dc.replace(r, accepted=r.accepted + 1, last_accepted_s=context.get_time()))
        state.get_mutable_abstract_state(self._state).set_value(s)

    def _calc_cloud(self, context, output):
        output.set_value(points_cloud(context.get_abstract_state(self._state).get_value().p_WP))

    def _calc_report(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value().report)


class PointCloudReceiver(_GuardedCloudReceiver):
    """Input ``lcmt_point_cloud`` (Python lcmtype); see ``decode_point_cloud`` and _GuardedCloudReceiver."""

    def __init__(self, X_WC: RigidTransform, period: float = 0.005):
        super().__init__("lcmt_point_cloud", lcmt_point_cloud, period)
        self._X_WC = X_WC

    def _signature(self, msg) -> tuple:
        return (msg.utime, msg.width, msg.height, msg.data_size) if msg.width * msg.height else ()

    def _decode(self, msg):
        p = decode_point_cloud(msg, self._X_WC)
        if p.shape[1] == 0:
            raise ValueError(f"lcmt_point_cloud has {msg.width * msg.height} points and none is finite")
        return p


class DepthImageReceiver(_GuardedCloudReceiver):
    """Input ``lcmt_image_array`` (Python lcmtype); see ``decode_depth_image``, ``back_project_depth`` and
    _GuardedCloudReceiver."""

    def __init__(self, X_WC: RigidTransform, model: CameraModel = AZURE_KINECT_NFOV, period: float = 0.005):
        super().__init__("lcmt_image_array", lcmt_image_array, period)
        self._X_WC, self._model = X_WC, model

    def _signature(self, msg) -> tuple:
        if not msg.num_images:
            return ()
        return (msg.header.utime, msg.num_images, tuple((im.header.utime, im.size) for im in msg.images))

    def _decode(self, msg):
        depth = decode_depth_image(msg, self._model)
        return None if depth is None else back_project_depth(depth, self._X_WC, self._model)

"""An Azure Kinect read directly in this process (``hardware.camera_source: "pyk4a"``), as a Drake system.

``AzureKinectSource(X_WC)`` opens the device with ``pyk4a`` (depth only: NFOV unbinned, 640 x 576,
30 fps, colour off), reads a capture every ``period`` seconds of the diagram's clock and outputs
``point_cloud``: a Drake PointCloud in W (xyz), empty until the first capture. The depth image
(uint16 millimetres, 0 = no depth) is back-projected either with our camera model
(``intrinsics="camera_model"``, perception.camera.AZURE_KINECT_NFOV, exactly as the LCM depth-image
path of station/hardware_station.py does) or with the device's factory calibration including lens
distortion (``intrinsics="factory"``: pyk4a's ``capture.depth_point_cloud``); then p_WP = X_WC p_CP.
X_WC is the depth camera's pose from the extrinsic calibration (``hardware.X_WC``).

``pyk4a`` is optional and not a dependency of this package: it is imported when a source is made, and
its absence raises an ImportError that says how to install it (it needs Microsoft's Azure Kinect
Sensor SDK, libk4a, on the machine). A capture reads the device, so it blocks for up to one frame
(33 ms) and at most ``timeout_s``; call ``close()`` (or let the process end) to release the device.
"""

from __future__ import annotations

import importlib

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import EventStatus

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel
from dexgrasp_system.station.camera_lcm import back_project_depth, points_cloud

INTRINSICS = ("camera_model", "factory")
PYK4A_MISSING = ("camera_source 'pyk4a' needs the pyk4a package: pip install pyk4a (it also needs the Azure "
                 "Kinect Sensor SDK, libk4a, installed on this machine: see "
                 "https://github.com/microsoft/Azure-Kinect-Sensor-SDK); or use camera_source 'point_cloud' "
                 "or 'depth_image' with a camera driver on LCM")


def import_pyk4a():
    """The ``pyk4a`` module, or an ImportError that says ``pip install pyk4a`` and that the SDK is needed."""
    try:
        return importlib.import_module("pyk4a")
    except (ImportError, OSError) as e:  # no pyk4a, or pyk4a without its native libk4a
        raise ImportError(f"{PYK4A_MISSING} ({e})") from e


def depth_capture_to_points_W(capture, X_WC: RigidTransform, intrinsics: str = "camera_model",
                              model: CameraModel = AZURE_KINECT_NFOV) -> np.ndarray:
    """p_WP (3, N) of one pyk4a capture's valid depth pixels (depth > 0), row by row."""
    depth_mm = capture.depth
    if depth_mm is None:
        raise RuntimeError("the Azure Kinect capture has no depth image (is the depth camera on?)")
    depth_mm = np.asarray(depth_mm)
    if depth_mm.shape != (model.height, model.width):
        raise ValueError(f"the Azure Kinect depth image is {depth_mm.shape[1]} x {depth_mm.shape[0]} (W x H), not "
                         f"{model.width} x {model.height}: the device must run in NFOV unbinned depth mode")
    if intrinsics == "camera_model":
        return back_project_depth(depth_mm.astype(np.float64) * 1e-3, X_WC, model)
    if intrinsics != "factory":
        raise ValueError(f"intrinsics={intrinsics!r} must be one of {INTRINSICS}")
    xyz_mm = np.asarray(capture.depth_point_cloud)  # (H, W, 3) int16 mm in the depth camera frame
    valid = depth_mm.reshape(-1) > 0
    p_CP = xyz_mm.reshape(-1, 3)[valid].T.astype(np.float64) * 1e-3
    return X_WC.multiply(p_CP) if p_CP.shape[1] else np.zeros((3, 0))


class AzureKinectSource(ReleasableLeafSystem):
    """Output ``point_cloud``: the Azure Kinect's latest depth capture as a Drake PointCloud in W.

    The device is opened and started here (so a missing pyk4a, SDK or camera fails when the diagram is
    built); a periodic event every ``period`` s reads one capture into the system's state, from the
    first one at t = 0. See the module docstring.
    """

    def __init__(self, X_WC: RigidTransform, device_id: int = 0, period: float = 0.1, timeout_s: float = 1.0,
                 intrinsics: str = "camera_model", model: CameraModel = AZURE_KINECT_NFOV):
        super().__init__()
        if intrinsics not in INTRINSICS:
            raise ValueError(f"intrinsics={intrinsics!r} must be one of {INTRINSICS}")
        if not (period > 0 and timeout_s > 0):
            raise ValueError(f"need period > 0 and timeout_s > 0, got {period=}, {timeout_s=}")
        pyk4a = import_pyk4a()
        self._X_WC, self._intrinsics, self._model = X_WC, intrinsics, model
        self._timeout_ms = int(round(timeout_s * 1000))
        self._device = pyk4a.PyK4A(pyk4a.Config(
            color_resolution=pyk4a.ColorResolution.OFF, depth_mode=pyk4a.DepthMode.NFOV_UNBINNED,
            camera_fps=pyk4a.FPS.FPS_30, synchronized_images_only=False), device_id=device_id)
        try:
            self._device.start()
        except Exception as e:  # pyk4a.K4AException and friends
            raise RuntimeError(f"could not start Azure Kinect device {device_id} ({e!r}): is it plugged in (USB 3), "
                               "powered, and not open in another process (e.g. k4aviewer)?") from e
        self._cloud = self.DeclareAbstractState(AbstractValue.Make(PointCloud()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._capture)
        self.DeclareStateOutputPort("point_cloud", self._cloud)

    @property
    def device(self):
        """The pyk4a.PyK4A device (started)."""
        return self._device

    def capture_points_W(self) -> np.ndarray:
        """Reads one capture now: p_WP (3, N)."""
        capture = self._device.get_capture(timeout=self._timeout_ms)
        return depth_capture_to_points_W(capture, self._X_WC, self._intrinsics, self._model)

    def _capture(self, context, state):
        state.get_mutable_abstract_state(int(self._cloud)).set_value(points_cloud(self.capture_points_W()))
        return EventStatus.Succeeded()

    def close(self) -> None:
        """Stops the device (idempotent)."""
        if self._device is not None and getattr(self._device, "is_running", True):
            self._device.stop()

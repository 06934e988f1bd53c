"""CloudSource: the trial's perception, a Drake LeafSystem around `segment_object`.

Ports:
  input   point_cloud   (abstract pydrake.perception.PointCloud, in W; NaN for invalid pixels), e.g. the
                        station's ``camera0.point_cloud``
  input   camera_pose   (abstract RigidTransform X_WC), only when no fixed X_WC is given, e.g. from
                        the RgbdSensor's ``body_pose_in_world`` or a hardware calibration source
  input   trigger       (1,) a request counter (the trial supervisor's ``observe_trigger``): each new
                        value > 0 takes one observation of the cloud of that moment
  output  observed      (abstract ObservedCloud) the last observation: the segmented object in O, X_WO and
                        the table plane, numbered by the request it answers (0: none yet). It is state,
                        so the planner and the grasp selector read the same snapshot however the camera
                        moves on. A failure is an answer too: ``error`` says why (no finite camera point,
                        or the SegmentationError's message), and the supervisor decides what it means.
  output  object_cloud  (abstract CloudResult), the live cloud's segmentation, computed on demand and
                        cached until an input changes (for viewers and tests; the trial uses ``observed``)

Failure reporting: neither output throws for a segmentation failure. ``object_cloud`` holds a
`CloudResult` whose ``cloud`` is None and whose ``failure_reason`` carries the error's message (no points
in the workspace, no table, object not visible, ambiguous clusters). Any other exception (a bug, a
malformed input) propagates as usual from ``object_cloud``, and is reported in ``observed.error``.
Observations run inline in simulation and on a worker thread on the hardware (``background``,
station/background.py), so the command stream never waits for them.
"""

from __future__ import annotations

import dataclasses as dc
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.perception.segmentation import ObjectCloud, SegmentationConfig, SegmentationError, segment_object
from dexgrasp_system.station.background import RequestSystem


def _finite_points(cloud: PointCloud) -> np.ndarray:
    """The cloud's finite points (N, 3), a new array (NaN marks the camera's invalid pixels)."""
    p = cloud.xyzs().T
    return p[np.isfinite(p).all(axis=1)]


@dc.dataclass(frozen=True)
class ObservedCloud:
    """The segmented object: p_OP (N, 3) in O, and X_WO (4, 4). ``num_points`` before resampling; ``plane_W``
    the support (table) plane perception found, [a, b, c, d] with a x + b y + c z + d = 0 in W, c > 0.
    ``request``: the observation request it answers (0: none); ``error``: why there is no object ("" when
    there is one); ``camera_points``: finite points the camera gave (0: nothing seen yet)."""

    p_OP: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 3)))
    X_WO: np.ndarray = dc.field(default_factory=lambda: np.eye(4))
    num_points: int = 0
    plane_W: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)
    request: int = 0
    error: str = ""
    camera_points: int = 0

    @property
    def ok(self) -> bool:
        return self.request > 0 and not self.error

    @property
    def plane_O(self) -> tuple[float, float, float, float]:
        """The support plane in O: n_O = R_OW n_W, d_O = n_W . p_WO + d_W."""
        n_W, d_W = np.asarray(self.plane_W[:3], float), float(self.plane_W[3])
        n_O = self.X_WO[:3, :3].T @ n_W
        return (*(float(v) for v in n_O), float(n_W @ self.X_WO[:3, 3] + d_W))

    @property
    def p_WP(self) -> np.ndarray:
        """The cloud in W (N, 3): p_WP = X_WO p_OP."""
        return self.p_OP @ self.X_WO[:3, :3].T + self.X_WO[:3, 3]


@dataclass(frozen=True)
class CloudResult:
    """The value of ``object_cloud``: either a cloud or the reason there is none."""

    cloud: ObjectCloud | None  # the segmented object in O, None on failure
    failure_reason: str | None = None  # SegmentationError message, None on success

    @property
    def ok(self) -> bool:
        return self.cloud is not None

    def require(self) -> ObjectCloud:
        """The cloud, or a SegmentationError with the failure reason."""
        if self.cloud is None:
            raise SegmentationError(self.failure_reason)
        return self.cloud


class CloudSource(RequestSystem, ReleasableLeafSystem):
    """Segments the object from a point cloud in W; see the module docstring for ports and failures.

    config: the segmentation numbers (stations/perception.yaml). X_WC: the camera pose, fixed; when
    None, a ``camera_pose`` input port is declared instead. seed: each evaluation uses a fresh
    np.random.default_rng(seed), so the same input cloud always gives the same object cloud.
    hint_p_W (3,), optional: the cluster nearest to this point in W is the object. period: how often
    ``trigger`` is looked at (s); background: observe on a worker thread (the hardware station).
    """

    def __init__(self, config: SegmentationConfig, X_WC: RigidTransform | None = None, seed: int | None = None,
                 hint_p_W=None, period: float = 0.01, background: bool = False):
        ReleasableLeafSystem.__init__(self)
        self._config = config
        self._seed = config.random_seed if seed is None else int(seed)
        self._hint_p_W = None if hint_p_W is None else np.asarray(hint_p_W, dtype=np.float64).reshape(3).copy()
        self._X_WC = None if X_WC is None else RigidTransform(X_WC)
        self._cloud_port = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        tickets = {self._cloud_port.ticket()}
        self._pose_port = None
        if self._X_WC is None:
            self._pose_port = self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
            tickets.add(self._pose_port.ticket())
        self.DeclareAbstractOutputPort("object_cloud", lambda: AbstractValue.Make(CloudResult(None, "not computed")),
                                       self._calc_object_cloud, prerequisites_of_calc=tickets)
        self._trigger = self.DeclareVectorInputPort("trigger", 1)
        self._declare_requests("observed", ObservedCloud(), period, background)

    def _segment(self, p_WP, X_WC) -> CloudResult:
        """Segmentation of the finite points p_WP (N, 3) in W."""
        try:
            return CloudResult(segment_object(p_WP, X_WC, self._config, np.random.default_rng(self._seed),
                                              hint_p_W=self._hint_p_W))
        except SegmentationError as e:
            return CloudResult(None, str(e))

    def _X_WC_now(self, context):
        return self._X_WC if self._pose_port is None else self._pose_port.Eval(context)

    def _calc_object_cloud(self, context, output):
        output.set_value(self._segment(_finite_points(self._cloud_port.Eval(context)), self._X_WC_now(context)))

    # ---- the triggered observation (RequestSystem) ------------------------------------------------

    def _request(self, context) -> int:
        return int(round(self._trigger.Eval(context)[0])) if self._trigger.HasValue(context) else 0

    def _work(self, context, request):
        p_WP = _finite_points(self._cloud_port.Eval(context))  # a copy: the worker owns it
        X_WC = RigidTransform(self._X_WC_now(context))
        return lambda: (len(p_WP), self._segment(p_WP, X_WC) if len(p_WP) else None)

    def _answer(self, request, payload, error):
        if error:
            return ObservedCloud(request=request, error=f"perception: {error}")
        seen, result = payload
        if result is None:
            return ObservedCloud(request=request, error="perception: no finite camera point", camera_points=0)
        if not result.ok:
            return ObservedCloud(request=request, error=f"perception: {result.failure_reason}", camera_points=seen)
        obs = result.cloud
        return ObservedCloud(obs.p_OP, obs.X_WO, obs.num_points, tuple(float(v) for v in obs.plane_W), request,
                             "", seen)

"""CloudSource: the station's object-cloud source, a Drake LeafSystem around `segment_object`.

Ports:
  input   point_cloud   (abstract pydrake.perception.PointCloud, in W; NaN for invalid pixels), e.g. the
                        station's ``camera0.point_cloud``
  input   camera_pose   (abstract RigidTransform X_WC), only when no fixed X_WC is given, e.g. from
                        the RgbdSensor's ``body_pose_in_world`` or a hardware calibration source
  output  object_cloud  (abstract CloudResult), computed on demand and cached until an input changes

Failure reporting: the output never throws for a segmentation failure. It always holds a
`CloudResult`; when segmentation fails (SegmentationError: no points in the workspace, no table,
object not visible, ambiguous clusters) ``cloud`` is None and ``failure_reason`` carries the error's
message, so a trial supervisor can report ``failure_reason`` without the diagram crashing. Any other
exception (a bug, a malformed input) propagates as usual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from dexgrasp_system.perception.segmentation import ObjectCloud, SegmentationConfig, SegmentationError, segment_object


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


class CloudSource(LeafSystem):
    """Segments the object from a point cloud in W; see the module docstring for ports and failures.

    config: the segmentation numbers (stations/perception.yaml). X_WC: the camera pose, fixed; when
    None, a ``camera_pose`` input port is declared instead. seed: each evaluation uses a fresh
    np.random.default_rng(seed), so the same input cloud always gives the same object cloud.
    hint_p_W (3,), optional: the cluster nearest to this point in W is the object.
    """

    def __init__(self, config: SegmentationConfig, X_WC: RigidTransform | None = None, seed: int | None = None,
                 hint_p_W=None):
        super().__init__()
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

    def _calc_object_cloud(self, context, output):
        cloud = self._cloud_port.Eval(context)
        X_WC = self._X_WC if self._pose_port is None else self._pose_port.Eval(context)
        p_WP = cloud.xyzs().T  # (N, 3), in W
        try:
            result = CloudResult(segment_object(p_WP, X_WC, self._config, np.random.default_rng(self._seed),
                                                hint_p_W=self._hint_p_W))
        except SegmentationError as e:
            result = CloudResult(None, str(e))
        output.set_value(result)

"""Judges of a pick-and-rotate trial: is the object still in the hand?

A judge is a collaborator of the trial supervisor (station/supervisor.py) with
  ``input_port``   the name of a station output the supervisor connects to its ``judge`` input
                   (None: the judge reads nothing from the trial diagram)
  ``start(value, q_arm) -> memo``  called once, at the observation, before anything moves; returns what
                                   the judge must remember (the supervisor keeps it in its Context)
  ``grasped(memo, p_WO, q_arm) -> memo``  (optional) called once the hand has closed
  ``check(phase, value, q_arm, memo)``  called after the lift (phase "lift"), at the carry pose ("carry")
                                   and after the rotation ("rotation", the verdict); returns "" while the
                                   object is held, else why not (the supervisor prefixes the outcome)
``value`` is the judge input's value at that moment (None without an input); ``q_arm`` the measured
Panda position (7,). A judge keeps no trial state of its own: one judge may serve many trials.

* ``GroundTruthJudge`` (simulation): the object body's pose from ``sim_only.body_poses``, or from any
  ``read_poses()`` callable (the in-process emulator's diagram). Held: the object's centre rose at least
  ``success_min_lift_m`` and the object stays within ``success_max_hand_distance_m`` of hand_root,
  measured to the object's nearest surface point (not its centre: a tall object held at one end has
  its centre farther than that from a hand that holds it firmly; the pringles can held at its top,
  lifted 18.6 cm, had its centre 21.1 cm from hand_root).
* ``VisionJudge`` (hardware): decides from ``camera0.point_cloud`` after the rotation; see its docstring.
* ``OperatorJudge`` (hardware): asks y/n on stdin after the rotation (never in tests).
"""

from __future__ import annotations

import dataclasses as dc
import sys
from collections.abc import Callable

import numpy as np


class GroundTruthJudge:
    """Reads the simulation's true object pose. ``plant``: the simulated plant the poses index."""

    FELL_M = 0.005  # a centre this far below its start height is reported as a fall, not as a negative rise

    def __init__(self, plant, object_body, min_lift_m: float, max_hand_distance_m: float,
                 read_poses: Callable | None = None, input_port: str | None = "sim_only.body_poses",
                 p_MV: np.ndarray | None = None):
        """``p_MV`` (N, 3): points of the object's surface in its frame M (default: its origin only)."""
        self._plant, self._body = plant, object_body
        self._p_MV = np.zeros((1, 3)) if p_MV is None else np.asarray(p_MV, float).reshape(-1, 3)
        self._hand = plant.GetFrameByName("hand_root")
        self._min_lift, self._max_dist = float(min_lift_m), float(max_hand_distance_m)
        self._read = read_poses
        self.input_port = None if read_poses is not None else input_port

    @classmethod
    def for_station(cls, sim_station, object_name: str, cfg, read_poses: Callable | None = None):
        body = sim_station.plant.GetBodyByName(object_name, sim_station.object_instance)
        return cls(sim_station.plant, body, cfg.success_min_lift_m, cfg.success_max_hand_distance_m, read_poses,
                   p_MV=sim_station.object_points_M)

    def _poses(self, value):
        poses = self._read() if self._read is not None else value
        X_WM = poses[int(self._body.index())]
        X_WB = poses[int(self._hand.body().index())]
        p_WH = X_WB.multiply(self._hand.GetFixedPoseInBodyFrame()).translation()
        return X_WM, p_WH

    def start(self, value, q_arm) -> float:
        """The memo: the object's starting height z0 (m, in W)."""
        return float(self._poses(value)[0].translation()[2])

    def check(self, phase: str, value, q_arm, memo: float) -> str:
        X_WM, p_WH = self._poses(value)
        p_WV = X_WM.multiply(self._p_MV.T).T
        rise, dist = X_WM.translation()[2] - memo, float(np.linalg.norm(p_WV - p_WH, axis=1).min())
        if rise < -self.FELL_M:  # tipped over, or off the table: say so, not "rose -921.4 cm"
            return (f"the object fell {-100 * rise:.1f} cm below its start height "
                    f"(a lift needs {100 * self._min_lift:.1f} cm)")
        if rise < self._min_lift:
            return f"the object rose {100 * rise:.1f} cm < {100 * self._min_lift:.1f} cm"
        if dist > self._max_dist:
            return f"the object is {100 * dist:.1f} cm from the hand > {100 * self._max_dist:.1f} cm"
        return ""


class VisionJudge:
    """Decides from the camera cloud (in W) after the rotation; the lift and carry checks pass.

    Fails when segmentation still finds an object on the table (it fell), or when fewer than
    ``min_points`` cloud points lie within ``radius_m`` of where the held object should be: its
    observed centre carried along with the hand, by forward kinematics of the measured arm pose.
    Weaker than ground truth: the hand's own points near the object count too. It looks for a fallen
    object below ``table_region_top_m`` in W only (the perception crop reaches higher, for tall objects,
    and the hand at the carry pose is in it; station/self_filter.py removes it there, the judge has no
    hand state).
    """

    input_port = "camera0.point_cloud"

    def __init__(self, X_WC, min_points: int = 200, radius_m: float = 0.08, seed: int = 0,
                 table_region_top_m: float = 0.23):
        from pydrake.multibody.plant import MultibodyPlant

        from dexgrasp_system import robot_models

        self._X_WC, self._min_points, self._radius, self._seed = X_WC, int(min_points), float(radius_m), seed
        self._table_top = float(table_region_top_m)
        self._plant = MultibodyPlant(0.0)
        robot_models.add_robot(self._plant)
        self._plant.Finalize()
        self._ctx = self._plant.CreateDefaultContext()
        self._arm = robot_models.position_indices(self._plant, robot_models.PANDA_JOINT_NAMES)
        self._H = self._plant.GetFrameByName("hand_root")

    def _X_WH(self, q_arm):  # (self._ctx is scratch space for this FK, not trial state)
        q = self._plant.GetPositions(self._ctx)
        q[self._arm] = q_arm
        self._plant.SetPositions(self._ctx, q)
        return self._plant.CalcRelativeTransform(self._ctx, self._plant.world_frame(), self._H)

    def start(self, value, q_arm) -> None:
        """The memo: None until ``grasped`` records where the object sits in H."""
        return None

    def grasped(self, memo, p_WO, q_arm) -> np.ndarray:
        """Called by the supervisor once the hand has closed: the memo becomes p_HO, the object in H."""
        return self._X_WH(q_arm).inverse().multiply(np.asarray(p_WO, float))

    def check(self, phase: str, value, q_arm, memo) -> str:
        if phase != "rotation":
            return ""
        from dexgrasp_system.perception.segmentation import (
            SegmentationError,
            load_segmentation_config,
            segment_object,
        )

        p_WP = value.xyzs().T
        p_WP = p_WP[np.isfinite(p_WP).all(axis=1)]
        cfg = load_segmentation_config()
        cfg = dc.replace(cfg, crop_max_W=(*cfg.crop_max_W[:2], min(cfg.crop_max_W[2], self._table_top)))
        try:
            segment_object(p_WP, self._X_WC, cfg, np.random.default_rng(self._seed))
            return "the camera sees an object on the table"
        except SegmentationError:
            pass
        if memo is None:
            return "no grasp was recorded"
        p_W = self._X_WH(q_arm).multiply(memo)
        near = int((np.linalg.norm(p_WP - p_W, axis=1) < self._radius).sum())
        if near < self._min_points:
            return f"the camera sees {near} points near the hand < {self._min_points}"
        return ""


class OperatorJudge:
    """Asks the operator after the rotation (y/n on stdin). Not for tests."""

    input_port = None

    def __init__(self, stream_in=None, stream_out=None):
        self._in, self._out = stream_in or sys.stdin, stream_out or sys.stderr

    def start(self, value, q_arm) -> None:
        return None

    def check(self, phase: str, value, q_arm, memo=None) -> str:
        if phase != "rotation":
            return ""
        while True:
            print("Is the object still in the hand? [y/n] ", end="", file=self._out, flush=True)
            answer = self._in.readline().strip().lower()
            if answer in ("y", "yes"):
                return ""
            if answer in ("n", "no", ""):
                return "the operator says the object is not in the hand"

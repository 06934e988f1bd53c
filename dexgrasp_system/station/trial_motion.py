"""The pick-and-rotate trial's timing and judging config (``controllers/trial.yaml``, one typed
dataclass). The motion's phases and what moves in each are planned and documented in
planning/motion.py; the supervisor (station/supervisor.py) reports those phase names.
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import yaml

from dexgrasp_system import paths

TRIAL_CONFIG = paths.CONTROLLERS_DIR / "trial.yaml"
PANDA_JOINT7_LIMIT = 2.8973  # rad, |panda_joint7| (URDF); checked against the URDF by tests/test_pick_and_rotate.py
_INTS = ("approach_waypoints", "lift_waypoints")
_TUPLES = ("carry_q_panda",)
_STRINGS = ("closing_protocol",)


@dc.dataclass(frozen=True)
class TrialConfig:
    """controllers/trial.yaml; every field is documented there."""

    to_above_s: float
    approach_s: float
    grasp_s: float
    preclose_s: float
    close_s: float
    close_ramp_s: float
    closing_protocol: str
    settle_s: float
    lift_s: float
    lift_height_m: float
    carry_s: float
    carry_q_panda: tuple[float, ...]
    rotate_s: float
    rotate_rad: float
    hold_s: float
    above_clearance_m: float
    approach_waypoints: int
    lift_waypoints: int
    max_waypoint_step_rad: float
    observe_timeout_s: float
    tick_s: float
    max_tracking_error_rad: float
    table_clearance_m: float
    success_min_lift_m: float
    success_max_hand_distance_m: float

    def __post_init__(self):
        for f in dc.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float | int) and not v > 0:
                raise ValueError(f"trial config: {f.name}={v} must be > 0")
        if len(self.carry_q_panda) != 7:
            raise ValueError(f"trial config: carry_q_panda needs 7 angles, got {len(self.carry_q_panda)}")
        if not self.rotate_rad < PANDA_JOINT7_LIMIT:
            raise ValueError(f"trial config: rotate_rad={self.rotate_rad} must be < {PANDA_JOINT7_LIMIT}")
        if not self.close_ramp_s < self.close_s:
            raise ValueError(f"trial config: close_ramp_s={self.close_ramp_s} must be < close_s={self.close_s}")
        from dexgrasp_system.sim.protocol import load_protocol

        load_protocol(self.closing_protocol)  # ValueError naming an unknown protocol


def load_trial_config(path: str | Path = TRIAL_CONFIG) -> TrialConfig:
    raw = yaml.safe_load(paths.require_file(path, "trial config").read_text())
    for k in _TUPLES:
        if k in raw:
            raw[k] = tuple(raw[k])
    for k, v in raw.items():
        if k in _INTS:
            raw[k] = int(v)
        elif isinstance(v, int | float) and k not in _TUPLES + _STRINGS:
            raw[k] = float(v)
    return TrialConfig(**raw)



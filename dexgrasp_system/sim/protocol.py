"""Grasp-trial protocols: versioned YAML files that hold every parameter of a trial."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import yaml

from dexgrasp_system import paths

PROTOCOL_DIR = paths.PROTOCOLS_DIR
PROTOCOL_NAMES = paths.PROTOCOL_NAMES
_AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


@dc.dataclass(frozen=True)
class Protocol:
    name: str
    version: int
    time_step: float  # s
    contact_model: str
    discrete_contact_approximation: str
    friction: float
    point_contact_stiffness: float  # N/m
    hunt_crossley_dissipation: float  # s/m
    object_mass: Literal["real", "density"]
    object_density_kg_m3: float
    hand_kp: tuple[float, ...]  # N m / rad, joint_0..joint_15
    hand_kd: tuple[float, ...]  # N m s / rad
    squeeze_rad: float
    squeeze_joints: tuple[int, ...]
    preshape_open_rad: float
    close_duration_s: float
    lost_during_closing_m: float
    disturbance: Literal["acceleration", "force_per_volume"]
    disturbance_magnitude: float  # m/s^2 or N/m^3
    directions: tuple[str, ...]
    direction_duration_s: float
    linear_damping_per_s: float
    angular_damping_per_s: float
    max_displacement_m: float
    max_rotation_rad: float | None
    max_initial_penetration_m: float | None
    stop_at_first_failure: bool

    def __post_init__(self):
        positive = ("time_step", "friction", "point_contact_stiffness", "close_duration_s", "direction_duration_s",
                    "disturbance_magnitude", "max_displacement_m", "object_density_kg_m3")
        for f in positive:
            if not getattr(self, f) > 0:
                raise ValueError(f"protocol '{self.name}': {f}={getattr(self, f)!r} must be > 0")
        if len(self.hand_kp) != 16 or len(self.hand_kd) != 16:
            raise ValueError(f"protocol '{self.name}': hand_kp and hand_kd need 16 values (joint_0..joint_15)")
        if self.object_mass not in ("real", "density"):
            raise ValueError(f"protocol '{self.name}': object_mass must be 'real' or 'density', "
                             f"got {self.object_mass!r}")
        if self.disturbance not in ("acceleration", "force_per_volume"):
            raise ValueError(f"protocol '{self.name}': unknown disturbance {self.disturbance!r}")
        bad = [d for d in self.directions if d not in _AXES]
        if bad or not self.directions:
            raise ValueError(f"protocol '{self.name}': directions must be drawn from {list(_AXES)}, got {bad}")
        if any(not 0 <= j < 16 for j in self.squeeze_joints):
            raise ValueError(f"protocol '{self.name}': squeeze_joints must index joint_0..joint_15")

    def direction_vectors(self):
        return [_AXES[d] for d in self.directions]

    @property
    def squeeze_mask(self) -> np.ndarray:
        """(16,) 1.0 on the ``squeeze_joints``, 0.0 elsewhere (joint_0..joint_15)."""
        mask = np.zeros(16)
        mask[list(self.squeeze_joints)] = 1.0
        return mask

    def closing_targets(self, q) -> tuple[np.ndarray, np.ndarray]:
        """How a hand closes on grasp joints q (16,) or (B, 16), rad: (q_start, q_goal), both clipped to the
        Allegro's URDF limits. q_start is the preshape, ``preshape_open_rad`` more open than q on the
        ``squeeze_joints``; q_goal the PD target, ``squeeze_rad`` more closed. The grasp trial and the
        station both close this way (sim/trial.py, station/trial_motion.py)."""
        from dexgrasp_system.hand.kinematics import allegro_kinematics

        q = np.asarray(q, dtype=np.float64)
        mask = self.squeeze_mask
        lo, hi = (t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))
        return (np.clip(q - self.preshape_open_rad * mask, lo, hi), np.clip(q + self.squeeze_rad * mask, lo, hi))

    @property
    def sim_time_s(self) -> float:
        """Simulated time of a trial that runs every phase."""
        return self.close_duration_s + len(self.directions) * self.direction_duration_s


def _hand_gains(protocol_path: Path, gains_file: str) -> dict:
    """``hand_kp`` / ``hand_kd`` (joint_0..15) from the ``allegro`` table of a controller gains file, named
    relative to the repository (as the station YAMLs name it)."""
    from dexgrasp_system import paths
    from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
    from dexgrasp_system.robot_models import load_gains

    gains_path = Path(gains_file) if Path(gains_file).is_absolute() else paths.REPO_DIR / gains_file
    table = load_gains(gains_path).get("allegro")
    if table is None or set(table) != set(ALLEGRO_JOINT_NAMES):
        raise ValueError(f"protocol '{protocol_path}': hand_gains '{gains_file}' needs an allegro table of "
                         f"{', '.join(ALLEGRO_JOINT_NAMES)}")
    return {"hand_kp": [table[j][0] for j in ALLEGRO_JOINT_NAMES],
            "hand_kd": [table[j][1] for j in ALLEGRO_JOINT_NAMES]}


def load_protocol(name_or_path: str | Path) -> Protocol:
    """A protocol by name ('dexdiffuser', 'strict') or from a YAML file path."""
    if isinstance(name_or_path, Protocol):
        return name_or_path
    path = Path(name_or_path)
    if not path.suffix:
        if str(name_or_path) not in PROTOCOL_NAMES:
            raise ValueError(f"unknown protocol '{name_or_path}'; known: {', '.join(PROTOCOL_NAMES)} or a YAML path")
        path = PROTOCOL_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"protocol file not found: '{path}'")
    raw = yaml.safe_load(path.read_text())
    if "hand_gains" in raw:  # the hand's PD gains live once, in a controllers/*.yaml file
        raw.update(_hand_gains(path, raw.pop("hand_gains")))
    fields = {f.name for f in dc.fields(Protocol)}
    unknown, missing = set(raw) - fields, fields - set(raw)
    if unknown or missing:
        raise ValueError(f"protocol '{path}': unknown keys {sorted(unknown)}, missing keys {sorted(missing)}")
    for key in ("hand_kp", "hand_kd", "squeeze_joints", "directions"):
        raw[key] = tuple(raw[key])
    return Protocol(**raw)

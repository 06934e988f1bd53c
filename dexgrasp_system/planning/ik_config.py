"""The typed schema of ``controllers/ik.yaml``: tolerances, clearances and SNOPT limits of the grasp IK."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import yaml

from dexgrasp_system import paths

DEFAULT_IK_CONFIG = paths.CONTROLLERS_DIR / "ik.yaml"


@dc.dataclass(frozen=True)
class IkConfig:
    """Every field is documented, with its units, in ``controllers/ik.yaml``."""

    position_tolerance_m: float  # per-axis box around the target p_WH, m
    orientation_tolerance_rad: float  # angle between R_WH and its target, rad
    grasp_min_distance_m: float  # clearance of every unfiltered pair at the grasp (hand-object filtered), m
    pregrasp_min_distance_m: float  # clearance of every pair at the pre-grasp, hand-object included, m
    influence_distance_offset_m: float  # > 0, pairs beyond bound + offset are ignored, m
    pregrasp_retreat_m: float  # retreat of H along -x of H, m
    pregrasp_q_allegro: tuple[float, ...]  # open hand, joint_0..joint_15, rad
    approach_min_open_rad: float  # the approach hand: the grasp's preshape opened at least this much more, rad
    pregrasp_joint_cost_weight: float  # weight of |q_pre - q_grasp|^2, 1/rad^2
    num_random_restarts: int  # random seeds after the current and home poses
    later_stage_seeds: int  # stages 2 and 3: how many of stage 1's seeds follow the previous stage's solution
    random_seed: int  # of the restart RNG when none is passed in
    solver_margin_fraction: float  # in [0, 1): constraints are imposed this much tighter than the above
    major_iterations_limit: int  # SNOPT major iterations per solve
    major_feasibility_tolerance: float  # SNOPT
    major_optimality_tolerance: float  # SNOPT
    table_clearance_m: float  # the table filter (planning/grasp_filter.py): lowest hand point above the plane, m
    search_budget_solves: int  # the station's IK search stops after this many SNOPT solves ...
    search_budget_s: float  # ... or this many seconds, whichever comes first

    def __post_init__(self):
        object.__setattr__(self, "pregrasp_q_allegro", tuple(float(x) for x in self.pregrasp_q_allegro))
        positive = ("position_tolerance_m", "orientation_tolerance_rad", "influence_distance_offset_m",
                    "pregrasp_retreat_m", "major_iterations_limit", "major_feasibility_tolerance",
                    "major_optimality_tolerance", "search_budget_solves", "search_budget_s")
        for name in positive:
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"IkConfig.{name}={getattr(self, name)!r} must be > 0")
        for name in ("grasp_min_distance_m", "pregrasp_min_distance_m", "pregrasp_joint_cost_weight",
                     "num_random_restarts", "later_stage_seeds", "table_clearance_m", "approach_min_open_rad"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"IkConfig.{name}={getattr(self, name)!r} must be >= 0")
        if len(self.pregrasp_q_allegro) != 16 or not np.all(np.isfinite(self.pregrasp_q_allegro)):
            raise ValueError(f"IkConfig.pregrasp_q_allegro needs 16 finite angles (joint_0..joint_15), "
                             f"got {self.pregrasp_q_allegro}")
        if not 0 <= self.solver_margin_fraction < 1:
            raise ValueError(f"IkConfig.{self.solver_margin_fraction=} must lie in [0, 1)")
        for name in ("num_random_restarts", "later_stage_seeds"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"IkConfig.{name}={getattr(self, name)!r} must be an integer")


def load_ik_config(path: str | Path = DEFAULT_IK_CONFIG) -> IkConfig:
    """Reads and validates an IK config YAML (by default ``controllers/ik.yaml``)."""
    path = paths.require_file(path, "IK config")
    raw = yaml.safe_load(Path(path).read_text())
    fields = {f.name for f in dc.fields(IkConfig)}
    if not isinstance(raw, dict) or set(raw) != fields:
        got = set(raw) if isinstance(raw, dict) else set()
        raise ValueError(f"'{path}' must set exactly the IkConfig fields; missing {sorted(fields - got)}, "
                         f"unknown {sorted(got - fields)}")
    return IkConfig(**raw)

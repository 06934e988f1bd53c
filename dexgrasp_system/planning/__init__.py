"""Motion planning: grasp feasibility IK for the Panda + Allegro (``planning.ik``)."""

from dexgrasp_system.planning.ik import FeasibilityResult, GraspFeasibility
from dexgrasp_system.planning.ik_config import IkConfig, load_ik_config

__all__ = ["FeasibilityResult", "GraspFeasibility", "IkConfig", "load_ik_config"]

"""Planning: grasp planning from a cloud (``planning.planner``, ``planning.refine``) and grasp
feasibility IK for the Panda + Allegro (``planning.ik``)."""

from dexgrasp_system.planning.ik import FeasibilityResult, GraspFeasibility
from dexgrasp_system.planning.ik_config import IkConfig, load_ik_config
from dexgrasp_system.planning.planner import METHODS, GraspPlanner, PlannerConfig, PlanResult, parse_method
from dexgrasp_system.planning.refine import EsrResult, esr, esr1, esr2, make_egd_guidance

__all__ = ["METHODS", "EsrResult", "FeasibilityResult", "GraspFeasibility", "GraspPlanner", "IkConfig",
           "PlanResult", "PlannerConfig", "esr", "esr1", "esr2", "load_ik_config", "make_egd_guidance",
           "parse_method"]

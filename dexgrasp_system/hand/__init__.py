"""Allegro hand kinematics, surface points and signed distance, in torch, from the URDF."""

from dexgrasp_system.hand.geometry import LinkPoints, contact_candidates, sample_surface_points
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES, HandKinematics, allegro_kinematics
from dexgrasp_system.hand.sdf import HandSdf

__all__ = ["ALLEGRO_JOINT_NAMES", "HandKinematics", "HandSdf", "LinkPoints", "allegro_kinematics",
           "contact_candidates", "sample_surface_points"]

"""The 25-D grasp [p_OH | rot6d(R_OH) | q]: rotations, normaliser, frame changes, files."""

from dexgrasp_system.grasp.io import load_grasps, save_grasps
from dexgrasp_system.grasp.representation import (
    GRASP_DIM,
    P_SLICE,
    Q_SLICE,
    R_SLICE,
    TRANSLATION_SCALE_M,
    GraspNormalizer,
    check_grasps,
    make_grasps,
    split_grasps,
)
from dexgrasp_system.grasp.rotations import matrix_to_rot6d, rot6d_to_matrix

__all__ = ["GRASP_DIM", "P_SLICE", "Q_SLICE", "R_SLICE", "TRANSLATION_SCALE_M", "GraspNormalizer",
           "check_grasps", "load_grasps", "make_grasps", "matrix_to_rot6d", "rot6d_to_matrix",
           "save_grasps", "split_grasps"]

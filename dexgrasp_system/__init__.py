"""dexgrasp_system: DexDiffuser dexterous grasp planning as a Drake robot system.

Frames follow Drake's monogram notation (see DESIGN.md): W world, C camera, M object mesh,
O observation (cloud centroid, axes of C), H the Allegro ``hand_root``.
"""

__version__ = "0.1.0"

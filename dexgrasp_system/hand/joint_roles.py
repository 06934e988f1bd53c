"""The one table of Allegro joint roles: which finger each joint moves, and how.

Roles, from the URDF's axes (tests/test_joint_roles.py checks them by moving each joint):
  abduction   joint_0, 4, 8: turns a finger about its base axis (z of link_0, along a straight finger),
              which swings a curled finger sideways
  flexion     joint_1-3, 5-7, 9-11, 14, 15: curls a finger towards the palm (+x of H)
  opposition  joint_12: swings the thumb across, towards the palm
  twist       joint_13: rolls the thumb about its own length (it leaves a straight thumb's tip in place)
Everything that needs a joint's role reads it here. The grasp-trial protocols' ``squeeze_joints`` are
protocol parameters, versioned in their YAML files; ``tests/test_joint_roles.py`` states how they
relate to these roles.
"""

from __future__ import annotations

FINGERS = ("index", "middle", "ring", "thumb")

# joint index (joint_<i>) -> (finger, role)
JOINT_ROLES: dict[int, tuple[str, str]] = {
    0: ("index", "abduction"), 1: ("index", "flexion"), 2: ("index", "flexion"), 3: ("index", "flexion"),
    4: ("middle", "abduction"), 5: ("middle", "flexion"), 6: ("middle", "flexion"), 7: ("middle", "flexion"),
    8: ("ring", "abduction"), 9: ("ring", "flexion"), 10: ("ring", "flexion"), 11: ("ring", "flexion"),
    12: ("thumb", "opposition"), 13: ("thumb", "twist"), 14: ("thumb", "flexion"), 15: ("thumb", "flexion"),
}
ROLES = ("abduction", "flexion", "opposition", "twist")

# The links each finger's joints move (surface points of a finger live on these), palm outwards.
FINGER_LINKS: dict[str, tuple[str, ...]] = {
    "index": ("link_1", "link_2", "link_3", "link_3_tip"),
    "middle": ("link_5", "link_6", "link_7", "link_7_tip"),
    "ring": ("link_9", "link_10", "link_11", "link_11_tip"),
    "thumb": ("link_13", "link_14", "link_15", "link_15_tip"),
}


def joints(role: str | tuple[str, ...] | None = None, finger: str | None = None) -> tuple[int, ...]:
    """Joint indices with the given role(s) and/or on the given finger, in increasing order."""
    roles = (role,) if isinstance(role, str) else role
    if roles is not None and (bad := [r for r in roles if r not in ROLES]):
        raise ValueError(f"unknown joint role(s) {bad}; known: {ROLES}")
    if finger is not None and finger not in FINGERS:
        raise ValueError(f"unknown finger '{finger}'; known: {FINGERS}")
    return tuple(i for i, (f, r) in sorted(JOINT_ROLES.items())
                 if (roles is None or r in roles) and (finger is None or f == finger))

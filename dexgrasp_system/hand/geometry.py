"""Points on the hand: sampled surface points and a fixed set of contact candidates.

Both are generated deterministically from the URDF's collision primitives and stored as
(link index, p_LP) pairs, so that ``HandKinematics.transform_points`` poses them for any q.
Convention of our URDF: the palm and the finger links face +x of their link frames (positive
flexion curls a finger towards +x), so contact candidates lie on the +x sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dexgrasp_system.hand.kinematics import HandKinematics
from dexgrasp_system.hand.urdf import UrdfShape

# Links whose +x face carries contact candidates: the three distal finger links, the thumb's two
# distal links and the palm. The fingertip spheres get candidates on their front hemispheres.
CONTACT_LINKS = ("palm_link", "link_1", "link_2", "link_3", "link_5", "link_6", "link_7",
                 "link_9", "link_10", "link_11", "link_14", "link_15")
TIP_LINKS = ("link_3_tip", "link_7_tip", "link_11_tip", "link_15_tip")


@dataclass(frozen=True)
class LinkPoints:
    """Points fixed to hand links. link_idx (P,) indexes ``HandKinematics.links``; p_LP (P, 3) metres."""

    link_idx: torch.Tensor
    p_LP: torch.Tensor
    n_LP: torch.Tensor  # (P, 3) outward unit normals in the link frame

    def __len__(self) -> int:
        return int(self.link_idx.shape[0])

    def posed(self, kin: HandKinematics, q: torch.Tensor) -> torch.Tensor:
        """p_HP (B, P, 3) for joint angles q (B, 16)."""
        return kin.transform_points(q, self.link_idx, self.p_LP)


def _area(shape: UrdfShape) -> float:
    if shape.kind == "sphere":
        return 4 * np.pi * shape.size[0] ** 2
    x, y, z = shape.size
    return 2 * (x * y + y * z + x * z)


def _sample_on_shape(shape: UrdfShape, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform on the primitive's surface, with outward normals, in its shape frame S."""
    if shape.kind == "sphere":
        n_S = rng.normal(size=(n, 3))
        n_S /= np.linalg.norm(n_S, axis=1, keepdims=True)
        return shape.size[0] * n_S, n_S
    half = shape.size / 2
    faces = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])  # areas / 4 of x, y, z faces
    axis = rng.choice(3, size=n, p=faces / faces.sum())
    sign = rng.choice([-1.0, 1.0], size=n)
    p_S = rng.uniform(-1, 1, size=(n, 3)) * half
    p_S[np.arange(n), axis] = sign * half[axis]
    n_S = np.zeros((n, 3))
    n_S[np.arange(n), axis] = sign
    return p_S, n_S


def _in_link(shape: UrdfShape, p_S: np.ndarray, n_S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, t = shape.X_LS[:3, :3], shape.X_LS[:3, 3]
    return p_S @ R.T + t, n_S @ R.T


def _pack(kin: HandKinematics, links: list[str], p: list[np.ndarray], n: list[np.ndarray]) -> LinkPoints:
    idx = np.concatenate([[kin.link_index[name]] * len(pts) for name, pts in zip(links, p, strict=True)])
    return LinkPoints(torch.as_tensor(idx, dtype=torch.long),
                      torch.as_tensor(np.concatenate(p)), torch.as_tensor(np.concatenate(n)))


def sample_surface_points(kin: HandKinematics, num_points: int = 1024, seed: int = 0) -> LinkPoints:
    """About ``num_points`` points spread over all collision primitives in proportion to their area.

    Points inside a neighbouring primitive are kept: callers that need only the outer surface
    filter them with the hand SDF.
    """
    if num_points < len(kin.model.shapes):
        raise ValueError(f"num_points={num_points} must be at least the number of primitives "
                         f"({len(kin.model.shapes)})")
    rng = np.random.default_rng(seed)
    areas = np.array([_area(s) for s in kin.model.shapes])
    counts = np.maximum(1, np.round(num_points * areas / areas.sum()).astype(int))
    links, pts, nrm = [], [], []
    for shape, count in zip(kin.model.shapes, counts, strict=True):
        p_L, n_L = _in_link(shape, *_sample_on_shape(shape, int(count), rng))
        links.append(shape.link)
        pts.append(p_L)
        nrm.append(n_L)
    return _pack(kin, links, pts, nrm)


def contact_candidates(kin: HandKinematics, per_face: tuple[int, int] = (2, 3)) -> LinkPoints:
    """A fixed grid of candidate contact points on the grasping (+x) faces and fingertips.

    per_face = (across y, along z) grid points on each link's +x box face; each fingertip sphere
    gets 7 points on its front (+x) and distal (+z) side.
    """
    shapes = {s.link: s for s in kin.model.shapes}
    links, pts, nrm = [], [], []
    for name in CONTACT_LINKS:
        s = shapes[name]
        hx, hy, hz = s.size / 2
        ny, nz = per_face
        if name == "palm_link":
            ny, nz = 3, 4
        ys = (np.arange(ny) + 0.5) / ny * 2 - 1
        zs = (np.arange(nz) + 0.5) / nz * 2 - 1
        yy, zz = np.meshgrid(ys * hy * 0.8, zs * hz * 0.8, indexing="ij")
        p_S = np.stack([np.full(yy.size, hx), yy.ravel(), zz.ravel()], axis=1)
        n_S = np.tile([1.0, 0.0, 0.0], (len(p_S), 1))
        p_L, n_L = _in_link(s, p_S, n_S)
        links.append(name)
        pts.append(p_L)
        nrm.append(n_L)
    # Directions on the tip sphere: straight ahead (+x), and rings towards the distal end (+z).
    dirs = [[1, 0, 0], [0.7, 0.0, 0.7], [0.7, 0.5, 0.3], [0.7, -0.5, 0.3], [0.3, 0.0, 0.95],
            [0.85, 0.4, -0.2], [0.85, -0.4, -0.2]]
    dirs = np.array(dirs) / np.linalg.norm(dirs, axis=1, keepdims=True)
    for name in TIP_LINKS:
        s = shapes[name]
        p_L, n_L = _in_link(s, s.size[0] * dirs, dirs)
        links.append(name)
        pts.append(p_L)
        nrm.append(n_L)
    return _pack(kin, links, pts, nrm)


class FingerKeypoints:
    """The centres of each finger's link primitives (hand.joint_roles.FINGER_LINKS), for the penetration
    between fingers that grasp synthesis and CR both penalise."""

    def __init__(self, kin: HandKinematics):
        from dexgrasp_system.hand.joint_roles import FINGER_LINKS, FINGERS

        shapes = {s.link: s for s in kin.model.shapes}
        links = [link for f in FINGERS for link in FINGER_LINKS[f]]
        self.kin = kin
        self.link_idx = torch.as_tensor([kin.link_index[link] for link in links])
        self.p_LK = torch.as_tensor(np.stack([shapes[link].X_LS[:3, 3] for link in links]))  # (K, 3) float64
        finger = torch.as_tensor([i for i, f in enumerate(FINGERS) for _ in FINGER_LINKS[f]])
        self.other_finger = finger[:, None] != finger[None, :]  # (K, K)

    def self_penetration(self, q: torch.Tensor, threshold_m: float, X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) summed relu(threshold - distance) over pairs of keypoints on different fingers (each pair once)."""
        p_HK = self.kin.transform_points(q, self.link_idx, self.p_LK, X_HL)
        return (torch.relu(threshold_m - torch.cdist(p_HK, p_HK)) * self.other_finger.to(p_HK)).sum((1, 2)) / 2

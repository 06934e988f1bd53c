"""A tiny in-memory view source with GraspDataset's per-object interface, for smoke tests and DDP checks.

Clouds are random points on spheres of a few centimetres about the origin of O, grasps random poses
near the object with joints inside the Allegro limits, labels a seeded coin (or all True / all
False). Nothing is rendered or simulated: this exercises the training loop, not the data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexgrasp_system.grasp.representation import GraspNormalizer


@dataclass
class SyntheticObject:
    labels: np.ndarray  # (N,) bool
    X_MC: np.ndarray  # (V, 4, 4): only its length (the number of views) is used here
    clouds: np.ndarray  # (V, P, 3) float32 metres in O
    grasps: np.ndarray  # (N, 25) float32 in O (the same for every view)


class SyntheticViews:
    """`num_objects` objects x `num_views` views x `num_grasps` grasps; deterministic in seed."""

    content_hash = "synthetic"

    def __init__(self, normalizer: GraspNormalizer, num_objects: int = 3, num_views: int = 2, num_grasps: int = 8,
                 num_points: int = 128, positive_rate: float = 0.5, seed: int = 0):
        rng = np.random.default_rng(seed)
        self._objects: dict[str, SyntheticObject] = {}
        for i in range(num_objects):
            radius = rng.uniform(0.03, 0.08)
            clouds = []
            for _ in range(num_views):
                d = rng.standard_normal((num_points, 3))
                clouds.append((radius * d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32))
            p = rng.uniform(-0.1, 0.1, (num_grasps, 3))
            R = np.linalg.qr(rng.standard_normal((num_grasps, 3, 3)))[0]
            u = rng.uniform(0.1, 0.9, (num_grasps, 16))
            q = normalizer.q_lower + u * (normalizer.q_upper - normalizer.q_lower)
            g = np.concatenate([p, R[:, :, 0], R[:, :, 1], q], axis=1).astype(np.float32)
            labels = rng.random(num_grasps) < positive_rate
            self._objects[f"synthetic_{i:03d}"] = SyntheticObject(labels, np.tile(np.eye(4), (num_views, 1, 1)),
                                                                  np.stack(clouds), g)

    @property
    def object_names(self) -> list[str]:
        return list(self._objects)

    def object_grasps(self, key: str) -> SyntheticObject:
        return self._objects[key]

    def cloud(self, key: str, view: int) -> tuple[np.ndarray, np.ndarray]:
        return self._objects[key].clouds[view], np.eye(4)

    def complete_cloud(self, key: str, view: int) -> np.ndarray:
        return self._objects[key].clouds[view]  # a whole sphere already

    def grasps_in_O(self, key: str, view: int) -> np.ndarray:
        return self._objects[key].grasps

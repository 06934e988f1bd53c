"""Training tables: an object-level split, and per-(object, view) features computed once per run.

A *view source* is anything with GraspDataset's per-object interface: `object_names`,
`object_grasps(o)` (with `.labels` (N,) bool and `.X_MC` (V, 4, 4)), `cloud(o, v)` -> (p_OP (N, 3),
X_MO) and `grasps_in_O(o, v)` -> (N, 25). `GraspDataset` is one; `synthetic.SyntheticViews` another.
Every view's cloud is BPS-encoded ONCE (and kept in memory for the run); items are then
(view row, grasp) pairs that index into those tensors, so a training step is a gather, not a render.
Shapes: R view rows, I items, K basis points, N cloud points, G = 25.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.grasp.representation import GRASP_DIM, GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis


def _split_rank(name: str, seed: int) -> bytes:
    """An object's place in the split's order: a seeded hash of its name alone."""
    return hashlib.sha256(f"{seed}\0{name}".encode()).digest()


def split_objects(names: list[str], val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """(train, val) object names: val gets round(fraction * n) objects, at least one when val_fraction > 0 and
    there are two or more objects, and never all of them: those whose seeded hash of the name ranks first.

    An object's rank depends on its name and the seed only, so a dataset that grows keeps its validation objects
    (up to the few at the boundary that objects added with a lower rank push out). A seeded permutation of the
    sorted names, as before 2026-12-24, drew another validation set whenever one object was added: the shipped
    sampler held out 50 of 500 `train` objects, and the same command on 506 held out 51, only 6 of them the same.
    """
    names = sorted(names)
    if len(set(names)) != len(names):
        raise ValueError("object names must be unique to split by object")
    n_val = 0
    if val_fraction > 0 and len(names) >= 2:
        n_val = min(max(1, round(val_fraction * len(names))), len(names) - 1)
    ranked = sorted(names, key=lambda n: _split_rank(n, seed))
    return sorted(ranked[n_val:]), sorted(ranked[:n_val])


@dataclass
class FeatureTable:
    """Per-view features and per-item indices of one split (all tensors on one device)."""

    bps: torch.Tensor  # (R, K) float32 metres: one row per (object, view)
    clouds: torch.Tensor | None  # (R, N, 3) float32 metres in O (only kept for the PN2 sampler)
    x: torch.Tensor  # (I, G) normalised grasps in O
    view_row: torch.Tensor  # (I,) long: the row of bps/clouds each item belongs to
    label: torch.Tensor  # (I,) float32 in {0, 1}
    objects: list[str]

    def __len__(self) -> int:
        return self.x.shape[0]

    @property
    def num_positive(self) -> int:
        return int(self.label.sum())

    def to(self, device) -> FeatureTable:
        c = None if self.clouds is None else self.clouds.to(device)
        return FeatureTable(self.bps.to(device), c, self.x.to(device), self.view_row.to(device),
                            self.label.to(device), self.objects)


def build_table(source, objects: list[str], bps: BpsBasis, normalizer: GraspNormalizer, positives_only: bool,
                keep_clouds: bool = False, progress: bool = False, desc: str = "features",
                complete: bool = False, sampled_repeat: int = 1) -> FeatureTable:
    """Encodes every view of `objects` once and lists its grasps (positives only, if asked).

    ``sampled_repeat``: each grasp of the sources ``sampled`` (the planner's own, data.sampled) and
    ``neighbours`` (small steps around those, data.neighbours) is listed this many times, so that a batch draws
    it that much more often (an evaluator that must rank the sampler's grasps and ESR's steps; 1: as often as
    any other).

    ``complete``: the kept clouds are the source's complete clouds (``complete_cloud(o, v)``) in frame U,
    the view's O moved to the complete cloud's centroid, and the grasps are expressed in U too (UniDexGrasp).
    The BPS rows stay the partial view's."""
    keep_clouds = keep_clouds or complete
    if int(sampled_repeat) != sampled_repeat or sampled_repeat < 1:
        raise ValueError(f"sampled_repeat must be a whole number >= 1, got {sampled_repeat}")
    rows_bps, rows_cloud, xs, rows, labels = [], [], [], [], []
    views = [(o, v) for o in objects for v in range(len(source.object_grasps(o).X_MC))]
    for o, v in tqdm(views, desc=desc, disable=not progress, leave=False):
        og = source.object_grasps(o)
        y = np.asarray(og.labels, bool)
        keep = y if positives_only else np.ones_like(y)
        if not keep.any():
            continue
        p_OP, _ = source.cloud(o, v)
        g_O = np.asarray(source.grasps_in_O(o, v), np.float32)[keep]
        y_kept = y[keep]
        codes = getattr(og, "source", None)  # a source without source codes holds no sampled grasps
        if sampled_repeat > 1 and codes is not None:
            from dexgrasp_system.data.loader import NEIGHBOURS_CODE, SAMPLED_CODE

            rep = np.where(np.isin(np.asarray(codes)[keep], (SAMPLED_CODE, NEIGHBOURS_CODE)), int(sampled_repeat), 1)
            g_O, y_kept = np.repeat(g_O, rep, axis=0), np.repeat(y_kept, rep)
        r = len(rows_bps)
        rows_bps.append(bps.encode(np.asarray(p_OP, np.float32))[0])
        if complete:
            p_OQ = np.asarray(source.complete_cloud(o, v), np.float32)
            p_OU = p_OQ.mean(axis=0)
            p_OP, g_O = p_OQ - p_OU, g_O.copy()
            g_O[:, :3] -= p_OU
        if keep_clouds:
            rows_cloud.append(torch.from_numpy(np.asarray(p_OP, np.float32)))
        xs.append(normalizer.normalize(torch.from_numpy(g_O).to(torch.float64)).to(torch.float32))
        rows.append(torch.full((len(g_O),), r, dtype=torch.long))
        labels.append(torch.from_numpy(y_kept.astype(np.float32)))
    if not rows_bps:
        return FeatureTable(torch.zeros(0, bps.num_points), torch.zeros(0, 1, 3) if keep_clouds else None,
                            torch.zeros(0, GRASP_DIM), torch.zeros(0, dtype=torch.long), torch.zeros(0), objects)
    return FeatureTable(torch.stack(rows_bps), torch.stack(rows_cloud) if keep_clouds else None, torch.cat(xs),
                        torch.cat(rows), torch.cat(labels), objects)


def count_labels(source, objects: list[str]) -> tuple[int, int]:
    """(grasps, positives) over the objects, without rendering anything."""
    y = [np.asarray(source.object_grasps(o).labels, bool) for o in objects]
    return sum(len(a) for a in y), sum(int(a.sum()) for a in y)

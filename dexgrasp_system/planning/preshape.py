"""The hand a grasp is approached with: its own preshape, opened wide enough to clear the object.

The grasp trial starts the hand at the protocol's preshape (``Protocol.closing_targets``: the grasp's
joints, ``preshape_open_rad`` more open on the squeeze joints) already in place. The station must
bring a hand in along the approach line, from the pre-grasp H' (``retreat_m`` back along -x of H,
the palm normal) to the grasp, and then takes the fingers to that preshape before closing
(planning/motion.py). The camera sees one side only: fingers that are to wrap the far side, carried
in curled, sweep into it (measured on the oracle's own held grasps of cracker_box and pringles:
the object knocked 1-16 degrees before the hand closed). So the hands tried first are the preshape
opened by at least ``min_open_rad`` more on the squeeze joints (the ``extra_open_rad`` openings at or
above it, least open first), then the fully open hand ``q_open``, then the narrower openings, most
open first, down to the preshape itself (for a grasp low by the table, where a wide hand would cut
it). ``min_open_rad`` 0 restores "most closed first". A hand passes when it keeps ``clearance_m``
from every observed point at the pre-grasp, no observed point enters it deeper than ``max_depth_m``
anywhere on the approach line before the grasp, and (given the support plane ``table``, a
grasp_filter.TableFilter) it stays that filter's clearance above the table along the whole line. It
only knows the observed cloud (the camera's view) and the plane, never the object's mesh.

Used as ``GraspFeasibility(pregrasp_hands=...)``: ``(X_WH, q_grasp) -> [hands that pass]``, in the
order above (``iter_hands``: the same hands, each tested only when the IK asks for it). When no hand
clears the cloud (a grasp that starts inside what the camera sees, as a sloppy sampler's do), the hands
that at least clear the table, most open first; an empty list only when every hand would cut the table
on the way in (the grasp is then "pregrasp_infeasible").
"""

from __future__ import annotations

import numpy as np
import torch
from pydrake.math import RigidTransform

from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.hand.sdf import HandSdf
from dexgrasp_system.planning.grasp_filter import retreated


class ClearingPreshape:
    """See the module docstring. ``p_WP`` (N, 3): the observed cloud in W; ``protocol``: a sim Protocol."""

    def __init__(self, p_WP: np.ndarray, protocol, retreat_m: float, q_open, extra_open_rad=(0.2, 0.5, 0.9),
                 max_depth_m: float = 0.005, samples: int = 4, clearance_m: float = 0.0, table=None,
                 min_open_rad: float = 0.0):
        p = np.asarray(p_WP, dtype=np.float64).reshape(-1, 3)
        self._p_WP = p[np.isfinite(p).all(axis=1)]
        self._protocol, self._retreat = protocol, float(retreat_m)
        self._q_open = np.asarray(q_open, dtype=np.float64)
        self._extra = tuple(sorted(float(e) for e in extra_open_rad))
        self._max_depth, self._samples, self._clearance = float(max_depth_m), int(samples), float(clearance_m)
        self._min_open = float(min_open_rad)
        if self._retreat <= 0 or self._samples < 1 or self._max_depth < 0 or not self._min_open >= 0:
            raise ValueError(f"ClearingPreshape: need retreat_m > 0, samples >= 1, max_depth_m >= 0, "
                             f"min_open_rad >= 0; got {retreat_m=}, {samples=}, {max_depth_m=}, {min_open_rad=}")
        self._sdf = HandSdf(allegro_kinematics())
        self._table = table
        self.last_opening_rad: float | None = None  # extra opening of the last call's first hand (None: open/none)

    def candidates(self, q_grasp) -> list[tuple[float | None, np.ndarray]]:
        """(extra opening, hand) in the order tried (module docstring): the openings >= min_open_rad, least
        first, then the open hand (None), then the narrower openings, most open first, down to 0 (the
        preshape)."""
        q_start, _ = self._protocol.closing_targets(q_grasp)
        mask = self._protocol.squeeze_mask
        lo, hi = (t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))
        opened = lambda e: (e, np.clip(q_start - e * mask, lo, hi) if e else q_start)  # noqa: E731
        openings = (0.0, *(e for e in self._extra if e > 0))
        wide = [opened(e) for e in openings if e >= self._min_open]
        narrow = [opened(e) for e in openings[::-1] if e < self._min_open]
        return wide + [(None, self._q_open)] + narrow

    def depths(self, X_WH: RigidTransform, hands: np.ndarray) -> np.ndarray:
        """How far each hand (K, 16) misses the approach-line test, m (K,): the deepest observed point inside
        the hand over the line's samples, minus ``max_depth_m``, or the clearance missing at the pre-grasp,
        whichever is larger; <= 0 passes."""
        K = len(hands)
        fractions = np.arange(1, self._samples + 1) / self._samples  # 1: the pre-grasp; the grasp itself excluded
        X = X_WH.GetAsMatrix4()
        worst = np.full(K, -np.inf)
        if not len(self._p_WP):
            return np.zeros(K) - 1.0
        for f in fractions:
            p_WH = retreated(X, f * self._retreat)[:3, 3]  # back along -x of H
            p_HP = (self._p_WP - p_WH) @ X[:3, :3]
            near = np.linalg.norm(p_HP - [0.0, 0.0, 0.1], axis=1) < 0.25  # the hand fits in this ball about the palm
            if not near.any():
                continue
            pts = torch.as_tensor(np.broadcast_to(p_HP[near], (K, int(near.sum()), 3)).copy())
            with torch.no_grad():
                phi = self._sdf(torch.as_tensor(hands), pts).numpy().min(axis=1)  # (K,) nearest point
            miss = self._clearance - phi if f == 1.0 else -phi - self._max_depth
            worst = np.maximum(worst, miss)
        return np.where(np.isfinite(worst), worst, -1.0)

    def table_miss(self, X_WH: RigidTransform, hands: np.ndarray) -> np.ndarray:
        """How far each hand (K, 16) comes below the table filter's clearance along the approach, m (K,)."""
        if self._table is None:
            return np.full(len(hands), -1.0)
        X = X_WH.GetAsMatrix4()
        fractions = np.arange(1, self._samples + 1) / self._samples
        lows = [self._table.lowest(np.broadcast_to(retreated(X, f * self._retreat), (len(hands), 4, 4)), hands)
                for f in fractions]
        return self._table.clearance_m - np.min(lows, axis=0)

    def __call__(self, X_WH: RigidTransform, q_grasp) -> list[np.ndarray]:
        return list(self.iter_hands(X_WH, q_grasp))

    def iter_hands(self, X_WH: RigidTransform, q_grasp):
        """The hands of ``__call__``, in its order, each tested only when the one before it is taken: the
        cloud test costs about 20 ms per hand (a hand SDF on every observed point at each approach sample), and
        the IK usually takes the first. ``last_opening_rad`` is set when the first hand is yielded."""
        cands = self.candidates(q_grasp)
        hands = np.stack([q for _, q in cands])
        above = self.table_miss(X_WH, hands) <= 0  # cheap: for all at once
        self.last_opening_rad = None
        first = True
        for i, (extra, q) in enumerate(cands):
            if above[i] and self.depths(X_WH, hands[i:i + 1])[0] <= 0:
                if first:
                    self.last_opening_rad, first = extra, False
                yield q
        if first:  # nothing clears the cloud (the grasp starts inside it): the widest hands above the table
            width = lambda c: np.inf if c[0][0] is None else c[0][0]  # noqa: E731
            for (extra, q), a in sorted(zip(cands, above, strict=True), key=width, reverse=True):
                if a:
                    if first:
                        self.last_opening_rad, first = extra, False
                    yield q

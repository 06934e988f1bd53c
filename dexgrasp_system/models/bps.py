"""Basis Point Set (BPS) encoding of an object cloud (Prokudin et al. 2019), as DexDiffuser uses it.

K basis points b_OB are drawn once, uniformly in the volume of a ball of radius r about the origin of
O (the cloud centroid), from a fixed seed, and kept with every checkpoint. A cloud p_OP (N, 3) is
encoded as the K distances from each basis point to its nearest cloud point, in metres.
Shapes: B batch (clouds), N points per cloud, K basis points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

MIN_CLOUD_POINTS = 64
# A cloud whose points reach beyond this multiple of the ball radius was almost surely not
# segmented or not centred in O: its BPS features would be meaningless.
MAX_EXTENT_IN_RADII = 2.0
# Basis points per torch.cdist call: bounds the (B, chunk, N) temporary to a few tens of MB.
_CHUNK = 1024


def sample_ball(num_points: int, radius: float, seed: int) -> np.ndarray:
    """(num_points, 3) points uniform in the volume of a ball, deterministic in seed (numpy PCG64)."""
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((num_points, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # The radius CDF of a uniform ball is (s / r)^3, so s = r * u^(1/3).
    s = radius * rng.random(num_points) ** (1.0 / 3.0)
    return d * s[:, None]


# The O-frame contract (DESIGN: O's origin is the centroid of the segmented cloud). The 2048 points
# resampled from it (farthest-point sampling spreads them evenly, so their own mean can sit 5 cm or more
# from the pixel centroid on a large object seen at a slant) still surround it: the centroid of a cloud
# lies inside the cloud's bounding box, and FPS keeps the extreme points. A cloud whose box misses O's
# origin by more than this margin was not expressed in O.
ORIGIN_OUTSIDE_BOX_M = 0.01
MIN_DISTINCT_POINTS = 16  # fewer distinct points than this is no object
MIN_AXIS_EXTENT_M = 0.01  # a cloud thinner than this along two axes is a point or a line, not an object


def check_observation_frame(p_OP: torch.Tensor, what: str = "cloud") -> None:
    """ValueError unless p_OP (N, 3) is centred at O's origin and spans a real object: the clouds a
    grasp planner cannot understand (all one point, a line, a cloud 0.3 m off O) are refused before
    anyone scores grasps on them."""
    # A cloud has at least as many distinct points as any one coordinate has distinct values: three 1-D
    # uniques (~0.1 ms each) settle every real cloud; the row-wise unique (~4 ms for 2048 points) runs
    # only when they cannot.
    enough = max(int(torch.unique(p_OP[:, i]).numel()) for i in range(p_OP.shape[1])) >= MIN_DISTINCT_POINTS
    distinct = MIN_DISTINCT_POINTS if enough else int(torch.unique(p_OP, dim=0).shape[0])
    if distinct < MIN_DISTINCT_POINTS:
        raise ValueError(f"{what}: only {distinct} distinct points (need {MIN_DISTINCT_POINTS}): a degenerate "
                         "cloud, not an object")
    span = (p_OP.max(dim=0).values - p_OP.min(dim=0).values).double()
    thin = int((span < MIN_AXIS_EXTENT_M).sum())
    if thin >= 2:
        raise ValueError(f"{what}: spans {[round(float(v), 4) for v in span]} m, under {MIN_AXIS_EXTENT_M} m along "
                         f"{thin} axes: a degenerate cloud (a point or a line), not an object")
    lo, hi = p_OP.double().min(dim=0).values, p_OP.double().max(dim=0).values
    outside = float(torch.linalg.norm(torch.clamp(lo, min=0.0) + torch.clamp(-hi, min=0.0)))
    if outside > ORIGIN_OUTSIDE_BOX_M:
        c = p_OP.double().mean(dim=0)
        raise ValueError(f"{what}: the origin of O lies {outside:.3f} m outside the cloud's bounding box (its "
                         f"centroid is {float(c.norm()):.3f} m away); O is centred at the segmented cloud's "
                         "centroid: pass p_OP - p_OP.mean(axis=0) and shift the grasps back by the same offset")


@dataclass(frozen=True)
class BpsBasis:
    """A fixed basis b_OB (K, 3), metres in O, and the encoder of clouds against it."""

    b_OB: torch.Tensor  # (K, 3) float32, metres
    radius: float  # metres; the ball the basis was drawn in
    seed: int  # provenance only: the seed the basis was drawn from

    def __post_init__(self):
        if not isinstance(self.b_OB, torch.Tensor) or self.b_OB.ndim != 2 or self.b_OB.shape[1] != 3:
            raise ValueError(f"BPS basis must be a (K, 3) tensor, got {getattr(self.b_OB, 'shape', type(self.b_OB))}")
        if not torch.isfinite(self.b_OB).all():
            raise ValueError("BPS basis contains NaN or infinite values")
        if not self.radius > 0:
            raise ValueError(f"{self.radius=} must be > 0 (metres)")

    @classmethod
    def make(cls, num_points: int = 4096, radius: float = 0.2, seed: int = 0) -> BpsBasis:
        if num_points < 1:
            raise ValueError(f"{num_points=} must be >= 1")
        b = sample_ball(num_points, radius, seed)
        return cls(torch.as_tensor(b, dtype=torch.float32), float(radius), int(seed))

    @property
    def num_points(self) -> int:
        return self.b_OB.shape[0]

    def check_cloud(self, p_OP) -> torch.Tensor:
        """The cloud as a float32 (B, N, 3) tensor, or a ValueError saying what is wrong."""
        if isinstance(p_OP, np.ndarray):
            if p_OP.dtype.kind != "f":
                raise ValueError(f"cloud p_OP must be a float array, got dtype {p_OP.dtype}")
            p_OP = torch.from_numpy(np.ascontiguousarray(p_OP))
        if not isinstance(p_OP, torch.Tensor):
            raise ValueError(f"cloud p_OP must be a numpy array or torch tensor, got {type(p_OP).__name__}")
        if not torch.is_floating_point(p_OP):
            raise ValueError(f"cloud p_OP must be floating point, got {p_OP.dtype}")
        if p_OP.ndim == 2:
            p_OP = p_OP[None]
        if p_OP.ndim != 3 or p_OP.shape[2] != 3:
            raise ValueError(f"cloud p_OP must have shape (N, 3) or (B, N, 3), got {tuple(p_OP.shape)}")
        if p_OP.shape[1] < MIN_CLOUD_POINTS:
            raise ValueError(f"cloud has {p_OP.shape[1]} points; BPS needs at least {MIN_CLOUD_POINTS} "
                             "(resample the segmented cloud to 2048 points first)")
        if not torch.isfinite(p_OP).all():
            raise ValueError("cloud p_OP contains NaN or infinite points; drop invalid pixels first")
        extent = float(p_OP.norm(dim=2).max()) if p_OP.numel() else 0.0
        if extent > MAX_EXTENT_IN_RADII * self.radius:
            raise ValueError(f"cloud reaches {extent:.3f} m from the origin of O, more than {MAX_EXTENT_IN_RADII} x "
                             f"the BPS radius {self.radius} m: segment the object and centre it at its centroid (O)")
        for b in range(p_OP.shape[0]):
            check_observation_frame(p_OP[b], f"cloud {b}" if p_OP.shape[0] > 1 else "cloud")
        return p_OP.to(torch.float32)

    def encode(self, p_OP) -> torch.Tensor:
        """Cloud(s) p_OP (N, 3) or (B, N, 3), metres in O -> nearest-point distances (B, K), metres.

        On CPU: one scipy cKDTree per cloud, exact in float64 (~6 ms for K = 4096, N = 2048 on one
        core, on a camera's cloud). Elsewhere: chunked torch.cdist on the cloud's device.
        """
        p = self.check_cloud(p_OP)
        if p.device.type == "cpu":
            return nearest_distances_kdtree(self.b_OB, p)
        return nearest_distances_cdist(self.b_OB, p)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Tensors for a safetensors checkpoint (no pickle)."""
        return {"bps.b_OB": self.b_OB.contiguous(), "bps.radius": torch.tensor([self.radius], dtype=torch.float64),
                "bps.seed": torch.tensor([self.seed], dtype=torch.int64)}

    @classmethod
    def from_state_dict(cls, sd: dict[str, torch.Tensor]) -> BpsBasis:
        try:
            return cls(sd["bps.b_OB"].to(torch.float32), float(sd["bps.radius"][0]), int(sd["bps.seed"][0]))
        except KeyError as e:
            raise ValueError(f"checkpoint lacks BPS basis entry {e}") from e


def nearest_distances_kdtree(b_OB: torch.Tensor, p_OP: torch.Tensor) -> torch.Tensor:
    """b_OB (K, 3), p_OP (B, N, 3) on CPU -> (B, K) float32 distances, via one cKDTree per cloud."""
    from scipy.spatial import cKDTree

    b = b_OB.detach().cpu().numpy().astype(np.float64)
    # Exact for any tree shape; on a camera's cloud (points on a surface, basis points around it) big
    # unbalanced leaves query twice as fast as scipy's default (6 against 12 ms for K = 4096, N = 2048).
    d = [cKDTree(c.detach().numpy().astype(np.float64), leafsize=64, balanced_tree=False,
                 compact_nodes=False).query(b, k=1)[0] for c in p_OP]
    return torch.from_numpy(np.stack(d).astype(np.float32))


def nearest_distances_cdist(b_OB: torch.Tensor, p_OP: torch.Tensor, chunk: int = _CHUNK) -> torch.Tensor:
    """Same as nearest_distances_kdtree, on p_OP's device, chunked over basis points."""
    b = b_OB.to(p_OP.device)
    out = torch.empty(p_OP.shape[0], b.shape[0], dtype=torch.float32, device=p_OP.device)
    with torch.no_grad():
        for k0 in range(0, b.shape[0], chunk):
            bk = b[k0:k0 + chunk].expand(p_OP.shape[0], -1, -1)
            # Plain (not matmul-trick) distances: no cancellation for basis points near the cloud.
            d = torch.cdist(bk, p_OP, compute_mode="donot_use_mm_for_euclid_dist")
            out[:, k0:k0 + chunk] = d.min(dim=2).values
    return out

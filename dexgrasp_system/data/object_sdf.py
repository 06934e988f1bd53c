"""A differentiable signed distance to an object: a precomputed grid, trilinear in torch.

The grid holds open3d's exact signed distance (negative inside) of the watertight mesh at the
cell corners of its bounding box grown by a margin. Queries inside use ``grid_sample``; queries
beyond the grid add their distance to the grid box to the border value, so the field keeps
growing outside. Points and distances are in metres, in the object frame M.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import torch
import torch.nn.functional as F  # noqa: N812 (the conventional name)


class ObjectSdf:
    def __init__(self, mesh, resolution: int = 64, margin_m: float = 0.06):
        if resolution < 8:
            raise ValueError(f"{resolution=} must be >= 8")
        lo = np.asarray(mesh.bounds[0]) - margin_m
        hi = np.asarray(mesh.bounds[1]) + margin_m
        axes = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
        zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")  # grid_sample wants (D=z, H=y, W=x)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
        pts = np.stack([xx, yy, zz], axis=-1).reshape(-1, 3).astype(np.float32)
        sd = scene.compute_signed_distance(o3d.core.Tensor(pts)).numpy().reshape(resolution, resolution, resolution)
        self.grid = torch.as_tensor(sd, dtype=torch.float32)[None, None]  # (1, 1, D, H, W)
        self.lo = torch.as_tensor(lo, dtype=torch.float32)
        self.hi = torch.as_tensor(hi, dtype=torch.float32)

    def __call__(self, p_MQ: torch.Tensor) -> torch.Tensor:
        """p_MQ (..., 3) -> signed distance (...), metres, differentiable in p_MQ."""
        shape = p_MQ.shape[:-1]
        p = p_MQ.reshape(-1, 3)
        lo, hi = self.lo.to(p), self.hi.to(p)
        inside = torch.minimum(torch.maximum(p, lo), hi)
        u = 2 * (inside - lo) / (hi - lo) - 1  # [-1, 1], x y z order as grid_sample expects
        d = F.grid_sample(self.grid.to(p), u[None, None, None], align_corners=True, padding_mode="border")
        d = d.reshape(-1) + torch.linalg.vector_norm(p - inside, dim=-1)
        return d.reshape(shape)

    def normals(self, p_MQ: torch.Tensor) -> torch.Tensor:
        """Outward unit normals (..., 3): the normalised gradient of the field."""
        with torch.enable_grad():
            p = p_MQ.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(self(p).sum(), p)
        return g / torch.linalg.vector_norm(g, dim=-1, keepdim=True).clamp(min=1e-9)

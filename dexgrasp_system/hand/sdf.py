"""The signed distance from points to the hand, analytic over its collision primitives.

phi(p) = min over primitives of the primitive's exact signed distance: negative inside, zero on
the surface, positive outside, in metres. Differentiable in both the points and q (almost
everywhere: box edges and the seams between primitives have kinks).
"""

from __future__ import annotations

import numpy as np
import torch

from dexgrasp_system.hand.kinematics import HandKinematics


def box_sdf(p_SQ: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Exact signed distance to an axis-aligned box with half extents ``half``, centred at S."""
    d = p_SQ.abs() - half
    outside = torch.linalg.vector_norm(torch.clamp(d, min=0.0), dim=-1)
    inside = torch.clamp(d.max(dim=-1).values, max=0.0)
    return outside + inside


def sphere_sdf(p_SQ: torch.Tensor, radius: float) -> torch.Tensor:
    return torch.linalg.vector_norm(p_SQ, dim=-1) - radius


class HandSdf:
    """Signed distance of points in H to the hand at joint angles q."""

    def __init__(self, kin: HandKinematics):
        self.kin = kin
        shapes = kin.model.shapes
        self._link_idx = torch.as_tensor([kin.link_index[s.link] for s in shapes], dtype=torch.long)
        self._X_LS = torch.as_tensor(np.stack([s.X_LS for s in shapes]))
        is_box = np.array([s.kind == "box" for s in shapes])
        self._box = torch.as_tensor(np.nonzero(is_box)[0])
        self._sphere = torch.as_tensor(np.nonzero(~is_box)[0])
        self._half = torch.as_tensor(np.stack([shapes[i].size / 2 for i in self._box.tolist()]))  # (Sb, 3)
        self._radius = torch.as_tensor([float(shapes[i].size[0]) for i in self._sphere.tolist()])  # (Ss,)
        # Position of each shape's distance in the output, so that columns follow kin.model.shapes.
        self._order = torch.argsort(torch.cat([self._box, self._sphere]))
        # Per primitive, in kin.model.shapes order (for penetration): kind, box half extents or sphere
        # radius, and the radius of a bounding sphere about the primitive's centre.
        S = len(shapes)
        self._is_box = torch.as_tensor(is_box)
        self._half_all = torch.zeros(S, 3, dtype=self._half.dtype)
        self._half_all[self._box] = self._half
        self._radius_all = torch.zeros(S, dtype=self._radius.dtype)
        self._radius_all[self._sphere] = self._radius
        self._bound = torch.where(self._is_box, torch.linalg.vector_norm(self._half_all, dim=-1), self._radius_all)

    def _shape_poses(self, q: torch.Tensor, p_HQ: torch.Tensor, X_HL: torch.Tensor | None = None):
        """Checked (q, p_HQ) and every primitive's pose X_HS (B, S, 4, 4); X_HL reuses computed FK."""
        q = self.kin.check_q(q)
        if p_HQ.ndim != 3 or p_HQ.shape[0] != q.shape[0] or p_HQ.shape[2] != 3:
            raise ValueError(f"p_HQ must have shape (B={q.shape[0]}, N, 3), got {tuple(p_HQ.shape)}")
        X_HL = self.kin.forward(q) if X_HL is None else X_HL
        return q, p_HQ.to(q), X_HL[:, self._link_idx] @ self._X_LS.to(q)

    def per_shape(self, q: torch.Tensor, p_HQ: torch.Tensor) -> torch.Tensor:
        """q (B, 16), p_HQ (B, N, 3) -> (B, N, S) signed distances to every primitive."""
        q, p_HQ, X_HS = self._shape_poses(q, p_HQ)
        R_HS, p_HS = X_HS[..., :3, :3], X_HS[..., :3, 3]
        # Boxes, all at once: p_SQ = R_SH (p_HQ - p_HS), shapes (B, N, Sb, 3).
        Rb, pb = R_HS[:, self._box], p_HS[:, self._box]
        p_SQ = torch.einsum("bsji,bnsj->bnsi", Rb, p_HQ[:, :, None, :] - pb[:, None])
        d_box = box_sdf(p_SQ, self._half.to(q))
        # Spheres: only their centres matter.
        ps = p_HS[:, self._sphere]
        d_sph = torch.linalg.vector_norm(p_HQ[:, :, None, :] - ps[:, None], dim=-1) - self._radius.to(q)
        return torch.cat([d_box, d_sph], dim=-1)[..., self._order]

    def __call__(self, q: torch.Tensor, p_HQ: torch.Tensor) -> torch.Tensor:
        """q (B, 16), p_HQ (B, N, 3) -> phi (B, N), metres."""
        return self.per_shape(q, p_HQ).min(dim=-1).values

    def penetration(self, q: torch.Tensor, p_HQ: torch.Tensor, X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """q (B, 16), p_HQ (B, N, 3) -> (B,) summed depth of the points inside the hand, sum_n relu(-phi).

        Equal to ``relu(-self(q, p_HQ)).sum(1)``, values and gradients (``point_depths``, summed)."""
        return self.point_depths(q, p_HQ, X_HL).sum(1)

    def deepest(self, q: torch.Tensor, p_HQ: torch.Tensor, X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """q (B, 16), p_HQ (B, N, 3) -> (B,) the depth of the deepest point inside the hand, max_n relu(-phi) (m)."""
        return self.point_depths(q, p_HQ, X_HL).amax(1)

    def point_depths(self, q: torch.Tensor, p_HQ: torch.Tensor, X_HL: torch.Tensor | None = None) -> torch.Tensor:
        """q (B, 16), p_HQ (B, N, 3) -> (B, N) each point's depth inside the hand, relu(-phi).

        Equal to ``relu(-self(q, p_HQ))``, values and gradients, but only the (grasp, point,
        primitive) triples whose point lies within the primitive's bounding sphere are evaluated
        exactly: a point outside every bounding sphere is outside the hand, depth 0. The test
        for that runs without autograd. ``X_HL`` (B, L, 4, 4) reuses forward kinematics already computed.
        """
        q, p_HQ, X_HS = self._shape_poses(q, p_HQ, X_HL)
        R_HS, p_HS = X_HS[..., :3, :3], X_HS[..., :3, 3]
        with torch.no_grad():  # in float32 (3-4x faster here), the bound widened by far more than its rounding
            near = torch.cdist(p_HQ.float(), p_HS.float()) < self._bound.float() + 1e-5
            b, n, s = torch.nonzero(near, as_tuple=True)
        out = torch.zeros(q.shape[0], p_HQ.shape[1], dtype=q.dtype)
        if len(b) == 0:
            return out + 0.0 * (p_HQ.sum(2) + p_HS.sum((1, 2))[:, None])  # keeps the graph connected
        p_SQ = torch.einsum("kji,kj->ki", R_HS[b, s], p_HQ[b, n] - p_HS[b, s])  # R_SH (p_HQ - p_HS)
        d = torch.where(self._is_box[s], box_sdf(p_SQ, self._half_all.to(q)[s]),
                        torch.linalg.vector_norm(p_SQ, dim=-1) - self._radius_all.to(q)[s])
        depth = torch.relu(-d)  # the deepest primitive decides a point's penetration: max_s relu(-d_s)
        flat = out.reshape(-1).scatter_reduce(0, b * p_HQ.shape[1] + n, depth, reduce="amax", include_self=True)
        return flat.reshape(out.shape)

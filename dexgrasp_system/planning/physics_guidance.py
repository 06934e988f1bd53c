"""Physics guidance (beyond the paper): CR's energy steering the diffusion itself, as EGD steers it with the evaluator.

At each of the last ``t_max`` denoising steps (train timesteps t < t_max), the update of the normalised grasps
x_t gets  delta = -lam * grad_x E(denormalize(x_t)),  clipped per grasp to a norm of ``max_step`` (normalised
units), where E is planning/cloud_refine.py's energy without its proximity term: observed (and, when given,
predicted hidden) points inside the hand, each finger's distance to the cloud, hand points below the support
plane at the grasp and the pre-grasp, finger-finger keypoints and joint limits. ``lam = 0`` returns exact
zeros, so it is bit-identical to unguided sampling. Noisier steps are left alone: there x_t is far from a
hand pose and the energy of it says little.
Shapes: B grasps, N cloud points, G = 25.
"""

from __future__ import annotations

import math

import torch

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.diffusion import GuidanceFn


def make_physics_guidance(refiner, normalizer: GraspNormalizer, p_OP, hidden_O=None, plane_O=None,
                          lam: float = 0.0, t_max: int = 20, max_step: float = 0.02) -> GuidanceFn:
    """The guidance_fn(x_t (B, G), t) of the module docstring; ``refiner`` a CloudRefiner (its energy, and the
    cloud and plane it prepares), ``p_OP`` (N, 3) and ``hidden_O`` (M, 3) in O, ``plane_O`` [a, b, c, d] or None."""
    if not (math.isfinite(lam) and lam >= 0):
        raise ValueError(f"physics guidance lam={lam} must be finite and >= 0")
    if isinstance(t_max, bool) or not isinstance(t_max, int) or t_max < 0:
        raise ValueError(f"physics guidance t_max={t_max!r} must be an integer >= 0")
    if not (math.isfinite(max_step) and max_step > 0):
        raise ValueError(f"physics guidance max_step={max_step} must be finite and > 0")
    cloud, plane, normals = refiner.prepare(p_OP, plane_O, hidden_O)  # the points, plane and normals CR's energy tests

    def guidance_fn(x_t: torch.Tensor, t: int) -> torch.Tensor:
        if lam == 0 or int(t) >= t_max:
            return torch.zeros_like(x_t)
        x = x_t.detach().double().requires_grad_()
        e = refiner.energies(normalizer.denormalize(x), cloud, plane, None, normals)["total"]
        (grad,) = torch.autograd.grad(e.sum(), x)
        delta = -lam * grad
        norm = torch.linalg.vector_norm(delta, dim=1, keepdim=True)
        delta = delta * torch.clamp(max_step / norm.clamp_min(1e-12), max=1.0)
        return delta.to(x_t.dtype)

    return guidance_fn

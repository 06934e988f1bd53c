"""UniDexGrasp's parts (issue 18): the flow's exact density, IPDF's normalisation, the SO(3) grid, TTA,
complete clouds; checked against numerical Jacobians, numerical integrals, scipy and trimesh."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.unidex_parts import (
    SO3_VOLUME,
    ConditionalRealNVP,
    Ipdf,
    quaternion_to_matrix,
    random_rotations,
    so3_grid,
)
from dexgrasp_system.models.unidexgrasp import UniDexGrasp, UniDexGraspConfig
from dexgrasp_system.perception.complete import complete_cloud_M, complete_cloud_O


def _flow(dim: int, cond_dim: int, seed: int = 0) -> ConditionalRealNVP:
    torch.manual_seed(seed)
    flow = ConditionalRealNVP(dim, cond_dim, width=8, num_layers=3).double()
    with torch.no_grad():  # away from the identity it starts as
        for p in flow.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return flow


def test_the_flow_inverts_and_its_log_det_is_the_numerical_jacobians():
    flow = _flow(5, 3)
    y, cond = torch.randn(7, 5, dtype=torch.float64), torch.randn(7, 3, dtype=torch.float64)
    with torch.no_grad():
        z, logdet = flow(y, cond)
    assert torch.allclose(flow.inverse(z, cond), y, atol=1e-10)
    assert not torch.allclose(z, y)  # not the identity
    for i in range(len(y)):
        J = torch.autograd.functional.jacobian(lambda v, i=i: flow(v[None], cond[i:i + 1])[0][0], y[i])
        assert float(logdet[i]) == pytest.approx(float(torch.linalg.slogdet(J).logabsdet), abs=1e-9)


def test_the_flow_density_integrates_to_one():
    flow = _flow(2, 1, seed=3)
    s = torch.linspace(-12, 12, 601, dtype=torch.float64)
    yy = torch.stack(torch.meshgrid(s, s, indexing="ij"), -1).reshape(-1, 2)
    cond = torch.full((len(yy), 1), 0.7, dtype=torch.float64)
    with torch.no_grad():
        total = float(flow.log_prob(yy, cond).exp().sum()) * float(s[1] - s[0]) ** 2
    assert total == pytest.approx(1.0, abs=2e-3)
    y, logp = flow.sample(cond[:5], generator=torch.Generator().manual_seed(0))
    assert torch.allclose(logp, flow.log_prob(y, cond[:5]), atol=1e-10)


def test_quaternions_match_scipy_and_the_grid_is_proper_and_uniform():
    q = torch.randn(50, 4, dtype=torch.float64)
    want = Rotation.from_quat(q[:, [1, 2, 3, 0]].numpy()).as_matrix()  # scipy is scalar-last
    assert np.allclose(quaternion_to_matrix(q).numpy(), want, atol=1e-12)
    R = so3_grid(4096, torch.float64)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(4096, 3, 3), atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(4096, dtype=torch.float64), atol=1e-10)
    assert float(R.mean(0).abs().max()) < 0.01  # E[R] = 0 under the uniform (Haar) distribution
    # coverage: every one of 2000 scipy-uniform rotations is near a grid rotation (spacing ~ 0.17 rad here)
    probe = torch.as_tensor(Rotation.random(2000, random_state=0).as_matrix())
    cos = ((torch.einsum("pij,gij->pg", probe, R) - 1) / 2).clamp(-1, 1)
    assert float(torch.arccos(cos.max(dim=1).values).max()) < 0.25


def test_ipdf_density_sums_to_one_on_its_grid_and_integrates_to_one_over_so3():
    torch.manual_seed(0)
    ipdf = Ipdf(feature_dim=4, width=32, num_layers=2, num_frequencies=2).double()
    with torch.no_grad():
        for p in ipdf.parameters():
            p.mul_(3.0)  # a peaked, far from flat, density
    feat = torch.randn(2, 4, dtype=torch.float64)
    grid = so3_grid(2 ** 15, torch.float64)
    with torch.no_grad():
        logits = ipdf.logits(feat, grid)
        density = Ipdf.grid_density(logits)
        sums = density.sum(1) * SO3_VOLUME / grid.shape[0]
        assert torch.allclose(sums, torch.ones(2, dtype=torch.float64), atol=1e-9)
        assert float(density.max() / density.min()) > 10  # not trivially uniform
        # Monte Carlo over independent uniform rotations (scipy): V * E_uniform[p] = 1
        uniform = torch.as_tensor(Rotation.random(2 ** 15, random_state=1).as_matrix())
        lse_grid = torch.logsumexp(logits, 1) - math.log(grid.shape[0])
        p_mc = torch.exp(ipdf.logits(feat, uniform) - lse_grid[:, None]) / SO3_VOLUME
        assert (p_mc.mean(1) * SO3_VOLUME).numpy() == pytest.approx([1.0, 1.0], abs=0.03)


def test_training_steps_lower_the_loss_and_sampling_is_seeded(tiny_unidex_config):
    norm = GraspNormalizer.from_kinematics(allegro_kinematics())
    torch.manual_seed(0)
    model = UniDexGrasp(tiny_unidex_config)
    d = torch.randn(2, 64, 3)
    clouds = 0.05 * d / d.norm(dim=2, keepdim=True)
    R = random_rotations(6, torch.Generator().manual_seed(0))
    x = torch.cat([0.4 * torch.randn(6, 3), R[..., 0], R[..., 1], torch.rand(6, 16) * 2 - 1], 1)
    index = torch.tensor([0, 0, 0, 1, 1, 1])
    opt = torch.optim.Adam(model.parameters(), 3e-3)
    losses = []
    for step in range(60):
        loss, terms = model.loss(x, clouds, index, norm, torch.Generator().manual_seed(step))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert set(terms) == {"ipdf_nll", "flow_nll", "contact_bce"}
    assert np.mean(losses[-10:]) < np.mean(losses[:10]) - 1.0
    model.eval()
    a = model.sample(clouds[0], 5, torch.Generator().manual_seed(3))
    b = model.sample(clouds[0], 5, torch.Generator().manual_seed(3))
    assert torch.equal(a[0], b[0]) and a[0].shape == (5, 25) and torch.isfinite(a[1]).all()
    with pytest.raises(ValueError, match="num_grasps"):
        model.sample(clouds[0], 0)
    with pytest.raises(ValueError, match="grasps must be"):
        model.loss(x[:, :20], clouds, index, norm)


def test_bad_configs_are_named():
    with pytest.raises(ValueError, match="grid_size"):
        UniDexGraspConfig(grid_size=0)
    with pytest.raises(ValueError, match="encoder_widths"):
        UniDexGraspConfig(encoder_widths=())
    with pytest.raises(ValueError, match="jitter_rotation_rad"):
        UniDexGraspConfig(jitter_rotation_rad=-0.1)


def test_complete_clouds_lie_on_the_whole_surface_in_the_views_frame():
    mesh = trimesh.creation.box(extents=(0.06, 0.1, 0.2))
    p_M = complete_cloud_M(mesh, 2000, seed=4)
    assert np.allclose(p_M, complete_cloud_M(mesh, 2000, seed=4))  # seeded
    ratio = np.abs(p_M) / (mesh.extents / 2)  # on a box's surface: inside on every axis, on a face on one
    assert ratio.max() < 1 + 1e-9 and np.abs(ratio.max(axis=1) - 1).max() < 1e-9
    for axis in range(3):  # both faces of every axis carry points: the whole surface, not one side
        half = mesh.extents[axis] / 2
        assert (np.abs(p_M[:, axis] - half) < 1e-9).sum() > 20 and (np.abs(p_M[:, axis] + half) < 1e-9).sum() > 20
    X_MO = np.eye(4)
    X_MO[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.5, 1.2]).as_matrix()
    X_MO[:3, 3] = [0.01, -0.02, 0.05]
    p_O = complete_cloud_O(mesh, X_MO, 2000, seed=4)
    assert np.allclose(p_O @ X_MO[:3, :3].T + X_MO[:3, 3], p_M, atol=1e-6)  # X_MO p_O = p_M
    with pytest.raises(ValueError, match="4x4"):
        complete_cloud_O(mesh, np.eye(3))
    with pytest.raises(ValueError, match="num_points"):
        complete_cloud_M(mesh, 0)

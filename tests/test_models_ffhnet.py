"""FFHNet CVAE and its evaluator: shapes, published loss weighting, seeded sampling."""

from __future__ import annotations

import pytest
import torch

from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.models.ffhnet import FFHNet, FFHNetConfig, FFHNetEvaluator, FFHNetEvaluatorConfig

K = 64



def grasps(B, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, 25, generator=g)
    R = rot6d_to_matrix(x[:, 3:9])
    x[:, 3:6], x[:, 6:9] = R[..., 0], R[..., 1]
    return x


def tiny_ffhnet(seed=0) -> FFHNet:
    torch.manual_seed(seed)
    return FFHNet(FFHNetConfig(width=32, num_bps=K)).eval()


def test_published_defaults():
    c = FFHNetConfig()
    assert (c.w_kl, c.w_translation, c.w_rotation, c.w_joints, c.latent_dim, c.width) == (5e-3, 100, 1, 10, 5, 512)
    e = FFHNetEvaluatorConfig()
    assert (e.num_blocks, e.dropout) == (3, 0.3)
    with pytest.raises(ValueError, match="w_kl"):
        FFHNetConfig(w_kl=-1)


def test_shapes_and_sampling():
    m = tiny_ffhnet()
    x, bps = grasps(4), torch.rand(4, K)
    x_hat, mu, logvar = m(x, bps, torch.Generator().manual_seed(0))
    assert x_hat.shape == (4, 25) and mu.shape == logvar.shape == (4, 5)
    s = m.sample(torch.rand(2, K), 3, torch.Generator().manual_seed(1))
    assert s.shape == (6, 25)
    R = rot6d_to_matrix(s[:, 3:9])
    torch.testing.assert_close(torch.cat([R[..., 0], R[..., 1]], -1), s[:, 3:9])  # orthonormal rot6d


def test_sampling_is_deterministic():
    m = tiny_ffhnet()
    bps = torch.rand(2, K)
    a = m.sample(bps, 3, torch.Generator().manual_seed(1))
    assert torch.equal(a, m.sample(bps, 3, torch.Generator().manual_seed(1)))
    assert not torch.equal(a, m.sample(bps, 3, torch.Generator().manual_seed(2)))


def test_loss_terms_weighted_as_published():
    m = tiny_ffhnet()
    x, bps = grasps(6, 1), torch.rand(6, K)
    total, terms = m.loss(x, bps, torch.Generator().manual_seed(0))
    expected = 5e-3 * terms["kl"] + 100 * terms["translation"] + 1 * terms["rotation"] + 10 * terms["joints"]
    torch.testing.assert_close(total, expected)
    # Each term by hand, from the same forward pass.
    x_hat, mu, logvar = m(x, bps, torch.Generator().manual_seed(0))
    torch.testing.assert_close(terms["translation"], (((x_hat[:, :3] - x[:, :3]) * 0.2) ** 2).sum(1).mean())
    torch.testing.assert_close(terms["joints"], ((x_hat[:, 9:] - x[:, 9:]) ** 2).sum(1).mean())
    torch.testing.assert_close(terms["kl"], (0.5 * (mu**2 + logvar.exp() - 1 - logvar).sum(1)).mean())
    Rh, R = rot6d_to_matrix(x_hat[:, 3:9]), rot6d_to_matrix(x[:, 3:9])
    torch.testing.assert_close(terms["rotation"], ((Rh - R) ** 2).sum((1, 2)).mean())


def test_evaluator_ignores_joints():
    torch.manual_seed(0)
    e = FFHNetEvaluator(FFHNetEvaluatorConfig(width=32, num_bps=K)).eval()
    x, bps = grasps(4), torch.rand(4, K)
    y = x.clone()
    y[:, 9:] += 1.0
    p = e.predict_proba(x, bps)
    assert p.shape == (4,) and ((p >= 0) & (p <= 1)).all()
    assert torch.equal(p, e.predict_proba(y, bps))

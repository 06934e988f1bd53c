"""DexEvaluator: frequency encoding dimensions and values, shapes, probabilities, gradient in x."""

from __future__ import annotations

import math

import pytest
import torch

from dexgrasp_system.models.dexevaluator import (
    DexEvaluator,
    DexEvaluatorConfig,
    encode_grasp,
    encoded_grasp_dim,
    frequency_encode,
)

K = 64



def tiny_evaluator(seed=0) -> DexEvaluator:
    torch.manual_seed(seed)
    return DexEvaluator(DexEvaluatorConfig(width=32, num_bps=K)).eval()


def test_frequency_encoding_dimensions():
    x = torch.randn(4, 25)
    assert frequency_encode(x[:, :3], 10).shape == (4, 63)
    assert frequency_encode(x[:, 3:9], 4).shape == (4, 54)
    assert frequency_encode(x[:, 9:], 0).shape == (4, 16)
    assert encoded_grasp_dim((10, 4, 0)) == 63 + 54 + 16 == encode_grasp(x, (10, 4, 0)).shape[1]


def test_frequency_encoding_values_match_the_formula():
    x = torch.tensor([[0.3, -1.2, 2.0]], dtype=torch.float64)
    e = frequency_encode(x, 3)[0]
    expected = [0.3, -1.2, 2.0]
    for j in range(3):
        expected += [math.sin(2**j * v) for v in (0.3, -1.2, 2.0)] + [math.cos(2**j * v) for v in (0.3, -1.2, 2.0)]
    torch.testing.assert_close(e, torch.tensor(expected, dtype=torch.float64))


def test_shapes_probabilities_and_batch_independence():
    m = tiny_evaluator()
    x, bps = torch.randn(5, 25), torch.rand(5, K)
    assert m(x, bps).shape == (5,)
    p = m.predict_proba(x, bps)
    assert ((p >= 0) & (p <= 1)).all()
    torch.testing.assert_close(m.predict_proba(x[:2], bps[:2]), p[:2])
    with pytest.raises(ValueError, match="bps must have shape"):
        m(x, bps[:, :10])
    with pytest.raises(ValueError, match="frequencies"):
        DexEvaluatorConfig(frequencies=(10, -1, 0))


def test_log_prob_gradient_matches_finite_differences():
    m = tiny_evaluator().double()
    x, bps = torch.randn(3, 25, dtype=torch.float64), torch.rand(3, K, dtype=torch.float64)
    g = m.log_prob_success_grad(x, bps)
    assert g.shape == (3, 25) and not x.requires_grad
    h, i = 1e-6, 4
    dx = torch.zeros_like(x)
    dx[:, i] = h
    logp = lambda z: torch.nn.functional.logsigmoid(m(z, bps))  # noqa: E731
    with torch.no_grad():
        fd = (logp(x + dx) - logp(x - dx)) / (2 * h)
    torch.testing.assert_close(g[:, i], fd, rtol=1e-5, atol=1e-7)


def test_one_cloud_row_broadcasts_and_equals_the_concatenated_linear_layer():
    """forward(x, bps (1, K)) == forward(x, bps repeated per grasp) == the textbook concat path."""
    torch.manual_seed(0)
    cfg = DexEvaluatorConfig(num_bps=64, width=32, num_blocks=1)
    m = DexEvaluator(cfg).eval()
    x, bps = torch.randn(7, 25), torch.rand(1, 64)
    with torch.no_grad():
        one = m(x, bps)
        rep = m(x, bps.expand(7, -1))
        h = m.fc_in(torch.cat([bps.expand(7, -1), encode_grasp(x, cfg.frequencies)], dim=-1))
        ref = m.head(m.blocks(h))[:, 0]
    torch.testing.assert_close(one, rep)
    torch.testing.assert_close(one, ref, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="bps must have shape"):
        m(x, torch.rand(3, 64))

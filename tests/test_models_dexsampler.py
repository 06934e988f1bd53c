"""DexSampler and its PointNet++ encoder: shapes, cached vs uncached condition, indexing, MACs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig, per_sample_macs
from dexgrasp_system.models.pointnet2 import PointNet2Config, ball_query, farthest_point_sample
from dexgrasp_system.perception.sampling import farthest_point_indices

K = 64
TINY = dict(width=32, num_blocks=2, num_heads=2, head_dim=8, num_bps=K, num_context_tokens=4)
TINY_PN2 = PointNet2Config(num_centroids=(16, 8), radii=(0.05, 0.1), group_size=(8, 8),
                           mlp1=(8,), mlp2=(16,), mlp_global=(32,))


def perturb_film(m: DexSampler) -> DexSampler:
    """FiLM starts as the identity (zero projections); give it weights to test."""
    for blk in m.res_blocks:
        torch.nn.init.normal_(blk.film_proj[1].weight, std=0.3)
    return m


def tiny_sampler(encoder="bps", seed=0, film=False) -> DexSampler:
    torch.manual_seed(seed)
    m = DexSampler(DexSamplerConfig(**TINY, encoder=encoder, pn2=TINY_PN2, film=film)).eval()
    return perturb_film(m) if film else m


def test_config_validation_names_the_value():
    with pytest.raises(ValueError, match="num_bps"):
        DexSamplerConfig(num_bps=100, num_context_tokens=8)
    with pytest.raises(ValueError, match="dropout"):
        DexSamplerConfig(dropout=1.5)
    with pytest.raises(ValueError, match="encoder"):
        DexSamplerConfig(encoder="mlp")
    p = DexSamplerConfig.paper()
    assert (p.width, p.num_blocks, p.num_heads, p.head_dim, p.dropout) == (512, 4, 8, 64, 0.1)


def test_the_null_condition_exists_only_when_trained_for_guidance():
    with pytest.raises(ValueError, match="cond_drop"):
        DexSamplerConfig(cond_drop=1.0)
    with pytest.raises(ValueError, match="encoder='bps'"):
        DexSamplerConfig(cond_drop=0.1, encoder="pn2")
    assert tiny_sampler().null_condition is None
    with pytest.raises(ValueError, match="cond-drop"):
        tiny_sampler().null_conditions(2)
    m = DexSampler(DexSamplerConfig(**TINY, cond_drop=0.1))
    assert m.null_condition.shape == (K,) and m.null_conditions(3).shape == (3, K)
    assert "null_condition" in dict(m.named_parameters())  # learned, saved with the weights


def test_shapes_and_cache_shapes():
    m = tiny_sampler()
    bps = torch.rand(3, K)
    cache = m.encode_condition(bps)
    assert cache.context.shape == (3, 4, 32) and len(cache.keys) == 2
    assert cache.keys[0].shape == (3, 2, 4, 8)
    eps = m.denoise(torch.randn(5, 25), torch.randint(0, 100, (5,)), cache, torch.tensor([0, 1, 2, 2, 0]))
    assert eps.shape == (5, 25)


@pytest.mark.parametrize("encoder,film", [("bps", False), ("bps", True), ("pn2", True)])
def test_cached_path_equals_uncached_and_forward(encoder, film):
    m = tiny_sampler(encoder, film=film)
    g = torch.Generator().manual_seed(1)
    bps = torch.rand(3, K, generator=g) if encoder == "bps" else torch.randn(3, 96, 3, generator=g) * 0.05
    idx = torch.tensor([0, 0, 1, 2, 2, 2, 1])
    x, t = torch.randn(7, 25, generator=g), torch.randint(0, 100, (7,), generator=g)
    with torch.no_grad():
        cached = m.denoise(x, t, m.encode_condition(bps), idx)
        assert torch.equal(cached, m(x, t, bps, idx))
        torch.testing.assert_close(cached, m.denoise_uncached(x, t, bps[idx]), rtol=0, atol=1e-6)
        assert torch.equal(m(x, t, bps[idx]), m.denoise_uncached(x, t, bps[idx]))


def test_film_starts_as_the_identity_and_then_carries_the_condition():
    plain = tiny_sampler()
    film = DexSampler(DexSamplerConfig(**TINY, film=True)).eval()
    missing, unexpected = film.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith(("global_condition.", "res_blocks.")) for k in missing)
    g = torch.Generator().manual_seed(2)
    bps, x, t = torch.rand(2, K, generator=g), torch.randn(6, 25, generator=g), torch.randint(0, 100, (6,))
    idx = torch.tensor([0, 1, 0, 1, 1, 0])
    with torch.no_grad():
        cache = film.encode_condition(bps)
        assert len(cache.film) == 2 and cache.film[0].shape == (2, 2 * TINY["width"])
        assert torch.equal(film.denoise(x, t, cache, idx), plain.denoise(x, t, plain.encode_condition(bps), idx))
        moved = perturb_film(film).denoise(x, t, film.encode_condition(bps), idx)
        assert not torch.allclose(moved, plain.denoise(x, t, plain.encode_condition(bps), idx), atol=1e-3)
        # the FiLM path alone tells the clouds apart: with the cross-attention values zeroed, the output still
        # depends on which cloud a grasp belongs to
        for blk in film.transformers:
            blk.cross_attn.to_v.weight.zero_()
        c = film.encode_condition(bps)
        assert not torch.allclose(film.denoise(x, t, c, idx), film.denoise(x, t, c, 1 - idx), atol=1e-4)
        for blk in plain.transformers:  # ... where without FiLM it cannot
            blk.cross_attn.to_v.weight.zero_()
        pc = plain.encode_condition(bps)
        assert torch.equal(plain.denoise(x, t, pc, idx), plain.denoise(x, t, pc, 1 - idx))


def test_many_grasps_per_cloud_index_the_right_cache():
    m = tiny_sampler()
    bps = torch.rand(3, K)
    x, t = torch.randn(200, 25), torch.full((200,), 40)
    idx = torch.arange(3).repeat_interleave(200)[torch.randperm(600)][:200]
    with torch.no_grad():
        eps = m.denoise(x, t, m.encode_condition(bps), idx)
        for c in range(3):
            sel = idx == c
            alone = m.denoise(x[sel], t[sel], m.encode_condition(bps[c:c + 1]), torch.zeros(int(sel.sum()),
                                                                                            dtype=torch.long))
            torch.testing.assert_close(eps[sel], alone, rtol=0, atol=1e-6)
        wrong = m.denoise(x, t, m.encode_condition(bps), (idx + 1) % 3)
    assert not torch.allclose(eps, wrong)


def test_bad_inputs_raise():
    m = tiny_sampler()
    cache = m.encode_condition(torch.rand(2, K))
    with pytest.raises(ValueError, match="cloud_index must lie"):
        m.denoise(torch.randn(2, 25), torch.zeros(2, dtype=torch.long), cache, torch.tensor([0, 2]))
    with pytest.raises(ValueError, match="BPS features"):
        m.encode_condition(torch.rand(2, K + 1))


def test_pointnet2_variant_shapes_and_fps():
    m = tiny_sampler("pn2")
    cloud = torch.randn(2, 96, 3) * 0.05
    cache = m.encode_condition(cloud)
    assert cache.context.shape == (2, 4, 32)
    eps = m.denoise(torch.randn(4, 25), torch.full((4,), 3), cache, torch.tensor([0, 1, 1, 0]))
    assert eps.shape == (4, 25)
    # FPS in torch follows the numpy reference rule (start at 0, ties to the lowest index).
    idx = farthest_point_sample(cloud.double(), 10)
    for b in range(2):
        np.testing.assert_array_equal(idx[b].numpy(), farthest_point_indices(cloud[b].numpy(), 10, 0))
    groups = ball_query(cloud, cloud[:, :5], 0.05, 8)
    assert groups.shape == (2, 5, 8)
    d = (cloud[0][groups[0]] - cloud[0, :5, None]).norm(dim=-1)
    assert (d <= 0.05 + 1e-6).all()


def test_report_per_sample_macs(capsys):
    """Measures (does not assert a budget) the per-grasp MACs of one denoiser step."""
    torch.set_num_threads(1)
    small = tiny_sampler()
    macs = per_sample_macs(small, torch.rand(1, K))
    # Linear layers of the per-sample path, counted by hand for the tiny config (D = 32, H*E = 16):
    D, inner = 32, 16
    per_block = 2 * D * D + D * inner + 2 * inner * inner + 2 * inner * inner + 2 * 2 * inner * inner \
        + 2 * inner * inner + inner * D
    by_hand = 25 * D + 2 * per_block + D * 25 + 2 * (2 * 4 * inner)  # + attention scores/values over T = 4
    assert macs == by_hand
    with capsys.disabled():
        print(f"\n[tiny sampler per-sample MACs: {macs}]")

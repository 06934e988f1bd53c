"""Checkpoints (safetensors + JSON, no pickle), and the common suite over every model family:
save/load round trip, output shapes, determinism in eval mode."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import MODEL_FAMILIES, load_checkpoint, save_checkpoint
from dexgrasp_system.models.completion import ShapeCompleter, ShapeCompleterConfig
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig
from dexgrasp_system.models.ffhnet import FFHNet, FFHNetConfig, FFHNetEvaluator, FFHNetEvaluatorConfig
from dexgrasp_system.models.pointnet2 import PointNet2Config
from dexgrasp_system.models.unidexgrasp import UniDexGrasp, UniDexGraspConfig

K = 64
PN2 = PointNet2Config(num_centroids=(16, 8), radii=(0.05, 0.1), group_size=(8, 8), mlp1=(8,), mlp2=(16,),
                      mlp_global=(32,))
SAMPLER = dict(width=32, num_blocks=2, num_heads=2, head_dim=8, num_bps=K, num_context_tokens=4)



def _inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(4, 25, generator=g)
    return x, torch.rand(4, K, generator=g), torch.randn(4, 96, 3, generator=g) * 0.05


def _run(model, seed=0):
    """One deterministic output per family, given the same inputs."""
    x, bps, cloud = _inputs(seed)
    with torch.no_grad():
        if isinstance(model, DexSampler):
            cond = bps if model.config.encoder == "bps" else cloud
            return model(x, torch.tensor([0, 10, 50, 99]), cond)
        if isinstance(model, FFHNet):
            return model.sample(bps[:2], 2, torch.Generator().manual_seed(3))
        if isinstance(model, UniDexGrasp):
            return model.sample(cloud[0], 4, torch.Generator().manual_seed(3))[0]
        if isinstance(model, ShapeCompleter):
            return model(bps)
        return model(x, bps)


MAKERS = {
    "dexsampler-bps": lambda: DexSampler(DexSamplerConfig(**SAMPLER)),
    "dexsampler-pn2": lambda: DexSampler(DexSamplerConfig(**SAMPLER, encoder="pn2", pn2=PN2)),
    "dexsampler-bps-film": lambda: _film_on(DexSampler(DexSamplerConfig(**SAMPLER, film=True))),
    "dexevaluator": lambda: DexEvaluator(DexEvaluatorConfig(width=32, num_bps=K)),
    "ffhnet": lambda: FFHNet(FFHNetConfig(width=32, num_bps=K)),
    "ffhnet_evaluator": lambda: FFHNetEvaluator(FFHNetEvaluatorConfig(width=32, num_bps=K)),
    "unidexgrasp": lambda: UniDexGrasp(UniDexGraspConfig(num_points=32, encoder_widths=(8, 16), ipdf_width=16,
                                                         ipdf_layers=1, grid_size=512, flow_width=16, flow_layers=2)),
    "completion": lambda: ShapeCompleter(ShapeCompleterConfig(num_bps=K, hidden=16, latent=8, decoder_hidden=16,
                                                              num_points=10)),
}
SHAPES = {"dexsampler-bps": (4, 25), "dexsampler-pn2": (4, 25), "dexsampler-bps-film": (4, 25),
          "dexevaluator": (4,), "ffhnet": (4, 25),
          "ffhnet_evaluator": (4,), "unidexgrasp": (4, 25), "completion": (4, 10, 3)}


def _film_on(m: DexSampler) -> DexSampler:
    """FiLM starts as the identity (zero projections); give it weights, so that they must round-trip."""
    for blk in m.res_blocks:
        torch.nn.init.normal_(blk.film_proj[1].weight, std=0.1)
    return m


def _make(name, seed=0):
    torch.manual_seed(seed)
    m = MAKERS[name]()
    for buf_name, buf in m.named_buffers():  # non-trivial BatchNorm statistics, so they must round-trip
        if buf_name.endswith("running_mean"):
            buf.uniform_(-0.1, 0.1)
        elif buf_name.endswith("running_var"):
            buf.uniform_(0.5, 1.5)
    return m.eval()


def _normalizer():
    return GraspNormalizer(np.full(16, -0.5), np.full(16, 1.5))


def test_every_family_is_covered():
    assert {m().family for m in MAKERS.values()} == set(MODEL_FAMILIES)


@pytest.mark.parametrize("name", list(MAKERS))
def test_common_round_trip_shapes_determinism(tmp_path, name):
    m = _make(name)
    out = _run(m)
    assert out.shape == SHAPES[name]
    assert torch.equal(out, _run(m))  # eval mode is deterministic
    bps = BpsBasis.make(num_points=K, seed=4)
    prov = {"command": "pytest", "git_commit": "abc", "dataset_hash": "h", "steps": 3, "metrics": {"loss": 0.5}}
    path = save_checkpoint(tmp_path / "ckpt", m, normalizer=_normalizer(), bps=bps, provenance=prov)
    assert path.suffix == ".safetensors" and path.with_suffix(".json").is_file()
    ck = load_checkpoint(path, family=m.family)
    assert not ck.model.training and ck.model.config == m.config and ck.provenance == prov
    assert torch.equal(_run(ck.model), out)
    assert torch.equal(ck.bps.b_OB, bps.b_OB)
    np.testing.assert_array_equal(ck.normalizer.q_lower, _normalizer().q_lower)
    assert load_checkpoint(path.with_suffix(".json")).model.family == m.family


def test_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        load_checkpoint(tmp_path / "nope.safetensors")
    path = save_checkpoint(tmp_path / "a", _make("dexevaluator"))
    path.with_suffix(".json").unlink()
    with pytest.raises(FileNotFoundError, match="a.json"):
        load_checkpoint(path)


def test_corrupt_and_truncated_weights(tmp_path):
    path = save_checkpoint(tmp_path / "c", _make("dexevaluator"))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="c.safetensors"):
        load_checkpoint(path)
    # A file that matches its recorded hash but is not safetensors at all.
    path.write_bytes(b"\x00garbage" * 10)
    sidecar = json.loads(path.with_suffix(".json").read_text())
    import hashlib
    sidecar["weights_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    path.with_suffix(".json").write_text(json.dumps(sidecar))
    with pytest.raises(ValueError, match="corrupt or truncated"):
        load_checkpoint(path)
    path.with_suffix(".json").write_text("{not json")
    with pytest.raises(ValueError, match="c.json"):
        load_checkpoint(path)


def test_config_weights_mismatch_and_wrong_family(tmp_path):
    path = save_checkpoint(tmp_path / "m", _make("dexevaluator"))
    with pytest.raises(ValueError, match="holds a 'dexevaluator' model, expected 'dexsampler'"):
        load_checkpoint(path, family="dexsampler")
    j = path.with_suffix(".json")
    sidecar = json.loads(j.read_text())
    sidecar["config"]["width"] = 16
    j.write_text(json.dumps(sidecar))
    with pytest.raises(ValueError, match="do not fit the config"):
        load_checkpoint(path)
    sidecar["config"]["width"] = -1
    j.write_text(json.dumps(sidecar))
    with pytest.raises(ValueError, match="width=-1"):
        load_checkpoint(path)
    sidecar["family"] = "gan"
    j.write_text(json.dumps(sidecar))
    with pytest.raises(ValueError, match="unknown model family 'gan'"):
        load_checkpoint(path)


def test_failed_save_leaves_the_old_checkpoint_intact(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "keep", _make("dexevaluator", seed=0))
    before = (path.read_bytes(), path.with_suffix(".json").read_bytes())
    with pytest.raises(TypeError):
        save_checkpoint(path, _make("dexevaluator", seed=1), provenance={"bad": object()})

    import safetensors.torch

    def broken(tensors, filename, metadata=None):
        with open(filename, "wb") as f:
            f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(safetensors.torch, "save_file", broken)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, _make("dexevaluator", seed=1))
    assert (path.read_bytes(), path.with_suffix(".json").read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.json", "keep.safetensors"]
    assert torch.equal(_run(load_checkpoint(path).model), _run(_make("dexevaluator", seed=0)))


def test_weights_hash_ties_the_pair(tmp_path):
    a = save_checkpoint(tmp_path / "a", _make("dexevaluator", seed=0))
    b = save_checkpoint(tmp_path / "b", _make("dexevaluator", seed=1))
    a.write_bytes(b.read_bytes())
    with pytest.raises(ValueError, match="do not match the hash"):
        load_checkpoint(a)


def test_float16_storage_halves_the_file_and_loads_back_within_half_precision(tmp_path):
    from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig

    torch.manual_seed(0)
    m = DexEvaluator(DexEvaluatorConfig(num_bps=64, width=32, num_blocks=1)).eval()
    full = save_checkpoint(tmp_path / "full", m)
    half = save_checkpoint(tmp_path / "half", m, weights_dtype="float16")
    assert half.stat().st_size < 0.6 * full.stat().st_size
    back = load_checkpoint(tmp_path / "half").model
    for (k, a), (_, b) in zip(m.state_dict().items(), back.state_dict().items(), strict=True):
        assert a.dtype == b.dtype, k  # float32 parameters again, int64 BatchNorm counters untouched
        if a.is_floating_point():
            torch.testing.assert_close(b, a.half().float(), rtol=0, atol=0)
        else:
            assert torch.equal(a, b)
    with pytest.raises(ValueError, match="weights_dtype"):
        save_checkpoint(tmp_path / "bad", m, weights_dtype="int8")


def test_a_save_killed_between_its_two_renames_still_loads_the_older_pair(tmp_path, monkeypatch):
    import os

    path = save_checkpoint(tmp_path / "ck", _make("dexevaluator", seed=0))
    real = os.replace
    calls = []

    def killed_after_the_weights(src, dst):
        calls.append(dst)
        real(src, dst)
        if str(dst).endswith(".safetensors"):
            raise KeyboardInterrupt  # stands in for SIGKILL between the weights and the sidecar

    monkeypatch.setattr(os, "replace", killed_after_the_weights)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, _make("dexevaluator", seed=1))
    monkeypatch.setattr(os, "replace", real)
    with pytest.warns(UserWarning, match="interrupted"):
        ck = load_checkpoint(path)  # new weights, old sidecar: the previous pair is used
    assert torch.equal(_run(ck.model), _run(_make("dexevaluator", seed=0)))
    # the next complete save makes the pair consistent again and leaves no backup behind
    save_checkpoint(path, _make("dexevaluator", seed=2))
    assert torch.equal(_run(load_checkpoint(path).model), _run(_make("dexevaluator", seed=2)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.json", "ck.safetensors"]

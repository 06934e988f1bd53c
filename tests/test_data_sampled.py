"""data.sampled: the planner's own grasps, labelled under strict, written next to the shards and offered by
the loader (and the evaluator's training) as the source `sampled`."""

import shutil
import warnings

import numpy as np
import pytest
import torch

from dexgrasp_system.data import sampled
from dexgrasp_system.data.loader import SAMPLED_CODE, GraspDataset
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import save_checkpoint
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

OBJECT = "train_sphere_0001"
K = 64


@pytest.fixture
def small_root(tmp_path):
    src = default_root() / "shards" / "train"
    dst = tmp_path / "data" / "shards" / "train"
    dst.mkdir(parents=True)
    for suffix in (".npz", ".npz.sha256"):
        shutil.copy(src / f"{OBJECT}{suffix}", dst / f"{OBJECT}{suffix}")
    return tmp_path / "data"


@pytest.fixture
def tiny_weights(tmp_path):
    torch.manual_seed(0)
    d = tmp_path / "weights"
    normalizer, bps = GraspNormalizer.from_kinematics(allegro_kinematics()), BpsBasis.make(K, 0.2, 0)
    sampler = DexSampler(DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8, ff_mult=1, num_bps=K,
                                          num_context_tokens=4))
    save_checkpoint(d / "dexs_bps", sampler, normalizer, bps)
    save_checkpoint(d / "dexevaluator", DexEvaluator(DexEvaluatorConfig(width=16, num_blocks=1, num_bps=K)),
                    normalizer, bps)
    return d


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_sampled_grasps_are_the_planners_in_M_with_their_strict_labels_and_resume(small_root, tiny_weights,
                                                                                   monkeypatch):
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.planning.planner import GraspPlanner
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    s = sampled.run_sampled(small_root, ("train",), "dexs-bps-ddim", tiny_weights, views=2, grasps=3, progress=False)
    assert (s["done"], s["grasps"], s["failed"]) == (1, 6, {})
    d = sampled.read_sampled(sampled.sampled_path(small_root, "train", OBJECT))
    assert d["grasps_M"].shape == (6, 25) and list(d["view"]) == [0, 0, 0, 1, 1, 1]
    # the same grasps again, by hand: plan on the loader's view, move to M, simulate
    ds = GraspDataset(small_root, ("train",), "strict")
    planner = GraspPlanner.from_pretrained(tiny_weights)
    p_OP, X_MO = ds.cloud(OBJECT, 1)
    g_M = transform_grasps(X_MO, planner.plan(p_OP, 3, "dexs-bps-ddim", seed=1).grasps_O)
    assert np.allclose(d["grasps_M"][3:], g_M, atol=1e-5)
    sim = GraspTrialSimulator(build_object(ds.object_grasps(OBJECT).spec), "strict").run(d["grasps_M"].astype(float))
    assert np.array_equal(d["strict"], sim.success)
    again = sampled.run_sampled(small_root, ("train",), "dexs-bps-ddim", tiny_weights, views=2, grasps=3,
                                progress=False)
    assert (again["skipped"], again["done"]) == (1, 0)  # up to date: kept
    redo = sampled.run_sampled(small_root, ("train",), "dexs-bps-ddim", tiny_weights, views=1, grasps=3,
                               progress=False)
    assert redo["done"] == 1  # other settings: redone
    # the same method name under another default guidance weight plans other grasps: redone too
    from dexgrasp_system.planning import methods
    monkeypatch.setitem(methods.GUIDANCE, "ddpms", methods.GUIDANCE.get("ddpms", 1.0) + 0.5)
    regu = sampled.run_sampled(small_root, ("train",), "dexs-bps-ddim", tiny_weights, views=1, grasps=3,
                               progress=False)
    assert regu["done"] == 1
    meta = sampled.read_sampled(sampled.sampled_path(small_root, "train", OBJECT))["meta"]
    assert meta["planning_defaults"]["guidance"] == methods.GUIDANCE
    # the loader: the shard's grasps, then the sampled ones with their own labels; strict only
    with_sampled = GraspDataset(small_root, ("train",), "strict", sources=("synthesised", "sampled"))
    plain = GraspDataset(small_root, ("train",), "strict", sources=("synthesised",))
    o = with_sampled.object_grasps(OBJECT)
    n0 = len(plain.object_grasps(OBJECT).grasps_M)
    d = sampled.read_sampled(sampled.sampled_path(small_root, "train", OBJECT))
    assert np.array_equal(o.grasps_M[n0:], d["grasps_M"]) and np.array_equal(o.labels[n0:], d["strict"])
    assert (o.source[n0:] == SAMPLED_CODE).all() and (o.parent[n0:] == -1).all()
    assert with_sampled.extra_files_sha256() and plain.extra_files_sha256() is None
    with pytest.raises(ValueError, match="under `strict` only"):
        GraspDataset(small_root, ("train",), "dexdiffuser", sources=("sampled",))


def test_bad_arguments_and_corrupt_files_are_named(small_root, tiny_weights, capsys):
    assert sampled.main(["--root", str(small_root), "--weights", str(tiny_weights), "--views", "0"]) == 2
    assert "--views 0" in capsys.readouterr().err
    assert sampled.main(["--root", str(small_root), "--weights", str(tiny_weights), "--method", "nope"]) == 2
    assert "unknown method" in capsys.readouterr().err
    path = sampled.sampled_path(small_root, "train", OBJECT)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=path.name):
        sampled.read_sampled(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = sampled.run_sampled(small_root, ("train",), "dexs-bps-ddim", tiny_weights, views=1, grasps=2,
                                progress=False)
    assert s["done"] == 1  # the corrupt file was redone


class _TwoSourceViews:
    """A view source with one object, 2 views, 3 shard grasps and 2 sampled ones (no rendering)."""

    def __init__(self):
        from types import SimpleNamespace

        rng = np.random.default_rng(0)
        self.g = rng.normal(size=(5, 25)).astype(np.float32)
        self.g[:, 3:9] = [1, 0, 0, 0, 1, 0]  # a valid 6D rotation
        self.obj = SimpleNamespace(labels=np.array([1, 0, 0, 1, 0], bool), source=np.array([0, 0, 1, SAMPLED_CODE,
                                   SAMPLED_CODE], np.uint8), X_MC=[None, None])
        self.clouds = {v: rng.normal(scale=0.05, size=(256, 3)).astype(np.float32) for v in range(2)}

    def object_grasps(self, o):
        return self.obj

    def cloud(self, o, v):
        return self.clouds[v], None

    def grasps_in_O(self, o, v):
        return self.g


def test_sampled_repeat_lists_the_planners_grasps_k_times_in_the_training_table_only():
    from dexgrasp_system.train.config import TrainConfig
    from dexgrasp_system.train.data import build_table

    src, bps = _TwoSourceViews(), BpsBasis.make(K, 0.2, 0)
    normalizer = GraspNormalizer.from_kinematics(allegro_kinematics())
    once = build_table(src, ["o"], bps, normalizer, positives_only=False)
    thrice = build_table(src, ["o"], bps, normalizer, positives_only=False, sampled_repeat=3)
    assert len(once) == 2 * 5 and len(thrice) == 2 * (3 + 3 * 2)
    # per view: the shard's three grasps once, then each sampled grasp three times, with its own label
    x1, x3 = once.x[:5], thrice.x[:9]
    assert torch.equal(x3[:3], x1[:3])
    assert torch.equal(x3[3:6], x1[3:4].expand(3, -1)) and torch.equal(x3[6:9], x1[4:5].expand(3, -1))
    assert thrice.label[:9].tolist() == [1, 0, 0, 1, 1, 1, 0, 0, 0]
    assert (thrice.view_row[:9] == 0).all() and (thrice.view_row[9:] == 1).all()
    with pytest.raises(ValueError, match="sampled_repeat"):
        build_table(src, ["o"], bps, normalizer, positives_only=False, sampled_repeat=0)
    with pytest.raises(ValueError, match="for the evaluators"):
        TrainConfig(model="sampler", sampled_repeat=4)
    assert TrainConfig(model="evaluator", sampled_repeat=4).sampled_repeat == 4

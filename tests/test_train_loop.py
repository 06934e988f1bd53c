"""Training loop on a tiny in-memory dataset: learning, checkpoints + provenance, resume, split, errors."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest
import torch

from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import load_checkpoint
from dexgrasp_system.models.dexevaluator import DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSamplerConfig
from dexgrasp_system.models.ffhnet import FFHNetConfig, FFHNetEvaluatorConfig
from dexgrasp_system.models.pointnet2 import PointNet2Config
from dexgrasp_system.models.unidexgrasp import UniDexGraspConfig
from dexgrasp_system.train.__main__ import main
from dexgrasp_system.train.config import TrainConfig
from dexgrasp_system.train.data import split_objects
from dexgrasp_system.train.loops import build_model, evaluate, make_tables, train
from dexgrasp_system.train.synthetic import SyntheticViews

K = 64  # tiny BPS basis
TINY = {
    "sampler": DexSamplerConfig(width=32, num_blocks=1, num_heads=2, head_dim=16, num_bps=K, dropout=0.0),
    "sampler-pn2": DexSamplerConfig(width=32, num_blocks=1, num_heads=2, head_dim=16, encoder="pn2", dropout=0.0,
                                    pn2=PointNet2Config(num_centroids=(32, 16), group_size=(8, 8), mlp1=(16,),
                                                        mlp2=(16,), mlp_global=(32,))),
    "evaluator": DexEvaluatorConfig(width=32, num_blocks=1, num_bps=K, dropout=0.0),
    "ffhnet": FFHNetConfig(width=32, num_blocks=1, num_bps=K),
    "ffhnet-evaluator": FFHNetEvaluatorConfig(width=32, num_blocks=1, num_bps=K, dropout=0.0),
    "unidexgrasp": UniDexGraspConfig(num_points=32, encoder_widths=(8, 16), ipdf_width=16, ipdf_layers=1,
                                     ipdf_negatives=16, grid_size=512, flow_width=16, flow_layers=2,
                                     contact_local=(8,), contact_global=(8,), contact_head=(8,),
                                     contact_hand_points=64),
}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def normalizer():
    return GraspNormalizer.from_kinematics(allegro_kinematics())


@pytest.fixture(scope="module")
def source(normalizer):
    return SyntheticViews(normalizer, num_objects=4, num_views=2, num_grasps=8, seed=0)


def cfg(tmp_path, model="sampler", **kw) -> TrainConfig:
    base = dict(model=model, out=tmp_path / "weights", runs=tmp_path / "runs", steps=3, batch_size=8, lr=1e-3,
                bps_points=K, val_every=2, save_every=100, progress=False, tensorboard=False)
    return TrainConfig(**{**base, **kw})


@pytest.mark.parametrize("model", list(TINY))
def test_every_kind_trains_and_round_trips(tmp_path, source, model):
    c = cfg(tmp_path, model, tensorboard=True)
    r = train(c, source=source, model_config=TINY[model], command="test")
    assert r.steps == 3 and len(r.losses) == 3 and all(np.isfinite(r.losses))
    ck = load_checkpoint(r.checkpoint)
    assert ck.bps is not None and ck.bps.num_points == K and ck.normalizer is not None
    p = ck.provenance
    assert p["steps"] == 3 and p["command"] == "test" and p["dataset_hash"] == "synthetic" and p["git_commit"]
    assert p["metrics"]["train_loss"] is not None and "val_loss" in p["metrics"]
    if model.endswith("evaluator"):
        assert {"val_accuracy", "val_recall_pos", "val_recall_neg"} <= set(p["metrics"])
    assert c.save_dtype == "float16"  # the default: weights stored at half precision, loaded back as float32
    for (k, a), (_, b) in zip(r.model.state_dict().items(), ck.model.state_dict().items(), strict=True):
        assert torch.equal(a.half().to(a.dtype) if a.is_floating_point() else a, b), k
    assert any((tmp_path / "runs" / c.name).glob("events.out.tfevents.*"))  # TensorBoard scalars


@pytest.mark.parametrize("model", ["sampler", "evaluator", "ffhnet", "unidexgrasp"])
def test_loss_decreases_on_a_memorisable_batch(tmp_path, normalizer, model):
    one = SyntheticViews(normalizer, num_objects=1, num_views=1, num_grasps=8, positive_rate=0.5, seed=1)
    if model != "evaluator":  # generators see positives only: make every grasp one
        one.object_grasps("synthetic_000").labels[:] = True
    c = cfg(tmp_path, model, steps=150 if model == "sampler" else 40, batch_size=32, val_fraction=0.0, lr=3e-3,
            val_every=1000)
    torch.manual_seed(c.seed)  # as train() does: the same initial weights
    initial = build_model(c, TINY[model])
    r = train(c, source=one, model_config=TINY[model], command="test")
    table, _ = make_tables(c, one, BpsBasis.make(K, 0.2, 0), normalizer, progress=False)
    # The fixed-noise loss over the (repeated) batch, so the diffusion loss compares like with like.
    table.x, table.view_row, table.label = table.x.repeat(16, 1), table.view_row.repeat(16), table.label.repeat(16)
    before = evaluate(model, initial, table, seed=5, normalizer=normalizer)["val_loss"]
    after = evaluate(model, r.model, table, seed=5, normalizer=normalizer)["val_loss"]
    if model == "unidexgrasp":  # a sum of negative log densities: it falls by nats, not by a factor
        assert after < before - 5.0, (before, after)
    else:
        assert after < 0.85 * before, (before, after)


def test_resume_continues_the_step_count(tmp_path, source):
    r1 = train(cfg(tmp_path, "evaluator", steps=3), source=source, model_config=TINY["evaluator"], command="a")
    assert (tmp_path / "runs" / "dexevaluator" / "train_state.pt").is_file()
    r2 = train(cfg(tmp_path, "evaluator", steps=5, resume=True), source=source, command="b")
    assert r1.steps == 3 and r2.steps == 5 and len(r2.losses) == 2
    assert load_checkpoint(r2.checkpoint).provenance["steps"] == 5
    r3 = train(cfg(tmp_path, "evaluator", steps=5, resume=True), source=source, command="c")
    assert r3.steps == 5 and r3.losses == []  # already there: nothing to do


def test_resume_without_checkpoint_is_an_error(tmp_path, source):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(cfg(tmp_path, resume=True), source=source)


def test_split_is_by_object_and_seeded(tmp_path, source):
    names = [f"obj_{i:03d}" for i in range(37)]
    train_names, val_names = split_objects(names, 0.1, seed=3)
    assert not set(train_names) & set(val_names) and sorted(train_names + val_names) == names
    assert len(val_names) == 4 and split_objects(names, 0.1, seed=3) == (train_names, val_names)
    assert split_objects(names, 0.1, seed=4)[1] != val_names
    assert split_objects(["a", "b"], 0.1, 0)[1] != [] and split_objects(["a"], 0.5, 0) == (["a"], [])
    r = train(cfg(tmp_path, steps=1, val_fraction=0.3), source=source, model_config=TINY["sampler"])
    d = load_checkpoint(r.checkpoint).provenance["dataset"]
    assert d["train_objects"] + len(d["val_objects"]) == 4 and len(d["val_objects"]) == 1


def test_split_keeps_its_validation_objects_as_the_dataset_grows():
    # An object's side of the split depends on its own name and the seed: growing the dataset by 6 objects pushes
    # out of val exactly as many old ones as the new ones take of its places beyond the growth of the val count.
    names = [f"train_{f}_{i:04d}" for f in ("box", "mug", "blob", "goblet", "plane") for i in range(100)]
    added = [f"train_frustum_{i:04d}" for i in range(6)]
    entered = 0
    for seed in range(12):
        old_val = set(split_objects(names, 0.1, seed=seed)[1])
        train_names, val_names = split_objects(names + added, 0.1, seed=seed)
        new_val = set(val_names)
        assert len(old_val) == 50 and len(new_val) == 51 and not set(train_names) & new_val
        assert len(old_val - new_val) == max(0, len(new_val & set(added)) - (len(new_val) - len(old_val)))
        entered += len(new_val & set(added))
    assert entered > 0  # some seeds do put added objects into val, so the line above was exercised
    # nor does it depend on the order the names come in
    assert split_objects(list(reversed(names)), 0.1, seed=0) == split_objects(names, 0.1, seed=0)


def test_no_positives_is_a_clear_error(tmp_path, normalizer):
    neg = SyntheticViews(normalizer, num_objects=2, positive_rate=0.0)
    with pytest.raises(ValueError, match="no positive grasps under protocol 'strict'"):
        train(cfg(tmp_path, "sampler"), source=neg, model_config=TINY["sampler"])
    with pytest.warns(UserWarning, match="one class only"):  # evaluators may, with a warning
        train(cfg(tmp_path, "evaluator", steps=1), source=neg, model_config=TINY["evaluator"])


def test_empty_source_is_a_clear_error(tmp_path, normalizer):
    empty = SyntheticViews(normalizer, num_objects=2, num_grasps=0)
    with pytest.raises(ValueError, match="hold no grasps"):
        train(cfg(tmp_path), source=empty)


def test_cli_missing_and_empty_data_dirs(tmp_path, capsys):
    out = ["--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r"), "--steps", "1", "--no-progress"]
    assert main(["--model", "sampler", "--data", str(tmp_path / "nope"), *out]) == 1
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty" / "shards").mkdir(parents=True)
    assert main(["--model", "evaluator", "--data", str(tmp_path / "empty"), *out]) == 1
    assert "no valid shards" in capsys.readouterr().err
    assert main(["--model", "ffhnet", "--batch-size", "1", *out]) == 2  # BatchNorm needs >= 2
    assert "batch_size" in capsys.readouterr().err


def test_cli_trains_from_a_source(tmp_path, source, capsys):
    argv = ["--model", "evaluator", "--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r"), "--steps", "2",
            "--batch-size", "4", "--no-progress", "--no-tensorboard"]
    # The CLI builds full-size models; a K=4096 basis is fine on 4 x 2 clouds of 128 points.
    assert main(argv, source=source) == 0
    sidecar = json.loads((tmp_path / "w" / "dexevaluator.json").read_text())
    assert sidecar["provenance"]["command"].startswith("python -m dexgrasp_system.train --model evaluator")
    assert sidecar["provenance"]["steps"] == 2 and sidecar["config"]["num_bps"] == 4096


def test_view_grouped_batches_cover_every_item_once_per_epoch_from_few_views():
    from dexgrasp_system.train import ddp
    from dexgrasp_system.train.loops import ViewGroupedStream

    view_row = torch.repeat_interleave(torch.arange(10), torch.tensor([7, 3, 12, 9, 1, 16, 8, 8, 4, 12]))
    n, batch, views = len(view_row), 8, 2
    ranks = [ViewGroupedStream(view_row, batch, views, ddp.DistInfo(rank=r, world_size=2, local_rank=r), seed=3)
             for r in range(2)]
    seen = []
    for s in ranks:
        for b in s._epoch_batches():
            assert len(b) <= batch
            assert len(torch.unique(view_row[b])) <= views  # a batch spans at most `views` views
            seen += b.tolist()
    assert sorted(seen) == list(range(n))  # every item exactly once per epoch, over both ranks
    first = ranks[0].take(batch)
    assert ranks[0].epoch == 0 and len(first) > 0
    with pytest.raises(ValueError, match="deals batches of 8"):
        ranks[0].take(16)


def test_generators_never_learn_the_random_baseline_grasps_but_evaluators_see_them(tmp_path):
    from dexgrasp_system.data.generate import JobConfig, fake_synthesize, run_job
    from dexgrasp_system.data.negatives import JitterConfig
    from dexgrasp_system.data.shards import SOURCE_NAMES
    from dexgrasp_system.train.loops import load_source

    run_job(JobConfig(sets=("train",), max_objects=1, grasps_per_object=3, random_per_object=4, num_views=1,
                      num_workers=1, jitter=JitterConfig(num_per_grasp=1), out=tmp_path),
            fake_synthesize, command="test", progress=False)
    random_code = SOURCE_NAMES.index("random")
    gen = load_source(TrainConfig(model="sampler", data=tmp_path)).object_grasps(0)
    ev = load_source(TrainConfig(model="evaluator", data=tmp_path)).object_grasps(0)
    assert (ev.source == random_code).sum() == 4
    assert not (gen.source == random_code).any() and len(gen.source) == len(ev.source) - 4


def test_cosine_lr_is_a_function_of_the_step():
    c = TrainConfig(model="sampler", steps=100, lr=1e-3, lr_schedule="cosine")
    assert c.lr_at(0) == pytest.approx(1e-3) and c.lr_at(50) == pytest.approx(5e-4)
    assert c.lr_at(100) == pytest.approx(0.0, abs=1e-12) and c.lr_at(250) == pytest.approx(0.0, abs=1e-12)
    assert c.lr_at(25) == pytest.approx(1e-3 * 0.5 * (1 + np.cos(np.pi / 4)))
    assert TrainConfig(model="sampler", lr=2e-3).lr_at(77) == 2e-3  # constant by default
    assert TrainConfig(model="evaluator").uses_plateau and not TrainConfig(model="sampler").uses_plateau
    for bad in (dict(lr_schedule="linear"), dict(dropout=1.0), dict(dropout=-0.1)):
        with pytest.raises(ValueError):
            TrainConfig(model="sampler", **bad)


def test_cosine_run_records_its_schedules_and_resumes_on_the_same_curve(tmp_path, source):
    r1 = train(cfg(tmp_path, steps=4, lr_schedule="cosine"), source=source, model_config=TINY["sampler"])
    prov = load_checkpoint(r1.checkpoint).provenance
    assert prov["lr_schedule"] == "cosine" and prov["diffusion"]["beta_end"] == pytest.approx(1e-2)
    assert prov["diffusion"]["num_train_timesteps"] == 100
    c8 = cfg(tmp_path, steps=8, lr_schedule="cosine", resume=True)
    r2 = train(c8, source=source)
    # the last step ran at the lr of step 7 of an 8-step cosine, exactly as an uninterrupted run would
    assert r2.metrics["lr"] == pytest.approx(c8.lr_at(7))


def test_dropout_override_reaches_the_model_config():
    from dexgrasp_system.train.config import default_model_config

    assert default_model_config(TrainConfig(model="sampler")).dropout == DexSamplerConfig().dropout
    assert default_model_config(TrainConfig(model="sampler", dropout=0.0)).dropout == 0.0
    assert default_model_config(TrainConfig(model="evaluator", dropout=0.3)).dropout == 0.3
    assert default_model_config(TrainConfig(model="ffhnet", dropout=0.2)).dropout == 0.2


def test_width_and_blocks_size_the_sampler_only():
    from dexgrasp_system.train.__main__ import configs, parse_args
    from dexgrasp_system.train.config import default_model_config

    mc = default_model_config(TrainConfig(model="sampler", width=512, num_blocks=4))
    assert (mc.width, mc.num_blocks) == (512, 4)
    assert mc.num_heads == DexSamplerConfig().num_heads  # the rest stays the compact default
    paper = default_model_config(TrainConfig(model="sampler", paper_size=True, num_blocks=2))
    assert (paper.width, paper.num_blocks) == (DexSamplerConfig.paper().width, 2)
    with pytest.raises(ValueError, match="only the samplers"):
        TrainConfig(model="evaluator", width=512)
    with pytest.raises(ValueError, match="must be > 0"):
        TrainConfig(model="sampler", num_blocks=0)
    # `--model all --width 512` sizes the samplers and leaves the other models alone
    runs = configs(parse_args(["--model", "all", "--width", "384"]))
    by_kind = _first_stages(runs)
    assert by_kind["sampler"].width == 384 and by_kind["evaluator"].width is None
    # the recipe's fine-tune stage takes its first stage's architecture, so it gives none of its own
    assert [c.width for c in runs if c.model == "sampler"] == [384, None]


def _first_stages(runs) -> dict:
    """{kind: its first run}: a two-stage recipe's first stage, where the architecture is chosen."""
    out = {}
    for c in runs:
        out.setdefault(c.model, c)
    return out


def test_film_conditions_the_samplers_only_from_the_recipe_or_the_command_line(tmp_path):
    from dexgrasp_system.train.__main__ import configs, parse_args
    from dexgrasp_system.train.config import default_model_config

    by_kind = _first_stages(configs(parse_args(["--model", "all"])))
    assert by_kind["sampler"].film is True  # recipe.yaml's DexS-BPS
    assert by_kind["sampler-pn2"].film is True  # recipe.yaml gives DexS-PN2 the same recipe
    assert by_kind["evaluator"].film is False
    assert default_model_config(by_kind["sampler"]).film is True
    assert default_model_config(TrainConfig(model="sampler")).film is False  # the model config's own default
    no = configs(parse_args(["--model", "sampler", "--no-film"]))
    assert [c.film for c in no] == [False, False]
    # an explicit --film sizes the recipe's first stage; its fine-tune stage takes that architecture
    assert [c.film for c in configs(parse_args(["--model", "sampler", "--film"]))] == [True, False]
    # a fine-tune takes its checkpoint's architecture: the recipe's film yields, an explicit --film is refused
    tuned = configs(parse_args(["--model", "sampler", "--init-from", str(tmp_path / "x.safetensors")]))[0]
    assert tuned.film is False
    with pytest.raises(ValueError, match="--film"):
        configs(parse_args(["--model", "sampler", "--film", "--init-from", str(tmp_path / "x.safetensors")]))
    with pytest.raises(ValueError, match="only the samplers"):
        TrainConfig(model="evaluator", film=True)


def test_recipe_gives_the_sampler_its_schedule_and_rejects_unknown_keys(tmp_path, monkeypatch):
    import dexgrasp_system.train.__main__ as cli

    r = cli.recipe("sampler")
    assert r["lr_schedule"] == "cosine" and r["dropout"] == 0.0 and r["steps"] > 0
    assert cli.recipe("evaluator")["lr_schedule"] is None
    bad = tmp_path / "recipe.yaml"
    bad.write_text("sampler: {steps: 10, lr: 1.0e-3, warmup: 5}\n")
    monkeypatch.setattr(cli, "RECIPE", bad)
    with pytest.raises(ValueError, match="sampler"):
        cli.recipe("sampler")


def test_cond_drop_comes_from_the_recipe_for_a_fresh_sampler_and_the_command_line_for_a_fine_tune(tmp_path,
                                                                                                    monkeypatch):
    import dexgrasp_system.train.__main__ as cli

    runs = cli.configs(cli.parse_args(["--model", "all"]))
    base, tuned = [c for c in runs if c.model == "sampler"]  # the recipe's two stages: the null comes second
    assert base.cond_drop is None and tuned.cond_drop == cli.recipe("sampler")["finetune"]["cond_drop"] > 0
    by_kind = _first_stages(runs)
    assert by_kind["sampler-pn2"].cond_drop is None  # no null condition for the PointNet++ encoder
    assert all(by_kind[k].cond_drop is None for k in by_kind if k not in ("sampler", "sampler-pn2"))
    assert [c.cond_drop for c in cli.configs(cli.parse_args(["--model", "sampler", "--cond-drop", "0.3"]))] == [0.3,
                                                                                                          0.3]
    init = ["--init-from", str(tmp_path / "x.safetensors")]
    assert cli.configs(cli.parse_args(["--model", "sampler", *init]))[0].cond_drop is None  # keeps its own
    assert cli.configs(cli.parse_args(["--model", "sampler", *init, "--cond-drop", "0.1"]))[0].cond_drop == 0.1
    none = tmp_path / "recipe.yaml"
    none.write_text("sampler: {steps: 10, lr: 1.0e-3}\n")
    monkeypatch.setattr(cli, "RECIPE", none)
    assert cli.configs(cli.parse_args(["--model", "sampler"]))[0].cond_drop is None
    none.write_text("sampler: {steps: 10, lr: 1.0e-3, cond_drop: 1.0}\n")
    with pytest.raises(ValueError, match="cond_drop"):
        cli.configs(cli.parse_args(["--model", "sampler"]))


def test_views_per_batch_comes_from_the_recipe_or_the_command_line(tmp_path, monkeypatch):
    import dexgrasp_system.train.__main__ as cli

    runs = cli.configs(cli.parse_args(["--model", "all"]))
    # the sampler's two stages both draw grasps uniformly (recipe.yaml: null), as the shipped sampler was made
    assert [c.views_per_batch for c in runs if c.model == "sampler"] == [None, None]
    by_kind = _first_stages(runs)
    assert by_kind["sampler-pn2"].views_per_batch == 4  # no recipe entry: the kind's own (registry)
    assert by_kind["evaluator"].views_per_batch is None  # uniform grasps
    assert [c.views_per_batch for c in cli.configs(cli.parse_args(["--model", "sampler", "--views-per-batch", "8"]))
            ] == [8, 8]
    # a batch smaller than the recipe's views: one view per grasp; an explicit value is checked, not clipped
    staged = tmp_path / "staged.yaml"
    staged.write_text("sampler: {steps: 10, lr: 1.0e-3, finetune: {steps: 5, lr: 1.0e-4, views_per_batch: 32}}\n")
    monkeypatch.setattr(cli, "RECIPE", staged)
    assert cli.configs(cli.parse_args(["--model", "sampler"]))[1].views_per_batch == 32
    assert cli.configs(cli.parse_args(["--model", "sampler", "--batch-size", "4"]))[1].views_per_batch == 4
    with pytest.raises(ValueError, match="views_per_batch"):
        cli.configs(cli.parse_args(["--model", "sampler", "--batch-size", "4", "--views-per-batch", "5"]))
    with pytest.raises(ValueError, match="views_per_batch"):
        cli.configs(cli.parse_args(["--model", "sampler", "--views-per-batch", "0"]))
    uniform = tmp_path / "recipe.yaml"
    uniform.write_text("sampler: {steps: 10, lr: 1.0e-3, views_per_batch: null}\n")
    monkeypatch.setattr(cli, "RECIPE", uniform)
    assert cli.configs(cli.parse_args(["--model", "sampler"]))[0].views_per_batch is None


def test_fused_adam_takes_the_per_tensor_step():
    """The training loop's fused Adam (one kernel for every parameter) against torch's reference loop."""
    torch.manual_seed(0)
    a = torch.nn.Sequential(torch.nn.Linear(7, 5), torch.nn.SiLU(), torch.nn.Linear(5, 3))
    b, start = copy.deepcopy(a), copy.deepcopy(a)
    oa = torch.optim.Adam(a.parameters(), lr=1e-2, weight_decay=1e-3, fused=True)
    ob = torch.optim.Adam(b.parameters(), lr=1e-2, weight_decay=1e-3, foreach=False)
    for k in range(5):
        x = torch.randn(11, 7, generator=torch.Generator().manual_seed(k))
        for net, opt in ((a, oa), (b, ob)):
            opt.zero_grad()
            net(x).square().mean().backward()
            opt.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)
    assert all(not torch.equal(pa, p0) for pa, p0 in zip(a.parameters(), start.parameters(), strict=True))  # it stepped


def test_class_balance_weighs_positives_by_the_class_ratio(tmp_path, source):
    from dexgrasp_system.train.loops import LossModule, class_weight

    assert class_weight(torch.tensor([1.0, 0.0, 0.0, 0.0])) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="both classes"):
        class_weight(torch.zeros(5))
    # The weighted loss is the textbook one: -(w y log p + (1 - y) log(1 - p)), averaged.
    model = TINY["evaluator"]
    from dexgrasp_system.models.dexevaluator import DexEvaluator

    torch.manual_seed(0)
    net = DexEvaluator(model).eval()
    x, bps = torch.randn(6, 25), torch.rand(2, K)
    label = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    view_row = torch.tensor([0, 1, 0, 1, 0, 1])
    loss, _ = LossModule("evaluator", net, bps, None, pos_weight=2.0)(x, view_row, label)
    p = torch.sigmoid(net(x, bps[view_row]))
    manual = -(2.0 * label * torch.log(p) + (1 - label) * torch.log(1 - p)).mean()
    assert loss.item() == pytest.approx(manual.item(), rel=1e-5)
    # Training with it records the weight it used in the provenance.
    r = train(cfg(tmp_path, "evaluator", class_balance=True), source=source, model_config=TINY["evaluator"])
    w = load_checkpoint(r.checkpoint).provenance["class_balance"]["pos_weight"]
    assert w > 0 and np.isfinite(w)


def test_generator_sources_are_checked_and_never_the_random_baseline(tmp_path):
    with pytest.raises(ValueError, match="unknown"):
        cfg(tmp_path, generator_sources=("synthesised", "nope"))
    with pytest.raises(ValueError, match="random"):
        cfg(tmp_path, generator_sources=("synthesised", "random"))
    assert cfg(tmp_path, generator_sources=("synthesised", "sampled", "refined")).generator_sources[-1] == "refined"


def test_init_from_starts_at_step_0_from_the_checkpoints_weights_and_records_it(tmp_path, source):
    import hashlib

    first = train(cfg(tmp_path / "a", prediction="sample", steps=3), source=source, model_config=TINY["sampler"],
                  command="a")
    init = load_checkpoint(first.checkpoint)
    # lr so small that one step cannot move a weight: the fine-tune's first checkpoint is its init
    tuned = train(cfg(tmp_path / "b", prediction="sample", steps=1, lr=1e-30, init_from=first.checkpoint),
                  source=source, command="b")
    out = load_checkpoint(tuned.checkpoint)
    assert tuned.steps == 1 and out.provenance["steps"] == 1
    a, b = init.model.state_dict(), out.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    note = out.provenance["init_from"]
    assert note["steps"] == 3
    resumed = train(cfg(tmp_path / "b", prediction="sample", steps=2, lr=1e-30, resume=True), source=source)
    assert load_checkpoint(resumed.checkpoint).provenance["init_from"] == note  # kept across --resume
    assert note["weights_sha256"] == hashlib.sha256(first.checkpoint.read_bytes()).hexdigest()
    # a different noise target, an architecture override or --resume with it: refused before any work
    with pytest.raises(ValueError, match="diffusion"):
        train(cfg(tmp_path / "c", prediction="epsilon", init_from=first.checkpoint), source=source)
    # a checkpoint from before DiffusionConfig.sigma_data (the shipped ones) records no such field: its default
    sidecar = first.checkpoint.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    del meta["provenance"]["diffusion"]["sigma_data"]
    sidecar.write_text(json.dumps(meta))
    older = train(cfg(tmp_path / "d", prediction="sample", steps=1, lr=1e-30, init_from=first.checkpoint),
                  source=source, command="d")
    assert load_checkpoint(older.checkpoint).provenance["init_from"]["steps"] == 3
    meta["provenance"]["diffusion"]["sigma_data"] = 0.25  # ... but one trained under another is refused
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="diffusion"):
        train(cfg(tmp_path / "e", prediction="sample", init_from=first.checkpoint), source=source)
    with pytest.raises(ValueError, match="architecture"):
        cfg(tmp_path, width=64, init_from=first.checkpoint)
    with pytest.raises(ValueError, match="exclude"):
        cfg(tmp_path, resume=True, init_from=first.checkpoint)
    with pytest.raises(ValueError, match="expected"):  # another family's checkpoint
        train(cfg(tmp_path / "d", "evaluator", init_from=first.checkpoint), source=source)


def test_cli_passes_generator_sources_and_init_from(tmp_path):
    from dexgrasp_system.train.__main__ import configs, parse_args

    c, = configs(parse_args(["--model", "sampler", "--generator-sources", "synthesised,refined",
                             "--init-from", str(tmp_path / "x.safetensors")]))
    assert c.generator_sources == ("synthesised", "refined") and c.init_from == tmp_path / "x.safetensors"


def test_condition_dropout_trains_the_null_and_only_in_training(tmp_path, source, normalizer):
    from dexgrasp_system.train.loops import LossModule

    c = cfg(tmp_path, prediction="sample")
    model = build_model(c, dataclasses.replace(TINY["sampler"], cond_drop=0.5))
    table, _ = make_tables(c, source, BpsBasis.make(K, 0.2, 0), normalizer, progress=False)
    idx = torch.arange(16)
    lm = LossModule("sampler", model, table.bps, None, torch.Generator().manual_seed(0), c.diffusion)
    model.train()
    lm(table.x[idx], table.view_row[idx], table.label[idx])[0].backward()
    assert model.null_condition.grad is not None and model.null_condition.grad.abs().sum() > 0
    model.zero_grad(set_to_none=True)
    model.eval()  # validation: every view keeps its own condition
    lm(table.x[idx], table.view_row[idx], table.label[idx])[0].backward()
    assert model.null_condition.grad is None
    with pytest.raises(ValueError, match="cond_drop"):
        cfg(tmp_path, "evaluator", cond_drop=0.1)
    with pytest.raises(ValueError, match="cond_drop"):
        cfg(tmp_path, cond_drop=1.0)


def test_a_fine_tune_gains_the_null_keeps_every_weight_and_its_inits_validation_objects(tmp_path, source):
    from dexgrasp_system.train.__main__ import configs, parse_args

    first = train(cfg(tmp_path / "a", prediction="sample", steps=2, val_fraction=0.5), source=source,
                  model_config=TINY["sampler"])
    init = load_checkpoint(first.checkpoint)
    held = init.provenance["dataset"]["val_objects"]
    # a fine-tune run with another split seed: it still holds out what its init held out
    tuned = train(cfg(tmp_path / "b", prediction="sample", steps=1, lr=1e-30, init_from=first.checkpoint,
                      cond_drop=0.2, seed=11, val_fraction=0.5), source=source)
    out = load_checkpoint(tuned.checkpoint)
    assert split_objects(list(source.object_names), 0.5, 11)[1] != held  # the seed alone would draw others
    assert out.provenance["dataset"]["val_objects"] == held
    assert out.model.config.cond_drop == 0.2 and out.model.null_condition is not None
    a, b = init.model.state_dict(), out.model.state_dict()
    assert set(b) - set(a) == {"null_condition"} and all(torch.equal(a[k], b[k]) for k in a)
    resumed = train(cfg(tmp_path / "b", prediction="sample", steps=2, lr=1e-30, resume=True, seed=11,
                        val_fraction=0.5), source=source)
    assert load_checkpoint(resumed.checkpoint).provenance["dataset"]["val_objects"] == held
    c, = configs(parse_args(["--model", "sampler", "--cond-drop", "0.15", "--no-finetune"]))
    assert c.cond_drop == 0.15

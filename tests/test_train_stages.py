"""A recipe entry with a fine-tune stage (train/recipe.yaml `finetune`): the runs it gives, its checks, and the
two stages trained, resumed and restarted through the CLI."""

from __future__ import annotations

import json

import pytest
import torch

import dexgrasp_system.train.__main__ as cli
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand.kinematics import allegro_kinematics
from dexgrasp_system.models.checkpoint import load_checkpoint, sha256_file
from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR
from dexgrasp_system.train.synthetic import SyntheticViews


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def source():
    return SyntheticViews(GraspNormalizer.from_kinematics(allegro_kinematics()), num_objects=4, num_views=2,
                          num_grasps=8, seed=0)


def test_the_shipped_sampler_recipe_is_two_stages_and_the_command_line_can_take_one(tmp_path):
    r = cli.recipe("sampler")
    assert r["finetune"] is not None and r["finetune"]["finetune"] is None
    common = ["--model", "sampler", "--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r")]
    base, tuned = cli.configs(cli.parse_args(common))
    assert base.out == base.runs == tmp_path / "r" / cli.BASE_RUNS and base.init_from is None
    assert (base.steps, base.lr, base.film) == (r["steps"], r["lr"], r["film"])
    assert tuned.out == tmp_path / "w" and tuned.runs == tmp_path / "r"
    assert tuned.init_from == tmp_path / "r" / cli.BASE_RUNS / "dexs_bps.safetensors"
    ft = r["finetune"]
    assert (tuned.steps, tuned.lr, tuned.cond_drop, tuned.views_per_batch) == (ft["steps"], ft["lr"],
                                                                               ft["cond_drop"],
                                                                               ft["views_per_batch"])
    # what the fine-tune does not name is the first stage's: the schedule, the target, the dropout
    assert (tuned.lr_schedule, tuned.prediction, tuned.dropout) == (base.lr_schedule, base.prediction,
                                                                    base.dropout)
    # the command line's own steps and rate reach both stages
    assert [(c.steps, c.lr) for c in cli.configs(cli.parse_args([*common, "--steps", "7", "--lr", "0.5"]))] == [
        (7, 0.5), (7, 0.5)]
    only, = cli.configs(cli.parse_args([*common, "--no-finetune"]))
    assert only.out == tmp_path / "w" and only.steps == r["steps"] and only.cond_drop == r["cond_drop"]
    mine, = cli.configs(cli.parse_args([*common, "--init-from", str(tmp_path / "x.safetensors")]))
    assert mine.init_from == tmp_path / "x.safetensors" and mine.steps == r["steps"]
    # a kind without a fine-tune stage is one run, as before
    assert [c.model for c in cli.configs(cli.parse_args(["--model", "evaluator"]))] == ["evaluator"]


def test_the_recipes_fine_tune_is_the_run_that_made_the_shipped_sampler(tmp_path):
    """make train's fine-tune stage against the shipped sampler's own provenance (weights/dexs_bps.json): the same
    length, rate, null-condition rate, batches and positives, from a base of the first stage's length. (The shipped
    base came from an earlier first-stage recipe, so make train makes this fine-tune, not these exact weights.)"""
    shipped = json.loads((DEFAULT_WEIGHTS_DIR / "dexs_bps.json").read_text())
    made = shipped["provenance"]
    _, tuned = cli.configs(cli.parse_args(["--model", "sampler", "--out", str(tmp_path / "w"),
                                           "--runs", str(tmp_path / "r")]))
    assert (tuned.steps, tuned.lr, tuned.lr_schedule) == (made["steps"], made["lr"], made["lr_schedule"])
    assert (tuned.views_per_batch, tuned.batch_size) == (made["views_per_batch"], made["batch_size"])
    assert tuned.cond_drop == shipped["config"]["cond_drop"]
    assert list(tuned.generator_sources) == made["dataset"]["sources"]
    assert made["init_from"] is not None and made["init_from"]["steps"] == cli.recipe("sampler")["steps"]


def test_each_stage_learns_the_recipes_generator_sources_unless_the_command_line_names_them(tmp_path, monkeypatch):
    two = tmp_path / "recipe.yaml"
    two.write_text("sampler: {steps: 3, lr: 1.0e-3, finetune: {steps: 2, lr: 1.0e-4, generator_sources: [relaxed]}}\n")
    monkeypatch.setattr(cli, "RECIPE", two)
    common = ["--model", "sampler", "--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r")]
    base, tuned = cli.configs(cli.parse_args(common))
    assert base.generator_sources == cli.TrainConfig.generator_sources and tuned.generator_sources == ("relaxed",)
    both = cli.configs(cli.parse_args([*common, "--generator-sources", "synthesised,refined"]))
    assert [c.generator_sources for c in both] == [("synthesised", "refined")] * 2
    two.write_text("sampler: {steps: 3, lr: 1.0e-3, generator_sources: [relaxed], finetune: {steps: 2, lr: 1.0e-4}}\n")
    assert [c.generator_sources for c in cli.configs(cli.parse_args(common))] == [("relaxed",)] * 2  # inherited
    two.write_text("sampler: {steps: 3, lr: 1.0e-3, finetune: {steps: 2, lr: 1.0e-4, generator_sources: relaxed}}\n")
    with pytest.raises(ValueError, match="generator_sources"):
        cli.configs(cli.parse_args(common))
    two.write_text("sampler: {steps: 3, lr: 1.0e-3, finetune: {steps: 2, lr: 1.0e-4, generator_sources: [nope]}}\n")
    with pytest.raises(ValueError, match="nope"):
        cli.configs(cli.parse_args(common))


@pytest.mark.parametrize("entry, match", [
    ("{steps: 10, lr: 1.0e-3, finetune: {steps: 2, lr: 1.0e-4, film: true}}", "finetune"),
    ("{steps: 10, lr: 1.0e-3, finetune: {steps: 2}}", "finetune"),
    ("{steps: 10, lr: 1.0e-3, finetune: 3}", "finetune"),
    ("{steps: 10, lr: 1.0e-3, finetune: {steps: 2, lr: 1.0e-4, cond_drop: 1.0}}", "cond_drop"),
])
def test_a_bad_fine_tune_stage_is_refused(tmp_path, monkeypatch, entry, match):
    bad = tmp_path / "recipe.yaml"
    bad.write_text(f"sampler: {entry}\n")
    monkeypatch.setattr(cli, "RECIPE", bad)
    with pytest.raises(ValueError, match=match):
        cli.configs(cli.parse_args(["--model", "sampler"]))
    assert cli.main(["--model", "sampler", "--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "w").exists() and not (tmp_path / "r").exists()  # refused before anything is written


def test_two_stages_train_resume_and_restart_from_a_changed_first_stage(tmp_path, monkeypatch, source):
    two = tmp_path / "recipe.yaml"
    # the fine-tune at a vanishing rate: its weights are its first stage's, plus the null it gains
    two.write_text("sampler: {steps: 2, lr: 1.0e-3, prediction: sample,\n"
                   "          finetune: {steps: 2, lr: 1.0e-30, cond_drop: 0.2, views_per_batch: 2}}\n")
    monkeypatch.setattr(cli, "RECIPE", two)
    w, r = tmp_path / "w", tmp_path / "r"
    argv = ["--model", "sampler", "--out", str(w), "--runs", str(r), "--batch-size", "4", "--no-progress",
            "--no-tensorboard"]
    assert cli.main(argv, source=source) == 0
    base_w = r / cli.BASE_RUNS / "dexs_bps.safetensors"
    base, tuned = load_checkpoint(base_w), load_checkpoint(w / "dexs_bps")
    assert base.model.config.cond_drop == 0.0 and tuned.model.config.cond_drop == 0.2
    started = tuned.provenance["init_from"]
    assert started["weights_sha256"] == sha256_file(base_w) and started["steps"] == 2
    assert tuned.provenance["steps"] == 2 and tuned.provenance["views_per_batch"] == 2
    assert tuned.provenance["dataset"]["val_objects"] == base.provenance["dataset"]["val_objects"]
    a, b = base.model.state_dict(), tuned.model.state_dict()
    assert set(b) - set(a) == {"null_condition"} and all(torch.allclose(a[k], b[k]) for k in a)

    # --resume with both stages done: nothing is retrained, the fine-tune still names its first stage
    before = sha256_file(w / "dexs_bps.safetensors")
    assert cli.main([*argv, "--resume"], source=source) == 0
    assert sha256_file(w / "dexs_bps.safetensors") == before
    assert json.loads((w / "dexs_bps.json").read_text())["provenance"]["init_from"] == started

    # a first stage retrained (another seed): --resume starts the fine-tune again from the new weights
    assert cli.main([*argv, "--no-finetune", "--out", str(r / cli.BASE_RUNS), "--runs", str(r / cli.BASE_RUNS),
                     "--seed", "5"], source=source) == 0
    assert sha256_file(base_w) != started["weights_sha256"]
    assert cli.main([*argv, "--resume"], source=source) == 0
    again = json.loads((w / "dexs_bps.json").read_text())["provenance"]["init_from"]
    assert again["weights_sha256"] == sha256_file(base_w)


def test_resume_of_a_first_stage_that_never_saved_starts_it(tmp_path, monkeypatch, source):
    two = tmp_path / "recipe.yaml"
    two.write_text("sampler: {steps: 1, lr: 1.0e-3, finetune: {steps: 1, lr: 1.0e-4}}\n")
    monkeypatch.setattr(cli, "RECIPE", two)
    argv = ["--model", "sampler", "--out", str(tmp_path / "w"), "--runs", str(tmp_path / "r"), "--batch-size", "4",
            "--no-progress", "--no-tensorboard", "--resume"]
    assert cli.main(argv, source=source) == 0
    assert load_checkpoint(tmp_path / "w" / "dexs_bps").provenance["steps"] == 1

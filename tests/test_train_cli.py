"""The CLI on a real (tiny) dataset in the shard format: GraspDataset, rendering, manifest hash."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexgrasp_system.data.generate import view_poses
from dexgrasp_system.data.manifest import rebuild_manifest
from dexgrasp_system.data.negatives import random_grasps
from dexgrasp_system.data.relax import run_relax
from dexgrasp_system.data.shards import (
    ENERGY_NAMES,
    LABEL_PROTOCOLS,
    SOURCE_RANDOM,
    SOURCE_SYNTHESISED,
    Shard,
    shard_path,
    write_shard,
)
from dexgrasp_system.objects import build_object, object_set
from dexgrasp_system.train.__main__ import main

N = 6  # grasps per object, one view each


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    for spec in object_set("train")[:2]:
        obj = build_object(spec)
        nan6 = np.full((N, 6), np.nan)
        labels = {P: np.arange(N) % 2 == 0 for P in LABEL_PROTOCOLS}
        shard = Shard(spec.to_json(), view_poses(obj, 1, rng), random_grasps(obj.mesh, N, rng),
                      np.where(np.arange(N) % 4 < 2, SOURCE_SYNTHESISED, SOURCE_RANDOM).astype(np.uint8),
                      np.full(N, -1, np.int32), labels,
                      {P: nan6 for P in LABEL_PROTOCOLS}, {P: nan6 for P in LABEL_PROTOCOLS},
                      {P: np.zeros(N, np.uint8) for P in LABEL_PROTOCOLS}, np.zeros(N),
                      {e: np.zeros(N) for e in ENERGY_NAMES}, {"format_version": 1})
        write_shard(shard_path(tmp_path / "data", "train", spec.name), shard)
    rebuild_manifest(tmp_path / "data", command="test")
    run_relax(tmp_path / "data", sets=("train",), progress=False)  # as `make data` does, for make train's fine-tune
    return tmp_path


def test_a_sampler_without_its_relaxed_files_is_told_the_job_that_makes_them(root, capsys):
    import shutil

    from dexgrasp_system.data.relax import relaxed_path

    assert relaxed_path(root / "data", "train", object_set("train")[0].name).is_file()
    shutil.rmtree(relaxed_path(root / "data", "train", object_set("train")[0].name).parent)
    argv = ["--model", "sampler", "--data", str(root / "data"), "--out", str(root / "w"), "--runs", str(root / "r"),
            "--steps", "2", "--batch-size", "4", "--val-fraction", "0.5", "--no-progress"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "['relaxed']" in err and "python -m dexgrasp_system.data.relax" in err
    assert not (root / "w" / "dexs_bps.safetensors").exists()  # nothing written for the failed stage


def test_cli_trains_on_shards_and_records_the_dataset_hash(root):
    argv = ["--model", "evaluator", "--data", str(root / "data"), "--out", str(root / "w"), "--runs",
            str(root / "r"), "--steps", "2", "--batch-size", "4", "--val-fraction", "0.5", "--no-progress"]
    assert main(argv) == 0
    prov = json.loads((root / "w" / "dexevaluator.json").read_text())["provenance"]
    manifest = json.loads((root / "data" / "manifest.json").read_text())
    assert prov["dataset_hash"] == manifest["content_hash"] and prov["steps"] == 2
    assert prov["dataset"]["train_objects"] == 1 and len(prov["dataset"]["val_objects"]) == 1
    assert 0.0 <= prov["metrics"]["val_accuracy"] <= 1.0
    assert prov["dataset"]["root"] == str((root / "data").resolve())  # outside the repository: absolute


def test_provenance_paths_inside_the_repository_are_relative():
    from dexgrasp_system.paths import REPO_DIR, repo_relative

    assert repo_relative(REPO_DIR / "data" / "grasps") == "data/grasps"
    assert repo_relative("/nonexistent/elsewhere") == "/nonexistent/elsewhere"
    assert repo_relative("") == ""


def test_trained_checkpoints_load_into_the_planner(root):
    """What `make train` writes is exactly what GraspPlanner.from_pretrained reads (names, basis, normaliser)."""
    from dexgrasp_system.planning import GraspPlanner

    common = ["--data", str(root / "data"), "--out", str(root / "w"), "--runs", str(root / "r"), "--steps", "2",
              "--batch-size", "4", "--val-fraction", "0.5", "--no-progress"]
    assert main(["--model", "sampler", *common]) == 0
    assert main(["--model", "evaluator", *common]) == 0
    planner = GraspPlanner.from_pretrained(root / "w")
    cloud = np.random.default_rng(1).normal(scale=0.03, size=(512, 3)).astype(np.float32)
    result = planner.plan(cloud, num_grasps=4, method="dexs-bps-ddim", seed=0)
    assert result.grasps_O.shape == (4, 25) and np.isfinite(result.grasps_O).all()


def test_sigkill_at_a_random_moment_then_resume_loses_at_most_save_every_steps(root):
    """The robustness issue's kill test: SIGKILL a real training process at a random moment after its
    first checkpoint; the checkpoint on disk always loads, and --resume carries on from its step."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from dexgrasp_system.models.checkpoint import load_checkpoint

    save_every, steps = 5, 100000
    argv = [sys.executable, "-m", "dexgrasp_system.train", "--model", "evaluator", "--data", str(root / "data"),
            "--out", str(root / "w"), "--runs", str(root / "r"), "--batch-size", "4", "--val-fraction", "0.5",
            "--save-every", str(save_every), "--val-every", "1000", "--no-progress", "--no-tensorboard"]
    ck = root / "w" / "dexevaluator.json"
    proc = subprocess.Popen([*argv, "--steps", str(steps)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "DEXGRASP_CACHE": str(root / "cache")})
    try:
        deadline = time.monotonic() + 120
        while not ck.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert ck.exists(), "no checkpoint within 120 s"
        time.sleep(float(np.random.default_rng().uniform(0.0, 1.5)))  # a random moment, saves in flight
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = load_checkpoint(root / "w" / "dexevaluator").provenance["steps"]  # loads: never torn
    assert killed_at >= save_every and killed_at % save_every == 0
    target = killed_at + 3
    done = subprocess.run([*argv, "--steps", str(target), "--resume"], capture_output=True, text=True,
                          env={**os.environ, "DEXGRASP_CACHE": str(root / "cache")}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert load_checkpoint(root / "w" / "dexevaluator").provenance["steps"] == target


def test_the_completer_trains_from_the_cli_on_real_views_and_the_planner_loads_it(root):
    """`train --model completion` on rendered views and complete clouds of real shards; from_pretrained picks the
    checkpoint up as the planner's completer (it is optional: the folder plans without it too)."""
    from dexgrasp_system.models.completion import ShapeCompleter
    from dexgrasp_system.planning import GraspPlanner

    common = ["--data", str(root / "data"), "--out", str(root / "w"), "--runs", str(root / "r"), "--steps", "2",
              "--batch-size", "2", "--val-fraction", "0.5", "--no-progress"]
    assert main(["--model", "sampler", *common]) == 0
    assert main(["--model", "evaluator", *common]) == 0
    assert GraspPlanner.from_pretrained(root / "w").models["completer"] is None
    assert main(["--model", "completion", *common]) == 0
    prov = json.loads((root / "w" / "shape_completer.json").read_text())["provenance"]
    assert prov["steps"] == 2 and prov["dataset"]["train_views"] == 1 and prov["dataset"]["val_views"] == 1
    assert prov["metrics"]["val_chamfer_m"] > 0
    planner = GraspPlanner.from_pretrained(root / "w")
    assert isinstance(planner.models["completer"], ShapeCompleter)
    cloud = np.random.default_rng(1).normal(scale=0.03, size=(512, 3)).astype(np.float32)
    assert planner.plan(cloud, num_grasps=3, method="dexs-bps-cr-ddim", seed=0).grasps_O.shape == (3, 25)
    assert main(["--model", "completion", *common[:-1], "--resume", "--steps", "3"]) == 0
    assert json.loads((root / "w" / "shape_completer.json").read_text())["provenance"]["steps"] == 3


def test_the_evaluator_recipe_oversamples_the_planners_grasps_and_the_command_line_overrides_it(capsys):
    import yaml

    from dexgrasp_system.train.__main__ import RECIPE, configs, parse_args

    want = yaml.safe_load(RECIPE.read_text())["evaluator"].get("sampled_repeat", 1)
    by_kind = {c.model: c for c in configs(parse_args(["--model", "all"]))}
    assert by_kind["evaluator"].sampled_repeat == want
    assert all(c.sampled_repeat == 1 for k, c in by_kind.items() if k not in ("evaluator", "ffhnet-evaluator"))
    assert configs(parse_args(["--model", "evaluator", "--sampled-repeat", "1"]))[0].sampled_repeat == 1
    assert main(["--model", "evaluator", "--sampled-repeat", "0"]) == 2
    assert "sampled_repeat=0" in capsys.readouterr().err

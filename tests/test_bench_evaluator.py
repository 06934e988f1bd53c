"""bench evaluator (Table I) end to end on a tiny generated dataset with a train and a test split."""

from __future__ import annotations

import json

import pytest

from dexgrasp_system.bench import evaluator as bench_evaluator
from dexgrasp_system.data.generate import JobConfig, fake_synthesize, run_job
from dexgrasp_system.data.negatives import JitterConfig


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_dataset")
    cfg = JobConfig(sets=("train", "test"), max_objects=2, grasps_per_object=4, random_per_object=4, num_views=2,
                    num_workers=1, jitter=JitterConfig(num_per_grasp=1), out=out)
    run_job(cfg, fake_synthesize, command="test", progress=False)
    return out


def test_every_table_i_encoding_is_trained_and_scored_on_the_test_split(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "evaluator.json"
    report = bench_evaluator.run(json_path=out, steps=2, data=tiny_dataset)
    rows, shipped = report["rows"][:-1], report["rows"][-1]
    assert [r["encoding"] for r in rows] == ["none"] + [",".join(map(str, e)) for e in bench_evaluator.ENCODINGS[1:]]
    assert all(r["steps"] == 2 for r in rows)
    # Beside them, the shipped evaluator on the same pairs (its own training length).
    assert shipped["encoding"] == "shipped (10,4,0)" and shipped["steps"] > 2
    assert shipped["majority_rate"] == rows[0]["majority_rate"]  # the same test pairs
    for r in rows + [shipped]:  # DESIGN's row keys, rates as fractions
        assert 0.0 <= r["accuracy"] <= 1.0 and 0.5 <= r["majority_rate"] <= 1.0
        for k in ("recall_pos", "recall_neg", "balanced_accuracy", "auroc"):
            assert r[k] is None or 0.0 <= r[k] <= 1.0
        assert 0.0 <= r["ece"] <= 1.0
    assert json.loads(out.read_text())["suite"] == "evaluator"
    assert (tmp_path / "evaluator_reliability.png").stat().st_size > 0
    assert "test` objects" in out.with_suffix(".md").read_text()


def test_no_test_split_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    cfg = JobConfig(sets=("train",), max_objects=2, grasps_per_object=4, random_per_object=4, num_views=1,
                    num_workers=1, jitter=JitterConfig(num_per_grasp=1), out=tmp_path / "d")
    run_job(cfg, fake_synthesize, command="test", progress=False)
    with pytest.raises(ValueError, match=r"no valid shards for sets \[.test.\]"):
        bench_evaluator.run(json_path=tmp_path / "e.json", steps=1, data=tmp_path / "d")


def test_scoring_only_a_weights_folder_trains_nothing(tiny_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    report = bench_evaluator.run(json_path=tmp_path / "e.json", data=tiny_dataset, methods=("shipped",))
    assert [r["encoding"] for r in report["rows"]] == ["shipped (10,4,0)"]
    with pytest.raises(ValueError, match="only 'shipped'"):
        bench_evaluator.run(json_path=tmp_path / "e.json", data=tiny_dataset, methods=("10,4,0",))
    with pytest.raises(FileNotFoundError, match="no dexevaluator"):
        bench_evaluator.run(json_path=tmp_path / "e.json", data=tiny_dataset, methods=("shipped",),
                            weights=tmp_path)


def test_the_cli_scores_a_dataset_root_of_its_own(tiny_dataset, tmp_path, monkeypatch, capsys):
    """`bench evaluator --data R` scores R's `test` split, as the function does; a suite without a dataset refuses."""
    from dexgrasp_system.bench import __main__ as bench_main

    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "cli.json"
    assert bench_main.main(["evaluator", "--methods", "shipped", "--data", str(tiny_dataset), "--json", str(out)]) == 0
    by_cli = json.loads(out.read_text())["rows"]
    by_run = bench_evaluator.run(json_path=tmp_path / "run.json", data=tiny_dataset, methods=("shipped",))["rows"]
    assert [r["auroc"] for r in by_cli] == [r["auroc"] for r in by_run]
    assert by_cli[0]["majority_rate"] == by_run[0]["majority_rate"]
    with pytest.raises(SystemExit):
        bench_main.main(["trials", "--data", str(tiny_dataset)])
    assert "does not take data" in capsys.readouterr().err


def test_top1_success_is_whether_the_best_scored_grasp_of_each_view_holds():
    import numpy as np
    import torch

    from dexgrasp_system.train.data import FeatureTable

    label = torch.tensor([0, 1, 0, 1, 0, 0], dtype=torch.float32)
    view_row = torch.tensor([0, 0, 0, 1, 1, 1])
    table = FeatureTable(torch.zeros(2, 4), None, torch.zeros(6, 25), view_row, label, ["a"])
    prob = np.array([0.1, 0.9, 0.2, 0.3, 0.8, 0.1])  # view 0: the positive on top; view 1: a negative on top
    s = bench_evaluator.scores(prob, table)
    assert s["top1_success"] == pytest.approx(0.5) and s["mean_success"] == pytest.approx(2 / 6)
    assert s["auroc"] == pytest.approx(7 / 8)  # 8 (positive, negative) pairs, 7 ranked right
    # within a view: view 0 ranks its positive above both negatives (1), view 1 above one of two (1/2)
    assert s["auroc_in_view"] == pytest.approx((1 + 0.5) / 2)
    one_class = FeatureTable(torch.zeros(1, 4), None, torch.zeros(2, 25), torch.zeros(2, dtype=torch.long),
                             torch.zeros(2), ["a"])
    assert bench_evaluator.scores(np.array([0.2, 0.7]), one_class)["auroc_in_view"] is None


def test_top_fifth_success_is_what_the_best_scored_fifth_of_each_view_holds():
    import numpy as np
    import torch

    from dexgrasp_system.train.data import FeatureTable

    # view 0: 10 grasps, its best 2 by score are a positive and a negative (1/2); view 1: 3 grasps, ceil(3/5) = 1,
    # its best is a positive (1); view 2: 6 grasps, the best 2 are both negatives (0)
    label = torch.tensor([1, 0, 1, 1, 0, 0, 0, 0, 0, 1] + [0, 1, 0] + [1, 0, 0, 1, 0, 1], dtype=torch.float32)
    prob = np.array([0.9, 0.8, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.05] + [0.1, 0.6, 0.5] + [0.1, 0.9, 0.8, 0.2,
                                                                                                0.3, 0.4])
    view_row = torch.tensor([0] * 10 + [1] * 3 + [2] * 6)
    table = FeatureTable(torch.zeros(3, 4), None, torch.zeros(19, 25), view_row, label, ["a"])
    s = bench_evaluator.scores(prob, table)
    assert s["top_fifth_success"] == pytest.approx((0.5 + 1 + 0) / 3)
    assert s["top1_success"] == pytest.approx(2 / 3)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_planners_own_grasps_are_scored_and_get_their_reliability_diagram(tmp_path, monkeypatch):
    """A `test` object with a sampled file: the shipped row is scored on its grasps too; with 3 grasps a view
    the best fifth is the best one, and a random pick holds what the file's labels hold."""
    import shutil

    import numpy as np
    import torch

    from dexgrasp_system.data import sampled
    from dexgrasp_system.data.manifest import default_root
    from dexgrasp_system.grasp.representation import GraspNormalizer
    from dexgrasp_system.hand import allegro_kinematics
    from dexgrasp_system.models.bps import BpsBasis
    from dexgrasp_system.models.checkpoint import save_checkpoint
    from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
    from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

    monkeypatch.setenv("DEXGRASP_CACHE", str(tmp_path / "cache"))
    root, name = tmp_path / "data", "test_box_0000"
    (root / "shards" / "test").mkdir(parents=True)
    for suffix in (".npz", ".npz.sha256"):
        shutil.copy(default_root() / "shards" / "test" / f"{name}{suffix}", root / "shards" / "test")
    torch.manual_seed(0)
    w, k = tmp_path / "weights", 64
    normalizer, bps = GraspNormalizer.from_kinematics(allegro_kinematics()), BpsBasis.make(k, 0.2, 0)
    save_checkpoint(w / "dexs_bps", DexSampler(DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8,
                                                                ff_mult=1, num_bps=k, num_context_tokens=4)),
                    normalizer, bps)
    save_checkpoint(w / "dexevaluator", DexEvaluator(DexEvaluatorConfig(width=16, num_blocks=1, num_bps=k)),
                    normalizer, bps)
    sampled.run_sampled(root, ("test",), "dexs-bps-ddim", w, views=2, grasps=3, progress=False)
    labels = sampled.read_sampled(sampled.sampled_path(root, "test", name))["strict"]
    out = tmp_path / "e.json"
    rows = bench_evaluator.run(json_path=out, data=root, weights=w, methods=("shipped",))["rows"]
    on = {r["scored_on"]: r for r in rows}
    assert set(on) == {"dataset", "sampled"}
    s = on["sampled"]
    assert s["top_fifth_success"] == s["top1_success"] and s["mean_success"] == pytest.approx(np.mean(labels))
    assert (tmp_path / "e_reliability_sampled.png").stat().st_size > 0

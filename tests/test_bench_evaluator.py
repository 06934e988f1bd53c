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

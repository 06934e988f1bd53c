"""bench/checkpoint.py: a cut-off bench resumes from its finished batches; bench station reads them back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexgrasp_system.bench import station as bench_station
from dexgrasp_system.bench.checkpoint import BatchCheckpoint

CONFIG = {"methods": ("a", "b"), "objects": ("o",), "yaws": (0.0, 72.0), "weights": None}


def test_finished_batches_read_back_with_numpy_values_made_plain(tmp_path):
    p = tmp_path / "r.partial.jsonl"
    ck = BatchCheckpoint(p, CONFIG)
    assert ck.done() == {}
    ck.add(("a", "o"), [{"success": np.bool_(True), "ik_ms": np.float64(2.5), "g": np.arange(3)}])
    again = BatchCheckpoint(p, CONFIG)
    assert again.done() == {"a|o": [{"success": True, "ik_ms": 2.5, "g": [0, 1, 2]}]}
    assert not again.dropped_partial_line


def test_a_line_cut_off_mid_write_is_dropped_and_its_batch_runs_again(tmp_path):
    p = tmp_path / "r.partial.jsonl"
    ck = BatchCheckpoint(p, CONFIG)
    ck.add(("a", "o"), [{"success": False}])
    with p.open("a") as f:
        f.write('{"batch": "b|o", "rows": [{"succ')  # the machine stopped here
    again = BatchCheckpoint(p, CONFIG)
    assert again.dropped_partial_line and set(again.done()) == {"a|o"}
    again.add(("b", "o"), [{"success": True}])  # appends after a clean line, not onto the fragment
    assert set(BatchCheckpoint(p, CONFIG).done()) == {"a|o", "b|o"}


def test_a_checkpoint_of_other_settings_is_refused_and_kept(tmp_path):
    p = tmp_path / "r.partial.jsonl"
    BatchCheckpoint(p, CONFIG).add(("a", "o"), [{"success": True}])
    before = p.read_text()
    with pytest.raises(ValueError, match="other settings \\(yaws differ\\); delete it"):
        BatchCheckpoint(p, CONFIG | {"yaws": (0.0,)})
    assert p.read_text() == before


def test_a_damaged_line_before_the_end_or_a_foreign_file_is_an_error(tmp_path):
    p = tmp_path / "r.partial.jsonl"
    BatchCheckpoint(p, CONFIG).add(("a", "o"), [])
    lines = p.read_text().splitlines()
    p.write_text("\n".join([lines[0], "{broken", lines[1]]) + "\n")
    with pytest.raises(ValueError, match="line 2 is not JSON"):
        BatchCheckpoint(p, CONFIG)
    q = tmp_path / "notes.partial.jsonl"
    q.write_text("hello\n")
    with pytest.raises(ValueError, match="not a bench checkpoint"):
        BatchCheckpoint(q, CONFIG)


def test_bench_station_reports_from_a_checkpoint_without_rerunning_its_batches(tmp_path, monkeypatch):
    def no_trials(*a, **k):
        raise AssertionError("a finished batch ran again")

    monkeypatch.setattr(bench_station, "trial_batch", no_trials)
    jp = tmp_path / "s.json"
    ck = BatchCheckpoint(tmp_path / "s.partial.jsonl", {"methods": ("oracle",), "objects": ("cracker_box",),
                                                         "yaws": (0.0, 72.0), "weights": None})
    ck.add(("oracle", "cracker_box"), [
        {"method": "oracle", "object": "cracker_box", "yaw_deg": 72.0, "success": False,
         "failure_reason": "dropped: lost during the lift", "chosen_grasp_M": [0.0] * 25},
        {"method": "oracle", "object": "cracker_box", "yaw_deg": 0.0, "success": True, "failure_reason": "",
         "chosen_grasp_M": [0.1] * 25}])
    bench_station.run(methods=("oracle",), objects_per_set=1, yaws=2, json_path=jp, workers=1)
    summary = json.loads((tmp_path / "s_summary.json").read_text())["rows"][0]
    assert summary["cracker_box"] == 1 and summary["failures"] == "dropped 1"
    rows = json.loads(jp.read_text())["rows"]
    assert [r["yaw_deg"] for r in rows] == [0.0, 72.0]  # in yaw order, whatever order they finished in
    assert len(json.loads((tmp_path / "s_grasps.json").read_text())) == 2
    assert not (tmp_path / "s.partial.jsonl").exists()  # the report is whole: the checkpoint goes

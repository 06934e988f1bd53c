"""The view command and the benchmark report format."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexgrasp_system import view
from dexgrasp_system.bench.common import markdown_table, write_report
from dexgrasp_system.grasp import save_grasps


def test_view_writes_a_replay_with_simulated_outcomes(tmp_path, capsys):
    out = tmp_path / "view.html"
    assert view.main(["--object", "sugar_box", "--num-grasps", "2", "--views", "1", "--simulate", "dexdiffuser",
                      "--record", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 grasps" in text and "dexdiffuser:" in text and "held" in text
    assert out.stat().st_size > 100_000


def test_view_loads_grasp_files_and_rejects_wrong_frames(tmp_path):
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.sanity import heuristic_grasps

    g = heuristic_grasps(build_object(find_object("sugar_box")), 1, np.random.default_rng(0))
    save_grasps(tmp_path / "g_M.npz", g, frame="M")
    save_grasps(tmp_path / "g_O.npz", g, frame="O")
    assert view.main(["--object", "sugar_box", "--grasps", str(tmp_path / "g_M.npz"), "--views", "0",
                      "--record", str(tmp_path / "v.html")]) == 0
    with pytest.raises(SystemExit, match="frame M"):
        view.main(["--object", "sugar_box", "--grasps", str(tmp_path / "g_O.npz"), "--views", "0",
                   "--record", str(tmp_path / "v.html")])
    with pytest.raises(SystemExit) as e:  # a bad argument: exit 2 with one line, not a traceback
        view.main(["--object", "no_such_thing", "--record", str(tmp_path / "v.html")])
    assert e.value.code == 2


def test_bench_report_has_the_design_form(tmp_path):
    rows = [{"protocol": "strict", "object_family": "box", "trials_per_s_per_core": 5.5, "median_wall_s": 0.18,
             "sim_time_s": 2.3}]
    report = write_report("trials", rows, tmp_path / "t.json", notes="a note")
    on_disk = json.loads((tmp_path / "t.json").read_text())
    assert on_disk == report
    assert set(on_disk) == {"suite", "command", "git_commit", "machine", "rows"} and on_disk["rows"] == rows
    md = (tmp_path / "t.md").read_text()
    assert "| strict | box | 5.5 | 0.18 | 2.3 |" in md and "a note" in md
    assert markdown_table([]) == "(no rows)\n"



"""bench paired: runs of bench grasps compared object by object, against hand-computed references."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dexgrasp_system.bench import __main__ as bench_main
from dexgrasp_system.bench import paired
from dexgrasp_system.bench.checkpoint import BatchCheckpoint

INPUTS = {"objects": [], "views": 2, "grasps_per_view": 5}


def result(strict: list[bool], dexd: list[bool], pen_m: list[float]) -> dict:
    """One method's part of bench.grasps.evaluate_object's result for one object."""
    return {"success": {"strict": np.array(strict), "dexdiffuser": np.array(dexd)},
            "penetration_m": np.array(pen_m), "q": np.zeros((len(pen_m), 16)), "plan_ms": [1.0]}


def write_run(path, successes: dict[str, dict[tuple[str, str], int]], n: int = 10, inputs=INPUTS):
    """A per-object file where method m holds successes[m][(set, object)] of n grasps (both protocols)."""
    rows = [{"set": s, "object": o, "method": m, "num_grasps": n, "strict": k, "dexdiffuser": min(n, k + 1),
             "max_penetration_cm": 0.3} for m, by in successes.items() for (s, o), k in by.items()]
    return paired.write_objects(path, rows, inputs)


def test_object_rows_count_each_protocols_successes_and_average_the_penetration():
    per_object = [("test", "a", {"m": result([True, False, True], [True, True, True], [0.001, 0.002, 0.006]),
                                 "broken": {"error": "no weights"}})]
    rows = paired.object_rows(per_object, ("m", "broken", "absent"))
    assert rows == [{"set": "test", "object": "a", "method": "m", "num_grasps": 3, "strict": 2, "dexdiffuser": 3,
                     "max_penetration_cm": pytest.approx(0.3)}]  # (0.1 + 0.2 + 0.6) / 3 cm


def test_paired_differences_match_a_hand_computed_reference(tmp_path):
    base = {("test", "a"): 4, ("test", "b"): 6, ("egad_like", "c"): 1, ("ycb_like", "y"): 9}
    other = {("test", "a"): 6, ("test", "b"): 5, ("egad_like", "c"): 6, ("ycb_like", "y"): 2,
             ("test", "only_here"): 10}  # an object the baseline did not run is left out
    write_run(tmp_path / "a_objects.jsonl", {"base": base})
    write_run(tmp_path / "b_objects.jsonl", {"new": other})
    rows = paired.compare(paired._entries((str(tmp_path / "a_objects.jsonl"), str(tmp_path / "b_objects.jsonl"))))
    r = next(r for r in rows if r["set"] == "test+egad_like" and r["protocol"] == "strict")
    d = [2, -1, 5]  # a, b, c
    sd = math.sqrt(sum((x - 2) ** 2 for x in d) / 2)  # mean 2, sample sd 3
    assert (r["method"], r["baseline"], r["num_objects"], r["num_grasps"]) == ("new", "base", 3, 30)
    assert r["diff_grasps"] == 6 and r["diff_se_grasps"] == pytest.approx(sd * math.sqrt(3))
    assert r["success_rate"] == pytest.approx(17 / 30) and r["baseline_success_rate"] == pytest.approx(11 / 30)
    assert r["diff_points"] == pytest.approx(20.0)
    assert r["diff_se_points"] == pytest.approx(100 * sd * math.sqrt(3) / 30)
    assert (r["objects_up"], r["objects_down"]) == (2, 1)
    y = next(r for r in rows if r["set"] == "ycb_like" and r["protocol"] == "strict")
    assert y["diff_grasps"] == -7 and y["num_objects"] == 1 and math.isnan(y["diff_se_grasps"])
    dx = next(r for r in rows if r["set"] == "test+egad_like" and r["protocol"] == "dexdiffuser")
    assert dx["diff_grasps"] == (7 + 6 + 7) - (5 + 7 + 2)  # write_run's dexdiffuser successes are min(10, k + 1)


def test_the_same_method_in_two_runs_is_told_apart_by_its_file(tmp_path):
    by = {("test", "a"): 3, ("test", "b"): 4}
    write_run(tmp_path / "old_objects.jsonl", {"dexs-bps": by, "ffhnet": by})
    write_run(tmp_path / "new_objects.jsonl", {"dexs-bps": {k: v + 1 for k, v in by.items()}})
    entries = paired._entries((f"{tmp_path}/old_objects.jsonl#dexs-bps", f"{tmp_path}/new_objects.jsonl"))
    assert [label for label, _ in entries] == ["old:dexs-bps", "new:dexs-bps"]
    rows = paired.compare(entries)
    assert {r["diff_grasps"] for r in rows if r["protocol"] == "strict"} == {2}


def test_bad_runs_are_refused_with_the_reason(tmp_path):
    write_run(tmp_path / "a_objects.jsonl", {"m": {("test", "a"): 1}})
    write_run(tmp_path / "v_objects.jsonl", {"m": {("test", "a"): 1}}, inputs={"views": 10, "grasps_per_view": 5})
    (tmp_path / "junk_objects.jsonl").write_text('{"rows": []}\n')
    a = str(tmp_path / "a_objects.jsonl")
    with pytest.raises(ValueError, match="two or more methods"):
        paired._entries((a,))
    with pytest.raises(ValueError, match="has no method 'x'; it has m"):
        paired._entries((a, a + "#x"))
    with pytest.raises(ValueError, match="cannot be paired"):
        paired._entries((a, str(tmp_path / "v_objects.jsonl")))
    with pytest.raises(ValueError, match="not a per-object file"):
        paired._entries((a, str(tmp_path / "junk_objects.jsonl")))
    with pytest.raises(FileNotFoundError, match="no per-object file"):
        paired._entries((a, str(tmp_path / "missing.jsonl")))
    with pytest.raises(ValueError, match="not a bench grasps checkpoint"):
        paired.convert_partial(tmp_path / "junk_objects.jsonl", tmp_path / "out.jsonl")
    station = BatchCheckpoint(tmp_path / "station.partial.jsonl", {"methods": ["m"], "yaws": 5})  # another bench's
    station.add(("m", "a"), [{"success": True}])
    with pytest.raises(ValueError, match="not a bench grasps checkpoint"):
        paired.convert_partial(station.path, tmp_path / "out.jsonl")
    assert not (tmp_path / "out.jsonl").exists()
    write_run(tmp_path / "elsewhere_objects.jsonl", {"m2": {("test", "z"): 1}})
    with pytest.raises(ValueError, match="share no object with the baseline m"):
        paired.run(json_path=tmp_path / "p.json", runs=(a, str(tmp_path / "elsewhere_objects.jsonl")))


def test_cli_writes_the_report_markdown_and_plot_and_converts_a_kept_checkpoint(tmp_path, capsys):
    ck = BatchCheckpoint(tmp_path / "run.partial.jsonl", {"methods": ["m1", "m2"], "views": 2, "grasps_per_view": 5,
                                                          "objects": [["test", "a"], ["egad_like", "c"],
                                                                      ["test", "never"]], "weights": "w"})
    ck.add(("test", "a"), [{"m1": result([True] * 4 + [False] * 6, [True] * 10, [0.0] * 10),
                            "m2": result([True] * 7 + [False] * 3, [True] * 10, [0.0] * 10)}])
    ck.add(("egad_like", "c"), [{"m1": result([False] * 10, [False] * 10, [0.01] * 10),
                                 "m2": result([True] * 2 + [False] * 8, [True] * 10, [0.01] * 10)}])
    objs = tmp_path / "run_objects.jsonl"
    assert paired.main(["convert", str(ck.path), str(objs)]) == 0
    inputs, rows = paired.read_objects(objs)
    assert inputs["objects_missing"] == [["test", "never"]] and len(rows) == 4
    out = tmp_path / "p.json"
    assert bench_main.main(["paired", "--runs", f"{objs}#m1,{objs}#m2", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    r = next(r for r in report["rows"] if r["set"] == "test+egad_like" and r["protocol"] == "strict")
    assert report["suite"] == "paired" and (r["diff_grasps"], r["num_objects"]) == (5, 2)
    assert "m2 − m1: +5 of 20 grasps on 2 objects" in out.with_suffix(".md").read_text()
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert bench_main.main(["paired", "--json", str(out)]) == 1
    assert "needs --runs" in capsys.readouterr().err


def test_fidelity_reports_pair_on_their_objects_under_strict_only(tmp_path):
    from dexgrasp_system.bench.common import write_report

    def rows(method, held):
        per = [{"method": method, "object": o, "num_grasps": 40, "strict_success_rate": k / 40,
                "median_penetration_cm": 0.5} for o, k in held.items()]
        return per + [{"method": method, "object": "all", "num_grasps": 80,
                       "strict_success_rate": sum(held.values()) / 80}]

    fid = write_report("fidelity", rows("a", {"box": 10, "mug": 30}) + rows("b", {"box": 21, "mug": 28}),
                       tmp_path / "fid.json")
    assert fid["suite"] == "fidelity"
    out = paired.run(json_path=tmp_path / "p.json", runs=(f"{tmp_path}/fid.json#a", f"{tmp_path}/fid.json#b"))
    assert [(r["set"], r["protocol"]) for r in out["rows"]] == [("fidelity", "strict")]  # no dexdiffuser judging
    r = out["rows"][0]
    assert (r["diff_grasps"], r["num_objects"], r["num_grasps"]) == (9, 2, 80)  # box +11, mug -2 ("all" left out)
    assert r["diff_se_grasps"] == pytest.approx(math.sqrt(((11 - 4.5) ** 2 + (-2 - 4.5) ** 2) / 1) * math.sqrt(2))
    assert (tmp_path / "p.png").stat().st_size > 10_000
    write_run(tmp_path / "g_objects.jsonl", {"m": {("test", "box"): 1}})
    with pytest.raises(ValueError, match="cannot be paired"):  # a fidelity report and a grasps run: other clouds
        paired._entries((f"{tmp_path}/fid.json", str(tmp_path / "g_objects.jsonl")))
    write_report("station", [{"method": "m"}], tmp_path / "station.json")
    with pytest.raises(ValueError, match="not a bench fidelity report"):
        paired._entries((f"{tmp_path}/fid.json", str(tmp_path / "station.json")))

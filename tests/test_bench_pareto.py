"""bench/pareto.py: the quality-against-time front, its table and its timing, on hand-made cases."""

from __future__ import annotations

import types

import numpy as np
import pytest

from dexgrasp_system.bench import pareto


def test_the_front_keeps_exactly_the_undominated_points():
    pts = {"slow_best": (1000.0, 0.30), "fast_worse": (100.0, 0.20), "dominated": (500.0, 0.15),
           "tie_slower": (200.0, 0.20), "fastest_worst": (50.0, 0.05)}
    # tie_slower is as good as fast_worse but slower; dominated is slower and worse than fast_worse
    assert pareto.front(pts) == {"slow_best", "fast_worse", "fastest_worst"}
    assert pareto.front({"a": (1.0, 0.5), "b": (1.0, 0.5)}) == {"a", "b"}  # equal points dominate neither
    assert pareto.front({}) == set()


def rows(method, test, egad, ycb, protocol="strict"):
    return [{"protocol": protocol, "set": s, "method": method, "success_rate": v}
            for s, v in (("test", test), ("egad_like", egad), ("ycb_like", ycb))]


def test_rows_use_the_unseen_sets_only_and_mark_the_front():
    r = rows("a", 0.2, 0.4, 0.9) + rows("b", 0.1, 0.1, 1.0) + rows("c", None, None, 0.5)
    times = {"a": {"ms_200": 1500.0}, "b": {"ms_200": 80.0}, "c": {"ms_200": 10.0}}
    pr = pareto.pareto_rows(r, times, protocols=("strict",))
    by = {x["method"]: x for x in pr}
    assert set(by) == {"a", "b"}  # c has no unseen rate: no point
    assert by["a"]["success_rate"] == pytest.approx(0.3) and by["b"]["success_rate"] == pytest.approx(0.1)
    assert by["a"]["on_front"] and by["b"]["on_front"]
    table = pareto.pareto_table(pr)
    lines = [ln for ln in table.splitlines() if ln.startswith("| a") or ln.startswith("| b")]
    assert lines == ["| b | 80 | 10.0 * |", "| a | 1500 | 30.0 * |"]  # fastest first


def test_timing_warms_each_planner_then_takes_the_median_of_the_repeats(monkeypatch):
    calls = []
    clock = iter(np.arange(0.0, 100.0, 0.5))  # perf_counter: every plan takes 0.5 s, exactly
    monkeypatch.setattr(pareto.time, "perf_counter", lambda: next(clock))

    class Planner:
        def warm_up(self, method):
            calls.append(("warm", method))

        def plan(self, p, n, method, seed):
            calls.append(("plan", method, n, seed))
            return types.SimpleNamespace(timings_ms={"sample": 10.0 * (seed + 1), "total": 100.0})

    t = pareto.time_methods(lambda m: (Planner(), m.split("@")[0]), ("m1@x=1",), np.zeros((8, 3)), repeats=3)
    assert calls == [("warm", "m1"), ("plan", "m1", 200, 0), ("plan", "m1", 200, 1), ("plan", "m1", 200, 2)]
    assert t["m1@x=1"]["ms_200"] == pytest.approx(500.0) and t["m1@x=1"]["stages"]["sample"] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="repeats"):
        pareto.time_methods(lambda m: (Planner(), m), ("m",), np.zeros((8, 3)), repeats=0)


def _report(commit, rows):
    return {"suite": "grasps", "git_commit": commit, "rows": rows}


def _row(method, protocol, s, ms, n=480, set_="test"):
    return {"protocol": protocol, "set": set_, "method": method, "num_grasps": n, "success_rate": s, "ms_200": ms,
            "max_penetration_cm": 0.5, "diversity_H_mean": 5.5, "diversity_H_std": 0.2, "plan_ms": ms / 10}


def test_merged_runs_give_one_front_and_a_disagreeing_anchor_is_refused(tmp_path):
    """Two runs that share an anchor method with identical rows merge into one table; the fast, good method of
    the second run dominates the first run's slow one. Runs whose shared rows differ (other objects or
    weights), or that share nothing, are refused."""
    from dexgrasp_system.bench import pareto

    a = _report("aaa", [_row("anchor", p, 0.30, 1600, set_=st) for p in ("strict", "dexdiffuser")
                        for st in ("test", "egad_like")]
                + [_row("slow_bad", p, 0.20, 2000, set_=st) for p in ("strict", "dexdiffuser")
                   for st in ("test", "egad_like")])
    b = _report("bbb", [_row("anchor", p, 0.30, 1610, set_=st) for p in ("strict", "dexdiffuser")
                        for st in ("test", "egad_like")]
                + [_row("fast_good", p, 0.40, 100, set_=st) for p in ("strict", "dexdiffuser")
                   for st in ("test", "egad_like")])
    m = pareto.merge_runs([a, b])
    rows, times = m.rows, m.times
    assert m.shared == ["anchor"] and m.same_inputs is False  # no inputs recorded: the anchor ties them
    assert times == {"anchor": {"ms_200": 1600.0}, "slow_bad": {"ms_200": 2000.0}, "fast_good": {"ms_200": 100.0}}
    prows = pareto.pareto_rows(rows, times)
    on = {(r["protocol"], r["method"]) for r in prows if r["on_front"]}
    assert on == {("strict", "fast_good"), ("dexdiffuser", "fast_good")}
    bad = _report("ccc", [_row("anchor", "strict", 0.31, 1600)])
    with pytest.raises(ValueError, match="disagree on \\('strict', 'test', 'anchor'\\)"):
        pareto.merge_runs([a, bad])
    with pytest.raises(ValueError, match="report 1 shares no method"):
        pareto.merge_runs([a, _report("ddd", [_row("other", "strict", 0.1, 10)])])
    import json

    for name, rep in (("a", a), ("b", b)):
        (tmp_path / f"{name}.json").write_text(json.dumps(rep))
    assert pareto.main([str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(tmp_path / "m")]) == 0
    md = (tmp_path / "m.md").read_text()
    assert "| fast_good | 100 | 40.0 * | 40.0 * |" in md and (tmp_path / "m.png").stat().st_size > 0
    assert "| fast_good | 40.0 | 40.0 | 40.0 | 40.0 |" in md  # every merged row, pivoted
    assert pareto.main([str(tmp_path / "a.json"), str(tmp_path / "missing.json"), "--out", str(tmp_path / "x")]) == 1
    # a superseded row is left out by name; naming a report or a method that is not there is an error
    (tmp_path / "a2.json").write_text(json.dumps({**a, "rows": a["rows"] + [_row("fast_good", "strict", 0.1, 50)]}))
    assert pareto.main([str(tmp_path / "a2.json"), str(tmp_path / "b.json"), "--out", str(tmp_path / "w")]) == 1
    assert pareto.main([str(tmp_path / "a2.json"), str(tmp_path / "b.json"), "--out", str(tmp_path / "w"),
                        "--without", f"{tmp_path / 'a2.json'}:fast_good"]) == 0
    md = (tmp_path / "w.md").read_text()
    assert "| fast_good | 100 | 40.0 * | 40.0 * |" in md and "Left out (--without): fast_good of" in md
    for bad in (f"{tmp_path / 'a2.json'}:nothing", f"{tmp_path / 'zz.json'}:fast_good"):
        assert pareto.main([str(tmp_path / "a2.json"), str(tmp_path / "b.json"), "--out", str(tmp_path / "v"),
                            "--without", bad]) == 1


def test_runs_that_record_the_same_inputs_merge_without_an_anchor_and_each_run_must_be_tied():
    """A run that shares no method with the others merges when its recorded inputs (objects in order, views,
    grasps per view) equal another run's; other inputs, or none, are refused, even when two other runs of
    the merge share an anchor. Checkpoints whose hashes differ between the runs are named."""
    from dexgrasp_system.bench import pareto

    objs = [["test", "test_box_0000"], ["egad_like", "egad_0_0"]]
    inp = {"objects": objs, "views": 2, "grasps_per_view": 20, "weights_sha256": {"dexs_bps.safetensors": "aa"}}
    rows = [_row("x", p, 0.3, 100, set_=st) for p in ("strict", "dexdiffuser") for st in ("test", "egad_like")]
    other = [_row("y", p, 0.4, 200, set_=st) for p in ("strict", "dexdiffuser") for st in ("test", "egad_like")]
    a = {**_report("aaa", rows), "inputs": inp}
    b = {**_report("bbb", other), "inputs": {**inp, "weights_sha256": {"dexs_bps.safetensors": "bb"}}}
    m = pareto.merge_runs([a, b])
    merged = m.rows
    assert m.shared == [] and m.same_inputs is True
    assert {r["method"] for r in merged} == {"x", "y"} and len(merged) == 8
    assert pareto.weight_differences([a, b]) == ["dexs_bps.safetensors"]
    assert pareto.weight_differences([a, a]) == []
    for bad in ({**inp, "objects": objs[:1]}, {**inp, "views": 1}, {**inp, "grasps_per_view": 10}):
        with pytest.raises(ValueError, match="report 1 shares no method"):
            pareto.merge_runs([a, {**_report("ccc", other), "inputs": bad}])
    with pytest.raises(ValueError, match="report 1 shares no method"):
        pareto.merge_runs([a, _report("ddd", other)])  # no inputs recorded
    # two runs tied by an anchor do not vouch for a third that is tied to neither
    a2 = _report("eee", rows)
    with pytest.raises(ValueError, match="report 2 shares no method"):
        pareto.merge_runs([_report("fff", rows), a2, _report("ggg", other)])
    # two pairs, each tied within (one by an anchor, one by inputs), are not tied to each other
    third = [_row("z", p, 0.5, 300, set_=st) for p in ("strict", "dexdiffuser") for st in ("test", "egad_like")]
    c = {**_report("hhh", third), "inputs": inp}
    with pytest.raises(ValueError, match="report 2 shares no method"):
        pareto.merge_runs([_report("fff", rows), a2, b, c])
    # ... until one run bridges them: b's inputs tie it to c, and an anchor row (x) ties b to the first pair
    b_bridge = {**b, "rows": other + rows}
    merged = pareto.merge_runs([_report("fff", rows), a2, b_bridge, c]).rows
    assert {r["method"] for r in merged} == {"x", "y", "z"}


def test_labels_of_a_crowded_front_are_placed_apart_and_inside_the_axes():
    """Five methods within a point and a factor of three in time (as five DexS-BPS variants sit at ~35 % and
    200-700 ms), plus the outermost points: every label's text box overlaps no other label and no other marker,
    and lies inside the axes, measured on the drawn figure's own pixel boxes."""
    from dexgrasp_system.bench import pareto
    from dexgrasp_system.figures import pyplot

    plt = pyplot()
    pts = [(181, 34.8, "dexs-bps-ddpms"), (210, 35.0, "dexs-bps-esr2-ddpms"), (470, 34.9, "dexs-bps-egd-ddpms"),
           (680, 34.9, "dexs-bps-egd-esr2-ddpms"), (1100, 44.7, "dexs-bps-ddpms@pool=5"), (60, 3.7, "ffhnet"),
           (5500, 58.0, "dexs-bps-esr2-cr-ddpms"), (4600, 63.7, "dexs-bps-cr-ddpms@pool=5"), (320, 3.8, "ffhnet-esr2")]
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for x, y, _ in pts:
        ax.scatter(x, y)
    ax.set_xscale("log")
    ax.margins(x=0.25, y=0.12)
    fig.tight_layout()
    ax.set_autoscale_on(False)
    anns = pareto.place_labels(ax, pts)
    renderer = fig.canvas.get_renderer()
    boxes = [a.get_window_extent(renderer) for a in anns]
    assert [a.get_text() for a in anns] == [t for _, _, t in pts]
    frame = ax.get_window_extent(renderer)
    for i, b in enumerate(boxes):
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1, pts[i][2]
        for j in range(i + 1, len(boxes)):
            assert not b.overlaps(boxes[j]), (pts[i][2], pts[j][2])
        for j, (x, y, _) in enumerate(pts):
            mx, my = ax.transData.transform((x, y))
            if j != i:
                assert not (b.x0 < mx < b.x1 and b.y0 < my < b.y1), (pts[i][2], "covers the marker of", pts[j][2])
    plt.close(fig)

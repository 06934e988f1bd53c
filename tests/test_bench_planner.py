"""bench planner: its quick table, run for real on fresh weights (compute time does not depend on them)."""

from __future__ import annotations

import json

from dexgrasp_system.bench import planner as bench_planner
from dexgrasp_system.planning.planner import PlannerConfig


def test_quick_planner_bench_times_every_stage_of_each_method_and_size(tmp_path):
    jp = tmp_path / "planner.json"
    bench_planner.run(quick=True, json_path=jp)
    rows = json.loads(jp.read_text())["rows"]
    assert {(r["sampler_size"], r["method"]) for r in rows} == {
        ("compact", "ffhnet"), ("compact", "dexs-bps-ddim"), ("compact", "dexs-bps-esr2"),
        ("compact-film", "dexs-bps-esr2"), ("compact-film", "dexs-bps-esr2-dpm"), ("paper", "dexs-bps-ddim"),
        ("compact-film-esr-all", "dexs-bps-esr2"), ("compact-film-esr-all", "dexs-bps-esr2-dpm")}
    for r in rows:
        assert r["num_grasps"] == 200 and r["repeats"] == 2
        refines = "-esr" in r["method"]
        top_k = 200 if r["sampler_size"].endswith("esr-all") else PlannerConfig().esr_top_k
        assert r["esr_chains"] == (top_k if refines else 0)
        stages = [r[f"{s}_ms"] for s in bench_planner.STAGES]
        assert all(s >= 0 for s in stages) and r["median_ms"] > 0
        # each stage is a part of its plan's total, so its median cannot exceed the totals' (up to round-off)
        assert max(stages) <= r["median_ms"] * (1 + 1e-9)
    assert (tmp_path / "planner.md").read_text().startswith("### bench planner")

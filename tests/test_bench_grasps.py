"""bench grasps (Tables II/III) and the bench CLI, on tiny untrained weights written to tmp_path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dexgrasp_system.bench import __main__ as bench_main
from dexgrasp_system.bench import grasps as bench_grasps
from dexgrasp_system.bench.paired import convert_partial, read_objects
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import save_checkpoint
from dexgrasp_system.models.dexevaluator import DexEvaluator, DexEvaluatorConfig
from dexgrasp_system.models.dexsampler import DexSampler, DexSamplerConfig

torch.set_num_threads(1)
K = 64


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory):
    """A BPS sampler and an evaluator, untrained, in the file layout `make train` writes."""
    d = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    sampler = DexSampler(DexSamplerConfig(width=16, num_blocks=1, num_heads=2, head_dim=8, ff_mult=1, num_bps=K,
                                          num_context_tokens=4))
    evaluator = DexEvaluator(DexEvaluatorConfig(width=16, num_blocks=1, num_bps=K))
    normalizer = GraspNormalizer.from_kinematics(allegro_kinematics())
    bps = BpsBasis.make(K, 0.2, 0)
    save_checkpoint(d / "dexs_bps", sampler, normalizer, bps)
    save_checkpoint(d / "dexevaluator", evaluator, normalizer, bps)
    return d


def test_method_variants_parse_and_bad_ones_are_named():
    assert bench_grasps.parse_method_variant("dexs-bps-egd@egd_lambda=10+esr_steps=25") == (
        "dexs-bps-egd", {"egd_lambda": 10.0, "esr_steps": 25})
    assert bench_grasps.parse_method_variant("ffhnet-esr1") == ("ffhnet-esr1", {})
    with pytest.raises(ValueError, match="unknown method 'dexs-nope'"):
        bench_grasps.parse_method_variant("dexs-nope")
    with pytest.raises(ValueError, match="bad planner override 'lr=3'"):
        bench_grasps.parse_method_variant("dexs-bps@lr=3")
    assert bench_grasps.parse_method_variant("dexs-bps-cr@pg_lambda=0.5+pg_t_max=10") == (
        "dexs-bps-cr", {"pg_lambda": 0.5, "pg_t_max": 10})
    with pytest.raises(ValueError, match="bad planner override 'pg_t_max=1.5'"):
        bench_grasps.parse_method_variant("dexs-bps@pg_t_max=1.5")
    assert bench_grasps.parse_method_variant("dexs-bps-cr-ddpms@pool=5") == ("dexs-bps-cr-ddpms", {"pool": 5})
    import dataclasses

    from dexgrasp_system.planning.methods import PLANNER_OVERRIDES
    from dexgrasp_system.planning.planner import PlannerConfig

    assert set(PLANNER_OVERRIDES) <= {f.name for f in dataclasses.fields(PlannerConfig)}


def test_planner_for_loads_the_weights_once_and_plans_as_a_planner_loaded_with_those_overrides(tiny_weights):
    from dexgrasp_system.planning.planner import GraspPlanner, PlannerConfig

    planners = {}
    plain = bench_grasps.planner_for(planners, tiny_weights, {})
    cooled = bench_grasps.planner_for(planners, tiny_weights, {"step_noise_scale": 0.5, "esr_steps": 3})
    assert bench_grasps.planner_for(planners, tiny_weights, {"esr_steps": 3, "step_noise_scale": 0.5}) is cooled
    assert cooled.models["sampler"] is plain.models["sampler"] and len(planners) == 2
    assert (cooled.config.step_noise_scale, cooled.config.esr_steps, plain.config.step_noise_scale) == (0.5, 3, None)
    alone = GraspPlanner.from_pretrained(tiny_weights, PlannerConfig(step_noise_scale=0.5, esr_steps=3))
    assert alone.config == cooled.config
    cloud = np.random.default_rng(0).normal(scale=0.04, size=(256, 3)).astype(np.float32)
    for method in ("dexs-bps-ddpms", "dexs-bps-esr2-ddpms"):
        np.testing.assert_array_equal(cooled.plan(cloud, 4, method, seed=1).grasps_O,
                                      alone.plan(cloud, 4, method, seed=1).grasps_O)
    with pytest.raises(ValueError, match="step_noise_scale"):
        bench_grasps.planner_for(planners, tiny_weights, {"step_noise_scale": -1.0})


def test_tiny_bench_grasps_plans_simulates_and_reports_every_set(tiny_weights, tmp_path):
    out = tmp_path / "grasps.json"
    methods = ("dexs-bps", "dexs-bps-esr2@esr_steps=2", "ffhnet")
    report = bench_grasps.run(json_path=out, methods=methods, objects_per_set=1, views=1, grasps_per_view=2,
                              weights=tiny_weights, workers=1)
    rows = report["rows"]
    keys = {"protocol", "set", "method", "num_grasps", "success_rate", "max_penetration_cm", "diversity_H_mean",
            "diversity_H_std"}  # DESIGN's row format
    assert {(r["protocol"], r["set"], r["method"]) for r in rows} == {
        (p, s, m) for p in bench_grasps.PROTOCOLS for s in bench_grasps.SETS for m in methods}
    for r in rows:
        if r["method"] == "ffhnet":  # no FFHNet weights in the folder: named, not a crash
            assert "ffhnet" in r["error"] and r["success_rate"] is None and r["num_grasps"] == 0
            continue
        assert keys <= set(r) and r["num_grasps"] == 1 * 1 * 2  # 1 object x 1 view x 2 grasps per set
        assert 0.0 <= r["success_rate"] <= 1.0 and r["max_penetration_cm"] >= 0 and r["plan_ms"] > 0
        assert np.isfinite(r["diversity_H_mean"]) and r["diversity_H_std"] >= 0
    saved = json.loads(out.read_text())
    assert saved["suite"] == "grasps" and len(saved["rows"]) == len(rows) == 2 * 3 * 3
    # what it ran on, so that a later run can be merged with it: one object per set, in order, and the hashes
    # of the weights folder's checkpoints (computed here independently)
    import hashlib

    inputs = saved["inputs"]
    assert [s for s, _ in inputs["objects"]] == list(bench_grasps.SETS) and inputs["views"] == 1
    assert inputs["grasps_per_view"] == 2
    assert inputs["weights_sha256"] == {f.name: hashlib.sha256(f.read_bytes()).hexdigest()
                                        for f in Path(tiny_weights).glob("*.safetensors")} != {}
    md = out.with_suffix(".md").read_text()
    assert "goal" in md.lower() and "| dexs-bps |" in md  # the pivoted table in the notes
    assert out.with_suffix(".png").stat().st_size > 10_000  # the figure, next to the report
    # quality against time: every method that ran is timed at 200 grasps, in the same run
    for r in rows:
        assert ("ms_200" in r) == (r["method"] != "ffhnet") and r.get("ms_200", 1.0) > 0
    assert "Quality against time" in md and "| dexs-bps |" in md.split("Quality against time")[1]
    assert (tmp_path / "grasps_pareto.png").stat().st_size > 10_000
    # every object's tallies, kept for bench paired: summed over a set they give the set's row
    _, per_object = read_objects(tmp_path / "grasps_objects.jsonl")
    assert {r["method"] for r in per_object} == {"dexs-bps", "dexs-bps-esr2@esr_steps=2"}  # ffhnet did not plan
    for r in rows:
        if r["success_rate"] is not None:
            mine = [o for o in per_object if (o["set"], o["method"]) == (r["set"], r["method"])]
            assert len(mine) == 1 and mine[0]["num_grasps"] == r["num_grasps"]
            assert mine[0][r["protocol"]] / mine[0]["num_grasps"] == pytest.approx(r["success_rate"])
            assert mine[0]["max_penetration_cm"] == pytest.approx(r["max_penetration_cm"])


def test_unseen_rate_averages_the_unseen_sets_only():
    rows = [{"protocol": "strict", "set": s, "method": "m", "success_rate": v, "num_grasps": 10}
            for s, v in (("test", 0.2), ("egad_like", 0.4), ("ycb_like", 1.0))]
    assert bench_grasps.unseen_rate(rows, "m", "strict") == pytest.approx(30.0)
    assert np.isnan(bench_grasps.unseen_rate(rows, "m", "dexdiffuser"))


def test_bench_cli_rejects_options_a_suite_does_not_take_and_missing_weights(tmp_path, capsys):
    with pytest.raises(SystemExit):
        bench_main.main(["trials", "--views", "3"])
    assert "does not take views" in capsys.readouterr().err
    assert bench_main.main(["grasps", "--weights", str(tmp_path), "--json", str(tmp_path / "g.json")]) == 1
    assert "make train" in capsys.readouterr().err


def test_goal_notes_take_the_best_dexdiffuser_method_on_the_unseen_sets():
    def rows(method, strict, dexd, pen):
        return [{"protocol": p, "set": s, "method": method, "success_rate": v, "max_penetration_cm": pen}
                for s in ("test", "egad_like", "ycb_like") for p, v in (("strict", strict), ("dexdiffuser", dexd))]

    notes = bench_grasps.goal_notes(rows("ffhnet", 0.1, 0.5, 2.0) + rows("dexs-bps", 0.2, 0.99, 1.2)
                                    + rows("dexs-bps-esr2", 0.21, 0.98, 1.1) + rows("dexs-bps-cr", 0.5, 0.96, 0.8))
    assert "best DexDiffuser method under strict: dexs-bps-cr 50.0% (goal >= 60%)" in notes
    assert "dexs-bps-cr under dexdiffuser: 96.0%" in notes and "penetration: 0.80 cm" in notes
    assert "dexs-bps - ffhnet = +10.0 points (goal >= +9)" in notes
    assert "dexs-bps-esr2 - dexs-bps = +1.0 points (goal >= +5)" in notes
    assert "no DexDiffuser method" in bench_grasps.goal_notes(rows("ffhnet", 0.1, 0.5, 2.0))


def test_a_cut_off_run_resumes_with_only_the_objects_not_done_and_the_same_rows(tiny_weights, tmp_path, monkeypatch):
    kw = dict(methods=("dexs-bps",), objects_per_set=1, views=1, grasps_per_view=2, weights=tiny_weights, workers=1)
    full = bench_grasps.run(json_path=tmp_path / "full.json", **kw)["rows"]
    assert not (tmp_path / "full.partial.jsonl").exists()  # gone once the report is written
    real, calls = bench_grasps.evaluate_object, []

    def cut_after_one(obj, *a):
        if calls:
            raise KeyboardInterrupt  # the machine stops after the first object
        calls.append(obj.spec.name)
        return real(obj, *a)

    monkeypatch.setattr(bench_grasps, "evaluate_object", cut_after_one)
    with pytest.raises(KeyboardInterrupt):
        bench_grasps.run(json_path=tmp_path / "cut.json", **kw)
    partial = tmp_path / "cut.partial.jsonl"
    assert len(partial.read_text().splitlines()) == 2  # the config line and the one finished object
    # a kept checkpoint gives the per-object file of what it holds, and names what it lacks
    inputs, kept = read_objects(convert_partial(partial, tmp_path / "kept_objects.jsonl"))
    _, whole = read_objects(tmp_path / "full_objects.jsonl")
    assert kept == whole[:1] and len(inputs["objects_missing"]) == len(bench_grasps.SETS) - 1
    resumed = []
    monkeypatch.setattr(bench_grasps, "evaluate_object", lambda obj, *a: resumed.append(obj.spec.name) or real(obj, *a))
    rows = bench_grasps.run(json_path=tmp_path / "cut.json", **kw)["rows"]
    assert calls[0] not in resumed and len(resumed) == len(bench_grasps.SETS) - 1
    timings = ("plan_ms", "ms_200")
    strip = [{k: v for k, v in r.items() if k not in timings} for r in rows]
    assert strip == [{k: v for k, v in r.items() if k not in timings} for r in full]
    bench_grasps.BatchCheckpoint(tmp_path / "x.partial.jsonl", {"methods": ["ffhnet"]})  # another run's
    with pytest.raises(ValueError, match="other settings"):  # ... is never mixed in
        bench_grasps.run(json_path=tmp_path / "x.json", **kw)

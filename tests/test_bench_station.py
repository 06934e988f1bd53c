"""bench station's Table IV summary, and one real trial through its Ray-free path (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from dexgrasp_system.bench import station as bench_station


def _trial(method, obj, yaw, ok, reason="", **kw):
    return {"method": method, "object": obj, "yaw_deg": yaw, "success": ok, "failure_reason": reason, **kw}


def test_summary_counts_successes_per_object_and_failure_classes():
    trials = [_trial("a", "o1", 0, True, planner_ms=10.0, sim_time_s=10.0, trial_wall_s=20.0, real_time_factor=0.5),
              _trial("a", "o1", 72, False, "dropped: lost during the rotation", planner_ms=30.0),
              _trial("a", "o2", 0, False, "ik: none of 200 grasps is feasible"),
              _trial("a", "o2", 72, False, "ik: lift pose infeasible"),
              _trial("b", "o1", 0, True), _trial("b", "o1", 72, True), _trial("b", "o2", 0, True),
              _trial("b", "o2", 72, False, "perception: object not visible")]
    rows = {r["method"]: r for r in bench_station.summarize(trials, ("a", "b"), ("o1", "o2"), (0, 72))}
    assert (rows["a"]["o1"], rows["a"]["o2"], rows["a"]["avg_%"]) == (1, 0, 25.0)
    assert (rows["b"]["o1"], rows["b"]["o2"], rows["b"]["avg_%"]) == (2, 1, 75.0)
    assert rows["a"]["failures"] == "ik 2, dropped 1" and rows["b"]["failures"] == "perception 1"
    assert rows["a"]["planner_ms"] == 20.0 and rows["a"]["real_time_factor"] == 0.5
    assert rows["b"]["planner_ms"] is None


def test_the_summary_tells_the_grasps_failures_from_the_executions():
    trials = [_trial("a", "o1", 0, True, strict_held=True), _trial("a", "o1", 72, False, "dropped", strict_held=True),
              _trial("a", "o2", 0, True, strict_held=False), _trial("a", "o2", 72, False, "dropped", strict_held=False),
              _trial("a", "o2", 144, False, "dropped", strict_held=False),
              _trial("a", "o1", 144, False, "no feasible grasp", strict_held=None)]
    row = bench_station.summarize(trials, ("a",), ("o1", "o2"), (0, 72, 144))[0]
    assert row["strict_held"] == "2/5"
    assert row["success_if_held_%"] == 50.0 and row["success_if_not_held_%"] == pytest.approx(100 / 3)
    empty = bench_station.summarize([_trial("b", "o1", 0, False, "no feasible grasp")], ("b",), ("o1",), (0,))[0]
    assert empty["strict_held"] == "0/0" and empty["success_if_held_%"] is None


def test_an_executed_grasp_is_replayed_in_the_hand_only_trial():
    from dexgrasp_system.station.oracle import held_grasps_M

    held = held_grasps_M("sugar_box")[0]  # the dataset's best strict-held grasp: it holds when re-run
    away = held.copy()
    away[:3] += [0.0, 0.0, 0.5]  # the same hand half a metre above the box: it closes on nothing
    trials = [_trial("m", "sugar_box", 0.0, True, chosen_grasp_M=held.tolist()),
              _trial("m", "sugar_box", 72.0, False, chosen_grasp_M=away.tolist()),
              _trial("m", "sugar_box", 144.0, False, "no feasible grasp", chosen_grasp_M=None),
              _trial("m", "sugar_box", 216.0, False, "dropped", chosen_grasp_M=[0.0] * 25)]  # rot6d all zero
    bench_station.replay_in_grasp_trial(trials)
    assert [t["strict_held"] for t in trials] == [True, False, None, None]
    assert trials[3]["strict_failure"].startswith("not replayed: ") and "rot6d" in trials[3]["strict_failure"]
    assert trials[0]["strict_failure"] == "" and trials[1]["strict_failure"] not in ("", None)


def test_bench_station_rejects_a_mesh_dir(tmp_path):
    with pytest.raises(ValueError, match="ycb_like"):
        bench_station.run(mesh_dir=tmp_path)


def test_bench_station_refuses_an_unknown_method_before_any_trial(tmp_path, monkeypatch):
    def no_trials(*a, **k):
        raise AssertionError("a trial ran")

    monkeypatch.setattr(bench_station, "one_trial", no_trials)
    monkeypatch.setattr(bench_station, "trial_batch", no_trials)
    with pytest.raises(ValueError, match="unknown method 'dexs-bps-esr2-pg' \\(did you mean 'dexs-bps-pg-esr2'.*; "
                                         "choose heuristic, oracle, oracle-sustained or one of ffhnet"):
        bench_station.run(methods=("oracle", "dexs-bps-esr2-pg"), json_path=tmp_path / "s.json", workers=1)
    assert not (tmp_path / "s.json").exists()


@pytest.mark.slow
def test_one_station_trial_row_has_the_reported_columns():
    row = bench_station.one_trial("dexs-bps-ddim", "sugar_box", 0.0, None)
    assert row["object"] == "sugar_box" and isinstance(row["success"], bool)
    if not row["failure_reason"].startswith("error"):
        assert row["planner_ms"] > 0 and row["trial_wall_s"] > 0 and row["num_candidates"] == 200
        assert row["table_rejected"] >= 0 and {"moved_close_cm", "max_rise_cm"} <= set(row)
        tried = row["grasps_tried"] or 0  # the failures before the chosen grasp, flat: 'collision 2, ...'
        counts = [int(part.rsplit(" ", 1)[1]) for part in row["ik_failures"].split(", ") if part]
        assert sum(counts) == (tried - 1 if row["chosen_index"] is not None else tried)
    g = row.pop("chosen_grasp_M")  # the executed grasp, which run() writes beside the report
    assert g is None or len(g) == 25
    assert all(not isinstance(v, dict | list) for v in row.values())  # flat, as DESIGN's rows are


def test_the_executed_grasps_go_beside_the_flat_rows():
    trials = [{"method": "m", "object": "o", "yaw_deg": 0.0, "success": True, "chosen_grasp_M": [0.1] * 25},
              {"method": "m", "object": "o", "yaw_deg": 72.0, "success": False, "chosen_grasp_M": None}]
    flat, executed = bench_station.split_executed(trials)
    assert [set(r) for r in flat] == [{"method", "object", "yaw_deg", "success"}] * 2
    assert executed == [{"method": "m", "object": "o", "yaw_deg": 0.0, "chosen_grasp_M": [0.1] * 25}]


def test_probe_columns_read_the_probe_keys():
    s = {"object_moved_cm": {"grasp": 0.5, "close": 1.2}, "contacts_after_close": {"link_3_tip": 1, "palm_link": 2},
         "object_rise_cm": [[6.0, 0.1], [7.0, 12.5], [8.0, 3.0]], "hand_error_cm": {"grasp": 0.4, "close": 3.8}}
    assert bench_station.probe_columns(s) == {"moved_approach_cm": 0.5, "moved_close_cm": 1.2,
                                              "hand_error_grasp_cm": 0.4, "hand_error_close_cm": 3.8,
                                              "hand_bodies_touching": 2, "max_rise_cm": 12.5}
    assert bench_station.probe_columns({}) == {"moved_approach_cm": None, "moved_close_cm": None,
                                               "hand_error_grasp_cm": None, "hand_error_close_cm": None,
                                               "hand_bodies_touching": None, "max_rise_cm": None}


def test_the_ik_failures_column_is_flat_and_most_first():
    s = {"ik_failures": {"unreachable": 2, "collision": 5, "motion": 2}}
    assert bench_station.ik_failures_column(s) == "collision 5, motion 2, unreachable 2"
    assert bench_station.ik_failures_column({}) == bench_station.ik_failures_column({"ik_failures": {}}) == ""


def test_the_trial_seed_reaches_every_trial_and_a_bad_one_is_refused(tmp_path, monkeypatch):
    """``bench station --seed S`` draws the same objects and yaws again with other camera noise and samples:
    S must reach each trial's TrialSpec, and an out-of-range seed is refused before any trial."""
    from dexgrasp_system.station import trial_runner

    seen = []

    def fake_run_trial(spec, meshcat=None):
        seen.append(spec.seed)
        raise trial_runner.TrialSetupError("stop here")

    monkeypatch.setattr(trial_runner, "run_trial", fake_run_trial)
    rows = bench_station.trial_batch("oracle", "sugar_box", (0.0, 72.0), None, 7)
    assert seen == [7, 7] and all(r["failure_reason"] == "error: stop here" for r in rows)
    with pytest.raises(ValueError, match="--seed -1"):
        bench_station.run(methods=("oracle",), json_path=tmp_path / "s.json", workers=1, seed=-1)
    assert not (tmp_path / "s.json").exists()


def test_station_methods_take_planner_overrides_and_refuse_bad_ones(tmp_path, monkeypatch):
    from dexgrasp_system.planning.planner import GraspPlanner
    from dexgrasp_system.station import trial_runner

    assert trial_runner.unknown_method("dexs-bps-esr2-ddpms@step_noise_scale=0+pool=2") is None
    assert "bad planner override 'lr=3'" in trial_runner.unknown_method("dexs-bps-esr2-ddpms@lr=3")
    assert "unknown method 'dexs-nope@pool=2'" in trial_runner.unknown_method("dexs-nope@pool=2")

    def no_trials(*a, **k):
        raise AssertionError("a trial ran")

    monkeypatch.setattr(bench_station, "one_trial", no_trials)
    monkeypatch.setattr(bench_station, "trial_batch", no_trials)
    with pytest.raises(ValueError, match="bad planner override 'pool=x'"):
        bench_station.run(methods=("dexs-bps-ddpms@pool=x",), json_path=tmp_path / "s.json", workers=1)

    seen = {}

    class Planner:  # the shared planner's stand-in: records the config changes and the method planned
        from dexgrasp_system.planning.planner import PlannerConfig

        config = PlannerConfig()  # table_rounds > 1 by default: the station passes its table check

        def with_config(self, **changes):
            seen["changes"] = changes
            return self

        def available_methods(self):
            return ("dexs-bps-esr2-ddpms",)

        def warm_up(self, method):
            seen["warm"] = method

        def plan(self, p_OP, num_grasps, method, seed, support_plane_O=None, candidate_filter=None):
            seen["plan"] = method
            seen["filter"] = candidate_filter is not None
            return type("R", (), {"grasps_O": np.zeros((1, 25)), "scores": None, "timings_ms": {"total": 1.0}})()

    monkeypatch.setattr(GraspPlanner, "shared", classmethod(lambda cls, d=None: Planner()))
    plan = trial_runner.make_planner("dexs-bps-esr2-ddpms@step_noise_scale=0.5+init_noise_scale=0.8", seed=0)
    plan(np.zeros((4, 3)))
    assert seen == {"changes": {"step_noise_scale": 0.5, "init_noise_scale": 0.8}, "warm": "dexs-bps-esr2-ddpms",
                    "plan": "dexs-bps-esr2-ddpms", "filter": False}  # no table observed: no table check
    plan(np.zeros((4, 3)), [0.0, -0.6, -0.8, 0.02])  # a table in O: the station's check goes with the plan
    assert seen["filter"] is True
    with pytest.raises(trial_runner.TrialSetupError, match="bad planner override"):
        trial_runner.make_planner("dexs-bps-esr2-ddpms@pool=-", seed=0)

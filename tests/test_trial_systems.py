"""The trial's systems on their own, with small fixed inputs: TrialSupervisor's stages, GraspSelector's
search, CloudSource's triggered observation (station/supervisor.py, grasp_selector.py, cloud_source.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial
from test_hardware_trial import BOX_GRASPS_O

from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.planning.motion import TrialMotion
from dexgrasp_system.station.cloud_source import ObservedCloud
from dexgrasp_system.station.grasp_selector import GraspSelector, SelectedGrasp, select_grasp
from dexgrasp_system.station.planner_system import PlannedGrasps
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.supervisor import Stage, TrialSupervisor
from dexgrasp_system.station.trial_motion import load_trial_config

Q_ARM = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.8])
CFG = load_trial_config()
EMPTY = ObservedCloud(request=1, error="perception: no finite camera point", camera_points=0)


class StubJudge:
    """Remembers nothing itself: start() returns the memo, check() must get it back."""

    input_port = None

    def __init__(self, fail_at: str | None = None):
        self.calls, self.fail_at = [], fail_at

    def start(self, value, q_arm):
        self.calls.append("start")
        return {"z0": 0.123}

    def check(self, phase, value, q_arm, memo):
        self.calls.append((phase, memo["z0"]))
        return "it slipped" if phase == self.fail_at else ""


def _supervisor(judge=None):
    sup = TrialSupervisor(CFG, judge)
    sim = Simulator(sup)
    ctx = sim.get_mutable_context()
    sup.GetInputPort("panda.state").FixValue(ctx, np.r_[Q_ARM, np.zeros(7)])
    sup.GetInputPort("allegro.state").FixValue(ctx, np.zeros(32))
    for name, value in (("cloud", ObservedCloud()), ("grasps", PlannedGrasps()), ("selection", SelectedGrasp())):
        sup.GetInputPort(name).FixValue(ctx, value)
    return sup, sim, ctx


def _step(sim, ticks=2):
    sim.AdvanceTo(sim.get_context().get_time() + ticks * CFG.tick_s)


def _observed(request):
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.55, 0.0, 0.08]
    return ObservedCloud(np.zeros((10, 3)), X_WO, 10, (0.0, 0.0, 1.0, 0.0), request, "", 1000)


def _still_motion(phases=("lift", "carry", "hold")):
    """A motion whose arm never moves (so it tracks exactly) and whose phases end 0.05 s apart."""
    ends = [0.05 * (i + 1) for i in range(len(phases))]
    t = [0.0, ends[-1]]
    arm = PiecewisePolynomial.FirstOrderHold(t, np.c_[Q_ARM, Q_ARM])
    hand = PiecewisePolynomial.FirstOrderHold(t, np.zeros((16, 2)))
    return TrialMotion(arm, hand, list(zip(phases, ends, strict=True)), {"hand_pregrasp": np.zeros(16)})


def test_supervisor_asks_each_system_in_turn_and_holds_the_arm_meanwhile():
    sup, sim, ctx = _supervisor()
    _step(sim)
    assert sup.state(ctx).stage is Stage.OBSERVE and sup.GetOutputPort("observe_trigger").Eval(ctx)[0] == 1
    np.testing.assert_array_equal(sup.GetOutputPort("panda.position_commanded").Eval(ctx), Q_ARM)
    sup.GetInputPort("cloud").FixValue(ctx, EMPTY)  # the camera has sent nothing yet: it looks again
    _step(sim)
    assert sup.state(ctx).stage is Stage.OBSERVE and sup.GetOutputPort("observe_trigger").Eval(ctx)[0] >= 2
    request = int(sup.GetOutputPort("observe_trigger").Eval(ctx)[0])
    sup.GetInputPort("cloud").FixValue(ctx, _observed(request))
    _step(sim)
    assert sup.state(ctx).stage is Stage.PLAN and sup.GetOutputPort("plan_trigger").Eval(ctx)[0] == 1
    sup.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(BOX_GRASPS_O, BOX_GRASPS_O, request=1, planner_ms=3.0))
    _step(sim)
    assert sup.state(ctx).stage is Stage.SELECT
    sup.GetInputPort("selection").FixValue(ctx, SelectedGrasp(2, failure_reason="stale"))  # not this request
    _step(sim)
    assert sup.state(ctx).stage is Stage.SELECT
    sup.GetInputPort("selection").FixValue(ctx, SelectedGrasp(
        1, failure_reason="no feasible grasp: none of 2 grasps is feasible", report={"ik_attempts": 7}))
    _step(sim)
    r = sup.report(ctx)
    assert sup.done(ctx) and r["outcome"] == "no feasible grasp" and r["ik_attempts"] == 7
    assert r["failure_reason"] == "no feasible grasp: none of 2 grasps is feasible"
    assert r["num_candidates"] == 2 and r["planner_ms"] == 3.0 and r["object_points"] == 10
    assert list(r["phases_s"]) == ["observe", "plan", "feasibility"]
    np.testing.assert_array_equal(sup.GetOutputPort("panda.position_commanded").Eval(ctx), Q_ARM)


def test_supervisor_reports_a_camera_that_never_sends_and_a_planner_error():
    sup, sim, ctx = _supervisor()
    _step(sim)
    for _ in range(int(CFG.observe_timeout_s / CFG.tick_s) + 10):  # answer every request with "nothing"
        request = int(sup.GetOutputPort("observe_trigger").Eval(ctx)[0])
        sup.GetInputPort("cloud").FixValue(ctx, ObservedCloud(request=request, error="perception: no finite "
                                                              "camera point", camera_points=0))
        _step(sim, 1)
        if sup.done(ctx):
            break
    r = sup.report(ctx)
    assert r["outcome"] == "no object" and r["failure_reason"] == (
        f"perception: no camera points within {CFG.observe_timeout_s} s")

    sup, sim, ctx = _supervisor()
    _step(sim)
    sup.GetInputPort("cloud").FixValue(ctx, _observed(1))
    _step(sim)
    sup.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(request=1, error="RuntimeError: no weights"))
    _step(sim)
    assert sup.report(ctx)["failure_reason"] == "planner error: RuntimeError: no weights"


@pytest.mark.parametrize("fail_at, outcome", [(None, "success"), ("lift", "dropped during lift"),
                                              ("rotation", "dropped during rotation")])
def test_supervisor_runs_the_motion_and_the_judge_gets_its_memo_back_from_the_context(fail_at, outcome):
    judge = StubJudge(fail_at)
    sup, sim, ctx = _supervisor(judge)
    _step(sim)
    sup.GetInputPort("cloud").FixValue(ctx, _observed(1))
    _step(sim)
    assert sup.state(ctx).judge_memo == {"z0": 0.123}  # kept in the supervisor's state, not in the judge
    sup.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(BOX_GRASPS_O, BOX_GRASPS_O, request=1))
    _step(sim)
    sup.GetInputPort("selection").FixValue(ctx, SelectedGrasp(1, _still_motion(), 1, "", {"chosen_index": 1}))
    _step(sim, 40)
    r = sup.report(ctx)
    assert sup.done(ctx) and r["outcome"] == outcome and r["chosen_index"] == 1
    expected = ["start", ("lift", 0.123), ("carry", 0.123), ("rotation", 0.123)]
    stop = {None: 4, "lift": 2, "rotation": 4}[fail_at]
    assert judge.calls == expected[:stop]
    if fail_at:
        assert r["failure_reason"] == f"{outcome}: it slipped"


@pytest.fixture(scope="module")
def box_observation():
    """The default box as the simulated camera sees it, through the CloudSource."""
    from pydrake.systems.framework import DiagramBuilder

    from dexgrasp_system.perception.segmentation import load_segmentation_config
    from dexgrasp_system.station.cloud_source import CloudSource
    from dexgrasp_system.station.self_filter import RobotSelfFilter, RobotShapes
    from dexgrasp_system.station.sim_station import make_sim_station

    scenario = load_scenario()
    station = make_sim_station(scenario)
    builder = DiagramBuilder()
    st = builder.AddNamedSystem("station", station.diagram)
    cfg = load_segmentation_config()
    robot = builder.AddNamedSystem("self_filter", RobotSelfFilter(RobotShapes(cfg.robot_margin_m)))
    src = builder.AddNamedSystem("perception", CloudSource(cfg, X_WC=station.X_WC, seed=0))
    for a, b in ((f"{scenario.camera.name}.point_cloud", "point_cloud"), ("panda.state_estimated", "panda.state"),
                 ("allegro.state_estimated", "allegro.state")):
        builder.Connect(st.GetOutputPort(a), robot.GetInputPort(b))
    builder.Connect(robot.GetOutputPort("point_cloud"), src.GetInputPort("point_cloud"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    src_ctx = src.GetMyContextFromRoot(ctx)
    station.diagram.GetInputPort("panda.position_commanded").FixValue(
        st.GetMyContextFromRoot(ctx), np.array(scenario.q_home_panda))
    station.diagram.GetInputPort("allegro.position_commanded").FixValue(st.GetMyContextFromRoot(ctx), np.zeros(16))
    src.GetInputPort("trigger").FixValue(src_ctx, [0.0])
    sim.AdvanceTo(0.05)
    assert src.GetOutputPort("observed").Eval(src_ctx).request == 0  # nothing asked, nothing observed
    src.GetInputPort("trigger").FixValue(src_ctx, [1.0])
    sim.AdvanceTo(0.1)
    obs = src.GetOutputPort("observed").Eval(src_ctx)
    live = src.GetOutputPort("object_cloud").Eval(src_ctx)
    return scenario, obs, live


def test_cloud_source_observes_once_per_trigger_what_the_live_segmentation_sees(box_observation):
    scenario, obs, live = box_observation
    assert obs.ok and obs.request == 1 and obs.camera_points > obs.num_points > 1000
    # the live segmentation 50 ms later: the same frame and cloud, up to the object settling on the table
    np.testing.assert_allclose(obs.X_WO, live.cloud.X_WO, atol=1e-3)
    assert obs.p_OP.shape == live.cloud.p_OP.shape and obs.plane_W == pytest.approx(live.cloud.plane_W, abs=1e-3)
    assert np.linalg.norm(obs.X_WO[:2, 3] - scenario.object.p_WO) < 0.03  # O sits at the box's visible centroid


def test_grasp_selector_takes_the_first_feasible_grasp_best_first(box_observation):
    scenario, obs, _ = box_observation
    g = PlannedGrasps(BOX_GRASPS_O, transform_grasps(obs.X_WO, BOX_GRASPS_O), obs.X_WO, request=3)
    q_home, q_hand = np.array(scenario.q_home_panda), np.zeros(16)
    sel = select_grasp(g, obs, q_home, q_hand, q_home, CFG)
    assert sel.request == 3 and sel.index == 1 and sel.motion is not None  # #0 is infeasible (see BOX_GRASPS_O)
    assert sel.report["grasps_tried"] == 2 and sel.report["ik_attempts"] >= 2
    np.testing.assert_allclose(sel.motion.arm.value(0.0)[:, 0], q_home)  # it starts where the arm holds
    np.testing.assert_allclose(sel.report["chosen_grasp_W"], g.grasps_W[1])
    # the same grasps 40 cm lower cut the table: rejected by the filter, before any IK
    low_W = g.grasps_W.copy()
    low_W[:, 2] -= 0.4  # W's z is up (O's axes are the camera's)
    low_O = transform_grasps(np.linalg.inv(obs.X_WO), low_W)
    sel = select_grasp(PlannedGrasps(low_O, low_W, obs.X_WO, request=4), obs, q_home, q_hand, q_home, CFG)
    assert sel.motion is None and sel.report["ik_attempts"] == 0 and sel.report["table_rejected"] == 2
    assert sel.failure_reason.startswith("no feasible grasp: all 2 grasps cut the table")
    none = select_grasp(PlannedGrasps(request=5), obs, q_home, q_hand, q_home, CFG)
    assert none.failure_reason == "no feasible grasp: the planner gave no candidates"


def test_grasp_selector_system_answers_each_planner_answer_once(box_observation, monkeypatch):
    import dexgrasp_system.station.grasp_selector as gs

    scenario, obs, _ = box_observation
    calls = []
    monkeypatch.setattr(gs, "select_grasp", lambda g, *a, **k: calls.append(g.request) or SelectedGrasp(g.request))
    sel = GraspSelector(CFG, scenario.q_home_panda)
    sim = Simulator(sel)
    ctx = sim.get_mutable_context()
    sel.GetInputPort("cloud").FixValue(ctx, obs)
    sel.GetInputPort("q_arm").FixValue(ctx, np.array(scenario.q_home_panda))
    sel.GetInputPort("q_hand").FixValue(ctx, np.zeros(16))
    sel.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(request=0))
    sim.AdvanceTo(0.05)
    assert calls == []
    sel.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(request=1, error="RuntimeError: boom"))
    sim.AdvanceTo(0.1)
    assert calls == []  # a planner error is the supervisor's to report; nothing to select
    sel.GetInputPort("grasps").FixValue(ctx, PlannedGrasps(BOX_GRASPS_O, BOX_GRASPS_O, request=2))
    sim.AdvanceTo(0.3)
    assert calls == [2] and sel.GetOutputPort("selection").Eval(ctx).request == 2


def test_trial_spec_refuses_bad_values_with_the_field_named():
    from dexgrasp_system.station.trial_runner import TrialSpec

    for kwargs, match in (({"yaw_deg": float("nan")}, "yaw_deg must be a finite angle"),
                          ({"seed": -1}, r"seed must be an integer in \[0, 2\*\*32\)"),
                          ({"mesh_scale": 0.0}, "mesh_scale must be > 0"),
                          ({"faults": "status.drop=0.1"}, "set with_emulator"),
                          ({"object": "box", "object_mesh": "x.obj"}, "object or object_mesh")):
        with pytest.raises(ValueError, match=match):
            TrialSpec(**kwargs)


def test_run_station_and_bench_station_both_run_the_library_entry_point(tmp_path, monkeypatch):
    """One entry point: the CLI and the bench build a TrialSpec and call trial_runner.run_trial."""
    import dexgrasp_system.bench.station as bench_station
    from dexgrasp_system import run_station
    from dexgrasp_system.station import trial_runner

    specs = []

    def fake(spec, meshcat=None):
        specs.append(spec)
        return {"success": True, "failure_reason": "", "outcome": "success", "method": spec.method,
                "object": spec.object, "yaw_deg": spec.yaw_deg, "phases_s": {}}

    monkeypatch.setattr(trial_runner, "run_trial", fake)
    assert run_station.main(["--object", "sugar_box", "--yaw", "72", "--method", "heuristic", "--seed", "3",
                             "--out", str(tmp_path), "--json"]) == 0
    row = bench_station.one_trial("dexs-bps", "goblet", 144.0, None, seed=5)
    assert row["success"] is True
    cli, bench = specs
    assert (cli.object, cli.yaw_deg, cli.method, cli.seed, cli.with_emulator) == ("sugar_box", 72.0, "heuristic", 3,
                                                                                 False)
    assert (bench.object, bench.yaw_deg, bench.method, bench.seed, bench.record) == ("goblet", 144.0, "dexs-bps", 5,
                                                                                    None)


def test_the_table_plane_in_O_is_the_plane_in_W_seen_from_O():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    X_WO = np.eye(4)
    X_WO[:3, :3], X_WO[:3, 3] = Rotation.random(random_state=1).as_matrix(), [0.5, -0.1, 0.09]
    obs = ObservedCloud(X_WO=X_WO, plane_W=(0.0, 0.0, 1.0, -0.02))  # the table at z = 0.02 in W
    p_O = rng.normal(size=(20, 3))
    p_W = p_O @ X_WO[:3, :3].T + X_WO[:3, 3]
    a, b, c, d = obs.plane_O
    np.testing.assert_allclose(p_O @ [a, b, c] + d, p_W[:, 2] - 0.02, atol=1e-12)  # signed heights agree


def test_the_planner_system_gives_the_table_plane_to_planners_that_take_it():
    from dexgrasp_system.station.planner_system import GraspPlannerSystem

    seen = []

    def plan(p_OP, plane_O=None):
        seen.append(plane_O)
        return BOX_GRASPS_O, 1.0

    plan.takes_support_plane = True
    system = GraspPlannerSystem(plan)
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    obs = _observed(1)
    system.GetInputPort("cloud").FixValue(ctx, obs)
    system.GetInputPort("trigger").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.05)
    assert seen == [obs.plane_O] and system.GetOutputPort("grasps").Eval(ctx).request == 1

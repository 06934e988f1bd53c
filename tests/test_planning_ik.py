"""Grasp feasibility IK: independent checks (forward kinematics, signed distances) of the solver's claims."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from dexgrasp_system.grasp.frames import rigid_transform_to_grasp
from dexgrasp_system.objects import ObjectSpec, build_object
from dexgrasp_system.planning import GraspFeasibility, IkConfig, load_ik_config
from dexgrasp_system.station.scenario import load_scenario

SLACK = 1e-9  # round-off only: the solver works inside the tolerances (solver_margin_fraction)
BOX = ObjectSpec(name="ik_test_box", family="box", params={"size": [0.06, 0.06, 0.12]})
X_WM_NEAR = RigidTransform([0.55, 0.0, 0.06])  # the box standing on the table in front of the Panda
X_WM_FAR = RigidTransform([1.5, 0.0, 0.06])  # beyond the Panda's ~0.85 m reach
# From above: palm (+x of H) down, fingers (+z of H) along +x of W.
R_WH_TOP = RotationMatrix(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
# Horizontal: palm along +x of W, fingers along -y of W (+y of H up).
R_WH_SIDE = RotationMatrix(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]))


Q_HOME = load_scenario().q_home_panda  # the station's home pose: the IK's second seed


@pytest.fixture(scope="module")
def box():
    return build_object(BOX)


@pytest.fixture(scope="module")
def near(box):
    return GraspFeasibility(X_WM_NEAR, box, q_home_panda=Q_HOME)


def grasp_M(X_WM: RigidTransform, R_WH: RotationMatrix, p_WH, q) -> np.ndarray:
    return rigid_transform_to_grasp(X_WM.inverse().multiply(RigidTransform(R_WH, p_WH)), q)


def open_q(f: GraspFeasibility) -> np.ndarray:
    return np.asarray(f.config.pregrasp_q_allegro)


def set_robot(f: GraspFeasibility, diagram_context, q_panda, q_allegro):
    plant = f.plant
    pc = plant.GetMyMutableContextFromRoot(diagram_context)
    q = plant.GetPositions(pc)
    q[f.arm_indices], q[f.hand_indices] = q_panda, q_allegro
    plant.SetPositions(pc, q)
    return pc


def min_distance_between(f: GraspFeasibility, pc, instances_a, instances_b) -> float:
    plant = f.plant
    query = plant.get_geometry_query_input_port().Eval(pc)

    def ids(instances):
        return {g for i in instances for b in plant.GetBodyIndices(i)
                for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}

    # Filtered pairs are left out: e.g. panda_link0, welded to the world, always overlaps the table top.
    inspector = query.inspector()
    pairs = [(ga, gb) for ga in ids(instances_a) for gb in ids(instances_b) if not inspector.CollisionFiltered(ga, gb)]
    assert pairs
    return min(query.ComputeSignedDistancePairClosestPoints(ga, gb).distance for ga, gb in pairs)


def assert_pose(f: GraspFeasibility, pc, X_WH_target: RigidTransform):
    X_WH = f.plant.CalcRelativeTransform(pc, f.plant.world_frame(), f.frame_H)
    err = np.abs(X_WH.translation() - X_WH_target.translation())
    assert np.all(err <= f.config.position_tolerance_m + SLACK), err
    angle = X_WH.rotation().InvertAndCompose(X_WH_target.rotation()).ToAngleAxis().angle()
    assert angle <= f.config.orientation_tolerance_rad + SLACK
    return X_WH


@pytest.mark.parametrize("R_WH, p_WH", [(R_WH_TOP, [0.47, 0.0, 0.17]), (R_WH_SIDE, [0.44, 0.09, 0.10])],
                         ids=["from_above", "horizontal"])
def test_reachable_grasp_is_feasible_and_the_solution_checks_out(near, R_WH, p_WH):
    f, cfg = near, near.config
    result = f.check(grasp_M(X_WM_NEAR, R_WH, p_WH, open_q(f)))
    assert result.feasible and result.reason == "ok", result
    assert result.attempts >= 3 and result.solve_ms > 0
    plant, inst = f.plant, f.scene.instances
    lo, hi = plant.GetPositionLowerLimits()[f.arm_indices], plant.GetPositionUpperLimits()[f.arm_indices]
    for q in (result.q_panda_grasp, result.q_panda_pregrasp):
        assert q.shape == (7,) and np.all(q >= lo - SLACK) and np.all(q <= hi + SLACK)

    pc = set_robot(f, f.scene.grasp_context, result.q_panda_grasp, result.q_allegro_grasp)
    X_WH = assert_pose(f, pc, RigidTransform(R_WH, p_WH))
    arm = [inst.panda, inst.mount]
    assert min_distance_between(f, pc, arm, [inst.table]) >= cfg.grasp_min_distance_m - SLACK
    assert min_distance_between(f, pc, arm, [f.scene.object_instance]) >= cfg.grasp_min_distance_m - SLACK
    assert min_distance_between(f, pc, [inst.allegro], [inst.table]) >= cfg.grasp_min_distance_m - SLACK

    pc = set_robot(f, f.scene.pregrasp_context, result.q_panda_pregrasp, result.q_allegro_pregrasp)
    X_WHpre = assert_pose(f, pc, result.X_WH_pregrasp)
    x_H = R_WH.matrix()[:, 0]  # approach axis +x of H, in W
    np.testing.assert_allclose(result.X_WH_pregrasp.translation(), np.asarray(p_WH) - cfg.pregrasp_retreat_m * x_H,
                               atol=1e-12)
    retreat = X_WHpre.translation() - X_WH.translation()
    assert abs(retreat @ x_H + cfg.pregrasp_retreat_m) <= 2 * cfg.position_tolerance_m + SLACK
    np.testing.assert_allclose(result.q_allegro_pregrasp, cfg.pregrasp_q_allegro)
    everything = [inst.table, f.scene.object_instance]
    assert min_distance_between(f, pc, [inst.allegro, *arm], everything) >= cfg.pregrasp_min_distance_m - SLACK


def test_hand_touching_the_object_is_allowed_at_the_grasp_but_not_at_the_pregrasp(near):
    # The palm sinks ~1 cm into the box top: expected contact, so hand-object pairs are filtered at the grasp.
    f, inst = near, near.scene.instances
    result = f.check(grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.12], open_q(f)))
    assert result.feasible, result
    pc = set_robot(f, f.scene.pregrasp_context, result.q_panda_grasp, result.q_allegro_grasp)
    assert min_distance_between(f, pc, [inst.allegro], [f.scene.object_instance]) < 0
    pc = set_robot(f, f.scene.pregrasp_context, result.q_panda_pregrasp, result.q_allegro_pregrasp)
    assert min_distance_between(f, pc, [inst.allegro], [f.scene.object_instance]) >= f.config.pregrasp_min_distance_m


def test_object_beyond_reach_is_unreachable(box):
    far = GraspFeasibility(X_WM_FAR, box, q_home_panda=Q_HOME)
    result = far.check(grasp_M(X_WM_FAR, R_WH_TOP, [1.42, 0.0, 0.17], open_q(far)))
    assert not result.feasible and result.reason == "unreachable"
    assert result.q_panda_grasp is None and result.q_panda_pregrasp is None


def test_hand_below_the_table_is_infeasible(near):
    result = near.check(grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, -0.05], open_q(near)))
    assert not result.feasible and result.reason in ("collision", "unreachable")


def test_a_collision_names_the_bodies_it_could_not_keep_apart(near):
    # Horizontal, H 2 cm above the table top: reachable, but the palm (10 cm wide) goes through the table.
    f = near
    result = f.check(grasp_M(X_WM_NEAR, R_WH_SIDE, [0.44, 0.09, 0.02], open_q(f)))
    assert result.reason == "collision" and result.q_panda_grasp is None
    plant, inst = f.plant, f.scene.instances
    names = {i: {plant.get_body(b).name() for b in plant.GetBodyIndices(i)} for i in (inst.table, inst.allegro)}
    a, b = result.blocking
    assert {a, b} & names[inst.table] and {a, b} & names[inst.allegro], result.blocking
    ok = f.check(grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.17], open_q(f)))
    assert ok.feasible and ok.blocking is None


class CountingSolver:
    """Wraps SNOPT and counts its solves and their initial arm guesses: an independent count of the IK's work."""

    def __init__(self, solver, f):
        self.solver, self.f, self.guesses = solver, f, []

    def Solve(self, prog, q0, options):  # noqa: N802 (Drake's name)
        self.guesses.append(np.asarray(q0)[self.f.arm_indices].copy())
        return self.solver.Solve(prog, q0, options)


@pytest.mark.parametrize("later", [0, 3])
def test_a_failing_grasp_stage_tries_the_reach_solution_then_later_stage_seeds_more(box, later):
    cfg = dataclasses.replace(load_ik_config(), later_stage_seeds=later)
    f = GraspFeasibility(X_WM_NEAR, box, cfg, q_home_panda=Q_HOME)
    f._solver = counter = CountingSolver(f._solver, f)
    result = f.check(grasp_M(X_WM_NEAR, R_WH_SIDE, [0.44, 0.09, 0.02], open_q(f)))  # the palm through the table
    assert result.reason == "collision" and result.attempts == len(counter.guesses)
    n_reach = len(counter.guesses) - 1 - later  # stage 1 stops at its first success
    assert n_reach >= 1
    stage2 = counter.guesses[n_reach:]
    q_home = np.clip(Q_HOME, f._lower[f.arm_indices], f._upper[f.arm_indices])
    # no current pose was given: stage 1's seeds are home, then the restarts; stage 2 starts from stage 1's
    # solution (not a seed of stage 1), then takes stage 1's seeds in order
    assert not any(np.allclose(stage2[0], g) for g in counter.guesses[:n_reach])
    if later:
        assert np.allclose(stage2[1], q_home)
        assert np.allclose(stage2[1:1 + n_reach], counter.guesses[:n_reach])


def test_first_feasible_skips_infeasible_candidates(near):
    q = open_q(near)
    candidates = np.stack([grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, -0.05], q),  # below the table
                           grasp_M(X_WM_NEAR, R_WH_TOP, [1.45, 0.0, 0.17], q),  # out of reach
                           grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.17], q)])
    index, result = near.first_feasible(candidates, q_panda_current=near.q_home_panda)
    assert index == 2 and result.feasible
    index, result = near.first_feasible(candidates, max_attempts=2)
    assert index is None and result.reason == "unreachable"
    assert near.first_feasible(np.zeros((0, 25))) == (None, None)


def test_bad_inputs_raise(near):
    good = grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.17], open_q(near))
    nan = good.copy()
    nan[0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        near.check(nan)
    with pytest.raises(ValueError, match="shape"):
        near.check(good[:24])
    with pytest.raises(ValueError, match="one grasp"):
        near.check(np.stack([good, good]))
    with pytest.raises(ValueError, match="NaN"):
        near.first_feasible(np.stack([good, nan]))
    with pytest.raises(ValueError, match="q_panda_current"):
        near.check(good, q_panda_current=np.zeros(6))
    with pytest.raises(ValueError, match="max_attempts"):
        near.first_feasible(good[None], max_attempts=-1)


def test_config_validates_itself(tmp_path):
    cfg = load_ik_config()
    with pytest.raises(ValueError, match="position_tolerance_m"):
        dataclasses.replace(cfg, position_tolerance_m=0.0)
    with pytest.raises(ValueError, match="pregrasp_q_allegro"):
        dataclasses.replace(cfg, pregrasp_q_allegro=(0.0,) * 15)
    for bad_seeds in (-1, 1.5):
        with pytest.raises(ValueError, match="later_stage_seeds"):
            dataclasses.replace(cfg, later_stage_seeds=bad_seeds)
    bad = tmp_path / "ik.yaml"
    bad.write_text("position_tolerance_m: 0.002\n")
    with pytest.raises(ValueError, match="missing"):
        load_ik_config(bad)
    assert isinstance(cfg, IkConfig)


def test_first_feasible_counts_the_solves_of_every_grasp_tried(near):
    good = grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.17], open_q(near))
    far = grasp_M(X_WM_NEAR, R_WH_TOP, [2.0, 0.0, 0.17], open_q(near))  # out of the Panda's reach
    unreachable, alone = near.check(far), near.check(good)
    assert not unreachable.feasible and alone.feasible
    idx, result = near.first_feasible(np.stack([far, good]))
    assert idx == 1 and result.feasible
    assert result.attempts == unreachable.attempts + alone.attempts


def test_joint_space_moves_are_checked_for_sweeping_through_the_table(near):
    from dexgrasp_system.planning.motion import joint_path_clearance

    home = np.array(near.q_home_panda)
    down = np.array([0.0, 1.5, 0.0, -0.2, 0.0, 1.6, 0.785])  # stretched forward and down: the hand in the table
    assert joint_path_clearance(near, home, home, open_q(near)) > 0  # standing still at home is clear
    d = joint_path_clearance(near, home, down, open_q(near))
    assert d < 0
    # Its depth is what Drake's own query says at the worst sample (the end, deepest in the table).
    set_robot(near, near.scene.pregrasp_context, down, open_q(near))
    query = near.scene.scene_graph.get_query_output_port().Eval(
        near.scene.scene_graph.GetMyContextFromRoot(near.scene.pregrasp_context))
    assert d <= min(p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(0.05)) + 1e-9


def test_the_joint_path_check_moves_the_fingers_as_commanded(near):
    """At a grasp pose near the object the open and the grasp's hand are at different distances from it: with
    the hand moving between them, the check sees the nearer end whichever it is, and the path reversed is
    the same path."""
    from dexgrasp_system.planning.motion import joint_path_clearance

    q = np.zeros(16)
    q[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.5
    q[12] = 0.9
    res = near.check(grasp_M(X_WM_NEAR, R_WH_SIDE, [0.44, 0.09, 0.10], q))
    assert res.feasible
    qg = res.q_panda_grasp
    d_open = joint_path_clearance(near, qg, qg, open_q(near))
    d_closed = joint_path_clearance(near, qg, qg, res.q_allegro_grasp)
    d_moving = joint_path_clearance(near, qg, qg, open_q(near), q_hand_to=res.q_allegro_grasp)
    assert abs(d_closed - d_open) > 1e-3
    assert d_moving <= min(d_open, d_closed) + 1e-9
    assert joint_path_clearance(near, qg, qg, res.q_allegro_grasp, q_hand_to=open_q(near)) == pytest.approx(
        d_moving, abs=1e-9)


def test_a_joint_space_move_must_keep_the_pregrasps_clearance(near, monkeypatch):
    """A to_above move that clears the scene by less than ik.yaml's pregrasp_min_distance_m makes the grasp
    infeasible: the arm lags its command there (0.13-0.17 rad in the station), and a move planned a few
    mm clear knocked cracker_box at 144 deg."""
    import dexgrasp_system.planning.motion as motion
    from dexgrasp_system.station.trial_motion import load_trial_config

    q = np.zeros(16)
    q[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.5
    q[12] = 0.9
    res = near.check(grasp_M(X_WM_NEAR, R_WH_SIDE, [0.44, 0.09, 0.10], q))
    min_d = near.config.pregrasp_min_distance_m
    calls = []

    def clearance(feas, qa, qb, ha, q_hand_to=None):
        calls.append((np.array(ha), None if q_hand_to is None else np.array(q_hand_to)))
        return 0.4 * min_d

    monkeypatch.setattr(motion, "joint_path_clearance", clearance)
    why = motion.plan_motion(near, res, near.q_home_panda, open_q(near), load_trial_config())
    assert isinstance(why, str) and why.startswith("the to_above move (joint space) comes within")
    assert f"keeps {100 * min_d:.1f} cm" in why
    start_hand, to_hand = calls[0]  # to_above: from the start hand to the approach hand
    np.testing.assert_array_equal(start_hand, open_q(near))
    np.testing.assert_array_equal(to_hand, res.q_allegro_pregrasp)
    monkeypatch.setattr(motion, "joint_path_clearance", lambda *a, **k: 1.1 * min_d)
    assert not isinstance(motion.plan_motion(near, res, near.q_home_panda, open_q(near), load_trial_config()), str)


def test_the_motion_takes_the_fingers_to_the_grasp_trials_preshape_before_closing(near):
    """At the grasp the approach hand (wider) becomes the grasp trial's own starting hand in preclose_s, then
    the closing target in close_ramp_s, and the arm holds the grasp pose through it (planning/motion.py)."""
    from dexgrasp_system.planning.motion import TrialMotion, plan_motion
    from dexgrasp_system.sim.protocol import load_protocol
    from dexgrasp_system.station.trial_motion import load_trial_config

    cfg = load_trial_config()
    q = np.zeros(16)
    q[[1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.5
    q[12] = 0.9
    res = near.check(grasp_M(X_WM_NEAR, R_WH_SIDE, [0.44, 0.09, 0.10], q))
    assert res.feasible
    motion = plan_motion(near, res, near.q_home_panda, open_q(near), cfg)
    assert isinstance(motion, TrialMotion)
    ends = dict(motion.phases)
    t_grasp = ends["grasp"]
    assert ends["close"] - t_grasp == pytest.approx(cfg.preclose_s + cfg.close_s)
    shape, closed = load_protocol(cfg.closing_protocol).closing_targets(res.q_allegro_grasp)
    np.testing.assert_allclose(motion.hand.value(t_grasp).ravel(), res.q_allegro_pregrasp)
    np.testing.assert_allclose(motion.hand.value(t_grasp + cfg.preclose_s).ravel(), shape)
    np.testing.assert_allclose(motion.hand.value(t_grasp + cfg.preclose_s + cfg.close_ramp_s).ravel(), closed)
    np.testing.assert_allclose(motion.hand.value(ends["close"]).ravel(), closed)
    np.testing.assert_allclose(motion.arm.value(t_grasp).ravel(), motion.arm.value(ends["close"]).ravel())
    np.testing.assert_allclose(motion.knots["hand_preshape"], shape)


def test_pregrasp_hands_are_asked_for_only_after_the_grasp_stages_pass(box):
    """A lazy pregrasp_hands (ClearingPreshape.iter_hands) is drawn from only in stage 3, and only as far as
    the IK needs: an unreachable grasp never asks; a feasible one takes the first hand and stops."""
    drawn = []

    def hands(X_WH, q_grasp):
        for k in range(3):
            drawn.append(k)
            yield np.asarray(load_ik_config().pregrasp_q_allegro)

    far = GraspFeasibility(X_WM_FAR, box, q_home_panda=Q_HOME, pregrasp_hands=hands)
    res = far.check(grasp_M(X_WM_FAR, R_WH_TOP, [1.42, 0.0, 0.17], open_q(far)))
    assert res.reason == "unreachable" and drawn == []
    np.testing.assert_array_equal(res.q_allegro_pregrasp, load_ik_config().pregrasp_q_allegro)
    near = GraspFeasibility(X_WM_NEAR, box, q_home_panda=Q_HOME, pregrasp_hands=hands)
    assert near.check(grasp_M(X_WM_NEAR, R_WH_TOP, [0.47, 0.0, 0.17], open_q(near))).feasible
    assert drawn == [0]

"""The pick-and-rotate motion: IK waypoints and the joint trajectories of one trial (planning only).

Given a feasible grasp (its grasp and pre-grasp arm poses from ``planning.ik.GraspFeasibility``), the
motion is, in this order (names are the phases the supervisor reports):
  to_above     joint space: the start pose -> a waypoint ``above_clearance_m`` above the pre-grasp
               (same hand orientation); the fingers take the pre-grasp hand meanwhile (the grasp's
               preshape, opened just enough to clear the observed cloud: planning.preshape)
  approach     joint space: above -> pre-grasp
  grasp        a straight Cartesian line of H, pre-grasp -> grasp, through ``approach_waypoints``
               IK waypoints along the approach axis (the pre-grasp hand)
  close        the fingers go (in ``preclose_s``) from the approach hand to the grasp trial's preshape,
               where that trial starts them; then their target moves (in ``close_ramp_s``) to the
               closing target of the grasp-trial protocol ``closing_protocol`` (Protocol.closing_targets:
               the grasp's joints + squeeze, clipped to the limits), as the grasp trial closes, and
               holds (``preclose_s + close_s`` in all)
  settle       hold
  lift         a straight vertical line of H, ``lift_height_m`` up, through ``lift_waypoints`` IK waypoints
  carry        joint space: -> ``carry_q_panda`` (joint 7 keeps the lift's angle, clipped so that the
               rotation stays inside its limits)
  rotate_up    panda_joint7 + rotate_rad
  rotate_down  panda_joint7 back through to - rotate_rad (twice rotate_s)
  hold         hold, then judge
Knots are joined by first-order holds (the joint PD controllers smooth them). The waypoint IK has no
collision constraint: the grasp and pre-grasp ends are collision-checked by GraspFeasibility, and the
waypoints lie on the straight segment between them (or straight above the grasp). The two joint-space
moves (to_above, approach) are checked by sampling (``joint_path_clearance``), the fingers as commanded:
one that comes closer to the table or the observed object than the pre-grasp itself may
(``pregrasp_min_distance_m``) makes the grasp infeasible.

``timing`` is the trial's timing config (station/trial_motion.TrialConfig, from controllers/trial.yaml):
any object with its fields. Every waypoint is solved by GraspFeasibility's own IK (same tolerances,
solver and options as the grasp and pre-grasp); joint limits come from its plant.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial


@dc.dataclass
class TrialMotion:
    """Joint trajectories from t = 0 (the start of the motion) and the end time of each phase."""

    arm: PiecewisePolynomial  # (7,) panda_joint1..7, rad
    hand: PiecewisePolynomial  # (16,) joint_0..15, rad
    phases: list[tuple[str, float]]  # (name, end time), in order
    knots: dict[str, np.ndarray]  # named arm poses (start, above, pregrasp, grasp, lift, carry, ...) and
    # hand poses (hand_pregrasp: the approach hand; hand_closed: the closing target)

    @property
    def duration(self) -> float:
        return self.phases[-1][1]


def waypoint_ik(feas, X_WH: RigidTransform, q_seed: np.ndarray, q_hand: np.ndarray) -> np.ndarray | None:
    """Arm pose (7,) putting H at X_WH, nearest to q_seed; None if SNOPT fails (GraspFeasibility.solve_pose)."""
    return feas.solve_pose(X_WH, q_hand, q_seed)


def _line(feas, X_from: RigidTransform, X_to: RigidTransform, n: int, q_from, q_to, q_hand, max_step):
    """Arm poses along the straight segment X_from -> X_to (same rotation): n segments, ends included."""
    qs = [np.asarray(q_from, float)]
    for k in range(1, n + 1):
        if k == n and q_to is not None:
            q = np.asarray(q_to, float)
        else:
            s = k / n
            X = RigidTransform(X_to.rotation(), (1 - s) * X_from.translation() + s * X_to.translation())
            q = waypoint_ik(feas, X, qs[-1], q_hand)
            if q is None:
                return None, f"no IK for waypoint {k}/{n}"
        step = np.abs(q - qs[-1]).max()
        if step > max_step:
            return None, f"waypoint {k}/{n} jumps {step:.2f} rad > {max_step} rad (an IK branch change)"
        qs.append(q)
    return qs, ""


def joint_path_clearance(feas, q_from, q_to, q_hand, samples: int | None = None, q_hand_to=None,
                         max_step_rad: float = 0.05) -> float:
    """Smallest signed distance (m) over the straight joint-space path q_from -> q_to (arm, rad) between any
    robot body and the table or the observed-object stand-in (the IK scene's pre-grasp context: nothing
    filtered but pairs within the hand). The hand moves from q_hand to ``q_hand_to`` (default: stays at
    q_hand) in step with the arm, as the trial's first-order holds command it. ``samples`` path segments
    (default: enough that no joint moves more than ``max_step_rad`` between samples). Negative: collides."""
    scene, plant = feas.scene, feas.plant
    ctx = scene.plant_context(scene.pregrasp_context)
    sg_ctx = scene.scene_graph.GetMyContextFromRoot(scene.pregrasp_context)
    lo, hi = plant.GetPositionLowerLimits()[feas.hand_indices], plant.GetPositionUpperLimits()[feas.hand_indices]
    qa, qb = np.asarray(q_from, float), np.asarray(q_to, float)
    ha = np.clip(np.asarray(q_hand, float), lo, hi)
    hb = ha if q_hand_to is None else np.clip(np.asarray(q_hand_to, float), lo, hi)
    if samples is None:
        samples = max(10, int(np.ceil(max(np.abs(qb - qa).max(), np.abs(hb - ha).max()) / max_step_rad)))
    q = plant.GetPositions(ctx)
    lowest = np.inf
    for s in np.linspace(0.0, 1.0, samples + 1):
        q[feas.arm_indices] = (1 - s) * qa + s * qb
        q[feas.hand_indices] = (1 - s) * ha + s * hb
        plant.SetPositions(ctx, q)
        query = scene.scene_graph.get_query_output_port().Eval(sg_ctx)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(0.05)
        if pairs:
            lowest = min(lowest, min(p.distance for p in pairs))
    return float(lowest)


def plan_motion(feas, res, q_arm0, q_hand0, cfg, protocol=None) -> TrialMotion | str:
    """The trial's trajectories for one feasible grasp ``res`` (a FeasibilityResult), or why there are none.
    ``protocol``: the closing protocol (sim.protocol), loaded from ``cfg.closing_protocol`` when not given."""
    q_arm0, q_hand0 = np.asarray(q_arm0, float), np.asarray(q_hand0, float)
    if protocol is None:
        from dexgrasp_system.sim.protocol import load_protocol

        protocol = load_protocol(cfg.closing_protocol)
    q_open, q_pre, q_grasp = res.q_allegro_pregrasp, res.q_panda_pregrasp, res.q_panda_grasp
    q_shape, q_closed = protocol.closing_targets(res.q_allegro_grasp)
    X_pre, X_grasp = res.X_WH_pregrasp, res.X_WH_grasp
    up = lambda X, dz: RigidTransform(X.rotation(), X.translation() + [0, 0, dz])  # noqa: E731
    q_above = waypoint_ik(feas, up(X_pre, cfg.above_clearance_m), q_pre, q_open)
    if q_above is None:
        return f"no IK for the waypoint {cfg.above_clearance_m} m above the pre-grasp"
    # The joint-space moves are not Cartesian lines: they can sweep the robot through the table or the
    # object. They keep the pre-grasp's own clearance (ik.yaml pregrasp_min_distance_m), the hand as
    # commanded (opening from the start hand during to_above, the approach hand during approach).
    min_d = feas.config.pregrasp_min_distance_m
    for name, (qa, qb), (ha, hb) in (("to_above", (q_arm0, q_above), (q_hand0, q_open)),
                                      ("approach", (q_above, q_pre), (q_open, q_open))):
        d = joint_path_clearance(feas, qa, qb, ha, q_hand_to=hb)
        if d < min_d:
            return (f"the {name} move (joint space) comes within {100 * d:.1f} cm of the table or the object "
                    f"(the pre-grasp keeps {100 * min_d:.1f} cm)")
    approach, why = _line(feas, X_pre, X_grasp, cfg.approach_waypoints, q_pre, q_grasp, q_open,
                          cfg.max_waypoint_step_rad)
    if approach is None:
        return f"approach line: {why}"
    lift, why = _line(feas, X_grasp, up(X_grasp, cfg.lift_height_m), cfg.lift_waypoints, q_grasp, None,
                      res.q_allegro_grasp, cfg.max_waypoint_step_rad)
    if lift is None:
        return f"lift line: {why}"
    q_lift = lift[-1]
    margin = feas.plant.GetJointByName("panda_joint7").position_upper_limits()[0] - cfg.rotate_rad
    q_carry = np.array(cfg.carry_q_panda, float)
    q_carry[6] = np.clip(q_lift[6], -margin, margin)
    q_up, q_down = q_carry.copy(), q_carry.copy()
    q_up[6] += cfg.rotate_rad
    q_down[6] -= cfg.rotate_rad

    times, arm, hand_times, hand, phases = [0.0], [q_arm0], [0.0], [q_hand0], []

    def arm_to(name, duration, *qs):
        """Moves through qs (evenly in time) during a phase of ``duration``."""
        t0 = times[-1]
        for k, q in enumerate(qs, start=1):
            times.append(t0 + duration * k / len(qs))
            arm.append(np.asarray(q, float))
        phases.append((name, times[-1]))

    def hand_at(t, q):
        hand_times.append(t)
        hand.append(np.asarray(q, float))

    arm_to("to_above", cfg.to_above_s, q_above)
    hand_at(times[-1], q_open)
    arm_to("approach", cfg.approach_s, q_pre)
    arm_to("grasp", cfg.grasp_s, *approach[1:])
    hand_at(times[-1], q_open)
    hand_at(times[-1] + cfg.preclose_s, q_shape)
    hand_at(times[-1] + cfg.preclose_s + cfg.close_ramp_s, q_closed)
    arm_to("close", cfg.preclose_s + cfg.close_s, q_grasp)
    arm_to("settle", cfg.settle_s, q_grasp)
    arm_to("lift", cfg.lift_s, *lift[1:])
    arm_to("carry", cfg.carry_s, q_carry)
    arm_to("rotate_up", cfg.rotate_s, q_up)
    arm_to("rotate_down", 2 * cfg.rotate_s, q_down)
    arm_to("hold", cfg.hold_s, q_down)
    hand_at(times[-1], q_closed)
    knots = {"start": q_arm0, "above": q_above, "pregrasp": q_pre, "grasp": q_grasp, "lift": q_lift,
             "carry": q_carry, "rotate_up": q_up, "rotate_down": q_down,
             "hand_pregrasp": np.asarray(q_open, float), "hand_preshape": q_shape, "hand_closed": q_closed}
    return TrialMotion(PiecewisePolynomial.FirstOrderHold(times, np.array(arm).T),
                       PiecewisePolynomial.FirstOrderHold(hand_times, np.array(hand).T), phases, knots)

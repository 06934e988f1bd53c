"""Grasp feasibility for the Panda + Allegro: can the arm put H at a grasp, and back off to a pre-grasp?

Frames: W world (table top z = 0, Panda base at the origin), M object mesh frame, H Allegro ``hand_root``
(palm normal +x of H, fingers along +z of H). A grasp in M is g = [p_MH | rot6d(R_MH) | q (16)], so
X_WH = X_WM . X_MH. The approach runs along +x of H; the pre-grasp H' sits ``pregrasp_retreat_m`` back
along -x of H: X_WH' = X_WH . [I | (-d, 0, 0)].

Each check is up to three SNOPT stages. Stage 1 is tried from several seeds (current arm pose, home pose,
random restarts) until one succeeds; stages 2 and 3 from the previous stage's solution, then from
``later_stage_seeds`` of those (controllers/ik.yaml):
  1. reach:    pose of H within tolerance + joint limits, no collision constraint -> else "unreachable"
  2. grasp:    stage 1 + minimum distance with hand-object pairs filtered       -> else "collision"
  3. pregrasp: retreated H, the pre-grasp hand, minimum distance on every pair, a cost |q - q_grasp|^2 so
               the arm barely moves, seeded from the grasp -> else "pregrasp_infeasible". The hands tried,
               in order: ``pregrasp_hands(X_WH, q_grasp)`` if given (e.g. planning.preshape's
               ClearingPreshape), else the config's open hand.
The collision handling is described in ``dexgrasp_system.planning.scene``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import SnoptSolver, SolverOptions

from dexgrasp_system import robot_models
from dexgrasp_system.grasp.frames import grasp_poses
from dexgrasp_system.grasp.representation import Q_SLICE, check_grasps
from dexgrasp_system.hand.kinematics import ALLEGRO_JOINT_NAMES
from dexgrasp_system.objects.model import ObjectModel
from dexgrasp_system.planning.ik_config import IkConfig, load_ik_config
from dexgrasp_system.planning.scene import IkScene, build_ik_scene

Reason = Literal["ok", "unreachable", "collision", "pregrasp_infeasible"]


@dataclass(frozen=True)
class FeasibilityResult:
    feasible: bool
    reason: Reason  # "ok" when feasible, else the first stage that failed
    q_panda_grasp: np.ndarray | None  # (7,) panda_joint1..7 at the grasp, rad; None if stage 1 or 2 failed
    q_panda_pregrasp: np.ndarray | None  # (7,) at the pre-grasp, rad; None unless feasible
    X_WH_grasp: RigidTransform  # target pose of H at the grasp
    X_WH_pregrasp: RigidTransform  # target pose of H at the pre-grasp
    q_allegro_grasp: np.ndarray  # (16,) joint_0..15 held fixed at the grasp (clipped to the URDF limits), rad
    # (16,) the hand at the pre-grasp, rad: the one stage 3 took (or tried last), from pregrasp_hands or the config's
    # open hand; the config's open hand when the check failed before stage 3 (no pre-grasp hand was asked for)
    q_allegro_pregrasp: np.ndarray
    attempts: int  # SNOPT solves over all stages and seeds
    solve_ms: float  # wall time of the whole check, ms (reported, not a guarantee)
    # For reason "collision": the names of the two bodies nearest each other (sorted) at stage 1's solution,
    # which has no distance constraint: what the arm could not keep apart. None otherwise.
    blocking: tuple[str, str] | None = None


class GraspFeasibility:
    """Arm IK for grasps on one object welded at a known pose X_WM. Build once, check many grasps.

    ``q_home_panda`` (7, rad, required: the caller's scenario's home pose) is a seed. ``rng`` draws the
    random restarts; by default ``np.random.default_rng(config.random_seed)`` (so the restarts of a check
    depend on the checks made before it). ``arm_indices`` / ``hand_indices`` index the plant's q by joint
    name (panda_joint1..7, joint_0..15); ``frame_H`` is the hand_root frame.
    The grasp's hand angles are clipped to the Allegro URDF limits before they are fixed.
    ``pregrasp_hands(X_WH, q_grasp) -> [(16,), ...]``: the pre-grasp hands to try, in order (default: the
    config's open hand alone).
    """

    def __init__(self, X_WM: RigidTransform, obj: ObjectModel, config: IkConfig | None = None, *,
                 q_home_panda, rng: np.random.Generator | None = None, pregrasp_hands=None):
        self.config = config if config is not None else load_ik_config()
        self.X_WM = RigidTransform(X_WM)
        self.scene: IkScene = build_ik_scene(self.X_WM, obj)
        plant = self.plant = self.scene.plant
        self.arm_indices = robot_models.position_indices(plant, robot_models.PANDA_JOINT_NAMES)
        self.hand_indices = robot_models.position_indices(plant, ALLEGRO_JOINT_NAMES)
        self._lower, self._upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        self.q_home_panda = self._check_arm(q_home_panda, "q_home_panda")
        q_open = np.asarray(self.config.pregrasp_q_allegro)
        lo, hi = self._lower[self.hand_indices], self._upper[self.hand_indices]
        if np.any(q_open < lo) or np.any(q_open > hi):
            raise ValueError(f"IkConfig.pregrasp_q_allegro {q_open.tolist()} is outside the Allegro joint limits "
                             f"[{lo.tolist()}, {hi.tolist()}]; edit controllers/ik.yaml")
        self._q_open = q_open
        self._pregrasp_hands = pregrasp_hands
        self._rng = rng if rng is not None else np.random.default_rng(self.config.random_seed)
        self.frame_H = plant.GetFrameByName("hand_root", self.scene.instances.allegro)
        self._solver = SnoptSolver()
        if not self._solver.available():
            raise RuntimeError("SNOPT is not available in this Drake build; the grasp IK needs it")
        self._options = SolverOptions()
        sid = self._solver.solver_id()
        self._options.SetOption(sid, "Major iterations limit", int(self.config.major_iterations_limit))
        self._options.SetOption(sid, "Major feasibility tolerance", float(self.config.major_feasibility_tolerance))
        self._options.SetOption(sid, "Major optimality tolerance", float(self.config.major_optimality_tolerance))

    # ---- public ---------------------------------------------------------------------------------

    def check(self, g_M, q_panda_current=None) -> FeasibilityResult:
        """Checks one grasp g_M (25,) in M. ``q_panda_current`` (7, rad), if given, is the first seed."""
        g = check_grasps(np.asarray(g_M, dtype=np.float64).reshape(1, -1) if np.ndim(g_M) == 1 else g_M,
                         name="grasp g_M")
        if g.shape[0] != 1:
            raise ValueError(f"check() takes one grasp of shape (25,), got {tuple(g.shape)}; "
                             "use first_feasible() for a list of candidates")
        seeds = self._seeds(q_panda_current)
        return self._check(grasp_poses(g)[0], g.numpy()[0, Q_SLICE], seeds)

    def first_feasible(self, grasps_M, max_attempts: int | None = None,
                       q_panda_current=None) -> tuple[int | None, FeasibilityResult | None]:
        """Tries grasps (B, 25) in M in order of preference; at most ``max_attempts`` of them (all if None).

        Returns (index, result) of the first feasible grasp, or (None, result of the last one tried) when
        none is feasible ((None, None) for an empty batch or max_attempts == 0). All rows are validated first.
        The returned result's ``attempts`` and ``solve_ms`` cover every grasp tried, not only its own.
        """
        g = check_grasps(grasps_M, name="grasps_M").numpy()
        if max_attempts is not None and (int(max_attempts) != max_attempts or max_attempts < 0):
            raise ValueError(f"{max_attempts=} must be a non-negative integer or None")
        X_MH = grasp_poses(g) if len(g) else np.zeros((0, 4, 4))
        n = len(g) if max_attempts is None else min(len(g), int(max_attempts))
        result, attempts, solve_ms = None, 0, 0.0
        for i in range(n):
            result = self._check(X_MH[i], g[i, Q_SLICE], self._seeds(q_panda_current))
            attempts, solve_ms = attempts + result.attempts, solve_ms + result.solve_ms
            result = dataclasses.replace(result, attempts=attempts, solve_ms=solve_ms)
            if result.feasible:
                return i, result
        return None, result

    def solve_pose(self, X_WH: RigidTransform, q_hand, q_seed) -> np.ndarray | None:
        """Arm pose (7,) putting H at X_WH with the hand fixed at q_hand, nearest to q_seed (the pre-grasp
        stage's joint cost), no collision constraint; None when SNOPT fails. The motion's waypoints use
        this, so every waypoint has the grasp IK's tolerances, solver and options."""
        hand = self.hand_indices
        q_hand = np.clip(np.asarray(q_hand, dtype=float), self._lower[hand], self._upper[hand])
        q_seed = self._check_arm(q_seed, "q_seed")
        q, _ = self._solve(self.scene.pregrasp_context, X_WH, q_hand, None, [q_seed], q_near=q_seed)
        return q

    # ---- stages ---------------------------------------------------------------------------------

    def _check(self, X_MH: np.ndarray, q_hand, seeds: list[np.ndarray]) -> FeasibilityResult:
        t0 = time.perf_counter()
        cfg = self.config
        X_WH = self.X_WM.multiply(RigidTransform(RotationMatrix(X_MH[:3, :3]), X_MH[:3, 3]))
        X_WHpre = X_WH.multiply(RigidTransform([-cfg.pregrasp_retreat_m, 0.0, 0.0]))  # H' = pre-grasp H
        hand = self.hand_indices
        q_hand = np.clip(np.asarray(q_hand, dtype=float), self._lower[hand], self._upper[hand])
        attempts = 0
        q_hand_pre = self._q_open.copy()  # until stage 3 tries the pre-grasp hands

        def done(reason, q_grasp=None, q_pre=None, blocking=None):
            return FeasibilityResult(reason == "ok", reason, q_grasp, q_pre, X_WH, X_WHpre, q_hand,
                                     q_hand_pre, attempts, 1e3 * (time.perf_counter() - t0), blocking)

        scene = self.scene
        q_reach, n = self._solve(scene.grasp_context, X_WH, q_hand, None, seeds)
        attempts += n
        if q_reach is None:
            return done("unreachable")
        later = seeds[:int(cfg.later_stage_seeds)]  # after the previous stage's solution (ik.yaml)
        q_grasp, n = self._solve(scene.grasp_context, X_WH, q_hand, cfg.grasp_min_distance_m, [q_reach, *later])
        attempts += n
        if q_grasp is None:
            return done("collision", blocking=self._closest_bodies(scene.grasp_context, q_reach, q_hand))
        q_pre = None
        # the pre-grasp hands are asked for only now, and one at a time (pregrasp_hands may be lazy, as
        # ClearingPreshape.iter_hands is): a grasp that fails stage 1 or 2 never pays for them
        hands_pre = [self._q_open.copy()] if self._pregrasp_hands is None else (
            np.clip(np.asarray(h, dtype=float), self._lower[hand], self._upper[hand])
            for h in self._pregrasp_hands(X_WH, q_hand))
        for q_hand_pre in hands_pre:
            q_pre, n = self._solve(scene.pregrasp_context, X_WHpre, q_hand_pre, cfg.pregrasp_min_distance_m,
                                   [q_grasp, *later], q_near=q_grasp)
            attempts += n
            if q_pre is not None:
                break
        if q_pre is None:
            return done("pregrasp_infeasible", q_grasp)
        return done("ok", q_grasp, q_pre)

    def _solve(self, diagram_context, X_WH: RigidTransform, q_hand: np.ndarray, min_distance: float | None,
               seeds: list[np.ndarray], q_near: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
        """One IK program, tried from each seed in turn. Returns (q_panda (7,) or None, solves made)."""
        cfg, plant = self.config, self.plant
        ik = InverseKinematics(plant, self.scene.plant_context(diagram_context), with_joint_limits=True)
        q, prog = ik.q(), ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(q_hand, q_hand, q[self.hand_indices])  # hand joints fixed
        tighter, looser = 1 - cfg.solver_margin_fraction, 1 + cfg.solver_margin_fraction  # see ik.yaml
        p_WH, tol = X_WH.translation(), tighter * cfg.position_tolerance_m
        ik.AddPositionConstraint(self.frame_H, np.zeros(3), plant.world_frame(), p_WH - tol, p_WH + tol)
        ik.AddOrientationConstraint(plant.world_frame(), X_WH.rotation(), self.frame_H, RotationMatrix(),
                                    tighter * cfg.orientation_tolerance_rad)
        if min_distance is not None:
            ik.AddMinimumDistanceLowerBoundConstraint(looser * min_distance, cfg.influence_distance_offset_m)
        if q_near is not None and cfg.pregrasp_joint_cost_weight > 0:
            prog.AddQuadraticErrorCost(cfg.pregrasp_joint_cost_weight * np.eye(7), q_near, q[self.arm_indices])
        q0 = np.zeros(plant.num_positions())
        q0[self.hand_indices] = q_hand
        for k, seed in enumerate(seeds, start=1):
            q0[self.arm_indices] = seed
            result = self._solver.Solve(prog, q0, self._options)
            if result.is_success():
                return result.GetSolution(q)[self.arm_indices], k
        return None, len(seeds)

    # ---- helpers --------------------------------------------------------------------------------

    def _closest_bodies(self, diagram_context, q_panda, q_hand) -> tuple[str, str] | None:
        """The pair of bodies nearest each other (unfiltered pairs of this context) with the arm at q_panda
        and the hand at q_hand: what a 'collision' failure could not clear. Leaves the context's arm pose
        changed (every solve sets its own initial guess)."""
        plant = self.plant
        pc = self.scene.plant_context(diagram_context)
        q = plant.GetPositions(pc)
        q[self.arm_indices], q[self.hand_indices] = q_panda, q_hand
        plant.SetPositions(pc, q)
        query = plant.get_geometry_query_input_port().Eval(pc)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(self.config.grasp_min_distance_m)
        if not pairs:
            return None
        inspector = query.inspector()
        worst = min(pairs, key=lambda p: p.distance)
        names = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name() for g in (worst.id_A, worst.id_B)]
        return tuple(sorted(names))

    def _seeds(self, q_panda_current) -> list[np.ndarray]:
        lo, hi = self._lower[self.arm_indices], self._upper[self.arm_indices]
        seeds = [] if q_panda_current is None else [self._check_arm(q_panda_current, "q_panda_current")]
        seeds.append(self.q_home_panda)
        seeds += [self._rng.uniform(lo, hi) for _ in range(int(self.config.num_random_restarts))]
        return seeds

    def _check_arm(self, q, name: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be 7 finite Panda joint angles (rad), got shape {q.shape}")
        return np.clip(q, self._lower[self.arm_indices], self._upper[self.arm_indices])

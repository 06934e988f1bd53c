"""The pick-and-rotate trial: observe -> plan -> IK -> approach -> close -> lift -> rotate -> judge.

The trial runs on any station that exports the DESIGN port names; judging reads ``sim_only.body_poses``
and so needs the simulated station. The planner is a collaborator: any callable
``plan(p_OP (N, 3)) -> (grasps_O (B, 25) best first, planner_ms)``; ``cloud_heuristic_planner`` is the
stand-in used until trained weights ship, and ``GraspPlanner.plan`` plugs in unchanged.
Timing and judging numbers live in ``controllers/trial.yaml``.
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh
import yaml
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from dexgrasp_system import paths
from dexgrasp_system.grasp.frames import grasp_poses, transform_grasps
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec
from dexgrasp_system.perception.segmentation import SegmentationError, load_segmentation_config, segment_object
from dexgrasp_system.planning.ik import GraspFeasibility

TRIAL_CONFIG = paths.CONTROLLERS_DIR / "trial.yaml"


@dc.dataclass(frozen=True)
class TrialConfig:
    approach_s: float
    grasp_s: float
    close_s: float
    settle_s: float
    squeeze_rad: float
    squeeze_joints: tuple[int, ...]
    lift_s: float
    lift_height_m: float
    rotate_s: float
    rotate_rad: float
    success_min_lift_m: float
    success_max_hand_distance_m: float

    def __post_init__(self):
        for f in dc.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not v > 0:
                raise ValueError(f"trial config: {f.name}={v} must be > 0")


def load_trial_config(path: str | Path = TRIAL_CONFIG) -> TrialConfig:
    raw = yaml.safe_load(paths.require_file(path, "trial config").read_text())
    raw["squeeze_joints"] = tuple(raw["squeeze_joints"])
    return TrialConfig(**{k: (float(v) if isinstance(v, int | float) and k != "squeeze_joints" else v)
                          for k, v in raw.items()})


def cloud_object(p_OP: np.ndarray, X_WO: np.ndarray, name: str = "observed") -> ObjectModel:
    """A solid stand-in for the seen object, in O: the hull of the cloud and its shadow on the table (z = 0 in W).

    Used for collision checks in IK and by the heuristic planner; never for judging.
    """
    R_WO, p_WO = X_WO[:3, :3], X_WO[:3, 3]
    p_WP = p_OP @ R_WO.T + p_WO
    shadow_W = p_WP.copy()
    shadow_W[:, 2] = 0.0
    pts_O = (np.concatenate([p_WP, shadow_W]) - p_WO) @ R_WO
    hull = trimesh.convex.convex_hull(pts_O)
    mass = 0.3
    return ObjectModel(ObjectSpec(name, "observed_hull"), hull, [np.asarray(hull.vertices)], mass,
                       hull.moment_inertia * (mass / hull.mass) if hull.volume > 0 else np.eye(3) * 1e-4)


def cloud_heuristic_planner(X_WO: np.ndarray, num_grasps: int = 8, seed: int = 0) -> Callable:
    """A learning-free stand-in planner: enclosing grasps on the cloud's hull, from above and the sides.

    Grasps whose palm would face upwards (approach from below the table) are dropped; the rest are
    ordered by how much the approach points down, then by height of the hand.
    """
    from dexgrasp_system.sim.sanity import heuristic_grasps

    def plan(p_OP):
        t0 = time.perf_counter()
        obj = cloud_object(p_OP, X_WO)
        g_O = heuristic_grasps(obj, num_grasps, np.random.default_rng(seed))
        X_WH = X_WO[None] @ grasp_poses(g_O)
        down = -X_WH[:, 2, 0]  # approach (+x of H) . (-z of W)
        keep = (down > -0.2) & (X_WH[:, 2, 3] > 0.03)
        order = np.argsort(-down[keep])
        return g_O[keep][order], 1000 * (time.perf_counter() - t0)

    return plan


def _station_with_commands(station):
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    hold = PiecewisePolynomial(np.zeros((7, 1)))
    arm = builder.AddSystem(TrajectorySource(hold))
    hand = builder.AddSystem(TrajectorySource(PiecewisePolynomial(np.zeros((16, 1)))))
    builder.Connect(arm.get_output_port(), st.GetInputPort("panda.position_commanded"))
    builder.Connect(hand.get_output_port(), st.GetInputPort("allegro.position_commanded"))
    for name in ("sim_only.body_poses", "camera0.point_cloud", "panda.state_estimated"):
        builder.ExportOutput(st.GetOutputPort(name), name)
    return builder.Build(), arm, hand


def _spline(times, knots) -> PiecewisePolynomial:
    return PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.asarray(knots).T)


def run_trial(station, scenario, plan: Callable | None = None, config: TrialConfig | None = None,
              meshcat=None, seed: int = 0) -> dict:
    """Runs one trial on a built SimStation; returns the DESIGN summary dict (plus extra keys)."""
    cfg = config or load_trial_config()
    t_start = time.perf_counter()
    diagram, arm_src, hand_src = _station_with_commands(station)
    q_home, q_hand_home = np.array(scenario.q_home_panda), np.array(scenario.q_home_allegro)
    arm_src.UpdateTrajectory(PiecewisePolynomial(q_home[:, None]))
    hand_src.UpdateTrajectory(PiecewisePolynomial(q_hand_home[:, None]))
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant, pctx = station.plant, station.plant.GetMyContextFromRoot(ctx)
    body = plant.GetBodyByName(scenario.object.name, station.object_instance)
    p_WM0 = plant.EvalBodyPoseInWorld(pctx, body).translation()
    out = {"success": False, "failure_reason": "", "planner_ms": None, "ik_ms": None, "ik_attempts": 0,
           "num_candidates": 0, "chosen_index": None}

    def finish(reason=""):
        out["failure_reason"] = reason
        out["success"] = not reason
        out["trial_wall_s"] = time.perf_counter() - t_start
        out["sim_time_s"] = ctx.get_time()
        return out

    # Observe.
    cloud = diagram.GetOutputPort("camera0.point_cloud").Eval(ctx).xyzs().T
    try:
        obs = segment_object(cloud, station.X_WC, load_segmentation_config(), np.random.default_rng(seed))
    except SegmentationError as e:
        return finish(f"perception: {e}")
    out["object_points"] = obs.num_points
    # Plan.
    plan = plan or cloud_heuristic_planner(obs.X_WO, seed=seed)
    grasps_O, out["planner_ms"] = plan(obs.p_OP)
    out["num_candidates"] = len(grasps_O)
    if not len(grasps_O):
        return finish("planner: no grasp candidates")
    # Feasibility, on a hull of the cloud standing in for the object.
    t0 = time.perf_counter()
    feas = GraspFeasibility(RigidTransform(obs.X_WO), cloud_object(obs.p_OP, obs.X_WO), q_home_panda=q_home)
    idx, res = feas.first_feasible(grasps_O, q_panda_current=q_home)
    out["ik_ms"] = 1000 * (time.perf_counter() - t0)
    out["ik_attempts"] = res.attempts if res is not None else 0
    if idx is None:
        return finish(f"ik: none of {len(grasps_O)} grasps is feasible (last: {res.reason if res else 'n/a'})")
    out["chosen_index"] = int(idx)
    g_O = grasps_O[idx]
    # Lift: the same hand pose raised in W.
    X_WH = res.X_WH_grasp.GetAsMatrix4()
    X_lift = X_WH.copy()
    X_lift[2, 3] += cfg.lift_height_m
    g_lift_O = transform_grasps(np.linalg.inv(obs.X_WO) @ X_lift @ np.linalg.inv(X_WH) @ obs.X_WO, g_O[None])[0]
    lift = feas.check(g_lift_O, q_panda_current=res.q_panda_grasp)
    if lift.q_panda_grasp is None:
        return finish(f"ik: lift pose {lift.reason}")
    q_grasp, q_pre, q_lift = res.q_panda_grasp, res.q_panda_pregrasp, lift.q_panda_grasp
    lo7, hi7 = -2.8973, 2.8973
    q_up = q_lift.copy()
    q_up[6] = np.clip(q_lift[6] + cfg.rotate_rad, lo7, hi7)
    q_down = q_lift.copy()
    q_down[6] = np.clip(q_lift[6] - cfg.rotate_rad, lo7, hi7)
    squeeze = np.zeros(16)
    squeeze[list(cfg.squeeze_joints)] = cfg.squeeze_rad
    q_closed = res.q_allegro_grasp + squeeze
    q_open = res.q_allegro_pregrasp
    t = np.cumsum([0, cfg.approach_s, cfg.grasp_s, cfg.close_s + cfg.settle_s, cfg.lift_s, cfg.rotate_s,
                   2 * cfg.rotate_s, cfg.settle_s])
    arm_src.UpdateTrajectory(_spline(t, [q_home, q_pre, q_grasp, q_grasp, q_lift, q_up, q_down, q_down]))
    t_close = t[2] + cfg.close_s
    hand_src.UpdateTrajectory(_spline([0, t[1], t[2], t_close, t[-1]],
                                      [q_hand_home, q_open, q_open, q_closed, q_closed]))
    out["phases_s"] = {"pregrasp": t[1], "grasp": t[2], "lift_start": t[3], "lift_end": t[4], "end": t[-1]}
    if meshcat is not None and station.visualizer is not None:
        from dexgrasp_system import viz

        viz.draw_cloud(meshcat, "trial/cloud_O", obs.p_OP, X_WF=obs.X_WO)
        viz.draw_hands(meshcat, "trial/top_grasps", grasps_O[:5], X_WF=obs.X_WO)
        viz.draw_hands(meshcat, "trial/chosen", g_O[None], X_WF=obs.X_WO, colors=[viz.GREEN])
        station.visualizer.StartRecording()
    H = plant.GetFrameByName("hand_root")

    def held(min_lift):
        p_WM = plant.EvalBodyPoseInWorld(pctx, body).translation()
        p_WH = plant.CalcRelativeTransform(pctx, plant.world_frame(), H).translation()
        return p_WM[2] - p_WM0[2] >= min_lift and np.linalg.norm(p_WM - p_WH) <= cfg.success_max_hand_distance_m

    sim.AdvanceTo(t[4])
    if not held(cfg.success_min_lift_m):
        return finish("dropped: not in the hand after the lift")
    sim.AdvanceTo(t[-1])
    if meshcat is not None and station.visualizer is not None:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
    if not held(cfg.success_min_lift_m):
        return finish("dropped: lost during the rotation")
    return finish("")

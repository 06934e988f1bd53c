"""The execution ceiling: a planner that knows the answer (simulation only).

``oracle`` plans with the committed dataset's own ``strict``-held grasps of the object on the table
(its shard, grasps in the mesh frame M), moved to the observation frame O with the simulator's true
object pose: X_OH = X_OW . X_WM . X_MH. Those grasps held in the hand-only grasp trial, so a station
trial that drops one measures the execution (IK, motion, closing, lift), not the planner. The
object's supplement of table-ready held grasps (data/oracle_grasps.py: synthesised from above and
the sides, where the shard's come from anywhere) joins them. Order: synthesised grasps by synthesis
energy (lowest first), then jittered ones by initial penetration.

It needs ground truth, so it refuses the hardware station, and objects without a shard.

``complete_cloud_plan_factory`` uses the same ground truth another way: it hands a planner the points of
the object's whole mesh, in O, instead of the camera's view (``run_station --complete-cloud``, for
UniDexGrasp, which plans on complete clouds; simulation only).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.oracle_grasps import read_oracle_grasps
from dexgrasp_system.data.shards import SOURCE_SYNTHESISED, find_shards, read_shard
from dexgrasp_system.grasp.frames import transform_grasps

ORACLE = "oracle"
ORACLE_PROTOCOL = "strict"


class OracleError(ValueError):
    """The oracle cannot plan here (hardware, or no shard for the object); the message says why."""


def held_grasps_M(object_name: str, root=None) -> np.ndarray:
    """The object's ``strict``-held grasps (N, 25) in M, best first (see the module docstring)."""
    root = default_root() if root is None else root
    found = [p for _, p in find_shards(root) if p.stem == object_name]
    if not found:
        raise OracleError(f"--method {ORACLE}: object '{object_name}' has no dataset shard under "
                          f"{root}/shards; the oracle replays a shard's held grasps (the ycb_like, train and "
                          "test objects have them; a mesh file does not)")
    shard = read_shard(found[0])
    held = np.flatnonzero(shard.labels[ORACLE_PROTOCOL])
    synth = shard.source[held] == SOURCE_SYNTHESISED
    grasps, pen = shard.grasps_M[held], shard.pen_m[held]
    energy = np.where(synth, shard.energies["total"][held], np.inf)
    extra = read_oracle_grasps(object_name, root)
    if extra is not None and len(extra["grasps_M"]):
        grasps = np.concatenate([grasps, extra["grasps_M"]])
        energy, pen = np.concatenate([energy, extra["energy_total"]]), np.concatenate([pen, extra["pen_m"]])
    if not len(grasps):
        raise OracleError(f"--method {ORACLE}: '{object_name}' has no {ORACLE_PROTOCOL}-held grasp in its shard "
                          "or its oracle supplement (python -m dexgrasp_system.data.oracle_grasps)")
    order = np.lexsort((pen, energy))  # synthesised (finite energy) by energy, then jittered by penetration
    return np.asarray(grasps[order], dtype=np.float64)


def true_X_WM(station, scenario, what: str) -> np.ndarray:
    """The object's pose at rest, before the trial, from the simulator (OracleError on the hardware)."""
    if not station.diagram.HasOutputPort("sim_only.body_poses"):
        raise OracleError(f"{what} is simulation only: it reads the true object pose, which the hardware "
                          "station does not have")
    body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
    return station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4()


def oracle_plan_factory(station, scenario, root=None) -> Callable:
    """``plan_factory(X_WO) -> plan(p_OP)`` for GraspPlannerSystem, on a simulated station (sim only)."""
    X_WM = true_X_WM(station, scenario, f"--method {ORACLE}")
    g_M = held_grasps_M(scenario.object.name, root)

    def factory(X_WO):
        g_O = transform_grasps(np.linalg.inv(np.asarray(X_WO)) @ X_WM, g_M)

        def plan(p_OP):
            t0 = time.perf_counter()
            return g_O.copy(), 1000 * (time.perf_counter() - t0)

        return plan

    return factory


def complete_cloud_plan_factory(station, scenario, plan: Callable) -> Callable:
    """``plan_factory(X_WO) -> plan(p_OP)`` that calls ``plan`` with the object's complete cloud in O
    (perception/complete.py: the whole mesh surface through the true X_WM) instead of the camera's p_OP."""
    from dexgrasp_system.perception.complete import complete_cloud_M, points_in_O

    X_WM = true_X_WM(station, scenario, "--complete-cloud")
    if station.object_model is None:
        raise OracleError("--complete-cloud needs the object's mesh; the station YAML's own box has none "
                          "(pick a library object or a mesh file)")
    p_MQ = complete_cloud_M(station.object_model.mesh)

    def factory(X_WO):
        p_OQ = points_in_O(p_MQ, np.linalg.inv(X_WM) @ np.asarray(X_WO))  # X_MO = X_MW X_WO

        def plan_complete(p_OP, plane_O=None):
            return plan(p_OQ, plane_O)

        plan_complete.takes_support_plane = True
        return plan_complete

    return factory

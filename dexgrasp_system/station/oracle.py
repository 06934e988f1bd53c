"""The execution ceiling: a planner that knows the answer (simulation only).

``oracle`` plans with the committed dataset's own ``strict``-held grasps of the object on the table
(its shard, grasps in the mesh frame M), moved to the observation frame O with the simulator's true
object pose: X_OH = X_OW . X_WM . X_MH. Those grasps held in the hand-only grasp trial, so a station
trial that drops one measures the execution (IK, motion, closing, lift), not the planner. The
object's supplement of table-ready held grasps (data/oracle_grasps.py: synthesised from above and
the sides, where the shard's come from anywhere) joins them. Order: synthesised grasps by synthesis
energy (lowest first), then jittered ones by initial penetration.

``oracle-sustained`` keeps only those of them that also hold the object under its own weight closed on
a table and hanging as long as the station carries it (sim/table_hold.py; the check is computed once
per object by ``python -m dexgrasp_system.station.oracle_sustained`` and committed next to the
supplement, ``data/grasps/oracle/<object>_sustained.json``). The ``strict`` trial pushes for 0.3 s
on a floating object; grasps that pass it and then creep out under a sustained load are a property
of the data, which the ceiling should not charge to the execution.

It needs ground truth, so it refuses the hardware station, and objects without a shard.

``complete_cloud_plan_factory`` uses the same ground truth another way: it hands a planner the points of
the object's whole mesh, in O, instead of the camera's view (``run_station --complete-cloud``, for
UniDexGrasp, which plans on complete clouds; simulation only).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable

import numpy as np

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.oracle_grasps import oracle_dir, read_oracle_grasps
from dexgrasp_system.data.shards import SOURCE_SYNTHESISED, find_shards, read_shard
from dexgrasp_system.grasp.frames import transform_grasps

ORACLE = "oracle"
ORACLE_SUSTAINED = "oracle-sustained"
ORACLE_METHODS = (ORACLE, ORACLE_SUSTAINED)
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


def grasps_fingerprint(g: np.ndarray) -> str:
    """sha256 of the grasps (N, 25) as float64: ties a sustained-hold check to the grasps it checked."""
    return hashlib.sha256(np.ascontiguousarray(g, dtype=np.float64).tobytes()).hexdigest()


def sustained_path(object_name: str, root=None):
    return oracle_dir(root) / f"{object_name}_sustained.json"


def sustained_grasps_M(object_name: str, root=None) -> np.ndarray:
    """held_grasps_M restricted to those that passed the sustained-hold check (module docstring)."""
    g = held_grasps_M(object_name, root)
    path = sustained_path(object_name, root)
    cmd = f"python -m dexgrasp_system.station.oracle_sustained --objects {object_name}"
    if not path.is_file():
        raise OracleError(f"--method {ORACLE_SUSTAINED}: '{object_name}' has no sustained-hold check ({path}); "
                          f"run `{cmd}`")
    check = json.loads(path.read_text())
    if check.get("grasps_sha256") != grasps_fingerprint(g) or len(check.get("held", ())) != len(g):
        raise OracleError(f"--method {ORACLE_SUSTAINED}: {path} checked other grasps than '{object_name}' has "
                          f"now (its shard or supplement changed); run `{cmd}` again")
    keep = np.asarray(check["held"], bool)
    if not keep.any():
        raise OracleError(f"--method {ORACLE_SUSTAINED}: none of the {len(g)} {ORACLE_PROTOCOL}-held grasps of "
                          f"'{object_name}' held under a sustained load ({path})")
    return g[keep]


def true_X_WM(station, scenario, what: str) -> np.ndarray:
    """The object's pose at rest, before the trial, from the simulator (OracleError on the hardware)."""
    if not station.diagram.HasOutputPort("sim_only.body_poses"):
        raise OracleError(f"{what} is simulation only: it reads the true object pose, which the hardware "
                          "station does not have")
    body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
    return station.plant.GetDefaultFloatingBaseBodyPose(body).GetAsMatrix4()


def oracle_plan_factory(station, scenario, root=None, method: str = ORACLE) -> Callable:
    """``plan_factory(X_WO) -> plan(p_OP)`` for GraspPlannerSystem, on a simulated station (sim only).
    ``method``: ``oracle`` (every held grasp) or ``oracle-sustained`` (those that passed the check)."""
    if method not in ORACLE_METHODS:
        raise OracleError(f"unknown oracle method {method!r}; one of {', '.join(ORACLE_METHODS)}")
    X_WM = true_X_WM(station, scenario, f"--method {method}")
    pick = held_grasps_M if method == ORACLE else sustained_grasps_M
    g_M = pick(scenario.object.name, root)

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

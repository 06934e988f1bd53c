"""``bench trials``: grasp-trial simulator throughput, per protocol and object family.

Workload: heuristic enclosing grasps (sim/sanity.py) on objects of the `test` set, a mix of grasps
that hold and grasps that fail early. One process, one core: trials per second per core is
1 / mean wall time per trial. Build time of the simulator is reported separately.
"""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from dexgrasp_system.bench.common import write_report
from dexgrasp_system.objects import build_object, object_set
from dexgrasp_system.sim.sanity import heuristic_grasps
from dexgrasp_system.sim.trial import GraspTrialSimulator

PRIMITIVE = ("box", "cylinder", "sphere", "capsule", "ellipsoid", "frustum", "superquadric", "convex_hull")
COMPOSITE = ("mug", "bottle", "goblet", "plane", "spray_bottle")


def _objects(families, per_family: int):
    specs = object_set("test")
    chosen = []
    for fam in families:
        chosen += [s for s in specs if s.family == fam][:per_family]
    return chosen


def run(quick: bool = False, json_path=None, mesh_dir=None) -> dict:
    import torch

    torch.set_num_threads(1)  # per-core figures: keep the grasp heuristic and FK on one thread too
    per_family = 1 if quick else 2
    grasps_per_object = 4 if quick else 10
    families = (("primitive", ("box", "cylinder", "sphere") if quick else PRIMITIVE),
                ("composite", ("mug", "bottle") if quick else COMPOSITE))
    rng = np.random.default_rng(0)
    rows = []
    work = [(group, spec) for group, fams in families for spec in _objects(fams, per_family)]
    results = {}
    for group, spec in tqdm(work, desc="bench trials", unit="object"):
        obj = build_object(spec)
        grasps = heuristic_grasps(obj, grasps_per_object, rng)
        for protocol in ("strict", "dexdiffuser"):
            t0 = time.perf_counter()
            sim = GraspTrialSimulator(obj, protocol)
            build_s = time.perf_counter() - t0
            r = sim.run(grasps)
            results.setdefault((protocol, group, spec.family), []).append((r, build_s, len(obj.convex_pieces_M)))
    def row(protocol, group, family, items):
        wall = np.concatenate([r.wall_time_s for r, _, _ in items])
        sim_t = np.concatenate([r.sim_time_s for r, _, _ in items])
        success = np.concatenate([r.success for r, _, _ in items])
        full = success  # a held grasp runs every phase; failures stop early
        return {
            "protocol": protocol, "object_family": family, "family_group": group,
            "trials_per_s_per_core": float(1.0 / wall.mean()),
            "median_wall_s": float(np.median(wall)),
            "sim_time_s": float(np.mean(sim_t)),
            "full_trials_per_s_per_core": float(1.0 / wall[full].mean()) if full.any() else float("nan"),
            "realtime_factor_full_trial": float(np.median(sim_t[full] / wall[full])) if full.any() else float("nan"),
            "heuristic_success_rate": float(success.mean()), "trials": int(len(wall)),
            "build_s": float(np.mean([b for _, b, _ in items])),
            "convex_pieces": float(np.mean([n for _, _, n in items])),
        }

    for (protocol, group, family), items in results.items():
        rows.append(row(protocol, group, family, items))
    for protocol in ("strict", "dexdiffuser"):
        for group, _ in families:
            items = sum((v for (p, g, _), v in results.items() if p == protocol and g == group), [])
            rows.append(row(protocol, group, f"all {group}", items))
    notes = ("Workload: heuristic enclosing grasps (close-until-contact from random approaches), so a mix of "
             "holding grasps (every phase simulated) and early failures (penetration cap, lost while closing, "
             "first failed push). `full_trials_per_s_per_core` counts only held grasps, which run every phase. "
             "Success rates describe that heuristic, not any planner.")
    return write_report("trials", rows, json_path, notes,
                        columns=["protocol", "object_family", "trials_per_s_per_core", "median_wall_s", "sim_time_s",
                                 "full_trials_per_s_per_core", "realtime_factor_full_trial",
                                 "heuristic_success_rate", "trials"])

"""Probe: how many of a planner's grasps clear the table, on the station's own view of an object?

Runs one station trial of the object at the yaw (to capture the cloud in O and the table plane in O that the
planner gets, through the trial's own plan callable), then plans ``--num`` grasps per seed and method on that
cloud and counts those the station's table check keeps (planning/grasp_filter.PlaneFilter: the selector's
TableFilter, for the plane in O). It also prints the mean of each hand axis along the table's upward normal:
about 0 on every axis means the grasps ignore where the table is. The captured view is cached in --cache.

  python tools/table_clear_probe.py --object toy_plane --yaw 0 --methods dexs-bps-ddpms --num 1000 --seeds 3
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def capture_view(obj: str, yaw: float, cache: Path, weights: str | None):
    """(p_OP (N, 3), plane_O (4,)) the planner got in a station trial of ``obj`` at ``yaw``, cached."""
    from dexgrasp_system.station import trial_runner as tr

    path = cache / f"{obj}_{yaw:g}.npz"
    if path.is_file():
        with np.load(path) as z:
            return z["p_OP"], z["plane_O"]
    got = {}
    make = tr.make_planner

    def capturing(method, seed, weights=None, info=None):
        plan = make(method, seed, weights, info)

        def wrapped(p_OP, plane_O=None):
            got["p_OP"], got["plane_O"] = np.asarray(p_OP), np.asarray(plane_O)
            return plan(p_OP, plane_O)

        wrapped.takes_support_plane = True
        return wrapped

    tr.make_planner = capturing
    try:
        tr.run_trial(tr.TrialSpec(object=obj, yaw_deg=yaw, method="dexs-bps-ddpms", seed=0, weights=weights))
    finally:
        tr.make_planner = make
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, **got)
    return got["p_OP"], got["plane_O"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--object", default="toy_plane")
    ap.add_argument("--yaw", type=float, default=0.0)
    ap.add_argument("--methods", default="dexs-bps-ddpms")
    ap.add_argument("--num", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--weights", default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/dexgrasp_table_clear_probe"))
    a = ap.parse_args()

    from dexgrasp_system.grasp.frames import grasp_poses
    from dexgrasp_system.planning import GraspPlanner
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR
    from dexgrasp_system.station.trial_runner import table_filter_factory

    p_OP, plane_O = capture_view(a.object, a.yaw, a.cache, a.weights)
    keep = table_filter_factory()(plane_O).keep
    planner = GraspPlanner.shared(a.weights or DEFAULT_WEIGHTS_DIR)
    print(f"`{a.object}` at yaw {a.yaw:g}: the table's normal in O {np.round(plane_O[:3], 3).tolist()}\n")
    print("| method | seed | grasps | clear the table | mean of the hand's x, y, z axes along the table's normal "
          "(all / those that clear) | ms |")
    print("|---|---|---|---|---|---|")
    for m in a.methods.split(","):
        for seed in range(a.seeds):
            t0 = time.perf_counter()
            g = planner.plan(p_OP.astype(np.float32), num_grasps=a.num, method=m, seed=seed,
                             support_plane_O=plane_O).grasps_O
            ms = 1000 * (time.perf_counter() - t0)
            k = keep(g)
            up = np.einsum("bij,i->bj", grasp_poses(np.asarray(g, float))[:, :3, :3], plane_O[:3])
            clear = np.round(up[k].mean(0), 2).tolist() if k.any() else "-"
            print(f"| {m} | {seed} | {len(g)} | {int(k.sum())} ({100 * k.mean():.1f} %) | "
                  f"{np.round(up.mean(0), 2).tolist()} / {clear} | {ms:.0f} |", flush=True)


if __name__ == "__main__":
    main()

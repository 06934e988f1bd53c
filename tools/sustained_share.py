"""Probe: what share of the dataset's `strict`-held grasps also hold the object under its own weight after
closing on a table (sim/table_hold.py, the station's 9 s), on objects of one set? Only grasps whose hand
clears the table plane at the object's base (planning/grasp_filter.TableFilter, as the station's filter)
are checked: the others cannot be executed on a table at all. Every ``--every``-th shard of the set, in
order, at most ``--grasps`` held grasps each (lowest synthesis energy first). A measurement of the data;
nothing reads its result.

  python tools/sustained_share.py --set train --every 25 --grasps 30
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", default="train")
    ap.add_argument("--every", type=int, default=25, help="take every N-th shard of the set")
    ap.add_argument("--grasps", type=int, default=30, help="at most this many held grasps per object")
    a = ap.parse_args()

    from dexgrasp_system.data.manifest import default_root
    from dexgrasp_system.data.shards import SOURCE_SYNTHESISED, find_shards, read_shard
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.planning.grasp_filter import TableFilter
    from dexgrasp_system.planning.ik_config import load_ik_config
    from dexgrasp_system.sim.protocol import load_protocol
    from dexgrasp_system.sim.table_hold import TableHoldTrial
    from dexgrasp_system.station.oracle_sustained import station_hold_times

    settle_s, hang_s = station_hold_times()
    protocol = load_protocol("strict")
    retreat_m = load_ik_config().pregrasp_retreat_m
    shards = [p for s, p in find_shards(default_root(), [a.set])][:: a.every]
    print("| object | strict-held | clear of the table | sustained | share |\n|---|---|---|---|---|", flush=True)
    tot = np.zeros(3, int)
    for path in shards:
        t0 = time.perf_counter()
        shard = read_shard(path)
        held = np.flatnonzero(shard.labels["strict"] & (shard.source == SOURCE_SYNTHESISED))
        held = held[np.argsort(shard.energies["total"][held])][: a.grasps]
        obj = build_object(find_object(path.stem))
        z_base = float(obj.mesh.bounds[0][2])
        g = shard.grasps_M[held].astype(np.float64)
        table = TableFilter((0.0, 0.0, 1.0, -z_base), retreat_m, protocol.closing_targets)
        clear = g[table.check(g).keep] if len(g) else g
        trial = TableHoldTrial(obj, protocol, settle_s=settle_s)
        ok = trial.hold(clear, hang_s).held if len(clear) else np.zeros(0, bool)
        n = np.array([len(g), len(clear), int(ok.sum())])
        tot += n
        share = f"{100 * n[2] / n[1]:.0f} %" if n[1] else "–"
        print(f"| {path.stem} | {n[0]} | {n[1]} | {n[2]} | {share} |  <!-- {time.perf_counter() - t0:.0f} s -->",
              flush=True)
    print(f"| **all {len(shards)}** | {tot[0]} | {tot[1]} | {tot[2]} | **{100 * tot[2] / max(tot[1], 1):.1f} %** |")


if __name__ == "__main__":
    main()

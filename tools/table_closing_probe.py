"""Probe: do an object's oracle grasps (its `strict`-held ones) still hold when the hand closes on the object
standing on a table, as in the station? (sim/table_hold.py: the hand-only trial with the object's weight
and a table under it while the hand closes and settles; then the object hangs for ``--hang-s``.) With
``--station-contact`` the plant takes the station's time step (1 ms) and SAP near-rigid threshold (0).
It is a measurement of the data; ``--method oracle-sustained`` reads the committed check of
``python -m dexgrasp_system.station.oracle_sustained`` instead.

  python tools/table_closing_probe.py --objects metal_mug,toy_plane --grasps 12
"""

from __future__ import annotations

import argparse


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="metal_mug,toy_plane")
    ap.add_argument("--grasps", type=int, default=12, help="the first N of each object's oracle grasps")
    ap.add_argument("--hang-s", type=float, default=1.0)
    ap.add_argument("--station-contact", action="store_true", help="the station's 1 ms step and near-rigid 0")
    a = ap.parse_args()

    import dexgrasp_system.sim.trial as trial
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.table_hold import TableHoldTrial
    from dexgrasp_system.station.oracle import held_grasps_M

    if a.station_contact:
        config = trial.MultibodyPlantConfig

        def station_config(**kwargs):
            c = config(**{**kwargs, "time_step": 0.001})
            c.sap_near_rigid_threshold = 0.0
            return c

        trial.MultibodyPlantConfig = station_config
    print("| object | grasps | held, `strict` | held, closed on a table |")
    print("|---|---|---|---|")
    for name in a.objects.split(","):
        obj = build_object(find_object(name))
        g = held_grasps_M(name)[: a.grasps]
        plain = trial.GraspTrialSimulator(obj, "strict").run(g)
        held = TableHoldTrial(obj, "strict").hold(g, a.hang_s).held
        print(f"| {name} | {len(g)} | {int(plain.success.sum())} | {int(held.sum())} |", flush=True)


if __name__ == "__main__":
    main()

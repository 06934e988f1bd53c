"""The sustained-hold check of the oracle's grasps (``--method oracle-sustained``; see station/oracle.py).

Each ``strict``-held grasp of an object (station/oracle.held_grasps_M, in its order) is closed on the
object standing on a table under its weight, settled for the trial's ``settle_s``, then the object hangs
in the hand for as long as the station's trial holds it after the table: ``lift_s + carry_s +
3 rotate_s + hold_s`` of controllers/trial.yaml (sim/table_hold.py). The result goes to
``data/grasps/oracle/<object>_sustained.json`` with the sha256 of the grasps it checked, so a changed
shard or supplement is noticed instead of silently misread.

    python -m dexgrasp_system.station.oracle_sustained              # every ycb_like object
    python -m dexgrasp_system.station.oracle_sustained --objects metal_mug,toy_plane
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from dexgrasp_system.atomic import atomic_write_bytes
from dexgrasp_system.station.oracle import (
    ORACLE_PROTOCOL,
    OracleError,
    grasps_fingerprint,
    held_grasps_M,
    sustained_path,
)


def station_hold_times() -> tuple[float, float]:
    """(settle_s, hang_s) of the station's trial (controllers/trial.yaml)."""
    from dexgrasp_system.station.trial_motion import load_trial_config

    c = load_trial_config()
    return c.settle_s, c.lift_s + c.carry_s + 3 * c.rotate_s + c.hold_s


def check_object(name: str, root=None, hang_s: float | None = None) -> dict:
    """Runs the check on one object's held grasps; returns the record written to its JSON."""
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.sim.table_hold import TableHoldTrial

    settle_s, station_hang_s = station_hold_times()
    hang_s = station_hang_s if hang_s is None else float(hang_s)
    g = held_grasps_M(name, root)
    r = TableHoldTrial(build_object(find_object(name)), ORACLE_PROTOCOL, settle_s=settle_s).hold(g, hang_s)
    return {"object": name, "protocol": ORACLE_PROTOCOL, "settle_s": settle_s, "hang_s": hang_s,
            "grasps_sha256": grasps_fingerprint(g), "held": r.held.tolist(), "diverged": r.diverged.tolist(),
            "moved_cm": _cm(r.moved_m), "turned_rad": _round(r.turned_rad, 3),
            "closing_moved_cm": _cm(r.closing_moved_m)}


def _round(x, digits: int) -> list:
    """JSON-safe: None where the simulation diverged (NaN)."""
    return [None if not np.isfinite(v) else round(float(v), digits) for v in x]


def _cm(m) -> list:
    return _round(100 * np.asarray(m), 2)


def write_check(rec: dict, root=None):
    """Writes one object's record (check_object) where sustained_grasps_M reads it; returns the path."""
    path = sustained_path(rec["object"], root)
    atomic_write_bytes(path, (json.dumps(rec, indent=1) + "\n").encode())
    return path


def main(argv=None) -> int:
    from dexgrasp_system.objects import object_set

    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.station.oracle_sustained",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default=None, help="comma-separated object names (default: every ycb_like object)")
    args = ap.parse_args(argv)
    names = args.objects.split(",") if args.objects else [s.name for s in object_set("ycb_like")]
    for name in names:
        t0 = time.perf_counter()
        try:
            rec = check_object(name)
        except (OracleError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        path = write_check(rec)
        print(f"{name}: {sum(rec['held'])} of {len(rec['held'])} held grasps hold {rec['hang_s']:.1f} s under "
              f"their weight after closing on a table -> {path} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""More ``strict``-held grasps for the station's oracle: from above and the sides, clear of the table.

The dataset's grasps come from a hand-only trial with no table, so many of the held grasps of an
object come from below, where a station can never go (every held grasp of ``metal_mug`` and
``toy_plane`` cuts the table). For the execution ceiling (station/oracle.py) this synthesises more
grasps of an object standing on its base: palms start on the top and the sides only (surface normals
with z >= ``MIN_NORMAL_Z`` in M), the synthesis energy counts the hand's depth below the table plane
as penetration, the energy filters of synthesis.yaml apply, grasps whose hand cuts
the table plane at the object's base (planning/grasp_filter.py, in M) are dropped, and the rest are
simulated under ``strict``; the held ones are written to ``data/grasps/oracle/<object>.npz``
(grasps_M, energy_total, pen_m, and table_up_M: the table's upward normal in M each was made for), which
the oracle reads after the object's shard. Committed, small.

"The top", "the sides" and the table are those of the object as it stands: upright on its base by default,
or, with ``--table-up-M``, resting on the table whose upward normal in M is given. An object that tips when
stood on its base (``toy_plane`` rocks onto its wheels, 4.9 degrees) rests where the station's
station/settle.py puts it, and ``python -m dexgrasp_system.station.settle OBJECT`` prints that normal:

    python -m dexgrasp_system.data.oracle_grasps --objects metal_mug,toy_plane --num 64
    python -m dexgrasp_system.data.oracle_grasps --objects toy_plane --num 1536 --seed 2 --append
    python -m dexgrasp_system.data.oracle_grasps --objects toy_plane --num 1024 --seed 3 --append \
        --table-up-M 0,-0.0848,0.9964

``--append`` adds a run (use a new ``--seed``) to the object's supplement instead of replacing it; its
``counts`` are then the sums over the runs. Rerun ``station.oracle_sustained`` for the object afterwards
(its check is tied to the grasps by sha256, and the oracle refuses a stale one).
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

import numpy as np

from dexgrasp_system.atomic import atomic_write_bytes
from dexgrasp_system.data.manifest import default_root

MIN_NORMAL_Z = -0.2  # palms start where the outward normal points at most this far down: top and sides
TABLE_MARGIN_M = 0.005  # synthesis keeps the hand this far above the table plane (an energy term)
PROTOCOL = "strict"


def oracle_dir(root=None) -> Path:
    return Path(default_root() if root is None else root) / "oracle"


UP = (0.0, 0.0, 1.0)  # the object upright on its base


def rotation_to_up(up_M) -> np.ndarray:
    """R_SM (3, 3): the smallest rotation taking the unit vector ``up_M`` to +z; ValueError for a vector
    that is not finite, has no length or points down (a table under the object has +z up)."""
    u = np.asarray(up_M, dtype=np.float64)
    if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-9:
        raise ValueError(f"the table's up vector must be 3 finite numbers, not all 0; got {up_M!r}")
    u = u / np.linalg.norm(u)
    if u[2] <= 0.5:
        raise ValueError(f"the table's up vector {tuple(u.round(4))} is {np.degrees(np.arccos(u[2])):.0f} deg "
                         "from M's +z; a resting pose that far from upright is not one this module supports")
    from dexgrasp_system.planning.grasp_filter import rotation_onto_z

    return rotation_onto_z(u)


def _resting(obj, X_SM: np.ndarray):
    """``obj`` re-expressed in the frame S (X_SM a 4x4 rotation), whose +z is the table's normal."""
    import dataclasses

    R_SM = X_SM[:3, :3]
    return dataclasses.replace(obj, mesh=obj.mesh.copy().apply_transform(X_SM),
                               convex_pieces_M=[np.asarray(p) @ R_SM.T for p in obj.convex_pieces_M],
                               inertia_M=R_SM @ obj.inertia_M @ R_SM.T)


def table_ready_grasps(obj, num: int, seed: int, up_M=UP, min_normal_z: float = MIN_NORMAL_Z,
                       table_at_closing: bool = True) -> dict[str, np.ndarray]:
    """Synthesised grasps of ``obj`` that pass the energy filters and the table, labelled under ``strict``.

    ``up_M``: the table's upward normal in M, the object resting on it at its lowest point along it (default:
    upright on its base). Synthesis and the table filter run in the frame S whose +z is that normal; the
    grasps come back to M, where they are simulated on ``obj`` itself. ``min_normal_z``: palms start where the
    outward normal in S has at least this z (default: the top and the sides; 0.7: the top only).
    ``table_at_closing``: the synthesis keeps the hand above the table at the ``strict`` closing target too
    (the squeezed fingers, where the station's table filter checks the grasp), not only at the grasp itself.
    Returns the held ones: {"grasps_M" (N, 25), "energy_total" (N,), "pen_m" (N,), "table_up_M" (N, 3)} plus
    counts."""
    from dexgrasp_system.data.synthesis import synthesize
    from dexgrasp_system.data.table_clear import table_clear_mask
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.sim.protocol import load_protocol
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    protocol = load_protocol(PROTOCOL)
    X_SM = np.eye(4)
    X_SM[:3, :3] = rotation_to_up(up_M)
    obj_S = obj if np.array_equal(X_SM, np.eye(4)) else _resting(obj, X_SM)
    z_base = float(obj_S.mesh.bounds[0][2])  # the object rests at its lowest point: the table is z = z_base in S
    closing = protocol.squeeze_rad * protocol.squeeze_mask if table_at_closing else None
    res = synthesize(obj_S, num, seed, min_normal_z=min_normal_z, table_z_M=z_base + TABLE_MARGIN_M,
                     table_closing_rad=closing)
    g = res.grasps_M[res.passed]
    keep = table_clear_mask(obj_S, g)  # the station's own table filter, with the table at the base
    g_table = transform_grasps(X_SM.T, g[keep])  # back to M (X_MS = X_SM^T: a pure rotation)
    held = np.zeros(0, bool)
    pen = np.zeros(0)
    if len(g_table):
        out = GraspTrialSimulator(obj, protocol).run(g_table)
        held, pen = out.success, out.initial_penetration_m
    energy = res.energies["total"][res.passed][keep]
    up = X_SM[2, :3].astype(np.float32)  # the unit table normal in M (R_MS's third column)
    return {"grasps_M": g_table[held].astype(np.float32), "energy_total": energy[held].astype(np.float32),
            "pen_m": pen[held].astype(np.float32), "table_up_M": np.tile(up, (int(held.sum()), 1)),
            "counts": np.array([num, len(g), len(g_table), int(held.sum())], np.int32)}


def write_oracle_grasps(name: str, arrays: dict, root=None) -> Path:
    path = oracle_dir(root) / f"{name}.npz"
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    return path


def merge_oracle_grasps(old: dict[str, np.ndarray] | None, new: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The supplement ``old`` (or None) with the run ``new`` after it: old grasps keep their order and come
    first, counts add up. Grasps of ``new`` equal to one already there are not added twice."""
    if old is None:
        return dict(new)
    if "table_up_M" not in old and "table_up_M" in new:  # a supplement from before the field: upright
        old = old | {"table_up_M": np.tile(np.asarray(UP, np.float32), (len(old["grasps_M"]), 1))}
    if set(old) != set(new):
        raise ValueError(f"cannot merge oracle supplements with fields {sorted(old)} and {sorted(new)}")
    seen = {g.tobytes() for g in old["grasps_M"]}
    fresh = np.array([g.tobytes() not in seen for g in new["grasps_M"]], bool)
    out = {k: np.concatenate([old[k], new[k][fresh]]) for k in new if k != "counts"}
    out["counts"] = (old["counts"] + new["counts"]).astype(np.int32)
    return out


def read_oracle_grasps(name: str, root=None) -> dict[str, np.ndarray] | None:
    """The object's supplement (see the module docstring), or None when it has none."""
    path = oracle_dir(root) / f"{name}.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def main(argv=None) -> int:
    from dexgrasp_system.objects import build_object, find_object, object_set

    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.oracle_grasps",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default=None, help="comma-separated object names (default: every ycb_like object)")
    ap.add_argument("--num", type=int, default=64, help="grasps synthesised per object (default 64)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--table-up-M", default=None, metavar="X,Y,Z",
                    help="the table's upward normal in M, for an object that rests tipped (python -m "
                         "dexgrasp_system.station.settle OBJECT prints it); default: upright on its base")
    ap.add_argument("--min-normal-z", type=float, default=MIN_NORMAL_Z,
                    help=f"palms start where the surface's outward normal has at least this upward component "
                         f"(default {MIN_NORMAL_Z}: the top and the sides; 0.7: the top only)")
    ap.add_argument("--no-table-at-closing", dest="table_at_closing", action="store_false",
                    help="keep the hand above the table at the grasp only, not also at the strict closing target "
                         "(the supplements before 2026-12-24 were made so)")
    ap.add_argument("--append", action="store_true",
                    help="add to the object's supplement instead of replacing it (give a new --seed)")
    args = ap.parse_args(argv)
    if args.num < 1:
        ap.error(f"--num must be >= 1, got {args.num}")
    if not -1.0 <= args.min_normal_z < 1.0:
        ap.error(f"--min-normal-z must be in [-1, 1), got {args.min_normal_z}")
    up = UP
    if args.table_up_M is not None:
        try:
            up = tuple(float(v) for v in args.table_up_M.split(","))
            rotation_to_up(up)
        except ValueError as e:
            ap.error(f"--table-up-M {args.table_up_M}: {e}")
    names = args.objects.split(",") if args.objects else [s.name for s in object_set("ycb_like")]
    for name in names:
        try:
            obj = build_object(find_object(name))
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        t0 = time.perf_counter()
        arrays = table_ready_grasps(obj, args.num, args.seed, up, args.min_normal_z, args.table_at_closing)
        n, passed, clear, held = arrays["counts"].tolist()
        if args.append:
            arrays = merge_oracle_grasps(read_oracle_grasps(name), arrays)
        path = write_oracle_grasps(name, arrays)
        print(f"{name}: {n} synthesised, {passed} pass the energy filters, {clear} clear the table, {held} held "
              f"under {PROTOCOL}; the supplement has {len(arrays['grasps_M'])} -> {path} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

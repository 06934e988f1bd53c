"""Relaxed clean positives: each strict positive with its fingers opened until it starts clear, if it still holds.

    python -m dexgrasp_system.data.relax [--sets train] [--num-workers N] [--max-objects N]

The synthesised positives start a median 2.65 mm inside their object, against the 5 mm that `strict` allows
(``tools/fidelity_probes/margin_probe.py``). A sampler a few millimetres off them starts deeper than 5 mm half of
the time. This job writes, next to every shard, ``relaxed/<set>/<object>.npz``, one row per strict positive of
the ``sources`` (``relax.yaml``):
  ``grasps_M`` (N, 25) float32   the positive with its squeeze joints (the `strict` protocol's flexion joints)
                                 opened by the least ``open_rad`` whose start penetration is at most
                                 ``target_penetration_m`` (else the one that starts least deep), when it held in
                                 the `strict` trial; otherwise the positive as it was;
  ``parent`` (N,) int32          its shard row;
  ``open_rad`` (N,) float32      the opening kept (0: as it was);
  ``pen_m`` (N,) float32         the kept grasp's start penetration;
  ``meta_json``                  the config, the job version, the shard's SHA-256, the counts.
So every positive appears once, opened or not: a generator trained on ``relaxed`` learns as many positives as
one trained on ``synthesised,jittered``, each clear of the object where a clear version holds. The loader offers
them as the grasp source ``relaxed`` (protocol `strict` only).

The job resumes: a file whose shard checksum and config match is kept, any other is redone. Files are written
atomically. Objects run as Ray tasks, one per object.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dexgrasp_system.data.densify import write_dense
from dexgrasp_system.data.jobs import job_main, load_job_config, objects_to_do, read_job_file, run_objects
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import SOURCE_NAMES, expected_sha256, read_shard

CONFIG_PATH = Path(__file__).resolve().parent / "relax.yaml"
RELAX_VERSION = 1  # bump when what a relaxed file means changes


@dataclass(frozen=True)
class RelaxConfig:
    version: int
    open_rad: tuple[float, ...]
    target_penetration_m: float
    sources: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "open_rad", tuple(self.open_rad))
        object.__setattr__(self, "sources", tuple(self.sources))
        r = np.asarray(self.open_rad, float)
        if not (len(r) and np.all(np.isfinite(r)) and np.all(r > 0) and np.all(np.diff(r) > 0)):
            raise ValueError(f"relax open_rad={list(self.open_rad)} must be finite openings > 0, increasing")
        t = self.target_penetration_m
        if not (isinstance(t, int | float) and np.isfinite(t) and t >= 0):
            raise ValueError(f"relax target_penetration_m={t!r} must be a finite number >= 0")
        unknown = sorted(set(self.sources) - set(SOURCE_NAMES))
        if unknown or not self.sources:
            raise ValueError(f"relax sources={list(self.sources)}: unknown {unknown}; pick from {list(SOURCE_NAMES)}")


def load_config(path: str | Path = CONFIG_PATH, **overrides) -> RelaxConfig:
    return load_job_config(RelaxConfig, path, **overrides)


def relaxed_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "relaxed" / set_name / f"{object_name}.npz"


def read_relaxed(path: str | Path) -> dict | None:
    """{grasps_M, parent, open_rad, pen_m, meta} of a relaxed file, or None if absent; ValueError naming it if
    corrupt."""
    return read_job_file(path, ("grasps_M", "parent", "open_rad", "pen_m"), "relaxed", "relax")


def opened(g: np.ndarray, open_rad: float | np.ndarray, squeeze_mask: np.ndarray, q_lo, q_hi) -> np.ndarray:
    """Grasps g (B, 25) with the joints of ``squeeze_mask`` (16,) opened by ``open_rad`` (scalar or (B,)), rad,
    clipped to the joint limits; the pose is unchanged."""
    from dexgrasp_system.grasp.representation import Q_SLICE

    out = np.array(g, dtype=np.float64, copy=True)
    r = np.broadcast_to(np.asarray(open_rad, float), (len(out),))
    out[:, Q_SLICE] = np.clip(out[:, Q_SLICE] - r[:, None] * np.asarray(squeeze_mask, float)[None], q_lo, q_hi)
    return out


def choose_opening(pen_by_open: np.ndarray, open_rad: tuple[float, ...], target_m: float) -> np.ndarray:
    """(B,) the opening to try for each grasp, from its start penetration at each opening (B, len(open_rad)):
    the least one at most ``target_m`` deep, else the one that starts least deep."""
    ok = pen_by_open <= target_m
    pick = np.where(ok.any(axis=1), ok.argmax(axis=1), pen_by_open.argmin(axis=1))
    return np.asarray(open_rad, float)[pick]


def relax_object(shard_path: str, config: RelaxConfig) -> tuple[dict, dict]:
    """(arrays for the relaxed file, stats) for one shard."""
    import torch

    from dexgrasp_system.hand import allegro_kinematics
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    t0 = time.perf_counter()
    shard = read_shard(shard_path)
    codes = [SOURCE_NAMES.index(s) for s in config.sources]
    rows = np.flatnonzero(shard.labels["strict"] & np.isin(shard.source, codes))
    g0 = shard.grasps_M[rows].astype(np.float64)
    sim = GraspTrialSimulator(build_object(shard.spec), "strict")
    lo, hi = (t.numpy() for t in allegro_kinematics().limits(dtype=torch.float64))
    mask = sim.protocol.squeeze_mask
    pen0 = sim.penetration.penetration_m(g0) if len(g0) else np.zeros(0)
    kept, r_kept, pen_kept = g0.copy(), np.zeros(len(g0)), pen0.copy()
    held = np.zeros(len(g0), bool)
    if len(g0):
        pens = np.stack([sim.penetration.penetration_m(opened(g0, r, mask, lo, hi)) for r in config.open_rad], 1)
        r_try = choose_opening(pens, config.open_rad, config.target_penetration_m)
        g_try = opened(g0, r_try, mask, lo, hi)
        res = sim.run(g_try)
        held = np.asarray(res.success, bool)
        kept[held], r_kept[held] = g_try[held], r_try[held]
        pen_kept[held] = np.asarray(res.initial_penetration_m)[held]
    stats = {"positives": int(len(g0)), "opened_held": int(held.sum()),
             "median_pen_before_mm": round(1e3 * float(np.median(pen0)), 3) if len(g0) else None,
             "median_pen_after_mm": round(1e3 * float(np.median(pen_kept)), 3) if len(g0) else None,
             "wall_s": round(time.perf_counter() - t0, 2)}
    meta = {"version": RELAX_VERSION, "config": asdict(config), "shard_sha256": expected_sha256(shard_path), **stats}
    arrays = {"grasps_M": kept.astype(np.float32), "parent": rows.astype(np.int32),
              "open_rad": r_kept.astype(np.float32), "pen_m": pen_kept.astype(np.float32),
              "meta_json": np.array(json.dumps(meta, sort_keys=True))}
    return arrays, stats


def run_relax(root: str | Path | None = None, sets=("train",), config: RelaxConfig | None = None,
              num_workers: int = 1, max_objects: int | None = None, progress: bool = True) -> dict:
    """Makes every missing or stale relaxed file of the sets' shards; returns a summary."""
    root = Path(root) if root is not None else default_root()
    config = config or load_config()
    order, todo = objects_to_do(root, sets, max_objects, read_relaxed, relaxed_path,
                                {"version": RELAX_VERSION, "config": json.loads(json.dumps(asdict(config)))})
    summary = {"objects": len(order), "skipped": len(order) - len(todo), "done": 0, "positives": 0,
               "opened_held": 0, "failed": {}}
    t0 = time.perf_counter()

    def finish(s, p, arrays, stats):
        write_dense(relaxed_path(root, s, p.stem), arrays)
        summary["done"] += 1
        summary["positives"] += stats["positives"]
        summary["opened_held"] += stats["opened_held"]
        return {"opened": f"{summary['opened_held']}/{summary['positives']}"}

    summary["failed"] = run_objects(todo, relax_object, (config,), num_workers, finish,
                                    f"relax ({summary['skipped']} up to date)", progress)
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary


def main(argv: list[str] | None = None) -> int:
    return job_main("python -m dexgrasp_system.data.relax", __doc__, run_relax, argv)


if __name__ == "__main__":
    sys.exit(main())

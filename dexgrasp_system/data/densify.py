"""Dense clean positives: small jitters of each object's strict-held grasps that hold under `strict` too.

    python -m dexgrasp_system.data.densify [--sets train] [--num-workers N] [--max-objects N]

The shards hold 5-13 distinct strict-held grasps per object, 4-12 cm and 30-110 degrees apart
(``bench fidelity``'s positives_nn_*). A generator trained on such isolated points spreads its mass
between them, where grasps fail. This job adds, next to every shard, ``dense/<set>/<object>.npz``:
``grasps_M`` (D, 25) float32 jitters (``densify.yaml``) that held in the `strict` trial, ``parent``
(D,) int32 (the shard row each came from), ``pen_m`` (D,) float32 initial penetration, and
``meta_json`` (the config, the job version, the SHA-256 of the shard it was made from, the counts).
The loader offers them as the grasp source ``held_jitter`` (protocol `strict` only).

The job resumes: a dense file whose shard checksum and config match is kept, any other is redone.
Files are written atomically. Objects run as Ray tasks, one per object.
"""

from __future__ import annotations

import io
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dexgrasp_system.atomic import atomic_write_bytes
from dexgrasp_system.data.jobs import job_main, load_job_config, objects_to_do, read_job_file, run_objects
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.negatives import jitter_grasps
from dexgrasp_system.data.shards import SOURCE_SYNTHESISED, expected_sha256, read_shard

log = logging.getLogger(__name__)
CONFIG_PATH = Path(__file__).resolve().parent / "densify.yaml"
DENSIFY_VERSION = 1  # bump when what a dense file means changes


@dataclass(frozen=True)
class DensifyConfig:
    version: int
    num_per_grasp: int
    sigma_p_m: float
    sigma_r_rad: float
    sigma_q_rad: float
    parents: str  # "synthesised" or "all"

    def __post_init__(self):
        if not (isinstance(self.num_per_grasp, int) and self.num_per_grasp >= 1):
            raise ValueError(f"densify num_per_grasp={self.num_per_grasp!r} must be an integer >= 1")
        for name in ("sigma_p_m", "sigma_r_rad", "sigma_q_rad"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise ValueError(f"densify {name}={v!r} must be a finite number > 0")
        if self.parents not in ("synthesised", "all"):
            raise ValueError(f"densify parents={self.parents!r} must be 'synthesised' or 'all'")


def load_config(path: str | Path = CONFIG_PATH, **overrides) -> DensifyConfig:
    return load_job_config(DensifyConfig, path, **overrides)


def dense_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "dense" / set_name / f"{object_name}.npz"


def read_dense(path: str | Path) -> dict | None:
    """{grasps_M, parent, pen_m, meta} of a dense file, or None if absent; ValueError naming it if corrupt."""
    return read_job_file(path, ("grasps_M", "parent", "pen_m"), "dense", "densify")


def densify_object(shard_path: str, config: DensifyConfig, seed: int = 0) -> tuple[dict, dict]:
    """(arrays for the dense file, stats) for one shard: jitter its strict-held grasps, keep what holds."""
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    t0 = time.perf_counter()
    shard = read_shard(shard_path)
    held = shard.labels["strict"].copy()
    if config.parents == "synthesised":
        held &= shard.source == SOURCE_SYNTHESISED
    rows = np.flatnonzero(held)
    rng = np.random.default_rng([seed, DENSIFY_VERSION, *Path(shard_path).stem.encode()])
    g = jitter_grasps(shard.grasps_M[rows].astype(np.float64), rng, config.num_per_grasp, config.sigma_p_m,
                      config.sigma_r_rad, config.sigma_q_rad)
    parent = np.repeat(rows, config.num_per_grasp).astype(np.int32)
    if len(g):
        res = GraspTrialSimulator(build_object(shard.spec), "strict").run(g)
        ok, pen = res.success, res.initial_penetration_m
    else:
        ok, pen = np.zeros(0, bool), np.zeros(0)
    stats = {"parents": int(len(rows)), "tried": int(len(g)), "held": int(ok.sum()),
             "wall_s": round(time.perf_counter() - t0, 2)}
    meta = {"version": DENSIFY_VERSION, "config": asdict(config), "seed": seed,
            "shard_sha256": expected_sha256(shard_path), **stats}
    arrays = {"grasps_M": g[ok].astype(np.float32), "parent": parent[ok], "pen_m": pen[ok].astype(np.float32),
              "meta_json": np.array(json.dumps(meta, sort_keys=True))}
    return arrays, stats


def write_dense(path: Path, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def run_densify(root: str | Path | None = None, sets=("train",), config: DensifyConfig | None = None,
                num_workers: int = 1, max_objects: int | None = None, progress: bool = True) -> dict:
    """Makes every missing or stale dense file of the sets' shards; returns a summary."""
    root = Path(root) if root is not None else default_root()
    config = config or load_config()
    order, todo = objects_to_do(root, sets, max_objects, read_dense, dense_path,
                                {"version": DENSIFY_VERSION, "config": asdict(config)})
    summary = {"objects": len(order), "skipped": len(order) - len(todo), "done": 0, "tried": 0, "held": 0,
               "failed": {}}
    t0 = time.perf_counter()

    def finish(s, p, arrays, stats):
        write_dense(dense_path(root, s, p.stem), arrays)
        summary["done"] += 1
        summary["tried"] += stats["tried"]
        summary["held"] += stats["held"]
        return {"held": summary["held"], "trials_per_min": f"{60 * summary['tried'] / (time.perf_counter() - t0):.0f}"}

    summary["failed"] = run_objects(todo, densify_object, (config,), num_workers, finish,
                                    f"densify ({summary['skipped']} up to date)", progress)
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    summary["trials_per_core_min"] = round(60 * summary["tried"] / max(summary["wall_s"] * num_workers, 1e-9), 1)
    return summary


def main(argv: list[str] | None = None) -> int:
    return job_main("python -m dexgrasp_system.data.densify", __doc__, run_densify, argv)


if __name__ == "__main__":
    sys.exit(main())

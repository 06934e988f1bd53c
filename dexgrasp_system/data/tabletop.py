"""Table-ready positives: strict-held grasps from the top of an object standing on a table at its base.

    python -m dexgrasp_system.data.tabletop [--sets train] [--num-workers N] [--max-objects N]

The dataset's grasps come from a hand-only trial without a table, and for a low, flat object almost every
held grasp comes from below or the side, where a station's hand meets the table: 3 of the plane family's 1386
`strict` positives on `train` clear the station's table filter (``python -m dexgrasp_system.data.table_clear``).
A sampler that learns them produces the same: 2-7 of 1000 of its grasps of `toy_plane` in the station clear
the table. For the objects of ``tabletop.yaml``'s families this job synthesises grasps with palms starting on
the top, the table in the synthesis energy at the grasp and at the strict closing target, drops those the
station's table filter rejects, and simulates the rest under `strict` (data/oracle_grasps.py's
``table_ready_grasps``, which makes the station oracle's supplements the same way). It writes, next to every
shard, ``tabletop/<set>/<object>.npz``:
  ``grasps_M`` (N, 25) float32   the held grasps, in the object's frame M (upright, the table z = its base);
  ``pen_m`` (N,) float32         their start penetration;
  ``energy_total`` (N,) float32  their synthesis energy;
  ``meta_json``                  the config, the job version, the shard's SHA-256, the counts.
The loader offers them as the grasp source ``tabletop`` (protocol `strict` only): every row is a positive.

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
from dexgrasp_system.data.shards import expected_sha256, read_shard, read_shard_spec

CONFIG_PATH = Path(__file__).resolve().parent / "tabletop.yaml"
TABLETOP_VERSION = 1  # bump when what a tabletop file means changes


@dataclass(frozen=True)
class TabletopConfig:
    version: int
    families: tuple[str, ...]
    num: int
    seed: int
    min_normal_z: float
    table_at_closing: bool

    def __post_init__(self):
        from dexgrasp_system.objects.families import FAMILY_NAMES

        object.__setattr__(self, "families", tuple(self.families))
        unknown = sorted(set(self.families) - set(FAMILY_NAMES))
        if unknown or not self.families:
            raise ValueError(f"tabletop families={list(self.families)}: unknown {unknown}; pick from "
                             f"{list(FAMILY_NAMES)}")
        if isinstance(self.num, bool) or not isinstance(self.num, int) or self.num < 1:
            raise ValueError(f"tabletop num={self.num!r} must be an integer >= 1")
        if not (isinstance(self.min_normal_z, int | float) and -1 <= self.min_normal_z < 1):
            raise ValueError(f"tabletop min_normal_z={self.min_normal_z!r} must be in [-1, 1)")


def load_config(path: str | Path = CONFIG_PATH, **overrides) -> TabletopConfig:
    return load_job_config(TabletopConfig, path, **overrides)


def tabletop_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "tabletop" / set_name / f"{object_name}.npz"


def read_tabletop(path: str | Path) -> dict | None:
    """{grasps_M, pen_m, energy_total, meta} of a tabletop file, or None if absent; ValueError naming it if
    corrupt."""
    return read_job_file(path, ("grasps_M", "pen_m", "energy_total"), "tabletop", "tabletop")


def tabletop_object(shard_path: str, config: TabletopConfig) -> tuple[dict, dict]:
    """(arrays for the tabletop file, stats) for one shard."""
    from dexgrasp_system.data.oracle_grasps import table_ready_grasps
    from dexgrasp_system.objects import build_object

    t0 = time.perf_counter()
    obj = build_object(read_shard(shard_path).spec)
    a = table_ready_grasps(obj, config.num, config.seed, min_normal_z=config.min_normal_z,
                           table_at_closing=config.table_at_closing)
    num, passed, clear, held = (int(v) for v in a["counts"])
    stats = {"synthesised": num, "passed_filters": passed, "clear_of_table": clear, "held": held,
             "wall_s": round(time.perf_counter() - t0, 2)}
    meta = {"version": TABLETOP_VERSION, "config": asdict(config), "shard_sha256": expected_sha256(shard_path),
            **stats}
    arrays = {"grasps_M": a["grasps_M"].astype(np.float32), "pen_m": a["pen_m"].astype(np.float32),
              "energy_total": a["energy_total"].astype(np.float32),
              "meta_json": np.array(json.dumps(meta, sort_keys=True))}
    return arrays, stats


def run_tabletop(root: str | Path | None = None, sets=("train",), config: TabletopConfig | None = None,
                 num_workers: int = 1, max_objects: int | None = None, progress: bool = True) -> dict:
    """Makes every missing or stale tabletop file of the sets' shards of the config's families (the first
    ``max_objects`` of them, families interleaved); returns a summary."""
    root = Path(root) if root is not None else default_root()
    config = config or load_config()
    order, todo = objects_to_do(root, sets, max_objects, read_tabletop, tabletop_path,
                                {"version": TABLETOP_VERSION, "config": json.loads(json.dumps(asdict(config)))},
                                keep=lambda p: read_shard_spec(p).family in config.families)
    summary = {"objects": len(order), "skipped": len(order) - len(todo), "done": 0, "synthesised": 0,
               "held": 0, "failed": {}}
    t0 = time.perf_counter()

    def finish(s, p, arrays, stats):
        write_dense(tabletop_path(root, s, p.stem), arrays)
        summary["done"] += 1
        summary["synthesised"] += stats["synthesised"]
        summary["held"] += stats["held"]
        return {"held": f"{summary['held']}/{summary['synthesised']}"}

    summary["failed"] = run_objects(todo, tabletop_object, (config,), num_workers, finish,
                                    f"tabletop ({summary['skipped']} up to date)", progress)
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary


def main(argv: list[str] | None = None) -> int:
    return job_main("python -m dexgrasp_system.data.tabletop", __doc__, run_tabletop, argv)


if __name__ == "__main__":
    sys.exit(main())

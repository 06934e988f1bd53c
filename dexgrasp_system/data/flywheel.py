"""The data flywheel: the sampler's own grasps, refined by the synthesis energy on the full mesh, labelled.

    python -m dexgrasp_system.data.flywheel [--sets train] [--num-workers N] [--max-objects N]

The sampler's grasps (``data.sampled``: 2 views x 20 per object, planned from the camera's partial cloud)
lie close to the object but mostly start inside its unseen side. Starting from them, the synthesis's own
annealed optimisation (``data.synthesis.refine``, on the full mesh, with the shorter and colder schedule
of ``flywheel.yaml``) needs a fraction of the iterations that synthesis from random poses takes. Every
refined grasp is then simulated under `strict`. Next to every shard this job writes
``refined/<set>/<object>.npz``: ``grasps_M`` (N, 25) float32 refined grasps, ``strict`` (N,) bool,
``pen_m`` (N,) float32 initial penetration, ``parent`` (N,) int32 (the sampled file's row it came from),
``passed`` (N,) bool (the synthesis energy filters), and ``meta_json`` (the job version, the schedule, the
SHA-256 of the shard and of the sampled file, the counts and the wall time of refining and labelling).
The loader offers the held ones as the grasp source ``refined`` (protocol `strict` only): new, distinct
positives in the part of grasp space the sampler already reaches.

The job resumes: a file whose shard, sampled file and schedule match is kept, any other is redone. Objects
without a sampled file are skipped (make them first with ``python -m dexgrasp_system.data.sampled``).
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from dexgrasp_system.data.densify import write_dense
from dexgrasp_system.data.jobs import job_main, read_job_file, run_objects
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.sampled import objects_from_sampled, read_sampled, sampled_path
from dexgrasp_system.data.shards import expected_sha256

log = logging.getLogger(__name__)
CONFIG_PATH = Path(__file__).resolve().parent / "flywheel.yaml"
FLYWHEEL_VERSION = 1  # bump when what a refined file means changes
SCHEDULE_KEYS = ("iterations", "step_size", "step_decay_every", "starting_temperature", "temperature_decay_every")


def load_schedule(path: str | Path = CONFIG_PATH) -> dict:
    """The refinement schedule: overrides of synthesis.yaml's schedule keys, checked."""
    raw = yaml.safe_load(Path(path).read_text())
    if not isinstance(raw, dict) or set(raw) != {"version", *SCHEDULE_KEYS}:
        raise ValueError(f"'{path}' must give exactly version and {list(SCHEDULE_KEYS)}, got {raw}")
    from dexgrasp_system.data.synthesis import load_synthesis_config

    load_synthesis_config(**{k: raw[k] for k in SCHEDULE_KEYS})  # the synthesis config checks the values
    if not raw["step_size"] > 0 or not raw["starting_temperature"] > 0:
        raise ValueError(f"'{path}': step_size and starting_temperature must be > 0")
    return raw


def refined_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "refined" / set_name / f"{object_name}.npz"


def read_refined(path: str | Path) -> dict | None:
    """{grasps_M, strict, pen_m, parent, passed, meta} of a refined file, None if absent; ValueError if corrupt."""
    return read_job_file(path, ("grasps_M", "strict", "pen_m", "parent", "passed"), "refined", "flywheel")


def refine_object(shard_path: str, sampled_file: str, schedule: dict, seed: int = 0) -> tuple[dict, dict]:
    """(arrays for the refined file, stats) for one object: refine its sampled grasps, simulate them."""
    from dexgrasp_system.data.shards import read_shard
    from dexgrasp_system.data.synthesis import load_synthesis_config, refine
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    t0 = time.perf_counter()
    sampled = read_sampled(sampled_file)
    if sampled is None or not len(sampled["grasps_M"]):
        raise ValueError(f"no sampled grasps in '{sampled_file}'")
    obj = build_object(read_shard(shard_path).spec)
    cfg = load_synthesis_config(**{k: schedule[k] for k in SCHEDULE_KEYS})
    res = refine(obj, sampled["grasps_M"], seed, cfg)
    t1 = time.perf_counter()
    trial = GraspTrialSimulator(obj, "strict").run(res.grasps_M)
    t2 = time.perf_counter()
    ok = np.asarray(trial.success, bool)
    stats = {"grasps": int(len(ok)), "held": int(ok.sum()), "sampled_held": int(sampled["strict"].sum()),
             "passed": int(res.passed.sum()), "refine_s": round(t1 - t0, 2), "label_s": round(t2 - t1, 2)}
    arrays = {"grasps_M": res.grasps_M.astype(np.float32), "strict": ok,
              "pen_m": np.asarray(trial.initial_penetration_m, np.float32),
              "parent": np.arange(len(ok), dtype=np.int32), "passed": np.asarray(res.passed, bool)}
    return arrays, stats


def _settings(schedule: dict, seed: int) -> dict:
    return {"version": FLYWHEEL_VERSION, "schedule": schedule, "seed": seed, "protocol": "strict"}


def run_flywheel(root=None, sets=("train",), num_workers: int = 1, max_objects: int | None = None,
                 schedule: dict | None = None, seed: int = 0, progress: bool = True) -> dict:
    """Makes every missing or stale refined file of the sets' objects that have a sampled file; a summary."""
    from dexgrasp_system.models.checkpoint import sha256_file  # (torch; the data job imports it lazily)

    root = Path(root) if root is not None else default_root()
    schedule = schedule or load_schedule()
    settings = _settings(schedule, seed)
    order, have, todo = objects_from_sampled(root, tuple(sets), max_objects, read_refined, refined_path, settings)
    summary = {"objects": len(have), "without_sampled": len(order) - len(have), "skipped": len(have) - len(todo),
               "done": 0, "grasps": 0, "held": 0, "sampled_held": 0, "refine_s": 0.0, "label_s": 0.0}
    t0 = time.perf_counter()

    def finish(s, p, arrays, stats):
        meta = {**settings, "shard_sha256": expected_sha256(p),
                "sampled_sha256": sha256_file(sampled_path(root, s, p.stem)), **stats}
        write_dense(refined_path(root, s, p.stem), {**arrays, "meta_json": np.array(json.dumps(meta, sort_keys=True))})
        summary["done"] += 1
        for k in ("grasps", "held", "sampled_held", "refine_s", "label_s"):
            summary[k] += stats[k]
        return {"held": f"{summary['held']}/{summary['grasps']}", "was": summary["sampled_held"]}

    summary["failed"] = run_objects(todo, _refine_task, (str(root), schedule, seed), num_workers, finish,
                                    f"flywheel ({summary['skipped']} up to date)", progress)
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    core_s = summary["refine_s"] + summary["label_s"]
    summary["held_per_core_min"] = round(60 * summary["held"] / core_s, 1) if core_s else None
    summary["refine_s"], summary["label_s"] = round(summary["refine_s"], 1), round(summary["label_s"], 1)
    return summary


def _refine_task(shard_path: str, root: str, schedule: dict, seed: int) -> tuple[dict, dict]:
    p = Path(shard_path)
    return refine_object(shard_path, str(sampled_path(root, p.parent.name, p.stem)), schedule, seed)


def main(argv: list[str] | None = None) -> int:
    return job_main("python -m dexgrasp_system.data.flywheel", __doc__, run_flywheel, argv)


if __name__ == "__main__":
    sys.exit(main())

"""The sampler's own grasps, simulated and labelled: the mistakes an evaluator must learn to rank.

    python -m dexgrasp_system.data.sampled [--sets train] [--views 2] [--grasps 20] [--method dexs-bps]
                                           [--weights DIR] [--max-objects N]

The dataset's grasps come from the synthesiser (energy-optimised on the full mesh) and its jitters; the
planner's grasps fail differently (mostly starting inside the object's unseen side). As Get a Grip trains
its evaluator on sampled grasps, this job plans ``--grasps`` grasps on each of the first ``--views`` stored
views of every object (the loader's cloud of that view, GraspPlanner.plan with ``--method``, seed = the
view), moves them to M and simulates them under `strict`. Next to every shard it writes
``sampled/<set>/<object>.npz``: ``grasps_M`` (N, 25) float32, ``strict`` (N,) bool, ``pen_m`` (N,) float32
initial penetration, ``view`` (N,) int16 (the view planned from), ``meta_json`` (the job version, the
method, the weights' SHA-256, the shard's SHA-256, the counts). The loader offers them as the grasp
source ``sampled`` (protocol `strict` only), with each grasp seen from every view of its object.

The job resumes: a file whose shard, weights and settings match is kept, any other is redone. Files are
written atomically, one object at a time (objects round-robin over families, so a partial run covers
each family).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from dexgrasp_system.data.densify import write_dense
from dexgrasp_system.data.jobs import interleaved_shards, objects_to_do, read_job_file, up_to_date
from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import expected_sha256

log = logging.getLogger(__name__)
SAMPLED_VERSION = 1  # bump when what a sampled file means changes
PROTOCOL = "strict"


def sampled_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "sampled" / set_name / f"{object_name}.npz"


def read_sampled(path: str | Path) -> dict | None:
    """{grasps_M, strict, pen_m, view, meta} of a sampled file, or None if absent; ValueError if corrupt."""
    return read_job_file(path, ("grasps_M", "strict", "pen_m", "view"), "sampled", "sampled")


def objects_from_sampled(root: Path, sets: tuple[str, ...], max_objects: int | None, read, where,
                         settings: dict) -> tuple[list, list, list]:
    """(order, have, todo) for a job that starts from objects' sampled files (data.flywheel, data.neighbours):
    every shard of the sets, families interleaved; those of them with a sampled file (the first
    ``max_objects``); and those whose output ``where(root, set, name)`` (read by ``read``) is missing or stale:
    made with other ``settings``, from another shard or from another sampled file (their SHA-256 are in its
    meta). A ValueError names what is missing (no shards; no sampled files)."""
    from dexgrasp_system.models.checkpoint import sha256_file  # (torch; the data jobs import it lazily)

    order = interleaved_shards(root, sets)
    have = [(s, p) for s, p in order if sampled_path(root, s, p.stem).is_file()][:max_objects]
    if not have:
        raise ValueError(f"none of the {len(order)} objects of sets {list(sets)} has a sampled file; make them "
                         "with python -m dexgrasp_system.data.sampled")
    todo = [(s, p) for s, p in have
            if not up_to_date(read, where(root, s, p.stem),
                              {**settings, "shard_sha256": expected_sha256(p),
                               "sampled_sha256": sha256_file(sampled_path(root, s, p.stem))})]
    return order, have, todo


def weights_sha256(weights_dir: str | Path, method: str) -> str:
    """The SHA-256 over the checkpoints the method's generator reads (its sidecars hold the weights' hashes)."""
    from dexgrasp_system.planning.planner import generator_checkpoint

    name = generator_checkpoint(method)
    return hashlib.sha256((Path(weights_dir) / f"{name}.json").read_bytes()).hexdigest()


def sample_object(dataset, name: str, planner, method: str, views: int, grasps: int) -> tuple[dict, dict]:
    """(arrays, stats) for one object of a GraspDataset: plan on its first views, simulate in M."""
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    t0 = time.perf_counter()
    obj = dataset.object_grasps(name)
    g_M, view = [], []
    for v in range(min(views, len(obj.X_MC))):
        p_OP, X_MO = dataset.cloud(name, v)
        g_M.append(transform_grasps(X_MO, planner.plan(p_OP, grasps, method, seed=v).grasps_O))
        view.append(np.full(grasps, v, np.int16))
    g, view = np.concatenate(g_M), np.concatenate(view)
    res = GraspTrialSimulator(build_object(obj.spec), PROTOCOL).run(g)
    stats = {"grasps": int(len(g)), "held": int(res.success.sum()), "wall_s": round(time.perf_counter() - t0, 2)}
    arrays = {"grasps_M": g.astype(np.float32), "strict": np.asarray(res.success, bool),
              "pen_m": np.asarray(res.initial_penetration_m, np.float32), "view": view}
    return arrays, stats


def _settings(method: str, weights_sha: str, views: int, grasps: int) -> dict:
    """What a sampled file's grasps depend on. The method name alone does not say it all: the few-step
    samplers' step count, step noise and guidance weight are planning.methods' defaults, so they are recorded
    too, and a change to them marks the files stale."""
    from dexgrasp_system.planning import methods

    defaults = {"few_steps": methods.FEW_STEPS, "step_noise": dict(methods.STEP_NOISE),
                "guidance": dict(methods.GUIDANCE)}
    return {"version": SAMPLED_VERSION, "method": method, "weights_sha256": weights_sha, "views": views,
            "grasps_per_view": grasps, "protocol": PROTOCOL, "planning_defaults": defaults}


def run_sampled(root=None, sets=("train",), method: str = "dexs-bps", weights=None, views: int = 2,
                grasps: int = 20, max_objects: int | None = None, progress: bool = True) -> dict:
    """Makes every missing or stale sampled file of the sets' shards; returns a summary."""
    import torch
    from tqdm import tqdm

    from dexgrasp_system.data.loader import GraspDataset
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, parse_method

    if views < 1 or grasps < 1:
        raise ValueError(f"--views {views} and --grasps {grasps} must be >= 1")
    parse_method(method)
    torch.set_num_threads(1)
    root = Path(root) if root is not None else default_root()
    weights = Path(weights) if weights else DEFAULT_WEIGHTS_DIR
    planner = GraspPlanner.from_pretrained(weights)
    if method not in planner.available_methods():
        raise ValueError(f"method {method!r} needs weights that are not in {weights}")
    settings = _settings(method, weights_sha256(weights, method), views, grasps)
    order, todo = objects_to_do(root, sets, max_objects, read_sampled, sampled_path, settings)
    summary = {"objects": len(order), "skipped": len(order) - len(todo), "done": 0, "grasps": 0, "held": 0,
               "failed": {}}
    dataset = GraspDataset(root, tuple(sets), PROTOCOL) if todo else None
    bar = tqdm(todo, desc=f"sampled ({summary['skipped']} up to date)", unit="obj", disable=not progress)
    for s, p in bar:
        try:
            arrays, stats = sample_object(dataset, p.stem, planner, method, views, grasps)
        except Exception as e:  # one bad object must not stop the others
            log.error("sampled %s failed: %s", p, e)
            summary["failed"][p.stem] = f"{type(e).__name__}: {e}"
            continue
        meta = {**settings, "shard_sha256": expected_sha256(p), **stats}
        write_dense(sampled_path(root, s, p.stem), {**arrays, "meta_json": np.array(json.dumps(meta, sort_keys=True))})
        summary["done"] += 1
        summary["grasps"] += stats["grasps"]
        summary["held"] += stats["held"]
        bar.set_postfix(held=f"{summary['held']}/{summary['grasps']}")
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.sampled", description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=None, help="dataset root (default: the committed data/grasps)")
    ap.add_argument("--sets", default="train", help="comma-separated object sets (default: train)")
    ap.add_argument("--method", default="dexs-bps", help="planner method whose grasps are labelled (%(default)s)")
    ap.add_argument("--weights", type=Path, default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--views", type=int, default=2, help="stored views planned from per object (default 2)")
    ap.add_argument("--grasps", type=int, default=20, help="grasps planned per view (default 20)")
    ap.add_argument("--max-objects", type=int, default=None)
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        summary = run_sampled(args.root, tuple(s for s in args.sets.split(",") if s), args.method, args.weights,
                              args.views, args.grasps, args.max_objects, progress=not args.no_progress)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())

"""Neighbours of the sampler's own grasps: small random steps around each, labelled under `strict`.

    python -m dexgrasp_system.data.neighbours [--sets train] [--num-workers N] [--max-objects N]

ESR (planning/refine.py) moves a sampled grasp by small random steps and keeps the step the DexEvaluator scores
best. That helps only if the evaluator knows what such a step does. Trained on the dataset and on the planner's
own grasps (``data.sampled``), it ranks different samples well but a sample's neighbours almost blindly, while
one of a few neighbours two to six millimetres away often holds where the sample does not
(``tools/esr_headroom_probe.py``). This job gives the evaluator those steps: for every grasp of an object's
sampled file and every ``delta`` of ``neighbours.yaml``, one neighbour x + U(-delta, delta)^25 on the
normalised grasp (ESR's own proposal; rot6d re-orthonormalised and the joints clipped to their limits after),
simulated under `strict`. Next to every shard it writes ``neighbours/<set>/<object>.npz``: ``grasps_M`` (N, 25)
float32, ``strict`` (N,) bool, ``pen_m`` (N,) float32 initial penetration, ``parent`` (N,) int32 (the sampled
file's row it steps from), ``delta`` (N,) float32, and ``meta_json`` (the job version, the settings, the SHA-256
of the shard and of the sampled file, the counts and the wall time). The loader offers them as the grasp source
``neighbours`` (protocol `strict` only).

The steps are drawn in M's axes (the sampled file's frame), where ESR draws them in the camera's O: the same
scales, another orientation of the cube, which a rotation-equivariant notion of "a few millimetres" does not
mind. The job resumes: a file whose shard, sampled file and settings match is kept, any other is redone.
Objects without a sampled file are skipped (make them first with ``python -m dexgrasp_system.data.sampled``).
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
CONFIG_PATH = Path(__file__).resolve().parent / "neighbours.yaml"
NEIGHBOURS_VERSION = 1  # bump when what a neighbours file means changes


def load_settings(path: str | Path = CONFIG_PATH) -> dict:
    """neighbours.yaml, checked: version, deltas (a non-empty list of positive half-widths), seed."""
    raw = yaml.safe_load(Path(path).read_text())
    if not isinstance(raw, dict) or set(raw) != {"version", "deltas", "seed"}:
        raise ValueError(f"'{path}' must give exactly version, deltas and seed, got {raw}")
    d = raw["deltas"]
    if not isinstance(d, list) or not d or not all(isinstance(x, int | float) and x > 0 for x in d):
        raise ValueError(f"'{path}': deltas must be a non-empty list of positive numbers, got {d!r}")
    if not isinstance(raw["seed"], int):
        raise ValueError(f"'{path}': seed must be an integer, got {raw['seed']!r}")
    return {"version": raw["version"], "deltas": [float(x) for x in d], "seed": raw["seed"]}


def neighbours_path(root: str | Path, set_name: str, object_name: str) -> Path:
    return Path(root) / "neighbours" / set_name / f"{object_name}.npz"


def read_neighbours(path: str | Path) -> dict | None:
    """{grasps_M, strict, pen_m, parent, delta, meta} of a neighbours file, None if absent; ValueError if corrupt."""
    return read_job_file(path, ("grasps_M", "strict", "pen_m", "parent", "delta"), "neighbours", "neighbours")


def step_grasps(grasps_M: np.ndarray, deltas: list[float], seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(neighbours (N * len(deltas), 25) float64 in M, parent (N * len(deltas),) int32, delta (...) float32):
    for each delta, every grasp moved by U(-delta, delta)^25 on the normalised grasp, rot6d re-orthonormalised,
    joints clipped to the hand's limits. Rows are delta-major (all grasps at deltas[0], then deltas[1], ...)."""
    import torch

    from dexgrasp_system.grasp.representation import Q_SLICE, R_SLICE, GraspNormalizer
    from dexgrasp_system.grasp.rotations import matrix_to_rot6d, rot6d_to_matrix
    from dexgrasp_system.hand import allegro_kinematics

    g = np.asarray(grasps_M, np.float64)
    if g.ndim != 2 or g.shape[1] != 25:
        raise ValueError(f"grasps_M must have shape (N, 25), got {g.shape}")
    norm = GraspNormalizer.from_kinematics(allegro_kinematics())
    x0 = norm.normalize(torch.as_tensor(g))
    gen = torch.Generator().manual_seed(int(seed))
    out = []
    for d in deltas:
        x = x0 + (2 * torch.rand(x0.shape, generator=gen, dtype=x0.dtype) - 1) * float(d)
        x[:, R_SLICE] = matrix_to_rot6d(rot6d_to_matrix(x[:, R_SLICE], check=False), check=False)
        x[:, Q_SLICE] = x[:, Q_SLICE].clamp(-1.0, 1.0)  # the normalised joint range is [-1, 1]
        out.append(norm.denormalize(x))
    n = len(g)
    parent = np.tile(np.arange(n, dtype=np.int32), len(deltas))
    delta = np.repeat(np.asarray(deltas, np.float32), n)
    return torch.cat(out).numpy(), parent, delta


def neighbours_object(shard_path: str, sampled_file: str, settings: dict) -> tuple[dict, dict]:
    """(arrays for the neighbours file, stats) for one object: step its sampled grasps, simulate the steps."""
    from dexgrasp_system.data.shards import read_shard
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    t0 = time.perf_counter()
    sampled = read_sampled(sampled_file)
    if sampled is None or not len(sampled["grasps_M"]):
        raise ValueError(f"no sampled grasps in '{sampled_file}'")
    g, parent, delta = step_grasps(sampled["grasps_M"], settings["deltas"], settings["seed"])
    trial = GraspTrialSimulator(build_object(read_shard(shard_path).spec), "strict").run(g)
    ok = np.asarray(trial.success, bool)
    held_parent = sampled["strict"].astype(bool)[parent]
    stats = {"grasps": int(len(ok)), "held": int(ok.sum()), "sampled_held": int(sampled["strict"].sum()),
             "flipped_to_held": int((ok & ~held_parent).sum()), "flipped_to_failed": int((~ok & held_parent).sum()),
             "wall_s": round(time.perf_counter() - t0, 2)}
    arrays = {"grasps_M": g.astype(np.float32), "strict": ok,
              "pen_m": np.asarray(trial.initial_penetration_m, np.float32), "parent": parent, "delta": delta}
    return arrays, stats


def _settings(settings: dict) -> dict:
    return {**settings, "version": NEIGHBOURS_VERSION, "config_version": settings["version"], "protocol": "strict"}


def run_neighbours(root=None, sets=("train",), num_workers: int = 1, max_objects: int | None = None,
                   settings: dict | None = None, progress: bool = True) -> dict:
    """Makes every missing or stale neighbours file of the sets' objects that have a sampled file; a summary."""
    from dexgrasp_system.models.checkpoint import sha256_file  # (torch; the data job imports it lazily)

    root = Path(root) if root is not None else default_root()
    settings = settings or load_settings()
    meta0 = _settings(settings)
    order, have, todo = objects_from_sampled(root, tuple(sets), max_objects, read_neighbours, neighbours_path,
                                             meta0)
    summary = {"objects": len(have), "without_sampled": len(order) - len(have), "skipped": len(have) - len(todo),
               "done": 0, "grasps": 0, "held": 0, "flipped_to_held": 0, "flipped_to_failed": 0, "wall_s": 0.0}

    def finish(s, p, arrays, stats):
        meta = {**meta0, "shard_sha256": expected_sha256(p),
                "sampled_sha256": sha256_file(sampled_path(root, s, p.stem)), **stats}
        write_dense(neighbours_path(root, s, p.stem),
                    {**arrays, "meta_json": np.array(json.dumps(meta, sort_keys=True))})
        summary["done"] += 1
        for k in ("grasps", "held", "flipped_to_held", "flipped_to_failed", "wall_s"):
            summary[k] += stats[k]
        return {"held": f"{summary['held']}/{summary['grasps']}", "to_held": summary["flipped_to_held"]}

    summary["failed"] = run_objects(todo, _task, (str(root), settings), num_workers, finish,
                                    f"neighbours ({summary['skipped']} up to date)", progress)
    summary["wall_s"] = round(summary["wall_s"], 1)
    return summary


def _task(shard_path: str, root: str, settings: dict) -> tuple[dict, dict]:
    p = Path(shard_path)
    return neighbours_object(shard_path, str(sampled_path(root, p.parent.name, p.stem)), settings)


def main(argv: list[str] | None = None) -> int:
    return job_main("python -m dexgrasp_system.data.neighbours", __doc__, run_neighbours, argv)


if __name__ == "__main__":
    sys.exit(main())

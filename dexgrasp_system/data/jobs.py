"""One resumable job over objects, in this process or as Ray tasks: what data.densify and data.flywheel share.

``run_objects(todo, work, args, num_workers, finish, desc)`` calls ``work(str(shard_path), *args)`` for
every (set, shard_path) of ``todo`` and hands each result to ``finish(set, shard_path, arrays, stats)``,
which writes it and may return a progress-bar postfix. One object failing is logged and recorded; it
does not stop the others. Returns {object: "Error: message"} of the failures.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dexgrasp_system.data.shards import expected_sha256, find_shards

log = logging.getLogger(__name__)


def read_job_file(path: str | Path, keys: tuple[str, ...], kind: str, job: str) -> dict | None:
    """{key: array for keys, "meta": dict} of a job's per-object .npz (keys[0] the (N, 25) grasps, the rest (N,)
    arrays), None if absent; a ValueError naming the file and the job that remakes it if corrupt."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in keys}
            out["meta"] = json.loads(str(z["meta_json"]))
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{kind} file '{path}' is unreadable ({e}); delete it and rerun "
                         f"python -m dexgrasp_system.data.{job}") from e
    n = len(out[keys[0]])
    if out[keys[0]].shape != (n, 25) or any(out[k].shape != (n,) for k in keys[1:]):
        raise ValueError(f"{kind} file '{path}' has inconsistent shapes")
    return out


def load_job_config(cls, path: str | Path, **overrides):
    """The frozen dataclass ``cls`` from the YAML mapping at ``path`` (a job's settings), the ``overrides`` over it;
    a ValueError naming the file for anything but a mapping of ``cls``'s fields (``cls`` checks the values)."""
    import yaml

    raw = yaml.safe_load(Path(path).read_text())
    if not isinstance(raw, dict):
        raise ValueError(f"'{path}' must hold a mapping")
    unknown = sorted(set(raw) - set(cls.__dataclass_fields__))
    if unknown:
        raise ValueError(f"'{path}': unknown keys {unknown}")
    return cls(**{**raw, **overrides})


def up_to_date(read: Callable[[Path], dict | None], path: Path, expected: dict) -> bool:
    """Whether the job file at ``path`` exists, reads, and its meta holds every value of ``expected`` (settings,
    and the checksums of the files it was made from); a corrupt file is warned about and redone."""
    try:
        d = read(path)
    except ValueError as e:
        log.warning("%s; redoing it", e)
        return False
    return d is not None and all(d["meta"].get(k) == v for k, v in expected.items())


def interleave_by_family(shards: list[tuple[str, Path]]) -> list[tuple[str, Path]]:
    """Round-robin over families (<set>_<family>_<index> file names), so a partial run covers each family."""
    groups: dict[str, list] = {}
    for s, p in sorted(shards, key=lambda sp: sp[1].stem):
        groups.setdefault(p.stem.removeprefix(f"{s}_").rsplit("_", 1)[0], []).append((s, p))
    out, lists = [], list(groups.values())
    for i in range(max(map(len, lists), default=0)):
        out += [g[i] for g in lists if i < len(g)]
    return out


def interleaved_shards(root: Path, sets) -> list[tuple[str, Path]]:
    """(set, path) of the sets' shards, families interleaved; a ValueError naming `make data` when there are none."""
    shards = find_shards(root, tuple(sets))
    if not shards:
        raise ValueError(f"no shards for sets {list(sets)} under '{root / 'shards'}'; make them with `make data`")
    return interleave_by_family(shards)


def objects_to_do(root: Path, sets, max_objects: int | None, read: Callable[[Path], dict | None],
                  path_of: Callable[[Path, str, str], Path], expected: dict,
                  keep: Callable[[Path], bool] | None = None) -> tuple[list, list]:
    """(order, todo) of a per-object job: the sets' shards (those ``keep(shard path)`` passes, if given), families
    interleaved, the first ``max_objects``; and those of them whose job file (``path_of(root, set, object)``, read
    by ``read``) is missing, corrupt or stale, i.e. lacks a value of ``expected`` or was made from another version
    of its shard. ValueError without shards."""
    order = [(s, p) for s, p in interleaved_shards(root, sets) if keep is None or keep(p)][:max_objects]
    todo = [(s, p) for s, p in order
            if not up_to_date(read, path_of(root, s, p.stem), {**expected, "shard_sha256": expected_sha256(p)})]
    return order, todo


Finish = Callable[[str, Path, dict, dict], dict | None]


def run_objects(todo: list[tuple[str, Path]], work: Callable, args: tuple, num_workers: int, finish: Finish,
                desc: str, progress: bool = True) -> dict[str, str]:
    from tqdm import tqdm

    if num_workers < 1:
        raise ValueError(f"num_workers={num_workers} must be >= 1")
    failed: dict[str, str] = {}
    bar = tqdm(total=len(todo), desc=desc, unit="obj", disable=not progress)

    def done(s: str, p: Path, get: Callable[[], tuple[dict, dict]]) -> None:
        try:
            postfix = finish(s, p, *get())
            if postfix:
                bar.set_postfix(postfix)
        except Exception as e:  # one bad object must not stop the others
            log.error("%s %s failed: %s", desc.split()[0], p, e)
            failed[p.stem] = f"{type(e).__name__}: {e}"
        bar.update()

    try:
        if num_workers == 1:
            for s, p in todo:
                done(s, p, lambda p=p: work(str(p), *args))
        elif todo:
            import ray

            from dexgrasp_system.sim.parallel import ensure_ray

            ensure_ray(num_workers)
            remote = ray.remote(num_cpus=1)(work)
            pending = {remote.remote(str(p), *args): (s, p) for s, p in todo}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                s, p = pending.pop(ready[0])
                done(s, p, lambda r=ready[0]: ray.get(r))
    finally:
        bar.close()
    return failed


def job_main(prog: str, doc: str, run: Callable[..., dict], argv: list[str] | None = None) -> int:
    """The shared command line of a per-object data job: --data, --sets, --num-workers, --max-objects,
    --no-progress. ``run(root, sets, num_workers=, max_objects=, progress=)`` returns the summary printed as JSON.
    Exit 2 for bad input (named on stderr), 1 if an object failed, else 0."""
    ap = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=None, help="dataset root (default: the committed data/grasps)")
    ap.add_argument("--sets", default="train", help="comma-separated object sets (default: train)")
    ap.add_argument("--num-workers", type=int, default=1, help="Ray workers, one object each (default: 1)")
    ap.add_argument("--max-objects", type=int, default=None, help="only the first N objects (families interleaved)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.num_workers < 1:
        ap.error(f"--num-workers {args.num_workers} must be >= 1")
    if args.max_objects is not None and args.max_objects < 1:
        ap.error(f"--max-objects {args.max_objects} must be >= 1")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        summary = run(args.data, tuple(s for s in args.sets.split(",") if s), num_workers=args.num_workers,
                      max_objects=args.max_objects, progress=not args.no_progress)
    except (FileNotFoundError, ValueError) as e:
        print(f"{prog.rsplit('.', 1)[-1]}: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1))
    return 1 if summary["failed"] else 0

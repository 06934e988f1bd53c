"""One resumable job over objects, in this process or as Ray tasks: what data.densify and data.flywheel share.

``run_objects(todo, work, args, num_workers, finish, desc)`` calls ``work(str(shard_path), *args)`` for
every (set, shard_path) of ``todo`` and hands each result to ``finish(set, shard_path, arrays, stats)``,
which writes it and may return a progress-bar postfix. One object failing is logged and recorded; it
does not stop the others. Returns {object: "Error: message"} of the failures.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)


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

"""The dataset job: synthesise, label, jitter, add random baselines, write one shard per object.

``python -m dexgrasp_system.data.generate --sets train,test,egad_like,ycb_like [--max-objects N]
[--grasps-per-object K] [--negatives-per-positive J] [--random-per-object R] [--num-workers W]
[--ray-address ADDR] [--out DIR] [--seed S]``

The objects still to do run with the sets interleaved in proportion to what each has left
(``interleave_sets``), each set in family-interleaved order. One Ray task per object (a local Ray
with all cores by default, ``--ray-address`` for a cluster; ``--num-workers 1`` runs the objects one
after another in this process, without Ray). A task builds the object, runs the synthesiser, keeps
the grasps that passed its filters, labels them under both protocols, jitters the successful ones
(under either protocol) into J perturbed grasps each, adds R random baseline grasps, labels those
too, samples the view camera poses and returns the shard. The driver writes it atomically (so a
cluster needs no shared filesystem) and rewrites the manifest after each.

Resumable: objects whose shard exists and verifies are skipped; corrupt shards are redone. A kill
loses at most the shards in flight. Measured: the simulator costs about 0.1 s (strict) + 0.25 s
(dexdiffuser) per grasp on one core, on top of synthesis.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shlex
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from dexgrasp_system.data.manifest import build_manifest, default_root, scan_shards, shard_entry, write_manifest
from dexgrasp_system.data.negatives import (
    NEGATIVES_VERSION,
    JitterConfig,
    RandomGraspConfig,
    jitter_parents,
    jitter_with,
    joint_limits,
    random_grasps,
    random_palm_poses,
)
from dexgrasp_system.data.shards import (
    DIRECTIONS,
    ENERGY_NAMES,
    LABEL_PROTOCOLS,
    SHARD_FORMAT_VERSION,
    SOURCE_JITTERED,
    SOURCE_NAMES,
    SOURCE_RANDOM,
    SOURCE_SYNTHESISED,
    Shard,
    failure_codes,
    shard_path,
    write_shard,
)
from dexgrasp_system.grasp.representation import check_grasps, make_grasps
from dexgrasp_system.objects.build import build_object
from dexgrasp_system.objects.model import ObjectModel, ObjectSpec
from dexgrasp_system.objects.sets import SET_NAMES, object_set
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV
from dexgrasp_system.perception.render import render_depth
from dexgrasp_system.perception.views import sample_camera_poses
from dexgrasp_system.sim.protocol import load_protocol
from dexgrasp_system.sim.trial import GraspTrialSimulator, TrialResults

log = logging.getLogger(__name__)

GENERATOR_VERSION = 1
MIN_VISIBLE_POINTS = 64  # a view must show at least this many object pixels (as render_view requires)


@dataclass(frozen=True)
class JobConfig:
    """Everything that decides a dataset's content, plus where and how the job runs."""

    sets: tuple[str, ...] = SET_NAMES  # object sets to generate
    max_objects: int | None = None  # at most this many objects per set (family-interleaved order), None for all
    grasps_per_object: int = 64  # K: grasps asked of the synthesiser per object
    # J = jitter.num_per_grasp perturbed copies of each successful grasp, all labelled: a copy costs one trial
    # per protocol, a synthesised grasp ~1 s of optimisation. 15 since 2026-12-14 (the jobs that grew the
    # committed dataset past 100k grasps; earlier shards used 8, 4 and 1, and each shard records its own J).
    jitter: JitterConfig = JitterConfig(num_per_grasp=15)
    random_per_object: int = 16  # R: random baseline grasps per object
    random: RandomGraspConfig = RandomGraspConfig()
    num_views: int = 10  # camera poses per object
    seed: int = 0  # job seed; every object's streams derive from (seed, set, object name)
    out: Path | None = None  # dataset root; None = <repo>/data/grasps
    num_workers: int | None = None  # local Ray CPUs (None = all cores); 1 = in-process, no Ray
    ray_address: str | None = None  # Ray cluster address, e.g. "ray://host:10001"

    def __post_init__(self):
        unknown = [s for s in self.sets if s not in SET_NAMES]
        if unknown or not self.sets:
            raise ValueError(f"unknown or no object sets {unknown}; choose from {', '.join(SET_NAMES)}")
        for name in ("grasps_per_object", "random_per_object"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 0")
        if not self.num_views >= 1:
            raise ValueError(f"{self.num_views=} must be >= 1")
        if self.max_objects is not None and not self.max_objects >= 1:
            raise ValueError(f"{self.max_objects=} must be >= 1 (or None for all)")
        if self.num_workers is not None and not self.num_workers >= 1:
            raise ValueError(f"{self.num_workers=} must be >= 1 (or None for all cores)")


@dataclass
class FakeSynthesisResult:
    """The shape of data.synthesis.SynthesisResult, for the test synthesisers below."""

    grasps_M: np.ndarray  # (N, 25)
    energies: dict[str, np.ndarray] = field(default_factory=dict)  # ENERGY_NAMES -> (N,)
    passed: np.ndarray | None = None  # (N,) bool


def fake_synthesize(obj: ObjectModel, num_grasps: int, seed: int, config=None) -> FakeSynthesisResult:
    """FOR TESTS: cheap stand-in grasps, the palm 5-15 mm before the surface along random approaches, the
    fingers half closed (with joint noise). All pass; energies are 0. Not a grasp synthesiser."""
    rng = np.random.default_rng(seed)
    X_MH = random_palm_poses(obj.mesh, num_grasps, rng, (0.005, 0.015))
    q = np.zeros((num_grasps, 16))
    q[:, [1, 2, 3, 5, 6, 7, 9, 10, 11]] = 0.5
    q[:, 12:16] = (1.0, 0.3, 0.5, 0.5)
    lo, hi = joint_limits()
    q = np.clip(q + rng.normal(scale=0.05, size=q.shape), lo, hi)
    return FakeSynthesisResult(make_grasps(X_MH[:, :3, 3], X_MH[:, :3, :3], q),
                               {k: np.zeros(num_grasps) for k in ENERGY_NAMES}, np.ones(num_grasps, bool))


def heuristic_synthesize(obj: ObjectModel, num_grasps: int, seed: int, config=None) -> FakeSynthesisResult:
    """FOR TESTS AND BENCHMARKS: sim.sanity.heuristic_grasps (fingers closed until contact). Slow: about
    10-25 s per grasp on the 2-core reference machine. Energies are NaN."""
    from dexgrasp_system.sim.sanity import heuristic_grasps

    g = heuristic_grasps(obj, num_grasps, np.random.default_rng(seed)) if num_grasps else np.zeros((0, 25))
    return FakeSynthesisResult(g, {k: np.full(num_grasps, np.nan) for k in ENERGY_NAMES}, np.ones(num_grasps, bool))


def _default_synthesize():
    from dexgrasp_system.data.synthesis import synthesize  # looked up only when no synthesiser is injected

    return synthesize


SYNTHESIZERS = {"default": _default_synthesize, "fake": lambda: fake_synthesize,
                "heuristic": lambda: heuristic_synthesize}


def synthesizer_name(fn) -> str:
    """'module.qualname' of a synthesiser (this module's real name, also when it runs as __main__)."""
    module = getattr(fn, "__module__", "?")
    if module == "__main__":
        module = getattr(getattr(sys.modules["__main__"], "__spec__", None), "name", module)
    return f"{module}.{getattr(fn, '__qualname__', type(fn).__name__)}"


def synthesizer_version(fn):
    """``fn.VERSION`` or its module's ``SYNTHESIS_VERSION``, else None."""
    return getattr(fn, "VERSION", None) or getattr(sys.modules.get(getattr(fn, "__module__", "")),
                                                   "SYNTHESIS_VERSION", None)


def object_seeds(seed: int, set_name: str, object_name: str) -> list[np.random.SeedSequence]:
    """Four independent streams (synthesis, jitter, random grasps, views) of one object."""
    return np.random.SeedSequence([int(seed), zlib.crc32(f"{set_name}/{object_name}".encode())]).spawn(4)


def stored(g) -> np.ndarray:
    """Grasps rounded to the float32 the shard stores (as float64), so labels describe the stored grasps."""
    return np.asarray(g, np.float32).astype(np.float64).reshape(-1, 25)


def check_synthesis(result, name: str) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """(grasps (N, 25), energies, passed (N,) bool) from a SynthesisResult, or a ValueError naming the problem."""
    g = np.zeros((0, 25)) if len(result.grasps_M) == 0 else check_grasps(result.grasps_M, name).double().numpy()
    passed = np.ones(len(g), bool) if result.passed is None else np.asarray(result.passed, bool).reshape(-1)
    missing = [k for k in ENERGY_NAMES if k not in result.energies]
    if missing or len(passed) != len(g):
        raise ValueError(f"{name}: the synthesiser returned energies without {missing} or {len(passed)} 'passed' "
                         f"flags for {len(g)} grasps; expected keys {ENERGY_NAMES} and one flag per grasp")
    return g, {k: np.asarray(result.energies[k], float).reshape(-1) for k in ENERGY_NAMES}, passed


def view_poses(obj: ObjectModel, num_views: int, rng: np.random.Generator, max_tries: int = 20) -> np.ndarray:
    """(num_views, 4, 4) camera poses X_MC from which the object shows >= MIN_VISIBLE_POINTS depth pixels."""
    poses = []
    for _ in range(max_tries * num_views):
        X_MC = sample_camera_poses(1, rng)[0]
        depth = render_depth(obj.mesh.vertices, obj.mesh.faces, X_MC, AZURE_KINECT_NFOV)
        if len(AZURE_KINECT_NFOV.depth_to_points_C(depth)) >= MIN_VISIBLE_POINTS:
            poses.append(X_MC)
            if len(poses) == num_views:
                return np.stack(poses)
    raise ValueError(f"object '{obj.spec.name}': only {len(poses)} of {max_tries * num_views} camera poses see it")


def _label(sims: dict[str, GraspTrialSimulator], g: np.ndarray) -> dict[str, TrialResults | None]:
    return {P: sim.run(g) if len(g) else None for P, sim in sims.items()}


def _columns(parts: list[dict[str, TrialResults | None]], n: int) -> dict:
    """Shard columns (labels, displacements, rotations, failure codes, penetration) for n labelled grasps."""
    cols = {"labels": {}, "displacement_m": {}, "rotation_rad": {}, "failure": {}, "pen_m": np.zeros(n)}
    for P in LABEL_PROTOCOLS:
        results = [p[P] for p in parts if p[P] is not None]
        r = TrialResults.concatenate(results) if results else None
        disp, rot = np.full((n, len(DIRECTIONS)), np.nan), np.full((n, len(DIRECTIONS)), np.nan)
        if r is not None:
            idx = [DIRECTIONS.index(d) for d in r.directions]
            disp[:, idx], rot[:, idx] = r.displacement_m, r.rotation_rad
        cols["labels"][P] = r.success if r is not None else np.zeros(0, bool)
        cols["failure"][P] = failure_codes(r.failure if r is not None else [])
        cols["displacement_m"][P], cols["rotation_rad"][P] = disp, rot
        if r is not None:  # the same hand-surface query under every protocol
            cols["pen_m"] = r.initial_penetration_m
    return cols


def make_object_shard(set_name: str, spec_json: str, config: JobConfig, synthesize_fn) -> tuple[Shard, dict]:
    """The Ray task of one object: returns (its shard, small stats). See the module docstring for the steps."""
    torch.set_num_threads(1)  # a task owns one core (Ray num_cpus=1); more threads only contend
    t0 = time.perf_counter()
    spec = ObjectSpec.from_json(spec_json)
    obj = build_object(spec)
    s_syn, s_jit, s_rnd, s_view = object_seeds(config.seed, set_name, spec.name)
    synth_seed = int(s_syn.generate_state(1)[0])
    result = synthesize_fn(obj, config.grasps_per_object, synth_seed) if config.grasps_per_object else \
        FakeSynthesisResult(np.zeros((0, 25)), {k: np.zeros(0) for k in ENERGY_NAMES}, np.zeros(0, bool))
    g_all, energies, passed = check_synthesis(result, f"synthesised grasps of '{spec.name}'")
    g_syn = stored(g_all[passed])
    t1 = time.perf_counter()
    sims = {P: GraspTrialSimulator(obj, P) for P in LABEL_PROTOCOLS}
    lab_syn = _label(sims, g_syn)
    ok = np.zeros(len(g_syn), bool)  # successful under either protocol
    for r in lab_syn.values():
        if r is not None:
            ok |= r.success
    J = config.jitter.num_per_grasp
    g_jit = stored(jitter_with(g_syn[ok], np.random.default_rng(s_jit), config.jitter))
    g_rnd = stored(random_grasps(obj.mesh, config.random_per_object, np.random.default_rng(s_rnd), config.random))
    lab_rest = _label(sims, np.concatenate([g_jit, g_rnd]))
    t2 = time.perf_counter()
    n_syn, n_jit, n_rnd = len(g_syn), len(g_jit), len(g_rnd)
    N = n_syn + n_jit + n_rnd
    cols = _columns([lab_syn, lab_rest], N)
    source = np.repeat(np.array([SOURCE_SYNTHESISED, SOURCE_JITTERED, SOURCE_RANDOM], np.uint8), [n_syn, n_jit, n_rnd])
    parent = np.full(N, -1, np.int32)
    parent[n_syn:n_syn + n_jit] = np.flatnonzero(ok)[jitter_parents(int(ok.sum()), J)]
    nan = np.full(n_jit + n_rnd, np.nan)
    energy_cols = {k: np.concatenate([energies[k][passed], nan]) for k in ENERGY_NAMES}
    X_MC = view_poses(obj, config.num_views, np.random.default_rng(s_view))
    positives = {P: int(cols["labels"][P].sum()) for P in LABEL_PROTOCOLS}
    by_source = {name: {P: int(cols["labels"][P][source == code].sum()) for P in LABEL_PROTOCOLS}
                 for code, name in enumerate(SOURCE_NAMES)}
    counts = {"synthesised": len(g_all), "passed": n_syn, "jittered": n_jit, "random": n_rnd, "total": N,
              "positives": positives, "positives_by_source": by_source}
    meta = {"format_version": SHARD_FORMAT_VERSION, "set": set_name, "object": spec.name, "counts": counts,
            "versions": {"generator": GENERATOR_VERSION, "shard_format": SHARD_FORMAT_VERSION,
                         "negatives": NEGATIVES_VERSION, "synthesizer": synthesizer_name(synthesize_fn),
                         "synthesizer_version": synthesizer_version(synthesize_fn),
                         **{f"protocol_{P}": load_protocol(P).version for P in LABEL_PROTOCOLS}},
            "seeds": {"job": config.seed, "synthesis": synth_seed, "object_entropy": list(s_syn.entropy)},
            "config": {"grasps_per_object": config.grasps_per_object, "jitter": dataclasses.asdict(config.jitter),
                       "random_per_object": config.random_per_object, "random": dataclasses.asdict(config.random),
                       "num_views": config.num_views}}
    shard = Shard(spec_json=spec.to_json(), X_MC=X_MC, grasps_M=np.concatenate([g_syn, g_jit, g_rnd]),
                  source=source, parent=parent, energies=energy_cols, meta=meta, **cols)
    stats = {"set": set_name, "object": spec.name, **counts, "synthesis_s": t1 - t0, "label_s": t2 - t1,
             "wall_s": time.perf_counter() - t0}
    return shard, stats


def interleave_families(specs) -> list[ObjectSpec]:
    """The specs in round-robin family order (the first of each family, then the second, ...), keeping
    each family's own order. Any prefix of the result then spans every family, so a job that stops
    early (or --max-objects) still yields a diverse dataset rather than the first family only."""
    by_family: dict[str, list[ObjectSpec]] = {}
    for spec in specs:
        by_family.setdefault(spec.family, []).append(spec)
    queues = list(by_family.values())
    out = []
    for k in range(max((len(q) for q in queues), default=0)):
        out.extend(q[k] for q in queues if k < len(q))
    return out


def interleave_sets(items: list[tuple[str, ObjectSpec]]) -> list[tuple[str, ObjectSpec]]:
    """(set, spec) pairs reordered so that every set advances in proportion to its size: the k-th of a
    set's n items goes at fraction (k + 0.5) / n of the run, ties in the given set order. Each set
    keeps its own order. A job that stops early then leaves, say, train and test equally far along."""
    counts: dict[str, int] = {}
    keyed = []
    for i, (s, spec) in enumerate(items):
        keyed.append((s, counts.get(s, 0), i, spec))
        counts[s] = counts.get(s, 0) + 1
    first = {s: n for n, s in enumerate(dict.fromkeys(s for s, _ in items))}
    keyed.sort(key=lambda k: ((k[1] + 0.5) / counts[k[0]], first[k[0]], k[2]))
    return [(s, spec) for s, _, _, spec in keyed]


def select_objects(sets, max_objects: int | None) -> list[tuple[str, ObjectSpec]]:
    """(set, spec) of the first max_objects objects of each set in family-interleaved order
    (interleave_families), sets in the given order."""
    return [(s, spec) for s in sets for spec in interleave_families(object_set(s))[:max_objects]]


def run_job(config: JobConfig, synthesize_fn=None, command: str | None = None, progress: bool = True) -> dict:
    """Generates every missing or invalid shard, keeping the manifest current; returns a summary dict.

    ``synthesize_fn(obj, num_grasps, seed) -> SynthesisResult`` defaults to data.synthesis.synthesize.
    """
    from tqdm import tqdm

    root = Path(config.out if config.out is not None else default_root())
    fn = synthesize_fn if synthesize_fn is not None else _default_synthesize()
    command = command if command is not None else f"dexgrasp_system.data.generate.run_job({config!r})"
    entries, invalid = scan_shards(root)  # verifies what is there; invalid shards are redone
    objects = select_objects(config.sets, config.max_objects)
    rel = {(s, spec.name): shard_path(root, s, spec.name).relative_to(root).as_posix() for s, spec in objects}
    todo = interleave_sets([(s, spec) for s, spec in objects if rel[(s, spec.name)] not in entries])
    write_manifest(root, build_manifest(entries, invalid, command))
    summary = {"root": str(root), "objects": len(objects), "skipped": len(objects) - len(todo), "done": 0,
               "failed": {}, "grasps": 0, "counts": {}}
    bar = tqdm(total=len(todo), desc=f"objects ({summary['skipped']} already done)", unit="obj",
               disable=not progress, dynamic_ncols=True)
    t0 = time.perf_counter()

    def finish(key, shard: Shard, stats: dict) -> None:
        path = shard_path(root, *key)
        digest = write_shard(path, shard)
        entries[rel[key]] = shard_entry(root, key[0], path, shard, digest)
        invalid[:] = [d for d in invalid if d["file"] != rel[key]]
        write_manifest(root, build_manifest(entries, invalid, command))
        summary["done"] += 1
        summary["grasps"] += stats["total"]
        for k in ("synthesised", "passed", "jittered", "random"):
            summary["counts"][k] = summary["counts"].get(k, 0) + stats[k]
        (log.debug if progress else log.info)(
            "%s/%s: %d grasps (%d synthesised of %d, %d jittered, %d random), synthesis %.0f s, labels %.0f s",
            *key, stats["total"], stats["passed"], stats["synthesised"], stats["jittered"], stats["random"],
            stats["synthesis_s"], stats["label_s"])
        bar.update(1)
        bar.set_postfix(grasps_per_s=f"{summary['grasps'] / max(time.perf_counter() - t0, 1e-9):.2f}")

    def fail(key, e: Exception) -> None:
        log.error("object %s/%s failed: %s", *key, e)
        summary["failed"][f"{key[0]}/{key[1]}"] = f"{type(e).__name__}: {e}"
        bar.update(1)

    try:
        if config.num_workers == 1 and config.ray_address is None:
            for s, spec in todo:
                try:
                    shard, stats = make_object_shard(s, spec.to_json(), config, fn)
                except Exception as e:  # one bad object must not stop the others
                    fail((s, spec.name), e)
                    continue
                finish((s, spec.name), shard, stats)
        elif todo:
            _run_ray(config, fn, todo, finish, fail)
    finally:
        bar.close()
    write_manifest(root, build_manifest(entries, invalid, command))
    summary["wall_s"] = time.perf_counter() - t0
    summary["grasps_per_s"] = summary["grasps"] / max(summary["wall_s"], 1e-9)
    return summary


def _run_ray(config: JobConfig, fn, todo, finish, fail) -> None:
    import ray

    from dexgrasp_system.sim.parallel import ensure_ray

    started_here = not ray.is_initialized()
    ensure_ray(config.num_workers, config.ray_address)
    try:
        remote = ray.remote(num_cpus=1)(make_object_shard)
        pending = {remote.remote(s, spec.to_json(), config, fn): (s, spec.name) for s, spec in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            key = pending.pop(done[0])
            try:
                shard, stats = ray.get(done[0])
            except Exception as e:  # a task's exception (or a lost worker) fails that object only
                fail(key, e)
                continue
            finish(key, shard, stats)
    finally:
        if started_here:
            ray.shutdown()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="python -m dexgrasp_system.data.generate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    d = JobConfig()
    parser.add_argument("--sets", default=",".join(SET_NAMES), help="comma-separated object sets")
    parser.add_argument("--max-objects", type=int, default=None, help="at most N objects per set")
    parser.add_argument("--grasps-per-object", type=int, default=d.grasps_per_object, help="K synthesised grasps")
    parser.add_argument("--negatives-per-positive", type=int, default=d.jitter.num_per_grasp,
                        help="J jittered negatives per successful grasp")
    parser.add_argument("--random-per-object", type=int, default=d.random_per_object, help="R random grasps")
    parser.add_argument("--num-views", type=int, default=d.num_views, help="camera poses per object")
    parser.add_argument("--num-workers", type=int, default=None, help="local Ray CPUs (default all; 1 = no Ray)")
    parser.add_argument("--ray-address", default=None, help="address of a Ray cluster")
    parser.add_argument("--out", type=Path, default=None, help=f"dataset root (default {default_root()})")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    # For tests and benchmarks only: 'fake' is a cheap stand-in, 'heuristic' uses sim.sanity.heuristic_grasps.
    parser.add_argument("--synthesizer", choices=sorted(SYNTHESIZERS), default="default", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        config = JobConfig(sets=tuple(s for s in args.sets.split(",") if s), max_objects=args.max_objects,
                           grasps_per_object=args.grasps_per_object,
                           jitter=dataclasses.replace(d.jitter, num_per_grasp=args.negatives_per_positive),
                           random_per_object=args.random_per_object, num_views=args.num_views, seed=args.seed,
                           out=args.out, num_workers=args.num_workers, ray_address=args.ray_address)
        fn = SYNTHESIZERS[args.synthesizer]()
    except (ValueError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    command = shlex.join(["python", "-m", "dexgrasp_system.data.generate", *argv])
    summary = run_job(config, fn, command=command, progress=not args.no_progress)
    print(json.dumps(summary, default=str))
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())

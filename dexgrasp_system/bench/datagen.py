"""``bench datagen``: synthesis and labelling throughput, and what synthesis buys over random grasps.

On objects of the `test` set: synthesise K grasps (data/synthesis.py, its YAML defaults), draw K
random hand poses near the surface (data/negatives.py), simulate both sets under both protocols,
and report grasps per core-minute (one process, torch on one thread), success rates, penetration
and joint-angle diversity. ``--objects N`` synthesises on N objects (0: none); the rows marked
``dataset`` summarise the committed dataset (data/stats.py), every source under both protocols.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.bench.common import PROTOCOLS, write_report
from dexgrasp_system.data.negatives import random_grasps
from dexgrasp_system.data.synthesis import synthesize
from dexgrasp_system.hand import allegro_kinematics
from dexgrasp_system.objects import build_object, object_set
from dexgrasp_system.sim import metrics
from dexgrasp_system.sim.trial import GraspTrialSimulator


def _pick_objects(num: int):
    specs = object_set("test")
    families = sorted({s.family for s in specs})
    picked = []
    for k in range(num):
        fam = families[(k * 5) % len(families)]
        picked.append([s for s in specs if s.family == fam][k // len(families)])
    return picked


def run(quick: bool = False, json_path=None, mesh_dir=None, objects_per_set: int | None = None,
        data_root=None) -> dict:
    torch.set_num_threads(1)
    num_objects, K = (2, 16) if quick else (6, 32)
    num_objects = num_objects if objects_per_set is None else objects_per_set
    if num_objects < 0:
        raise ValueError(f"objects={num_objects} must be >= 0")
    rows = []
    if num_objects:
        measured, scratch = _measured_rows(num_objects, K)
        rows = _energy_rows() + measured + _flywheel_rows(_pick_objects(num_objects), scratch, data_root)
    rows += _dataset_rows(data_root)
    notes = (f"Measured rows: {num_objects} `test` objects, {K} synthesised (filtered) and {K} random grasps each, one "
             "process on one thread. Penetration is the mean over grasps of the deepest hand-surface point inside the "
             "object; diversity is the joint-angle entropy (bits, 100 bins) over the successful synthesised grasps. "
             "`dataset` rows: every grasp of the committed dataset (`python -m dexgrasp_system.data.stats`); "
             "jittered grasps are perturbations of successful synthesised ones. `flywheel` rows: on the same objects "
             "(those with shards), the shipped dexs-bps plans 2 views x 20 grasps, data.synthesis.refine refines them "
             "on the full mesh (data/flywheel.yaml), and both are labelled under strict; `strict-held per core-minute` "
             "counts planning, refining and labelling the refined grasps against synthesis plus labelling its "
             "filtered grasps, in this run.")
    return write_report("datagen", rows, json_path, notes)


def _energy_rows(batch: int = 64, repeats: int = 15) -> list[dict]:
    """Median wall time of one energy + gradient evaluation (a synthesis step's cost) with the culled
    hand-SDF penetration and with the dense reference, interleaved in one run on one object."""
    from dexgrasp_system.data.synthesis import GraspEnergy, initial_grasps, load_synthesis_config

    obj = build_object(_pick_objects(1)[0])
    cfg = load_synthesis_config(batch_size=batch)
    energies = {"culled": GraspEnergy(obj, cfg), "dense": GraspEnergy(obj, cfg, culled_penetration=False)}
    g = torch.as_tensor(initial_grasps(obj, batch, cfg, np.random.default_rng(0)), dtype=torch.float32)
    x0 = energies["culled"].norm.normalize(g)
    contacts = torch.randint(len(energies["culled"].cand), (batch, cfg.num_contacts),
                             generator=torch.Generator().manual_seed(0))
    times = {k: [] for k in energies}
    for _ in range(repeats):
        for k, energy in energies.items():
            t0 = time.perf_counter()
            x = x0.clone().requires_grad_(True)
            torch.autograd.grad(energy(x, contacts)["total"].sum(), x)
            times[k].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) * 1000 for k, v in times.items()}
    return [{"stage": f"energy+gradient, batch {batch}", "source": k, "median_ms": med[k],
             "speedup": med["dense"] / med[k]} for k in energies]


def _dataset_rows(root) -> list[dict]:
    from dexgrasp_system.data.stats import dataset_stats

    try:
        stats = dataset_stats(root)
    except FileNotFoundError:
        return []
    rows = []
    for set_name, s in {**stats["sets"], "all": stats["total"]}.items():
        scope = f"dataset {set_name} ({s['objects']} objects)"
        for src, b in s["by_source"].items():
            for p in PROTOCOLS:
                rows.append({"stage": scope, "source": src, "protocol": p, "num_grasps": b["grasps"],
                             "success_rate": b[f"success_{p}"]})
        for p in PROTOCOLS:
            row = {"stage": scope, "source": "all", "protocol": p, "num_grasps": s["grasps"],
                   "success_rate": s["positive_fraction"][p]}
            if "positives_per_object_mean" in s:
                row["positives_per_object"] = s["positives_per_object_mean"][p]
            rows.append(row)
    return rows


def _measured_rows(num_objects: int, K: int) -> list[dict]:
    lo, hi = (v.numpy() for v in allegro_kinematics().limits(dtype=torch.float64))
    synth_s = label_s = 0.0
    n_synth = n_passed = n_labelled = 0
    by = {(src, p): [] for src in ("synthesised", "random") for p in PROTOCOLS}
    pen = {src: [] for src in ("synthesised", "random")}
    q_ok = {p: [] for p in PROTOCOLS}
    scratch = {"held": 0, "core_s": 0.0}  # strict-held synthesised grasps, and synthesis + their strict labels
    for k, spec in enumerate(tqdm(_pick_objects(num_objects), desc="bench datagen", unit="object")):
        obj = build_object(spec)
        t0 = time.perf_counter()
        res = synthesize(obj, K, seed=k)
        dt = time.perf_counter() - t0
        synth_s += dt
        scratch["core_s"] += dt
        n_synth += K
        n_passed += int(res.passed.sum())
        sets = {"synthesised": res.grasps_M[res.passed], "random": random_grasps(obj.mesh, K, np.random.default_rng(k))}
        for p in PROTOCOLS:
            sim = GraspTrialSimulator(obj, p)
            for src, g in sets.items():
                if not len(g):
                    continue
                t0 = time.perf_counter()
                r = sim.run(g)
                dt = time.perf_counter() - t0
                label_s += dt
                n_labelled += len(g)
                if (src, p) == ("synthesised", "strict"):
                    scratch["held"] += int(r.success.sum())
                    scratch["core_s"] += dt
                by[(src, p)].append(r.success)
                if p == PROTOCOLS[0]:
                    pen[src].append(r.initial_penetration_m)
                if src == "synthesised":
                    q_ok[p].append(g[r.success, 9:])
    rows = [
        {"stage": "synthesis", "grasps_per_core_min": 60 * n_synth / synth_s, "note": "before filters"},
        {"stage": "synthesis_filtered", "grasps_per_core_min": 60 * n_passed / synth_s,
         "filter_pass_rate": n_passed / max(n_synth, 1)},
        {"stage": "labelling", "grasps_per_core_min": 60 * n_labelled / label_s,
         "note": "one trial per protocol per grasp"},
    ]
    for (src, p), parts in by.items():
        s = np.concatenate(parts) if parts else np.zeros(0, bool)
        row = {"stage": "measured", "source": src, "protocol": p, "success_rate": metrics.success_rate(s),
               "num_grasps": int(len(s))}
        if pen[src]:
            row["max_penetration_cm"] = metrics.mean_max_penetration_cm(np.concatenate(pen[src]))
        if src == "synthesised" and q_ok[p]:
            q = np.concatenate(q_ok[p])
            row["diversity_H_mean"], row["diversity_H_std"] = metrics.diversity(q, lo, hi)
        rows.append(row)
    return rows, scratch


def _flywheel_rows(specs, scratch: dict, data_root, views: int = 2, grasps: int = 20) -> list[dict]:
    """The data flywheel on the same objects, side by side with synthesis from scratch (see run's notes)."""
    from dexgrasp_system.data.flywheel import SCHEDULE_KEYS, load_schedule
    from dexgrasp_system.data.loader import GraspDataset
    from dexgrasp_system.data.synthesis import load_synthesis_config, refine
    from dexgrasp_system.grasp.frames import transform_grasps
    from dexgrasp_system.planning.planner import GraspPlanner

    try:
        ds = GraspDataset(data_root, ("test",), "strict")
    except ValueError:
        return []
    names = set(ds.object_names)
    specs = [s for s in specs if s.name in names]
    if not specs:
        return []
    planner = GraspPlanner.from_pretrained()
    schedule = load_schedule()
    cfg = load_synthesis_config(**{k: schedule[k] for k in SCHEDULE_KEYS})
    core_s, held = 0.0, 0
    out = {"planned": ([], []), "refined": ([], [])}  # (success, penetration) parts
    passed = []
    for k, spec in enumerate(tqdm(specs, desc="bench datagen flywheel", unit="object")):
        obj = build_object(spec)
        sim = GraspTrialSimulator(obj, "strict")
        t0 = time.perf_counter()
        g = []
        for v in range(views):
            p_OP, X_MO = ds.cloud(spec.name, v)
            g.append(transform_grasps(X_MO, planner.plan(p_OP, grasps, "dexs-bps", seed=v).grasps_O))
        g = np.concatenate(g)
        core_s += time.perf_counter() - t0
        r0 = sim.run(g)  # the unrefined grasps' labels: for the comparison, not part of the flywheel's cost
        t0 = time.perf_counter()
        res = refine(obj, g, k, cfg)
        r1 = sim.run(res.grasps_M)
        core_s += time.perf_counter() - t0
        held += int(r1.success.sum())
        passed.append(res.passed)
        for key, r in (("planned", r0), ("refined", r1)):
            out[key][0].append(r.success)
            out[key][1].append(r.initial_penetration_m)
    rows = []
    for key, (ok, pen) in out.items():
        ok = np.concatenate(ok)
        rows.append({"stage": "flywheel", "source": f"dexs-bps, {key}", "protocol": "strict",
                     "success_rate": metrics.success_rate(ok), "num_grasps": int(len(ok)),
                     "max_penetration_cm": metrics.mean_max_penetration_cm(np.concatenate(pen))})
    rows[-1]["filter_pass_rate"] = float(np.concatenate(passed).mean())
    rate = 60 * held / core_s
    base = 60 * scratch["held"] / scratch["core_s"] if scratch["core_s"] else float("nan")
    rows += [{"stage": "strict-held per core-minute", "source": "synthesis from random poses",
              "grasps_per_core_min": base, "speedup": 1.0},
             {"stage": "strict-held per core-minute", "source": "flywheel (plan, refine, label)",
              "grasps_per_core_min": rate, "speedup": rate / base}]
    return rows

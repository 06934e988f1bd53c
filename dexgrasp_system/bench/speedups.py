"""``bench speedups``: what makes a planning step cheaper on this CPU, side by side in one run (issue 16 §2).

For each method (default: `dexs-bps-esr2`, DDPM-100, and `dexs-bps-esr2-dpm`, 5 solver steps), the shipped
weights, the real partial view of `mustard_bottle` that `bench planner` uses and 200 grasps, every variant
plans ``repeats`` times after a warm-up:
- ``fp32``: the planner as shipped, one torch thread (the baseline);
- ``bf16``: the same under ``torch.autocast("cpu", torch.bfloat16)``;
- ``compile``: the denoiser's step and the evaluator's forward through ``torch.compile`` (inductor); the
  compile time is reported apart (``compile_s``: the warm-up plan);
- ``2 threads``: ``torch.set_num_threads(2)``; only meaningful on an otherwise idle machine.
Rows: median ms, the speed-up over ``fp32`` in the same run, and how far the grasps are from the ``fp32``
plan with the same seed: for every fp32 grasp its nearest variant grasp (the ranking may swap near-equal
scores), the largest such distance in hand position (mm) and in joints (rad). ``same_grasps``: within
SAME_MM and SAME_RAD. A variant is worth keeping only when it is faster *and* gives the same grasps.
"""

from __future__ import annotations

import contextlib
import copy
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.bench.common import write_report

DEFAULT_METHODS = ("dexs-bps-esr2", "dexs-bps-esr2-dpm")
VARIANTS = ("fp32", "bf16", "compile", "2 threads")
SAME_MM, SAME_RAD = 1.0, 0.01  # "the same grasps": every grasp within 1 mm and 0.01 rad of the fp32 one
SLOW_S = 20.0  # a warm-up longer than this is followed by one timed plan, not ``repeats``


def grasp_gap(ref: np.ndarray, other: np.ndarray) -> tuple[float, float]:
    """(mm, rad): over the reference grasps (B, 25), the distance to the nearest grasp of ``other`` (nearest by
    position and joints together, metres and radians), its largest position part (mm) and joint part (rad)."""
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    if ref.shape != other.shape or ref.ndim != 2 or ref.shape[1] != 25:
        raise ValueError(f"grasp_gap wants two (B, 25) arrays of one shape, got {ref.shape} and {other.shape}")
    dp = np.linalg.norm(ref[:, None, :3] - other[None, :, :3], axis=-1)  # (B, B) metres
    dq = np.abs(ref[:, None, 9:] - other[None, :, 9:]).max(axis=-1)  # (B, B) radians
    nearest = np.argmin(dp + dq, axis=1)
    rows = np.arange(len(ref))
    return float(1000 * dp[rows, nearest].max()), float(dq[rows, nearest].max())


def _compiled(planner):
    """A planner with copies of the weights whose denoiser step and evaluator forward are compiled."""
    from dexgrasp_system.planning.planner import GraspPlanner

    models = dict(planner.models)
    for key, attr in (("sampler", "denoise"), ("evaluator", "forward")):
        if models[key] is not None:
            models[key] = copy.deepcopy(models[key])  # the fp32 rows keep the eager models
            setattr(models[key], attr, torch.compile(getattr(models[key], attr), dynamic=False))
    return GraspPlanner(**models, bps=planner.bps, normalizer=planner.normalizer, config=planner.config)


def run(quick: bool = False, json_path=None, mesh_dir=None, methods: tuple[str, ...] | None = None,
        weights=None) -> dict:
    from dexgrasp_system.objects import build_object, find_object
    from dexgrasp_system.perception.views import render_views
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner, parse_method

    if mesh_dir is not None:
        raise ValueError("bench speedups plans on mustard_bottle's view; --mesh-dir does not apply")
    methods = tuple(methods or (DEFAULT_METHODS[1:] if quick else DEFAULT_METHODS))
    for m in methods:
        parse_method(m)
    repeats, num_grasps = (2 if quick else 5), 200
    obj = build_object(find_object("mustard_bottle"))
    cloud = render_views(obj.mesh.vertices, obj.mesh.faces, num_views=1, seed=0)[0].p_OP
    base = GraspPlanner.from_pretrained(weights or DEFAULT_WEIGHTS_DIR)
    rows = []
    for method in methods:
        ref = None
        for variant in tqdm(VARIANTS, desc=f"bench speedups {method}", unit="variant"):
            amp = (torch.autocast("cpu", dtype=torch.bfloat16) if variant == "bf16" else contextlib.nullcontext())
            torch.set_num_threads(2 if variant == "2 threads" else 1)
            row = {"method": method, "variant": variant, "num_grasps": num_grasps, "repeats": repeats}
            try:
                planner = _compiled(base) if variant == "compile" else base
                with amp:
                    t0 = time.perf_counter()
                    first = planner.plan(cloud, num_grasps=num_grasps, method=method, seed=0)  # warm-up
                    warm_s = time.perf_counter() - t0
                    n = 1 if warm_s > SLOW_S else repeats  # a variant far slower than fp32: one timed plan
                    times = [planner.plan(cloud, num_grasps=num_grasps, method=method, seed=0).timings_ms["total"]
                             for _ in range(n)]
            except Exception as e:  # noqa: BLE001 (a variant that cannot run here is a row, not a crash)
                rows.append(row | {"error": f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"})
                continue
            finally:
                torch.set_num_threads(1)
            row["median_ms"], row["repeats"] = float(np.median(times)), len(times)
            if variant == "compile":
                row["compile_s"] = round(warm_s, 1)
            if ref is None:
                ref = (first.grasps_O, row["median_ms"])
            mm, rad = grasp_gap(ref[0], first.grasps_O)
            row |= {"speedup": ref[1] / row["median_ms"], "max_gap_mm": mm, "max_gap_rad": rad,
                    "same_grasps": bool(mm <= SAME_MM and rad <= SAME_RAD)}
            rows.append(row)
    notes = (f"Shipped weights, mustard_bottle's partial view, {num_grasps} grasps; medians of {repeats} plans "
             "after a warm-up, all variants side by side in one process. speedup: fp32 ms / this ms, in this run. "
             f"same_grasps: every fp32 grasp has a variant grasp within {SAME_MM} mm and {SAME_RAD} rad. "
             "'2 threads' is only meaningful on an otherwise idle machine.")
    report = write_report("speedups", rows, json_path, notes)
    from dexgrasp_system.bench.common import RESULTS_DIR
    from dexgrasp_system.bench.plots import plot_speedups

    plot_speedups(rows, (Path(json_path) if json_path else RESULTS_DIR / "speedups.json").with_suffix(".png"))
    return report

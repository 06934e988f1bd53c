"""``bench fidelity``: does a generator reproduce its own training data?

On a fixed set of `train` objects and the dataset's own views of them (the clouds the model was
trained on), every method plans G grasps per view. The grasps go to the object frame M and are
compared with the object's `strict` positives (synthesised grasps and jitters that held):
- `strict_success_rate` and `median_penetration_cm` of the samples, beside the same figures for the
  positives re-simulated (`positives_*`): a generator that fits its data reaches the positives' own;
- `nearest_positive_cm` / `_deg`: median over samples of the translation and rotation to the nearest
  positive (nearest by cm + deg / 10);
- `positives_nn_cm` / `_deg`: the same leave-one-out distance among the object's *distinct*
  (synthesised) positives, i.e. how sparse the data is; a generator that generalises instead of
  memorising cannot be much nearer its data than this;
- `radial_offset_cm`: median distance of the sampled hand roots from M's origin minus the positives'
  (negative: the samples sit closer to the object's centre, the blur of averaging distinct grasps).

Default objects: the four the sampler issue measured, then one of each further family.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system.bench.common import RESULTS_DIR, write_report
from dexgrasp_system.bench.plots import plot_fidelity
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.grasp.rotations import rot6d_to_matrix
from dexgrasp_system.planning.methods import parse_method_variant, variant_base
from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR, GraspPlanner

DEFAULT_OBJECTS = ("train_box_0001", "train_bottle_0001", "train_sphere_0001", "train_mug_0002",
                   "train_capsule_0001", "train_frustum_0001", "train_superquadric_0001", "train_ellipsoid_0001")
DEFAULT_METHODS = ("dexs-bps", "ffhnet")
SOURCES = ("synthesised", "jittered")
_DEG_PER_CM = 10.0  # nearest positive by cm + deg / 10: 1 cm weighs as 10 degrees


def pose_distances(g_a: np.ndarray, g_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) translation cm and rotation deg between every pair of grasps (rows of 25) in one frame."""
    a, b = torch.as_tensor(g_a, dtype=torch.float64), torch.as_tensor(g_b, dtype=torch.float64)
    dp = torch.cdist(a[:, :3], b[:, :3]) * 100
    Ra, Rb = rot6d_to_matrix(a[:, 3:9], check=False), rot6d_to_matrix(b[:, 3:9], check=False)
    cos = (torch.einsum("aij,bij->ab", Ra, Rb) - 1) / 2  # trace(Ra^T Rb) = sum_ij Ra_ij Rb_ij
    return dp.numpy(), torch.rad2deg(torch.arccos(cos.clamp(-1, 1))).numpy()


def nearest(g: np.ndarray, ref: np.ndarray, leave_one_out: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per row of g: (cm, deg) to its nearest row of ref by cm + deg / 10."""
    dp, ang = pose_distances(g, ref)
    d = dp + ang / _DEG_PER_CM
    if leave_one_out:
        np.fill_diagonal(d, np.inf)
    j = d.argmin(axis=1)
    i = np.arange(len(g))
    return dp[i, j], ang[i, j]


def _median(x) -> float:
    x = np.asarray(x, float)
    return float(np.median(x)) if x.size else float("nan")


def object_fidelity(dataset, name: str, planners: dict[str, GraspPlanner], methods: tuple[str, ...],
                    num_views: int, grasps_per_view: int) -> list[dict]:
    """Rows for one training object: its positives re-simulated, then every method's samples."""
    from dexgrasp_system.objects import build_object
    from dexgrasp_system.sim.trial import GraspTrialSimulator

    o = dataset.object_grasps(name)
    if not 1 <= num_views <= len(o.X_MC):
        raise ValueError(f"object '{name}' has {len(o.X_MC)} views, asked for {num_views}")
    pos = o.grasps_M[o.labels].astype(np.float64)
    if len(pos) == 0:
        raise ValueError(f"object '{name}' has no strict positives to compare with; pick another")
    distinct = pos[o.source[o.labels] == 0]  # SOURCE_NAMES[0] == "synthesised"
    sim = GraspTrialSimulator(build_object(o.spec), "strict")
    ref = sim.run(pos)
    nn_cm, nn_deg = nearest(distinct, distinct, leave_one_out=True) if len(distinct) > 1 else ([], [])
    base = {"object": name, "family": o.spec.family, "positives": len(pos), "distinct_positives": len(distinct),
            "positives_strict_success_rate": float(ref.success.mean()),
            "positives_median_penetration_cm": 100 * _median(ref.initial_penetration_m),
            "positives_nn_cm": _median(nn_cm), "positives_nn_deg": _median(nn_deg)}
    r_pos = _median(np.linalg.norm(pos[:, :3], axis=1))
    rows = []
    for m in methods:
        g_M = []
        for v in range(num_views):
            p_OP, X_MO = dataset.cloud(name, v)
            res = planners[m].plan(p_OP, grasps_per_view, variant_base(m), seed=v)
            g_M.append(transform_grasps(X_MO, res.grasps_O))
        g = np.concatenate(g_M)
        out = sim.run(g)
        cm, deg = nearest(g, pos)
        rows.append({"method": m, **base, "num_grasps": len(g), "strict_success_rate": float(out.success.mean()),
                     "median_penetration_cm": 100 * _median(out.initial_penetration_m),
                     "nearest_positive_cm": _median(cm), "nearest_positive_deg": _median(deg),
                     "radial_offset_cm": 100 * (_median(np.linalg.norm(g[:, :3], axis=1)) - r_pos)})
    return rows


def summary_rows(rows: list[dict], methods: tuple[str, ...]) -> list[dict]:
    """One row per method over all objects ("object": "all"): pooled rates, medians of the per-object medians."""
    out = []
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        n = sum(r["num_grasps"] for r in rs)
        s = sum(r["strict_success_rate"] * r["num_grasps"] for r in rs) / n
        p = sum(r["positives_strict_success_rate"] * r["positives"] for r in rs) / sum(r["positives"] for r in rs)
        row = {"method": m, "object": "all", "num_grasps": n, "strict_success_rate": s,
               "positives_strict_success_rate": p, "success_ratio": s / p if p else float("nan")}
        for k in ("median_penetration_cm", "positives_median_penetration_cm", "nearest_positive_cm",
                  "nearest_positive_deg", "positives_nn_cm", "positives_nn_deg", "radial_offset_cm"):
            row[k] = _median([r[k] for r in rs])
        out.append(row)
    return out


def run(quick: bool = False, json_path=None, mesh_dir=None, methods: tuple[str, ...] | None = None,
        objects_per_set: int | None = None, views: int | None = None, grasps_per_view: int = 20,
        weights: str | Path | None = None, objects: tuple[str, ...] | None = None, data=None) -> dict:
    from dexgrasp_system.data.loader import GraspDataset

    if mesh_dir is not None:
        raise ValueError("bench fidelity measures training objects; --mesh-dir does not apply")
    from dexgrasp_system.bench.grasps import planner_for

    methods = tuple(methods or DEFAULT_METHODS)
    variants = {m: parse_method_variant(m) for m in methods}  # "method@key=value+...": planner overrides
    names = tuple(objects or DEFAULT_OBJECTS)[: (2 if quick else objects_per_set) or None]
    num_views = views or 2
    weights_dir = Path(weights) if weights else DEFAULT_WEIGHTS_DIR
    torch.set_num_threads(1)
    by_override: dict[tuple, GraspPlanner] = {}
    planners = {m: planner_for(by_override, weights_dir, ov) for m, (_, ov) in variants.items()}
    dataset = GraspDataset(data, ("train",), "strict", sources=SOURCES)
    missing = [n for n in names if n not in dataset.object_names]
    if missing:
        raise ValueError(f"objects {missing} are not in the training set")
    rows = []
    for name in tqdm(names, desc="bench fidelity", unit="object"):
        rows += object_fidelity(dataset, name, planners, methods, num_views, grasps_per_view)
    rows = summary_rows(rows, methods) + rows
    notes = (f"{len(names)} train objects, the dataset's first {num_views} views x {grasps_per_view} grasps each, "
             f"weights `{weights_dir}`. Rates are fractions; success_ratio = the samples' strict success over the "
             "positives' (goal >= 0.8, with median penetration <= 0.5 cm). positives_nn_* is how far apart the "
             "object's distinct positives are (leave-one-out): the data's own sparsity.")
    report = write_report("fidelity", rows, json_path, notes)
    plot_fidelity(rows, (Path(json_path) if json_path else RESULTS_DIR / "fidelity.json").with_suffix(".png"))
    return report

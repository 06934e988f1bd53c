"""``bench evaluator``: the paper's Table I, the DexEvaluator's frequency encodings, on our dataset.

For every encoding (F_p, F_r, F_q) of Table I (plus "none": the raw grasp only) a DexEvaluator is
trained from the same seed on the committed dataset's `train` objects (train/loops.train, the
labels of --evaluator protocol, default `strict`), then scored on every grasp of the `test` objects:
recall on positives (true-positive rate at D > 0.5), recall on negatives (true-negative rate),
accuracy, balanced accuracy, AUROC, the expected calibration error (ECE) and the majority-class
rate the accuracy must beat (bench/calibration.py), plus a reliability diagram of every encoding.
All encodings are trained and scored in one run, side by side, and beside them the shipped evaluator
(the row ``shipped (F_p,F_r,F_q)``: the score the planner reads as a probability). ``--quick`` trains
each for 300 steps instead of the default 3000 (``--steps N`` overrides both).

Where the `test` objects have sampled files (data.sampled: the planner's own grasps, labelled under
`strict`), every evaluator is also scored on those (rows with ``scored_on`` = ``sampled``): they are
what the planner must rank. Those rows add ``top1_success`` (per (object, view), does the grasp it
scores highest hold?) and ``top_fifth_success`` (what the best-scored fifth of each view holds: what a planner
that keeps the best fifth of its samples returns, as `bench grasps`' METHOD@pool=5 does) beside
``mean_success`` (what a random pick holds); their reliability diagram is ``<json stem>_reliability_sampled.png``.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import torch
from tqdm import tqdm

from dexgrasp_system.bench.calibration import classifier_metrics, plot_reliability
from dexgrasp_system.bench.common import RESULTS_DIR, write_report
from dexgrasp_system.models.dexevaluator import DexEvaluatorConfig
from dexgrasp_system.train.config import TrainConfig

# Table I's rows, in the paper's order; (0, 0, 0) is "none" (no encoding, the raw grasp only).
ENCODINGS = ((0, 0, 0), (10, 0, 0), (0, 10, 0), (0, 0, 10), (5, 5, 5), (10, 10, 10), (10, 4, 4), (20, 4, 0),
             (10, 4, 0))


SCORED_ON = ("dataset", "sampled")  # the shards' grasps; the planner's own (data.sampled)


def score_table(protocol: str, bps, normalizer, data=None, scored_on: str = "dataset"):
    """Every grasp of the dataset's `test` objects, BPS-encoded (train/data.build_table): the shards' own
    (``dataset``) or the sampled files' (``sampled``; None when there are none, or the protocol is not strict)."""
    from dexgrasp_system.data.loader import GraspDataset
    from dexgrasp_system.data.manifest import default_root
    from dexgrasp_system.train.data import build_table

    root = Path(data) if data else default_root()
    if scored_on == "sampled":
        if protocol != "strict" or not any((root / "sampled" / "test").glob("*.npz")):
            return None
        source = GraspDataset(root, ("test",), protocol, sources=("sampled",))
        names = [n for n in source.object_names if len(source.object_grasps(n).grasps_M)]
        return build_table(source, names, bps, normalizer, positives_only=False), names
    source = GraspDataset(root, ("test",), protocol)
    names = list(source.object_names)
    if not names:  # (the loader already refuses a split with no valid shards; this guards an empty one)
        raise ValueError("the dataset has no `test` objects to score the evaluators on; generate some with "
                         "`python -m dexgrasp_system.data.generate --sets test --max-objects 14`")
    return build_table(source, names, bps, normalizer, positives_only=False), names


def run(quick: bool = False, json_path=None, mesh_dir=None, steps: int | None = None, protocol: str = "strict",
        data=None, weights=None, methods: tuple[str, ...] | None = None) -> dict:
    """``weights``: the folder whose dexevaluator is the ``shipped`` row (default: the shipped weights);
    ``methods=("shipped",)`` scores only that one and trains nothing."""
    from dexgrasp_system.train.loops import train

    torch.set_num_threads(1)
    if mesh_dir is not None:
        raise ValueError("bench evaluator scores on the dataset's test split; --mesh-dir does not apply")
    if methods is not None and set(methods) - {"shipped"}:
        raise ValueError(f"bench evaluator --methods takes only 'shipped' (score --weights without training), "
                         f"got {','.join(methods)}")
    encodings = () if methods else ENCODINGS
    n_steps = steps or (300 if quick else 3000)
    from dexgrasp_system.grasp.representation import GraspNormalizer
    from dexgrasp_system.hand import allegro_kinematics
    from dexgrasp_system.models.bps import BpsBasis

    rows, curves = [], {k: {} for k in SCORED_ON}
    with tempfile.TemporaryDirectory(prefix="bench_evaluator_") as tmp:
        base = TrainConfig(model="evaluator", data=data, protocol=protocol, out=Path(tmp), runs=Path(tmp),
                           steps=n_steps, val_every=max(n_steps // 5, 1), save_every=n_steps, progress=False,
                           tensorboard=False)
        # The basis and normaliser every fresh training run makes (train/loops.py), so the test table is
        # encoded once, up front, and a missing test split fails before any training.
        bps = BpsBasis.make(base.bps_points, base.bps_radius, base.bps_seed)
        normalizer = GraspNormalizer.from_kinematics(allegro_kinematics())
        tables = {k: score_table(protocol, bps, normalizer, data, k) for k in SCORED_ON}
        tables = {k: v for k, v in tables.items() if v is not None}
        table, names = tables["dataset"]
        for enc in tqdm(encodings, desc="bench evaluator", unit="encoding"):
            cfg = replace(base, out=Path(tmp) / "x".join(map(str, enc)))
            result = train(cfg, model_config=DexEvaluatorConfig(frequencies=enc), command="bench evaluator")
            name = "none" if enc == (0, 0, 0) else ",".join(map(str, enc))
            for on, (t, _) in tables.items():
                prob = predict(result.model, t)
                curves[on][name] = (prob, t.label.numpy())
                rows.append({"encoding": name, "scored_on": on, **scores(prob, t),
                             "val_accuracy": result.metrics["val_accuracy"], "steps": result.steps})
        found = False
        for on, (t, _) in tables.items():
            shipped = shipped_row(protocol, t, bps, data, weights, on)
            if shipped is not None:
                found = True
                rows.append(shipped[0])
                curves[on][shipped[0]["encoding"]] = shipped[1]
        if not found and methods:
            raise FileNotFoundError(f"no dexevaluator checkpoint in {weights or 'the shipped weights'}")
    n_pos = int(table.label.sum())
    sampled_note = ""
    if "sampled" in tables:
        t, sn = tables["sampled"]
        sampled_note = (f" Rows `scored_on` sampled: {len(t)} (view, grasp) pairs ({int(t.label.sum())} positive) of "
                        f"the planner's own grasps on {len(sn)} `test` objects (data.sampled); top1_success is the "
                        "mean over (object, view) of whether the top-scored grasp holds, top_fifth_success of what "
                        "the best-scored fifth of the view's grasps holds, mean_success a random pick's, "
                        "auroc_in_view the mean AUROC within one view (over the views that hold both classes).")
    notes = (f"Labels: `{protocol}` protocol. The shipped row: the dexevaluator of "
             f"`{weights or 'dexgrasp_system/weights'}`. Trained {n_steps} steps each (batch {base.batch_size}, seed "
             f"{base.seed}) on the `train` objects; scored on {len(table)} (view, grasp) pairs ({n_pos} positive, "
             f"{len(table) - n_pos} negative) of {len(names)} `test` objects at D > 0.5 (each grasp seen from "
             "every view of its object); val_accuracy is on "
             "the held-out 10% of `train` objects. Rates are fractions; majority_rate is what always answering "
             "the larger class scores; ece the expected calibration error over 10 equal-width bins (the "
             "reliability diagram is next to this file). The paper's (10, 4, 0) accuracy is 80.91%." + sampled_note)
    report = write_report("evaluator", rows, json_path, notes)
    out = Path(json_path) if json_path else RESULTS_DIR / "evaluator.json"
    plot_reliability(curves["dataset"], out.with_name(out.stem + "_reliability.png"))
    if curves["sampled"]:
        plot_reliability(curves["sampled"], out.with_name(out.stem + "_reliability_sampled.png"),
                         title="bench evaluator: reliability on the planner's own grasps of the test objects")
    return report


def scores(prob, table) -> dict:
    """classifier_metrics, plus over the table's views (rows of bps): top1_success, top_fifth_success (the mean
    label of the ceil(n / 5) best-scored of a view's n grasps), mean_success and auroc_in_view, the mean AUROC
    within one view over the views that hold both classes (what ranking the grasps of one cloud needs, as ESR
    and the grasp selector do; the pooled AUROC also rewards telling objects apart)."""
    import numpy as np

    from dexgrasp_system.bench.calibration import auroc

    y = table.label.numpy() > 0.5
    out = classifier_metrics(prob, y)
    rows = table.view_row.numpy()
    top, fifth, within = [], [], []
    for r in np.unique(rows):
        m = rows == r
        top.append(y[m][np.argmax(prob[m])])
        best = np.argsort(-prob[m], kind="stable")[:-(-m.sum() // 5)]
        fifth.append(y[m][best].mean())
        a = auroc(prob[m], y[m])
        if a is not None:
            within.append(a)
    return out | {"auroc_in_view": float(np.mean(within)) if within else None,
                  "top1_success": float(np.mean(top)) if top else None,
                  "top_fifth_success": float(np.mean(fifth)) if fifth else None, "mean_success": float(y.mean())}


def shipped_row(protocol: str, table, bps, data=None, weights=None, scored_on: str = "dataset"):
    """(row, (probabilities, labels)) of the shipped DexEvaluator on the same `test` pairs (re-encoded with
    its own BPS basis if that differs), or None when no evaluator ships. This is the score the planner
    reads as a probability, so its calibration is the one that matters."""
    from dexgrasp_system.models.checkpoint import load_checkpoint
    from dexgrasp_system.planning.planner import DEFAULT_WEIGHTS_DIR

    path = Path(weights or DEFAULT_WEIGHTS_DIR) / "dexevaluator.safetensors"
    if not path.is_file():
        return None
    ckpt = load_checkpoint(path, family="dexevaluator")
    same_basis = ckpt.bps is not None and torch.equal(ckpt.bps.b_OB, bps.b_OB)
    own = table if same_basis else score_table(protocol, ckpt.bps, ckpt.normalizer, data, scored_on)[0]
    prob, label = predict(ckpt.model, own), own.label.numpy()
    enc = ",".join(map(str, ckpt.model.config.frequencies))
    return ({"encoding": f"shipped ({enc})", "scored_on": scored_on, **scores(prob, own),
             "val_accuracy": ckpt.provenance.get("metrics", {}).get("val_accuracy"),
             "steps": ckpt.provenance.get("steps")}, (prob, label))


def predict(model, table, chunk: int = 4096):
    """Success probabilities (N,) of a DexEvaluator on every (view, grasp) item of a table."""
    model.eval()
    out = [model.predict_proba(table.x[i:i + chunk], table.bps[table.view_row[i:i + chunk]])
           for i in range(0, len(table), chunk)]
    return torch.cat(out).numpy() if out else torch.zeros(0).numpy()

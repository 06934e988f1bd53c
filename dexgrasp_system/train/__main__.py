"""`python -m dexgrasp_system.train --model {sampler,sampler-pn2,evaluator,ffhnet,ffhnet-evaluator,unidexgrasp,all}`.

Trains on the committed dataset (data/grasps) or --data DIR and writes NAME.safetensors + NAME.json
to --out (default dexgrasp_system/weights); TensorBoard logs and resume state go to --runs (default
runs/). Many processes: `torchrun --nproc_per_node N -m dexgrasp_system.train ...` (DDP; --batch-size
is per process).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

import torch

from dexgrasp_system.data.shards import LABEL_PROTOCOLS
from dexgrasp_system.models.diffusion import PREDICTION_KINDS
from dexgrasp_system.train.config import (
    CLASSIFIER_KINDS,
    DEFAULT_OUT,
    DEFAULT_RUNS,
    LR_SCHEDULES,
    MODEL_KINDS,
    SAMPLER_KINDS,
    TrainConfig,
    model_kind,
)

# `all`: every kind the planner's methods need, generators first.
ALL_KINDS = MODEL_KINDS


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m dexgrasp_system.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, choices=[*MODEL_KINDS, "all"])
    p.add_argument("--data", type=Path, default=None, help="dataset root (default: the committed data/grasps)")
    p.add_argument("--sets", default="train", help="comma-separated object sets to train on (default: train)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="checkpoint folder (default: %(default)s)")
    p.add_argument("--runs", type=Path, default=DEFAULT_RUNS, help="TensorBoard + resume state (default: %(default)s)")
    p.add_argument("--steps", type=int, default=None,
                   help="total optimiser steps (default: per model, from train/recipe.yaml)")
    p.add_argument("--batch-size", type=int, default=None,
                   help=f"grasps per step per process (default: per model, recipe.yaml, else {TrainConfig.batch_size})")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default: per model, recipe.yaml)")
    p.add_argument("--weight-decay", type=float, default=None, help="default: 5e-4 for FFHNet kinds, else 0")
    p.add_argument("--seed", type=int, default=TrainConfig.seed)
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--val-fraction", type=float, default=TrainConfig.val_fraction, help="fraction of objects held out")
    p.add_argument("--val-every", type=int, default=TrainConfig.val_every)
    p.add_argument("--save-every", type=int, default=TrainConfig.save_every)
    p.add_argument("--protocol", default="strict", choices=list(LABEL_PROTOCOLS),
                   help="label protocol whose positives the generators learn (default: %(default)s; "
                        "dexdiffuser for the paper's lenient positives)")
    p.add_argument("--lr-schedule", default=None, choices=list(LR_SCHEDULES),
                   help="default: per model, recipe.yaml (plateau for the evaluators and FFHNet)")
    p.add_argument("--dropout", type=float, default=None, help="model dropout (default: per model, recipe.yaml)")
    p.add_argument("--prediction", default=None, choices=list(PREDICTION_KINDS),
                   help="samplers: predict the noise, the clean grasp x0, or x0 through a skip connection (skip: loss "
                        "on x0; skip_edm: loss on the network's output; models/diffusion.py) (default: recipe.yaml)")
    p.add_argument("--evaluator-protocol", default="strict", choices=list(LABEL_PROTOCOLS),
                   help="label protocol the evaluators learn to predict (default: %(default)s; under the "
                        "lenient dexdiffuser protocol ~94%% of the committed grasps are positive)")
    p.add_argument("--evaluator-sources", default=",".join(TrainConfig.classifier_sources),
                   help="comma-separated grasp sources the evaluators learn (default: %(default)s; 'sampled' is the "
                        "planner's own labelled grasps, python -m dexgrasp_system.data.sampled)")
    p.add_argument("--generator-sources", default=None,
                   help="comma-separated grasp sources whose positives the generators learn (default: each stage's "
                        f"in recipe.yaml, else {','.join(TrainConfig.generator_sources)}; add 'sampled' and 'refined' "
                        "for the planner's own held grasps and the data flywheel's, python -m "
                        "dexgrasp_system.data.flywheel; 'relaxed' for the positives with their fingers opened to start "
                        "clear, python -m dexgrasp_system.data.relax)")
    p.add_argument("--table-clear", action="store_true",
                   help="generators: learn only the positives whose hand clears a table at the object's base, as the "
                        "station's table filter checks it (python -m dexgrasp_system.data.table_clear)")
    p.add_argument("--init-from", type=Path, default=None,
                   help="start from this checkpoint's weights (NAME.safetensors) at step 0 with a fresh optimiser: "
                        "a fine-tune")
    p.add_argument("--sampled-repeat", type=int, default=None,
                   help="evaluators: list each of the planner's own labelled grasps (source 'sampled') this many "
                        "times in the training table (default: per model, recipe.yaml, else 1)")
    p.add_argument("--class-balance", action=argparse.BooleanOptionalAction, default=None,
                   help="classifiers: weigh positives by negatives/positives in the BCE (default: recipe.yaml)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads per process (default 1: intra-op threads that share a core with "
                        "another job run ~20x slower here; use torchrun --nproc_per_node N for N cores)")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--paper-size", action="store_true", help="samplers: the published sizes (DexSamplerConfig.paper)")
    p.add_argument("--width", type=int, default=None, help="samplers: denoiser width D (default: the size's own)")
    p.add_argument("--blocks", type=int, default=None, help="samplers: denoiser blocks (default: the size's own)")
    p.add_argument("--film", action=argparse.BooleanOptionalAction, default=None,
                   help="samplers: the condition also as FiLM in every residual block (default: recipe.yaml)")
    p.add_argument("--cond-drop", type=float, default=None, metavar="P",
                   help="BPS samplers: replace each view's condition by a learned null with probability P in training, "
                        "for classifier-free guidance when planning (METHOD@guidance_scale=W; default: recipe.yaml's, "
                        "none for a fine-tune)")
    p.add_argument("--views-per-batch", type=int, default=None,
                   help="distinct views per batch; each view's condition is encoded once per batch, so fewer views "
                        "make a step cheaper (default: per model, recipe.yaml, else the kind's own)")
    p.add_argument("--no-finetune", action="store_true",
                   help="train only the first stage of a kind whose recipe has a fine-tune stage (recipe.yaml's "
                        "'finetune'), writing it to --out")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bars")
    p.add_argument("--no-tensorboard", action="store_true")
    return p.parse_args(argv)


RECIPE = Path(__file__).with_name("recipe.yaml")
_RECIPE_KEYS = ("steps", "lr", "lr_schedule", "dropout", "prediction", "class_balance", "batch_size", "film",
                "views_per_batch", "sampled_repeat", "cond_drop", "generator_sources", "finetune")
# What a fine-tune stage may change; the rest (and the architecture, from its checkpoint) is the first stage's.
_FINETUNE_KEYS = ("steps", "lr", "lr_schedule", "cond_drop", "views_per_batch", "batch_size", "generator_sources")
BASE_RUNS = "base"  # a two-stage kind's first stage: checkpoint and resume state under --runs/base/


def recipe(kind: str) -> dict:
    """One model kind's entry of train/recipe.yaml, with defaults: {"steps": int, "lr": float, ...,
    "finetune": None or the same dict for a second stage that starts from the first stage's weights}."""
    import yaml

    table = yaml.safe_load(RECIPE.read_text())
    entry = table.get(kind) if isinstance(table, dict) else None
    if not isinstance(entry, dict) or not {"steps", "lr"} <= set(entry) or set(entry) - set(_RECIPE_KEYS):
        raise ValueError(f"{RECIPE} must give steps and lr (and optionally {', '.join(_RECIPE_KEYS[2:])}) for "
                         f"'{kind}', got {entry}")
    out = _recipe_entry(entry)
    ft = entry.get("finetune")
    if ft is not None:
        if not isinstance(ft, dict) or not {"steps", "lr"} <= set(ft) or set(ft) - set(_FINETUNE_KEYS):
            raise ValueError(f"{RECIPE}: '{kind}'.finetune must give steps and lr (and optionally "
                             f"{', '.join(_FINETUNE_KEYS[2:])}), got {ft}")
        merged = {k: v for k, v in entry.items() if k != "finetune"}
        merged.update(ft)
        if "views_per_batch" not in ft:  # "auto" is the kind's own, not the first stage's
            merged.pop("views_per_batch", None)
        out["finetune"] = _recipe_entry(merged)
    return out


def _recipe_entry(entry: dict) -> dict:
    out = {"steps": int(entry["steps"]), "lr": float(entry["lr"]), "finetune": None}
    out["lr_schedule"] = entry.get("lr_schedule")
    out["dropout"] = None if entry.get("dropout") is None else float(entry["dropout"])
    out["prediction"] = entry.get("prediction", "epsilon")
    out["class_balance"] = bool(entry.get("class_balance", False))
    out["sampled_repeat"] = int(entry.get("sampled_repeat", 1))
    out["batch_size"] = int(entry.get("batch_size", TrainConfig.batch_size))
    out["film"] = bool(entry.get("film", False))
    out["cond_drop"] = None if entry.get("cond_drop") is None else float(entry["cond_drop"])
    vpb = entry.get("views_per_batch", "auto")
    out["views_per_batch"] = vpb if vpb in ("auto", None) else int(vpb)
    src = entry.get("generator_sources")
    if src is not None and (not isinstance(src, list) or not all(isinstance(x, str) for x in src)):
        raise ValueError(f"{RECIPE}: generator_sources must be a list of source names, got {src!r}")
    out["generator_sources"] = None if src is None else tuple(src)
    return out


def _generator_sources(args: argparse.Namespace, r: dict) -> tuple[str, ...]:
    """--generator-sources as given (to every stage), else the recipe stage's, else TrainConfig's default; a
    fine-tune of the command line's (--init-from) takes the first stage's recipe, as it does for the rest."""
    if args.generator_sources is not None:
        return tuple(s for s in args.generator_sources.split(",") if s)
    return r["generator_sources"] or TrainConfig.generator_sources


def configs(args: argparse.Namespace) -> list[TrainConfig]:
    """The runs, in order. A kind whose recipe has a fine-tune stage gives two: the first stage to
    --runs/base/, then the fine-tune from its weights to --out (--no-finetune: the first stage alone, to --out;
    --init-from: the command line's own fine-tune, one run with the first stage's recipe)."""
    kinds = ALL_KINDS if args.model == "all" else (args.model,)
    out = []
    for k in kinds:
        r = recipe(k)
        if r["finetune"] is None or args.no_finetune or args.init_from is not None:
            out.append(_config(args, k, r))
            continue
        base_runs = Path(args.runs) / BASE_RUNS
        base = _config(args, k, r, out=base_runs, runs=base_runs)
        out += [base, _config(args, k, r["finetune"], init_from=base_runs / f"{base.name}.safetensors")]
    return out


def _cond_drop(args: argparse.Namespace, r: dict) -> float | None:
    """--cond-drop as given, else the recipe's (a recipe's fine-tune stage: its own); a fine-tune of the command
    line's (--init-from) keeps its checkpoint's own unless the command line asks (as with --film: the recipe
    describes a sampler trained from scratch)."""
    if args.cond_drop is not None:
        return args.cond_drop
    return None if args.init_from is not None else r["cond_drop"]


def _views_per_batch(args: argparse.Namespace, r: dict):
    """--views-per-batch as given (checked by TrainConfig), else the recipe's, at most one view per grasp of
    the batch (a small --batch-size keeps the recipe's grouping meaningful instead of refusing it)."""
    if args.views_per_batch is not None:
        return args.views_per_batch
    vpb = r["views_per_batch"]
    return min(vpb, args.batch_size or r["batch_size"]) if isinstance(vpb, int) else vpb


def _config(args: argparse.Namespace, k: str, r: dict, out: Path | None = None, runs: Path | None = None,
            init_from: Path | None = None) -> TrainConfig:
    """One kind's run (or one stage of it): the command line where it gives a value, else the recipe's entry
    `r`; `out`/`runs`/`init_from` replace the command line's for a stage of a two-stage recipe."""
    stage = init_from is not None  # a recipe's fine-tune stage: the architecture is its first stage's
    init_from = init_from if stage else args.init_from
    ckpt = Path(out or args.out) / f"{model_kind(k).checkpoint}.safetensors"
    return TrainConfig(model=k, data=args.data, sets=tuple(s for s in args.sets.split(",") if s),
                       protocol=args.evaluator_protocol if k in CLASSIFIER_KINDS else args.protocol,
                       out=out or args.out, runs=runs or args.runs, steps=args.steps or r["steps"],
                       batch_size=args.batch_size or r["batch_size"], lr=args.lr or r["lr"],
                       weight_decay=args.weight_decay,
                       lr_schedule=args.lr_schedule or r["lr_schedule"],
                       dropout=args.dropout if args.dropout is not None else r["dropout"],
                       prediction=args.prediction or r["prediction"],
                       class_balance=r["class_balance"] if args.class_balance is None else args.class_balance,
                       sampled_repeat=(r["sampled_repeat"] if args.sampled_repeat is None else args.sampled_repeat)
                       if k in CLASSIFIER_KINDS else 1,
                       seed=args.seed,
                       classifier_sources=tuple(s for s in args.evaluator_sources.split(",") if s),
                       generator_sources=_generator_sources(args, r),
                       init_from=init_from, table_clear=args.table_clear and k not in CLASSIFIER_KINDS,
                       val_fraction=args.val_fraction, val_every=args.val_every, save_every=args.save_every,
                       # a stage's --resume is decided when it starts (starts.resumed_stage); a first stage that never
                       # saved starts afresh
                       resume=args.resume and not stage and (out is None or ckpt.exists()),
                       device=args.device, paper_size=args.paper_size and not stage,
                       width=args.width if k in SAMPLER_KINDS and not stage else None,
                       num_blocks=args.blocks if k in SAMPLER_KINDS and not stage else None,
                       cond_drop=_cond_drop(args, r) if k in SAMPLER_KINDS else None,
                       film=(args.film if args.film is not None else r["film"] and init_from is None)
                       and k in SAMPLER_KINDS and not stage,
                       views_per_batch=_views_per_batch(args, r),
                       progress=not args.no_progress, tensorboard=not args.no_tensorboard)


def main(argv: list[str] | None = None, source=None) -> int:
    """Runs the CLI; `source` (a view source, see train/data.py) replaces the dataset, for tests."""
    from dexgrasp_system.train.loops import train
    from dexgrasp_system.train.starts import resumed_stage

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parse_args(argv)
    command = "python -m dexgrasp_system.train " + shlex.join(sys.argv[1:] if argv is None else argv)
    try:
        cfgs = configs(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.threads < 1:
        print(f"error: --threads {args.threads} must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    for cfg in cfgs:
        try:
            result = train(resumed_stage(cfg, args.resume), source=source, command=command)
        except (FileNotFoundError, ValueError) as e:
            print(f"error ({cfg.model}): {e}", file=sys.stderr)
            return 1
        if result.checkpoint is not None:
            shown = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in result.metrics.items()}
            print(f"{cfg.model}: {result.steps} steps -> {result.checkpoint} {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

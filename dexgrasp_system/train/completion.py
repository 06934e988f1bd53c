"""Training of the ShapeCompleter (models/completion.py; ``train --model completion``).

Items are views, not grasps: each view of each object gives (its BPS encoding, the object's complete cloud
in the view's O) (perception/complete.py through the source's ``complete_cloud``). Objects are split into
train and validation as for every other kind (train/data.split_objects). Adam on the mean Chamfer
distance to a random TARGET_POINTS of the complete cloud, the run's lr schedule, batches of ``batch_size``
views. Checkpoints (with provenance) every
``save_every`` steps and at the end; the validation Chamfer distance every ``val_every`` steps. ``resume``
continues from the checkpoint and its optimiser state (runs/NAME/state.pt), as the other kinds do.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dexgrasp_system import paths
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import save_checkpoint
from dexgrasp_system.models.completion import ShapeCompleter, chamfer_distance
from dexgrasp_system.train.config import TrainConfig, default_model_config
from dexgrasp_system.train.data import split_objects

STATE_NAME = "state.pt"
TARGET_POINTS = 512  # complete-cloud points per training target (of COMPLETE_POINTS); validation uses all


def view_table(source, objects: list[str], bps: BpsBasis, progress: bool, desc: str):
    """(BPS features (V, K), complete clouds (V, N, 3)) over every view of ``objects``."""
    feats, targets = [], []
    views = [(o, v) for o in objects for v in range(len(source.object_grasps(o).X_MC))]
    for o, v in tqdm(views, desc=desc, disable=not progress, leave=False):
        p_OP, _ = source.cloud(o, v)
        feats.append(bps.encode(np.asarray(p_OP, np.float32))[0])
        targets.append(torch.from_numpy(np.asarray(source.complete_cloud(o, v), np.float32)))
    if not feats:
        return torch.zeros(0, bps.num_points), torch.zeros(0, 1, 3)
    return torch.stack(feats), torch.stack(targets)


@torch.no_grad()
def evaluate(model: ShapeCompleter, feats: torch.Tensor, targets: torch.Tensor) -> float | None:
    """Mean Chamfer distance (metres) over a table, in chunks; None for an empty table."""
    if len(feats) == 0:
        return None
    was = model.training
    model.eval()
    total = sum(float(chamfer_distance(model(feats[i:i + 256]), targets[i:i + 256]).sum())
                for i in range(0, len(feats), 256))
    model.train(was)
    return total / len(feats)


def train_completion(config: TrainConfig, source, command: str | None, git_commit: str, dataset_hash,
                     model_config=None):
    """Trains the ShapeCompleter on ``source``; returns (weights path, steps, metrics, model)."""
    from dexgrasp_system.train.loops import save_state
    from dexgrasp_system.train.starts import load_resume

    progress = config.progress
    ckpt_path = Path(config.out) / f"{config.name}.safetensors"
    state_path = Path(config.runs) / config.name / STATE_NAME
    torch.manual_seed(config.seed)
    start_step, state = 0, None
    if config.resume:
        ck, start_step, state = load_resume(ckpt_path, state_path, family=config.kind.family)
        model, bps = ck.model.train(), ck.bps
        if bps is None:
            raise ValueError(f"--resume: checkpoint '{ckpt_path}' lacks its BPS basis")
    else:
        bps = BpsBasis.make(config.bps_points, config.bps_radius, config.bps_seed)
        model = config.kind.build(config.run_size, model_config or default_model_config(config)).train()
    names = list(source.object_names)
    if not names:
        raise ValueError("the dataset has no objects; make some with `make data`")
    train_names, val_names = split_objects(names, config.val_fraction, config.seed)
    train_x, train_y = view_table(source, train_names, bps, progress, "train views")
    val_x, val_y = view_table(source, val_names, bps, progress, "val views")
    if len(train_x) == 0:
        raise ValueError(f"the {len(train_names)} training objects have no views")
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.effective_weight_decay)
    gen = torch.Generator().manual_seed(config.seed + start_step)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
    metrics: dict = {}
    window: list[float] = []
    started = time.time()

    def checkpoint(step: int) -> None:
        metrics.update(train_chamfer_m=float(np.mean(window[-200:])) if window else None,
                       lr=opt.param_groups[0]["lr"])
        prov = {"command": command if command is not None else " ".join(sys.argv), "git_commit": git_commit,
                "dataset_hash": dataset_hash,
                "dataset": {"root": paths.repo_relative(getattr(source, "root", "")), "sets": list(config.sets),
                            "train_objects": len(train_names), "val_objects": val_names,
                            "train_views": len(train_x), "val_views": len(val_x)},
                "model_kind": config.model, "steps": step, "seed": config.seed, "batch_size": config.batch_size,
                "lr": config.lr, "lr_schedule": config.effective_lr_schedule,
                "wall_s": round(time.time() - started, 1), "metrics": dict(metrics)}
        save_checkpoint(ckpt_path, model, None, bps, prov, weights_dtype=config.save_dtype)
        save_state(state_path, {"step": step, "optimizer": opt.state_dict(), "generator": gen.get_state()})

    bar = tqdm(range(start_step, config.steps), desc=f"train {config.model}", disable=not progress,
               initial=start_step, total=config.steps)
    step = start_step
    for step in bar:
        for g in opt.param_groups:
            g["lr"] = config.lr_at(step)
        idx = torch.randint(len(train_x), (min(config.batch_size, len(train_x)),), generator=gen)
        target = train_y[idx]
        if target.shape[1] > TARGET_POINTS:  # a fresh random half of the complete cloud each step (cheaper)
            target = target[:, torch.randperm(target.shape[1], generator=gen)[:TARGET_POINTS]]
        loss = model.loss(train_x[idx], target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        window.append(float(loss.detach()))
        if (step + 1) % config.val_every == 0 or step + 1 == config.steps:
            metrics["val_chamfer_m"] = evaluate(model, val_x, val_y)
            bar.set_postfix(train_cm=f"{100 * np.mean(window[-200:]):.2f}",
                            val_cm=f"{100 * (metrics['val_chamfer_m'] or 0):.2f}")
        if (step + 1) % config.save_every == 0 and step + 1 < config.steps:
            checkpoint(step + 1)
    final = max(step + 1, start_step) if config.steps > start_step else start_step
    metrics["val_chamfer_m"] = evaluate(model, val_x, val_y)
    checkpoint(final)
    return ckpt_path, final, dict(metrics), window, model.eval()

"""The training loop shared by every model kind: data -> features -> Adam steps -> checkpoint.

`train(config)` runs one model kind, in one process or as one rank of a torchrun DDP job. It
  1. splits the dataset's objects into train / validation (seeded, by object, `data.split_objects`; a fine-tune
     keeps its checkpoint's, `train.starts`);
  2. BPS-encodes every (object, view) cloud once (`data.build_table`); generators keep positives only;
  3. draws per-process batches from a DistributedSampler over the items (each epoch reshuffled);
  4. steps Adam (FACTS 4-5), validates every `val_every` steps (plateau scheduler on val loss);
  5. on rank 0: writes the checkpoint (models/checkpoint.py: safetensors + JSON with normaliser, BPS
     basis and provenance) to `out/NAME`, TensorBoard scalars and the resume state to `runs/NAME/`.
Resume state (`runs/NAME/train_state.pt`: step, optimiser, scheduler, noise generator) is written
with torch.save atomically; the shipped weights never need pickle. A resumed run continues the step
count up to `steps`, but its batch order restarts at a fresh epoch, so it is not bit-identical to
an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DistributedSampler
from tqdm import tqdm

from dexgrasp_system import paths
from dexgrasp_system.grasp.representation import GraspNormalizer
from dexgrasp_system.models.bps import BpsBasis
from dexgrasp_system.models.checkpoint import save_checkpoint
from dexgrasp_system.models.diffusion import DiffusionConfig
from dexgrasp_system.models.registry import model_kind
from dexgrasp_system.train import ddp
from dexgrasp_system.train.config import TrainConfig, default_model_config
from dexgrasp_system.train.data import FeatureTable, build_table, count_labels, split_objects
from dexgrasp_system.train.starts import load_init, load_resume, recorded_val_objects

log = logging.getLogger(__name__)

STATE_NAME = "train_state.pt"
_EVAL_CHUNK = 1024  # grasps per forward pass during validation
_LOSS_WINDOW = 50  # steps in the running train-loss mean that goes into the metrics


@dataclass
class TrainResult:
    checkpoint: Path | None  # the weights file (rank 0), None on other ranks
    steps: int  # total optimiser steps the model has taken
    metrics: dict
    losses: list[float] = field(default_factory=list)  # this run's per-step train losses (this rank)
    model: nn.Module | None = None  # the trained model (eval mode), on CPU


# ---------------------------------------------------------------- data


def load_source(config: TrainConfig):
    """The GraspDataset of the run, or an error that says what to do."""
    from dexgrasp_system.data.loader import GraspDataset
    from dexgrasp_system.data.manifest import default_root

    root = Path(config.data) if config.data is not None else default_root()
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder '{root}' does not exist; generate it with `make data` "
                                "(python -m dexgrasp_system.data.generate) or pass --data DIR")
    # Generators learn positives of synthesised grasps and their labelled jitters; the random baseline
    # poses (labelled positive two times in three under the lenient dexdiffuser protocol) would teach
    # them random grasps. Evaluators see every source.
    sources = config.generator_sources
    if config.is_classifier:
        sources = tuple(s for s in config.classifier_sources if config.protocol == "strict" or s != "sampled")
    dataset = GraspDataset(root, config.sets, config.protocol, sources=sources)
    if config.table_clear:
        from dexgrasp_system.data.table_clear import TableClearSource

        return TableClearSource(dataset)
    return dataset


def dataset_hash(config: TrainConfig, source) -> str | None:
    if getattr(source, "content_hash", None):
        return source.content_hash
    from dexgrasp_system.data.manifest import read_manifest

    try:
        return read_manifest(getattr(source, "root", config.data))["content_hash"]
    except (FileNotFoundError, ValueError) as e:
        warnings.warn(f"no dataset content hash for the provenance: {e}", stacklevel=2)
        return None


def no_grasps_message(num_objects: int, sources) -> str:
    """Why a dataset gave no grasps, and the command that makes each source it was asked for."""
    from dexgrasp_system.data.loader import SOURCE_JOBS

    jobs = [f"`python -m dexgrasp_system.data.{SOURCE_JOBS[s]}` ({s})" for s in sources if s in SOURCE_JOBS]
    how = f"make them with {', '.join(jobs)}" if jobs else "regenerate it with `make data`"
    return f"the dataset's {num_objects} objects hold no grasps from the sources {list(sources)}; {how}"


def make_tables(config: TrainConfig, source, bps: BpsBasis, normalizer: GraspNormalizer, progress: bool,
                keep_val: list[str] | None = None):
    """(train, val) FeatureTables. ``keep_val``: validation objects to keep (a fine-tune keeps its init's, so
    that it never trains on the objects its starting point was validated on); those the dataset has are held
    out, the rest of the dataset trains. None: ``split_objects``."""
    names = list(source.object_names)
    if not names:
        raise ValueError("the dataset has no objects; make some with `make data`")
    total, positives = count_labels(source, names)
    if total == 0:
        raise ValueError(no_grasps_message(len(names), getattr(source, "sources", None) or config.generator_sources))
    if keep_val is None:
        train_names, val_names = split_objects(names, config.val_fraction, config.seed)
    else:
        held = set(keep_val)
        train_names, val_names = [n for n in sorted(names) if n not in held], [n for n in sorted(names) if n in held]
        if not train_names:
            raise ValueError(f"every one of the dataset's {len(names)} objects is among the init's validation objects")
    positives_only = not config.is_classifier
    if positives_only:
        n_train, pos_train = count_labels(source, train_names)
        if pos_train == 0:
            raise ValueError(f"no positive grasps under protocol '{config.protocol}' in the {len(train_names)} "
                             f"training objects ({n_train} grasps, {positives} positives in the whole dataset): "
                             f"--model {config.model} trains on positives only; label the data or pick another "
                             "--protocol")
    condition = config.kind.condition
    kw = dict(positives_only=positives_only, keep_clouds=condition == "cloud", progress=progress,
              complete=condition == "complete_cloud")
    train_t = build_table(source, train_names, bps, normalizer, desc="train BPS", sampled_repeat=config.sampled_repeat,
                          **kw)
    val_t = build_table(source, val_names, bps, normalizer, desc="val BPS", **kw)
    if config.is_classifier and train_t.num_positive in (0, len(train_t)):
        warnings.warn(f"the evaluator's training split has {train_t.num_positive} positives of {len(train_t)} "
                      "grasps: one class only", stacklevel=2)
    return train_t, val_t


class IndexStream:
    """Endless item indices for this rank: one DistributedSampler epoch after another."""

    def __init__(self, n: int, info: ddp.DistInfo, seed: int, epoch: int = 0):
        self.sampler = DistributedSampler(range(n), num_replicas=info.world_size, rank=info.rank, shuffle=True,
                                          seed=seed)
        self.epoch = epoch
        self._it = self._epoch_iter()

    def _epoch_iter(self):
        self.sampler.set_epoch(self.epoch)
        return iter(self.sampler)

    def take(self, batch_size: int) -> torch.Tensor:
        out = []
        while len(out) < batch_size:
            try:
                out.append(next(self._it))
            except StopIteration:
                self.epoch += 1
                self._it = self._epoch_iter()
        return torch.tensor(out, dtype=torch.long)


class ViewGroupedStream:
    """Endless batches whose grasps come from few views: each batch holds `views_per_batch` chunks of
    batch_size // views_per_batch grasps, each chunk from one view. For the PN2 sampler, whose cloud
    encoder (FPS, ball query, shared MLPs on 2048 points) costs per distinct view in a batch, not per
    grasp. Each epoch shuffles every view's items, cuts them into chunks, shuffles the chunks and
    deals them to ranks (chunk i to rank i % world_size), so every item is seen once per epoch."""

    def __init__(self, view_row: torch.Tensor, batch_size: int, views_per_batch: int, info: ddp.DistInfo,
                 seed: int, epoch: int = 0):
        if not 1 <= views_per_batch <= batch_size:
            raise ValueError(f"{views_per_batch=} must be in [1, {batch_size=}]")
        self.chunk = batch_size // views_per_batch
        self.views_per_batch, self.batch_size = views_per_batch, batch_size
        rows = view_row.cpu()
        order = torch.argsort(rows, stable=True)
        counts = torch.bincount(rows)
        self.groups = [g for g in torch.split(order, counts.tolist()) if len(g)]
        self.info, self.seed, self.epoch = info, seed, epoch
        self._batches = self._epoch_batches()

    def _epoch_batches(self):
        gen = torch.Generator().manual_seed(self.seed * 7907 + self.epoch)
        chunks = []
        for g in self.groups:
            perm = g[torch.randperm(len(g), generator=gen)]
            chunks += list(torch.split(perm, self.chunk))
        chunks = [chunks[i] for i in torch.randperm(len(chunks), generator=gen).tolist()]
        mine = chunks[self.info.rank::self.info.world_size]
        return iter([torch.cat(mine[i:i + self.views_per_batch]) for i in range(0, len(mine), self.views_per_batch)])

    def take(self, batch_size: int) -> torch.Tensor:
        if batch_size != self.batch_size:
            raise ValueError(f"this stream deals batches of {self.batch_size}, asked for {batch_size}")
        for _ in range(2):
            try:
                return next(self._batches)
            except StopIteration:
                self.epoch += 1
                self._batches = self._epoch_batches()
        raise ValueError("no training items to draw batches from")


# ---------------------------------------------------------------- losses


def class_weight(label: torch.Tensor) -> float:
    """negatives / positives of a 0/1 label vector: the positives' BCE weight that balances the classes."""
    pos = float(label.sum())
    if pos == 0 or pos == len(label):
        raise ValueError(f"class balance needs both classes in the training table; it has {int(pos)} positives "
                         f"of {len(label)}")
    return (len(label) - pos) / pos


class LossModule(nn.Module):
    """forward(x (B, G), view_row (B,), label (B,)) -> (loss, {term: value}) for one model kind: the kind's
    registered loss (models/registry.py) on the table's per-view tensors.

    Wrapping the loss in a Module lets DDP see the whole forward (FFHNet's loss is not `forward`).
    """

    def __init__(self, kind: str, model: nn.Module, bps: torch.Tensor, clouds: torch.Tensor | None,
                 generator: torch.Generator | None = None, diffusion: DiffusionConfig | None = None,
                 pos_weight: float | None = None, normalizer: GraspNormalizer | None = None):
        super().__init__()
        self.kind, self.model, self.generator = kind, model, generator
        self.spec = model_kind(kind)
        if self.spec.loss is None:
            raise ValueError(f"model kind {kind!r} trains in a loop of its own, not through LossModule")
        self.normalizer = normalizer  # UniDexGrasp's ContactNet measures the hand in metres
        self.pos_weight = None if pos_weight is None else torch.tensor(float(pos_weight))
        self.diffusion = diffusion or DiffusionConfig()
        self.bps, self.clouds = bps, clouds  # plain attributes: not parameters, not buffers

    def forward(self, x, view_row, label):
        return self.spec.loss(self, x, view_row, label)


@torch.no_grad()
def evaluate(kind: str, model: nn.Module, table: FeatureTable, seed: int,
             diffusion: DiffusionConfig | None = None, normalizer: GraspNormalizer | None = None) -> dict:
    """Mean loss over a table (eval mode, fixed noise); classifiers add accuracy and per-class recall."""
    if len(table) == 0:
        return {}
    was_training = model.training
    model.eval()
    dev = table.x.device
    gen = torch.Generator(device=dev).manual_seed(seed)
    lm = LossModule(kind, model, table.bps, table.clouds, gen, diffusion, normalizer=normalizer)
    total, tp, tn, n_pos, n_neg = 0.0, 0, 0, 0, 0
    for i0 in range(0, len(table), _EVAL_CHUNK):
        sl = slice(i0, i0 + _EVAL_CHUNK)
        loss, terms = lm(table.x[sl], table.view_row[sl], table.label[sl])
        n = table.x[sl].shape[0]
        total += float(loss) * n
        if "logits" in terms:
            pred, y = terms["logits"] > 0, table.label[sl] > 0.5
            tp += int((pred & y).sum())
            tn += int((~pred & ~y).sum())
            n_pos += int(y.sum())
            n_neg += int((~y).sum())
    model.train(was_training)
    out = {"val_loss": total / len(table)}
    if model_kind(kind).is_classifier:
        out.update(val_accuracy=(tp + tn) / len(table), val_recall_pos=tp / n_pos if n_pos else None,
                   val_recall_neg=tn / n_neg if n_neg else None)
    return out


# ---------------------------------------------------------------- provenance and state


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=paths.REPO_DIR, capture_output=True, text=True,
                             timeout=10, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def save_state(path: Path, state: dict) -> None:
    """torch.save to a temporary file, then os.replace: a killed run leaves the old state or the new."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _tensorboard(config: TrainConfig, info: ddp.DistInfo):
    if not (config.tensorboard and info.is_main):
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        warnings.warn("TensorBoard logging is off: `pip install tensorboard` to get it", stacklevel=2)
        return None
    return SummaryWriter(log_dir=str(Path(config.runs) / config.name))


# ---------------------------------------------------------------- the loop


def build_model(config: TrainConfig, model_config=None) -> nn.Module:
    """The run's model: its kind's (models/registry.py), from model_config or the run's default config."""
    mc = model_config if model_config is not None else default_model_config(config)
    return config.kind.build(config.run_size, mc)


def train(config: TrainConfig, source=None, model_config=None, command: str | None = None) -> TrainResult:
    """Trains one model kind (see the module docstring). `source` defaults to the dataset at config.data."""
    if config.kind.loss is None:  # the completer: items are views, not grasps; its own loop (train/completion.py)
        from dexgrasp_system.train.completion import train_completion

        source = source if source is not None else load_source(config)
        path, steps, metrics, losses, model = train_completion(
            config, source, command, git_commit(), dataset_hash(config, source), model_config)
        return TrainResult(path, steps, metrics, losses, model)
    info, dev = ddp.setup(config.device)
    try:
        return _train(config, source, model_config, command, info, dev)
    finally:
        ddp.teardown()


def _train(config, source, model_config, command, info, dev) -> TrainResult:
    main = info.is_main
    progress = config.progress and main
    ckpt_path = Path(config.out) / f"{config.name}.safetensors"
    state_path = Path(config.runs) / config.name / STATE_NAME
    torch.manual_seed(config.seed)  # the same initial weights on every rank (DDP also broadcasts rank 0's)

    start_step, state, init_prov, keep_val = 0, None, None, None
    if config.resume:
        ck, start_step, state = load_resume(ckpt_path, state_path, family=config.kind.family)
        model, normalizer, bps = ck.model.train(), ck.normalizer, ck.bps
        if normalizer is None or bps is None:
            raise ValueError(f"--resume: checkpoint '{ckpt_path}' lacks its normaliser or BPS basis")
        init_prov = ck.provenance.get("init_from")  # a resumed fine-tune still names where it started
        if init_prov is not None:  # ... and keeps the validation objects it started with
            keep_val = recorded_val_objects(ck)
    elif config.init_from is not None:
        model, normalizer, bps, init_prov, keep_val = load_init(config)
    else:
        from dexgrasp_system.hand.kinematics import allegro_kinematics

        normalizer = GraspNormalizer.from_kinematics(allegro_kinematics())
        bps = BpsBasis.make(config.bps_points, config.bps_radius, config.bps_seed)
        model = build_model(config, model_config)
    model.to(dev).train()

    source = source if source is not None else load_source(config)
    train_t, val_t = make_tables(config, source, bps, normalizer, progress, keep_val)
    train_t, val_t = train_t.to(dev), val_t.to(dev)

    # fused: one kernel over all parameters, the same update (tested against the per-tensor loop); for the FiLM
    # sampler's 5.7 M parameters on one CPU core (32 views x 8 grasps) a whole step went from ~0.126 to ~0.096 s
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.effective_weight_decay,
                           fused=True)
    sched = (torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=config.plateau_patience)
             if config.uses_plateau else None)
    gen = torch.Generator(device=dev).manual_seed(config.seed * 1009 + 7919 * info.rank + start_step)
    epoch = 0
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        if sched is not None and state.get("scheduler"):
            sched.load_state_dict(state["scheduler"])
        epoch = int(state.get("epoch", 0)) + 1
    pos_weight = class_weight(train_t.label) if config.class_balance and config.is_classifier else None
    loss_module = LossModule(config.model, model, train_t.bps, train_t.clouds, gen, config.diffusion, pos_weight,
                             normalizer)
    runner = loss_module
    if info.distributed:
        # static_graph: the sampler's single-token self-attention leaves q/k without gradients; a
        # static graph tells DDP so (once) instead of waiting for them, and costs no per-step search.
        runner = nn.parallel.DistributedDataParallel(loss_module, device_ids=[dev.index] if dev.type == "cuda"
                                                     else None, static_graph=True)
    if config.views_per_batch is not None:
        stream = ViewGroupedStream(train_t.view_row, config.batch_size, config.views_per_batch, info, config.seed,
                                   epoch)
    else:
        stream = IndexStream(len(train_t), info, config.seed, epoch)
    writer = _tensorboard(config, info)
    losses: list[float] = []
    window: deque[float] = deque(maxlen=_LOSS_WINDOW)
    metrics: dict = {}
    if start_step >= config.steps:
        log.info("checkpoint '%s' is already at step %d >= --steps %d: nothing to do", ckpt_path, start_step,
                 config.steps)
    hash_ = dataset_hash(config, source) if main else None
    extra_hash = getattr(source, "extra_files_sha256", lambda: None)() if main else None  # its files, read once
    started = time.time()

    def checkpoint(step: int) -> None:
        metrics.update(train_loss=sum(window) / len(window) if window else None, lr=opt.param_groups[0]["lr"])
        if not main:
            return
        dataset = {"root": paths.repo_relative(getattr(source, "root", "")), "sets": list(config.sets),
                   "protocol": config.protocol,
                   "train_objects": len(train_t.objects), "val_objects": val_t.objects, "train_grasps": len(train_t),
                   "val_grasps": len(val_t), "positives_only": not config.is_classifier,
                   "sources": list(getattr(source, "sources", ()) or ()), "table_clear": config.table_clear,
                   "extra_files_sha256": extra_hash}
        prov = {"command": command if command is not None else " ".join(sys.argv), "git_commit": git_commit(),
                "dataset_hash": hash_, "dataset": dataset,
                "model_kind": config.model, "steps": step, "seed": config.seed, "batch_size": config.batch_size,
                "views_per_batch": config.views_per_batch,
                "world_size": info.world_size, "lr": config.lr, "lr_schedule": config.effective_lr_schedule,
                "weight_decay": config.effective_weight_decay,
                "wall_s": round(time.time() - started, 1), "metrics": dict(metrics)}
        if init_prov is not None:
            prov["init_from"] = init_prov
        if pos_weight is not None:
            prov["class_balance"] = {"pos_weight": pos_weight}
        if config.sampled_repeat != 1:
            prov["sampled_repeat"] = config.sampled_repeat
        if config.kind.role == "diffusion":  # the noise schedule it was trained under
            prov["diffusion"] = dataclasses.asdict(config.diffusion)
        save_checkpoint(ckpt_path, model, normalizer, bps, prov, weights_dtype=config.save_dtype)
        save_state(state_path, {"step": step, "optimizer": opt.state_dict(), "epoch": stream.epoch,
                                "scheduler": sched.state_dict() if sched is not None else None})

    bar = tqdm(total=config.steps, initial=min(start_step, config.steps), desc=config.name, disable=not progress)
    step = start_step
    stepwise_lr = config.effective_lr_schedule == "cosine"
    while step < config.steps:
        if stepwise_lr:
            for group in opt.param_groups:
                group["lr"] = config.lr_at(step)
        idx = stream.take(config.batch_size).to(dev)
        loss, terms = runner(train_t.x[idx], train_t.view_row[idx], train_t.label[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        value = float(loss.detach())
        if value != value:  # NaN: stop before writing a broken checkpoint
            raise FloatingPointError(f"{config.model} train loss is NaN at step {step}; lower --lr")
        losses.append(value)
        window.append(value)
        bar.update(1)
        bar.set_postfix(loss=f"{value:.4f}")
        if writer is not None:
            writer.add_scalar("train/loss", value, step)
            for k, v in terms.items():
                if k != "logits":
                    writer.add_scalar(f"train/{k}", float(v.detach()), step)
        if step % config.val_every == 0 or step == config.steps:
            metrics.update(evaluate(config.model, model, val_t, config.seed, config.diffusion, normalizer))
            if sched is not None:
                sched.step(metrics.get("val_loss", sum(window) / len(window)))
            if writer is not None:
                for k, v in metrics.items():
                    if v is not None:
                        writer.add_scalar(f"val/{k.removeprefix('val_')}", v, step)
                writer.add_scalar("train/lr", opt.param_groups[0]["lr"], step)
        if step % config.save_every == 0 or step == config.steps:
            checkpoint(step)
    bar.close()
    if writer is not None:
        writer.close()
    ddp.barrier(info)
    model.eval().cpu()
    return TrainResult(ckpt_path if main else None, max(step, start_step), dict(metrics), losses, model)

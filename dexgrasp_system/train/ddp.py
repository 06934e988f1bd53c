"""torch DDP from torchrun's environment: RANK, WORLD_SIZE, LOCAL_RANK (+ MASTER_ADDR/PORT).

One process (no WORLD_SIZE, or WORLD_SIZE=1) runs without a process group. Under torchrun the
backend is gloo on CPU and nccl on CUDA; only rank 0 writes checkpoints, logs and progress bars.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def dist_info_from_env(env=None) -> DistInfo:
    env = os.environ if env is None else env
    try:
        info = DistInfo(int(env.get("RANK", 0)), int(env.get("WORLD_SIZE", 1)), int(env.get("LOCAL_RANK", 0)))
    except ValueError as e:
        raise ValueError(f"RANK/WORLD_SIZE/LOCAL_RANK must be integers (as torchrun sets them): {e}") from e
    if info.world_size < 1 or not 0 <= info.rank < info.world_size:
        raise ValueError(f"bad torchrun environment: RANK={info.rank}, WORLD_SIZE={info.world_size}")
    return info


def setup(device: str) -> tuple[DistInfo, torch.device]:
    """Joins the process group if torchrun started us; returns (info, this process's device)."""
    info = dist_info_from_env()
    if device == "cuda":
        if not torch.cuda.is_available():
            raise RuntimeError("--device cuda was asked for, but torch sees no CUDA device; use --device cpu")
        torch.cuda.set_device(info.local_rank)
        dev = torch.device("cuda", info.local_rank)
    else:
        dev = torch.device("cpu")
    if info.distributed and not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo", rank=info.rank,
                                world_size=info.world_size)
    return info, dev


def teardown() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def barrier(info: DistInfo) -> None:
    if info.distributed and dist.is_initialized():
        dist.barrier()

"""DDP: two gloo CPU processes train one step on different batches and end with identical parameters."""

from __future__ import annotations

import os
import socket

import pytest
import torch
import torch.multiprocessing as mp

from dexgrasp_system.train.ddp import dist_info_from_env

WORLD = 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, port: int, tmp: str, model: str) -> None:
    from dexgrasp_system.grasp.representation import GraspNormalizer
    from dexgrasp_system.hand.kinematics import allegro_kinematics
    from dexgrasp_system.models.dexevaluator import DexEvaluatorConfig
    from dexgrasp_system.models.dexsampler import DexSamplerConfig
    from dexgrasp_system.train.config import TrainConfig
    from dexgrasp_system.train.loops import train
    from dexgrasp_system.train.synthetic import SyntheticViews

    torch.set_num_threads(1)
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(WORLD), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    mc = {"sampler": DexSamplerConfig(width=32, num_blocks=1, num_heads=2, head_dim=16, num_bps=64),
          "evaluator": DexEvaluatorConfig(width=32, num_blocks=1, num_bps=64)}[model]
    source = SyntheticViews(GraspNormalizer.from_kinematics(allegro_kinematics()), num_objects=3, num_grasps=8,
                            positive_rate=1.0)
    c = TrainConfig(model=model, out=f"{tmp}/weights", runs=f"{tmp}/runs", steps=1, batch_size=4, lr=1e-2,
                    bps_points=64, val_fraction=0.0, progress=False, tensorboard=False)
    r = train(c, source=source, model_config=mc, command="ddp test")
    params = {k: v.detach().clone() for k, v in r.model.named_parameters()}
    torch.save({"params": params, "loss": r.losses[0], "checkpoint": str(r.checkpoint)}, f"{tmp}/rank{rank}.pt")


@pytest.mark.parametrize("model", ["sampler", "evaluator"])
def test_two_ranks_agree_after_one_step(tmp_path, model):
    mp.spawn(_worker, args=(_free_port(), str(tmp_path), model), nprocs=WORLD, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{i}.pt", weights_only=True) for i in range(WORLD))
    assert r0["loss"] != r1["loss"]  # different batches / noise on each rank...
    for k, v in r0["params"].items():  # ...yet the all-reduced step leaves the same weights
        assert torch.equal(v, r1["params"][k]), k
    assert r0["checkpoint"].endswith(".safetensors") and r1["checkpoint"] == "None"  # only rank 0 writes
    assert len(list((tmp_path / "weights").iterdir())) == 2


def test_dist_info_from_env():
    assert dist_info_from_env({}).world_size == 1
    info = dist_info_from_env({"RANK": "1", "WORLD_SIZE": "2", "LOCAL_RANK": "1"})
    assert info.distributed and not info.is_main
    with pytest.raises(ValueError, match="bad torchrun environment"):
        dist_info_from_env({"RANK": "2", "WORLD_SIZE": "2"})

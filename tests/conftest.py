"""Shared fixtures: Drake plants of our models, built once per test session."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def sphere_shard_root(tmp_path):
    """A dataset root under tmp_path holding one committed shard, train_sphere_0001's (a few strict positives:
    small jobs), and its checksum file."""
    import shutil

    from dexgrasp_system.data.manifest import default_root

    src = default_root() / "shards" / "train"
    dst = tmp_path / "shards" / "train"
    dst.mkdir(parents=True)
    for suffix in (".npz", ".npz.sha256"):
        shutil.copy(src / f"train_sphere_0001{suffix}", dst / f"train_sphere_0001{suffix}")
    return tmp_path


@pytest.fixture(scope="session")
def robot_plant():
    """The assembled Panda + mount + Allegro + table plant (continuous, no controller)."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from dexgrasp_system import robot_models

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instances = robot_models.add_robot(plant)
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant, scene_graph, instances


@pytest.fixture(scope="session")
def hand_plant():
    """The hand-only model welded at the identity, so W = H."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from dexgrasp_system import robot_models

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    instance = robot_models.add_hand(plant, RigidTransform())
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant, scene_graph, instance


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One torch thread per test process: on a 2-core machine more only contend (tiny models run ~10x slower)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def tiny_unidex_config():
    """A UniDexGrasp config small enough to train and sample in milliseconds."""
    from dexgrasp_system.models.unidexgrasp import UniDexGraspConfig

    return UniDexGraspConfig(num_points=32, encoder_widths=(8, 16), ipdf_width=16, ipdf_layers=1, ipdf_negatives=16,
                             grid_size=512, flow_width=16, flow_layers=2, contact_local=(8,), contact_global=(8,),
                             contact_head=(8,), contact_hand_points=64)


@pytest.fixture
def sampled_cut_root(tmp_path):
    """make(object, pick) -> a dataset root holding one train shard (copied from the committed data) and a cut of
    its committed sampled file: the rows ``pick(sampled)`` returns, the meta re-pointed at the copied shard."""
    import json
    import shutil

    from dexgrasp_system.data import sampled
    from dexgrasp_system.data.densify import write_dense
    from dexgrasp_system.data.manifest import default_root
    from dexgrasp_system.data.shards import expected_sha256

    def make(name: str, pick):
        src, dst = default_root(), tmp_path / "data"
        (dst / "shards" / "train").mkdir(parents=True)
        for suffix in (".npz", ".npz.sha256"):
            shutil.copy(src / "shards" / "train" / f"{name}{suffix}", dst / "shards" / "train" / f"{name}{suffix}")
        d = sampled.read_sampled(sampled.sampled_path(src, "train", name))
        keep = pick(d)
        meta = {**d["meta"], "shard_sha256": expected_sha256(dst / "shards" / "train" / f"{name}.npz")}
        write_dense(sampled.sampled_path(dst, "train", name),
                    {**{k: d[k][keep] for k in ("grasps_M", "strict", "pen_m", "view")},
                     "meta_json": np.array(json.dumps(meta))})
        return dst

    return make

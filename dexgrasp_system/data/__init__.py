"""Grasp synthesis, labelling jobs (Ray), dataset shards, manifest and the training-pair loader.

Layout of a dataset root (``<repo>/data/grasps`` by default): ``manifest.json`` and
``shards/<set>/<object>.npz`` (+ ``.npz.sha256``). Make one with ``python -m dexgrasp_system.data.generate``;
read it with ``GraspDataset``. The job module and the synthesiser are not imported here (they are heavy,
and ``generate`` runs as ``__main__``).
"""

from dexgrasp_system.data.loader import GraspDataset, ObjectGrasps, RenderSettings
from dexgrasp_system.data.manifest import default_root, read_manifest, rebuild_manifest
from dexgrasp_system.data.negatives import JitterConfig, RandomGraspConfig, jitter_grasps, random_grasps
from dexgrasp_system.data.shards import LABEL_PROTOCOLS, SOURCE_NAMES, Shard, ShardError, read_shard, write_shard

__all__ = ["LABEL_PROTOCOLS", "SOURCE_NAMES", "GraspDataset", "JitterConfig", "ObjectGrasps", "RandomGraspConfig",
           "RenderSettings", "Shard", "ShardError", "default_root", "jitter_grasps", "random_grasps", "read_manifest",
           "read_shard", "rebuild_manifest", "write_shard"]

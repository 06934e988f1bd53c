"""``GraspDataset``: (cloud in O, grasp in O, label) training pairs from the dataset shards.

Shards store grasps in the object frame M and camera poses X_MC. A view's cloud p_OP is rendered on the
fly from the object spec (build_object + render_view) with a generator seeded by (object, view), and
cached outside git in ``${DEXGRASP_CACHE:-~/.cache/dexgrasp_system}/clouds/<sha256>.npz``; the key
covers the spec JSON, the stored X_MC, the view's seed and the renderer settings. Grasps are then
re-expressed in O: g_O = transform_grasps(X_OM, g_M), with X_OM = X_MO^-1 from the render.
"""

from __future__ import annotations

import hashlib
import importlib
import logging
import os
import tempfile
import warnings
import zipfile
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from dexgrasp_system.data.manifest import default_root
from dexgrasp_system.data.shards import (
    LABEL_PROTOCOLS,
    SOURCE_NAMES,
    Shard,
    ShardError,
    expected_sha256,
    find_shards,
    read_shard,
)
from dexgrasp_system.grasp.frames import transform_grasps
from dexgrasp_system.objects.build import build_object
from dexgrasp_system.objects.model import ObjectSpec
from dexgrasp_system.perception.camera import AZURE_KINECT_NFOV, CameraModel
from dexgrasp_system.perception.noise import DepthNoise
from dexgrasp_system.perception.views import render_view

log = logging.getLogger(__name__)

DENSE_SOURCE = "held_jitter"  # data.densify's strict-held small jitters
DENSE_CODE = len(SOURCE_NAMES)  # its source code, after the shards' own
SAMPLED_SOURCE = "sampled"  # data.sampled: the planner's own grasps, labelled under strict
SAMPLED_CODE = DENSE_CODE + 1
REFINED_SOURCE = "refined"  # data.flywheel: the planner's grasps refined on the full mesh, labelled under strict
REFINED_CODE = SAMPLED_CODE + 1
NEIGHBOURS_SOURCE = "neighbours"  # data.neighbours: small random steps around the sampled grasps, labelled under strict
NEIGHBOURS_CODE = REFINED_CODE + 1
RELAXED_SOURCE = "relaxed"  # data.relax: every strict positive, its fingers opened to start clear where that holds
RELAXED_CODE = NEIGHBOURS_CODE + 1
TABLETOP_SOURCE = "tabletop"  # data.tabletop: strict-held grasps from the top, clear of a table at the object's base
TABLETOP_CODE = RELAXED_CODE + 1
LOADER_SOURCES: tuple[str, ...] = (*SOURCE_NAMES, DENSE_SOURCE, SAMPLED_SOURCE, REFINED_SOURCE, NEIGHBOURS_SOURCE,
                                   RELAXED_SOURCE, TABLETOP_SOURCE)
# The sources kept in files beside the shards, each labelled under strict alone: (the job that makes them,
# python -m dexgrasp_system.data.<job>, whose <path> and <read> functions find and read an object's file; what
# the warnings call the file; its source code)
_SOURCE_FILES = {
    DENSE_SOURCE: ("densify", "dense_path", "read_dense", "dense", DENSE_CODE),
    SAMPLED_SOURCE: ("sampled", "sampled_path", "read_sampled", "sampled", SAMPLED_CODE),
    REFINED_SOURCE: ("flywheel", "refined_path", "read_refined", "refined", REFINED_CODE),
    NEIGHBOURS_SOURCE: ("neighbours", "neighbours_path", "read_neighbours", "neighbours", NEIGHBOURS_CODE),
    RELAXED_SOURCE: ("relax", "relaxed_path", "read_relaxed", "relaxed", RELAXED_CODE),
    TABLETOP_SOURCE: ("tabletop", "tabletop_path", "read_tabletop", "tabletop", TABLETOP_CODE),
}
SOURCE_JOBS = {source: f[0] for source, f in _SOURCE_FILES.items()}
_STRICT_ONLY = tuple(_SOURCE_FILES)
CLOUD_CACHE_VERSION = 1  # bump when rendering changes in a way the key below does not capture


class CorruptShardWarning(UserWarning):
    """A shard failed verification and was skipped; the message names the file."""


@dataclass(frozen=True)
class RenderSettings:
    """How a view's cloud is rendered (perception.views.render_view); part of the cloud cache key."""

    num_points: int = 2048  # points per cloud after resampling
    method: str = "fps"  # resampling: "fps" or "random"
    noise: DepthNoise | None = None  # depth noise model, None for clean depth
    camera: CameraModel = AZURE_KINECT_NFOV
    min_visible_points: int = 64

    def __post_init__(self):
        if not self.num_points >= 1:
            raise ValueError(f"{self.num_points=} must be >= 1")
        if self.method not in ("fps", "random"):
            raise ValueError(f"{self.method=} must be 'fps' or 'random'")


def cloud_cache_dir() -> Path:
    """``${DEXGRASP_CACHE:-~/.cache/dexgrasp_system}/clouds`` (read at every call; not created here)."""
    root = os.environ.get("DEXGRASP_CACHE") or Path.home() / ".cache" / "dexgrasp_system"
    return Path(root).expanduser() / "clouds"


def view_seed(object_name: str, view: int) -> list[int]:
    """The entropy of view ``view``'s render generator: a hash of the object's name, and the view index."""
    return [int.from_bytes(hashlib.sha256(object_name.encode()).digest()[:8], "little"), int(view)]


def rigid(X) -> np.ndarray:
    """A float64 4x4 transform whose rotation is projected onto SO(3) (undoes float32 storage error)."""
    X = np.array(X, dtype=np.float64).reshape(4, 4)
    U, _, Vt = np.linalg.svd(X[:3, :3])
    X[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    X[3] = (0.0, 0.0, 0.0, 1.0)
    return X


def rigid_inverse(X) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = X[:3, :3].T
    out[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return out


def cloud_cache_key(spec_json: str, X_MC, view: int, settings: RenderSettings) -> str:
    h = hashlib.sha256()
    h.update(f"clouds v{CLOUD_CACHE_VERSION}\n{spec_json}\n{view_seed(ObjectSpec.from_json(spec_json).name, view)}\n"
             f"{settings!r}\n".encode())
    h.update(np.ascontiguousarray(X_MC, dtype=np.float32).tobytes())
    return h.hexdigest()


def _save_cloud(path: Path, p_OP: np.ndarray, X_MO: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:16]}.", suffix=".npz.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, p_OP=p_OP, X_MO=X_MO)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _load_cloud(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return z["p_OP"], z["X_MO"]
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError) as e:
        log.warning("ignoring unreadable cloud cache file %s (%s); re-rendering", path, e)
        return None


def render_cloud(spec_json: str, X_MC, view: int, settings: RenderSettings | None = None,
                 use_cache: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(p_OP (num_points, 3) float32 metres in O, X_MO (4, 4) float64) of one view, from the cache if present.

    X_MC is the stored camera pose (float32 is fine: it is projected back onto a rigid transform).
    """
    settings = settings or RenderSettings()
    path = cloud_cache_dir() / f"{cloud_cache_key(spec_json, X_MC, view, settings)}.npz"
    if use_cache and (cached := _load_cloud(path)) is not None:
        return cached
    spec = ObjectSpec.from_json(spec_json)
    mesh = build_object(spec).mesh
    v = render_view(mesh.vertices, mesh.faces, rigid(X_MC), np.random.default_rng(view_seed(spec.name, view)),
                    num_points=settings.num_points, method=settings.method, noise=settings.noise,
                    camera=settings.camera, min_visible_points=settings.min_visible_points)
    p_OP, X_MO = v.p_OP.astype(np.float32), np.asarray(v.X_MO, np.float64)
    if use_cache:
        try:
            _save_cloud(path, p_OP, X_MO)
        except OSError as e:
            log.warning("could not write the cloud cache file %s (%s); set DEXGRASP_CACHE to a writable folder",
                        path, e)
    return p_OP, X_MO


@dataclass
class ObjectGrasps:
    """All grasps of one object, in M, with their labels under the dataset's protocol."""

    name: str
    set_name: str
    spec: ObjectSpec
    X_MC: np.ndarray  # (V, 4, 4) float64 camera poses in M
    grasps_M: np.ndarray  # (N, 25) float32
    labels: np.ndarray  # (N,) bool under the dataset's protocol
    source: np.ndarray  # (N,) uint8, codes of SOURCE_NAMES, or DENSE_CODE / SAMPLED_CODE / REFINED_CODE /
    # NEIGHBOURS_CODE
    parent: np.ndarray  # (N,) int32, -1 unless jittered
    shard: Shard  # everything the shard holds (both protocols' outcomes, energies, meta)


def _extra_grasps(root: Path, source: str, set_name: str, shard_path: Path):
    """(grasps_M, strict labels, source code, parent, path) of an object's dense, sampled, refined, neighbours,
    relaxed or tabletop file, None if it has none (or a stale one, made from another shard: warned)."""
    job, path_name, read_name, kind, code = _SOURCE_FILES[source]
    module = importlib.import_module(f"dexgrasp_system.data.{job}")  # lazy: `python -m ...data.<job>` runs clean
    where, read = getattr(module, path_name), getattr(module, read_name)
    file = where(root, set_name, shard_path.stem)
    d = read(file)
    if d is not None and d["meta"].get("shard_sha256") != expected_sha256(shard_path):
        warnings.warn(f"ignoring stale {kind} file for '{shard_path.stem}' (made from another shard); "
                      f"rerun python -m dexgrasp_system.data.{job}", CorruptShardWarning, stacklevel=3)
        d = None
    if d is None or not len(d["grasps_M"]):
        return None
    n = len(d["grasps_M"])
    if source in (DENSE_SOURCE, RELAXED_SOURCE):  # every row is a strict positive, with its shard row
        return d["grasps_M"], np.ones(n, bool), code, d["parent"], file
    if source == TABLETOP_SOURCE:  # every row a strict positive of its own (no shard row)
        return d["grasps_M"], np.ones(n, bool), code, np.full(n, -1, np.int32), file
    return d["grasps_M"], d["strict"].astype(bool), code, np.full(n, -1, np.int32), file


class GraspDataset(Dataset):
    """Items (p_OP (2048, 3) float32, g_O (25,) float32, label bool) over every (object, view, grasp).

    Index order: objects in (set, name) order, then views, then grasps. Shards that fail verification
    are skipped with a CorruptShardWarning naming them (also listed in ``skipped``); the rest load.
    ``sources`` selects grasp sources by name (LOADER_SOURCES), the shards' own by default. The source
    ``held_jitter`` adds the object's dense file (data.densify: strict-held small jitters, labelled
    positive), protocol `strict` only; their ``parent`` is the shard row they were jittered from. The
    source ``sampled`` adds the object's sampled file (data.sampled: the planner's own grasps with their
    `strict` labels), protocol `strict` only, ``parent`` -1; the source ``refined`` the object's refined file
    (data.flywheel: those grasps refined by the synthesis energy on the full mesh, with their `strict`
    labels), and the source ``neighbours`` the object's neighbours file (data.neighbours: small random steps
    around the sampled grasps, with their `strict` labels), likewise. The source ``relaxed`` adds the object's
    relaxed file (data.relax: each strict positive, its fingers opened to start clear of the object where that
    still holds, else as it was; all positive, ``parent`` its shard row), protocol `strict` only; the source
    ``tabletop`` the object's tabletop file (data.tabletop: held grasps from the top, clear of a table at its
    base; all positive, ``parent`` -1), likewise.
    """

    def __init__(self, root: str | Path | None = None, sets=("train",), protocol: str = "dexdiffuser",
                 sources: tuple[str, ...] | None = None, render: RenderSettings | None = None,
                 use_cache: bool = True, memory_cache_size: int = 256):
        if protocol not in LABEL_PROTOCOLS:
            raise ValueError(f"unknown protocol '{protocol}'; the shards hold labels for {list(LABEL_PROTOCOLS)}")
        sets = (sets,) if isinstance(sets, str) else tuple(sets)
        unknown = [s for s in (sources or ()) if s not in LOADER_SOURCES]
        if unknown:
            raise ValueError(f"unknown grasp sources {unknown}; known: {list(LOADER_SOURCES)}")
        self.root = Path(root if root is not None else default_root())
        self.sets, self.protocol = sets, protocol
        self.render, self.use_cache = render or RenderSettings(), use_cache
        self.skipped: list[tuple[Path, str]] = []
        self._objects: list[ObjectGrasps] = []
        wanted = tuple(sources or SOURCE_NAMES)
        self.sources = wanted
        self._extra_files: list[Path] = []  # the dense / sampled files the items come from
        extras = [s for s in _STRICT_ONLY if s in wanted]
        if extras and protocol != "strict":
            raise ValueError(f"the grasp source '{extras[0]}' is labelled under `strict` only; "
                             f"it cannot be labelled under protocol '{protocol}'")
        keep_codes = [SOURCE_NAMES.index(s) for s in wanted if s not in _STRICT_ONLY]
        for set_name, path in find_shards(self.root, sets):
            try:
                shard = read_shard(path)
            except ShardError as e:
                warnings.warn(f"skipping corrupt shard '{path}': {e}", CorruptShardWarning, stacklevel=2)
                self.skipped.append((path, str(e)))
                continue
            keep = np.isin(shard.source, keep_codes)
            g, y, src, par = shard.grasps_M[keep], shard.labels[protocol][keep], shard.source[keep], shard.parent[keep]
            for extra in extras:
                got = _extra_grasps(self.root, extra, set_name, path)
                if got is not None:
                    self._extra_files.append(got[4])
                    g, y = np.concatenate([g, got[0]]), np.concatenate([y, got[1]])
                    src = np.concatenate([src, np.full(len(got[0]), got[2], np.uint8)])
                    par = np.concatenate([par, got[3]])
            self._objects.append(ObjectGrasps(path.stem, set_name, shard.spec, np.stack([rigid(X) for X in shard.X_MC]),
                                              g, y, src, par, shard))
        if not self._objects:
            raise ValueError(f"no valid shards for sets {list(sets)} under '{self.root / 'shards'}'"
                             f"{f' ({len(self.skipped)} skipped as corrupt)' if self.skipped else ''}; "
                             "make them with `python -m dexgrasp_system.data.generate`")
        sizes = [len(o.X_MC) * len(o.grasps_M) for o in self._objects]
        self._starts = np.concatenate([[0], np.cumsum(sizes)])
        self._clouds: OrderedDict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._memory_cache_size = memory_cache_size
        self._complete_M: dict[int, np.ndarray] = {}  # complete_cloud's points in M, per object

    def __len__(self) -> int:
        return int(self._starts[-1])

    def extra_files_sha256(self) -> str | None:
        """One SHA-256 over the dense and sampled files the dataset read (their names and contents), for
        provenance; None when it read none."""
        if not self._extra_files:
            return None
        h = hashlib.sha256()
        for p in sorted(self._extra_files):
            h.update(f"{p.parent.name}/{p.name}\n".encode())
            h.update(p.read_bytes())
        return h.hexdigest()

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self._objects]

    def _object_index(self, key: int | str) -> int:
        if isinstance(key, str):
            names = self.object_names
            if key not in names:
                raise KeyError(f"object '{key}' is not in this dataset (sets {list(self.sets)}, {len(names)} objects)")
            return names.index(key)
        if not -len(self._objects) <= key < len(self._objects):
            raise IndexError(f"object index {key} out of range for {len(self._objects)} objects")
        return int(key) % len(self._objects)

    def object_grasps(self, key: int | str) -> ObjectGrasps:
        """All grasps (in M) and labels of one object, by name or index."""
        return self._objects[self._object_index(key)]

    def locate(self, index: int) -> tuple[int, int, int]:
        """(object index, view, grasp row) of a flat item index."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"item {index} out of range for a dataset of {len(self)}")
        index = int(index) % len(self)
        o = int(np.searchsorted(self._starts, index, side="right") - 1)
        view, row = divmod(index - int(self._starts[o]), len(self._objects[o].grasps_M))
        return o, view, row

    def cloud(self, key: int | str, view: int) -> tuple[np.ndarray, np.ndarray]:
        """(p_OP (num_points, 3) float32, X_MO (4, 4)) of one view of an object (memory, then disk cache)."""
        o = self._object_index(key)
        obj = self._objects[o]
        if not 0 <= view < len(obj.X_MC):
            raise IndexError(f"object '{obj.name}' has {len(obj.X_MC)} views, asked for view {view}")
        if (o, view) in self._clouds:
            self._clouds.move_to_end((o, view))
            return self._clouds[(o, view)]
        out = render_cloud(obj.shard.spec_json, obj.shard.X_MC[view], view, self.render, self.use_cache)
        self._clouds[(o, view)] = out
        while len(self._clouds) > self._memory_cache_size:
            self._clouds.popitem(last=False)
        return out

    def complete_cloud(self, key: int | str, view: int) -> np.ndarray:
        """(COMPLETE_POINTS, 3) float32: points of the object's whole surface (perception/complete.py), in the
        view's frame O. The points in M are drawn once per object, seeded by its name."""
        from dexgrasp_system.perception.complete import complete_cloud_M, points_in_O

        o = self._object_index(key)
        obj = self._objects[o]
        if o not in self._complete_M:
            seed = int.from_bytes(hashlib.sha256(f"complete/{obj.name}".encode()).digest()[:4], "little")
            self._complete_M[o] = complete_cloud_M(build_object(obj.spec).mesh, seed=seed)
        _, X_MO = self.cloud(o, view)
        return points_in_O(self._complete_M[o], X_MO)

    def grasps_in_O(self, key: int | str, view: int) -> np.ndarray:
        """All grasps (N, 25) float32 of an object re-expressed in the observation frame O of one view."""
        obj = self.object_grasps(key)
        _, X_MO = self.cloud(key, view)
        if len(obj.grasps_M) == 0:
            return np.zeros((0, 25), np.float32)
        return transform_grasps(rigid_inverse(X_MO), obj.grasps_M.astype(np.float64)).astype(np.float32)

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray, bool]:
        o, view, row = self.locate(index)
        obj = self._objects[o]
        p_OP, X_MO = self.cloud(o, view)
        g_O = transform_grasps(rigid_inverse(X_MO), obj.grasps_M[row:row + 1].astype(np.float64))[0]
        return p_OP, g_O.astype(np.float32), bool(obj.labels[row])

"""Dataset shards: one compressed .npz per object (no pickle), written atomically, with a SHA-256 sidecar.

A shard ``shards/<set>/<object>.npz`` holds, for N grasps and V views (arrays are npz entries):

- ``spec_json`` the ObjectSpec as JSON (the mesh is regenerated from it); ``meta_json`` generator
  versions, seeds and counts;
- ``X_MC`` (V, 4, 4) float32: camera poses of the object's views, in M;
- ``grasps_M`` (N, 25) float32 [p_MH | rot6d(R_MH) | q]; ``source`` (N,) uint8 (SOURCE_NAMES);
  ``parent`` (N,) int32: the row of the synthesised grasp a jittered one came from, else -1;
- per protocol P in LABEL_PROTOCOLS: ``label_P`` (N,) bool success, ``disp_P`` (N, 6) float16 metres and
  ``rot_P`` (N, 6) float16 radians per push direction (NaN where it did not run), ``fail_P`` (N,) uint8
  (FAILURE_NAMES);
- ``pen_m`` (N,) float32 initial penetration in metres; ``energy_<name>`` (N,) float32 synthesis energies
  (ENERGY_NAMES; NaN for jittered and random grasps).

Integrity: ``<object>.npz.sha256`` next to the shard holds the file's SHA-256 in ``sha256sum`` format.
The zip entries carry a fixed timestamp, so equal content gives equal bytes and an equal checksum.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexgrasp_system.atomic import atomic_write_bytes
from dexgrasp_system.objects.model import ObjectSpec

SHARD_FORMAT_VERSION = 1
LABEL_PROTOCOLS: tuple[str, ...] = ("strict", "dexdiffuser")
SOURCE_NAMES: tuple[str, ...] = ("synthesised", "jittered", "random")  # code = index
SOURCE_SYNTHESISED, SOURCE_JITTERED, SOURCE_RANDOM = 0, 1, 2
# Failure reasons of sim.trial.TrialResults.failure; code = index ("" = success).
FAILURE_NAMES: tuple[str, ...] = ("", "penetration", "lost_during_closing", "+x", "-x", "+y", "-y", "+z", "-z")
FAILURE_CODES: dict[str, int] = {name: i for i, name in enumerate(FAILURE_NAMES)}
ENERGY_NAMES: tuple[str, ...] = ("fc", "dis", "pen", "spen", "joints", "total")
DIRECTIONS: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")  # columns of disp_P and rot_P
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed entry timestamp: byte-identical shards for identical content


class ShardError(ValueError):
    """A shard that is missing, unverifiable, corrupt or inconsistent; ``path`` names it."""

    def __init__(self, path: Path, problem: str):
        self.path = Path(path)
        super().__init__(f"shard '{self.path}': {problem}")


@dataclass
class Shard:
    """One object's data, as held in memory (see the module docstring for shapes and units)."""

    spec_json: str
    X_MC: np.ndarray  # (V, 4, 4)
    grasps_M: np.ndarray  # (N, 25)
    source: np.ndarray  # (N,) uint8
    parent: np.ndarray  # (N,) int32
    labels: dict[str, np.ndarray]  # protocol -> (N,) bool
    displacement_m: dict[str, np.ndarray]  # protocol -> (N, 6)
    rotation_rad: dict[str, np.ndarray]  # protocol -> (N, 6)
    failure: dict[str, np.ndarray]  # protocol -> (N,) uint8 codes
    pen_m: np.ndarray  # (N,)
    energies: dict[str, np.ndarray]  # ENERGY_NAMES -> (N,)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        N = len(self.grasps_M)
        if self.grasps_M.ndim != 2 or self.grasps_M.shape[1] != 25:
            raise ValueError(f"grasps_M must have shape (N, 25), got {self.grasps_M.shape}")
        if self.X_MC.ndim != 3 or self.X_MC.shape[1:] != (4, 4):
            raise ValueError(f"X_MC must have shape (V, 4, 4), got {self.X_MC.shape}")
        per_grasp = {"source": self.source, "parent": self.parent, "pen_m": self.pen_m}
        for P in LABEL_PROTOCOLS:
            for what, table in (("labels", self.labels), ("displacement_m", self.displacement_m),
                                ("rotation_rad", self.rotation_rad), ("failure", self.failure)):
                if P not in table:
                    raise ValueError(f"shard lacks {what} for protocol '{P}'")
                per_grasp[f"{what}[{P}]"] = table[P]
        for name in ENERGY_NAMES:
            if name not in self.energies:
                raise ValueError(f"shard lacks energy '{name}'; expected {ENERGY_NAMES}")
            per_grasp[f"energies[{name}]"] = self.energies[name]
        bad = {k: np.shape(v) for k, v in per_grasp.items() if np.shape(v)[:1] != (N,)}
        if bad:
            raise ValueError(f"per-grasp arrays must have {N} rows (one per grasp), got shapes {bad}")

    @property
    def spec(self) -> ObjectSpec:
        return ObjectSpec.from_json(self.spec_json)

    @property
    def num_grasps(self) -> int:
        return len(self.grasps_M)

    @property
    def num_views(self) -> int:
        return len(self.X_MC)

    def positives(self, protocol: str) -> int:
        return int(np.count_nonzero(self.labels[protocol]))

    def source_counts(self) -> dict[str, int]:
        return {name: int(np.count_nonzero(self.source == code)) for code, name in enumerate(SOURCE_NAMES)}

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The npz entries, in their stored dtypes."""
        a = {"spec_json": np.array(self.spec_json), "meta_json": np.array(json.dumps(self.meta, sort_keys=True)),
             "X_MC": np.asarray(self.X_MC, np.float32), "grasps_M": np.asarray(self.grasps_M, np.float32),
             "source": np.asarray(self.source, np.uint8), "parent": np.asarray(self.parent, np.int32),
             "pen_m": np.asarray(self.pen_m, np.float32)}
        for P in LABEL_PROTOCOLS:
            a[f"label_{P}"] = np.asarray(self.labels[P], bool)
            a[f"disp_{P}"] = np.asarray(self.displacement_m[P], np.float16)
            a[f"rot_{P}"] = np.asarray(self.rotation_rad[P], np.float16)
            a[f"fail_{P}"] = np.asarray(self.failure[P], np.uint8)
        for name in ENERGY_NAMES:
            a[f"energy_{name}"] = np.asarray(self.energies[name], np.float32)
        return a

    @classmethod
    def from_arrays(cls, a) -> Shard:
        """Inverse of to_arrays (a: a mapping such as an open NpzFile). Raises KeyError on a missing entry."""
        P, E = LABEL_PROTOCOLS, ENERGY_NAMES
        return cls(spec_json=str(a["spec_json"]), X_MC=a["X_MC"], grasps_M=a["grasps_M"], source=a["source"],
                   parent=a["parent"], labels={p: a[f"label_{p}"] for p in P},
                   displacement_m={p: a[f"disp_{p}"] for p in P}, rotation_rad={p: a[f"rot_{p}"] for p in P},
                   failure={p: a[f"fail_{p}"] for p in P}, pen_m=a["pen_m"],
                   energies={e: a[f"energy_{e}"] for e in E}, meta=json.loads(str(a["meta_json"])))


def failure_codes(failures: list[str]) -> np.ndarray:
    """Failure strings (TrialResults.failure) -> (N,) uint8 codes. Unknown reasons raise ValueError."""
    unknown = sorted({f for f in failures if f not in FAILURE_CODES})
    if unknown:
        raise ValueError(f"unknown failure reasons {unknown}; known: {list(FAILURE_NAMES)} (extend FAILURE_NAMES "
                         "at the end, and bump SHARD_FORMAT_VERSION)")
    return np.array([FAILURE_CODES[f] for f in failures], dtype=np.uint8)


def shard_path(root: str | Path, set_name: str, object_name: str) -> Path:
    """``<root>/shards/<set>/<object>.npz``."""
    return Path(root) / "shards" / set_name / f"{object_name}.npz"


def checksum_path(path: str | Path) -> Path:
    """The SHA-256 sidecar of a shard: ``<object>.npz.sha256``."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_npz(f, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed, but with fixed zip timestamps (deterministic bytes) and never pickling."""
    with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as entry:
                np.lib.format.write_array(entry, np.asanyarray(arrays[key]), allow_pickle=False)


def write_shard(path: str | Path, shard: Shard) -> str:
    """Writes a shard and its checksum sidecar atomically; returns the SHA-256 (hex).

    Order: the shard's bytes are built in memory, the sidecar is replaced, then the shard is written
    atomically (dexgrasp_system.atomic: temporary file, fsync, rename). A kill at any moment leaves either the previous
    state or a shard whose checksum does not verify (redone on resume), never a half-written file
    under the final name.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"shard files end in .npz, got '{path.name}'")
    buffer = io.BytesIO()
    _write_npz(buffer, shard.to_arrays())
    data = buffer.getvalue()
    digest = hashlib.sha256(data).hexdigest()
    atomic_write_bytes(checksum_path(path), f"{digest}  {path.name}\n".encode())
    atomic_write_bytes(path, data)
    return digest


def expected_sha256(path: str | Path) -> str:
    """The checksum recorded in a shard's sidecar; ShardError if the sidecar is missing or malformed."""
    side = checksum_path(path)
    try:
        text = side.read_text().split()
    except (OSError, UnicodeDecodeError) as e:
        raise ShardError(path, f"no readable checksum file '{side.name}' ({e}); regenerate the shard") from e
    if not text or len(text[0]) != 64 or any(c not in "0123456789abcdef" for c in text[0]):
        raise ShardError(path, f"checksum file '{side.name}' is malformed; regenerate the shard")
    return text[0]


def verify_shard(path: str | Path) -> str:
    """Checks a shard's bytes against its sidecar; returns the SHA-256, or raises ShardError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ShardError(path, "file not found")
    expected = expected_sha256(path)
    actual = file_sha256(path)
    if actual != expected:
        raise ShardError(path, f"checksum mismatch (file {actual[:12]}..., recorded {expected[:12]}...): the file "
                               "is corrupt or truncated; delete it and re-run the generator to redo it")
    return actual


def read_shard_spec(path: str | Path) -> ObjectSpec:
    """The ObjectSpec of a shard alone: one member of the file, unverified (for choosing which shards a job
    works on; the job reads and verifies the shard itself). ShardError naming the file when it cannot be read."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return ObjectSpec.from_json(str(z["spec_json"]))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError, json.JSONDecodeError) as e:
        raise ShardError(path, f"not a readable shard (corrupt, truncated or incomplete?): {e}") from e


def read_shard(path: str | Path, verify: bool = True) -> Shard:
    """Loads a shard (no pickle). With ``verify``, its checksum is checked first. Raises ShardError naming
    the file when it is missing, corrupt, truncated, or of another format version."""
    path = Path(path)
    if verify:
        verify_shard(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            shard = Shard.from_arrays({k: z[k] for k in z.files})
    except ShardError:
        raise
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError, json.JSONDecodeError) as e:
        raise ShardError(path, f"not a readable shard (corrupt, truncated or incomplete?): {e}") from e
    version = shard.meta.get("format_version")
    if version != SHARD_FORMAT_VERSION:
        raise ShardError(path, f"format version {version}, expected {SHARD_FORMAT_VERSION}; regenerate it")
    return shard


def find_shards(root: str | Path, sets: tuple[str, ...] | list[str] | None = None) -> list[tuple[str, Path]]:
    """(set, path) of every ``<root>/shards/<set>/*.npz``, sorted; only the given sets if ``sets``."""
    base = Path(root) / "shards"
    if not base.is_dir():
        return []
    folders = sorted(p for p in base.iterdir() if p.is_dir() and (sets is None or p.name in sets))
    return [(folder.name, path) for folder in folders for path in sorted(folder.glob("*.npz"))]

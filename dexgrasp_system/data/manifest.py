"""The dataset manifest ``<root>/manifest.json``: counts, per-shard checksums and a content hash.

It is rebuilt from the shards present (each verified against its checksum) and written atomically
(temporary file + rename), so a killed job leaves the previous manifest or the new one, never a
broken file. Top-level keys: ``objects`` {set: count}, ``grasps_total``, ``positives`` and
``negatives`` {protocol: count}, ``content_hash`` (SHA-256 over the sorted "file sha256" lines of all
valid shards), ``command``, ``generator_versions``, ``shards`` (one entry per shard) and
``invalid_shards`` (shards that failed verification, with the reason).
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

from dexgrasp_system import paths
from dexgrasp_system.atomic import atomic_write_text
from dexgrasp_system.data.shards import (
    LABEL_PROTOCOLS,
    Shard,
    ShardError,
    find_shards,
    read_shard,
    verify_shard,
)
from dexgrasp_system.objects.sets import SET_NAMES

log = logging.getLogger(__name__)

MANIFEST_VERSION = 1
MANIFEST_NAME = "manifest.json"


def default_root() -> Path:
    """The committed dataset folder, ``<repo>/data/grasps``."""
    return paths.REPO_DIR / "data" / "grasps"


def manifest_path(root: str | Path | None = None) -> Path:
    return Path(root if root is not None else default_root()) / MANIFEST_NAME


def shard_entry(root: str | Path, set_name: str, path: Path, shard: Shard, sha256: str) -> dict:
    """The manifest entry of one verified shard."""
    return {"set": set_name, "object": path.stem, "file": path.relative_to(root).as_posix(), "sha256": sha256,
            "num_grasps": shard.num_grasps, "num_views": shard.num_views, "sources": shard.source_counts(),
            "positives": {P: shard.positives(P) for P in LABEL_PROTOCOLS},
            "versions": shard.meta.get("versions", {})}


def load_entry(root: str | Path, set_name: str, path: Path) -> dict:
    """Verifies and reads one shard and returns its entry; ShardError naming the file if it is invalid."""
    sha = verify_shard(path)
    shard = read_shard(path, verify=False)
    if shard.spec.name != path.stem:
        raise ShardError(path, f"holds object '{shard.spec.name}', but the file name says '{path.stem}'")
    return shard_entry(root, set_name, path, shard, sha)


def scan_shards(root: str | Path) -> tuple[dict[str, dict], list[dict]]:
    """({file: entry} of the valid shards, [{file, error}] of the invalid ones) under root.

    Invalid shards are logged with a warning naming them; the rest are kept.
    """
    root = Path(root)
    entries, invalid = {}, []
    for set_name, path in find_shards(root):
        try:
            entry = load_entry(root, set_name, path)
        except ShardError as e:
            log.warning("skipping invalid shard: %s", e)
            invalid.append({"file": path.relative_to(root).as_posix(), "error": str(e)})
            continue
        entries[entry["file"]] = entry
    return entries, invalid


def content_hash(entries: dict[str, dict]) -> str:
    """SHA-256 over "file sha256" lines of all shard entries, sorted by file."""
    h = hashlib.sha256()
    for file in sorted(entries):
        h.update(f"{file} {entries[file]['sha256']}\n".encode())
    return h.hexdigest()


def _versions(entries: dict[str, dict]) -> dict[str, list]:
    """{version key: sorted distinct values} over the shards' recorded generator versions."""
    seen: dict[str, set] = {}
    for entry in entries.values():
        for key, value in entry.get("versions", {}).items():
            seen.setdefault(key, set()).add(json.dumps(value, sort_keys=True))
    return {key: [json.loads(v) for v in sorted(values)] for key, values in sorted(seen.items())}


def build_manifest(entries: dict[str, dict], invalid: list[dict], command: str) -> dict:
    """The manifest dict from shard entries (see the module docstring for the keys)."""
    sets = sorted({e["set"] for e in entries.values()} | set(SET_NAMES),
                  key=lambda s: (SET_NAMES.index(s) if s in SET_NAMES else len(SET_NAMES), s))
    objects = {s: sum(e["set"] == s for e in entries.values()) for s in sets}
    total = sum(e["num_grasps"] for e in entries.values())
    positives = {P: sum(e["positives"][P] for e in entries.values()) for P in LABEL_PROTOCOLS}
    return {"format_version": MANIFEST_VERSION, "objects": objects, "grasps_total": total, "positives": positives,
            "negatives": {P: total - n for P, n in positives.items()}, "content_hash": content_hash(entries),
            "command": command, "generator_versions": _versions(entries),
            "shards": [entries[f] for f in sorted(entries)], "invalid_shards": sorted(invalid, key=lambda d: d["file"])}


def write_manifest(root: str | Path, manifest: dict) -> Path:
    """Writes ``<root>/manifest.json`` atomically (temporary file in the same folder, fsync, rename)."""
    path = manifest_path(root)
    atomic_write_text(path, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    return path


def rebuild_manifest(root: str | Path | None = None, command: str = "") -> dict:
    """Scans and verifies every shard under root, then writes and returns the manifest."""
    root = Path(root if root is not None else default_root())
    entries, invalid = scan_shards(root)
    manifest = build_manifest(entries, invalid, command)
    write_manifest(root, manifest)
    return manifest


def read_manifest(root: str | Path | None = None) -> dict:
    """The manifest under root; FileNotFoundError if absent, ValueError naming the file if unreadable."""
    path = manifest_path(root)
    if not path.is_file():
        raise FileNotFoundError(f"no dataset manifest at '{path}'; make one with "
                                "`python -m dexgrasp_system.data.generate` (or data.manifest.rebuild_manifest)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"dataset manifest '{path}' is not valid JSON ({e}); rebuild it with "
                         "data.manifest.rebuild_manifest") from e
    missing = [k for k in ("objects", "grasps_total", "positives", "content_hash", "command") if k not in manifest]
    if missing:
        raise ValueError(f"dataset manifest '{path}' lacks the keys {missing}; rebuild it")
    return manifest

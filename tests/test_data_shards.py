"""Dataset shards and manifest: exact round trip, compactness, checksums, corruption, counts, content hash."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from dexgrasp_system.data.manifest import read_manifest, rebuild_manifest, scan_shards
from dexgrasp_system.data.negatives import random_rotations
from dexgrasp_system.data.shards import (
    ENERGY_NAMES,
    FAILURE_NAMES,
    LABEL_PROTOCOLS,
    SOURCE_JITTERED,
    SOURCE_SYNTHESISED,
    Shard,
    ShardError,
    checksum_path,
    failure_codes,
    read_shard,
    read_shard_spec,
    shard_path,
    verify_shard,
    write_shard,
)
from dexgrasp_system.grasp import make_grasps
from dexgrasp_system.objects.model import ObjectSpec


def fake_shard(name: str, n: int = 300, views: int = 10, seed: int = 0) -> Shard:
    """A shard with realistic value ranges (no simulation): half synthesised, half jittered."""
    rng = np.random.default_rng(seed)
    X_MC = np.tile(np.eye(4), (views, 1, 1))
    X_MC[:, :3, :3] = random_rotations(views, rng, 2.0)
    X_MC[:, :3, 3] = rng.uniform(-1, 1, (views, 3))
    g = make_grasps(rng.normal(scale=0.1, size=(n, 3)), random_rotations(n, rng, 2.0), rng.uniform(-0.2, 1.6, (n, 16)))
    source = np.where(np.arange(n) < n // 2, SOURCE_SYNTHESISED, SOURCE_JITTERED).astype(np.uint8)
    parent = np.where(source == SOURCE_JITTERED, rng.integers(0, n // 2, n), -1).astype(np.int32)
    labels = {P: rng.random(n) < 0.4 for P in LABEL_PROTOCOLS}
    disp = {P: np.where(rng.random((n, 6)) < 0.5, np.nan, rng.exponential(0.01, (n, 6))) for P in LABEL_PROTOCOLS}
    rot = {P: np.where(np.isnan(disp[P]), np.nan, rng.exponential(0.1, (n, 6))) for P in LABEL_PROTOCOLS}
    fail = {P: np.where(labels[P], 0, rng.integers(1, len(FAILURE_NAMES), n)).astype(np.uint8) for P in LABEL_PROTOCOLS}
    energies = {e: np.where(source == SOURCE_SYNTHESISED, rng.exponential(1.0, n), np.nan) for e in ENERGY_NAMES}
    spec = ObjectSpec(name=name, family="box", params={"size": [0.05, 0.06, 0.1]}, seed=seed)
    return Shard(spec.to_json(), X_MC, g, source, parent, labels, disp, rot, fail, rng.exponential(0.003, n), energies,
                 {"format_version": 1, "versions": {"generator": 1}, "seeds": {"job": seed}})


def _same(a: Shard, b: Shard) -> None:
    for key, x in a.to_arrays().items():
        y = b.to_arrays()[key]
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), key


def test_round_trip_gives_the_exact_arrays_back(tmp_path):
    shard = fake_shard("box_a")
    path = shard_path(tmp_path, "train", "box_a")
    digest = write_shard(path, shard)
    back = read_shard(path)
    _same(shard, back)
    assert np.array_equal(back.grasps_M, shard.grasps_M.astype(np.float32))
    assert back.meta == shard.meta and back.spec == shard.spec and back.num_views == 10
    assert verify_shard(path) == digest and checksum_path(path).read_text().split() == [digest, "box_a.npz"]
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]  # no temporary files left
    with np.load(path, allow_pickle=False) as z:  # a plain npz, readable without pickle
        assert {"spec_json", "X_MC", "grasps_M", "source", "parent", "label_strict", "disp_dexdiffuser",
                "fail_strict", "pen_m", "energy_total", "meta_json"} <= set(z.files)
        assert z["X_MC"].dtype == np.float32 and z["source"].dtype == np.uint8 and z["parent"].dtype == np.int32


def test_shards_are_compact_and_byte_deterministic(tmp_path):
    shard = fake_shard("box_a", n=300)
    a, b = tmp_path / "a" / "box_a.npz", tmp_path / "b" / "box_a.npz"
    assert write_shard(a, shard) == write_shard(b, shard)  # fixed zip timestamps: same content, same bytes
    assert os.path.getsize(a) < 60_000, f"{os.path.getsize(a)} bytes for 300 grasps"


def test_bad_shards_are_refused_with_a_message():
    shard = fake_shard("box_a", n=10)
    with pytest.raises(ValueError, match="10 rows"):
        Shard(**{**shard.__dict__, "pen_m": np.zeros(9)})
    with pytest.raises(ValueError, match="energy 'fc'"):
        Shard(**{**shard.__dict__, "energies": {}})
    assert list(failure_codes(["", "penetration", "-z"])) == [0, 1, 8]
    with pytest.raises(ValueError, match="unknown failure reasons"):
        failure_codes(["exploded"])


@pytest.fixture
def dataset(tmp_path):
    """Three shards in two sets under tmp_path."""
    for set_name, name, seed in (("train", "box_a", 0), ("train", "box_b", 1), ("test", "box_c", 2)):
        write_shard(shard_path(tmp_path, set_name, name), fake_shard(name, n=40, views=3, seed=seed))
    return tmp_path


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flip(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [_truncate, _flip])
def test_a_damaged_shard_is_detected_by_name_and_the_rest_still_loads(dataset, damage, caplog):
    from dexgrasp_system.data.loader import CorruptShardWarning, GraspDataset

    bad = shard_path(dataset, "train", "box_b")
    damage(bad)
    with pytest.raises(ShardError, match="box_b.npz"):
        read_shard(bad)
    entries, invalid = scan_shards(dataset)
    assert sorted(entries) == ["shards/test/box_c.npz", "shards/train/box_a.npz"]
    assert [d["file"] for d in invalid] == ["shards/train/box_b.npz"] and "box_b.npz" in caplog.text
    with pytest.warns(CorruptShardWarning, match="box_b.npz"):
        ds = GraspDataset(dataset, sets=("train", "test"))
    assert ds.object_names == ["box_c", "box_a"] and [p.name for p, _ in ds.skipped] == ["box_b.npz"]
    assert len(ds.object_grasps("box_a").grasps_M) == 40


def test_missing_checksum_is_an_error(dataset):
    path = shard_path(dataset, "train", "box_a")
    checksum_path(path).unlink()
    with pytest.raises(ShardError, match="box_a.npz.*checksum"):
        verify_shard(path)


def test_manifest_counts_and_content_hash(dataset):
    m = rebuild_manifest(dataset, command="test")
    assert m == read_manifest(dataset) and json.loads((dataset / "manifest.json").read_text()) == m
    assert m["objects"] == {"train": 2, "test": 1, "egad_like": 0, "ycb_like": 0}
    assert m["grasps_total"] == 120 and m["command"] == "test"
    shards = [read_shard(shard_path(dataset, e["set"], e["object"])) for e in m["shards"]]
    for P in LABEL_PROTOCOLS:
        assert m["positives"][P] == sum(s.positives(P) for s in shards)
        assert m["negatives"][P] == 120 - m["positives"][P]
    entry = m["shards"][0]
    assert set(entry) >= {"set", "object", "file", "sha256", "num_grasps", "positives"}
    assert entry["sha256"] == verify_shard(dataset / entry["file"])
    assert rebuild_manifest(dataset, command="again")["content_hash"] == m["content_hash"]  # unchanged content
    changed = fake_shard("box_a", n=40, views=3, seed=0)
    changed.labels["strict"][0] = ~changed.labels["strict"][0]
    write_shard(shard_path(dataset, "train", "box_a"), changed)
    m2 = rebuild_manifest(dataset)
    assert m2["content_hash"] != m["content_hash"] and m2["grasps_total"] == 120
    assert m2["positives"]["strict"] == m["positives"]["strict"] + (1 if changed.labels["strict"][0] else -1)
    assert not [p for p in dataset.iterdir() if p.name.endswith(".tmp")]


def test_read_manifest_reports_a_broken_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="data.generate"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_manifest(tmp_path)


def test_the_committed_dataset_matches_its_manifest():
    """The shards in git verify, every grasp carries both protocols' labels, and the manifest's counts
    and content hash are those of the shards (scan_shards recomputes them from the files)."""
    from dexgrasp_system.data.manifest import build_manifest, default_root

    root = default_root()
    manifest = read_manifest(root)
    entries, invalid = scan_shards(root)
    assert not invalid and not manifest["invalid_shards"]
    listed = {e["file"] for e in manifest["shards"]}
    on_disk = set(entries)
    # A data job may be adding shards while this runs: every listed shard is on disk and verifies.
    assert listed <= on_disk
    rebuilt = build_manifest({f: entries[f] for f in listed}, [], manifest["command"])
    for key in ("objects", "grasps_total", "positives", "negatives", "content_hash"):
        assert rebuilt[key] == manifest[key], key
    assert manifest["objects"]["train"] >= 1 and manifest["objects"]["test"] >= 1
    for e in manifest["shards"][:: max(1, len(manifest["shards"]) // 20)]:  # a spread of shards, read in full
        s = read_shard(root / e["file"])
        for P in LABEL_PROTOCOLS:
            assert s.labels[P].shape == (s.num_grasps,) and np.array_equal(s.failure[P] == 0, s.labels[P])


def test_the_spec_alone_is_the_shards_and_a_broken_file_is_named(dataset, tmp_path):
    path = shard_path(dataset, "train", "box_a")
    assert read_shard_spec(path) == read_shard(path).spec
    bad = tmp_path / "junk.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(ShardError, match="junk.npz"):
        read_shard_spec(bad)

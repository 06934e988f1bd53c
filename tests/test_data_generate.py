"""The dataset job: a tiny run on a 2-worker local Ray, resuming, and a SIGKILL in the middle of a run.

The fake synthesiser (data.generate.fake_synthesize) stands in for data.synthesis, which is never imported here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from dexgrasp_system.data.generate import (
    FakeSynthesisResult,
    JobConfig,
    check_synthesis,
    fake_synthesize,
    main,
    run_job,
    select_objects,
)
from dexgrasp_system.data.manifest import read_manifest
from dexgrasp_system.data.negatives import JitterConfig
from dexgrasp_system.data.shards import (
    LABEL_PROTOCOLS,
    SOURCE_JITTERED,
    SOURCE_RANDOM,
    SOURCE_SYNTHESISED,
    find_shards,
    read_shard,
    shard_path,
    verify_shard,
)
from dexgrasp_system.paths import REPO_DIR

TINY = dict(sets=("train",), grasps_per_object=3, random_per_object=2, num_views=3,
            jitter=JitterConfig(num_per_grasp=1))
CLI = ["--sets", "train", "--grasps-per-object", "3", "--random-per-object", "2", "--num-views", "3",
       "--negatives-per-positive", "1",
       "--synthesizer", "fake", "--no-progress"]


@pytest.fixture(scope="module")
def ray_job(tmp_path_factory):
    """Two objects on a 2-worker local Ray (started and shut down by the job)."""
    out = tmp_path_factory.mktemp("ray_job")
    config = JobConfig(**TINY, max_objects=2, num_workers=2, out=out)
    summary = run_job(config, fake_synthesize, command="test", progress=False)
    return config, summary


def test_tiny_ray_job_writes_verified_shards_and_a_manifest_with_both_protocols(ray_job):
    config, summary = ray_job
    root = config.out
    assert summary["done"] == 2 and summary["skipped"] == 0 and not summary["failed"]
    manifest = read_manifest(root)
    assert manifest["objects"]["train"] == 2 and manifest["command"] == "test"
    assert manifest["grasps_total"] == summary["grasps"] > 0
    assert set(manifest["positives"]) == set(LABEL_PROTOCOLS) == set(manifest["negatives"])
    assert manifest["generator_versions"]["synthesizer"] == ["dexgrasp_system.data.generate.fake_synthesize"]
    for set_name, path in find_shards(root):
        assert verify_shard(path) == next(e["sha256"] for e in manifest["shards"] if e["object"] == path.stem)
        s = read_shard(path)
        N = s.num_grasps
        assert s.num_views == 3 and s.spec.name == path.stem and set_name == "train"
        for P in LABEL_PROTOCOLS:
            assert s.labels[P].shape == (N,) and s.displacement_m[P].shape == (N, 6) and s.failure[P].shape == (N,)
            assert np.all((s.failure[P] == 0) == s.labels[P])  # code 0 is success
        syn, jit, rnd = (s.source == c for c in (SOURCE_SYNTHESISED, SOURCE_JITTERED, SOURCE_RANDOM))
        assert syn.sum() == 3 and rnd.sum() == 2 and jit.sum() == s.meta["counts"]["jittered"]
        # Jitters come from synthesised grasps that succeeded under either protocol, J = 1 each.
        ok = s.labels["strict"] | s.labels["dexdiffuser"]
        assert sorted(s.parent[jit]) == sorted(np.flatnonzero(syn & ok))
        assert np.all(s.parent[~jit] == -1)
        assert np.all(np.isfinite(s.energies["total"][syn])) and np.all(np.isnan(s.energies["total"][~syn]))
        assert np.all(s.pen_m >= 0)


def test_rerun_skips_finished_shards_and_redoes_a_corrupt_one(ray_job, tmp_path):
    config, _ = ray_job
    root = tmp_path / "copy"
    shutil.copytree(config.out, root)
    first, second = (spec.name for _, spec in select_objects(("train",), 2))  # what the 2-object job made
    good, bad = shard_path(root, "train", first), shard_path(root, "train", second)
    sha_bad = verify_shard(bad)
    bad.write_bytes(bad.read_bytes()[:100])
    mtime = good.stat().st_mtime_ns
    summary = run_job(dataclasses.replace(config, out=root, num_workers=1), fake_synthesize, progress=False)
    assert summary["skipped"] == 1 and summary["done"] == 1
    assert good.stat().st_mtime_ns == mtime
    assert verify_shard(bad) == sha_bad  # redone in-process, byte-identical to the Ray worker's shard
    assert read_manifest(root)["content_hash"] == read_manifest(config.out)["content_hash"]


def _run_cli(out, *extra):
    return [sys.executable, "-m", "dexgrasp_system.data.generate", *CLI, "--out", str(out), *extra]


def test_kill_and_resume(ray_job, tmp_path):
    out = tmp_path / "killed"
    cmd = _run_cli(out, "--max-objects", "3", "--num-workers", "1")
    with open(tmp_path / "log.txt", "wb") as log:
        proc = subprocess.Popen(cmd, cwd=REPO_DIR, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while not list((out / "shards" / "train").glob("*.npz")) and proc.poll() is None:
            assert time.monotonic() < deadline, "no shard appeared within 120 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finished = {p: p.stat().st_mtime_ns for _, p in find_shards(out)}
    assert finished, (tmp_path / "log.txt").read_text()[-2000:]
    for path in finished:
        verify_shard(path)
    if (out / "manifest.json").exists():  # valid JSON, listing only shards that verify
        for entry in read_manifest(out)["shards"]:
            assert verify_shard(out / entry["file"]) == entry["sha256"]

    resumed = subprocess.run(cmd, cwd=REPO_DIR, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert summary["skipped"] == len(finished) and summary["done"] == 3 - len(finished)
    assert all(p.stat().st_mtime_ns == t for p, t in finished.items())  # finished shards were not redone
    manifest = read_manifest(out)
    assert manifest["objects"]["train"] == 3 and len(manifest["shards"]) == 3
    assert manifest["command"].startswith("python -m dexgrasp_system.data.generate --sets train")
    for entry in manifest["shards"]:
        assert verify_shard(out / entry["file"]) == entry["sha256"]
    # Same seeds, same shards: the in-process CLI run reproduces the Ray job's shard byte for byte.
    first = shard_path(ray_job[0].out, "train", "train_box_0000")
    assert verify_shard(shard_path(out, "train", "train_box_0000")) == verify_shard(first)


def test_cli_and_config_reject_bad_input(capsys):
    assert main(["--sets", "trian", "--synthesizer", "fake"]) == 2
    assert "trian" in capsys.readouterr().err
    with pytest.raises(ValueError, match="num_views"):
        JobConfig(num_views=0)
    with pytest.raises(ValueError, match=r"\['fc'"):
        check_synthesis(FakeSynthesisResult(np.zeros((0, 25)), {}, np.zeros(0, bool)), "grasps")


def test_object_order_interleaves_families_so_any_prefix_is_diverse():
    from dexgrasp_system.data.generate import interleave_families
    from dexgrasp_system.objects.sets import object_set

    specs = object_set("train")
    order = interleave_families(specs)
    assert sorted(s.name for s in order) == sorted(s.name for s in specs)  # a permutation, nothing lost
    families = {s.family for s in specs}
    assert {s.family for s in order[:len(families)]} == families  # the first round has every family once
    for f in families:  # each family keeps its own order
        assert [s.name for s in order if s.family == f] == [s.name for s in specs if s.family == f]
    picked = select_objects(("test",), 5)
    assert len(picked) == 5 and len({spec.family for _, spec in picked}) == 5


def test_sets_advance_in_proportion_so_a_stopped_job_is_balanced():
    from dexgrasp_system.data.generate import interleave_sets

    items = [("train", f"a{k}") for k in range(9)] + [("test", f"b{k}") for k in range(3)]
    order = interleave_sets(items)
    assert sorted(order) == sorted(items)  # a permutation
    for s in ("train", "test"):  # each set keeps its own order
        assert [x for x in order if x[0] == s] == [x for x in items if x[0] == s]
    for n in range(1, len(order) + 1):  # every prefix holds each set in proportion, to within one item
        prefix = order[:n]
        assert abs(sum(x[0] == "train" for x in prefix) - 0.75 * n) <= 1
    assert interleave_sets([]) == []


def test_dataset_stats_count_every_grasp_and_report_corrupt_shards(ray_job, tmp_path):
    from dexgrasp_system.bench import datagen
    from dexgrasp_system.data.stats import dataset_stats
    from dexgrasp_system.data.stats import main as stats_main

    config, summary = ray_job
    stats = dataset_stats(config.out)
    shards = [read_shard(p) for _, p in find_shards(config.out)]
    total = stats["total"]
    assert total["objects"] == 2 and total["grasps"] == summary["grasps"] == sum(s.num_grasps for s in shards)
    for P in LABEL_PROTOCOLS:
        assert total["positives"][P] == sum(int(s.labels[P].sum()) for s in shards)
        syn = [s.labels[P][s.source == SOURCE_SYNTHESISED] for s in shards]
        want = np.concatenate(syn).mean()
        assert stats["total"]["by_source"]["synthesised"][f"success_{P}"] == pytest.approx(want)
        assert stats["sets"]["train"]["positives_per_object_mean"][P] == pytest.approx(total["positives"][P] / 2)
    # Per family: the families partition the objects and grasps; synthesised success per family from the shards.
    fams = stats["families"]
    assert sum(f["objects"] for f in fams.values()) == 2 and sum(f["grasps"] for f in fams.values()) == total["grasps"]
    for name, f in fams.items():
        mine = [s for s in shards if json.loads(s.spec_json)["family"] == name]
        syn = np.concatenate([s.labels["strict"][s.source == SOURCE_SYNTHESISED] for s in mine])
        assert f["synthesised"] == len(syn) and f["synthesised_per_object"] == pytest.approx(len(syn) / len(mine))
        assert f["synthesised_success"]["strict"] == (pytest.approx(syn.mean()) if len(syn) else None)
    # The CLI writes the tables and the figure.
    md, png = tmp_path / "s.md", tmp_path / "fam.png"
    assert stats_main(["--root", str(config.out), "--markdown", str(md), "--plot", str(png)]) == 0
    text = md.read_text()
    assert f"| **all** | 2 | {total['grasps']} |" in text and all(f"| {name} | " in text for name in fams)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # bench datagen --objects 0 reports the same dataset, without synthesising anything.
    report = datagen.run(json_path=tmp_path / "datagen.json", objects_per_set=0, data_root=config.out)
    rows = [r for r in report["rows"] if r["stage"].startswith("dataset all") and r["source"] == "all"]
    assert {r["protocol"]: r["num_grasps"] for r in rows} == {P: total["grasps"] for P in LABEL_PROTOCOLS}
    # A truncated shard is named and left out; the other still counts; the CLI exits 1.
    root = tmp_path / "copy"
    shutil.copytree(config.out, root)
    _, victim = find_shards(root)[0]
    victim.write_bytes(victim.read_bytes()[:50])
    broken = dataset_stats(root)
    assert broken["total"]["objects"] == 1 and len(broken["corrupt"]) == 1 and victim.name in broken["corrupt"][0]
    assert stats_main(["--root", str(root), "--json", str(tmp_path / "s.json")]) == 1
    assert json.loads((tmp_path / "s.json").read_text())["total"]["objects"] == 1
    assert stats_main(["--root", str(tmp_path / "nothing")]) == 1

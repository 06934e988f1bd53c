"""bench speedups: the grasp-gap measure against hand-made cases, and a small run of the suite on the shipped
weights (a variant that cannot run becomes a row with its error)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexgrasp_system.bench import speedups


def _grasps(n=6, seed=0):
    g = np.random.default_rng(seed).normal(size=(n, 25))
    return g


def test_grasp_gap_ignores_order_and_measures_the_worst_grasp():
    g = _grasps()
    assert speedups.grasp_gap(g, g[::-1]) == (0.0, 0.0)
    moved = g.copy()
    moved[2, 1] += 0.002  # 2 mm along y
    moved[4, 12] -= 0.05  # one joint by 0.05 rad
    mm, rad = speedups.grasp_gap(g, moved)
    assert mm == pytest.approx(2.0) and rad == pytest.approx(0.05)
    with pytest.raises(ValueError, match=r"\(B, 25\)"):
        speedups.grasp_gap(g, g[:3])


def test_a_small_run_reports_each_variant_against_fp32(tmp_path, monkeypatch):
    import torch

    monkeypatch.setattr(speedups, "VARIANTS", ("fp32", "2 threads", "compile"))

    def broken(*a, **k):
        raise RuntimeError("no compiler here\nsecond line")

    monkeypatch.setattr(torch, "compile", broken)
    out = tmp_path / "speedups.json"
    report = speedups.run(quick=True, json_path=out, methods=("dexs-bps-dpm",))
    rows = {r["variant"]: r for r in report["rows"]}
    assert rows["fp32"]["speedup"] == 1.0 and rows["fp32"]["same_grasps"] and rows["fp32"]["max_gap_mm"] == 0.0
    two = rows["2 threads"]
    assert two["median_ms"] > 0 and np.isfinite(two["max_gap_mm"]) and isinstance(two["same_grasps"], bool)
    assert rows["compile"]["error"] == "RuntimeError: no compiler here" and "median_ms" not in rows["compile"]
    assert json.loads(out.read_text())["rows"] == report["rows"]
    assert out.with_suffix(".md").is_file() and out.with_suffix(".png").stat().st_size > 0
    assert torch.get_num_threads() == 1
    with pytest.raises(ValueError, match="mesh-dir"):
        speedups.run(mesh_dir=tmp_path)

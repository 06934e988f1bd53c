"""The bench figures: drawn from report rows, next to the report, with clear errors for what has none."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from dexgrasp_system.bench import plots


def _report(tmp_path, suite, rows):
    path = tmp_path / f"{suite}.json"
    path.write_text(json.dumps({"suite": suite, "command": "test", "git_commit": "x", "machine": {}, "rows": rows}))
    return path


def _bars(png, rgb):
    """Pixels of one matplotlib default colour (tab:blue, tab:orange, ...) in the figure."""
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return int((np.abs(img - np.array(rgb)).sum(axis=2) < 30).sum())


def test_station_figure_draws_each_methods_success_per_object(tmp_path):
    trials = [{"method": m, "object": o, "yaw_deg": y, "success": ok}
              for m, ok in (("ffhnet", False), ("dexs-bps", True)) for o in ("box", "mug") for y in (0.0, 72.0)]
    png = plots.plot_report(_report(tmp_path, "station", trials))
    assert png == tmp_path / "station.png"
    assert _bars(png, (31, 119, 180)) < 400  # ffhnet (first colour) never succeeded: its legend swatch only
    assert _bars(png, (255, 127, 14)) > 2000  # dexs-bps succeeded everywhere: full-height bars


def test_grasps_figure_has_a_panel_per_protocol(tmp_path):
    rows = [{"protocol": p, "set": s, "method": "a", "success_rate": v, "num_grasps": 20}
            for (s, p), v in ((("test", "strict"), 0.1), (("test", "dexdiffuser"), 0.8), (("ycb_like", "strict"), 0.0),
                              (("ycb_like", "dexdiffuser"), 0.5))]
    rows.append({"protocol": "strict", "set": "test", "method": "b", "success_rate": None, "error": "no weights"})
    png = plots.plot_report(_report(tmp_path, "grasps", rows))
    w, h = Image.open(png).size
    assert w > 1.5 * h  # two panels side by side
    assert _bars(png, (31, 119, 180)) > 500  # the test set's bars


def test_plot_report_names_what_it_cannot_draw(tmp_path):
    with pytest.raises(ValueError, match="suite 'planner' has no figure"):
        plots.plot_report(_report(tmp_path, "planner", [{"method": "x"}]))
    with pytest.raises(ValueError, match="no rows"):
        plots.plot_report(_report(tmp_path, "grasps", []))
    assert plots.main([str(tmp_path / "missing.json")]) == 1

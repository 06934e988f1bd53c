"""The Meshcat HTML replay renders in a real browser: headless Chromium screenshots a short --hold replay.

`make test` installs Chromium (setup/install_prereqs --test) and sets DEXGRASP_REQUIRE_BROWSER=1, so
there a missing browser is a failure. A bare `pytest` without Chromium skips these tests.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from dexgrasp_system import run_station

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
REQUIRED = os.environ.get("DEXGRASP_REQUIRE_BROWSER") == "1"
needs_chromium = pytest.mark.skipif(CHROMIUM is None and not REQUIRED,
                                    reason="no chromium on PATH: run setup/install_prereqs --test")


def _chromium() -> str:
    assert CHROMIUM is not None, "no chromium on PATH: `make test` installs it with setup/install_prereqs --test"
    return CHROMIUM


def screenshot(html, png, tmp_path, size=(1200, 900)) -> None:
    """Headless Chromium renders the file (software GL, no network) and saves a PNG of the window.

    --timeout, not --virtual-time-budget: Meshcat's render loop never lets virtual time run out, and
    with the budget Chromium hung (over 100 s) on the 2-core reference machine.
    """
    cmd = [_chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'chromium-profile'}", f"--window-size={size[0]},{size[1]}",
           "--timeout=10000", f"--screenshot={png}", html.resolve().as_uri()]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and png.is_file(), f"chromium failed ({proc.returncode}): {proc.stderr[-2000:]}"


@needs_chromium
def test_replay_renders_the_station_in_headless_chromium(tmp_path):
    from PIL import Image

    out = tmp_path / "run"
    assert run_station.main(["--hold", "--duration", "0.05", "--object", "box", "--out", str(out)]) == 0
    png = tmp_path / "replay.png"
    screenshot(out / "replay.html", png, tmp_path)
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape == (900, 1200, 3)
    colours, counts = np.unique(img.reshape(-1, 3), axis=0, return_counts=True)
    # A blank or error page is one or two flat colours; a rendered scene (grid, robot, shading) has thousands.
    assert len(colours) > 1000, f"only {len(colours)} distinct colours: the replay did not render"
    assert counts.max() / counts.sum() < 0.8, "one colour fills most of the window"
    # The station's look: the orange box (the brown table has more blue in it) and the blue camera cloud.
    r, g, b = (img[..., k].astype(int) for k in range(3))
    box = (r > 130) & (g > 60) & (g < 150) & (b < 50) & (r - b > 100)
    cloud = (b > 150) & (b - r > 80)
    assert box.sum() > 300, "the object (orange box) is not visible"
    assert cloud.sum() > 1000, "the camera's point cloud (blue) is not visible"
    # The replay opens on the action: the box (at the window's centre line) is in the middle third.
    ys, xs = np.nonzero(box)
    assert 400 < np.median(xs) < 800 and 300 < np.median(ys) < 750, "the camera is not aimed at the object"
    # The Allegro in its usual black (the background never gets that dark; the table's edge is brown).
    black = (img.max(axis=2) < 45) & (np.abs(r - b) < 15)
    assert black.sum() > 2000, f"the hand covers only {black.sum()} black pixels"


@pytest.mark.slow
@needs_chromium
def test_trial_replay_shows_the_chosen_grasp_in_green(tmp_path):
    """The default trial's replay (shipped weights): the chosen grasp is drawn in green (viz.GREEN)."""
    from PIL import Image

    from dexgrasp_system.planning.planner import CHECKPOINTS, DEFAULT_WEIGHTS_DIR, REQUIRED_CHECKPOINTS

    if not all((DEFAULT_WEIGHTS_DIR / f"{CHECKPOINTS[k]}.safetensors").is_file() for k in REQUIRED_CHECKPOINTS):
        pytest.skip("no shipped weights in dexgrasp_system/weights: run `make train`")
    out = tmp_path / "run"
    assert run_station.main(["--out", str(out)]) == 0
    if json.loads((out / "result.json").read_text())["chosen_index"] is None:
        pytest.skip("no grasp was chosen in this trial, so there is no green hand to look for")
    png = tmp_path / "trial.png"
    screenshot(out / "replay.html", png, tmp_path)
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = (img[..., k] for k in range(3))
    green = (g > 110) & (g - r > 50) & (g - b > 30)
    assert green.sum() > 300, "the chosen grasp (green hand) is not visible"

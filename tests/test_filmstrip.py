"""The trial filmstrip: the recorder's frames, the projection of overlays, and the default trial's PNG.

References: Drake's own renderer (a projected point lands on what the viewer camera rendered there),
and a scripted supervisor progress with known phase times.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageRgba8U

from dexgrasp_system import run_station
from dexgrasp_system.perception.camera import look_at
from dexgrasp_system.station.filmstrip import END, FILMSTRIP_PHASES, FilmstripRecorder, compose_filmstrip, project
from dexgrasp_system.station.scenario import load_scenario
from dexgrasp_system.station.sim_station import make_sim_station
from dexgrasp_system.station.supervisor import TrialProgress

PHASES = [k for k, _ in FILMSTRIP_PHASES]


def test_projection_lands_where_drake_renders_the_object():
    sc = load_scenario()  # the orange box on the table
    station = make_sim_station(sc)
    ctx = station.diagram.CreateDefaultContext()
    img = np.array(station.diagram.GetOutputPort("sim_only.viewer_image").Eval(ctx).data[:, :, :3], dtype=int)
    v = sc.viewer
    X_WC = look_at(*v.pose(sc.object.p_WO))
    half = np.asarray(sc.object.size) / 2
    centre = [sc.object.p_WO[0], sc.object.p_WO[1], half[2]]
    (u, w), = project(np.array([centre]), X_WC, v.width, v.height, v.fov_y_deg).astype(int)
    r, g, b = img[w, u]
    assert r > 150 and b < 80 and r - b > 100, f"pixel ({u}, {w}) is {img[w, u]}, not the orange box"
    sky = [sc.object.p_WO[0] - 1.0, sc.object.p_WO[1] + 1.0, 1.2]  # beyond the table, above the robot
    (u, w), = project(np.array([sky]), X_WC, v.width, v.height, v.fov_y_deg).astype(int)
    assert 0 <= u < v.width and 0 <= w < v.height, "the test's sky point should be in view"
    assert int(img[w, u, 2]) - int(img[w, u, 0]) > 20  # the light-blue background, not the box
    behind = X_WC.multiply(np.array([0.0, 0.0, -1.0]))  # 1 m behind the camera
    assert np.isnan(project(behind[None], X_WC, v.width, v.height, v.fov_y_deg)).all()


class _ScriptedProgress(LeafSystem):
    """A supervisor stand-in: phases finish at the given sim times; the trial stops at t_end."""

    def __init__(self, ends: list[tuple[str, float]], t_end: float, outcome: str):
        super().__init__()
        self._ends, self._t_end, self._outcome = ends, t_end, outcome
        self.DeclareAbstractOutputPort("progress", lambda: AbstractValue.Make(TrialProgress()), self._calc)

    def _calc(self, context, output):
        t = context.get_time()
        done = tuple(k for k, te in self._ends if te <= t + 1e-9)
        over = t >= self._t_end - 1e-9
        t_last = max((te for k, te in self._ends if k in done), default=0.0)
        output.set_value(TrialProgress(done, self._outcome if over else "", "", over,
                                       self._t_end if over else None, t_last))


def _record(ends, t_end, outcome, z=0.25, duration=None):
    W, H = 32, 24
    builder = DiagramBuilder()
    image = ImageRgba8U(W, H)
    image.mutable_data[:] = 120
    src = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    poses = builder.AddSystem(ConstantValueSource(AbstractValue.Make([RigidTransform(), RigidTransform([0, 0, z])])))
    prog = builder.AddSystem(_ScriptedProgress(ends, t_end, outcome))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * 0.05
    rec = builder.AddSystem(FilmstripRecorder(1, corners, W, H, period=0.01))
    builder.Connect(src.get_output_port(), rec.GetInputPort("viewer_image"))
    builder.Connect(poses.get_output_port(), rec.GetInputPort("body_poses"))
    builder.Connect(prog.get_output_port(), rec.GetInputPort("progress"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(duration or t_end + 0.1)
    return rec.frames(sim.get_context())


def test_a_successful_trial_gets_one_frame_per_filmstrip_phase():
    ends = [("observe", 0.1), ("plan", 0.2), *[(k, 0.3 + 0.1 * i) for i, k in enumerate(PHASES)], ("hold", 1.0)]
    frames = _record(ends, 1.0, "success")
    assert [f.key for f in frames] == PHASES
    for f, (_, t_phase) in zip(frames, [e for e in ends if e[0] in PHASES], strict=True):
        assert t_phase - 1e-6 <= f.t <= t_phase + 0.0101  # at the first update that sees the phase ended
        assert f.object_height_m == pytest.approx(0.25 - 0.05)  # the box's lowest corner
        assert f.image.shape == (24, 32, 3) and not f.image.flags.writeable


def test_a_failure_at_a_phase_end_adds_no_frame_and_a_later_one_adds_an_end_frame():
    ends = [("observe", 0.1), ("plan", 0.2), ("feasibility", 0.3), ("to_above", 0.4), ("approach", 0.5),
            ("grasp", 0.6), ("close", 0.7), ("settle", 0.8), ("lift", 0.9)]
    at_lift = _record(ends, 0.9, "dropped during lift")  # judged at the lift's end
    assert [f.key for f in at_lift] == ["feasibility", "grasp", "close", "lift"]
    mid_carry = _record(ends, 1.23, "collision with the table")  # stopped during the next phase
    assert [f.key for f in mid_carry] == ["feasibility", "grasp", "close", "lift", END]
    assert mid_carry[-1].label == "stopped after lift" and mid_carry[-1].t == pytest.approx(1.24, abs=0.011)
    nothing = _record([], 0.5, "no object")  # no phase finished at all
    assert [f.key for f in nothing] == [END] and nothing[0].label == "stopped"


def test_compose_lays_out_labelled_panels_and_refuses_no_frames():
    frames = _record([("observe", 0.1), ("plan", 0.2), *[(k, 0.3 + 0.1 * i) for i, k in enumerate(PHASES)]],
                     0.9, "success")
    sheet = compose_filmstrip(frames, RigidTransform(), 60.0, "box: SUCCESS", "success", columns=4)
    assert sheet.size == (4 * 32, 34 + 2 * (24 + 40))  # one title line
    long = compose_filmstrip(frames, RigidTransform(), 60.0, "x " * 200, "dropped", columns=4)
    assert long.size[0] == 4 * 32 and long.size[1] > sheet.size[1]  # a long title wraps onto more lines
    with pytest.raises(ValueError, match="no frames"):
        compose_filmstrip([], RigidTransform(), 60.0, "x", "")


def test_the_default_trial_writes_a_filmstrip_with_a_frame_per_phase_reached(tmp_path):
    """`make run`'s trial (mustard_bottle, yaw 0, dexs-bps-esr2, shipped weights): whatever its outcome."""
    from dexgrasp_system.planning.planner import CHECKPOINTS, DEFAULT_WEIGHTS_DIR, REQUIRED_CHECKPOINTS

    if not all((DEFAULT_WEIGHTS_DIR / f"{CHECKPOINTS[k]}.safetensors").is_file() for k in REQUIRED_CHECKPOINTS):
        pytest.skip("no shipped weights in dexgrasp_system/weights: run `make train`")
    out = tmp_path / "run"
    assert run_station.main(["--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    png = out / "filmstrip.png"
    assert result["filmstrip_path"] == str(png) and png.is_file() and (out / "replay.html").is_file()
    reached = [k for k in PHASES if k in result["phases_s"]]
    labels = result["filmstrip_frames"]
    expected = dict(FILMSTRIP_PHASES)
    assert labels[:len(reached)] == [
        "observed cloud, no grasp chosen" if k == "feasibility" and result["chosen_index"] is None else expected[k]
        for k in reached]
    extra = labels[len(reached):]
    assert extra == [] or (not result["success"] and len(extra) == 1 and extra[0].startswith("stopped"))
    v = load_scenario().viewer
    n, cols = len(labels), min(3, len(labels))
    img = np.asarray(Image.open(png).convert("RGB"))
    top = img.shape[0] - -(-n // cols) * (v.height + 40)  # the title: one or more 24 px lines
    assert img.shape[1:] == (cols * v.width, 3) and top in (34, 58, 82)
    for i in range(n):  # every panel is a rendered scene, not a blank
        y0, x0 = top + (i // cols) * (v.height + 40), (i % cols) * v.width
        panel = img[y0:y0 + v.height, x0:x0 + v.width].reshape(-1, 3)
        assert len(np.unique(panel, axis=0)) > 500, f"panel {i + 1} ({labels[i]}) looks blank"

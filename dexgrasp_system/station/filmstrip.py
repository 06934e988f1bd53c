"""The trial in pictures: a colour frame of the scene at the end of each phase, labelled (simulation only).

``FilmstripRecorder`` is a LeafSystem beside the supervisor. Every ``period`` s it reads the
supervisor's ``progress`` and, when one of ``FILMSTRIP_PHASES`` has just finished, keeps the image of
the station's ``sim_only.viewer_image`` camera (``scenario.viewer``: aimed at the object's place) and
the object's lowest point above the table (from ``sim_only.body_poses``). A trial that fails after
one of those phases (not judged at its end) gets one more frame, "end", when it stopped.
The frames live in the recorder's abstract state (immutable, so the per-tick state copy shares them).

``compose_filmstrip`` lays the frames out in a grid with their labels (phase, time, the object's
height, the outcome) and, on the first frame, the observed cloud (blue) and the chosen grasp's hand
surface (green) projected into the image: those two are what the planner saw and chose.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.sensors import ImageRgba8U

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.station.supervisor import TrialProgress

# (supervisor phase, label): the frame is taken when the phase has finished.
FILMSTRIP_PHASES = (
    ("feasibility", "observed cloud + chosen grasp"),
    ("grasp", "grasp (approach hand)"),
    ("close", "closed"),
    ("lift", "lifted"),
    ("rotate_up", "rotated +90 deg"),
    ("rotate_down", "rotated -90 deg"),
)
END = "end"


@dc.dataclass(frozen=True)
class Frame:
    key: str  # a FILMSTRIP_PHASES phase, or END
    label: str
    t: float  # simulated seconds
    image: np.ndarray  # (H, W, 3) uint8, read-only
    object_height_m: float  # the object's lowest point above the table top (z = 0 in W)
    p_WP_cloud: np.ndarray | None = None  # the observed cloud, in W (first frame only)
    p_WP_hand: np.ndarray | None = None  # the chosen grasp's hand surface, in W (first frame only)


class _Frames(tuple):
    """An immutable tuple of Frames: copying the recorder's state shares it instead of copying images."""

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self


def hand_surface_W(grasp_W: np.ndarray, num_points: int = 600) -> np.ndarray:
    """Points on the hand's collision surface (N, 3) in W for one grasp (25,) in W."""
    import torch

    from dexgrasp_system.grasp.frames import grasp_poses
    from dexgrasp_system.grasp.representation import Q_SLICE
    from dexgrasp_system.hand.geometry import sample_surface_points
    from dexgrasp_system.hand.kinematics import allegro_kinematics

    kin = allegro_kinematics()
    g = np.asarray(grasp_W, float)[None]
    with torch.no_grad():
        p_HP = sample_surface_points(kin, num_points).posed(kin, torch.as_tensor(g[:, Q_SLICE])).numpy()[0]
    X_WH = grasp_poses(g)[0]
    return p_HP @ X_WH[:3, :3].T + X_WH[:3, 3]


class FilmstripRecorder(ReleasableLeafSystem):
    """See the module docstring. ``object_body``: the object's BodyIndex in the plant; ``p_MV`` (N, 3): points
    of the object in its frame M (mesh vertices or box corners), for its lowest point."""

    def __init__(self, object_body, p_MV: np.ndarray, width: int, height: int, period: float):
        super().__init__()
        self._body = int(object_body)
        self._p_MV = np.asarray(p_MV, float)
        self._image = self.DeclareAbstractInputPort("viewer_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._progress = self.DeclareAbstractInputPort("progress", AbstractValue.Make(TrialProgress()))
        self._s = self.DeclareAbstractState(AbstractValue.Make(_Frames()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def frames(self, root_context) -> tuple[Frame, ...]:
        return tuple(self.GetMyContextFromRoot(root_context).get_abstract_state(self._s).get_value())

    def _frame(self, context, key, label, progress: TrialProgress) -> Frame:
        image = np.array(self._image.Eval(context).data[:, :, :3], dtype=np.uint8)
        image.flags.writeable = False
        X_WM = self._poses.Eval(context)[self._body]
        height = float((self._p_MV @ X_WM.rotation().matrix().T + X_WM.translation())[:, 2].min())
        height = 0.0 if abs(height) < 5e-4 else height  # resting on the table: no "-0.0 cm"
        cloud = hand = None
        if key == "feasibility":
            obs = progress.observed
            if len(obs.p_OP):
                cloud = obs.p_WP
            if progress.chosen_grasp_W is not None:
                hand = hand_surface_W(progress.chosen_grasp_W)
            else:
                label = "observed cloud, no grasp chosen"
        return Frame(key, label, context.get_time(), image, height, cloud, hand)

    def _update(self, context, state):
        frames = context.get_abstract_state(self._s).get_value()
        progress: TrialProgress = self._progress.Eval(context)
        have = {f.key for f in frames}
        new = [self._frame(context, k, label, progress) for k, label in FILMSTRIP_PHASES
               if k in progress.phases_done and k not in have]
        # A failure judged at the end of a filmstrip phase is shown by that phase's frame; any other gets one more.
        last = progress.phases_done[-1] if progress.phases_done else None
        stopped_elsewhere = progress.done and progress.outcome != "success" and END not in have and (
            last not in dict(FILMSTRIP_PHASES) or progress.t_end > progress.t_last_phase_end + 1e-9)
        if stopped_elsewhere:
            after = f" after {progress.phases_done[-1]}" if progress.phases_done else ""
            new.append(self._frame(context, END, f"stopped{after}", progress))
        if new:
            state.get_mutable_abstract_state(self._s).set_value(_Frames((*frames, *new)))


def project(p_WP: np.ndarray, X_WC: RigidTransform, width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """Pixel coordinates (N, 2) of points in W seen by a pinhole camera at X_WC (+z forward, +x right, +y
    down; square pixels); points behind the camera come back as NaN."""
    X_CW = X_WC.inverse()
    p_CP = np.asarray(p_WP, float) @ X_CW.rotation().matrix().T + X_CW.translation()
    f = height / 2 / np.tan(np.radians(fov_y_deg) / 2)
    uv = np.full((len(p_CP), 2), np.nan)
    front = p_CP[:, 2] > 1e-3
    uv[front, 0] = f * p_CP[front, 0] / p_CP[front, 2] + width / 2
    uv[front, 1] = f * p_CP[front, 1] / p_CP[front, 2] + height / 2
    return uv


def _dots(draw, uv, rgb, r, width, height):
    for u, v in uv[np.isfinite(uv).all(axis=1)]:
        if 0 <= u < width and 0 <= v < height:
            draw.ellipse([u - r, v - r, u + r, v + r], fill=rgb)


def compose_filmstrip(frames, X_WC: RigidTransform, fov_y_deg: float, title: str, outcome: str,
                      columns: int = 3):
    """The frames in a grid (``columns`` wide) under a title line, each with its labels; a PIL Image."""
    from PIL import Image, ImageDraw, ImageFont

    if not frames:
        raise ValueError("compose_filmstrip: no frames (the trial ended before its first phase)")
    import textwrap

    h, w = frames[0].image.shape[:2]
    bar = 40
    cols = min(columns, len(frames))
    rows = -(-len(frames) // cols)
    font, small = ImageFont.load_default(size=18), ImageFont.load_default(size=14)
    lines = textwrap.wrap(title, width=max(20, int(cols * w / 9.5)))  # about 9.5 px per character at size 18
    top = 10 + 24 * len(lines)
    sheet = Image.new("RGB", (cols * w, top + rows * (h + bar)), (250, 250, 250))
    draw = ImageDraw.Draw(sheet)
    ok = outcome == "success"
    for k, line in enumerate(lines):
        draw.text((8, 7 + 24 * k), line, fill=(20, 110, 40) if ok else (170, 30, 20), font=font)
    for i, fr in enumerate(frames):
        x0, y0 = (i % cols) * w, top + (i // cols) * (h + bar)
        panel = Image.fromarray(np.ascontiguousarray(fr.image))
        pd = ImageDraw.Draw(panel)
        if fr.p_WP_cloud is not None:  # every 3rd point, small: the object stays visible beneath
            _dots(pd, project(fr.p_WP_cloud[::3], X_WC, w, h, fov_y_deg), (20, 90, 255), 0.8, w, h)
        if fr.p_WP_hand is not None:
            _dots(pd, project(fr.p_WP_hand, X_WC, w, h, fov_y_deg), (30, 200, 60), 1.5, w, h)
        sheet.paste(panel, (x0, y0))
        draw.rectangle([x0, y0 + h, x0 + w - 1, y0 + h + bar - 1], fill=(235, 235, 238))
        draw.text((x0 + 6, y0 + h + 3), f"{i + 1}. {fr.label}  (t = {fr.t:.1f} s)", fill=(0, 0, 0), font=small)
        draw.text((x0 + 6, y0 + h + 21), f"object {100 * fr.object_height_m:.1f} cm above the table | trial: "
                  f"{'SUCCESS' if ok else outcome.upper() or 'unfinished'}", fill=(60, 60, 60), font=small)
        draw.line([x0, y0, x0, y0 + h + bar], fill=(255, 255, 255), width=2)
    return sheet

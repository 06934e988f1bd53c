"""What happened to the object during a trial, so that a failure can be explained from its JSON
(simulation only: it reads ground truth).

``TrialProbe`` is a LeafSystem beside the supervisor. Every ``period`` s it reads the object's true
pose (``sim_only.body_poses``) and the supervisor's ``progress``, and keeps
  * ``object_moved_cm``: at the end of each phase up to and including ``close``, how far the object's
    origin has moved from where it stood at the start (did the hand knock it while approaching or
    closing?), and ``object_turned_deg``: how far it has turned;
  * ``contacts_after_close``: at the end of ``close``, the hand bodies touching the object and the
    number of contact points on each (from ``sim_only.contact_results``), and the total normal force;
  * ``first_touch``: the first update, before the grasp phase ends, at which a robot body (arm or hand,
    ``robot_bodies``) touches the object: the phase it happened in, the time and the bodies touching
    (None if nothing touched it before the hand reached the grasp: no knock);
  * ``object_rise_cm``: (t, rise) samples of the object's height above its start from the end of
    ``close`` to the end of the trial (the lift, the carry and the rotations);
  * ``hand_error_cm`` / ``hand_error_deg`` (given the executed grasp and the hand's root body): at the end
    of ``grasp``, ``close``, ``settle`` and ``lift``, how far the hand (``hand_root``, H) is from where the
    grasp puts it relative to the object, X_MH measured against X_MH planned (in the object's frame at
    that moment). At ``grasp`` that is the arm's placement error plus any knock; the growth after it is
    the object moving in the hand while it closes, settles and lifts. ``hand_moved_cm``: how far H itself
    moved in W from the end of ``grasp`` to the end of ``close`` and ``settle`` (the arm yielding to the
    squeeze: the grasp trial's hand is welded).
The record lives in the probe's abstract state (immutable tuples).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults

from dexgrasp_system.drake_release import ReleasableLeafSystem
from dexgrasp_system.station.supervisor import TrialProgress

BEFORE_LIFT = ("observe", "plan", "feasibility", "to_above", "approach", "grasp", "close")
HAND_PHASES = ("grasp", "close", "settle", "lift")


@dc.dataclass(frozen=True)
class ProbeRecord:
    X_WM0: np.ndarray | None = None  # (4, 4) the object's pose at the first update
    moved_cm: tuple[tuple[str, float, float], ...] = ()  # (phase, cm, deg)
    contacts: tuple[tuple[str, int], ...] | None = None  # (hand body, contact points) at the end of close
    normal_force_N: float | None = None
    rise_cm: tuple[tuple[float, float], ...] = ()  # (t s, rise cm)
    X_MH: tuple[tuple[str, np.ndarray], ...] = ()  # (phase, (4, 4) the hand root in the object's frame)
    X_WH: tuple[tuple[str, np.ndarray], ...] = ()  # (phase, (4, 4) the hand root in W)
    first_touch: tuple[str, float, tuple[str, ...]] | None = None  # (phase, t s, robot bodies) before the grasp

    def __deepcopy__(self, memo):  # immutable: the per-tick state copy may share it
        return self


class TrialProbe(ReleasableLeafSystem):
    """See the module docstring. ``object_body``: the object's BodyIndex; ``hand_bodies``: {BodyIndex: name}
    of the Allegro's bodies; ``hand_root``: the BodyIndex whose frame is H (None: no hand errors);
    ``robot_bodies``: {BodyIndex: name} of every arm and hand body, for ``first_touch`` (None: the hand's)."""

    def __init__(self, object_body, hand_bodies: dict, period: float = 0.1, hand_root=None, robot_bodies=None):
        super().__init__()
        self._body, self._hand = int(object_body), {int(k): v for k, v in hand_bodies.items()}
        self._robot = {int(k): v for k, v in (robot_bodies or hand_bodies).items()}
        self._root = None if hand_root is None else int(hand_root)
        self._period = float(period)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._progress = self.DeclareAbstractInputPort("progress", AbstractValue.Make(TrialProgress()))
        self._s = self.DeclareAbstractState(AbstractValue.Make(ProbeRecord()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)

    def record(self, root_context) -> ProbeRecord:
        return self.GetMyContextFromRoot(root_context).get_abstract_state(self._s).get_value()

    def summary(self, root_context, grasp_W=None) -> dict:
        """The report keys (see the module docstring); empty lists/None where a phase was not reached.
        ``grasp_W``: the executed grasp (25,) in W, for the hand errors."""
        r = self.record(root_context)
        errors = {} if grasp_W is None or r.X_WM0 is None else hand_errors(r.X_WM0, grasp_W, r.X_MH)
        X_WH = dict(r.X_WH)
        moved = {k: 100 * float(np.linalg.norm(X[:3, 3] - X_WH["grasp"][:3, 3])) for k, X in r.X_WH
                 if k != "grasp" and "grasp" in X_WH}
        return {"hand_error_cm": {k: round(cm, 2) for k, (cm, _) in errors.items()},
                "hand_moved_cm": {k: round(cm, 2) for k, cm in moved.items()},
                "hand_error_deg": {k: round(deg, 1) for k, (_, deg) in errors.items()},
                "object_moved_cm": {k: round(cm, 2) for k, cm, _ in r.moved_cm},
                "object_turned_deg": {k: round(deg, 1) for k, _, deg in r.moved_cm},
                "contacts_after_close": None if r.contacts is None else dict(r.contacts),
                "contact_normal_force_N": r.normal_force_N,
                "first_touch": None if r.first_touch is None else
                {"phase": r.first_touch[0], "t_s": round(r.first_touch[1], 2), "bodies": list(r.first_touch[2])},
                "object_rise_cm": [[round(t, 2), round(z, 2)] for t, z in r.rise_cm]}

    def _object_contacts(self, context):
        """(the other body's index, PointPairContactInfo) of every contact point on the object now."""
        results = self._contacts.Eval(context)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            if self._body in (a, b):
                yield (b if a == self._body else a), info

    def _robot_touching(self, context) -> tuple[str, ...]:
        """Names of the robot bodies in contact with the object now (sorted)."""
        return tuple(sorted({self._robot[o] for o, _ in self._object_contacts(context) if o in self._robot}))

    def _touching(self, context) -> tuple[tuple[tuple[str, int], ...], float]:
        count: dict[str, int] = {}
        force = 0.0
        for other, info in self._object_contacts(context):
            if other not in self._hand:
                continue
            count[self._hand[other]] = count.get(self._hand[other], 0) + 1
            n = np.asarray(info.point_pair().nhat_BA_W)
            force += abs(float(np.dot(info.contact_force(), n)))
        return tuple(sorted(count.items())), force

    def _update(self, context, state):
        r: ProbeRecord = context.get_abstract_state(self._s).get_value()
        progress: TrialProgress = self._progress.Eval(context)
        X_WM = self._poses.Eval(context)[self._body]
        M = X_WM.GetAsMatrix4()
        new = r if r.X_WM0 is not None else dc.replace(r, X_WM0=M)
        X0 = new.X_WM0
        seen = {k for k, _, _ in new.moved_cm}
        moved = [(k, 100 * float(np.linalg.norm(M[:3, 3] - X0[:3, 3])),
                  float(np.degrees(RigidTransform(X0).rotation().inverse().multiply(X_WM.rotation())
                                   .ToAngleAxis().angle())))
                 for k in progress.phases_done if k in BEFORE_LIFT and k not in seen]
        if moved:
            new = dc.replace(new, moved_cm=new.moved_cm + tuple(moved))
        if self._root is not None:
            seen = {k for k, _ in new.X_MH}
            ends = [k for k in progress.phases_done if k in HAND_PHASES and k not in seen]
            if ends:
                X_WH = self._poses.Eval(context)[self._root].GetAsMatrix4()
                new = dc.replace(new, X_MH=new.X_MH + tuple((k, np.linalg.inv(M) @ X_WH) for k in ends),
                                 X_WH=new.X_WH + tuple((k, X_WH) for k in ends))
        if new.first_touch is None and "grasp" not in progress.phases_done:
            bodies = self._robot_touching(context)
            if bodies:
                done = [k for k in progress.phases_done if k in BEFORE_LIFT]
                phase = BEFORE_LIFT[len(done)] if len(done) < len(BEFORE_LIFT) else "grasp"
                new = dc.replace(new, first_touch=(phase, float(context.get_time()), bodies))
        closed = "close" in progress.phases_done
        if closed and new.contacts is None:
            contacts, force = self._touching(context)
            new = dc.replace(new, contacts=contacts, normal_force_N=force)
        if closed and not (progress.done and new.rise_cm and new.rise_cm[-1][0] >= (progress.t_end or 0)):
            new = dc.replace(new, rise_cm=new.rise_cm + ((context.get_time(), 100 * float(M[2, 3] - X0[2, 3])),))
        if new is not r:
            state.get_mutable_abstract_state(self._s).set_value(new)


def hand_errors(X_WM0, grasp_W, X_MH_measured) -> dict[str, tuple[float, float]]:
    """{phase: (cm, deg)}: each measured X_MH against the grasp's, X_MH planned = X_WM0^-1 X_WH (the
    grasp was planned for the object where it stood at the start)."""
    from dexgrasp_system.grasp.frames import grasp_poses

    planned = np.linalg.inv(np.asarray(X_WM0)) @ grasp_poses(np.asarray(grasp_W, dtype=np.float64)[None])[0]
    out = {}
    for phase, X in X_MH_measured:
        dR = planned[:3, :3].T @ X[:3, :3]
        angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))))
        out[phase] = (100 * float(np.linalg.norm(X[:3, 3] - planned[:3, 3])), angle)
    return out

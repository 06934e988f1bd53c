"""What happened to the object during a trial, so that a failure can be explained from its JSON
(simulation only: it reads ground truth).

``TrialProbe`` is a LeafSystem beside the supervisor. Every ``period`` s it reads the object's true
pose (``sim_only.body_poses``) and the supervisor's ``progress``, and keeps
  * ``object_moved_cm``: at the end of each phase up to and including ``close``, how far the object's
    origin has moved from where it stood at the start (did the hand knock it while approaching or
    closing?), and ``object_turned_deg``: how far it has turned;
  * ``contacts_after_close``: at the end of ``close``, the hand bodies touching the object and the
    number of contact points on each (from ``sim_only.contact_results``), and the total normal force;
  * ``object_rise_cm``: (t, rise) samples of the object's height above its start from the end of
    ``close`` to the end of the trial (the lift, the carry and the rotations).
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


@dc.dataclass(frozen=True)
class ProbeRecord:
    X_WM0: np.ndarray | None = None  # (4, 4) the object's pose at the first update
    moved_cm: tuple[tuple[str, float, float], ...] = ()  # (phase, cm, deg)
    contacts: tuple[tuple[str, int], ...] | None = None  # (hand body, contact points) at the end of close
    normal_force_N: float | None = None
    rise_cm: tuple[tuple[float, float], ...] = ()  # (t s, rise cm)

    def __deepcopy__(self, memo):  # immutable: the per-tick state copy may share it
        return self


class TrialProbe(ReleasableLeafSystem):
    """See the module docstring. ``object_body``: the object's BodyIndex; ``hand_bodies``: {BodyIndex: name}
    of the Allegro's bodies."""

    def __init__(self, object_body, hand_bodies: dict, period: float = 0.1):
        super().__init__()
        self._body, self._hand = int(object_body), {int(k): v for k, v in hand_bodies.items()}
        self._period = float(period)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._progress = self.DeclareAbstractInputPort("progress", AbstractValue.Make(TrialProgress()))
        self._s = self.DeclareAbstractState(AbstractValue.Make(ProbeRecord()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)

    def record(self, root_context) -> ProbeRecord:
        return self.GetMyContextFromRoot(root_context).get_abstract_state(self._s).get_value()

    def summary(self, root_context) -> dict:
        """The report keys (see the module docstring); empty lists/None where a phase was not reached."""
        r = self.record(root_context)
        return {"object_moved_cm": {k: round(cm, 2) for k, cm, _ in r.moved_cm},
                "object_turned_deg": {k: round(deg, 1) for k, _, deg in r.moved_cm},
                "contacts_after_close": None if r.contacts is None else dict(r.contacts),
                "contact_normal_force_N": r.normal_force_N,
                "object_rise_cm": [[round(t, 2), round(z, 2)] for t, z in r.rise_cm]}

    def _touching(self, context) -> tuple[tuple[tuple[str, int], ...], float]:
        results = self._contacts.Eval(context)
        count: dict[str, int] = {}
        force = 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            other = b if a == self._body else a if b == self._body else None
            if other is None or other not in self._hand:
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
        closed = "close" in progress.phases_done
        if closed and new.contacts is None:
            contacts, force = self._touching(context)
            new = dc.replace(new, contacts=contacts, normal_force_N=force)
        if closed and not (progress.done and new.rise_cm and new.rise_cm[-1][0] >= (progress.t_end or 0)):
            new = dc.replace(new, rise_cm=new.rise_cm + ((context.get_time(), 100 * float(M[2, 3] - X0[2, 3])),))
        if new is not r:
            state.get_mutable_abstract_state(self._s).set_value(new)

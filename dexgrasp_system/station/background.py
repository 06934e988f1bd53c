"""Work a trial system does once per request, inline (simulation) or off the control loop (hardware).

The trial's perception, planner and grasp-selection systems each answer numbered requests. In
simulation the work runs inside the system's update event, so simulated time waits for it and a
trial is reproducible. On the robot, time does not wait: the supervisor must keep commanding the hold
position at every command period while a planner or an IK search takes seconds. There the work runs
on a worker thread, and the system's periodic update polls it.

``RequestWorker`` holds a system's pending work as a ``Job`` in the system's own abstract state (its
Context), never in the system object. Drake copies abstract state values (``copy.deepcopy``) on every
update; a Job is a handle to one computation, so its copies share it.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses as dc
import threading
from collections.abc import Callable


@dc.dataclass(frozen=True)
class Job:
    """A request being worked on: its number and the future of its answer."""

    request: int
    future: cf.Future

    def __deepcopy__(self, memo):  # a handle: every copy of the Context points at the same work
        return self


def _done(value) -> cf.Future:
    f = cf.Future()
    f.set_result(value)
    return f


class RequestWorker:
    """Runs ``work()`` for a request, inline or on one worker thread (``background``).

    The thread is a resource of the system, made on first use; what it computes lives in the Job,
    which the caller keeps in its Context. Exceptions come back through the Job's future."""

    def __init__(self, background: bool = False, name: str = "trial-worker"):
        self.background = bool(background)
        self._name = name
        self._pool: cf.ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def start(self, request: int, work: Callable[[], object]) -> Job:
        if not self.background:
            try:
                return Job(int(request), _done(work()))
            except Exception as e:  # noqa: BLE001 - the caller turns it into a reported outcome
                f = cf.Future()
                f.set_exception(e)
                return Job(int(request), f)
        with self._lock:
            if self._pool is None:
                self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix=self._name)
        return Job(int(request), self._pool.submit(work))

    def shutdown(self) -> None:
        """Stops the worker thread once its current job ends (a trial's end)."""
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None


@dc.dataclass(frozen=True)
class _Slot:
    answer: object  # the last answer (its ``request`` field says which request it answers)
    job: Job | None = None  # the request being worked on


class RequestSystem:
    """Mixin for a LeafSystem that answers numbered requests once each (see the module docstring).

    The subclass calls ``_declare_requests(output_name, model, period, background)`` in its constructor,
    which declares the periodic update and the output port ``output_name`` holding the last answer
    (``model``: its value before the first answer), and implements
      ``_request(context) -> int``            the request wanted now (0: none yet)
      ``_work(context, request) -> work()``   reads its inputs (here, on the simulation's thread) and
                                              returns the closure that computes the answer's payload
      ``_answer(request, payload, error) -> answer``  the answer value (``error``: "" or the message
                                              of what the work raised), with ``answer.request == request``
    ``answer(context)`` is the last answer; ``busy(context)`` says whether a request is being worked on."""

    def _declare_requests(self, output_name: str, model, period: float, background: bool = False):
        from pydrake.common.value import AbstractValue

        self._worker = RequestWorker(background, name=type(self).__name__)
        self._slot = self.DeclareAbstractState(AbstractValue.Make(_Slot(model)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._serve)
        self.DeclareAbstractOutputPort(output_name, lambda: AbstractValue.Make(model),
                                       lambda context, out: out.set_value(self.answer(context)),
                                       prerequisites_of_calc={self.abstract_state_ticket(self._slot)})

    def answer(self, context):
        return context.get_abstract_state(self._slot).get_value().answer

    def busy(self, context) -> bool:
        return context.get_abstract_state(self._slot).get_value().job is not None

    def shutdown(self) -> None:
        self._worker.shutdown()

    def _serve(self, context, state):
        slot = context.get_abstract_state(self._slot).get_value()
        job = slot.job
        if job is None:
            request = int(self._request(context))
            if request <= 0 or request == getattr(slot.answer, "request", 0):
                return
            job = self._worker.start(request, self._work(context, request))
        if not job.future.done():
            if job is not slot.job:
                state.get_mutable_abstract_state(self._slot).set_value(_Slot(slot.answer, job))
            return
        exc = job.future.exception()  # what the work raised is reported in the answer, never a crash
        payload, error = (None, f"{type(exc).__name__}: {exc}") if exc is not None else (job.future.result(), "")
        answer = self._answer(job.request, payload, error)
        state.get_mutable_abstract_state(self._slot).set_value(_Slot(answer, None))

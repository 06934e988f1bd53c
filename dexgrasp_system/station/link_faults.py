"""SIMULATION ONLY: a fault-injecting LCM link between the robot emulator and the hardware station.

``FaultyLink`` joins two in-process buses: the emulator's (``robot_lcm``) and the hardware station's
(``station_lcm``), both ``memq://``. Commands (Panda, Allegro) cross from the station to the robot
unchanged; the robot's status and camera messages cross the other way through the faults of a
``FaultSpec``. The trial loop (pick_and_rotate.run_trial) drives it in lockstep with the two Simulators:
``now`` (the emulator's time) is set before the emulator steps, ``deliver()`` after it publishes what is
due to the station, and ``forward_commands()`` after the station's step passes its commands on, so with
no faults every message takes the same one step as on a shared bus. ``trial_offset`` is the emulator's
time when the trial starts (after the first status); ``stop=T`` counts T from then, and acts from the
very start when T is 0.

A spec is a comma-separated list of ``TARGET.KIND=VALUE`` (``run_station --with-emulator --faults``):
  TARGET  panda_status, allegro_status, status (both), camera, all
  KIND    drop=F         drop a fraction F of the messages
          duplicate=F    send a fraction F twice
          reorder=F      hold back a fraction F until the next message has gone (they arrive swapped)
          delay=S        deliver every message S seconds late
          jitter=S       deliver each message a uniform 0..S seconds late (so also out of order)
          nan=F          a fraction F with NaN joint positions (camera: every point's x NaN)
          joint_count=F  a fraction F with one joint too few (camera: point data cut in half)
          utime=F        a fraction F with a wrong utime (alternately 0 and 10^6 s in the future)
          stop=T         nothing from trial time T (s) on (the driver or camera stops)
e.g. ``status.drop=0.2,camera.stop=0``. Random choices come from ``seed``: a trial is reproducible.
"""

from __future__ import annotations

import dataclasses as dc
import heapq

import numpy as np
from drake import lcmt_allegro_status, lcmt_panda_status, lcmt_point_cloud

TARGETS = ("panda_status", "allegro_status", "status", "camera", "all")
FRACTION_KINDS = ("drop", "duplicate", "reorder", "nan", "joint_count", "utime")
SECONDS_KINDS = ("delay", "jitter", "stop")
KINDS = FRACTION_KINDS + SECONDS_KINDS
_FUTURE_US = 10**12  # "10^6 s in the future"


class FaultSpecError(ValueError):
    pass


@dc.dataclass(frozen=True)
class Fault:
    target: str
    kind: str
    value: float


@dc.dataclass(frozen=True)
class FaultSpec:
    faults: tuple[Fault, ...] = ()

    @classmethod
    def parse(cls, spec: str) -> FaultSpec:
        """A FaultSpec from ``TARGET.KIND=VALUE,...`` (see the module docstring); FaultSpecError naming the
        part that is wrong."""
        faults = []
        for part in (p.strip() for p in spec.split(",")):
            if not part:
                continue
            key, eq, value = part.partition("=")
            target, dot, kind = key.strip().partition(".")
            if not eq or not dot:
                raise FaultSpecError(f"fault '{part}': write TARGET.KIND=VALUE, e.g. status.drop=0.2")
            if target not in TARGETS:
                raise FaultSpecError(f"fault '{part}': unknown target '{target}'; choose {', '.join(TARGETS)}")
            if kind not in KINDS:
                raise FaultSpecError(f"fault '{part}': unknown kind '{kind}'; choose {', '.join(KINDS)}")
            try:
                v = float(value)
            except ValueError:
                raise FaultSpecError(f"fault '{part}': '{value}' is not a number") from None
            if kind in FRACTION_KINDS and not 0.0 <= v <= 1.0:
                raise FaultSpecError(f"fault '{part}': {kind} is a fraction in [0, 1], got {v}")
            if kind in SECONDS_KINDS and not (np.isfinite(v) and v >= 0.0):
                raise FaultSpecError(f"fault '{part}': {kind} is a time in seconds >= 0, got {v}")
            faults.append(Fault(target, kind, v))
        return cls(tuple(faults))

    def __str__(self) -> str:
        return ",".join(f"{f.target}.{f.kind}={f.value:g}" for f in self.faults)


class FaultyLink:
    """See the module docstring. ``hw`` is the scenario's HardwareConfig (its channel names)."""

    def __init__(self, robot_lcm, station_lcm, hw, spec: FaultSpec, seed: int = 0):
        for lcm in (robot_lcm, station_lcm):
            if not lcm.get_lcm_url().startswith("memq://"):
                raise ValueError(f"FaultyLink joins in-process buses only (memq://), got {lcm.get_lcm_url()}")
        self._robot, self._station, self._spec = robot_lcm, station_lcm, spec
        self._rng = np.random.default_rng(seed)
        self.now = 0.0  # the emulator's time, set by the trial loop
        self.trial_offset: float | None = None  # the emulator's time at the trial's t = 0 (None before)
        self._queue: list = []  # (release time, sequence, channel, bytes)
        self._seq = 0
        self._held: dict[str, bytes] = {}  # reorder: the message waiting for the next one
        self._utime_flip = False
        self.counts = {k: 0 for k in KINDS} | {"delivered": 0}
        self._targets = {hw.panda_status_channel: ("panda_status", lcmt_panda_status),
                         hw.allegro_status_channel: ("allegro_status", lcmt_allegro_status)}
        if hw.camera_source == "point_cloud":
            self._targets[hw.point_cloud_channel] = ("camera", lcmt_point_cloud)
        elif hw.camera_source == "depth_image":
            self._targets[hw.depth_image_channel] = ("camera", None)  # passes drop/delay/stop faults only
        for channel in self._targets:
            robot_lcm.Subscribe(channel, lambda data, c=channel: self._from_robot(c, data))
        for channel in (hw.panda_command_channel, hw.allegro_command_channel):
            station_lcm.Subscribe(channel, lambda data, c=channel: self._robot.Publish(c, data))

    def _faults(self, channel: str):
        name = self._targets[channel][0]
        return [f for f in self._spec.faults
                if f.target in (name, "all") or (f.target == "status" and name.endswith("_status"))]

    def _hit(self, kind: str, p: float) -> bool:
        hit = p > 0 and self._rng.random() < p
        self.counts[kind] += hit
        return hit

    def _from_robot(self, channel: str, data: bytes) -> None:
        faults = self._faults(channel)
        delay = 0.0
        for f in faults:
            if f.kind == "stop" and self.trial_time() >= f.value:
                self.counts["stop"] += 1
                return
            if f.kind == "drop" and self._hit("drop", f.value):
                return
            if f.kind in ("nan", "joint_count", "utime") and self._hit(f.kind, f.value):
                data = self._corrupt(channel, data, f.kind)
            if f.kind == "delay":
                delay += f.value
            if f.kind == "jitter":
                delay += self._rng.uniform(0.0, f.value)
        copies = 2 if any(f.kind == "duplicate" and self._hit("duplicate", f.value) for f in faults) else 1
        for _ in range(copies):
            heapq.heappush(self._queue, (self.now + delay, self._seq, channel, data))
            self._seq += 1
        reorder = [f for f in faults if f.kind == "reorder"]
        if channel in self._held:  # the held one goes out right after this one
            heapq.heappush(self._queue, (self.now + delay, self._seq, channel, self._held.pop(channel)))
            self._seq += 1
        elif reorder and self._hit("reorder", reorder[0].value):
            self._held[channel] = self._queue.pop(self._index_of_last(channel))[3]
            heapq.heapify(self._queue)

    def _index_of_last(self, channel: str) -> int:
        return max((i for i, q in enumerate(self._queue) if q[2] == channel), key=lambda i: self._queue[i][1])

    def _corrupt(self, channel: str, data: bytes, kind: str) -> bytes:
        name, lcm_type = self._targets[channel]
        if lcm_type is None:
            return data
        msg = lcm_type.decode(data)
        if name == "camera":
            if kind == "nan":
                raw = np.frombuffer(bytes(msg.data[:msg.data_size]), np.uint8).copy()
                x = next(f for f in msg.fields if f.name == "x")
                rows = raw.reshape(-1, msg.point_step)
                rows[:, x.byte_offset:x.byte_offset + 4] = np.full((len(rows), 1), np.nan, np.float32).view(np.uint8)
                msg.data = rows.tobytes()
            elif kind == "joint_count":
                msg.data_size //= 2
                msg.data = bytes(msg.data[:msg.data_size])
            else:
                msg.utime = self._wrong_utime()
            return msg.encode()
        positions = "joint_position" if name == "panda_status" else "joint_position_measured"
        if kind == "nan":
            setattr(msg, positions, [float("nan")] * msg.num_joints)
        elif kind == "joint_count":
            msg.num_joints -= 1
            for field in msg.__slots__:
                v = getattr(msg, field)
                if isinstance(v, list) and len(v) == msg.num_joints + 1:
                    setattr(msg, field, v[:-1])
        else:
            msg.utime = self._wrong_utime(msg.utime)
        return msg.encode()

    def _wrong_utime(self, utime: int = 0) -> int:
        self._utime_flip = not self._utime_flip
        return 0 if self._utime_flip else utime + _FUTURE_US

    def trial_time(self) -> float:
        """Seconds since the trial started; 0 while it waits for the first status."""
        return 0.0 if self.trial_offset is None else self.now - self.trial_offset

    def deliver(self) -> None:
        """Publishes onto the station's bus every queued message that is due at ``now``."""
        while self._queue and self._queue[0][0] <= self.now + 1e-9:
            _, _, channel, data = heapq.heappop(self._queue)
            self._station.Publish(channel, data)
            self.counts["delivered"] += 1

    def forward_commands(self) -> None:
        """Passes the station's commands published since the last call on to the robot's bus."""
        self._station.HandleSubscriptions(0)

    def report(self) -> dict:
        return {"spec": str(self._spec), "counts": {k: v for k, v in self.counts.items() if v}}


class CommandStepMeter:
    """Watches the Panda and Allegro command channels on ``lcm`` and keeps each stream's largest step
    between consecutive commands, as a fraction of one command period at the joint's velocity limit
    (``max_ratio`` <= 1: the stream never jumped)."""

    def __init__(self, lcm, hw):
        from drake import lcmt_allegro_command, lcmt_panda_command

        from dexgrasp_system.robot_models import PANDA_JOINT_NAMES, joint_velocity_limits
        from dexgrasp_system.station.lcm_allegro import PORT_JOINT_NAMES, message_order

        hand_names = [PORT_JOINT_NAMES[i] for i in message_order(hw.allegro_message_joint_names)]
        v = joint_velocity_limits(tuple(PANDA_JOINT_NAMES) + tuple(hand_names)) * hw.command_period  # one plant
        n = len(PANDA_JOINT_NAMES)
        self._limit = {"panda": v[:n], "allegro": v[n:]}
        self._last: dict = {}
        self.max_rad = {"panda": 0.0, "allegro": 0.0}
        self.max_ratio = {"panda": 0.0, "allegro": 0.0}
        self.non_finite = {"panda": 0, "allegro": 0}
        for name, channel, lcm_type in (("panda", hw.panda_command_channel, lcmt_panda_command),
                                        ("allegro", hw.allegro_command_channel, lcmt_allegro_command)):
            lcm.Subscribe(channel, lambda data, n=name, t=lcm_type: self._see(n, t.decode(data)))

    def _see(self, name: str, msg) -> None:
        q = np.asarray(msg.joint_position, float)
        if not np.isfinite(q).all():
            self.non_finite[name] += 1
            return
        last = self._last.get(name)
        if last is not None and last.shape == q.shape:
            step = np.abs(q - last)
            self.max_rad[name] = max(self.max_rad[name], float(step.max()))
            self.max_ratio[name] = max(self.max_ratio[name], float((step / self._limit[name]).max()))
        self._last[name] = q

    def report(self) -> dict:
        return {n: {"max_step_rad": self.max_rad[n], "max_step_ratio": self.max_ratio[n],
                    "non_finite": self.non_finite[n]} for n in self.max_rad}

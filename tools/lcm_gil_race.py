"""Python LCM handlers pumped inside Simulator.AdvanceTo beside a Python worker thread (see station/lcm_pump.py).

    python tools/lcm_gil_race.py --pump interface   # Drake's LcmInterfaceSystem: segfaults within seconds
    python tools/lcm_gil_race.py --pump python      # station.lcm_pump.LcmPump: runs clean

A diagram publishes an lcmt_panda_command every millisecond on a memq:// DrakeLcm that a Python handler
(DrakeLcm.Subscribe) records, while a second Python thread allocates and resolves paths, as the trial's
grasp selector does on its worker thread. With the Python pump each step waits for the GIL, so a worker
that seldom releases it slows the simulation; this one releases it at every system call. Prints one JSON
line: {"pump", "wall_s", "sim_time_s", "received", "published"}; exits 1 if a message went missing.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path


def run(pump: str, sim_seconds: float) -> dict:
    from drake import lcmt_panda_command
    from pydrake.common.value import AbstractValue
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem
    from pydrake.systems.primitives import ConstantValueSource

    from dexgrasp_system.station.lcm_pump import LcmPump

    lcm = DrakeLcm("memq://")
    received = []
    lcm.Subscribe("PANDA_COMMAND", lambda data: received.append(lcmt_panda_command.decode(data).utime))
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm) if pump == "interface" else LcmPump(lcm))
    pub = builder.AddSystem(LcmPublisherSystem.Make(channel="PANDA_COMMAND", lcm_type=lcmt_panda_command, lcm=lcm,
                                                    publish_period=0.001))
    msg = lcmt_panda_command()
    msg.num_joint_position, msg.joint_position = 7, [0.0] * 7
    src = builder.AddSystem(ConstantValueSource(AbstractValue.Make(msg)))
    builder.Connect(src.get_output_port(0), pub.get_input_port(0))
    sim = Simulator(builder.Build())
    stop = threading.Event()

    here = Path(__file__)

    def worker():  # allocation and path resolution, as the grasp selector's worker does (the crash's frame)
        while not stop.is_set():
            (here.parent / ".." / here.parent.name / here.name).resolve()
            [{"a": i, "b": str(i)} for i in range(200)]

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    try:
        while sim.get_context().get_time() < sim_seconds - 1e-9:  # in pieces, as the trial loop runs
            sim.AdvanceTo(min(sim.get_context().get_time() + 0.5, sim_seconds))
    finally:
        stop.set()
        thread.join()
    lcm.HandleSubscriptions(0)
    t = sim.get_context().get_time()
    return {"pump": pump, "wall_s": round(time.perf_counter() - t0, 2), "sim_time_s": t,
            "received": len(received), "published": int(round(t / 0.001)) + 1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pump", choices=["interface", "python"], default="python")
    ap.add_argument("--sim-seconds", type=float, default=100.0, help="simulated seconds to run (default 100)")
    args = ap.parse_args(argv)
    if not args.sim_seconds > 0:
        ap.error(f"--sim-seconds must be > 0, got {args.sim_seconds}")
    out = run(args.pump, args.sim_seconds)
    print(json.dumps(out))
    return 0 if out["received"] == out["published"] else 1


if __name__ == "__main__":
    sys.exit(main())

"""``python -m dexgrasp_system.emulate_hardware``: the simulated robot behind the hardware's LCM messages.

SIMULATION ONLY. It runs station/emulator.py (the simulated station: Panda, Allegro, camera) as a
robot with its drivers would: it listens for lcmt_panda_command / lcmt_allegro_command and publishes
lcmt_panda_status, lcmt_allegro_status and lcmt_point_cloud on the channels of the scenario's
``hardware:`` section, at real time. Point the hardware-side programs (anything built with
``make_station(scenario, lcm=DrakeLcm(url))``) at the same bus.

The LCM URL defaults to the scenario's ``hardware.lcm_url`` (stations/hardware.yaml: UDP multicast
with ttl=0, i.e. this machine only), because the emulator and its clients are separate processes.
``memq://`` is in-process: nobody else can hear it, so it is only good for a smoke test
(``--lcm-url memq:// --duration 1``). For an in-process trial against the emulator use
``python -m dexgrasp_system.run_station --station stations/hardware.yaml --with-emulator`` (it calls
``station.pick_and_rotate.run_trial_with_emulator``).
"""

from __future__ import annotations

import argparse
import sys
import time

from dexgrasp_system import paths

DEFAULT_HARDWARE_STATION = paths.STATIONS_DIR / "hardware.yaml"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m dexgrasp_system.emulate_hardware",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--station", default=str(DEFAULT_HARDWARE_STATION),
                    help="scenario YAML with a `hardware:` section (default: stations/hardware.yaml)")
    ap.add_argument("--lcm-url", default=None,
                    help="LCM URL (default: the scenario's hardware.lcm_url; memq:// only for a smoke test)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds to run (default: until Ctrl-C)")
    ap.add_argument("--realtime-rate", type=float, default=1.0,
                    help="target real-time rate (default 1; 0: as fast as possible)")
    ap.add_argument("--object", default=None, help="an object of the library instead of the scenario's box")
    ap.add_argument("--yaw", type=float, default=None, help="object yaw about W's z, degrees")
    ap.add_argument("--meshcat", action="store_true", help="serve the simulated scene live on localhost")
    args = ap.parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    if not args.realtime_rate >= 0:
        ap.error(f"--realtime-rate must be >= 0, got {args.realtime_rate}")
    return args


def run_emulator(scenario, lcm, duration: float | None = None, realtime_rate: float = 1.0, meshcat=None,
                 report_every_s: float = 5.0) -> dict:
    """Runs the emulator on ``lcm`` for ``duration`` simulated seconds (None: until KeyboardInterrupt).

    Returns {"sim_time_s", "wall_s", "messages": {channel: messages seen on the bus}}.
    """
    from pydrake.systems.analysis import Simulator

    from dexgrasp_system.station.emulator import make_station_emulator

    hw = scenario.hardware
    counts = {c: 0 for c in (hw.panda_command_channel, hw.panda_status_channel, hw.allegro_command_channel,
                             hw.allegro_status_channel, hw.camera_channel) if c is not None}
    for channel in counts:
        lcm.Subscribe(channel, lambda data, c=channel: counts.__setitem__(c, counts[c] + 1))
    emulator = make_station_emulator(scenario, lcm, meshcat)
    simulator = Simulator(emulator.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    simulator.Initialize()
    ctx = simulator.get_context()
    t0, next_report = time.perf_counter(), report_every_s
    try:
        while duration is None or ctx.get_time() < duration - 1e-12:
            t_next = ctx.get_time() + hw.emulator_status_period * 20
            simulator.AdvanceTo(t_next if duration is None else min(t_next, duration))
            if duration is None and ctx.get_time() >= next_report:
                next_report += report_every_s
                print(f"emulate_hardware: t = {ctx.get_time():.1f} s, messages {counts}", file=sys.stderr)
    except KeyboardInterrupt:
        pass
    lcm.HandleSubscriptions(0)
    return {"sim_time_s": ctx.get_time(), "wall_s": time.perf_counter() - t0, "messages": dict(counts)}


def main(argv=None) -> int:
    args = parse_args(argv)
    from pydrake.lcm import DrakeLcm

    from dexgrasp_system.station.scenario import load_scenario

    scenario = load_scenario(args.station)
    if scenario.hardware is None:
        print(f"emulate_hardware: {args.station} has no `hardware:` section (its LCM channels); "
              "use stations/hardware.yaml", file=sys.stderr)
        return 2
    if args.object is not None and args.object != "box":
        scenario.object.library = scenario.object.name = args.object
    if args.yaw is not None:
        scenario.object.yaw_deg = float(args.yaw)
    url = args.lcm_url or scenario.hardware.lcm_url
    if url.startswith("memq://"):
        print("emulate_hardware: memq:// is in-process; no other program can hear this emulator "
              "(a smoke test only)", file=sys.stderr)
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr)
    print(f"emulate_hardware: {args.station} on {url}" + ("" if args.duration is None else
                                                           f" for {args.duration} s") + "; Ctrl-C stops",
          file=sys.stderr)
    out = run_emulator(scenario, DrakeLcm(url), args.duration, args.realtime_rate, meshcat)
    print(f"emulated {out['sim_time_s']:.2f} s in {out['wall_s']:.2f} s wall; messages on the bus: "
          f"{out['messages']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

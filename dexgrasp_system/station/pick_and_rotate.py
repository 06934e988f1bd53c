"""The pick-and-rotate trial on any station: observe -> plan -> IK -> approach -> close -> lift -> carry ->
rotate -> judge.

The trial is a Diagram whose systems show its data flow:
  station.camera0.point_cloud -> self_filter (RobotSelfFilter: the robot's own points out, from its shapes
  at the measured joint state) -> perception (CloudSource: segmentation, the O frame, the table plane)
  -> planner (GraspPlannerSystem: ranked grasps) -> selector (GraspSelector: table filter, IK, motion)
  -> supervisor (TrialSupervisor: the stages, the trajectories, the judge) -> the station's commands.
The station is the simulated one or the hardware interface (both export the DESIGN port names). The
supervisor raises request counters; the other three answer each request once (inline in simulation,
on worker threads on the hardware, so the command stream never waits: station/background.py). The
planner is a collaborator: any callable ``plan(p_OP (N, 3)) -> (grasps_O (B, 25) best first,
planner_ms)``; ``None`` means ``cloud_heuristic_planner`` (the stand-in used until trained weights
ship), made once the observation frame is known. ``GraspPlanner.plan`` plugs in wrapped like that.
Timing and judging numbers live in ``controllers/trial.yaml`` (trial_motion.TrialConfig).

How it runs on each station
  SimStation       one Simulator over the trial diagram; the default judge reads ``sim_only.body_poses``.
  HardwareStation  the trial diagram holds the LCM interface (with its status watchdog). Before the
                   Simulator starts, the first Panda and Allegro status messages are waited for (so no
                   command is ever sent before the robot's position is known). The default judge is
                   ``VisionJudge`` (the camera cloud after the rotation).
    + emulator     ``run_trial_with_emulator``: the emulator (station/emulator.py, the simulated station
                   behind the same LCM messages) is a second Diagram with its own Simulator on the same
                   in-process ``memq://`` DrakeLcm. The two are advanced alternately in steps of
                   ``hardware.command_period`` (emulator first), each pumping the shared LCM through its
                   own LcmPump (station/lcm_pump.py; the loop also pumps it before each piece), so every
                   status is at most one step old when the trial sees it and every command reaches the
                   emulator one step later. The judge reads the
                   emulator's ground truth. ``stall_emulator_at`` (trial seconds) stops advancing the
                   emulator from then on: its robot freezes and its status stops (the watchdog test).
    (no emulator)  on the robot: the Simulator runs at real time (target_realtime_rate 1).
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from dexgrasp_system.drake_release import release_python_systems
from dexgrasp_system.perception.segmentation import load_segmentation_config
from dexgrasp_system.planning.heuristic import cloud_heuristic_planner, cloud_object
from dexgrasp_system.station.cloud_source import CloudSource
from dexgrasp_system.station.grasp_selector import GraspSelector
from dexgrasp_system.station.judges import GroundTruthJudge, VisionJudge
from dexgrasp_system.station.planner_system import GraspPlannerSystem
from dexgrasp_system.station.self_filter import RobotSelfFilter, RobotShapes
from dexgrasp_system.station.supervisor import TrialSupervisor, new_report
from dexgrasp_system.station.trial_motion import TRIAL_CONFIG, TrialConfig, load_trial_config

__all__ = ["TRIAL_CONFIG", "TrialConfig", "TrialDiagram", "build_trial_diagram", "cloud_heuristic_planner",
           "cloud_object", "load_trial_config", "run_trial", "run_trial_with_emulator"]
MAX_EXTRA_SIM_S = 30.0  # beyond the motion: observation, planning waits; a guard against a stuck trial
POST_ABORT_S = 0.5  # after a failure on hardware: keep running while the rate-limited hold commands go out


@dc.dataclass
class TrialDiagram:
    diagram: object
    supervisor: TrialSupervisor
    planner: GraspPlannerSystem
    station: object
    filmstrip: object = None  # a FilmstripRecorder, when asked for on a simulated station
    probe: object = None  # a TrialProbe (station/probe.py), on a simulated station
    perception: object = None  # the CloudSource (station/cloud_source.py)
    selector: object = None  # the GraspSelector (station/grasp_selector.py)

    def shutdown(self) -> None:
        """Stops the worker threads of the trial's systems (hardware: they plan off the control loop)."""
        for system in (self.perception, self.planner, self.selector):
            if system is not None:
                system.shutdown()


def _add_probe(builder, st, sup, station, scenario):
    """A TrialProbe of the object (station/probe.py) on a simulated station, else None."""
    from dexgrasp_system.station.probe import TrialProbe

    if not station.diagram.HasOutputPort("sim_only.contact_results"):
        return None
    plant = station.plant
    body = plant.GetBodyByName(scenario.object.name, station.object_instance)
    hand = {b: plant.get_body(b).name() for b in plant.GetBodyIndices(station.instances.allegro)}
    root = plant.GetBodyByName("hand_root", station.instances.allegro).index()
    robot = {b: plant.get_body(b).name() for i in (station.instances.panda, station.instances.mount,
                                                                   station.instances.allegro)
             for b in plant.GetBodyIndices(i)}
    probe = builder.AddNamedSystem("probe", TrialProbe(body.index(), hand, hand_root=root, robot_bodies=robot))
    for port in ("body_poses", "contact_results"):
        builder.Connect(st.GetOutputPort(f"sim_only.{port}"), probe.GetInputPort(port))
    builder.Connect(sup.GetOutputPort("progress"), probe.GetInputPort("progress"))
    return probe


def _add_filmstrip(builder, st, sup, station, scenario, cfg: TrialConfig):
    """A FilmstripRecorder on the station's viewer camera (station/filmstrip.py), or None without one."""
    from dexgrasp_system.station.filmstrip import FilmstripRecorder

    if not station.diagram.HasOutputPort("sim_only.viewer_image"):
        return None
    body = station.plant.GetBodyByName(scenario.object.name, station.object_instance)
    v = scenario.viewer
    rec = builder.AddNamedSystem("filmstrip", FilmstripRecorder(body.index(), station.object_points_M, v.width,
                                                                v.height, cfg.tick_s))
    builder.Connect(st.GetOutputPort("sim_only.viewer_image"), rec.GetInputPort("viewer_image"))
    builder.Connect(st.GetOutputPort("sim_only.body_poses"), rec.GetInputPort("body_poses"))
    builder.Connect(sup.GetOutputPort("progress"), rec.GetInputPort("progress"))
    return rec


def _is_hardware(station) -> bool:
    return station.diagram.HasOutputPort("hardware.status")


def default_judge(station, scenario, config: TrialConfig):
    """Ground truth on the simulated station; the camera (VisionJudge) on the hardware interface."""
    if station.diagram.HasOutputPort("sim_only.body_poses"):
        return GroundTruthJudge.for_station(station, scenario.object.name, config)
    return VisionJudge(station.X_WC)


def build_trial_diagram(station, scenario, plan: Callable | None = None, config: TrialConfig | None = None,
                        judge=None, seed: int = 0, filmstrip: bool = False,
                        plan_factory: Callable | None = None) -> TrialDiagram:
    """The station + supervisor + planner Diagram (see the module docstring); with ``filmstrip``, also a
    FilmstripRecorder when the station has a viewer camera (the simulated one does). ``plan_factory``
    (``X_WO -> plan``, e.g. station/oracle.py's) replaces ``plan`` for planners that need the
    observation frame; with neither, the heuristic planner."""
    cfg = config or load_trial_config()
    judge = judge if judge is not None else default_judge(station, scenario, cfg)
    if plan is not None and plan_factory is not None:
        raise ValueError("build_trial_diagram takes plan or plan_factory, not both")
    factory = plan_factory if plan_factory is not None or plan is not None else (
        lambda X_WO: cloud_heuristic_planner(X_WO, seed=seed))
    background = _is_hardware(station)  # on the robot, the heavy work runs off the control loop
    builder = DiagramBuilder()
    st = builder.AddNamedSystem("station", station.diagram)
    model = station.diagram.GetOutputPort(judge.input_port).Allocate() if judge.input_port else None
    seg = load_segmentation_config()
    self_filter = builder.AddNamedSystem("self_filter", RobotSelfFilter(RobotShapes(seg.robot_margin_m), seg))
    perception = builder.AddNamedSystem("perception", CloudSource(
        seg, X_WC=station.X_WC, seed=seed, period=cfg.tick_s, background=background))
    planner = builder.AddNamedSystem("planner", GraspPlannerSystem(plan, factory, period=cfg.tick_s,
                                                                   background=background))
    selector = builder.AddNamedSystem("selector", GraspSelector(cfg, scenario.q_home_panda, period=cfg.tick_s,
                                                                background=background))
    sup = builder.AddNamedSystem("supervisor", TrialSupervisor(cfg, judge, model))
    cam = scenario.camera.name
    for src, dst in ((st.GetOutputPort(f"{cam}.point_cloud"), self_filter.GetInputPort("point_cloud")),
                     (st.GetOutputPort("panda.state_estimated"), self_filter.GetInputPort("panda.state")),
                     (st.GetOutputPort("allegro.state_estimated"), self_filter.GetInputPort("allegro.state")),
                     (self_filter.GetOutputPort("point_cloud"), perception.GetInputPort("point_cloud")),
                     (sup.GetOutputPort("observe_trigger"), perception.GetInputPort("trigger")),
                     (perception.GetOutputPort("observed"), planner.GetInputPort("cloud")),
                     (sup.GetOutputPort("plan_trigger"), planner.GetInputPort("trigger")),
                     (planner.GetOutputPort("grasps"), selector.GetInputPort("grasps")),
                     (perception.GetOutputPort("observed"), selector.GetInputPort("cloud")),
                     (sup.GetOutputPort("panda.position_commanded"), selector.GetInputPort("q_arm")),
                     (sup.GetOutputPort("allegro.position_commanded"), selector.GetInputPort("q_hand")),
                     (perception.GetOutputPort("observed"), sup.GetInputPort("cloud")),
                     (planner.GetOutputPort("grasps"), sup.GetInputPort("grasps")),
                     (selector.GetOutputPort("selection"), sup.GetInputPort("selection")),
                     (st.GetOutputPort("panda.state_estimated"), sup.GetInputPort("panda.state")),
                     (st.GetOutputPort("allegro.state_estimated"), sup.GetInputPort("allegro.state")),
                     (sup.GetOutputPort("panda.position_commanded"), st.GetInputPort("panda.position_commanded")),
                     (sup.GetOutputPort("allegro.position_commanded"),
                      st.GetInputPort("allegro.position_commanded"))):
        builder.Connect(src, dst)
    if _is_hardware(station):
        builder.Connect(st.GetOutputPort("hardware.status"), sup.GetInputPort("status"))
    if judge.input_port:
        builder.Connect(st.GetOutputPort(judge.input_port), sup.GetInputPort("judge"))
    recorder = _add_filmstrip(builder, st, sup, station, scenario, cfg) if filmstrip else None
    probe = _add_probe(builder, st, sup, station, scenario)
    diagram = builder.Build()
    diagram.set_name("pick_and_rotate")
    return TrialDiagram(diagram, sup, planner, station, recorder, probe, perception, selector)


def write_diagram(td: TrialDiagram, path) -> str:
    """The trial diagram's Graphviz picture, one level deep (the systems and their ports), to ``path``:
    ``.dot`` text, or ``.png`` rendered by Graphviz's ``dot`` (RuntimeError when it is not installed)."""
    import shutil
    import subprocess
    from pathlib import Path

    path = Path(path)
    text = td.diagram.GetGraphvizString(max_depth=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".dot":
        path.write_text(text)
        return str(path)
    if shutil.which("dot") is None:
        raise RuntimeError("rendering the diagram needs Graphviz's `dot` (apt-get install graphviz); or write .dot")
    subprocess.run(["dot", f"-T{path.suffix.lstrip('.')}", "-o", str(path)], input=text, text=True, check=True)
    return str(path)


def write_filmstrip(td: TrialDiagram, context, scenario, report: dict, path) -> list[str]:
    """Composes the recorder's frames into a PNG at ``path``; returns the frames' labels ([] and no file
    when the trial recorded none)."""
    from pathlib import Path

    from dexgrasp_system.perception.camera import look_at
    from dexgrasp_system.station.filmstrip import compose_filmstrip

    frames = td.filmstrip.frames(context)
    if not frames:
        return []
    v = scenario.viewer
    X_WC = look_at(*v.pose(scenario.object.p_WO))
    outcome = report.get("outcome") or ""
    verdict = "SUCCESS" if report.get("success") else f"FAILURE ({report.get('failure_reason') or outcome})"
    title = f"{scenario.object.name} at yaw {scenario.object.yaw_deg:.0f} deg: {verdict}"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    compose_filmstrip(frames, X_WC, v.fov_y_deg, title, outcome).save(path)
    return [f.label for f in frames]


def _draw(meshcat, supervisor, planner, context, report):
    from dexgrasp_system import viz

    obs = supervisor.state(context).observed
    if not len(obs.p_OP):
        return
    viz.draw_cloud(meshcat, "trial/cloud_O", obs.p_OP, X_WF=obs.X_WO)
    g = planner.GetOutputPort("grasps").Eval(planner.GetMyContextFromRoot(context))
    if len(g.grasps_O):
        viz.draw_hands(meshcat, "trial/top_grasps", g.grasps_O[:5], X_WF=obs.X_WO)
    if report.get("chosen_index") is not None:
        viz.draw_hands(meshcat, "trial/chosen", g.grasps_O[report["chosen_index"]][None], X_WF=obs.X_WO,
                       colors=[viz.GREEN])


def run_trial(station, scenario, plan: Callable | None = None, config: TrialConfig | None = None,
              meshcat=None, seed: int = 0, judge=None, emulator=None, stall_emulator_at: float | None = None,
              filmstrip_path=None, plan_factory: Callable | None = None) -> dict:
    """Runs one trial on a built SimStation or HardwareStation; returns the DESIGN summary dict (plus extra keys).

    A station serves one trial: its diagram becomes part of the trial's Diagram, which is released when
    the trial ends (drake_release.py): the station and the trial's systems are unusable afterwards.

    ``judge``: see station/judges.py (default: ``default_judge``). ``emulator``: a StationEmulator on the
    hardware station's LCM, advanced in lockstep (see the module docstring; run_trial_with_emulator
    builds both). Extra keys: ``outcome``, ``phases_s`` ({phase: {"sim_s", "wall_s"}}),
    ``real_time_factor`` (simulated / wall seconds of the motion phases, i.e. without perception,
    planning and IK), ``chosen_grasp_O`` / ``chosen_grasp_W``,
    ``max_tracking_error_rad`` (per phase), ``hardware_status`` (hardware only), ``filmstrip_path`` and
    ``filmstrip_frames`` (the frames' labels) when ``filmstrip_path`` is given and the station is simulated;
    on a simulated station also the TrialProbe's keys (station/probe.py: the object's displacement while
    approaching and closing, the hand-object contacts after closing, its height through the lift).
    """
    cfg = config or load_trial_config()
    td = build_trial_diagram(station, scenario, plan, cfg, judge, seed, filmstrip=filmstrip_path is not None,
                             plan_factory=plan_factory)
    try:
        return _run(td, station, scenario, cfg, meshcat, emulator, stall_emulator_at, filmstrip_path)
    finally:  # the finished trial's diagram would otherwise stay alive (drake_release.py)
        td.shutdown()
        release_python_systems(td.diagram)


def _run(td: TrialDiagram, station, scenario, cfg: TrialConfig, meshcat, emulator, stall_emulator_at,
         filmstrip_path) -> dict:
    t_start = time.perf_counter()
    hardware = _is_hardware(station)
    sim = Simulator(td.diagram)
    ctx = sim.get_mutable_context()
    emu_sim = emu_offset = None
    if hardware:
        from dexgrasp_system.station.hardware_station import wait_for_status

        dt = scenario.hardware.command_period
        link = emulator.link if emulator is not None else None
        if emulator is not None:
            emu_sim = emulator.simulator = Simulator(emulator.diagram)
            emu_sim.Initialize()

            def pump():
                emu_sim.AdvanceTo(emu_sim.get_context().get_time() + dt)
                if link is not None:  # its clock is the emulator's
                    link.now = emu_sim.get_context().get_time()
                    link.deliver()
        else:
            pump = None
        try:
            wait_for_status(station, scenario.hardware.status_startup_timeout_s, pump)
        except RuntimeError as e:  # no robot: an outcome, not a crash
            out = new_report()
            out.update(outcome="controller error", failure_reason=f"controller error: {e}",
                       trial_wall_s=time.perf_counter() - t_start, hardware_status=None, link_guards=None)
            if link is not None:
                out["link_faults"] = link.report()
            return out
        if emu_sim is not None:
            emu_offset = emu_sim.get_context().get_time()
            if link is not None:
                link.trial_offset = emu_offset
    else:
        dt, link = 0.1, None
    viewer = station.visualizer if not hardware else (emulator.sim.visualizer if emulator is not None else None)
    if meshcat is not None and viewer is not None:
        viewer.StartRecording()
    sim.Initialize()
    if hardware and emulator is None:
        sim.set_target_realtime_rate(1.0)
    t_loop = time.perf_counter()
    t_max = sum(f for f in (cfg.to_above_s, cfg.approach_s, cfg.grasp_s, cfg.preclose_s, cfg.close_s, cfg.settle_s,
                            cfg.lift_s, cfg.carry_s, 3 * cfg.rotate_s, cfg.hold_s))
    t_max += cfg.observe_timeout_s + MAX_EXTRA_SIM_S
    t_done = None
    while True:
        t = ctx.get_time()
        if t_done is None and td.supervisor.done(ctx):
            t_done = t
        if t_done is not None and (not hardware or t >= t_done + POST_ABORT_S
                                   or td.supervisor.report(ctx)["success"]):
            break
        if t >= t_max:
            break
        t_next = t + dt
        if link is not None:
            link.now = t_next + emu_offset
        if emu_sim is not None and (stall_emulator_at is None or t_next <= stall_emulator_at):
            emu_sim.AdvanceTo(t_next + emu_offset)
        if link is not None:
            link.deliver()
        if hardware:  # what arrived since the last piece is seen from this piece's first step (lcm_pump)
            station.lcm.HandleSubscriptions(0)
        sim.AdvanceTo(t_next)
        if link is not None:
            link.forward_commands()
    wall_loop = time.perf_counter() - t_loop
    out = td.supervisor.report(ctx)
    if t_done is None:
        out.update(success=False, outcome="controller error",
                   failure_reason=f"controller error: the trial did not finish within {t_max:.0f} s simulated")
        out["sim_time_s"] = ctx.get_time()
    if meshcat is not None and viewer is not None:
        viewer.StopRecording()
        viewer.PublishRecording()
    if meshcat is not None:
        _draw(meshcat, td.supervisor, td.planner, ctx, out)
    if td.probe is not None:
        out.update(td.probe.summary(ctx, out.get("chosen_grasp_W")))
    if td.filmstrip is not None:
        out["filmstrip_frames"] = write_filmstrip(td, ctx, scenario, out, filmstrip_path)
        out["filmstrip_path"] = str(filmstrip_path) if out["filmstrip_frames"] else None
    if hardware:
        from dexgrasp_system.station.hardware_station import link_report

        status = td.diagram.GetSubsystemByName("station").GetOutputPort("hardware.status").Eval(
            td.diagram.GetSubsystemByName("station").GetMyContextFromRoot(ctx))
        out["hardware_status"] = dc.asdict(status)
        out["link_guards"] = link_report(station, ctx)
        if link is not None:
            out["link_faults"] = link.report()
    motion = [v for k, v in out["phases_s"].items() if k not in ("observe", "plan", "feasibility")]
    sim_s, wall_s = (sum(v["sim_s"] for v in motion), sum(v["wall_s"] for v in motion)) if motion \
        else (ctx.get_time(), wall_loop)
    out["real_time_factor"] = sim_s / wall_s if wall_s > 0 else None
    out["trial_wall_s"] = time.perf_counter() - t_start
    return out


def run_trial_with_emulator(scenario, plan: Callable | None = None, config: TrialConfig | None = None,
                            meshcat=None, seed: int = 0, judge=None, lcm=None,
                            stall_emulator_at: float | None = None, faults=None,
                            plan_factory: Callable | None = None) -> dict:
    """A trial through the hardware interface of ``scenario`` (it needs a ``hardware:`` section) against an
    in-process emulator of the robot, both on one ``memq://`` LCM (``lcm``, a DrakeLcm("memq://") by
    default; never multicast). The judge defaults to the emulator's ground truth, so the outcome is
    comparable with a direct simulated trial. Adds ``lcm_messages`` ({channel: messages seen}) and
    ``command_steps`` (station/link_faults.CommandStepMeter: the largest step of each command stream) to the
    result. ``faults`` (a link_faults.FaultSpec or its text) puts a FaultyLink between the two: the
    emulator gets a bus of its own, and the counts are what the station sees.
    """
    from pydrake.lcm import DrakeLcm

    from dexgrasp_system.station.emulator import make_station_emulator
    from dexgrasp_system.station.hardware_station import make_hardware_station
    from dexgrasp_system.station.link_faults import CommandStepMeter, FaultSpec, FaultyLink

    if scenario.hardware is None:
        raise ValueError("run_trial_with_emulator needs a scenario with a `hardware:` section "
                         "(e.g. stations/hardware.yaml)")
    cfg = config or load_trial_config()
    lcm = lcm if lcm is not None else DrakeLcm("memq://")
    if not lcm.get_lcm_url().startswith("memq://"):
        raise ValueError(f"run_trial_with_emulator runs in-process only: pass a DrakeLcm('memq://'), "
                         f"got {lcm.get_lcm_url()}")
    hw = scenario.hardware
    counts = {}
    for channel in (hw.panda_command_channel, hw.panda_status_channel, hw.allegro_command_channel,
                    hw.allegro_status_channel, hw.camera_channel):
        if channel is None:  # the direct pyk4a camera sends nothing over LCM
            continue
        counts[channel] = 0
        lcm.Subscribe(channel, lambda data, c=channel: counts.__setitem__(c, counts[c] + 1))
    meter = CommandStepMeter(lcm, hw)
    if faults is not None:
        spec = faults if isinstance(faults, FaultSpec) else FaultSpec.parse(str(faults))
        robot_lcm = DrakeLcm("memq://")
        emulator = make_station_emulator(scenario, robot_lcm, meshcat)
        emulator.link = FaultyLink(robot_lcm, lcm, hw, spec, seed)
    else:
        emulator = make_station_emulator(scenario, lcm, meshcat)
    station = make_hardware_station(scenario, lcm)
    if judge is None:  # the emulator's ground truth, read from its Simulator (made by run_trial)
        judge = GroundTruthJudge.for_station(emulator.sim, scenario.object.name, cfg, read_poses=lambda: (
            emulator.diagram.GetOutputPort("sim_only.body_poses").Eval(emulator.simulator.get_context())))
    try:
        out = run_trial(station, scenario, plan, cfg, meshcat, seed, judge, emulator, stall_emulator_at,
                        plan_factory=plan_factory)
    finally:
        release_python_systems(emulator.diagram)
    lcm.HandleSubscriptions(0)
    out["lcm_messages"] = dict(counts)
    out["command_steps"] = meter.report()
    return out

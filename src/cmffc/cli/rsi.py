"""The ``cmffc rsi``, ``cmffc identify-latency`` and ``cmffc emulate-rsi`` subcommands."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from cmffc.cli.session import (
    compensation,
    correction_limits,
    input_stage,
    pin_cpu,
    realtime,
    robot_address,
    run_session,
    scenario_at,
    session_options,
    session_settings,
    target_stream,
    warn_first_impact,
    with_dt,
    write_csv,
    write_recording,
    write_report,
)
from cmffc.exceptions import ConfigError
from cmffc.scenario import Built
from cmffc.scenario.build import sensor_mount

# the names the tests and scripts import from here
_scenario, _with_dt = scenario_at, with_dt

if TYPE_CHECKING:
    from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration

__all__ = ["add_parsers"]


def _compensated(args: argparse.Namespace, config: Any, built: Built, cycle: float) -> Any:
    """``--compensate``: the tag's raw sensor reading through the scenario's [sensor] stage."""
    from cmffc.drivers.rsi.force import CompensatedForce, TagForce

    spec = built.scenario.sensor
    if spec is None:
        raise ConfigError(
            "--compensate needs a [sensor] in the scenario (the tool's mass, "
            "centre of mass, filter and tare)"
        )
    if args.force_source != "tag":
        raise ConfigError(
            f"--compensate is for --force-source tag, not {args.force_source!r} "
            "(netft: compensates already)"
        )
    if args.force_frame not in (None, "sensor", "tool"):
        raise ConfigError(
            f"--compensate reads the sensor in its own frame; drop --force-frame "
            f"{args.force_frame!r}"
        )
    stage = input_stage(built, cycle)
    return CompensatedForce(TagForce(config, args.force_tag, "raw"), stage)


def _cmd_rsi(args: argparse.Namespace) -> int:
    from cmffc.drivers.rsi.client import RsiClient, RsiCycle
    from cmffc.drivers.rsi.config import load_config
    from cmffc.drivers.rsi.force import ForceSource, TagForce, UdpForce
    from cmffc.drivers.rsi.session import check_cycle, parse_address

    cycle = check_cycle(args.cycle)
    config = load_config(args.config or _shipped_config())
    listen = parse_address(args.listen or f"{config.ip}:{config.port}", "--listen")
    robot = robot_address(args)
    built = scenario_at(args.scenario, cycle)
    force: ForceSource
    controller = built.controller
    recorder = None
    if args.record_static:
        from cmffc.drivers.rsi.record import Hold, StaticRecorder

        if args.targets or args.compensate or args.force_source != "tag":
            raise ConfigError(
                "--record-static reads the raw force tag and holds the robot; "
                "drop --targets, --compensate and --force-source"
            )
        recorder = StaticRecorder(TagForce(config, args.force_tag, "raw"), built.robot)
        force, controller = recorder, Hold(built.robot.pose(built.q0))
    elif args.compensate:
        force = _compensated(args, config, built, cycle)
    elif args.force_source == "tag":
        spec = built.scenario.sensor
        force = TagForce(
            config,
            args.force_tag,
            args.force_frame or "base",
            sensor_mount(spec) if spec is not None else None,
        )
    elif args.force_source.startswith("udp:"):
        force = UdpForce(parse_address(args.force_source[4:], "--force-source udp:"))
    elif args.force_source.startswith("netft:"):
        from cmffc.drivers.netft import RDT_PORT, NetFtForce

        text = args.force_source[6:]
        text = text if ":" in text else f"{text}:{RDT_PORT}"
        force = NetFtForce(
            parse_address(text, "--force-source netft:"),
            compensation(built, cycle),
            sign=args.force_sign,
        )
    else:
        raise ConfigError(
            f"--force-source {args.force_source!r}; use 'tag', 'udp:HOST:PORT' or "
            "'netft:HOST[:PORT]'"
        )
    settings = session_settings(
        args, cycle, args.mode, start_tolerance_deg=math.inf if recorder else 0.5
    )
    logic = RsiCycle(
        controller,
        built.robot,
        built.q0,
        config,
        settings,
        force,
        None if recorder else (lambda: built.supervisor.normal),
        target_stream(args.targets),
        None if recorder else built.target_sink,
    )
    from cmffc.drivers.latency import assumed_latency

    latency = assumed_latency("rsi", built.settings.command_delay, built.settings.sensor_delay)
    if recorder is None:
        warn_first_impact(built, "rsi")
    realtime(args, "rsi")  # after set-up: the scenario is built, the sockets bound
    client = RsiClient(
        logic,
        listen,
        on_ready=lambda: print(
            f"cmffc rsi: listening on {listen[0]}:{listen[1]}, {args.cycle:g} ms, {args.mode} "
            f"{logic.kind} corrections ({logic.writer.correction}); {latency}",
            flush=True,
        ),
        robot=robot,
    )
    report = run_session("rsi", client, args, "rsi-client.csv", lambda: logic.report, cycle)
    if recorder is not None:
        from cmffc.studies.identify import write_static_log

        write_static_log(args.record_static, *recorder.log())
        print(
            f"  recorded {recorder.count} readings at standstill into {args.record_static}; "
            f"next: cmffc identify-tool {args.record_static}"
        )
    write_recording(args.rerun, built, report, "rsi-session", args.mcap)
    return 0 if report.heard else 1


def _step_axis(text: str, built: Built) -> tuple[np.ndarray, str]:
    """The step's direction (base frame) for ``--axis`` and how to name it."""
    axes = {"x": 0, "y": 1, "z": 2}
    sign = -1.0 if text.startswith("-") else 1.0
    name = text.lstrip("+-")
    if name == "normal":  # away from the part: a free-space step that cannot touch it
        return sign * np.asarray(built.plane.normal, dtype=float), f"{text} (the part's normal)"
    if name in axes:
        return sign * np.eye(3)[axes[name]], f"{text} (base frame)"
    raise ConfigError(f"--axis {text!r}; use normal, x, y or z, optionally signed (-z)")


def _rsi_step_session(args: argparse.Namespace, built: Built, cycle: float, test: Any) -> Any:
    """The RSI session that runs ``test`` (identify-latency)."""
    from cmffc.drivers.force import NoForce
    from cmffc.drivers.rsi.client import RsiClient, RsiCycle
    from cmffc.drivers.rsi.config import load_config
    from cmffc.drivers.udp import parse_address

    config = load_config(args.config or _shipped_config())
    listen = parse_address(args.listen or f"{config.ip}:{config.port}", "--listen")
    settings = session_settings(args, cycle, args.mode, polling=False)
    logic = RsiCycle(test, built.robot, built.q0, config, settings, NoForce())
    if logic.kind != "cartesian":
        raise ConfigError(
            f"{config.source}: the step test sends Cartesian corrections (RKorr); this "
            f"configuration has {logic.writer.correction}"
        )
    return RsiClient(logic, listen)


def _egm_step_session(args: argparse.Namespace, built: Built, cycle: float, test: Any) -> Any:
    """The EGM session that runs ``test`` (identify-latency --interface egm)."""
    from cmffc.drivers.egm.client import DEFAULT_PORT, EgmClient, EgmCycle
    from cmffc.drivers.force import NoForce
    from cmffc.drivers.udp import parse_address

    listen = parse_address(args.listen or f"0.0.0.0:{DEFAULT_PORT}", "--listen")
    settings = session_settings(args, cycle, "pose", polling=False)
    return EgmClient(EgmCycle(test, built.robot, built.q0, settings, NoForce()), listen)


def _ur_step_session(args: argparse.Namespace, built: Built, cycle: float, test: Any) -> Any:
    """The RTDE session that runs ``test`` (identify-latency --interface ur)."""
    from cmffc.drivers.force import NoForce
    from cmffc.drivers.ur.client import RtdeSession, UrCycle

    if not args.host:
        raise ConfigError("identify-latency --interface ur needs --host, the robot's address")
    settings = session_settings(args, cycle, "pose", polling=False)

    def make_cycle(output: Any, inputs: Any) -> UrCycle:
        return UrCycle(test, built.robot, built.q0, settings, NoForce(), output, inputs)

    return RtdeSession(args.host, round(1.0 / cycle), make_cycle, settings)


def _cmd_identify_latency(args: argparse.Namespace) -> int:
    from cmffc.analysis.latency import fit_latency
    from cmffc.drivers.latency import StepTest

    egm = args.interface == "egm"
    if egm:
        from cmffc.drivers.egm.client import check_egm_cycle

        cycle = check_egm_cycle(args.cycle)
    elif args.interface == "ur":
        if args.cycle not in (2, 8):
            raise ConfigError(
                f"--cycle {args.cycle:g} ms; RTDE runs at 2 ms (500 Hz, e-Series) or 8 ms (125 Hz)"
            )
        cycle = args.cycle / 1000.0
    else:
        from cmffc.drivers.rsi.session import check_cycle

        cycle = check_cycle(args.cycle)
    pin_cpu(args.cpu)
    built = scenario_at(args.scenario, cycle)
    if not (math.isfinite(args.step_mm) and 0.0 < args.step_mm <= 5.0):
        raise ConfigError(
            f"--step-mm {args.step_mm:g}; give a small step in free space, 0 < step <= 5"
        )
    if not (math.isfinite(args.servo_period) and 0.0 < args.servo_period <= cycle):
        raise ConfigError(
            f"--servo-period {args.servo_period:g} s; it must be > 0 and at most the cycle, "
            f"{cycle:g} s"
        )
    axis, axis_name = _step_axis(args.axis, built)
    start = built.robot.pose(built.q0)
    test = StepTest(start, axis, args.step_mm * 1e-3, args.hold, args.ramp, cycle)
    sessions = {"egm": _egm_step_session, "rsi": _rsi_step_session, "ur": _ur_step_session}
    client = sessions[args.interface](args, built, cycle, test)
    where = (
        f"connected to {args.host}"
        if args.interface == "ur"
        else f"listening on {client.listen[0]}:{client.listen[1]}"
    )
    client.on_ready = lambda: print(
        f"cmffc identify-latency: {where}, {args.cycle:g} ms; holds {args.hold:g} s, then "
        f"steps {args.step_mm:g} mm along {axis_name} in {args.ramp:g} s: keep the tool in "
        "free space",
        flush=True,
    )
    report: Any = client.run()
    k = min(report.cycles, report.t.size)
    print(f"cmffc identify-latency: {report.stopped}; {k} cycles logged")
    command = report.command_position[:k] @ axis
    response = report.position[:k] @ axis
    if args.out:
        write_csv(
            Path(args.out),
            "latency.csv",
            {"t": report.t[:k], "command": command, "response": response},
        )
    if k < 10 or not np.ptp(command) > 0.0:
        raise ConfigError(
            f"identify-latency: {k} cycles logged, the step did not run (the session "
            f"ended before {args.hold + args.ramp:g} s?); run the robot's program longer"
        )
    fit = fit_latency(command, response, cycle, args.servo_period, args.max_delay)
    print(
        f"  lag from command to servo  {fit.command_delay * 1e3:g} ms "
        f"({fit.command_delay / cycle:.3g} cycles)"
    )
    print(f"  servo bandwidth            {fit.bandwidth:.4g} rad/s")
    print(
        f"  fit residual               {fit.residual * 1e6:.3g} um RMS of a "
        f"{fit.amplitude * 1e6:.4g} um step"
    )
    if not fit.well_determined:
        print(
            f"  warning: the bandwidth is poorly determined: 10 % more of it changes the "
            f"response by {fit.bandwidth_sensitivity * 1e6:.3g} um RMS, not well above the "
            "residual; a larger or faster step (--step-mm, --ramp) shows more of the servo"
        )
    if fit.residual > 0.05 * fit.amplitude:
        print(
            "  warning: the model explains the response poorly (residual > 5 % of the step): "
            "was the tool in contact, or the robot program moving?"
        )
    print("paste into the scenario:")
    print(f"[simulation]\ncommand_delay = {fit.command_delay:.6g}")
    print(f"[servo]\nbandwidth = {fit.bandwidth:.4g}")
    return 0


def _cmd_emulate(args: argparse.Namespace) -> int:
    from cmffc.drivers.rsi.config import load_config
    from cmffc.drivers.rsi.emulator import EmulatorSettings, RobotEmulator
    from cmffc.drivers.rsi.session import check_cycle, parse_address

    cycle = check_cycle(args.cycle)
    config = load_config(args.config or _shipped_config())
    target = parse_address(args.target or f"{config.ip}:{config.port}", "--target")
    built = scenario_at(args.scenario, cycle)
    duration = args.duration or built.scenario.simulation.duration
    if args.timeout < 0:
        raise ConfigError(f"--timeout {args.timeout}; give a count of late answers >= 0")
    if built.servo is None:
        raise ConfigError(
            f"scenario {args.scenario!r} has no [servo]: the emulated robot needs "
            "its position servo (controller.type cmffc or cmffc-joint)"
        )
    settings = EmulatorSettings(
        cycle,
        args.mode,
        correction_limits(args, cycle),
        duration,
        args.timeout,
        lockstep=args.lockstep,
        command_delay=built.settings.command_delay,
        sensor_delay=built.settings.sensor_delay,
        local_port=args.local_port,
    )
    servo = cast("ResolvedAcceleration | ComputedTorque", built.servo)  # the emulator checks
    sensor = None
    if args.sensor:
        if built.sensor is None:
            raise ConfigError(f"--sensor: scenario {args.scenario!r} has no [sensor] to simulate")
        sensor = built.sensor.sensor
    emulator = RobotEmulator(
        built.robot, built.plane, servo, built.q0, config, target, settings, sensor
    )
    print(
        f"cmffc emulate-rsi: emulating {built.settings.command_delay * 1e3:g} ms of command "
        f"delay and {built.settings.sensor_delay * 1e3:g} ms of sensor delay (the scenario's "
        "simulation.command_delay and sensor.delay)",
        flush=True,
    )
    realtime(args, "emulate-rsi")
    report = emulator.run(Path(args.out) / "rsi-emulator.csv" if args.out else None)
    lines = [
        f"cmffc emulate-rsi: {report.stopped}",
        f"  cycles {report.cycles}, late {report.late}, stale answers {report.stale}, "
        f"malformed {report.malformed}, limited {report.limited}, "
        f"overruns {report.overruns}",
    ]
    print("\n".join(lines), flush=True)
    if args.out:  # the finished log replaces the journal
        write_csv(Path(args.out), "rsi-emulator.csv", report.columns())
    write_report(args.out, "rsi-emulator-report.txt", lines)
    return 1 if report.stopped.startswith("RSI timeout") else 0


def _shipped_config() -> str:
    from importlib import resources

    return str(resources.files("cmffc.drivers.rsi") / "data" / "cmffc_EthernetConfig.xml")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        help="the robot's RSI_EthernetConfig.xml (default: the shipped "
        "cmffc_EthernetConfig.xml, 127.0.0.1:49152)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for each answer instead of keeping a real clock (tests)",
    )
    p.add_argument("--cycle", type=float, default=4.0, help="RSI cycle in ms: 4 or 12")
    p.add_argument("--mode", default="absolute", help="absolute or relative corrections")
    p.add_argument("--max-speed", type=float, default=0.25, help="per-cycle limit [m/s]")
    p.add_argument("--max-rotation-speed", type=float, default=1.0, help="[rad/s]")
    p.add_argument("--max-correction-mm", type=float, default=50.0, help="total limit [mm]")
    p.add_argument("--max-correction-deg", type=float, default=10.0, help="total limit [deg]")
    p.add_argument("--out", help="write the session's log (CSV) into this directory")
    p.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``rsi``, ``identify-latency`` and ``emulate-rsi`` to the ``cmffc`` command."""
    rsi = sub.add_parser("rsi", help="run a scenario's controller against a KUKA robot over RSI")
    rsi.add_argument("scenario", help="scenario file, or a shipped case name")
    _common(rsi)
    rsi.add_argument("--listen", help="HOST:PORT to listen on (default: the config's)")
    rsi.add_argument(
        "--force-source",
        default="tag",
        help="'tag', 'udp:HOST:PORT', or 'netft:HOST[:PORT]' (an ATI Net F/T's RDT "
        "stream, compensated as the scenario's [sensor] says)",
    )
    rsi.add_argument(
        "--force-sign",
        type=float,
        default=1.0,
        help="-1 if the sensor reports the force on the object (Net F/T)",
    )
    rsi.add_argument(
        "--targets",
        help="a stream of runtime targets, one JSON object per line: 'stdin' or "
        "'udp:HOST:PORT' (keys t, pose | position [+ rotation], force | "
        "wrench; see cmffc.drivers.targets)",
    )
    rsi.add_argument(
        "--record-static",
        metavar="LOG.csv",
        help="hold the robot (no correction) while its program moves it through "
        "a few orientations, and log the raw force tag at each standstill "
        "for cmffc identify-tool (A, B, C from RIst or the model)",
    )
    rsi.add_argument("--force-tag", help="SEND element with the force (default: found)")
    rsi.add_argument(
        "--force-frame",
        help="'base' (default), 'tool', or 'sensor' (the scenario's "
        "[sensor] mount_offset/mount_abc_deg; the tool frame without)",
    )
    rsi.add_argument(
        "--compensate",
        action="store_true",
        help="the force tag is a raw sensor reading (sensor frame, tool weight "
        "and bias in it): tare, gravity-compensate and filter it as the "
        "scenario's [sensor] says",
    )
    session_options(rsi)
    rsi.set_defaults(func=_cmd_rsi)
    lat = sub.add_parser(
        "identify-latency",
        help="measure a robot interface's lag and its servo's bandwidth with a small step",
    )
    lat.add_argument("scenario", help="scenario file, or a shipped case name (robot, start pose)")
    _common(lat)
    lat.add_argument(
        "--interface",
        default="rsi",
        choices=["rsi", "egm", "ur"],
        help="the robot interface (rsi: KUKA, --config; egm: ABB, planned poses; ur: "
        "Universal Robots over RTDE, --host, --cycle 2 or 8)",
    )
    lat.add_argument("--listen", help="HOST:PORT to listen on (default: the config's)")
    lat.add_argument("--host", help="the robot's address (--interface ur)")
    lat.add_argument(
        "--axis", default="normal", help="step direction: normal (away from the part), x, y, z, -z"
    )
    lat.add_argument("--step-mm", type=float, default=0.5, help="step size [mm]")
    lat.add_argument("--hold", type=float, default=0.2, help="hold before the step [s]")
    lat.add_argument("--ramp", type=float, default=0.02, help="duration of the step [s]")
    lat.add_argument("--max-delay", type=float, default=0.25, help="longest lag the fit tries [s]")
    lat.add_argument(
        "--servo-period",
        type=float,
        default=0.001,
        help="the robot's servo period [s]: the lag's resolution (default 1 ms, as "
        "emulate-rsi's servo)",
    )
    lat.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the robot")
    lat.add_argument(
        "--stop-after", type=float, default=1.0, help="seconds without a packet that end it"
    )
    lat.set_defaults(func=_cmd_identify_latency)
    emu = sub.add_parser("emulate-rsi", help="play a KUKA robot with RSI, for tests")
    emu.add_argument("--scenario", default="cmffc-critical", help="scenario file or case name")
    _common(emu)
    emu.add_argument("--target", help="HOST:PORT of the external system (default: the config's)")
    emu.add_argument("--timeout", type=int, default=100, help="late answers in a row that stop it")
    emu.add_argument("--duration", type=float, help="seconds to run (default: the scenario's)")
    emu.add_argument(
        "--local-port", type=int, default=0, help="UDP port to send from (default: any free one)"
    )
    emu.add_argument(
        "--realtime",
        action="store_true",
        help="SCHED_FIFO priority, one CPU core (--cpu) and locked memory where the OS permits",
    )
    emu.add_argument(
        "--sensor",
        action="store_true",
        help="send the scenario's simulated sensor reading (sensor frame, tool "
        "weight, bias, noise) instead of the true contact wrench",
    )
    emu.set_defaults(func=_cmd_emulate)

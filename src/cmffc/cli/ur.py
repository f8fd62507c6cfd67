"""The ``cmffc ur`` and ``cmffc emulate-ur`` subcommands (Universal Robots over RTDE)."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path
from typing import Any, cast

from cmffc.cli.session import (
    correction_limits,
    input_stage,
    realtime,
    run_session,
    scenario_at,
    session_options,
    session_settings,
    target_stream,
    warn_first_impact,
    write_csv,
    write_recording,
    write_report,
)
from cmffc.exceptions import ConfigError
from cmffc.scenario import Built

__all__ = ["add_parsers"]


def _frequency(value: float) -> float:
    if value not in (500, 125):
        raise ConfigError(
            f"--frequency {value:g} Hz; a UR controller runs RTDE at 500 (e-Series) or 125 (CB3)"
        )
    return float(value)


def _force(args: argparse.Namespace, built: Built, cycle: float) -> Any:
    """The force source ``--force-source``, ``--force-sign`` and ``--compensate`` say."""
    from cmffc.drivers.force import CompensatedForce, UdpForce
    from cmffc.drivers.udp import parse_address
    from cmffc.drivers.ur.client import UrForce

    if args.force_source == "robot":
        if args.compensate:
            return CompensatedForce(UrForce("raw", args.force_sign), input_stage(built, cycle))
        return UrForce("base", args.force_sign)
    if args.force_source.startswith("udp:"):
        if args.compensate:
            raise ConfigError("--compensate is for --force-source robot (ft_raw_wrench)")
        return UdpForce(parse_address(args.force_source[4:], "--force-source udp:"))
    raise ConfigError(f"--force-source {args.force_source!r}; use 'robot' or 'udp:HOST:PORT'")


def _cmd_ur(args: argparse.Namespace) -> int:
    from cmffc.drivers.latency import assumed_latency
    from cmffc.drivers.ur.client import RtdeSession, UrCycle

    frequency = _frequency(args.frequency)
    if args.robot:
        raise ConfigError(
            f"--robot {args.robot}: cmffc ur connects to the robot at --host (RTDE is TCP; "
            "only that connection is read)"
        )
    cycle = 1.0 / frequency
    built = scenario_at(args.scenario, cycle)
    force = _force(args, built, cycle)
    settings = session_settings(args, cycle, "pose")
    targets = target_stream(args.targets)

    def make_cycle(output: Any, inputs: Any) -> UrCycle:
        return UrCycle(
            built.controller, built.robot, built.q0, settings, force, output, inputs,
            lambda: built.supervisor.normal, targets, built.target_sink,
        )  # fmt: skip

    latency = assumed_latency("rtde", built.settings.command_delay, built.settings.sensor_delay)
    warn_first_impact(built, "ur")
    realtime(args, "ur")
    session = RtdeSession(
        args.host,
        frequency,
        make_cycle,
        settings,
        base=args.registers,
        lookahead=args.lookahead,
        gain=args.gain,
        watchdog_hz=args.watchdog,
        rtde_port=args.rtde_port,
        on_ready=lambda: print(
            f"cmffc ur: RTDE at {args.host}:{args.rtde_port}, {frequency:g} Hz, servol "
            f"(lookahead {args.lookahead:g} s, gain {args.gain:g}), registers "
            f"{args.registers}..{args.registers + 6}; {latency}",
            flush=True,
        ),
    )
    report = run_session(
        "ur",
        session,
        args,
        "ur-client.csv",
        lambda: session.cycle.report if session.cycle else None,
        cycle,
    )
    write_recording(args.rerun, built, report, "ur-session", args.mcap)
    return 0 if report.heard else 1


def _cmd_emulate(args: argparse.Namespace) -> int:
    from cmffc.drivers.ur.emulator import UrEmulator, UrEmulatorSettings
    from cmffc.sim.servo import ResolvedAcceleration

    frequency = _frequency(args.frequency)
    cycle = 1.0 / frequency
    built = scenario_at(args.scenario, cycle)
    duration = args.duration or built.scenario.simulation.duration
    if built.servo is None:
        raise ConfigError(
            f"scenario {args.scenario!r} has no [servo]: the emulated robot needs its "
            "position servo (controller.type cmffc)"
        )
    settings = UrEmulatorSettings(
        frequency,
        correction_limits(args, cycle),
        duration,
        host=args.host,
        rtde_port=args.rtde_port,
        lockstep=args.lockstep,
        wait_program=args.wait,
        command_delay=built.settings.command_delay,
        sensor_delay=built.settings.sensor_delay,
    )
    sensor = None
    if args.sensor:
        if built.sensor is None:
            raise ConfigError(f"--sensor: scenario {args.scenario!r} has no [sensor] to simulate")
        sensor = built.sensor.sensor
    servo = cast(ResolvedAcceleration, built.servo)  # the emulator checks
    emulator = UrEmulator(built.robot, built.plane, servo, built.q0, settings, sensor)
    realtime(args, "emulate-ur")  # --cpu too

    def announce() -> None:
        emulator.ready.wait()
        print(
            f"cmffc emulate-ur: RTDE on {args.host}:{args.rtde_port} at {frequency:g} Hz; "
            f"emulating {built.settings.command_delay * 1e3:g} ms of command delay and "
            f"{built.settings.sensor_delay * 1e3:g} ms of sensor delay",
            flush=True,
        )

    threading.Thread(target=announce, daemon=True).start()
    report = emulator.run(Path(args.out) / "ur-emulator.csv" if args.out else None)
    lines = [
        f"cmffc emulate-ur: {report.stopped}",
        f"  cycles {report.cycles}, late {report.late}, limited {report.limited}, overruns "
        f"{report.overruns}, on time but seen late by the emulator {report.seen_late}, RTDE "
        f"connections {report.connections}, refused recipes "
        f"{report.refused_recipes}, scripts not run {report.scripts_ignored}",
    ]
    print("\n".join(lines), flush=True)
    if args.out:  # the finished log replaces the journal
        write_csv(Path(args.out), "ur-emulator.csv", report.columns())
    write_report(args.out, "ur-emulator-report.txt", lines)
    if report.program is None or report.stopped.startswith("RTDE watchdog"):
        return 1
    return 0


def _limits(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-speed", type=float, default=0.25, help="per-cycle limit [m/s]")
    p.add_argument("--max-rotation-speed", type=float, default=1.0, help="[rad/s]")
    p.add_argument("--max-correction-mm", type=float, default=50.0, help="total limit [mm]")
    p.add_argument("--max-correction-deg", type=float, default=10.0, help="total limit [deg]")


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``ur`` and ``emulate-ur`` to the ``cmffc`` command."""
    ur = sub.add_parser(
        "ur", help="run a scenario's controller against a Universal Robots arm over RTDE"
    )
    ur.add_argument("scenario", help="scenario file, or a shipped case name")
    ur.add_argument("--host", required=True, help="the robot controller's address")
    ur.add_argument(
        "--frequency", type=float, default=500.0, help="RTDE frequency [Hz]: 500 (e-Series) or 125"
    )
    ur.add_argument(
        "--force-source",
        default="robot",
        help="'robot' (actual_TCP_force; ft_raw_wrench with --compensate) or 'udp:HOST:PORT'",
    )
    ur.add_argument(
        "--force-sign",
        type=float,
        default=1.0,
        help="-1 if the robot reports the force the tool exerts on the object",
    )
    ur.add_argument(
        "--compensate",
        action="store_true",
        help="read ft_raw_wrench (the sensor's raw reading) and tare, gravity-compensate and "
        "filter it as the scenario's [sensor] says",
    )
    ur.add_argument(
        "--targets",
        help="a stream of runtime targets, one JSON object per line: 'stdin' or "
        "'udp:HOST:PORT' (see cmffc.drivers.targets)",
    )
    ur.add_argument(
        "--lockstep",
        action="store_true",
        help="never drop an answer for lateness (tests against cmffc emulate-ur --lockstep)",
    )
    ur.add_argument(
        "--lookahead", type=float, default=0.03, help="servol's lookahead time [s], 0.03-0.2"
    )
    ur.add_argument("--gain", type=float, default=300.0, help="servol's gain, 100-2000")
    ur.add_argument(
        "--watchdog",
        type=float,
        default=10.0,
        help="the program stops after 1/WATCHDOG s without cmffc's counter [Hz]",
    )
    ur.add_argument(
        "--registers",
        type=int,
        default=0,
        help="first input register of the program (0: the lower range; 24: the upper "
        "range, when another RTDE client such as ur-rtde's control interface holds the lower)",
    )
    ur.add_argument("--rtde-port", type=int, default=30004, help=argparse.SUPPRESS)
    _limits(ur)
    ur.add_argument("--out", help="write the session's log (CSV) into this directory")
    ur.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")
    session_options(ur)
    ur.set_defaults(func=_cmd_ur)
    emu = sub.add_parser(
        "emulate-ur", help="play a Universal Robots controller with RTDE, for tests"
    )
    emu.add_argument("--scenario", default="cmffc-critical", help="scenario file or case name")
    emu.add_argument("--host", default="127.0.0.1", help="address to serve RTDE and the ports on")
    emu.add_argument(
        "--rtde-port", type=int, default=30004, help="RTDE port (clients such as ur-rtde use 30004)"
    )
    emu.add_argument(
        "--frequency", type=float, default=500.0, help="RTDE frequency [Hz]: 500 or 125"
    )
    emu.add_argument(
        "--duration", type=float, help="seconds the program servoes (default: the scenario's)"
    )
    emu.add_argument(
        "--wait", type=float, default=30.0, help="seconds to wait for cmffc's servo program"
    )
    emu.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for each input package instead of keeping a real clock (tests)",
    )
    emu.add_argument(
        "--sensor",
        action="store_true",
        help="ft_raw_wrench carries the scenario's simulated raw sensor reading",
    )
    _limits(emu)
    emu.add_argument("--out", help="write the session's log (CSV) into this directory")
    emu.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")
    emu.add_argument(
        "--realtime",
        action="store_true",
        help="SCHED_FIFO priority and locked memory where the OS permits",
    )
    emu.set_defaults(func=_cmd_emulate)

"""The ``cmffc egm`` and ``cmffc emulate-egm`` subcommands (ABB Externally Guided Motion)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from cmffc.cli.session import (
    correction_limits,
    input_stage,
    realtime,
    robot_address,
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
from cmffc.scenario.build import sensor_mount

if TYPE_CHECKING:
    from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration

__all__ = ["add_parsers"]

EXTRA = "cmffc[abb]"


def _need_protobuf() -> None:
    from importlib.util import find_spec

    if find_spec("google") is None or find_spec("google.protobuf") is None:
        raise ConfigError(f"EGM needs protobuf for ABB's egm.proto messages: pip install '{EXTRA}'")


def _force(args: argparse.Namespace, built: Built, cycle: float) -> Any:
    """The force source of ``--force-source`` (``egm`` or ``udp:HOST:PORT``)."""
    from cmffc.drivers.egm.client import EgmForce
    from cmffc.drivers.force import CompensatedForce, UdpForce
    from cmffc.drivers.udp import parse_address

    spec = built.scenario.sensor
    mount = sensor_mount(spec) if spec is not None else None
    if args.force_source == "egm":
        if args.compensate:
            if args.force_frame not in (None, "sensor", "tool"):
                raise ConfigError(
                    "--compensate reads the sensor in its own frame; drop --force-frame "
                    f"{args.force_frame!r}"
                )
            return CompensatedForce(
                EgmForce("raw", sign=args.force_sign), input_stage(built, cycle)
            )
        return EgmForce(args.force_frame or "base", mount, args.force_sign)
    if args.force_source.startswith("udp:"):
        if args.compensate:
            raise ConfigError("--compensate is for --force-source egm (a raw sensor's reading)")
        return UdpForce(parse_address(args.force_source[4:], "--force-source udp:"))
    raise ConfigError(f"--force-source {args.force_source!r}; use 'egm' or 'udp:HOST:PORT'")


def _cmd_egm(args: argparse.Namespace) -> int:
    _need_protobuf()
    from cmffc.drivers.egm.client import DEFAULT_PORT, EgmClient, EgmCycle, check_egm_cycle
    from cmffc.drivers.latency import assumed_latency
    from cmffc.drivers.udp import parse_address

    cycle = check_egm_cycle(args.cycle)
    listen = parse_address(args.listen or f"0.0.0.0:{DEFAULT_PORT}", "--listen")
    robot = robot_address(args)
    built = scenario_at(args.scenario, cycle)
    force = _force(args, built, cycle)
    settings = session_settings(args, cycle, args.mode)
    logic = EgmCycle(
        built.controller,
        built.robot,
        built.q0,
        settings,
        force,
        lambda: built.supervisor.normal,
        target_stream(args.targets),
        built.target_sink,
    )
    latency = assumed_latency("egm", built.settings.command_delay, built.settings.sensor_delay)
    warn_first_impact(built, "egm")
    realtime(args, "egm")
    client = EgmClient(
        logic,
        listen,
        on_ready=lambda: print(
            f"cmffc egm: listening on {listen[0]}:{listen[1]}, {args.cycle:g} ms, planned "
            f"{'poses' if args.mode == 'pose' else 'joints'} (EGMRun"
            f"{'Pose' if args.mode == 'pose' else 'Joint'}); {latency}",
            flush=True,
        ),
        robot=robot,
    )
    report = run_session("egm", client, args, "egm-client.csv", lambda: logic.report, cycle)
    write_recording(args.rerun, built, report, "egm-session", args.mcap)
    return 0 if report.heard else 1


def _cmd_emulate(args: argparse.Namespace) -> int:
    _need_protobuf()
    from cmffc.drivers.egm.client import DEFAULT_PORT, check_egm_cycle
    from cmffc.drivers.egm.emulator import EgmEmulator, EgmEmulatorSettings
    from cmffc.drivers.udp import parse_address

    cycle = check_egm_cycle(args.cycle)
    target = parse_address(args.target or f"127.0.0.1:{DEFAULT_PORT}", "--target")
    built = scenario_at(args.scenario, cycle)
    duration = args.duration or built.scenario.simulation.duration
    if not args.timeout > 0:
        raise ConfigError(f"--timeout {args.timeout}; give the seconds without an answer, > 0")
    if built.servo is None:
        raise ConfigError(
            f"scenario {args.scenario!r} has no [servo]: the emulated robot needs its "
            "position servo (controller.type cmffc or cmffc-joint)"
        )
    settings = EgmEmulatorSettings(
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
    emulator = EgmEmulator(built.robot, built.plane, servo, built.q0, target, settings, sensor)
    print(
        f"cmffc emulate-egm: sending to {target[0]}:{target[1]} every {args.cycle:g} ms; "
        f"emulating {built.settings.command_delay * 1e3:g} ms of command delay and "
        f"{built.settings.sensor_delay * 1e3:g} ms of sensor delay (the scenario's "
        "simulation.command_delay and sensor.delay)",
        flush=True,
    )
    realtime(args, "emulate-egm")
    report = emulator.run(Path(args.out) / "egm-emulator.csv" if args.out else None)
    lines = [
        f"cmffc emulate-egm: {report.stopped}",
        f"  cycles {report.cycles}, late {report.late}, malformed {report.malformed}, "
        f"other senders {report.others}, limited {report.limited}, overruns {report.overruns}",
    ]
    print("\n".join(lines), flush=True)
    if args.out:  # the finished log replaces the journal
        write_csv(Path(args.out), "egm-emulator.csv", report.columns())
    write_report(args.out, "egm-emulator-report.txt", lines)
    return 1 if report.stopped.startswith("EGM communication timeout") else 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for each answer instead of keeping a real clock (tests)",
    )
    p.add_argument(
        "--cycle", type=float, default=4.0, help="EGM cycle in ms (\\SampleRate): 4, 8, ..."
    )
    p.add_argument(
        "--mode",
        default="pose",
        choices=["pose", "joint"],
        help="planned poses (EGMRunPose) or joints (EGMRunJoint)",
    )
    p.add_argument("--max-speed", type=float, default=0.25, help="per-cycle limit [m/s]")
    p.add_argument("--max-rotation-speed", type=float, default=1.0, help="[rad/s]")
    p.add_argument("--max-correction-mm", type=float, default=50.0, help="total limit [mm]")
    p.add_argument("--max-correction-deg", type=float, default=10.0, help="total limit [deg]")
    p.add_argument("--out", help="write the session's log (CSV) into this directory")
    p.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``egm`` and ``emulate-egm`` to the ``cmffc`` command."""
    egm = sub.add_parser(
        "egm", help="run a scenario's controller against an ABB robot over EGM (cmffc[abb])"
    )
    egm.add_argument("scenario", help="scenario file, or a shipped case name")
    _common(egm)
    egm.add_argument(
        "--listen",
        help="HOST:PORT to listen on: the UDPUC device's remote address (default 0.0.0.0:6510)",
    )
    egm.add_argument(
        "--force-source",
        default="egm",
        help="'egm' (measuredForce, with ABB Force Control active) or 'udp:HOST:PORT'",
    )
    egm.add_argument(
        "--force-frame",
        help="frame of measuredForce: 'base' (default), 'tool', or 'sensor' (the "
        "scenario's [sensor] mount)",
    )
    egm.add_argument(
        "--force-sign",
        type=float,
        default=1.0,
        help="-1 if measuredForce is the force the tool exerts on the object",
    )
    egm.add_argument(
        "--compensate",
        action="store_true",
        help="measuredForce is a raw sensor reading (sensor frame, tool weight and bias in "
        "it): tare, gravity-compensate and filter it as the scenario's [sensor] says",
    )
    egm.add_argument(
        "--targets",
        help="a stream of runtime targets, one JSON object per line: 'stdin' or "
        "'udp:HOST:PORT' (see cmffc.drivers.targets)",
    )
    session_options(egm)
    egm.set_defaults(func=_cmd_egm)
    emu = sub.add_parser("emulate-egm", help="play an ABB robot controller with EGM, for tests")
    emu.add_argument("--scenario", default="cmffc-critical", help="scenario file or case name")
    _common(emu)
    emu.add_argument("--target", help="HOST:PORT of the external system (default 127.0.0.1:6510)")
    emu.add_argument(
        "--timeout",
        type=float,
        default=1.0,
        help="seconds without an answer after which the motion stops (\\CommTimeout)",
    )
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
        help="send the scenario's simulated sensor reading (sensor frame, tool weight, bias, "
        "noise) in measuredForce instead of the true contact wrench",
    )
    emu.set_defaults(func=_cmd_emulate)

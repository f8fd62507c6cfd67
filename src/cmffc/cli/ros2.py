"""The ``cmffc ros2`` and ``cmffc emulate-ros2`` subcommands (any ros2_control arm)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, cast

from cmffc.cli.session import (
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

__all__ = ["add_parsers"]


def _rate(value: float) -> float:
    if not (value > 0 and value <= 10_000):
        raise ConfigError(f"--rate {value:g} Hz; give the joint states' rate, > 0 and <= 10000")
    return float(value)


def _topics(args: argparse.Namespace, force_sign: float = 1.0) -> Any:
    from cmffc.drivers.ros2.client import Ros2Topics

    joints = tuple(j for j in (args.command_joints or "").split(",") if j)
    return Ros2Topics(
        joint_states=args.joint_states,
        wrench=args.wrench,
        command=args.command,
        command_type=args.command_type,
        command_joints=joints,
        sensor_frame=args.sensor_frame,
        tool_frame=args.tool_frame,
        force_sign=force_sign,
    )


def _cmd_ros2(args: argparse.Namespace) -> int:
    from cmffc.drivers.ros2.client import Ros2Cycle, Ros2Session, RosTargets, require_rclpy

    require_rclpy()
    if args.robot:
        raise ConfigError(
            f"--robot {args.robot}: cmffc ros2 reads the arm's topics, not an address"
        )
    rate = _rate(args.rate)
    cycle = 1.0 / rate
    built = scenario_at(args.scenario, cycle)
    settings = session_settings(args, cycle, "joint", polling=False)
    ros_targets = RosTargets() if args.targets == "ros" else None
    targets = ros_targets if ros_targets is not None else target_stream(args.targets)
    compensate = input_stage(built, cycle, "a raw wrench") if built.scenario.sensor else None
    ros_cycle = Ros2Cycle(
        built.controller, built.robot, built.q0, settings,
        lambda: built.supervisor.normal, targets, built.target_sink,
        lambda: built.supervisor.task_rotation,
    )  # fmt: skip
    topics = _topics(args, args.force_sign)
    force_source = None
    if args.force_source is not None:
        from cmffc.drivers.force import UdpForce
        from cmffc.drivers.udp import parse_address

        if not args.force_source.startswith("udp:"):
            raise ConfigError(f"--force-source {args.force_source!r}; use 'udp:HOST:PORT'")
        address = parse_address(args.force_source[4:], "--force-source udp:")
        force_source = UdpForce(address, stale_after=5.0 * (args.wrench_period or cycle))
    session = Ros2Session(
        ros_cycle, topics, rate, compensate, args.wrench_period, ros_targets, force_source
    )
    warn_first_impact(built, "ros2")
    realtime(args, "ros2")
    print(
        f"cmffc ros2: joint states on {args.joint_states} at {rate:g} Hz, wrench on "
        f"{args.wrench}, commands ({args.command_type}) on {args.command}",
        flush=True,
    )
    report = run_session("ros2", session, args, "ros2-client.csv", lambda: ros_cycle.report, cycle)
    write_recording(args.rerun, built, report, "ros2-session", args.mcap)
    return 0 if report.heard else 1


def _cmd_emulate(args: argparse.Namespace) -> int:
    from cmffc.drivers.ros2.emulator import Ros2Emulator, Ros2EmulatorSettings
    from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration

    rate = _rate(args.rate)
    cycle = 1.0 / rate
    built = scenario_at(args.scenario, cycle)
    if built.servo is None:
        raise ConfigError(
            f"scenario {args.scenario!r} has no [servo]: the emulated arm needs its own servo"
        )
    settings = Ros2EmulatorSettings(
        rate,
        args.duration or built.scenario.simulation.duration,
        _topics(args),
        lockstep=args.lockstep,
        wait_first=args.wait,
        command_delay=built.settings.command_delay,
        sensor_delay=built.settings.sensor_delay,
    )
    sensor = None
    if args.sensor:
        if built.sensor is None:
            raise ConfigError(f"--sensor: scenario {args.scenario!r} has no [sensor] to simulate")
        sensor = built.sensor.sensor
    servo = cast(ResolvedAcceleration | ComputedTorque, built.servo)
    emulator = Ros2Emulator(built.robot, built.plane, servo, built.q0, settings, sensor)
    realtime(args, "emulate-ros2")
    print(
        f"cmffc emulate-ros2: joint states on {settings.topics.joint_states} at {rate:g} Hz"
        + (" (lock-step)" if args.lockstep else ""),
        flush=True,
    )
    report = emulator.run(Path(args.out) / "ros2-emulator.csv" if args.out else None)
    lines = [
        f"cmffc emulate-ros2: {report.stopped}",
        f"  cycles {report.cycles}, late {report.late}, overruns {report.overruns}",
        f"  {report.round_trip_summary()}",
    ]
    print("\n".join(lines), flush=True)
    if args.out:
        write_csv(Path(args.out), "ros2-emulator.csv", report.columns())
    write_report(args.out, "ros2-emulator-report.txt", lines)
    return 0


def _topic_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--joint-states", default="/joint_states", help="the JointState topic")
    p.add_argument("--wrench", default="/ft_sensor/wrench", help="the WrenchStamped topic")
    p.add_argument(
        "--command",
        default="/forward_position_controller/commands",
        help="the command topic (Float64MultiArray, or JointTrajectory with "
        "--command-type trajectory)",
    )
    p.add_argument(
        "--command-type",
        default="position",
        choices=("position", "trajectory"),
        help="joint positions on Float64MultiArray, or a one-point JointTrajectory",
    )
    p.add_argument(
        "--command-joints",
        help="the controller's joint order, comma-separated (default: the model's)",
    )
    p.add_argument(
        "--sensor-frame",
        default="ft_sensor",
        help="the wrench's frame_id when it is the sensor's raw reading (compensated by the "
        "scenario's [sensor]); base, base_link and world are the base frame",
    )
    p.add_argument(
        "--tool-frame",
        default="tool0",
        help="the wrench's frame_id when it is the compensated wrench in the tool's frame",
    )
    p.add_argument("--rate", type=float, default=500.0, help="the joint states' rate [Hz]")


def _limits(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-speed", type=float, default=0.25, help="per-cycle limit [m/s]")
    p.add_argument("--max-rotation-speed", type=float, default=1.0, help="[rad/s]")
    p.add_argument("--max-correction-mm", type=float, default=250.0, help="total limit [mm]")
    p.add_argument("--max-correction-deg", type=float, default=45.0, help="total limit [deg]")


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``ros2`` and ``emulate-ros2`` to the ``cmffc`` command."""
    node = sub.add_parser(
        "ros2", help="run a scenario's controller as a ROS 2 node for a ros2_control arm"
    )
    node.add_argument("scenario", help="scenario file, or a shipped case name")
    _topic_options(node)
    node.add_argument(
        "--force-sign",
        type=float,
        default=1.0,
        help="-1 if the wrench is the force the tool exerts on the object",
    )
    node.add_argument(
        "--force-source",
        help="'udp:HOST:PORT': read the force from a UDP stream of six numbers (base frame) "
        "instead of the wrench topic",
    )
    node.add_argument(
        "--wrench-period",
        type=float,
        help="the wrench's own period [s] (a wrench 5 periods old stops the session; "
        "default: the joint states')",
    )
    node.add_argument(
        "--targets",
        help="runtime targets: 'ros' (the node's ~/target_wrench and ~/target_pose topics), "
        "'stdin' or 'udp:HOST:PORT' (cmffc.drivers.targets)",
    )
    node.add_argument(
        "--lockstep",
        action="store_true",
        help="nothing is late (tests against cmffc emulate-ros2 --lockstep)",
    )
    _limits(node)
    node.add_argument("--out", help="write the session's log (CSV) into this directory")
    node.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")
    session_options(node)
    node.set_defaults(func=_cmd_ros2)
    emu = sub.add_parser("emulate-ros2", help="play a ros2_control arm on ROS 2 topics, for tests")
    emu.add_argument("--scenario", default="cmffc-critical", help="scenario file or case name")
    _topic_options(emu)
    emu.add_argument("--duration", type=float, help="seconds to run (default: the scenario's)")
    emu.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for one command per state instead of keeping a real clock (tests)",
    )
    emu.add_argument(
        "--sensor",
        action="store_true",
        help="the wrench is the scenario's simulated raw sensor reading, in --sensor-frame",
    )
    emu.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the controller")
    emu.add_argument("--out", help="write the arm's log (CSV) into this directory")
    emu.add_argument("--cpu", type=int, help="run on this CPU core only (Linux)")
    emu.add_argument(
        "--realtime", action="store_true", help="SCHED_FIFO priority and locked memory"
    )
    emu.set_defaults(func=_cmd_emulate)

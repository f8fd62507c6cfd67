"""What every driver's subcommand shares.

The scenario at the interface's cycle, correction limits, force compensation, target
streams, real time, and the end-of-session report.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.drivers.journal import Journal, format_value
from cmffc.exceptions import ConfigError
from cmffc.outputs import staging
from cmffc.scenario import Built, Scenario, build, load
from cmffc.scenario.build import sensor_mount

__all__ = [
    "compensation",
    "correction_limits",
    "input_stage",
    "pin_cpu",
    "print_session",
    "realtime",
    "robot_address",
    "run_session",
    "scenario_at",
    "session_journal",
    "session_lines",
    "session_options",
    "target_stream",
    "warn_first_impact",
    "with_dt",
    "write_csv",
    "write_report",
    "write_session",
]


def scenario_at(text: str, cycle: float) -> Built:
    """A scenario file or shipped case, built with Δt = the interface's ``cycle`` [s]."""
    from cmffc.scenario import cases as paper

    if text in paper.SHIPPED:
        spec, folder = paper.scenario(text), Path.cwd()
    else:
        spec, folder = load(text)
    return build(with_dt(spec, cycle), folder)


def with_dt(spec: Scenario, dt: float) -> Scenario:
    """``spec`` with ``simulation.dt`` = ``dt`` [s]."""
    sim = spec.simulation.model_copy(update={"dt": dt})
    return spec.model_copy(update={"simulation": sim})


def correction_limits(args: argparse.Namespace, cycle: float):  # type: ignore[no-untyped-def]
    """The client's correction limits from ``--max-speed`` [m/s] and the rest, per ``cycle`` [s]."""
    from cmffc.drivers.cycle import CorrectionLimits

    return CorrectionLimits(
        per_cycle_mm=args.max_speed * cycle * 1000.0,
        per_cycle_deg=float(np.degrees(args.max_rotation_speed * cycle)),
        total_mm=args.max_correction_mm,
        total_deg=args.max_correction_deg,
    )


def write_csv(out: Path, name: str, columns: dict[str, np.ndarray]) -> None:
    """Write ``columns`` as the CSV file ``name`` in the folder ``out`` (staged, then moved)."""
    with staging(out) as tmp, (tmp / name).open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            writer.writerow([format_value(v) for v in row])


def pin_cpu(cpu: int | None) -> None:
    """``--cpu``: run this process on that core only (None: anywhere)."""
    if cpu is None:
        return
    import os

    try:
        os.sched_setaffinity(0, {cpu})
    except (OSError, AttributeError) as e:
        raise ConfigError(f"--cpu {cpu}: cannot run on that core ({e})") from e


def compensation(built: Any, cycle: float) -> Any:
    """The scenario's [sensor] input stage (tool weight, filter) for a real sensor's stream.

    The bias is not taken from the scenario: a real sensor is biased (tared) on the robot.
    """
    from cmffc.control.input_stage import Compensation
    from cmffc.world.sensor import ToolLoad

    spec = built.scenario.sensor
    if spec is None:
        return Compensation(None)
    tool = ToolLoad(spec.tool_mass, np.asarray(spec.tool_center_of_mass))
    return Compensation(
        tool if spec.gravity_compensation else None,
        None,
        spec.filter_cutoff,
        cycle,
        mount=sensor_mount(spec),
    )


def input_stage(built: Any, cycle: float, option: str = "--compensate") -> Any:
    """The scenario's [sensor] stage (tare, tool weight, filter) for a raw sensor's reading."""
    from cmffc.control.input_stage import InputStage

    spec = built.scenario.sensor
    if spec is None:
        raise ConfigError(
            f"{option} needs a [sensor] in the scenario (the tool's mass, "
            "centre of mass, filter and tare)"
        )
    return InputStage(compensation(built, cycle), spec.tare_samples)


def target_stream(text: str | None) -> Any:
    """The ``--targets`` stream: 'stdin' or 'udp:HOST:PORT'; None without the option."""
    from cmffc.drivers.targets import LineTargets, UdpTargets
    from cmffc.drivers.udp import parse_address

    if text is None:
        return None
    if text == "stdin":
        import sys

        return LineTargets(sys.stdin)
    if text.startswith("udp:"):
        return UdpTargets(parse_address(text[4:], "--targets udp:"))
    raise ConfigError(f"--targets {text!r}; use 'stdin' or 'udp:HOST:PORT'")


def session_lines(command: str, report: Any, args: argparse.Namespace) -> list[str]:
    """The end-of-session report every driver prints (counters, response times, targets)."""
    lines = [
        f"cmffc {command}: {report.stopped}",
        f"  {report.counters()}",
        f"  response time: {report.times.summary()}",
    ]
    if report.others:
        lines.append(
            f"cmffc {command}: warning: {report.others} datagrams came from other senders "
            f"than the robot ({', '.join(report.other_senders)}) and were not answered; give "
            "--robot HOST to name the robot on a shared network"
        )
    if args.targets:
        lines.append(
            f"  targets applied {report.targets_applied}, rejected {report.targets_rejected}"
            + (f" (last: {report.target_error})" if report.target_error else "")
        )
    if report.limited:
        lines.append(
            f"cmffc {command}: warning: {report.limited} corrections were clipped to the limits "
            f"(per cycle {args.max_speed:g} m/s, total {args.max_correction_mm:g} mm / "
            f"{args.max_correction_deg:g} deg): the robot did not follow the controller "
            "there; raise --max-speed or --max-correction-mm/-deg if the motion is meant"
        )
    k = min(report.cycles, report.t.size)
    known = np.flatnonzero(np.isfinite(report.stiffness_estimate[:k]))
    if known.size:  # an adaptive policy: what it found of the object, to tune with
        km, bm = report.stiffness_estimate[known[-1]], report.damping_estimate[known[-1]]
        lines.append(
            f"  object estimate (adaptive): Km {km:.4g} N/m, Bm {bm:.4g} N s/m; to tune "
            f"with it: [controller.object_model] stiffness = {km:.4g}, damping = {bm:.4g}"
        )
    return lines


def print_session(command: str, report: Any, args: argparse.Namespace) -> None:
    """Print the end-of-session report (`session_lines`)."""
    print("\n".join(session_lines(command, report, args)), flush=True)


def run_session(
    command: str,
    session: Any,
    args: argparse.Namespace,
    log: str,
    report: Callable[[], Any],
    seconds: float,
) -> Any:
    """Run a driver's ``session`` to its end, by itself or by a signal; returns its report.

    With ``--out`` the log ``log`` is journalled as the session goes
    (`session_journal`: a crash loses at most its last second). At the end: the
    end-of-session report is printed, and with ``--out`` the finished log replaces the
    journal and the report is written beside it as ``<log's stem>-report.txt``.

    Args:
        command: the subcommand's name in messages (``"egm"``).
        session: the transport (`cmffc.drivers.udp.UdpSession` or the UR client): it has
            a ``journal`` attribute and ``run()`` returns the `SessionReport`.
        args: the command line.
        log: the log's file name.
        report: the running session's report (see `session_journal`).
        seconds: the interface's cycle [s].
    """
    session.journal = journal = session_journal(args.out, log, report, seconds)
    try:
        done = session.run()
    finally:
        if journal is not None:
            journal.close()  # a crash keeps the rows so far
    lines = session_lines(command, done, args)
    print("\n".join(lines), flush=True)
    write_session(args.out, log, done)
    write_report(args.out, f"{Path(log).stem}-report.txt", lines)
    return done


def write_report(out: str | None, name: str, lines: list[str]) -> None:
    """An end-of-session report's ``lines`` as the text file ``name`` in ``out``, if given."""
    if not out:
        return
    with staging(Path(out)) as tmp:
        (tmp / name).write_text("\n".join(lines) + "\n")


#: The columns of a driver session's log (``rsi-client.csv``, ``egm-client.csv``, …):
#: ``actual_*`` is the tool point the robot reported (or its joints' model's) [m], base
#: frame, which ``cmffc removal`` reads with ``t`` and ``contact_force``.
SESSION_COLUMNS = (
    "t",
    "contact_force",
    "command_x",
    "status",
    "object_stiffness_estimate",
    "object_damping_estimate",
    "actual_x",
    "actual_y",
    "actual_z",
)


def _session_arrays(report: Any) -> tuple[np.ndarray, ...]:
    """The report's arrays behind `SESSION_COLUMNS`, in that order."""
    return (
        report.t,
        report.force,
        report.x_command,
        report.status,
        report.stiffness_estimate,
        report.damping_estimate,
        report.position[:, 0],
        report.position[:, 1],
        report.position[:, 2],
    )


def write_session(out: str | None, name: str, report: Any) -> None:
    """The session's log as ``name`` (CSV) in ``out``, if given (replacing its journal)."""
    if not out:
        return
    k = min(report.cycles, report.t.size)
    arrays = _session_arrays(report)
    write_csv(Path(out), name, {c: a[:k] for c, a in zip(SESSION_COLUMNS, arrays, strict=True)})


def session_journal(
    out: str | None, name: str, report: Callable[[], Any], seconds: float
) -> Journal | None:
    """The log ``name`` in ``out`` written as the session goes (None without ``--out``).

    Args:
        out: the ``--out`` folder, or None.
        name: the log's file name (what `write_session` writes at the end).
        report: the running session's `SessionReport` (read at each write: a session
            starts a new one), or None before it has one.
        seconds: the interface's cycle [s] (the journal is flushed every second).
    """
    if not out:
        return None

    def count() -> int:
        now = report()
        return 0 if now is None else min(now.cycles, now.t.size)

    def row(k: int) -> tuple[object, ...]:
        return tuple(a[k] for a in _session_arrays(report()))

    return Journal(Path(out) / name, SESSION_COLUMNS, seconds, count, row)


def _trace(report: Any, name: str) -> Any:
    from cmffc.analysis.recording import Trace

    k = min(report.cycles, report.t.size)
    return Trace(
        name,
        report.t[:k],
        report.q[:k],
        report.force[:k],
        report.position[:k],
        report.command_position[:k],
        report.desired_force[:k],
        report.damping[:k],
        report.mode[:k],
    )


def write_recording(
    path: str | None, built: Any, report: Any, name: str, mcap: str | None = None
) -> None:
    """The session as a rerun recording at ``path`` (``--rerun``) and as MCAP at ``mcap``."""
    if path:
        from cmffc.analysis.recording import record_trace

        print(f"wrote {record_trace(_trace(report, name), built.robot, built.plane, path)}")
    if mcap:
        from cmffc.analysis.mcap_log import write_trace_mcap

        k = min(report.cycles, report.t.size)
        written = write_trace_mcap(
            _trace(report, name),
            built.robot,
            mcap,
            built.plane.surface_normal,
            report.command_position[:k],
            report.status[:k],
        )
        print(f"wrote {written}")


def warn_first_impact(built: Any, command: str) -> None:
    """Before a session: say when the first impact may exceed the guard's force limit."""
    impact = built.first_impact()
    if impact is not None and impact.warning():
        print(f"cmffc {command}: warning: {impact.warning()}", flush=True)


def realtime(args: argparse.Namespace, command: str) -> None:
    """``--realtime``: SCHED_FIFO, affinity, locked memory; prints what the OS refused."""
    if not args.realtime:
        pin_cpu(args.cpu)
        return
    from cmffc.drivers.realtime import enter_realtime

    for warning in enter_realtime(args.cpu):
        print(f"cmffc {command}: warning: {warning}", flush=True)


#: The default ``--spin``, as a fraction of the cycle (measured: docs' Benchmarks page).
SPIN_FRACTION = 0.6


def spin_seconds(args: argparse.Namespace, cycle: float) -> float:
    """``--spin MS`` in seconds (default `SPIN_FRACTION` of ``cycle`` [s]), finite and >= 0.

    Measured in 2-minute soaks at a 4-ms EGM cycle with ``--realtime`` (docs' Benchmarks
    page): polling the last 1 ms gave a p99.9 response of 1.33 ms, the last 2.5 ms 0.98
    ms; polling the whole cycle was worse than both, 356 late answers per 10,000, since
    the kernel's real-time throttling stops a SCHED_FIFO process that never sleeps for 50
    ms in every second (``sched_rt_runtime_us`` 950000 of 1000000). It warns then.
    """
    if args.spin is None:
        return SPIN_FRACTION * cycle
    if not (math.isfinite(args.spin) and args.spin >= 0.0):
        raise ConfigError(f"--spin {args.spin:g} ms; give a finite time >= 0 [ms]")
    spin = float(args.spin) * 1e-3
    if args.realtime and spin >= 0.75 * cycle:
        print(
            f"cmffc: warning: --spin {args.spin:g} ms with --realtime at a {cycle * 1e3:g}-ms "
            "cycle leaves the process almost no sleep: the kernel's real-time throttling "
            "then stops it for tens of ms a second; keep --spin well below the cycle",
            flush=True,
        )
    return spin


def session_settings(
    args: argparse.Namespace, cycle: float, mode: str, *, polling: bool = True, **more: Any
) -> Any:
    """A driver session's `CycleSettings` from its command line's limits and waits.

    ``polling``: take ``--spin`` (the driver commands have it; identify-latency keeps the
    settings' default). ``more``: other `CycleSettings` fields.
    """
    from cmffc.drivers.cycle import CycleSettings

    if polling:  # in lock-step the robot waits for each answer: nothing to be early for,
        # and a client that polls only takes the core its peer needs (tests run in pairs)
        spin = spin_seconds(args, cycle)
        more["spin"] = 0.0 if args.lockstep else spin
    return CycleSettings(
        cycle,
        mode,
        correction_limits(args, cycle),
        wait_first=args.wait,
        stop_after=args.stop_after,
        lockstep=args.lockstep,
        **more,
    )


def robot_address(args: argparse.Namespace) -> tuple[str, int | None] | None:
    """``--robot HOST[:PORT]``, resolved (None without it)."""
    from cmffc.drivers.udp import parse_robot_address

    return parse_robot_address(args.robot)


def session_options(p: argparse.ArgumentParser) -> None:
    """The options every driver session takes (robot address, real time, waits, limits)."""
    p.add_argument(
        "--robot",
        metavar="HOST[:PORT]",
        help="the robot controller's address: datagrams from any other are counted and "
        "never answered (default: the first sender of a well-formed packet; give it on a "
        "shared network)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="SCHED_FIFO priority, one CPU core (--cpu) and locked memory where the OS "
        "permits (warns where it does not)",
    )
    p.add_argument(
        "--spin",
        type=float,
        default=None,
        metavar="MS",
        help="poll the socket for the last MS ms before a packet is due instead of sleeping "
        "in the kernel (default: 60 %% of the cycle; a process that slept answers slower "
        "than a running one, and with --realtime one that never sleeps is stopped by the "
        "kernel's real-time throttling)",
    )
    p.add_argument(
        "--rerun",
        metavar="FILE.rrd",
        help="also write the session as a 3-D recording (cmffc[viz]; open with rerun FILE)",
    )
    p.add_argument(
        "--mcap",
        metavar="FILE.mcap",
        help="also write the session as ROS 2 messages in MCAP (cmffc[mcap]; foxglove, rosbag2)",
    )
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the robot")
    p.add_argument(
        "--stop-after",
        type=float,
        default=1.0,
        help="seconds without a packet that end the session",
    )

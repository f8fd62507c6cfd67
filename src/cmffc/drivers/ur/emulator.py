r"""A Universal Robots controller on the other end of RTDE, for tests and first trials.

It plays the UR controller as far as cmffc's driver and ur-rtde's receive and IO
interfaces use it:

- **RTDE** (TCP 30004, protocol version 2, `cmffc.drivers.ur.rtde`): protocol version,
  controller version (e-Series 5.x at 500 Hz, CB3 3.x at 125 Hz: clients choose their
  rate from it), output and input recipes (``NOT_FOUND`` for an unknown name, ``IN_USE``
  for an input another client holds; empty names ignored), start and pause, data packages
  at the recipe's frequency (a divisor of the controller's), text messages. Every
  connection is served on its own thread.
- **The script ports** (30001-30003) take URScript. The program cmffc ships
  (``cmffc/drivers/ur/data/cmffc_servo.script``) is recognised and run as its lines say:
  its watchdog (``rtde_set_watchdog`` on the counter register, "STOP"), its wait for the
  first command, ``servol`` to the pose in the input registers each cycle, and its end
  when the counter is -1. Any other script is reported and not run.
- **The dashboard** (29999): the replies a client reads to learn the robot's state
  (``robotmode``, ``programState``, ``running``, ``safetystatus``, ``is in remote
  control``, ``PolyscopeVersion``), ``stop`` and ``quit``.
- **The robot**: the scenario's arm (Pinocchio dynamics) under its position servo and the
  object, stepped every cycle. ``timestamp`` is the controller's clock [s] since it
  booted, advancing one cycle per package. ``actual_TCP_force`` is the contact wrench on
  the tool in the base frame at the tool point, payload compensated as the RTDE guide
  defines it; with a simulated sensor (``--sensor``) ``ft_raw_wrench`` carries the raw
  reading (sensor frame, tool weight and bias in it).

**servol.** The program's ``servol(pose, 0, 0, t, lookahead_time, gain)`` hands the pose to
the scenario's servo at once: the emulated robot's servo is the scenario's (as in
`cmffc.sim.loop.simulate()`), and its lookahead and gain are recorded, not modelled. A
real UR's servol smooths the target over the lookahead time (0.03-0.2 s), which adds lag to
the force loop: model it with the scenario's ``simulation.command_delay`` (the docs' UR
page), which the emulator applies as every emulator does.

**Which answer counts.** A real controller reads the input registers when its program
reads them. Each cycle the emulator sends its data packages, then waits until ``window``
of the cycle has passed since they left for an input package from the client that holds
the program's counter register; without one the cycle is late and the program servoes to
the registers' last values. An input package is judged by when the kernel received it
(``SO_TIMESTAMPNS`` on the RTDE socket), not by when the emulator's own RTDE thread got
round to it: a real controller's network stack is not a Python thread. The emulator
waits ``grace`` of the cycle longer for that thread; a package that arrived in the
window but was handed over after it counts as on time, and is counted apart
(``seen_late``), as the emulator's delay. One that arrived after the window waits for the
next cycle. In lock-step mode it waits for each input package instead; one with the
counter still 0 answers a package from before the program ran and does not count.
"""

from __future__ import annotations

import contextlib
import math
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from cmffc.control.types import Command, Diagnostics, Output, Sample
from cmffc.drivers.cycle import CorrectionLimits, apply_correction, correction_between
from cmffc.drivers.emulation import RawSensor, log_columns, pose_reference
from cmffc.drivers.journal import LoopJournal
from cmffc.drivers.udp import arrival_time, timestamped, wait_until
from cmffc.drivers.ur import rtde
from cmffc.drivers.ur.program import (
    ROBOT_MODE_RUNNING,
    RUNTIME_PLAYING,
    RUNTIME_STOPPED,
    SAFETY_MODE_NORMAL,
    Program,
)
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import prepare as prepare_kernels
from cmffc.model.robot import Robot
from cmffc.model.spatial import CartesianReference, CommandDifferences
from cmffc.sim.loop import Settings, StopLoop, run_loop
from cmffc.sim.plant import ServoedArm
from cmffc.sim.results import SimulationResult
from cmffc.sim.servo import ResolvedAcceleration
from cmffc.stopping import STOP
from cmffc.world.sensor import SimulatedSensor
from cmffc.world.surfaces import Surface

__all__ = ["UrEmulator", "UrEmulatorReport", "UrEmulatorSettings", "controller_version"]

DASHBOARD_PORT, SCRIPT_PORTS = 29999, (30001, 30002, 30003)


def controller_version(frequency: float) -> tuple[int, int, int, int]:
    """The controller version a robot of ``frequency`` [Hz] reports (e-Series or CB3)."""
    return (5, 15, 0, 0) if frequency == 500 else (3, 15, 8, 0)


@dataclass(frozen=True)
class UrEmulatorSettings:
    """How the emulated controller behaves.

    Attributes:
        frequency: the controller's RTDE frequency [Hz]: 500 (e-Series) or 125 (CB3).
        limits: the robot's limits on the servo target's offset from the start pose and on
            its change per cycle.
        duration: how long the program servoes [s] before the emulator ends the session.
        host: the address the servers listen on.
        rtde_port: the RTDE port (30004 on a real robot; clients such as ur-rtde assume it).
        window: fraction of the cycle the controller waits for the client's inputs.
        grace: the further fraction of the cycle the emulator waits for its own RTDE
            thread to hand over an input package that the kernel received within the
            window (see "Which answer counts" in the module doc).
        servo_period: period of the robot's own servo [s].
        lockstep: wait for each input package (up to ``lockstep_wait`` [s]) instead of
            keeping a real clock (functional tests that must not depend on the load).
        lockstep_wait: longest wait for an input package in lock-step mode [s].
        wait_program: how long to stream the idle robot, waiting for the program [s].
        command_delay: how long a target takes to reach the servo [s] (the scenario's
            ``simulation.command_delay``; servol's lookahead is modelled by it).
        sensor_delay: how old the force in a package is [s] (``sensor.delay``).
        boot_time: the controller's ``timestamp`` at the first package [s].
    """

    frequency: float
    limits: CorrectionLimits
    duration: float
    host: str = "127.0.0.1"
    rtde_port: int = rtde.PORT
    window: float = 0.6
    grace: float = 0.3
    servo_period: float = 0.001
    lockstep: bool = False
    lockstep_wait: float = 30.0
    wait_program: float = 30.0
    command_delay: float = 0.0
    sensor_delay: float = 0.0
    boot_time: float = 1234.5

    @property
    def cycle(self) -> float:
        """The controller's cycle [s]."""
        return 1.0 / self.frequency


@dataclass
class UrEmulatorReport:
    """What happened in an emulated session (times [s], forces [N], positions [m])."""

    cycles: int = 0
    late: int = 0
    #: answers on time by their kernel arrival that the emulator's own RTDE thread handed
    #: over after the window: the emulator's delay, not the client's (counted apart)
    seen_late: int = 0
    limited: int = 0
    overruns: int = 0
    connections: int = 0
    refused_recipes: int = 0
    scripts_ignored: int = 0
    stopped: str = ""
    program: Program | None = None
    #: cycles the program waited for its first command (the log starts after them)
    waited: int = 0
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    answered: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    #: the servo target the program applied each cycle [m], (cycles, 3)
    target: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    #: the columns of the emulator's log (``ur-emulator.csv``)
    COLUMNS = ("t", "contact_force", "actual_x", "target_x", "target_y", "target_z", "answered")

    def columns(self) -> dict[str, np.ndarray]:
        """The log as `COLUMNS`: s, N, m, m, m, m, 1.0 where the client answered in time."""
        arrays = (self.t, self.force, self.position[:, 0], *self.target.T, self.answered)
        return log_columns(self.COLUMNS, arrays, self.cycles)


def rotvec_pose(values: Any) -> np.ndarray:
    """A UR pose (x, y, z [m], rotation vector [rad]) as a 4x4 pose."""
    pose = np.eye(4)
    pose[:3, 3] = values[:3]
    pose[:3, :3] = pin.exp3(np.asarray(values[3:6], dtype=float))
    return pose


def pose_rotvec(pose: np.ndarray) -> list[float]:
    """A 4x4 pose as UR's (x, y, z [m], rotation vector [rad])."""
    return [*pose[:3, 3].tolist(), *pin.log3(pose[:3, :3]).tolist()]


class _RawSensor(RawSensor):
    """The raw reading as the loop's, keeping the true wrench for ``actual_TCP_force``."""

    last_true: np.ndarray = np.zeros(6)

    def read(self, t: float, wrench: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """What the sensor reads of ``wrench`` at ``pose``; the true wrench is kept."""
        self.last_true = np.asarray(wrench, dtype=float).copy()
        return super().read(t, wrench, pose)


def kernel_arrival(ancillary: list[tuple[int, int, bytes]]) -> float:
    """When the kernel received a read's bytes, on the `time.perf_counter` clock [s].

    From the ``SO_TIMESTAMPNS`` ancillary data of a ``recvmsg`` on a socket that asked
    for it (`cmffc.drivers.udp.timestamped`; Linux gives it for TCP too); the time of the
    call where there is none.
    """
    wall = arrival_time(ancillary)
    if wall is None:
        return time.perf_counter()
    # the wall clock first: a pause between the two readings makes the arrival later,
    # never earlier than it was
    since = time.time() - wall
    now = time.perf_counter()
    return min(now, now - since)


class _Connection:
    """One RTDE client: its recipes, whether it started, its writes."""

    def __init__(self, sock: socket.socket, address: tuple[str, int], number: int) -> None:
        self.sock, self.address, self.number = sock, address, number
        self.lock = threading.Lock()
        self.outputs: list[tuple[rtde.Recipe, int]] = []  # recipe, send every n cycles
        self.inputs: dict[int, rtde.Recipe] = {}
        self.started = False
        self.closed = False
        self.version = 1

    def send(self, data: bytes) -> None:
        """Write ``data``; a client gone is closed, never an error of the controller."""
        if self.closed:
            return
        try:
            with self.lock:
                self.sock.sendall(data)
        except OSError:
            self.closed = True


class _Controller:
    """The controller's shared state: RTDE connections, input registers, the program."""

    def __init__(self, emulator: UrEmulator, report: UrEmulatorReport) -> None:
        self.emulator, self.report = emulator, report
        self.lock = threading.Condition()
        self.connections: list[_Connection] = []
        self.values: dict[str, Any] = {name: 0 for name in rtde.INPUTS}
        self.owners: dict[str, int] = {}
        self.program: Program | None = None
        self.program_stopped = ""
        #: input packages that carried the program's counter register, in all
        self.updates = 0
        self.last_update = time.perf_counter()
        #: when the kernel received the newest of them (perf_counter s)
        self.arrival = self.last_update
        self.outputs: dict[str, Any] = {}
        self.closing = False
        self.sockets: list[socket.socket] = []

    # ------------------------------------------------------------ servers
    def listen(self, port: int, serve: Any) -> None:
        """Accept connections on ``port`` and serve each on a thread of its own."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        host = self.emulator.settings.host
        try:
            sock.bind((host, port))
        except OSError as e:
            sock.close()
            raise ConfigError(f"cannot listen on {host}:{port} ({e})") from e
        sock.listen(8)
        sock.settimeout(0.2)
        self.sockets.append(sock)

        def accept() -> None:
            while not self.closing:
                try:
                    client, address = sock.accept()
                except TimeoutError:
                    continue
                except OSError:
                    return
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                threading.Thread(target=serve, args=(client, address), daemon=True).start()

        threading.Thread(target=accept, daemon=True, name=f"ur:{port}").start()

    def close(self) -> None:
        """Stop serving: close the listening sockets and every connection."""
        self.closing = True
        for sock in self.sockets:
            sock.close()
        for c in self.connections:
            c.closed = True
            with contextlib.suppress(OSError):
                c.sock.shutdown(socket.SHUT_RDWR)
            c.sock.close()

    def serve_rtde(self, sock: socket.socket, address: tuple[str, int]) -> None:
        """One RTDE client until it goes."""
        with self.lock:
            connection = _Connection(sock, address, len(self.connections) + 1)
            self.connections.append(connection)
            self.report.connections += 1
        stream = rtde.Stream()
        sock.settimeout(0.5)
        timestamped(sock)  # the kernel's arrival time of each read (Linux)
        try:
            while not self.closing and not connection.closed:
                try:
                    data, ancillary, _, _ = sock.recvmsg(65536, 64)
                except TimeoutError:
                    continue
                if not data:
                    break
                arrival = kernel_arrival(ancillary)
                for package in stream.feed(data):
                    self._handle(connection, package, arrival)
        except (OSError, rtde.RtdeError):
            pass
        finally:
            connection.closed = True
            with self.lock:
                for name in [n for n, owner in self.owners.items() if owner == connection.number]:
                    del self.owners[name]
                self.lock.notify_all()

    def _handle(self, c: _Connection, package: rtde.Package, arrival: float) -> None:
        kind, payload = package.kind, package.payload
        st = self.emulator.settings
        if kind == rtde.REQUEST_PROTOCOL_VERSION:
            version = int.from_bytes(payload[:2], "big") if len(payload) >= 2 else 0
            accepted = version in (1, 2)
            if accepted:
                c.version = version
            c.send(rtde.encode(kind, bytes([accepted])))
        elif kind == rtde.GET_URCONTROL_VERSION:
            c.send(
                rtde.encode(
                    kind, b"".join(v.to_bytes(4, "big") for v in controller_version(st.frequency))
                )
            )
        elif kind == rtde.SETUP_OUTPUTS:
            self._setup_outputs(c, payload)
        elif kind == rtde.SETUP_INPUTS:
            self._setup_inputs(c, payload)
        elif kind == rtde.START:
            c.started = bool(c.outputs or c.inputs)
            c.send(rtde.encode(kind, bytes([c.started])))
        elif kind == rtde.PAUSE:
            c.started = False
            c.send(rtde.encode(kind, b"\x01"))
        elif kind == rtde.DATA_PACKAGE:
            self._take_inputs(c, payload, arrival)
        elif kind == rtde.TEXT_MESSAGE:
            pass  # a client's log line: a real controller shows it in its log
        else:
            c.send(rtde.text_message(f"unknown package type {kind}", "RTDE", rtde.ERROR))

    def _setup_outputs(self, c: _Connection, payload: bytes) -> None:
        st = self.emulator.settings
        if c.version >= 2:
            if len(payload) < 8:
                raise rtde.RtdeError("a setup outputs package without its frequency")
            frequency = float(np.frombuffer(payload[:8], dtype=">f8")[0])
            names = rtde.split_names(payload[8:])
        else:
            frequency, names = st.frequency, rtde.split_names(payload)
        types = [rtde.OUTPUTS.get(n, "NOT_FOUND") for n in names]
        every = st.frequency / frequency if frequency > 0 else math.inf
        ok = (
            bool(names)
            and "NOT_FOUND" not in types
            and every >= 1
            and abs(every - round(every)) < 1e-9
        )
        if ok:
            recipe = rtde.Recipe(len(c.outputs) + len(c.inputs) + 1, tuple(names), tuple(types))
            c.outputs.append((recipe, round(every)))
            c.send(rtde.encode(rtde.SETUP_OUTPUTS, bytes([recipe.id]) + rtde.join(types)))
        else:
            self.report.refused_recipes += 1
            c.send(rtde.encode(rtde.SETUP_OUTPUTS, b"\x00" + rtde.join(types)))

    def _setup_inputs(self, c: _Connection, payload: bytes) -> None:
        names = rtde.split_names(payload)
        with self.lock:
            types = []
            for n in names:
                owner = self.owners.get(n)
                if n not in rtde.INPUTS:
                    types.append("NOT_FOUND")
                elif owner is not None and owner != c.number:
                    types.append("IN_USE")
                else:
                    types.append(rtde.INPUTS[n])
            ok = bool(names) and not {"NOT_FOUND", "IN_USE"} & set(types)
            if ok:
                for n in names:
                    self.owners[n] = c.number
        if ok:
            recipe = rtde.Recipe(len(c.outputs) + len(c.inputs) + 1, tuple(names), tuple(types))
            c.inputs[recipe.id] = recipe
            c.send(rtde.encode(rtde.SETUP_INPUTS, bytes([recipe.id]) + rtde.join(types)))
        else:
            self.report.refused_recipes += 1
            c.send(rtde.encode(rtde.SETUP_INPUTS, b"\x00" + rtde.join(types)))

    def _take_inputs(self, c: _Connection, payload: bytes, arrival: float) -> None:
        recipe = c.inputs.get(payload[0]) if payload else None
        if recipe is None or not c.started:
            c.send(
                rtde.text_message("a data package of no started input recipe", "RTDE", rtde.WARNING)
            )
            return
        values = recipe.unpack(payload)
        with self.lock:
            self.values.update(values)
            program = self.program
            if program is not None and f"input_int_register_{program.base}" in values:
                self.updates += 1
                self.last_update = time.perf_counter()
                self.arrival = arrival
                self.lock.notify_all()

    def serve_script(self, sock: socket.socket, address: tuple[str, int]) -> None:
        """A script port: run cmffc's servo program when it arrives whole."""
        del address
        text = ""
        sock.settimeout(0.5)
        try:
            while not self.closing:
                try:
                    data = sock.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    break
                text += data.decode("utf-8", "replace")
                if re.search(r"^end\s*$", text, re.MULTILINE) or "def " not in text:
                    program = Program.parse(text)
                    with self.lock:
                        if program is None:
                            self.report.scripts_ignored += 1
                        elif self.program is None:
                            self.program = program
                            self.last_update = time.perf_counter()
                            self.lock.notify_all()
                    text = ""
        except (OSError, ConfigError) as e:
            with self.lock:
                self.program_stopped = str(e)
                self.lock.notify_all()
        finally:
            sock.close()

    def serve_dashboard(self, sock: socket.socket, address: tuple[str, int]) -> None:
        """The dashboard server's replies, a line for a line."""
        del address
        sock.settimeout(0.5)
        try:
            sock.sendall(b"Connected: Universal Robots Dashboard Server\n")
            buffer = b""
            while not self.closing:
                try:
                    data = sock.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    break
                buffer += data
                while b"\n" in buffer:
                    line, buffer = buffer.split(b"\n", 1)
                    reply = self._dashboard(line.decode("utf-8", "replace").strip())
                    sock.sendall(reply.encode() + b"\n")
                    if reply == "Disconnected":
                        return
        except OSError:
            pass
        finally:
            sock.close()

    def _dashboard(self, command: str) -> str:
        running = self.program is not None and not self.program_stopped
        version = controller_version(self.emulator.settings.frequency)
        replies = {
            "robotmode": "Robotmode: RUNNING",
            "programState": "PLAYING cmffc_servo" if running else "STOPPED <unnamed>",
            "running": f"Program running: {'true' if running else 'false'}",
            "safetystatus": "Safetystatus: NORMAL",
            "safetymode": "Safetymode: NORMAL",
            "is in remote control": "true",
            "PolyscopeVersion": "URSoftware {}.{}.{}".format(*version[:3]),
            "quit": "Disconnected",
        }
        if command == "stop":
            with self.lock:
                self.program_stopped = self.program_stopped or "stopped from the dashboard"
                self.lock.notify_all()
            return "Stopped"
        return replies.get(command, f"could not understand: '{command}'")

    # ------------------------------------------------------------ each cycle
    def publish(self, k: int, values: dict[str, Any]) -> None:
        """Send this cycle's data package of every started output recipe."""
        for c in list(self.connections):
            if not c.started or c.closed:
                continue
            for recipe, every in c.outputs:
                if k % every == 0:
                    c.send(recipe.pack(values))


class UrEmulator:
    """The UR controller's side of RTDE; see the module doc.

    Args:
        robot: the arm.
        plane: the object.
        servo: the robot's own servo (resolved acceleration: servol servoes poses).
        q0: the start pose [rad] (where the robot is when the session starts).
        settings: frequency, limits, duration, ports.
        sensor: a simulated F/T sensor: ``ft_raw_wrench`` then carries its raw reading;
            None: ``ft_raw_wrench`` is the contact wrench in the tool frame.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        servo: ResolvedAcceleration,
        q0: np.ndarray,
        settings: UrEmulatorSettings,
        sensor: SimulatedSensor | None = None,
    ) -> None:
        if settings.frequency not in (500, 125):
            raise ConfigError(
                f"--frequency {settings.frequency:g} Hz; a UR controller runs RTDE at 500 "
                "(e-Series) or 125 (CB3)"
            )
        if not isinstance(servo, ResolvedAcceleration):
            raise ConfigError(
                f"servol needs a ResolvedAcceleration servo, not {type(servo).__name__} "
                "(scenario servo.type; controller.type cmffc)"
            )
        self.robot, self.plane, self.servo = robot, plane, servo
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.settings, self.sensor = settings, sensor
        self.ticks = max(1, round(settings.cycle / settings.servo_period))
        self.ready = threading.Event()
        self.controller: _Controller | None = None

    def run(self, log_to: Path | None = None) -> UrEmulatorReport:
        """Serve until the program has servoed for the duration, it stops, or a signal.

        Args:
            log_to: a CSV file to journal the log into as the run goes, from the
                program's first servo cycle (`cmffc.drivers.journal`; the report's
                `UrEmulatorReport.columns`).
        """
        st = self.settings
        report = UrEmulatorReport()
        prepare_kernels()  # before a client can connect: a cold cache compiles for seconds
        controller = self.controller = _Controller(self, report)
        journal: LoopJournal | None = None
        try:
            controller.listen(st.rtde_port, controller.serve_rtde)
            for port in SCRIPT_PORTS:
                controller.listen(port if st.rtde_port == rtde.PORT else 0, controller.serve_script)
            if st.rtde_port == rtde.PORT:
                controller.listen(DASHBOARD_PORT, controller.serve_dashboard)
            self.ready.set()
            session = _Session(self, controller, report)
            if not session.idle_until_program():
                return report
            period = st.cycle / self.ticks
            arm = ServoedArm(
                self.robot,
                self.plane,
                self.q0,
                st.cycle,
                self.servo,
                self.ticks,
                local_force=True,
                command_delay=round(st.command_delay / period),
                sensor_delay=round(st.sensor_delay / period),
            )
            longest = st.duration + st.wait_program + st.lockstep_wait
            settings = Settings(longest, st.cycle, self.ticks)
            raw = session.raw = None if self.sensor is None else _RawSensor(self.sensor)

            def row(log: SimulationResult, k: int) -> tuple[float, ...] | None:
                first = session.first_servo
                if first is None or k < first:
                    return None  # the wait for the first command is not logged
                return (log.t[k] - log.t[first], log.contact_force[k], log.position[k, 0],
                        *session.targets[k], float(session.answered[k]))  # fmt: skip

            if log_to is not None:
                journal = LoopJournal(log_to, report.COLUMNS, row, st.cycle)
            log = run_loop(
                arm,
                session,
                settings,
                self.plane.normal,
                name="emulated UR robot",
                sensor=raw,
                after_sample=session.after_sample,
                on_sample=journal,
            )
        finally:
            controller.close()
            if journal is not None:
                journal.close()
        first = session.first_servo if session.first_servo is not None else len(log.t)
        cycles = len(log.t) - first
        report.waited = first
        report.cycles = cycles
        report.t = log.t[first:] - (log.t[first] if cycles else 0.0)
        report.position, report.force = log.position[first:], log.contact_force[first:]
        report.answered = session.answered[first : first + cycles]
        report.target = session.targets[first : first + cycles]
        report.stopped = str(log.meta.get("stopped", "the run ended"))
        return report


class _Session:
    """The program on the emulated controller, as the closed loop's controller."""

    output: Output = "cartesian"

    def __init__(
        self, emulator: UrEmulator, controller: _Controller, report: UrEmulatorReport
    ) -> None:
        self.emulator, self.controller, self.report = emulator, controller, report
        st, e = emulator.settings, emulator
        self.start = e.robot.pose(e.q0)
        self.offset = np.zeros(6)
        self.differences = CommandDifferences(st.cycle, self.start[:3, 3], self.start[:3, :3])
        samples = round((st.duration + st.wait_program + st.lockstep_wait) / st.cycle) + 2
        self.answered = np.zeros(samples, dtype=bool)
        self.targets = np.full((samples, 3), np.nan)
        self.k = 0
        self.first_servo: int | None = None
        self.seen = 0
        self.next_time = time.perf_counter()
        self.stopped = ""
        self.timestamp = st.boot_time
        self.target_pose = self.start.copy()
        self.raw: _RawSensor | None = None
        self.misses = 0  # cycles in a row without the client's inputs
        self.base = self._static_outputs()

    def _static_outputs(self) -> dict[str, Any]:
        """The outputs that do not change in a session (the rest are set each cycle)."""
        values: dict[str, Any] = {name: 0 for name in rtde.OUTPUTS}
        values.update({f"output_double_register_{i}": 0.0 for i in range(48)})
        values.update(
            target_qdd=[0.0] * 6,
            target_TCP_speed=[0.0] * 6,
            joint_mode=[253] * 6,  # JOINT_RUNNING_MODE
            robot_mode=ROBOT_MODE_RUNNING,
            safety_mode=SAFETY_MODE_NORMAL,
            safety_status=SAFETY_MODE_NORMAL,
            safety_status_bits=0b1,
            speed_scaling=1.0,
            target_speed_fraction=1.0,
            actual_execution_time=0.0,
            payload=0.0,
            payload_cog=[0.0, 0.0, 0.0],
        )
        return values

    def idle_until_program(self) -> bool:
        """Stream the robot at rest until the program arrives; False if it never does."""
        st, c = self.emulator.settings, self.controller
        e = self.emulator
        state = e.robot.state(e.q0, np.zeros(e.robot.n))
        k = 0
        give_up = time.perf_counter() + st.wait_program
        self.next_time = time.perf_counter()
        while True:
            with c.lock:
                program, problem = c.program, c.program_stopped
            if problem:
                self.report.stopped = problem
                return False
            if program is not None:
                self.report.program = program
                return True
            if time.perf_counter() > give_up:
                self.report.stopped = f"no cmffc_servo program arrived in {st.wait_program:g} s"
                return False
            if STOP.requested:
                self.report.stopped = f"{STOP.reason()} before the program arrived"
                return False
            c.publish(
                k, self._outputs(state.q, state.qd, state.pose, np.zeros(6), None, RUNTIME_STOPPED)
            )
            k += 1
            self.timestamp += st.cycle
            self.next_time += st.cycle
            if wait_until(self.next_time):
                self.next_time = time.perf_counter()

    def _outputs(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pose: np.ndarray,
        wrench: np.ndarray,
        raw: np.ndarray | None,
        runtime: int,
    ) -> dict[str, Any]:
        """Every output variable's value this cycle."""
        e = self.emulator
        state = e.robot.state(q, qd)
        tcp = pose_rotvec(pose)
        target = pose_rotvec(self.target_pose)
        tool_wrench = np.concatenate([pose[:3, :3].T @ wrench[:3], pose[:3, :3].T @ wrench[3:]])
        values = self.base
        with self.controller.lock:
            values.update(self.controller.values)  # the inputs read back as outputs
        program = self.controller.program
        values.update(
            timestamp=self.timestamp,
            target_q=q.tolist(),
            target_qd=qd.tolist(),
            actual_q=q.tolist(),
            actual_qd=qd.tolist(),
            target_TCP_pose=target,
            actual_TCP_pose=tcp,
            actual_TCP_speed=state.velocity.tolist(),
            actual_TCP_force=wrench.tolist(),
            ft_raw_wrench=(tool_wrench if raw is None else raw).tolist(),
            runtime_state=runtime,
            robot_status_bits=0b1 | (0b10 if runtime == RUNTIME_PLAYING else 0),
        )
        if program is not None:
            values[f"output_int_register_{program.base}"] = 1 if self.first_servo is not None else 0
        return values

    def reset(self, sample: Sample) -> None:
        """The program starts with the first cycle."""
        del sample
        self.next_time = time.perf_counter()
        with self.controller.lock:
            self.seen = self.controller.updates

    def diagnostics(self) -> Diagnostics:
        """Nothing the loop reports (the session counts into the report)."""
        return Diagnostics()

    def step(self, sample: Sample) -> Command:
        """Publish this cycle's state, take the client's inputs, and servo to them."""
        e, c, report, k = self.emulator, self.controller, self.report, self.k
        st = e.settings
        pose = e.robot.pose(sample.q)
        reading = sample.wrench if sample.wrench is not None else np.zeros(6)
        if self.raw is None:  # the loop's reading is the contact wrench itself
            wrench, raw = reading, None
        else:  # the raw reading, and the wrench the controller's payload model leaves
            wrench, raw = self.raw.last_true, reading
        c.publish(k, self._outputs(sample.q, sample.qd, pose, wrench, raw, RUNTIME_PLAYING))
        sent = time.perf_counter()
        program = c.program
        assert program is not None  # the loop runs once it has arrived
        counter = f"input_int_register_{program.base}"
        wait = st.lockstep_wait if st.lockstep else st.window * st.cycle
        deadline = max(self.next_time, sent) + wait
        grace = 0.0 if st.lockstep else st.grace * st.cycle
        with c.lock:
            while not c.program_stopped:
                if c.updates != self.seen:
                    if not (st.lockstep and int(c.values[counter]) == 0):
                        break
                    # in lock-step, an answer with the counter still 0 answers a package
                    # from before the program ran (the client reads those it missed while
                    # it sent the program, and answers the newest): taken as this cycle's
                    # answer, it would pair every later answer with the package before
                    self.seen = c.updates
                remaining = deadline + grace - time.perf_counter()
                if remaining <= 0 or STOP.requested:
                    break
                c.lock.wait(min(remaining, 0.1))  # a lock-step wait may be long: a signal ends it
            # judged by the kernel's arrival time: one that came after the window waits
            # for the next cycle, as a real controller's would
            fresh = c.updates != self.seen and c.arrival <= deadline
            if fresh:
                self.seen = c.updates
                report.seen_late += c.last_update > deadline
            values = dict(c.values)
            stopped = c.program_stopped
        if STOP.requested and not fresh:  # Ctrl-C or SIGTERM in the wait: end before it
            raise StopLoop(STOP.reason())
        # the watchdog counts the controller's own cycles (in lock-step, its virtual clock)
        self.misses = 0 if fresh else self.misses + 1
        if stopped:
            self.stopped = stopped
        elif self.misses * st.cycle > 1.0 / program.watchdog_hz:
            self.stopped = (
                f"RTDE watchdog: {counter} not updated for {self.misses * st.cycle:.3g} s "
                f"(rtde_set_watchdog {program.watchdog_hz:g} Hz, STOP); the program stops"
            )
        value = int(values[counter])
        if self.first_servo is None and value != 0:
            self.first_servo = k
        if self.first_servo is not None:
            if fresh:
                self.answered[k] = True
            else:
                report.late += 1
            if value < 0:
                self.stopped = self.stopped or f"the program ended: the client set {counter} to -1"
            elif fresh:
                registers = [
                    float(values[f"input_double_register_{program.base + i}"]) for i in range(6)
                ]
                report.limited += self._target(rotvec_pose(registers))
            self.targets[k] = self.target_pose[:3, 3]
        self.k = k + 1
        self.timestamp += st.cycle
        reference = self._reference()
        none, ones = np.zeros(6), np.ones(6)
        return Command("approach", none, ones, pose[:3, 3], cartesian=reference)

    def _target(self, pose: np.ndarray) -> int:
        """Take a servo target within the robot's limits; 1 if a limit cut it."""
        st = self.emulator.settings
        wanted = correction_between(self.start, pose)
        self.offset, hit = st.limits.clamp("cartesian", self.offset, wanted)
        self.target_pose = pose if not hit else apply_correction(self.start, self.offset)
        return int(hit)

    def _reference(self) -> CartesianReference:
        return pose_reference(self.target_pose, self.differences)

    def after_sample(self, k: int) -> None:
        """Stop when the program does or the duration is over; else keep the real clock."""
        st = self.emulator.settings
        if self.stopped:
            raise StopLoop(self.stopped)
        if self.first_servo is not None and k + 1 - self.first_servo >= round(
            st.duration / st.cycle
        ):
            raise StopLoop(f"duration of {st.duration:g} s reached")
        self.next_time += st.cycle
        if st.lockstep:
            self.next_time = time.perf_counter()
        else:
            self.report.overruns += wait_until(self.next_time)

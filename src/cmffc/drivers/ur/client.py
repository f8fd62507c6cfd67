"""The external system's side of RTDE: cmffc's controller driving a Universal Robots arm.

A session connects to the robot's RTDE server (port 30004), asks for protocol version 2
and the controller version (e-Series 5.x runs RTDE at 500 Hz, CB3 3.x at 125 Hz: a
``--frequency`` the controller does not run is refused), sets up one output recipe (the
state below) and one input recipe (the command registers), starts it, and sends cmffc's
servo program (``cmffc/drivers/ur/data/cmffc_servo.script``) to the secondary interface
(port 30002). Then, for every data package:

- it reads ``timestamp`` [s], ``actual_q`` [rad], ``actual_TCP_pose`` (m, rotation vector),
  ``actual_TCP_force`` (or the ``--force-source`` stream), ``robot_mode``,
  ``safety_mode`` and ``runtime_state``;
- until the program runs (``runtime_state`` PLAYING) it answers with the counter at 0,
  which the program waits on; from then on each package is a cycle of
  `cmffc.drivers.cycle.RobotCycle` (start check, controller, limits, log) and its answer
  is the commanded tool pose in ``input_double_register_{B}..{B+5}`` with the counter in
  ``input_int_register_{B}`` (1, 2, ...), which the program's watchdog watches.

The controller's time is the packages' ``timestamp`` since the first cycle, in cycles: a
package the controller skipped (one short of time sends the newest) is a longer step,
never a mistake. A ``timestamp`` step that says the robot runs at another frequency than
``--frequency`` is refused after `CYCLE_CHECK_PACKAGES` packages. At the end of the
session cmffc writes -1 into the counter, which ends the program.
"""

from __future__ import annotations

import contextlib
import gc
import math
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from cmffc.control.types import Controller, TargetTaking
from cmffc.drivers.cycle import CycleSettings, RobotCycle, SessionReport, TargetFeed
from cmffc.drivers.force import ForceSource, check_frame, wrench_in_base
from cmffc.drivers.journal import Journal
from cmffc.drivers.udp import receive_polling
from cmffc.drivers.ur import rtde
from cmffc.drivers.ur.program import RUNTIME_PLAYING, program_text
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.stopping import STOP, StopRequested
from cmffc.world.sensor import Mount

__all__ = ["OUTPUT_NAMES", "RtdeSession", "UrCycle", "UrForce"]

#: Packages after which the median ``timestamp`` step must match ``--frequency``.
CYCLE_CHECK_PACKAGES = 16
#: The output recipe cmffc asks for.
OUTPUT_NAMES = (
    "timestamp",
    "actual_q",
    "actual_TCP_pose",
    "actual_TCP_force",
    "ft_raw_wrench",
    "robot_mode",
    "safety_mode",
    "runtime_state",
)
SECONDARY_PORT = 30002
#: safety_mode values in which the arm may move (NORMAL, REDUCED)
SAFE_MODES = (1, 2)


def rotvec_pose(values: Any) -> np.ndarray:
    """A UR pose (x, y, z [m], rotation vector [rad]) as a 4x4 pose."""
    pose = np.eye(4)
    pose[:3, 3] = values[:3]
    pose[:3, :3] = pin.exp3(np.asarray(values[3:6], dtype=float))
    return pose


class UrForce:
    """The force in the robot's state: ``actual_TCP_force`` or the raw ``ft_raw_wrench``.

    Args:
        frame: ``"base"`` (``actual_TCP_force``: base frame at the tool point, payload
            compensated by the controller), or ``"raw"`` (``ft_raw_wrench``: the sensor's
            reading in its own frame, for `cmffc.drivers.force.CompensatedForce`).
        sign: -1 if the robot reports the force the tool exerts on the object (cmffc wants
            the force on the tool), else 1.
    """

    def __init__(self, frame: str = "base", sign: float = 1.0) -> None:
        if sign not in (1.0, -1.0):
            raise ConfigError(f"--force-sign {sign!r}; use 1 or -1")
        self.frame, self.sign = check_frame(frame), float(sign)
        self.name = "ft_raw_wrench" if frame == "raw" else "actual_TCP_force"
        self.mount = Mount()  # made once: its checks cost more than a cycle's reading

    def read(self, packet: Any, pose: np.ndarray) -> np.ndarray | None:
        """The reading from the package's values."""
        values = np.asarray(packet[self.name], dtype=float)
        if self.sign < 0.0:
            values = -values
        return wrench_in_base(values, self.frame, pose, self.mount)


class UrCycle(RobotCycle):
    """One RTDE cycle as a function: a data package's payload in, the input package out.

    Args:
        controller: a controller with Cartesian output (servol servoes poses).
        robot: the robot model (``actual_q`` are its joints).
        q0: the start pose [rad]; the robot must be within ``start_tolerance_deg`` of it.
        settings: cycle, mode ``"pose"``, the client's own limits.
        force: where the force reading comes from (`UrForce`, or a UDP stream).
        output: the output recipe the controller confirmed.
        inputs: the input recipe (counter, then the six pose registers).
        normal: the outward normal (base frame) to log the contact force along.
        targets: a stream of runtime targets; None: no stream.
        target_sink: what takes the targets (``Built.target_sink``).
    """

    def __init__(
        self,
        controller: Controller,
        robot: Robot,
        q0: np.ndarray,
        settings: CycleSettings,
        force: ForceSource,
        output: rtde.Recipe,
        inputs: rtde.Recipe,
        normal: Callable[[], np.ndarray] | None = None,
        targets: TargetFeed | None = None,
        target_sink: TargetTaking | None = None,
    ) -> None:
        if controller.output != "cartesian":
            raise ConfigError(
                "cmffc ur servoes poses (servol): use controller.type = 'cmffc' (Cartesian "
                f"output); this controller has {controller.output} output"
            )
        self.force, self.output, self.inputs = force, output, inputs
        self.counter = 0
        super().__init__(controller, robot, q0, settings, "cartesian", normal, targets, target_sink)

    def new_report(self) -> SessionReport:
        """Start a session: an empty report with preallocated logs."""
        self._timestamp0 = self._last_timestamp = self._first_seen = math.nan
        self._steps: list[float] = []
        self.counter = 0
        self.program_ended = ""
        return super().new_report()

    def answer(self, counter: int, pose: np.ndarray) -> bytes:
        """The input package: ``counter`` and the tool pose (4x4, base frame, m)."""
        rotation = pin.log3(pose[:3, :3])
        values = {self.inputs.names[0]: counter}
        for name, value in zip(
            self.inputs.names[1:], (*pose[:3, 3].tolist(), *rotation.tolist()), strict=True
        ):
            values[name] = value
        return self.inputs.pack(values)

    def __call__(self, payload: bytes) -> bytes | None:
        """The answer to one data package, or None if it is not to be answered."""
        report = self.report
        try:
            state = self.output.unpack(payload)
        except rtde.RtdeError:
            report.malformed += 1
            return None
        q = np.asarray(state["actual_q"], dtype=float)
        timestamp = float(state["timestamp"])
        measured = rotvec_pose(state["actual_TCP_pose"])
        if int(state["runtime_state"]) != RUNTIME_PLAYING:
            if self.started:  # the program ran and stopped
                self.program_ended = (
                    f"the robot's program stopped (runtime_state {state['runtime_state']})"
                )
                return None
            if math.isnan(self._first_seen):
                self._first_seen = timestamp
            elif timestamp - self._first_seen > self.settings.wait_first:
                self.program_ended = (
                    f"the robot did not run cmffc's program in {self.settings.wait_first:g} s "
                    "(runtime_state never PLAYING): is it in remote control, and is port "
                    "30002 reachable?"
                )
                return None
            return self.answer(0, measured)  # the program waits for a counter
        if int(state["safety_mode"]) not in SAFE_MODES:
            self.program_ended = f"the robot's safety_mode is {state['safety_mode']}"
            return None
        if self.started:
            if not timestamp > self._last_timestamp:
                report.out_of_order += 1
                return None
            self._check_cycle(timestamp - self._last_timestamp)
        else:
            self.start(q)
            self._timestamp0 = timestamp
        self._last_timestamp = timestamp
        cycle = self.settings.cycle
        t = round((timestamp - self._timestamp0) / cycle) * cycle
        wrench = self.force.read(state, measured)
        self.step(t, q, measured, wrench)
        self.counter = self.counter + 1 if self.counter < 2**31 - 1 else 1
        return self.answer(self.counter, self.command_pose)

    def _check_cycle(self, step: float) -> None:
        """Refuse a robot whose ``timestamp`` steps say it runs at another frequency."""
        if len(self._steps) >= CYCLE_CHECK_PACKAGES:
            return
        self._steps.append(step)
        if len(self._steps) < CYCLE_CHECK_PACKAGES:
            return
        median = float(np.median(self._steps))
        cycle = self.settings.cycle
        if abs(median - cycle) > 0.25 * cycle:
            raise ConfigError(
                f"the robot's timestamp advances by {median * 1e3:.3g} ms per package, but the "
                f"client runs at --frequency {1 / cycle:g} Hz: give --frequency "
                f"{500 if median < 0.005 else 125}"
            )

    def final_answer(self) -> bytes:
        """The package that ends the program (the counter at -1)."""
        return self.answer(-1, self.command_pose)


class RtdeSession:
    """Serves a UR robot over RTDE with a `UrCycle`; see the module doc.

    Args:
        host: the robot controller's address.
        frequency: the RTDE frequency [Hz] (500 e-Series, 125 CB3).
        make_cycle: builds the cycle from the output and input recipes the robot confirmed.
        settings: the session's waits and margins (``CycleSettings``).
        base: the first register of the program's (0: ur-rtde's lower range; 24: upper).
        lookahead: servol's lookahead time [s].
        gain: servol's gain.
        watchdog_hz: the program's watchdog: it stops after 1/watchdog_hz s without a
            counter.
        rtde_port: the RTDE port (30004).
        script_port: where the program goes (the secondary interface, 30002).
        on_ready: called once the session is set up and the program sent.
    """

    name = "RTDE"

    def __init__(
        self,
        host: str,
        frequency: float,
        make_cycle: Callable[[rtde.Recipe, rtde.Recipe], UrCycle],
        settings: CycleSettings,
        base: int = 0,
        lookahead: float = 0.03,
        gain: float = 300.0,
        watchdog_hz: float = 10.0,
        rtde_port: int = rtde.PORT,
        script_port: int = SECONDARY_PORT,
        on_ready: Callable[[], None] | None = None,
    ) -> None:
        if not (0 <= base <= 42):
            raise ConfigError(f"--registers {base}; the program's 7 registers must fit in 0..47")
        self.host, self.frequency, self.make_cycle = host, frequency, make_cycle
        self.settings, self.base = settings, base
        self.program = program_text(base, 1.0 / frequency, lookahead, gain, watchdog_hz)
        self.rtde_port, self.script_port, self.on_ready = rtde_port, script_port, on_ready
        self.cycle: UrCycle | None = None
        #: the session's log as it goes (`cmffc.drivers.journal.Journal`), or None
        self.journal: Journal | None = None

    # ------------------------------------------------------------ set-up
    def _connect(self) -> socket.socket:
        st = self.settings
        give_up = time.perf_counter() + st.wait_first
        while True:
            try:
                sock = socket.create_connection((self.host, self.rtde_port), timeout=2.0)
                break
            except OSError as e:
                if STOP.requested:
                    raise _NoRobot(f"{STOP.reason()} while cmffc waited for the robot") from e
                if time.perf_counter() > give_up:
                    raise _NoRobot(
                        f"no robot was heard: cannot connect to RTDE at {self.host}:"
                        f"{self.rtde_port} in {st.wait_first:g} s ({e})"
                    ) from e
                time.sleep(0.2)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def _request(
        self, sock: socket.socket, stream: rtde.Stream, kind: int, payload: bytes = b""
    ) -> bytes:
        """Send a control package and wait for its reply (text messages are printed)."""
        sock.sendall(rtde.encode(kind, payload))
        sock.settimeout(5.0)
        while True:
            data = sock.recv(65536)
            if not data:
                raise ConfigError(
                    f"the robot closed RTDE while cmffc waited for reply {chr(kind)!r}"
                )
            for package in stream.feed(data):
                if package.kind == kind:
                    return package.payload
                if package.kind == rtde.TEXT_MESSAGE:
                    print(f"cmffc ur: the robot says: {_text(package.payload)}", flush=True)

    def _set_up(self, sock: socket.socket, stream: rtde.Stream) -> tuple[rtde.Recipe, rtde.Recipe]:
        accepted = self._request(sock, stream, rtde.REQUEST_PROTOCOL_VERSION, struct.pack("!H", 2))
        if not accepted or not accepted[0]:
            raise ConfigError("the robot refused RTDE protocol version 2 (PolyScope 3.4 or newer)")
        major, minor, bugfix, _build = struct.unpack(
            "!4I", self._request(sock, stream, rtde.GET_URCONTROL_VERSION)[:16]
        )
        runs = 500.0 if major >= 5 else 125.0
        if runs != self.frequency:
            raise ConfigError(
                f"the robot runs PolyScope {major}.{minor}.{bugfix}, whose RTDE runs at "
                f"{runs:g} Hz; give --frequency {runs:g}"
            )
        names = list(OUTPUT_NAMES)
        reply = self._request(
            sock, stream, rtde.SETUP_OUTPUTS, struct.pack("!d", self.frequency) + rtde.join(names)
        )
        types = rtde.split_names(reply[1:])
        if not reply[0]:
            if "ft_raw_wrench" in names and types[names.index("ft_raw_wrench")] == "NOT_FOUND":
                names.remove("ft_raw_wrench")  # a CB3, or PolyScope before 5.9
                reply = self._request(
                    sock, stream, rtde.SETUP_OUTPUTS,
                    struct.pack("!d", self.frequency) + rtde.join(names),
                )  # fmt: skip
                types = rtde.split_names(reply[1:])
            if not reply[0]:
                missing = [n for n, t in zip(names, types, strict=False) if t == "NOT_FOUND"]
                raise ConfigError(f"the robot refused the output recipe: {missing} NOT_FOUND")
        output = rtde.Recipe(reply[0], tuple(names), tuple(types))
        inputs = [f"input_int_register_{self.base}"] + [
            f"input_double_register_{self.base + i}" for i in range(6)
        ]
        reply = self._request(sock, stream, rtde.SETUP_INPUTS, rtde.join(inputs))
        types = rtde.split_names(reply[1:])
        if not reply[0]:
            used = [n for n, t in zip(inputs, types, strict=False) if t == "IN_USE"]
            raise ConfigError(
                f"the robot refused the input recipe: {used or inputs} "
                f"{'IN_USE by another RTDE client' if used else 'NOT_FOUND'}; give "
                "--registers 24 (the upper range) if another client uses the lower one"
            )
        return output, rtde.Recipe(reply[0], tuple(inputs), tuple(types))

    def _send_program(self) -> None:
        try:
            with socket.create_connection((self.host, self.script_port), timeout=5.0) as s:
                s.sendall(self.program.encode())
        except OSError as e:
            raise ConfigError(
                f"cannot send cmffc's servo program to {self.host}:{self.script_port} ({e}); "
                "the robot must be in remote control"
            ) from e

    # ------------------------------------------------------------ the loop
    def run(self) -> SessionReport:
        """Set up, send the program, and serve the robot until it stops."""
        try:
            sock = self._connect()
        except _NoRobot as e:
            report = SessionReport(stopped=str(e))
            return report
        stream = rtde.Stream()
        try:
            output, inputs = self._set_up(sock, stream)
            cycle = self.cycle = self.make_cycle(output, inputs)
            report = cycle.new_report()
            report.heard = True
            if not self._request(sock, stream, rtde.START)[:1] == b"\x01":
                raise ConfigError("the robot refused to start the RTDE recipes")
            self._send_program()
            if self.on_ready is not None:
                self.on_ready()
            self._serve(sock, stream, cycle, report)
        finally:
            sock.close()
        return report

    def _serve(
        self, sock: socket.socket, stream: rtde.Stream, cycle: UrCycle, report: SessionReport
    ) -> None:
        st = self.settings
        deadline_us = math.inf if st.lockstep else (st.cycle - st.margin) * 1e6
        gc_was_on = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        due = 0.0
        try:
            while True:
                if STOP.requested:  # Ctrl-C or SIGTERM: the program is ended below
                    report.stopped = f"{STOP.reason()}: the session ends"
                    break
                try:
                    with STOP.waiting():
                        data = self._receive(sock, st.stop_after, due)
                except StopRequested as stop:
                    report.stopped = f"{stop}: the session ends"
                    break
                if data is None:
                    report.stopped = f"no RTDE package for {st.stop_after:g} s: the session ends"
                    break
                if not data:
                    report.stopped = "the robot closed RTDE: the session ends"
                    break
                t0 = time.perf_counter_ns()
                due = t0 * 1e-9 + st.cycle
                newest = None
                for package in stream.feed(data):
                    if package.kind == rtde.DATA_PACKAGE:
                        if newest is not None:
                            report.superseded += 1
                        newest = package.payload
                    elif package.kind == rtde.TEXT_MESSAGE:
                        print(f"cmffc ur: the robot says: {_text(package.payload)}", flush=True)
                if newest is None:
                    continue
                answer = cycle(newest)
                if cycle.program_ended:
                    report.stopped = f"{cycle.program_ended}: the session ends"
                    break
                if answer is None:
                    continue
                if report.times.add(t0) > deadline_us:
                    report.dropped_late += 1
                    continue
                sock.sendall(answer)
                report.answered += 1
                if self.journal is not None:  # after the answer, in the cycle's slack
                    self.journal.write()
            if cycle.started:
                with contextlib.suppress(OSError):  # a robot gone needs no ending
                    sock.sendall(cycle.final_answer())  # the program ends
        finally:
            gc.unfreeze()
            if gc_was_on:
                gc.enable()

    def _receive(self, sock: socket.socket, wait: float, due: float) -> bytes | None:
        """The next bytes within ``wait`` [s] (b"" if the robot closed the connection)."""
        return receive_polling(sock, lambda: sock.recv(65536), wait, due, self.settings.spin)


class _NoRobot(Exception):
    pass


def _text(payload: bytes) -> str:
    """A text message's words (protocol version 2: message, source, level)."""
    if not payload:
        return ""
    n = payload[0]
    message = payload[1 : 1 + n].decode("utf-8", "replace")
    rest = payload[1 + n :]
    source = rest[1 : 1 + rest[0]].decode("utf-8", "replace") if rest else ""
    return f"{source}: {message}" if source else message

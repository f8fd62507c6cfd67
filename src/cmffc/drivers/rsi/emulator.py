"""A robot on the other end of RSI, for tests and first trials without hardware.

It plays the KUKA controller's part: the scenario's arm (Pinocchio dynamics) under its
position servo, the spring–damper object of Eq. (12), and every cycle on a real clock a
``<Rob>`` packet with the tags of the RSI configuration's ``SEND`` list (pose ``RIst``,
axes ``AIPos``, ``Delay``, and the contact force in the configuration's sensor element).
It waits for the answer until ``window`` of the cycle has passed since the packet left
(the rest is its own computing time; a packet it sent late, an overrun of its own, does
not shorten the client's window), checks the IPOC echo, applies the correction
(absolute or relative, capped by correction limits), counts late answers in ``Delay``
and stops after ``timeout`` late answers in a row, as RSI does.

The commanded pose's velocity and acceleration for the servo are the backward
differences of Eqs. (9)–(10) over the cycle, as in `cmffc.sim.loop.simulate()`, so
a run with no late answers reproduces the simulator at ``dt`` = the RSI cycle.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cmffc.control.types import Command, Diagnostics, Output, Sample
from cmffc.drivers.cycle import CorrectionLimits
from cmffc.drivers.emulation import Commander, RawSensor, log_columns
from cmffc.drivers.journal import LoopJournal
from cmffc.drivers.rsi.config import RsiConfig
from cmffc.drivers.rsi.protocol import PacketError, parse_sensor_packet
from cmffc.drivers.udp import arrival_time, timestamped, wait_until
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import prepare as prepare_kernels
from cmffc.model.robot import Robot
from cmffc.model.spatial import (
    rotation_to_abc,
)
from cmffc.sim.loop import Settings, StopLoop, run_loop
from cmffc.sim.plant import ServoedArm
from cmffc.sim.results import SimulationResult
from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration
from cmffc.stopping import STOP, StopRequested
from cmffc.world.sensor import SimulatedSensor
from cmffc.world.surfaces import Surface

__all__ = ["EmulatorReport", "EmulatorSettings", "RobotEmulator"]


@dataclass(frozen=True)
class EmulatorSettings:
    """How the emulated robot behaves.

    Attributes:
        cycle: RSI cycle [s], 0.004 or 0.012.
        mode: ``"absolute"`` (offset from the start pose) or ``"relative"`` (added each cycle).
        timeout: late answers in a row after which the robot stops (RSI's Timeout).
        window: fraction of the cycle the robot waits for an answer.
        limits: the robot's correction limits.
        duration: how long to run [s].
        servo_period: period of the robot's own servo [s].
        lockstep: wait for each answer (up to ``lockstep_wait`` [s]) instead of keeping a
            real clock: the same physics and packets, exact on any machine load (for
            functional tests; real-time behaviour is measured by benchmarks/soak.py).
        lockstep_wait: longest wait for an answer in lock-step mode [s].
        command_delay: how long a correction takes to reach the robot's servo [s], ≥ 0,
            rounded to the servo period (the scenario's ``simulation.command_delay``).
        sensor_delay: how old the force in a packet is [s], ≥ 0, rounded to the servo
            period (the scenario's ``sensor.delay``).
        local_port: the UDP port the robot sends from (0: any free one).
    """

    cycle: float
    mode: str
    limits: CorrectionLimits
    duration: float
    timeout: int = 100
    window: float = 0.6
    servo_period: float = 0.001
    lockstep: bool = False
    lockstep_wait: float = 30.0
    command_delay: float = 0.0
    sensor_delay: float = 0.0
    local_port: int = 0


@dataclass
class EmulatorReport:
    """What happened in an emulated session (times [s], forces [N], positions [m]).

    ``force`` is the contact force along the object's local normal (≥ 0).
    """

    cycles: int = 0
    late: int = 0
    malformed: int = 0
    stale: int = 0
    limited: int = 0
    overruns: int = 0
    stopped: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    answered: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    #: the columns of the emulator's log (``rsi-emulator.csv``)
    COLUMNS = ("t", "contact_force", "actual_x", "answered")

    def columns(self) -> dict[str, np.ndarray]:
        """The log as `COLUMNS`: s, N, m, 1.0 where the client answered in time."""
        arrays = (self.t, self.force, self.position[:, 0], self.answered)
        return log_columns(self.COLUMNS, arrays, self.cycles)


class RobotEmulator:
    """The robot side of RSI; see the module doc.

    Args:
        robot: the arm.
        plane: the object.
        servo: the robot's own position servo: resolved acceleration for Cartesian
            corrections, computed torque for axis corrections.
        q0: the start pose [rad].
        config: the RSI Ethernet configuration (tag layout).
        target: (host, port) of the external system.
        settings: cycle, mode, limits, duration.
        sensor: a simulated F/T sensor: the force element then carries its raw reading in
            the sensor (tool) frame, tool weight, bias and noise included, as a real
            sensor wired into RSI would; None: the true contact wrench, base frame.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        servo: ResolvedAcceleration | ComputedTorque,
        q0: np.ndarray,
        config: RsiConfig,
        target: tuple[str, int],
        settings: EmulatorSettings,
        sensor: SimulatedSensor | None = None,
    ) -> None:
        self.sensor = sensor
        self.robot, self.plane, self.q0 = robot, plane, np.asarray(q0, dtype=float).copy()
        self.config, self.target, self.settings = config, target, settings
        self.kind = config.correction()[1]
        if settings.mode not in ("absolute", "relative"):
            raise ConfigError(f"mode {settings.mode!r}; use 'absolute' or 'relative'")
        wanted = ResolvedAcceleration if self.kind == "cartesian" else ComputedTorque
        if not isinstance(servo, wanted):
            raise ConfigError(
                f"{self.kind} corrections need a {wanted.__name__} servo, not "
                f"{type(servo).__name__} (scenario servo.type)"
            )
        self.servo = servo
        self.ticks = max(1, round(settings.cycle / settings.servo_period))
        self.force_tag = config.force_element()
        self._template = self._packet_template()

    def _packet_template(self) -> str:
        parts = ['<Rob Type="KUKA">']
        for name, element in self.config.send.items():
            if element.attributes:
                attrs = " ".join(
                    f'{a}="{{{name}_{i}:.6f}}"' for i, a in enumerate(element.attributes)
                )
                parts.append(f"<{name} {attrs}/>")
            else:
                parts.append(f"<{name}>{{{name}_0:.6f}}</{name}>")
        parts.append("<IPOC>{ipoc}</IPOC></Rob>")
        return "".join(parts)

    def _packet(
        self,
        ipoc: int,
        q: np.ndarray,
        pose: np.ndarray,
        wrench: np.ndarray,
        command: np.ndarray,
        delay: int,
    ) -> bytes:
        values: dict[str, object] = {"ipoc": ipoc}
        sources = {
            "RIst": [*(pose[:3, 3] * 1000.0), *rotation_to_abc(pose[:3, :3])],
            "RSol": [*(pose[:3, 3] * 1000.0), *rotation_to_abc(pose[:3, :3])],
            "AIPos": list(np.degrees(q)),
            "ASPos": list(np.degrees(command)) if self.kind == "axis" else list(np.degrees(q)),
            "Delay": [float(delay)],
        }
        if self.force_tag is not None:
            sources[self.force_tag] = list(wrench)
        for name, element in self.config.send.items():
            row = sources.get(name, [0.0] * max(1, len(element.attributes)))
            for i in range(max(1, len(element.attributes))):
                values[f"{name}_{i}"] = row[i] if i < len(row) else 0.0
        return self._template.format(**values).encode()

    def _wait_answer(
        self, sock: socket.socket, ipoc: int, deadline: float, report: EmulatorReport
    ) -> tuple[float, ...] | None:
        """The answer to ``ipoc`` that arrived before ``deadline`` (perf_counter s), or None.

        An answer is judged by its kernel arrival time where the system gives it (Linux
        SO_TIMESTAMPNS), so that the emulator's own scheduling delays are not blamed on
        the external system; otherwise by when the emulator reads it.
        """
        deadline_wall = time.time() + (deadline - time.perf_counter())
        lockstep = self.settings.lockstep
        while True:
            remaining = deadline - time.perf_counter()
            try:
                if remaining > 0:
                    sock.settimeout(remaining)
                else:
                    sock.setblocking(False)  # only what has already arrived
                data, ancillary, _, _ = sock.recvmsg(65535, 64)
            except (TimeoutError, BlockingIOError):
                return None
            arrival = arrival_time(ancillary)
            if not lockstep and (arrival if arrival is not None else time.time()) > deadline_wall:
                report.stale += 1  # came after the deadline: RSI rejects it
                continue
            try:
                answer_ipoc, correction = parse_sensor_packet(data, self.config)
            except PacketError:
                report.malformed += 1
                continue
            if answer_ipoc != ipoc:
                report.stale += 1  # an answer to an earlier packet: RSI rejects it
                continue
            return correction

    def run(self, log_to: Path | None = None) -> EmulatorReport:
        """Emulate until the duration ends, the session times out, or a signal.

        Args:
            log_to: a CSV file to journal the log into as the run goes
                (`cmffc.drivers.journal`; the report's `EmulatorReport.columns`).
        """
        st, robot = self.settings, self.robot
        report = EmulatorReport()
        prepare_kernels()  # before the first packet: a cold cache compiles for seconds
        period = st.cycle / self.ticks
        arm = ServoedArm(robot, self.plane, self.q0, st.cycle, self.servo, self.ticks,
                         local_force=True, command_delay=round(st.command_delay / period),
                         sensor_delay=round(st.sensor_delay / period))  # fmt: skip
        settings = Settings(st.duration, st.cycle, self.ticks)
        raw = None if self.sensor is None else RawSensor(self.sensor)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.target[0], st.local_port))
        timestamped(sock)
        session = _Session(self, sock, report)
        self._warm_up(arm)

        def row(log: SimulationResult, k: int) -> tuple[float, ...]:
            return (log.t[k], log.contact_force[k], log.position[k, 0], float(session.answered[k]))

        journal = None if log_to is None else LoopJournal(log_to, report.COLUMNS, row, st.cycle)
        try:
            log = run_loop(arm, session, settings, self.plane.normal, name="emulated robot",
                           sensor=raw, after_sample=session.after_sample,
                           on_sample=journal)  # fmt: skip
        finally:
            sock.close()
            if journal is not None:
                journal.close()
        cycles = len(log.t)
        report.cycles, report.t, report.position = cycles, log.t, log.position
        report.force, report.answered = log.contact_force, session.answered[:cycles]
        report.stopped = str(log.meta.get("stopped", f"duration of {st.duration:g} s reached"))
        return report

    def _warm_up(self, arm: ServoedArm) -> None:
        """Run each per-cycle computation once, so that the first cycle is not slower."""
        m = arm.measure()
        self._packet(0, m.q, m.pose, m.wrench, m.q, 0)
        probe = Commander(m.pose, m.q, self.settings.cycle, self.settings.limits, self.kind)
        self.servo.torque(probe.reference(), self.robot.state(m.q, m.qd))  # type: ignore[arg-type]


class _Session:
    """One RSI session as the closed loop's controller: the robot's side of each cycle.

    Each step sends the cycle's ``<Rob>`` packet and waits for its answer; the answer's
    correction (or, when it is late, the last one) becomes the servo's reference. After
    each cycle it keeps the real clock, or stops the run after ``timeout`` late answers in
    a row, as RSI does.
    """

    output: Output = "cartesian"

    def __init__(self, emulator: RobotEmulator, sock: socket.socket, report: EmulatorReport
                 ) -> None:  # fmt: skip
        self.emulator, self.sock, self.report = emulator, sock, report
        st = emulator.settings
        e = emulator
        self.commander = Commander(
            e.robot.pose(e.q0), e.q0, st.cycle, st.limits, e.kind, st.mode == "relative"
        )
        self.answered = np.zeros(round(st.duration / st.cycle), dtype=bool)
        self.delay = self.in_a_row = self.k = 0
        self.stopped = ""
        self.next_time = time.perf_counter()

    def reset(self, sample: Sample) -> None:
        """The session starts with the first cycle."""
        del sample
        self.next_time = time.perf_counter()

    def diagnostics(self) -> Diagnostics:
        """Nothing the loop reports (the session counts into the report)."""
        return Diagnostics()

    def step(self, sample: Sample) -> Command:
        """Send this cycle's packet, wait for its answer, and return the servo's reference."""
        e, report, k = self.emulator, self.report, self.k
        st = e.settings
        pose = e.robot.pose(sample.q)
        wrench = sample.wrench if sample.wrench is not None else np.zeros(6)
        ipoc = 1000 + k * round(st.cycle * 1000)
        packet = e._packet(ipoc, sample.q, pose, wrench, self.commander.joints, self.delay)
        self.sock.sendto(packet, e.target)
        sent = time.perf_counter()
        wait = st.lockstep_wait if st.lockstep else st.window * st.cycle
        # the client is judged from when its packet left: a packet the emulator sent late
        # (its own overrun, counted apart) does not shorten the client's window
        try:
            with STOP.waiting():  # a lock-step wait may be long: a signal cuts it short
                answer = e._wait_answer(self.sock, ipoc, max(self.next_time, sent) + wait, report)
        except StopRequested as stop:
            raise StopLoop(str(stop)) from None
        if answer is None:
            self.delay, self.in_a_row = self.delay + 1, self.in_a_row + 1
            report.late += 1
            if self.in_a_row > st.timeout:
                self.stopped = (
                    f"RSI timeout: {self.in_a_row} late answers in a row "
                    f"(Timeout = {st.timeout}); the robot stops"
                )
        else:
            self.in_a_row = 0
            self.answered[k] = True
            report.limited += self.commander.take(answer)
        self.k = k + 1
        ref = self.commander.reference()
        position, none, ones = pose[:3, 3], np.zeros(6), np.ones(6)
        if e.kind == "cartesian":
            return Command("approach", none, ones, position, cartesian=ref)  # type: ignore[arg-type]
        return Command("approach", none, ones, position, joint=ref)  # type: ignore[arg-type]

    def after_sample(self, k: int) -> None:
        """Stop after a timeout; else wait for the next cycle on the real clock."""
        if self.stopped:
            raise StopLoop(self.stopped)
        st = self.emulator.settings
        self.next_time += st.cycle
        if st.lockstep:
            self.next_time = time.perf_counter()
        else:
            self.report.overruns += wait_until(self.next_time)

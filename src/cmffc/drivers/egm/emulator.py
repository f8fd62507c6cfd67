r"""An ABB robot controller on the other end of EGM, for tests and first trials without hardware.

It plays the IRC5's part: the scenario's arm (Pinocchio dynamics) under its position
servo and the spring–damper object of Eq. (12); every cycle on a real clock it sends an
``EgmRobot`` with what a real controller fills and clients check: header (``seqno`` from
1, ``tm`` [ms], mtype DATA), feedback joints [deg], pose [mm, quaternion] and time,
planned joints, pose and time (what it was last told), motor state (on), MCI state
(running), RAPID state (running), ``mciConvergenceMet``, ``utilizationRate`` and the
contact wrench in ``measuredForce`` with ``fcActive`` true.

**Which answer it applies.** A real IRC5 reads one queued ``EgmSensor`` per cycle: an
answer that arrives after the cycle's window waits in the queue and is applied a cycle
later, and every extra answer a client sends adds a cycle of lag. The emulator follows
that model: each cycle it takes the oldest waiting answer from its client (datagrams from
any other address are counted and ignored), waits for one until ``window`` of the cycle
has passed since its message left (one it sent late, an overrun of its own, does not
shorten the client's window), and otherwise counts the cycle as late and keeps the last
planned pose. After ``comm_timeout`` [s] without an answer it stops, as EGM ends a
motion whose sensor has gone quiet (``EGMSetupUC``'s ``\CommTimeout``).

``tm`` starts ``tm_start`` ms before its 2³² wrap (2 s by default), so that every
emulated session crosses the wrap a client must handle.

The planned pose's velocity and acceleration for the servo are the backward differences
of Eqs. (9)–(10) over the cycle, as in `cmffc.sim.loop.simulate()`, so a lock-step run
reproduces the simulator at ``dt`` = the EGM cycle.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import DecodeError

from cmffc.control.types import Command, Diagnostics, Output, Sample
from cmffc.drivers.cycle import CorrectionLimits, apply_correction, correction_between
from cmffc.drivers.egm.client import pose_from_egm, pose_to_egm
from cmffc.drivers.egm.messages import MESSAGES, EgmRobot, EgmSensor
from cmffc.drivers.emulation import Commander, RawSensor, log_columns
from cmffc.drivers.journal import LoopJournal
from cmffc.drivers.udp import wait_until
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import prepare as prepare_kernels
from cmffc.model.robot import Robot
from cmffc.sim.loop import Settings, StopLoop, run_loop
from cmffc.sim.plant import ServoedArm
from cmffc.sim.results import SimulationResult
from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration
from cmffc.stopping import STOP, StopRequested
from cmffc.world.sensor import SimulatedSensor
from cmffc.world.surfaces import Surface

__all__ = ["EgmEmulator", "EgmEmulatorReport", "EgmEmulatorSettings"]

_HEADER = MESSAGES["EgmHeader"]
_DATA = _HEADER.MessageType.Value("MSGTYPE_DATA")
_CORRECTION = _HEADER.MessageType.Value("MSGTYPE_CORRECTION")
_MOTORS_ON = MESSAGES["EgmMotorState"].MotorStateType.Value("MOTORS_ON")
_MCI_RUNNING = MESSAGES["EgmMCIState"].MCIStateType.Value("MCI_RUNNING")
_RAPID_RUNNING = MESSAGES["EgmRapidCtrlExecState"].RapidCtrlExecStateType.Value("RAPID_RUNNING")
_WRAP = 1 << 32
#: The convergence window of ``mciConvergenceMet`` [mm, deg] (EGMActPose's usual minmax).
CONVERGENCE = (1.0, 2.0)


@dataclass(frozen=True)
class EgmEmulatorSettings:
    r"""How the emulated controller behaves.

    Attributes:
        cycle: EGM cycle [s] (4 ms, or a multiple: ``\SampleRate``).
        mode: ``"pose"`` (``EGMRunPose``: planned Cartesian poses) or ``"joint"``
            (``EGMRunJoint``: planned joints).
        limits: the robot's limits on the planned pose's offset from the start and on its
            change per cycle.
        duration: how long to run [s].
        comm_timeout: seconds without an answer after which the motion stops.
        window: fraction of the cycle the controller waits for an answer.
        servo_period: period of the robot's own servo [s].
        lockstep: wait for each answer (up to ``lockstep_wait`` [s]) instead of keeping a
            real clock (functional tests that must not depend on the machine's load).
        lockstep_wait: longest wait for an answer in lock-step mode [s].
        command_delay: how long a planned pose takes to reach the servo [s] (rounded to
            the servo period; the scenario's ``simulation.command_delay``).
        sensor_delay: how old the force in a message is [s] (``sensor.delay``).
        tm_start: ms before the 2³² wrap of ``tm`` at the first message.
        local_port: the UDP port the controller sends from (the UDPUC device's local
            port; 0: any free one).
    """

    cycle: float
    mode: str
    limits: CorrectionLimits
    duration: float
    comm_timeout: float = 1.0
    window: float = 0.6
    servo_period: float = 0.001
    lockstep: bool = False
    lockstep_wait: float = 30.0
    command_delay: float = 0.0
    sensor_delay: float = 0.0
    tm_start: int = 2000
    local_port: int = 0


@dataclass
class EgmEmulatorReport:
    """What happened in an emulated EGM session (times [s], forces [N], positions [m])."""

    cycles: int = 0
    late: int = 0
    malformed: int = 0
    others: int = 0
    limited: int = 0
    overruns: int = 0
    stopped: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    answered: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    #: the planned position the controller applied each cycle [m], (cycles, 3)
    planned: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    #: the columns of the emulator's log (``egm-emulator.csv``)
    COLUMNS = ("t", "contact_force", "actual_x", "planned_x", "planned_y", "planned_z", "answered")

    def columns(self) -> dict[str, np.ndarray]:
        """The log as `COLUMNS`: s, N, m, m, m, m, 1.0 where the client answered in time."""
        arrays = (self.t, self.force, self.position[:, 0], *self.planned.T, self.answered)
        return log_columns(self.COLUMNS, arrays, self.cycles)


class EgmEmulator:
    """The robot controller's side of EGM; see the module doc.

    Args:
        robot: the arm.
        plane: the object.
        servo: the robot's own servo: resolved acceleration for poses, computed torque for
            joints.
        q0: the start pose [rad].
        target: (host, port) of the external system (the UDPUC device's remote address).
        settings: cycle, mode, limits, duration.
        sensor: a simulated F/T sensor: ``measuredForce`` then carries its raw reading in
            the sensor (tool) frame, tool weight, bias and noise included; None: the true
            contact wrench, base frame.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        servo: ResolvedAcceleration | ComputedTorque,
        q0: np.ndarray,
        target: tuple[str, int],
        settings: EgmEmulatorSettings,
        sensor: SimulatedSensor | None = None,
    ) -> None:
        if settings.mode not in ("pose", "joint"):
            raise ConfigError(f"--mode {settings.mode!r}; use 'pose' or 'joint'")
        self.kind = "cartesian" if settings.mode == "pose" else "axis"
        wanted = ResolvedAcceleration if self.kind == "cartesian" else ComputedTorque
        if not isinstance(servo, wanted):
            raise ConfigError(
                f"--mode {settings.mode} needs a {wanted.__name__} servo, not "
                f"{type(servo).__name__} (scenario servo.type)"
            )
        self.robot, self.plane, self.servo = robot, plane, servo
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.target, self.settings, self.sensor = target, settings, sensor
        self.ticks = max(1, round(settings.cycle / settings.servo_period))

    def run(self, log_to: Path | None = None) -> EgmEmulatorReport:
        """Emulate until the duration ends, the client stays silent too long, or a signal.

        Args:
            log_to: a CSV file to journal the log into as the run goes
                (`cmffc.drivers.journal`; the report's `EgmEmulatorReport.columns`).
        """
        st = self.settings
        report = EgmEmulatorReport()
        prepare_kernels()  # before the first packet: a cold cache compiles for seconds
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
        settings = Settings(st.duration, st.cycle, self.ticks)
        raw = None if self.sensor is None else RawSensor(self.sensor)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.target[0], st.local_port))
        session = _Session(self, sock, report)

        def row(log: SimulationResult, k: int) -> tuple[float, ...]:
            return (log.t[k], log.contact_force[k], log.position[k, 0], *session.planned[k],
                    float(session.answered[k]))  # fmt: skip

        journal = None if log_to is None else LoopJournal(log_to, report.COLUMNS, row, st.cycle)
        try:
            log = run_loop(
                arm,
                session,
                settings,
                self.plane.normal,
                name="emulated ABB robot",
                sensor=raw,
                after_sample=session.after_sample,
                on_sample=journal,
            )
        finally:
            sock.close()
            if journal is not None:
                journal.close()
        cycles = len(log.t)
        report.cycles, report.t, report.position = cycles, log.t, log.position
        report.force, report.answered = log.contact_force, session.answered[:cycles]
        report.planned = session.planned[:cycles]
        report.stopped = str(log.meta.get("stopped", f"duration of {st.duration:g} s reached"))
        return report


class _Session:
    """One EGM session as the closed loop's controller: the controller's side of each cycle."""

    output: Output = "cartesian"

    def __init__(
        self, emulator: EgmEmulator, sock: socket.socket, report: EgmEmulatorReport
    ) -> None:
        self.emulator, self.sock, self.report = emulator, sock, report
        st, e = emulator.settings, emulator
        self.start = e.robot.pose(e.q0)
        self.commander = Commander(self.start, e.q0, st.cycle, st.limits, e.kind)
        cycles = round(st.duration / st.cycle)
        self.answered = np.zeros(cycles, dtype=bool)
        self.planned = np.full((cycles, 3), np.nan)
        self.k = 0
        self.stopped = ""
        self.seqno = 0
        self.tm = (_WRAP - st.tm_start) % _WRAP
        self.silent_since = time.perf_counter()
        self.next_time = time.perf_counter()
        self.message = EgmRobot()
        self.answer = EgmSensor()
        self.planned_pose = self.start.copy()
        self.planned_q = e.q0.copy()
        self.busy = 0.0

    def reset(self, sample: Sample) -> None:
        """The session starts with the first cycle."""
        del sample
        self.next_time = self.silent_since = time.perf_counter()

    def diagnostics(self) -> Diagnostics:
        """Nothing the loop reports (the session counts into the report)."""
        return Diagnostics()

    def _fill(self, sample: Sample, pose: np.ndarray) -> bytes:
        """This cycle's ``EgmRobot``."""
        e, m, st = self.emulator, self.message, self.emulator.settings
        m.Clear()
        self.seqno = (self.seqno + 1) % _WRAP
        m.header.seqno, m.header.tm, m.header.mtype = self.seqno, self.tm, _DATA
        now = time.time()
        seconds, micro = int(now), int((now % 1.0) * 1e6)
        fb = m.feedBack
        fb.joints.joints.extend(np.degrees(sample.q).tolist())
        pose_to_egm(pose, fb.cartesian)
        fb.time.sec, fb.time.usec = seconds, micro
        planned = m.planned
        planned_q = (
            self.planned_q if e.kind == "axis" else sample.q
        )  # a pose mode plans no joints of its own: EGM reports the axes it servoes to
        planned.joints.joints.extend(np.degrees(planned_q).tolist())
        pose_to_egm(self.planned_pose, planned.cartesian)
        planned.time.sec, planned.time.usec = seconds, micro
        m.motorState.state = _MOTORS_ON
        m.mciState.state = _MCI_RUNNING
        offset = correction_between(pose, self.planned_pose)
        m.mciConvergenceMet = bool(
            np.all(np.abs(offset[:3]) <= CONVERGENCE[0])
            and np.all(np.abs(offset[3:]) <= CONVERGENCE[1])
        )
        m.rapidExecState.state = _RAPID_RUNNING
        wrench = sample.wrench if sample.wrench is not None else np.zeros(6)
        m.measuredForce.fcActive = True
        m.measuredForce.force.extend(np.asarray(wrench, dtype=float).tolist())
        m.utilizationRate = min(100.0, 100.0 * self.busy / st.cycle)
        m.moveIndex = 1
        return bytes(m.SerializeToString())

    def step(self, sample: Sample) -> Command:
        """Send this cycle's ``EgmRobot``, take one answer, and return the servo's reference."""
        e, report, k = self.emulator, self.report, self.k
        st = e.settings
        started = time.perf_counter()
        pose = e.robot.pose(sample.q)
        self.sock.sendto(self._fill(sample, pose), e.target)
        sent = time.perf_counter()
        wait = st.lockstep_wait if st.lockstep else st.window * st.cycle
        self.busy = sent - started
        # the client is judged from when its message left: one the emulator sent late (its
        # own overrun, counted apart) does not shorten the client's window
        try:
            with STOP.waiting():  # a lock-step wait may be long: a signal cuts it short
                answer = self._take_answer(max(self.next_time, sent) + wait)
        except StopRequested as stop:
            raise StopLoop(str(stop)) from None
        if answer is None:
            report.late += 1
            if time.perf_counter() - self.silent_since > st.comm_timeout:
                self.stopped = (
                    f"EGM communication timeout: no answer for {st.comm_timeout:g} s "
                    "(\\CommTimeout); the motion stops"
                )
        else:
            self.silent_since = time.perf_counter()
            if k < self.answered.size:
                self.answered[k] = True
            report.limited += self._apply(answer)
        if k < self.planned.size // 3:
            self.planned[k] = self.planned_pose[:3, 3]
        self.k = k + 1
        self.tm = (self.tm + round(st.cycle * 1000)) % _WRAP
        ref = self.commander.reference()
        position, none, ones = pose[:3, 3], np.zeros(6), np.ones(6)
        if e.kind == "cartesian":
            return Command("approach", none, ones, position, cartesian=ref)  # type: ignore[arg-type]
        return Command("approach", none, ones, position, joint=ref)  # type: ignore[arg-type]

    def _apply(self, answer: object) -> int:
        """Apply a planned pose or planned joints within the limits; 1 if a limit cut it."""
        e = self.emulator
        planned = answer.planned  # type: ignore[attr-defined]
        if e.kind == "cartesian":
            if not planned.HasField("cartesian"):
                self.report.malformed += 1
                return 0
            wanted = correction_between(self.start, pose_from_egm(planned.cartesian))
        else:
            joints = planned.joints.joints
            if len(joints) != e.robot.n:
                self.report.malformed += 1
                return 0
            wanted = np.asarray(joints, dtype=float) - np.degrees(e.q0)
        hit = self.commander.take(tuple(wanted.tolist()))
        offset = self.commander.offset
        if e.kind == "cartesian":
            self.planned_pose = apply_correction(self.start, offset)
        else:
            self.planned_q = e.q0 + np.radians(offset)
            self.planned_pose = e.robot.pose(self.planned_q)
        return hit

    def _take_answer(self, deadline: float) -> Any:
        """The oldest waiting answer from the client before ``deadline`` (perf_counter s).

        An answer is judged by its kernel arrival time where the system gives it; one
        that arrived after the deadline still waits in the queue for the next cycle, as a
        real controller's does.
        """
        e = self.emulator
        while True:
            remaining = deadline - time.perf_counter()
            try:
                if remaining > 0:
                    self.sock.settimeout(remaining)
                else:
                    self.sock.setblocking(False)
                data, ancillary, _, sender = self.sock.recvmsg(65535, 64)
            except (TimeoutError, BlockingIOError):
                return None
            if sender[0] != e.target[0] or sender[1] != e.target[1]:
                self.report.others += 1
                continue
            del ancillary  # FIFO order is what a controller keeps, not arrival times
            answer = self.answer
            try:
                answer.ParseFromString(data)
            except DecodeError:
                self.report.malformed += 1
                continue
            if answer.header.mtype != _CORRECTION:
                self.report.malformed += 1
                continue
            return answer

    def after_sample(self, k: int) -> None:
        """Stop after a communication timeout; else wait for the next cycle on the real clock."""
        del k
        if self.stopped:
            raise StopLoop(self.stopped)
        st = self.emulator.settings
        self.next_time += st.cycle
        if st.lockstep:
            self.next_time = time.perf_counter()
        else:
            self.report.overruns += wait_until(self.next_time)

"""The robot cycle every interface shares: feedback in, a command out, all of it logged.

Each cycle of every robot interface does the same things once the robot's datagram is
decoded: check the robot started where the scenario does; estimate the joint velocity
from the last readings; read the force (from the datagram or a separate stream); hand the
runtime targets that are due to the controller; step the controller (a fault holds the
last command); limit the command; and log all of it into preallocated arrays. That is
`RobotCycle`; an interface subclasses it with the decoding of its datagram and the
encoding of its answer (`cmffc.drivers.rsi.client.RsiCycle`,
`cmffc.drivers.egm.client.EgmCycle`). The cycle is a pure function of the datagram's
bytes: no socket, no clock (`cmffc.drivers.udp.UdpSession` is the transport).

Corrections are kept, limited and logged as offsets from the start pose: translation
[mm] in the base frame and rotation [deg] as KUKA A, B, C angles of
$R R_{start}^T$ (`correction_between`), or joint offsets [deg].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cmffc.control.types import Command, Controller, Sample, TargetTaking
from cmffc.drivers.udp import ResponseTimes
from cmffc.exceptions import CmffcError, ConfigError, SingularityError
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.kernels import prepare as prepare_kernels
from cmffc.model.robot import Robot
from cmffc.model.spatial import abc_to_rotation, rotation_to_abc

__all__ = [
    "CorrectionLimits",
    "CycleSettings",
    "RobotCycle",
    "SessionReport",
    "TargetFeed",
    "apply_correction",
    "correction_between",
]


def correction_between(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The Cartesian correction (mm; A, B, C deg) that takes pose ``start`` to ``end``.

    Translation in the base frame; rotation $R_{end} R_{start}^T$ as KUKA angles.
    """
    out = np.empty(6)
    out[:3] = (end[:3, 3] - start[:3, 3]) * 1000.0
    out[3:] = rotation_to_abc(end[:3, :3] @ start[:3, :3].T)
    return out


def correction_to(start: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """`correction_between` ``start`` and the pose (``position`` [m], ``rotation``) given apart."""
    a, b, c = rotation_to_abc(rotation @ start[:3, :3].T)
    p, p0 = position.tolist(), start[:3, 3].tolist()
    return np.array(
        [(p[0] - p0[0]) * 1000.0, (p[1] - p0[1]) * 1000.0, (p[2] - p0[2]) * 1000.0, a, b, c]
    )


def apply_correction(start: np.ndarray, correction: np.ndarray) -> np.ndarray:
    """The pose that ``correction`` (mm; deg) makes of ``start`` (the inverse of the above)."""
    pose = np.eye(4)
    pose[:3, 3] = start[:3, 3] + correction[:3] * 1e-3
    pose[:3, :3] = abc_to_rotation(*correction[3:]) @ start[:3, :3]
    return pose


@dataclass(frozen=True)
class CorrectionLimits:
    """Limits on corrections, per component, as the robot's own correction limits.

    Attributes:
        per_cycle_mm: largest change of a translation component in one cycle [mm].
        per_cycle_deg: largest change of an angle component in one cycle [deg].
        total_mm: largest translation offset from the start pose [mm].
        total_deg: largest angle offset from the start [deg].
    """

    per_cycle_mm: float
    per_cycle_deg: float
    total_mm: float
    total_deg: float

    def __post_init__(self) -> None:
        for name in ("per_cycle_mm", "per_cycle_deg", "total_mm", "total_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"correction limit {name} = {value!r}; it must be finite and > 0")

    def bounds(self, kind: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Per-cycle and total bounds per component, ``"cartesian"`` or ``"axis"`` correction."""
        if kind == "cartesian":
            return (
                (self.per_cycle_mm,) * 3 + (self.per_cycle_deg,) * 3,
                (self.total_mm,) * 3 + (self.total_deg,) * 3,
            )
        return (self.per_cycle_deg,) * 6, (self.total_deg,) * 6

    def clamp(self, kind: str, previous: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, bool]:
        """The absolute correction nearest ``wanted`` within the limits, and whether it hit one.

        Each component moves from ``previous`` by at most the per-cycle bound, then stays
        within the total bound; a component within both goes out as it is wanted. Runs
        every cycle on six numbers: plain floats, which cost a tenth of numpy's calls on
        arrays this small.
        """
        cache: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = self.__dict__.setdefault(
            "_bounds", {}
        )
        if kind not in cache:
            cache[kind] = self.bounds(kind)
        cycle, total = cache[kind]
        out = wanted.tolist()
        hit = False
        for i, (p, w) in enumerate(zip(previous.tolist(), out, strict=True)):
            c, limit = cycle[i], total[i]
            value = p + c if w - p > c else p - c if w - p < -c else w
            value = limit if value > limit else -limit if value < -limit else value
            if value != w:
                out[i], hit = value, True
        return np.array(out), hit


@dataclass(frozen=True)
class CycleSettings:
    """How a robot session runs.

    Attributes:
        cycle: the interface's cycle [s] (RSI 0.004 or 0.012, EGM 0.004).
        mode: the kind of command the robot program takes: RSI ``"absolute"`` or
            ``"relative"`` corrections, EGM ``"pose"`` or ``"joint"``.
        limits: the client's own correction limits.
        stop_after: seconds without a robot packet after which the session ends.
        wait_first: seconds to wait for the first packet.
        margin: an answer not ready ``cycle - margin`` [s] after its packet is dropped.
        capacity: cycles the logs hold (beyond it the session goes on, unlogged).
        start_tolerance_deg: largest difference between the robot's axes at the first
            packet and the scenario's start pose [deg].
        spin: seconds before the next packet is due during which the client polls the
            socket instead of sleeping in the kernel: a woken, cold process answers several
            times slower than a running one (0 to always sleep).
        lockstep: never drop an answer for lateness (for an emulator that waits for each
            answer: functional tests that must not depend on the machine's load).
    """

    cycle: float
    mode: str
    limits: CorrectionLimits
    stop_after: float = 1.0
    wait_first: float = 30.0
    margin: float = 0.0005
    capacity: int = 500_000
    start_tolerance_deg: float = 0.5
    spin: float = 0.001
    lockstep: bool = False


@dataclass
class SessionReport:
    """What happened in a robot session (times [s], forces [N], positions [m])."""

    cycles: int = 0
    answered: int = 0
    dropped_late: int = 0
    superseded: int = 0
    out_of_order: int = 0
    malformed: int = 0
    limited: int = 0
    faults: int = 0
    #: datagrams from another address than the session's robot (never answered)
    others: int = 0
    #: the first few of those addresses, "HOST:PORT"
    other_senders: list[str] = field(default_factory=list)
    stopped: str = ""
    heard: bool = False
    times: ResponseTimes = field(default_factory=lambda: ResponseTimes(0))
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_command: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the commanded tool position the corrections make [m], (cycles, 3)
    command_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: the tool position the robot reported (or the model's of its joints) [m], (cycles, 3)
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U12"))
    #: an adaptive policy's estimates of the object's Km [N/m] and Bm [N·s/m] (NaN: none)
    stiffness_estimate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    damping_estimate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the robot's joint angles [rad], (cycles, n)
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    #: the controller's desired damping per axis and its supervisor's mode
    damping: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    mode: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U10"))
    #: the desired force in use [N]
    desired_force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    targets_applied: int = 0
    targets_rejected: int = 0
    target_error: str = ""

    def counters(self) -> str:
        """The session's counters on one line."""
        return (
            f"cycles {self.cycles}, answered {self.answered}, dropped late "
            f"{self.dropped_late}, superseded {self.superseded}, out of order "
            f"{self.out_of_order}, malformed {self.malformed}, limited {self.limited}, "
            f"faults {self.faults}, other senders {self.others}"
            + (f" ({', '.join(self.other_senders)})" if self.other_senders else "")
        )


class TargetFeed(Protocol):
    """Where runtime targets come from (`cmffc.drivers.targets`): ``due`` never blocks."""

    rejected: int
    last_error: str

    def due(self, t: float) -> list:  # type: ignore[type-arg]
        """The targets that apply at session time ``t`` [s], in the order sent."""
        ...  # pragma: no cover


class RobotCycle:
    """The shared part of one robot cycle; see the module doc.

    Args:
        controller: the controller (Cartesian or joint output, as ``kind`` needs).
        robot: the robot model.
        q0: the start pose [rad]; the robot must be within ``start_tolerance_deg`` of it.
        settings: cycle, mode, limits.
        kind: ``"cartesian"`` (pose corrections) or ``"axis"`` (joint corrections).
        normal: the outward normal (base frame) to log the contact force along, read at
            each cycle (the supervisor's turns on a curved part: ``lambda:
            built.supervisor.normal``); None logs the force magnitude.
        targets: a stream of runtime targets, applied to ``target_sink`` before the
            controller's step in the cycle they are due; None: no stream.
        target_sink: what takes the targets (``Built.target_sink``: the guard, or the
            controller itself); required with ``targets``.
    """

    def __init__(
        self,
        controller: Controller,
        robot: Robot,
        q0: np.ndarray,
        settings: CycleSettings,
        kind: str,
        normal: Callable[[], np.ndarray] | None = None,
        targets: TargetFeed | None = None,
        target_sink: TargetTaking | None = None,
    ) -> None:
        if targets is not None and target_sink is None:
            raise ConfigError(
                "--targets: this controller takes no runtime target; use controller.type = 'cmffc'"
            )
        self.controller, self.robot, self.settings = controller, robot, settings
        self.kind, self.normal = kind, normal
        self.targets, self.target_sink = targets, target_sink
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.start_pose = robot.pose(self.q0)
        # the start pose's parts and the limits as the correction's kernel takes them
        self._start_rotation = np.ascontiguousarray(self.start_pose[:3, :3])
        self._start_position = np.ascontiguousarray(self.start_pose[:3, 3])
        self._bounds = tuple(np.array(b) for b in settings.limits.bounds(kind))
        self.n = robot.n
        self.report = self.new_report()
        # the compiled kernels load now, not in the first cycle (whose answer the ~0.5 s
        # of numba's import would make late: seen in a UR soak as a 476-ms first response)
        prepare_kernels()

    def new_report(self) -> SessionReport:
        """Start a session: an empty report with preallocated logs."""
        cap = self.settings.capacity
        self.report = SessionReport(
            times=ResponseTimes(cap),
            t=np.full(cap, np.nan),
            force=np.full(cap, np.nan),
            x_command=np.full(cap, np.nan),
            command_position=np.full((cap, 3), np.nan),
            position=np.full((cap, 3), np.nan),
            status=np.full(cap, "", dtype="<U12"),
            stiffness_estimate=np.full(cap, np.nan),
            damping_estimate=np.full(cap, np.nan),
            q=np.full((cap, self.robot.n), np.nan),
            damping=np.full((cap, 6), np.nan),
            mode=np.full(cap, "", dtype="<U10"),
            desired_force=np.full(cap, np.nan),
        )
        self.started = False
        self._q, self._t = self.q0.copy(), 0.0
        self._q2: np.ndarray | None = None  # the joint angles one packet before self._q
        self._t2_ok = False  # self._q2 came one cycle before self._q
        self.absolute = np.zeros(6)
        self._command_pose: np.ndarray | None = self.start_pose.copy()
        self._command_parts: tuple[np.ndarray, np.ndarray] | None = None
        self.sent = self.start_pose[:3, 3].copy()
        self.command: Command | None = None
        return self.report

    @property
    def command_pose(self) -> np.ndarray:
        """The commanded tool pose the last correction makes (4x4, base frame, m).

        Made when asked for (EGM, UR and ROS 2 send it; RSI sends the correction alone).
        """
        pose = self._command_pose
        if pose is None:
            assert self._command_parts is not None
            pose = np.eye(4)
            pose[:3, 3], pose[:3, :3] = self._command_parts
            self._command_pose = pose
        return pose

    # ------------------------------------------------------------ the shared steps
    def start(self, q: np.ndarray) -> None:
        """The first packet: check the robot is at the start pose and reset the controller."""
        gap = np.degrees(np.abs(q - self.q0))
        if gap.max() > self.settings.start_tolerance_deg:
            now = np.round(np.degrees(q), 2).tolist()
            wanted = np.round(np.degrees(self.q0), 2).tolist()
            raise ConfigError(
                f"the robot is at axes {now} deg, but the scenario starts at {wanted} deg; "
                "move it to the scenario's start pose (or set robot.q0_deg) before starting"
            )
        self.started = True
        self.report.heard = True
        self._q, self._t, self._q2, self._t2_ok = q, 0.0, None, False
        self.controller.reset(Sample(0.0, q, np.zeros(self.n), np.zeros(6)))
        self.absolute = np.zeros(6)
        self.sent = self.start_pose[:3, 3].copy()

    def step(
        self, t: float, q: np.ndarray, measured: np.ndarray | None, wrench: np.ndarray | None
    ) -> np.ndarray:
        """One cycle at robot time ``t`` [s]: the absolute correction to send (mm/deg).

        Args:
            t: the packet's time since the session's first packet [s].
            q: the robot's joint angles [rad].
            measured: the robot's reported tool pose (4x4, base frame, m), None if it
                reports none (the model's pose of ``q`` is logged then).
            wrench: the force reading [N; N·m], base frame, None if there is none.
        """
        report = self.report
        k = report.cycles
        qd = self._velocity(q, t)
        if self.targets is not None:
            self._apply_targets(t)
        try:
            command: Command | None = self.controller.step(Sample(t, q, qd, wrench))
        except SingularityError:
            raise
        except CmffcError:
            report.faults += 1
            command = None
        self.command = command  # the last step's command (None after a fault)
        absolute, hit = self._correction(command)
        report.limited += hit
        if k < report.t.size:
            report.t[k] = t
            if wrench is not None:
                normal = None if self.normal is None else self.normal()
                report.force[k] = (
                    float(wrench[:3] @ normal)
                    if normal is not None
                    else float(np.linalg.norm(wrench[:3]))
                )
            report.x_command[k] = self.sent[0]
            report.command_position[k] = self.sent
            report.position[k] = (self.robot.pose(q) if measured is None else measured)[:3, 3]
            report.status[k] = command.status if command is not None else "fault"
            report.q[k] = q
            if command is not None:
                report.stiffness_estimate[k] = command.object_stiffness_estimate
                report.damping_estimate[k] = command.object_damping_estimate
                report.damping[k] = command.damping
                report.mode[k] = command.mode
                report.desired_force[k] = command.desired_force
        report.cycles = k + 1
        return absolute

    def _velocity(self, q: np.ndarray, t: float) -> np.ndarray:
        """The joint velocity at packet time ``t`` [rad/s] from the last three readings.

        The second-order backward difference (3 q_k − 4 q_k−1 + q_k−2)/(2Δt) is exact for a
        motion of constant acceleration at t itself; the first-order one, (q_k − q_k−1)/Δt,
        is the velocity half a cycle ago, a lag that biases the adaptive policy's fit of the
        object (measured on the "Contact on any object" page). The first difference serves
        until three readings have come; a missed packet (a longer step) restarts it.
        """
        step = t - self._t
        if not step > 0.0:
            out = np.zeros(self.n)
        elif self._q2 is not None and abs(step - self.settings.cycle) < 1e-9 and self._t2_ok:
            out = (3.0 * q - 4.0 * self._q + self._q2) / (2.0 * step)
        else:
            out = (q - self._q) / step
        self._t2_ok = step > 0.0 and abs(step - self.settings.cycle) < 1e-9
        self._q2, self._q, self._t = self._q, q, t
        return out

    def _apply_targets(self, t: float) -> None:
        """Hand the targets due at ``t`` [s] to the controller; count those it refuses."""
        report, source, sink = self.report, self.targets, self.target_sink
        if source is None or sink is None:  # no stream (a sink comes with one)
            return
        for target in source.due(t):
            try:
                sink.set_target(
                    pose=target.pose,
                    wrench=target.wrench,
                    position=target.position,
                    force=target.force,
                )
            except ConfigError as e:
                report.targets_rejected += 1
                report.target_error = str(e)
            else:
                report.targets_applied += 1
        if source.rejected:  # malformed messages, counted by the source
            report.targets_rejected += source.rejected
            report.target_error = source.last_error
            source.rejected = 0

    def _correction(self, command: Command | None) -> tuple[np.ndarray, bool]:
        """The absolute correction (mm/deg) for ``command`` (None: hold the last one)."""
        previous = self.absolute
        kernel = compiled_kernel("cartesian_correction")
        if (
            kernel is not None
            and command is not None
            and self.kind == "cartesian"
            and command.cartesian is not None
        ):  # the branch below and the clamp, in one compiled call
            cartesian, absolute = command.cartesian, np.empty(6)
            per_cycle, total = self._bounds
            hit = kernel(
                self._start_rotation, self._start_position,
                np.ascontiguousarray(cartesian.position), np.ascontiguousarray(cartesian.rotation),
                previous, per_cycle, total, absolute,
            )  # fmt: skip
        else:
            if command is None:
                wanted = previous
            elif self.kind == "cartesian" and command.cartesian is not None:
                cartesian = command.cartesian
                wanted = correction_to(self.start_pose, cartesian.position, cartesian.rotation)
            elif command.joint is not None:
                wanted = np.degrees(command.joint.q - self.q0)
            else:
                wanted = previous
            absolute, hit = self.settings.limits.clamp(self.kind, previous, wanted)
        self.previous, self.absolute = previous, absolute
        if self.kind == "cartesian":
            if hit or command is None or command.cartesian is None:
                self._command_pose = apply_correction(self.start_pose, absolute)
                self.sent = self._command_pose[:3, 3]
            else:  # the command as it came: the correction's round trip only adds rounding
                cartesian = command.cartesian
                self._command_pose = None  # `command_pose` makes it if it is asked for
                self._command_parts = (cartesian.position, cartesian.rotation)
                self.sent = cartesian.position.copy()
        else:  # the tool point the commanded axes give
            self.sent = self.robot.pose(self.q0 + np.radians(absolute))[:3, 3]
        return absolute, hit

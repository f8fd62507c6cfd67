"""The external system's side of RSI: a scenario's controller driving a robot.

Each cycle: the robot's packet arrives; the newest waiting packet is taken (older ones
are superseded, never answered; a duplicate or an older IPOC than one already answered is
ignored); the controller turns the joint angles and the force
reading into a command; the command becomes an RSI correction within the client's own
per-cycle and total limits; the answer goes back with the packet's IPOC — unless the
cycle's deadline has passed, in which case the answer is dropped, never sent stale.

Real time: the loop allocates only what numpy and the XML parser must, writes no log
(every number goes into preallocated arrays, written out after the session), and runs
with the garbage collector off (reference counting frees the loop's objects; the
collector would add millisecond pauses). Response times are measured and reported.
"""

from __future__ import annotations

import gc
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cmffc.control.types import Command, Sample
from cmffc.exceptions import CmffcError, ConfigError, SingularityError
from cmffc.rsi.config import RsiConfig
from cmffc.rsi.protocol import PacketError, ResponseWriter, RobotPacket, parse_robot_packet
from cmffc.rsi.session import CorrectionLimits, ResponseTimes, apply_correction, correction_between
from cmffc.scenario import Built

__all__ = ["ClientReport", "ClientSettings", "ForceSource", "RsiClient", "TagForce", "UdpForce"]


class ForceSource(Protocol):
    """Where the force reading comes from: the wrench on the tool [N; N·m], base frame."""

    def read(self, packet: RobotPacket, pose: np.ndarray) -> np.ndarray | None:
        """The reading for this cycle, or None if there is none."""
        ...


class TagForce:
    """The force in an element of the robot's packet (a sensor wired into RSI).

    Args:
        config: the RSI configuration; its first non-internal six-value ``SEND`` element
            is the force unless ``name`` is given.
        name: the element's name.
        frame: ``"base"`` if the values are in the base frame, ``"tool"`` if in the tool
            frame (then rotated with the measured tool orientation).
    """

    def __init__(self, config: RsiConfig, name: str | None = None, frame: str = "base") -> None:
        self.name = name or config.force_element()
        if self.name is None:
            raise ConfigError(
                f"{config.source}: SEND has no six-value force element; add one "
                "(e.g. FT.Fx ... FT.Mz) or use --force-source udp:HOST:PORT"
            )
        config.require_send(self.name, "the force reading")
        if frame not in ("base", "tool"):
            raise ConfigError(f"--force-frame {frame!r}; use 'base' or 'tool'")
        self.frame = frame

    def read(self, packet: RobotPacket, pose: np.ndarray) -> np.ndarray | None:
        """The reading from the packet (None if the packet lacks it)."""
        values = packet.values.get(self.name or "")
        if values is None:
            return None
        wrench = np.array(values)
        if self.frame == "tool":
            r = pose[:3, :3]
            wrench = np.concatenate((r @ wrench[:3], r @ wrench[3:]))
        return wrench


class UdpForce:
    """The force from a separate sensor stream: UDP datagrams of six numbers in ASCII.

    Each datagram is ``"fx fy fz mx my mz"`` [N; N·m], base frame. The newest datagram
    counts; a reading older than ``stale_after`` [s] is none.
    """

    def __init__(self, address: tuple[str, int], stale_after: float = 0.05) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.sock.setblocking(False)
        self.stale_after = stale_after
        self._last: np.ndarray | None = None
        self._time = -math.inf

    def read(self, packet: RobotPacket, pose: np.ndarray) -> np.ndarray | None:
        """The newest reading, if it is fresh."""
        del packet, pose
        while True:
            try:
                data = self.sock.recv(1024)
            except BlockingIOError:
                break
            try:
                values = np.array([float(v) for v in data.split()])
            except ValueError:
                continue
            if values.shape == (6,):
                self._last, self._time = values, time.perf_counter()
        fresh = time.perf_counter() - self._time <= self.stale_after
        return self._last if fresh else None


@dataclass(frozen=True)
class ClientSettings:
    """How the client runs.

    Attributes:
        cycle: RSI cycle [s], 0.004 or 0.012.
        mode: ``"absolute"`` or ``"relative"`` corrections, as the robot program chooses.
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


@dataclass
class ClientReport:
    """What happened in a client session (times [s], forces [N], positions [m])."""

    cycles: int = 0
    answered: int = 0
    dropped_late: int = 0
    superseded: int = 0
    out_of_order: int = 0
    malformed: int = 0
    limited: int = 0
    faults: int = 0
    stopped: str = ""
    times: ResponseTimes = field(default_factory=lambda: ResponseTimes(0))
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_command: np.ndarray = field(default_factory=lambda: np.zeros(0))
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U12"))


class RsiClient:
    """Runs a scenario's controller against a robot over RSI; see the module doc.

    Args:
        built: the scenario, built with ``dt`` = the RSI cycle.
        config: the robot's RSI Ethernet configuration.
        listen: (host, port) to listen on.
        settings: cycle, mode, limits, timeouts.
        force: where the force reading comes from.
    """

    def __init__(self, built: Built, config: RsiConfig, listen: tuple[str, int],
                 settings: ClientSettings, force: ForceSource) -> None:  # fmt: skip
        if settings.mode not in ("absolute", "relative"):
            raise ConfigError(f"--mode {settings.mode!r}; use 'absolute' or 'relative'")
        if config.only_send:
            raise ConfigError(f"{config.source}: ONLYSEND is TRUE; the robot takes no corrections")
        config.require_send("AIPos", "the joint angles (DEF_AIPos)")
        self.built, self.config, self.listen, self.settings, self.force = (
            built, config, listen, settings, force)  # fmt: skip
        self.writer = ResponseWriter(config)
        self.kind = self.writer.kind
        wanted = "cmffc" if self.kind == "cartesian" else "cmffc-joint"
        if built.scenario.controller.type != wanted:
            raise ConfigError(f"a {self.kind} correction ({self.writer.correction}) needs "
                              f"controller.type = {wanted!r} in the scenario")  # fmt: skip
        robot = built.robot
        self.start_pose = robot.pose(built.q0)
        self.n = robot.n
        self._started = False
        self._ipoc0, self._last_ipoc, self._q, self._t = 0, -1, built.q0.copy(), 0.0
        self._absolute = np.zeros(6)
        self._sent_x = float(self.start_pose[0, 3])

    def run(self) -> ClientReport:
        """Serve the robot until it stops sending; returns the session's report."""
        st = self.settings
        cap = st.capacity
        report = ClientReport(times=ResponseTimes(cap), t=np.full(cap, np.nan),
                              force=np.full(cap, np.nan), x_command=np.full(cap, np.nan),
                              status=np.full(cap, "", dtype="<U12"))  # fmt: skip
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(self.listen)
        deadline_us = (st.cycle - st.margin) * 1e6
        self._started = False  # a session starts at its first packet
        gc_was_on = gc.isenabled()
        gc.disable()
        try:
            wait, due = st.wait_first, 0.0
            while True:
                received = self._receive(sock, wait, due)
                if received is None:
                    report.stopped = (f"no robot packet for {wait:g} s: the robot stopped "
                                      "sending; the session ends")  # fmt: skip
                    break
                data, addr = received
                t0 = time.perf_counter_ns()
                wait, due = st.stop_after, t0 * 1e-9 + st.cycle
                data, addr = self._newest(sock, data, addr, report)
                answer = self._cycle(data, report)
                if answer is None:
                    continue
                # the response time ends when the answer is handed to the kernel; sendto
                # itself may be preempted by the woken receiver on a shared core
                if report.times.add(t0) > deadline_us:
                    report.dropped_late += 1  # too late for this cycle: never send it stale
                    continue
                sock.sendto(answer, addr)
                report.answered += 1
        finally:
            if gc_was_on:
                gc.enable()
            sock.close()
        return report

    def _receive(self, sock: socket.socket, wait: float,
                 due: float) -> tuple[bytes, tuple[str, int]] | None:  # fmt: skip
        """The next datagram within ``wait`` [s]; polls from ``spin`` before it is ``due``."""
        give_up = time.perf_counter() + wait
        sleep_until = min(due - self.settings.spin, give_up)
        if sleep_until > time.perf_counter():
            sock.settimeout(sleep_until - time.perf_counter())
            try:
                return sock.recvfrom(65535)
            except TimeoutError:
                pass
        sock.setblocking(False)
        try:
            while time.perf_counter() < give_up:
                try:
                    return sock.recvfrom(65535)
                except BlockingIOError:
                    if time.perf_counter() > due + self.settings.spin:
                        # late by more than the spin window: sleep in the kernel again
                        sock.settimeout(max(1e-4, give_up - time.perf_counter()))
                        try:
                            return sock.recvfrom(65535)
                        except TimeoutError:
                            return None
            return None
        finally:
            sock.setblocking(True)

    @staticmethod
    def _newest(sock: socket.socket, data: bytes, addr: tuple[str, int],
                report: ClientReport) -> tuple[bytes, tuple[str, int]]:  # fmt: skip
        """The newest waiting datagram; older ones are superseded."""
        sock.setblocking(False)
        try:
            while True:
                data, addr = sock.recvfrom(65535)
                report.superseded += 1
        except BlockingIOError:
            pass
        finally:
            sock.setblocking(True)
        return data, addr

    def _cycle(self, data: bytes, report: ClientReport) -> bytes | None:
        try:
            packet = parse_robot_packet(data, self.config)
            q = packet.axes("AIPos")
        except (PacketError, KeyError):
            report.malformed += 1
            return None
        if q.shape != (self.n,):
            report.malformed += 1
            return None
        if self._started and packet.ipoc <= self._last_ipoc:
            report.out_of_order += 1  # a duplicate or a reordered older packet: not answered
            return None
        self._last_ipoc = packet.ipoc
        if not self._started:
            self._start(packet, q)
        k = report.cycles
        t = (packet.ipoc - self._ipoc0) / 1000.0
        qd = (q - self._q) / self.settings.cycle if t > self._t else np.zeros(self.n)
        self._q, self._t = q, t
        wrench = self.force.read(
            packet, packet.pose() if "RIst" in packet.values else self.start_pose
        )
        try:
            command = self.built.controller.step(Sample(t, q, qd, wrench))
        except SingularityError:
            raise
        except CmffcError:
            report.faults += 1
            command = None
        correction, hit = self._correction(command)
        report.limited += hit
        if k < report.t.size:
            report.t[k] = t
            if wrench is not None:
                report.force[k] = float(wrench[:3] @ self.built.plane.normal)
            report.x_command[k] = self._sent_x
            report.status[k] = command.status if command is not None else "fault"
        report.cycles = k + 1
        return self.writer.answer(correction, packet.ipoc)

    def _start(self, packet: RobotPacket, q: np.ndarray) -> None:
        gap = np.degrees(np.abs(q - self.built.q0))
        if gap.max() > self.settings.start_tolerance_deg:
            now = np.round(np.degrees(q), 2).tolist()
            wanted = np.round(np.degrees(self.built.q0), 2).tolist()
            raise ConfigError(
                f"the robot is at AIPos {now} deg, but the scenario starts at {wanted} deg; "
                "move it to the scenario's start pose (or set robot.q0_deg) before starting RSI"
            )
        self._started = True
        self._ipoc0, self._q, self._t = packet.ipoc, q, 0.0
        self.built.controller.reset(Sample(0.0, q, np.zeros(self.n), np.zeros(6)))
        self._absolute = np.zeros(6)
        self._sent_x = float(self.start_pose[0, 3])

    def _correction(self, command: Command | None) -> tuple[np.ndarray, bool]:
        """The correction to send (mm/deg) for ``command`` (None: hold the last one)."""
        previous = self._absolute
        if command is None:
            wanted = previous
        elif self.kind == "cartesian" and command.cartesian is not None:
            target = np.eye(4)
            target[:3, :3], target[:3, 3] = command.cartesian.rotation, command.cartesian.position
            wanted = correction_between(self.start_pose, target)
        elif command.joint is not None:
            wanted = np.degrees(command.joint.q - self.built.q0)
        else:
            wanted = previous
        absolute, hit = self.settings.limits.clamp(self.kind, previous, wanted)
        self._absolute = absolute
        if self.kind == "cartesian":
            self._sent_x = float(apply_correction(self.start_pose, absolute)[0, 3])
        # RSI sums relative corrections component by component, so the increment is the
        # difference of the absolute corrections, angles included.
        return (absolute - previous if self.settings.mode == "relative" else absolute), hit

"""The UDP transport every robot interface shares: one robot per session, a loop never late.

A robot interface (KUKA RSI, ABB EGM) is a cycle logic, a function of the robot's datagram
that returns the answer (`cmffc.drivers.cycle.RobotCycle`), and this transport around it:
it binds the socket, waits for the robot's datagrams, takes the newest one waiting, hands it
to the cycle and sends the answer back to the sender, unless the cycle's deadline has
passed (an answer too late for its cycle is dropped, never sent stale).

**One robot per session.** A session serves one robot: the address given by ``robot``
(``--robot HOST[:PORT]``, recommended on a shared network), or else the first sender of a
datagram the cycle accepts. Datagrams from any other address are counted
(`SessionReport.others`, with the first few addresses) and are never answered or stepped:
a second sender of well-formed packets cannot move the robot or feed the controller a
force.

**Never late.** The loop's objects are made before the first datagram; the garbage
collector is frozen (`gc.freeze`) and off for the session, so no collection pause falls
inside a cycle (reference counting frees what a cycle makes); the process polls the socket
for the last ``spin`` seconds before a datagram is due rather than sleeping in the kernel.
With ``--realtime`` (`cmffc.drivers.realtime`) it also runs at SCHED_FIFO priority on its
own core with its memory locked.
"""

from __future__ import annotations

import gc
import math
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from typing import Protocol, TypeVar

import numpy as np

from cmffc.drivers.journal import Journal
from cmffc.exceptions import ConfigError
from cmffc.stopping import STOP, StopRequested

__all__ = [
    "CycleLogic",
    "ResponseTimes",
    "UdpSession",
    "arrival_time",
    "parse_address",
    "parse_robot_address",
    "receive_polling",
    "timestamped",
    "wait_until",
]

_T = TypeVar("_T")

#: addresses of other senders kept for the end-of-session report
OTHERS_KEPT = 4


def parse_address(text: str, option: str) -> tuple[str, int]:
    """``"HOST:PORT"`` as (host, port); a `ConfigError` naming ``option`` otherwise."""
    host, sep, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not sep or not host or not 0 < number < 65536:
        raise ConfigError(f"{option} {text!r}: give HOST:PORT, e.g. 127.0.0.1:49152")
    return host, number


def parse_robot_address(text: str | None, option: str = "--robot") -> tuple[str, int | None] | None:
    """``"HOST[:PORT]"`` as (IP address, port or None: any port); None for None.

    The host is resolved once here, so that the loop compares addresses, not names.
    """
    if text is None:
        return None
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, ""
    number: int | None = None
    if port:
        try:
            number = int(port)
        except ValueError:
            number = -1
        if not 0 < number < 65536:
            raise ConfigError(f"{option} {text!r}: give HOST or HOST:PORT, e.g. 192.168.1.10")
    try:
        ip = socket.gethostbyname(host)
    except OSError as e:
        raise ConfigError(f"{option} {text!r}: cannot resolve {host!r} ({e})") from e
    return ip, number


class ResponseTimes:
    """Preallocated per-cycle times [µs]; nothing grows in the loop."""

    def __init__(self, capacity: int) -> None:
        self.values = np.zeros(capacity)
        self.count = 0

    def add(self, start_ns: int) -> float:
        """Store the time since ``start_ns`` (a ``perf_counter_ns`` reading); returns it [µs]."""
        elapsed = (time.perf_counter_ns() - start_ns) / 1000.0
        if self.count < self.values.size:
            self.values[self.count] = elapsed
            self.count += 1
        return elapsed

    def percentiles(self, levels: tuple[float, ...] = (50, 99, 99.9)) -> np.ndarray:
        """The response-time percentiles [µs] at ``levels`` [%] (NaN without cycles)."""
        v = self.values[: self.count]
        return np.percentile(v, levels) if v.size else np.full(len(levels), np.nan)

    def summary(self) -> str:
        """Median, 99th, 99.9th percentile and maximum, in µs."""
        v = self.values[: self.count]
        if v.size == 0:
            return "no cycles"
        p = np.percentile(v, [50, 99, 99.9])
        return (
            f"median {p[0]:.0f} us, p99 {p[1]:.0f} us, p99.9 {p[2]:.0f} us, "
            f"max {v.max():.0f} us over {v.size} cycles"
        )


class _Settings(Protocol):
    @property
    def cycle(self) -> float: ...
    @property
    def stop_after(self) -> float: ...
    @property
    def wait_first(self) -> float: ...
    @property
    def margin(self) -> float: ...
    @property
    def spin(self) -> float: ...
    @property
    def lockstep(self) -> bool: ...


class _Report(Protocol):
    heard: bool
    stopped: str
    answered: int
    dropped_late: int
    superseded: int
    others: int
    other_senders: list[str]
    times: ResponseTimes


class CycleLogic(Protocol):
    """What `UdpSession` serves: the robot's datagram in, the answer out (no socket, no clock)."""

    @property
    def settings(self) -> _Settings:
        """Cycle [s], waits [s], margin [s], spin [s], lock-step."""
        ...

    @property
    def report(self) -> _Report:
        """The running session's report."""
        ...

    def new_report(self) -> _Report:
        """Start a session: an empty report with preallocated logs."""
        ...

    def __call__(self, data: bytes) -> bytes | None:
        """The answer to one datagram, or None if it is not to be answered."""
        ...


class UdpSession:
    """Serves one robot over UDP with a cycle logic; see the module doc.

    Args:
        cycle: the cycle logic.
        listen: (host, port) to listen on.
        robot: the robot's (IP address, port or None for any port); None: the first sender
            of a datagram the cycle accepts.
        on_ready: called once the socket is bound (e.g. to tell a waiting peer).
        name: the interface's name in messages (``"RSI"``, ``"EGM"``).

    Attributes:
        ready: set once the socket is bound (a peer may start sending then).
        report: the running session's report (counters can be read while it runs).
    """

    def __init__(
        self,
        cycle: CycleLogic,
        listen: tuple[str, int],
        on_ready: Callable[[], None] | None = None,
        *,
        robot: tuple[str, int | None] | None = None,
        name: str = "robot",
    ) -> None:
        self.cycle, self.listen, self.settings = cycle, listen, cycle.settings
        self.on_ready, self.robot, self.name = on_ready, robot, name
        self.ready = threading.Event()
        self.report = cycle.report
        self._peer: tuple[str, int] | None = None
        #: the session's log as it goes (`cmffc.drivers.journal.Journal`), or None
        self.journal: Journal | None = None

    def _is_robot(self, addr: tuple[str, int]) -> bool:
        """Whether ``addr`` is the session's robot (counting it as another sender if not)."""
        if self._peer is not None:
            if addr[0] == self._peer[0] and addr[1] == self._peer[1]:
                return True
        elif self.robot is None or (
            addr[0] == self.robot[0] and (self.robot[1] is None or addr[1] == self.robot[1])
        ):
            return True  # not locked yet: the cycle decides whether it is a robot
        self._count_other(addr)
        return False

    def _count_other(self, addr: tuple[str, int]) -> None:
        report = self.report
        report.others += 1
        if len(report.other_senders) < OTHERS_KEPT:
            text = f"{addr[0]}:{addr[1]}"
            if text not in report.other_senders:
                report.other_senders.append(text)

    def run(self) -> object:
        """Serve the robot until it stops sending; returns the session's report."""
        st = self.settings
        report = self.report = self.cycle.new_report()
        self._peer = None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(self.listen)
        except OSError as e:
            sock.close()
            raise ConfigError(
                f"--listen {self.listen[0]}:{self.listen[1]}: cannot bind ({e})"
            ) from e
        self.ready.set()
        if self.on_ready is not None:
            self.on_ready()
        deadline_us = math.inf if st.lockstep else (st.cycle - st.margin) * 1e6
        gc_was_on = gc.isenabled()
        gc.collect()
        gc.freeze()  # what set-up made is never scanned again
        gc.disable()
        try:
            wait, due = st.wait_first, 0.0
            while True:
                if STOP.requested:  # Ctrl-C or SIGTERM: end as the robot's silence does
                    report.stopped = f"{STOP.reason()}: the session ends"
                    break
                try:
                    with STOP.waiting():
                        received = self._receive(sock, wait, due)
                except StopRequested as stop:
                    report.stopped = f"{stop}: the session ends"
                    break
                if received is None:
                    report.stopped = (
                        f"no {self.name} packet for {wait:g} s: the robot stopped sending; "
                        "the session ends"
                        if report.heard
                        else f"no robot was heard: no packet arrived in {wait:g} s on "
                        f"{self.listen[0]}:{self.listen[1]}"
                        + (f" from {self.robot[0]}" if self.robot is not None else "")
                    )
                    break
                data, addr = received
                t0 = time.perf_counter_ns()
                if not self._is_robot(addr):
                    continue
                wait, due = st.stop_after, t0 * 1e-9 + st.cycle
                data, addr = self._newest(sock, data, addr)
                answer = self.cycle(data)
                if answer is None:
                    continue
                if self._peer is None:  # the first accepted datagram: this is the robot
                    self._peer = (addr[0], addr[1])
                # the response time ends when the answer is handed to the kernel; sendto
                # itself may be preempted by the woken receiver on a shared core
                if report.times.add(t0) > deadline_us:
                    report.dropped_late += 1  # too late for this cycle: never send it stale
                    continue
                sock.sendto(answer, addr)
                report.answered += 1
                if self.journal is not None:  # after the answer, in the cycle's slack
                    self.journal.write()
        finally:
            gc.unfreeze()
            if gc_was_on:
                gc.enable()
            sock.close()
        return report

    def _receive(
        self, sock: socket.socket, wait: float, due: float
    ) -> tuple[bytes, tuple[str, int]] | None:
        """The next datagram within ``wait`` [s]; polls from ``spin`` before it is ``due``."""
        return receive_polling(sock, lambda: sock.recvfrom(65535), wait, due, self.settings.spin)

    def _newest(
        self, sock: socket.socket, data: bytes, addr: tuple[str, int]
    ) -> tuple[bytes, tuple[str, int]]:
        """The robot's newest waiting datagram; its older ones are superseded."""
        sock.setblocking(False)
        try:
            while True:
                newer, sender = sock.recvfrom(65535)
                if sender[0] == addr[0] and sender[1] == addr[1]:
                    data = newer
                    self.report.superseded += 1
                else:  # never the robot's: it is the sender of the datagram in hand
                    self._count_other(sender)
        except BlockingIOError:
            pass
        finally:
            sock.setblocking(True)
        return data, addr


def receive_polling(
    sock: socket.socket, receive: Callable[[], _T], wait: float, due: float, spin: float
) -> _T | None:
    """``receive()`` from ``sock`` within ``wait`` [s], or None; polls from ``spin`` before ``due``.

    Sleeps in the kernel until ``spin`` [s] before the next datagram or package is
    ``due`` (perf_counter s), then polls the socket: a woken, cold process answers
    several times slower than a running one. Past ``due + spin`` it sleeps again.
    """
    give_up = time.perf_counter() + wait
    sleep = min(due - spin, give_up) - time.perf_counter()  # read the clock once: a second
    if sleep > 0.0:  # reading could be past the first and give settimeout a negative time
        sock.settimeout(sleep)
        try:
            return receive()
        except TimeoutError:
            pass
    sock.setblocking(False)
    try:
        while time.perf_counter() < give_up:
            try:
                return receive()
            except BlockingIOError:
                if time.perf_counter() > due + spin:
                    # late by more than the spin window: sleep in the kernel again
                    sock.settimeout(max(1e-4, give_up - time.perf_counter()))
                    try:
                        return receive()
                    except TimeoutError:
                        return None
        return None
    finally:
        sock.setblocking(True)


_SO_TIMESTAMPNS = 35  # Linux; Python's socket module does not name it


def timestamped(sock: socket.socket) -> None:
    """Ask the kernel for each datagram's arrival time (Linux SO_TIMESTAMPNS)."""
    if sys.platform.startswith("linux"):
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)


def arrival_time(ancillary: list[tuple[int, int, bytes]]) -> float | None:
    """Kernel arrival time [s since the epoch] from SO_TIMESTAMPNS data, if any."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
            seconds, nanoseconds = struct.unpack("qq", data[:16])
            return float(seconds + nanoseconds * 1e-9)
    return None


def wait_until(when: float) -> int:
    """Sleep until ``when`` (perf_counter s), spinning the last 0.5 ms; 1 if already past."""
    pause = when - time.perf_counter()
    if pause <= 0:
        return 1
    if pause > 0.0005:
        time.sleep(pause - 0.0005)
    while time.perf_counter() < when:
        pass
    return 0

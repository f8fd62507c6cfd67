"""Stopping a session the way people stop programs: Ctrl-C (SIGINT) or SIGTERM.

A robot session, an emulator or a simulation is a loop; killing it in the middle would
lose everything it recorded and leave the robot to its own timeout mid-motion. Inside
`stop_on_signals` the first SIGINT or SIGTERM only *asks* the loop to stop: `STOP` is
set, and each loop (`cmffc.drivers.udp.UdpSession`, the UR client, `cmffc.sim.loop.run_loop`
under `cmffc simulate` and the emulators) checks it once per cycle and ends as its own end
does: the interface's orderly stop, the log and the report written. A loop blocked in a
long wait (for the robot's first packet) marks the wait with `Stop.waiting`, and the
signal then cuts the wait short with `StopRequested`. A second signal exits at once,
with the same exit status, without writing anything more (a session's journal already
holds all but its last second).

The exit status of a stopped command is ``128 + signal``: 130 for SIGINT, 143 for
SIGTERM, as shells report a program killed by them.

This module imports no layer of cmffc (it is a leaf, like `cmffc.exceptions`).
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["STOP", "Stop", "StopRequested", "exit_status", "signal_name", "stop_on_signals"]

#: The signals that ask a session to stop.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int) -> str:
    """``"SIGINT (Ctrl-C)"``, ``"SIGTERM"``, …: a signal as a user knows it."""
    name = signal.Signals(signum).name
    return f"{name} (Ctrl-C)" if signum == signal.SIGINT else name


def exit_status(signum: int) -> int:
    """The exit status of a command stopped by ``signum``: 128 + the signal's number."""
    return 128 + int(signum)


class StopRequested(Exception):
    """A stop signal arrived while the loop was blocked in a `Stop.waiting` wait."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"stopped by {signal_name(signum)}")
        self.signum = signum


class Stop:
    """Whether a stop was asked for, and by which signal (one per process: `STOP`).

    Attributes:
        signum: the signal that asked for the stop; None while none did.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._waiting = False

    @property
    def requested(self) -> bool:
        """A stop signal arrived: end the loop after the cycle in hand."""
        return self.signum is not None

    def reason(self) -> str:
        """The line a report's ``stopped`` gets: ``"stopped by SIGINT (Ctrl-C)"``."""
        return f"stopped by {signal_name(self.signum)}" if self.signum is not None else ""

    def waiting(self) -> Stop:
        """A blocking wait that a stop signal cuts short (raising `StopRequested`).

        ``with STOP.waiting(): sock.recv(…)``. Use it around a wait only, never around
        work whose half-done state matters: the exception may come at any point inside
        the block. A plain object, not a generator: it runs once per robot cycle.

        Raises:
            StopRequested: a stop was asked for before or during the wait.
        """
        return self

    def __enter__(self) -> None:
        if self.signum is not None:
            raise StopRequested(self.signum)
        self._waiting = True

    def __exit__(self, *exc: object) -> None:
        self._waiting = False

    def clear(self) -> None:
        """Forget a stop (a new session starts)."""
        self.signum, self._waiting = None, False

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:  # the second signal: out at once
            os.write(2, f"cmffc: {signal_name(signum)} again: exiting at once\n".encode())
            os._exit(exit_status(self.signum))
        self.signum = signum
        os.write(
            2,
            f"cmffc: {signal_name(signum)}: stopping after this cycle and writing the log "
            "(send it again to exit at once)\n".encode(),
        )
        if self._waiting:
            self._waiting = False
            raise StopRequested(signum)


#: The process's stop request, set by the handlers `stop_on_signals` installs.
STOP = Stop()


@contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """SIGINT and SIGTERM ask `STOP` to stop while the block runs; see the module doc.

    Outside the main thread (where Python cannot take signals) it only yields `STOP`.
    The previous handlers come back when the block ends, and `STOP` is cleared.
    """
    if threading.current_thread() is not threading.main_thread():
        yield STOP
        return
    STOP.clear()
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, STOP._on_signal)
    try:
        yield STOP
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        STOP.clear()

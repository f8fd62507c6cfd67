"""A stream of runtime targets into ``cmffc rsi``: an external planner drives the tool.

Each message is one JSON object on a line (a UDP datagram may hold several lines):

* ``"pose"``: the tool's target pose, a 4×4 nested list [m], base frame; or
* ``"position"``: the target position alone, 3 numbers [m] (the tool keeps its
  orientation to the surface), with an optional ``"rotation"`` (3×3) that makes it a pose;
* ``"force"``: the desired force along the current normal [N] (> the contact
  threshold), or ``"wrench"``: 6 numbers [N; N·m], a force along the normal;
* ``"t"``: optional, the session time [s] at which the target applies (a planned stroke
  sent ahead); without it a target applies in the cycle it arrives.

For example ``{"t": 2.0, "position": [0.55, 0.10, 0.40], "force": 15}``. A target takes
effect once the force mode has settled (`cmffc.control.supervisor.Supervisor.set_target()`).
A malformed message, or one the controller refuses, is counted and its reason kept; the
session goes on with the last good target, so a planner's mistake never stops a robot in
contact.

Sources: `UdpTargets` (``--targets udp:HOST:PORT``) and `LineTargets`
(``--targets stdin``, or any text stream). Reading never blocks the RSI cycle.
"""

from __future__ import annotations

import json
import queue
import socket
import threading
from collections import deque
from dataclasses import dataclass
from typing import IO, Protocol

import numpy as np

from cmffc.exceptions import ConfigError

__all__ = ["LineTargets", "Target", "TargetSource", "UdpTargets", "parse_target"]

_KEYS = ("t", "pose", "position", "rotation", "force", "wrench")


@dataclass(frozen=True)
class Target:
    """One runtime target (SI units, base frame); None where the message is silent.

    Attributes:
        t: when it applies [s] of session time; None: at once.
        pose: 4×4 target pose [m].
        position: target position (3,) [m] (without a pose).
        force: desired force along the normal [N].
        wrench: desired wrench (6,) [N; N·m].
    """

    t: float | None = None
    pose: np.ndarray | None = None
    position: np.ndarray | None = None
    force: float | None = None
    wrench: np.ndarray | None = None


def _numbers(value: object, shape: tuple[int, ...], key: str) -> np.ndarray:
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        out = np.zeros(0)
    if out.shape != shape or not np.all(np.isfinite(out)):
        raise ConfigError(
            f"target {key} = {value!r}: give {'x'.join(map(str, shape))} finite numbers"
        )
    return out


def parse_target(text: str) -> Target:
    """The target of one message line (see the module doc).

    Raises:
        ConfigError: not a JSON object, an unknown key, a value of the wrong shape, or a
            message that sets nothing.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"target {text[:60]!r}: not JSON ({e.msg})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"target {text[:60]!r}: give a JSON object")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise ConfigError(f"target key {unknown[0]!r} is not known; use {', '.join(_KEYS)}")
    if "pose" in data and ("position" in data or "rotation" in data):
        raise ConfigError("target: give pose, or position (with rotation), not both")
    if "rotation" in data and "position" not in data:
        raise ConfigError("target rotation needs a position")
    if "force" in data and "wrench" in data:
        raise ConfigError("target: give force or wrench, not both")
    pose = position = wrench = None
    if "pose" in data:
        pose = _numbers(data["pose"], (4, 4), "pose")
    elif "position" in data:
        position = _numbers(data["position"], (3,), "position")
        if "rotation" in data:
            pose = np.eye(4)
            pose[:3, :3] = _numbers(data["rotation"], (3, 3), "rotation")
            pose[:3, 3], position = position, None
    force = None
    if "force" in data:
        force = float(_numbers(data["force"], (), "force"))
    if "wrench" in data:
        wrench = _numbers(data["wrench"], (6,), "wrench")
    t = None
    if "t" in data:
        t = float(_numbers(data["t"], (), "t"))
    if pose is None and position is None and force is None and wrench is None:
        raise ConfigError("target sets nothing: give pose, position, force or wrench")
    return Target(t, pose, position, force, wrench)


class TargetSource(Protocol):
    """Where targets come from: `due()` never blocks."""

    rejected: int
    last_error: str

    def due(self, t: float) -> list[Target]:
        """The targets that apply at session time ``t`` [s], in the order sent."""
        ...  # pragma: no cover


class _Queued:
    """Parsed targets in arrival order; a timed one holds those behind it until it is due."""

    def __init__(self) -> None:
        self.rejected = 0
        self.last_error = ""
        self._waiting: deque[Target] = deque()

    def _add(self, line: str) -> None:
        line = line.strip()
        if not line:
            return
        try:
            self._waiting.append(parse_target(line))
        except ConfigError as e:
            self.rejected += 1
            self.last_error = str(e)

    def _pop_due(self, t: float) -> list[Target]:
        out = []
        while self._waiting and (self._waiting[0].t is None or self._waiting[0].t <= t):
            out.append(self._waiting.popleft())
        return out


class UdpTargets(_Queued):
    """Targets from UDP datagrams on ``address`` (``--targets udp:HOST:PORT``).

    Only one sender is read: the first whose datagram holds a well-formed target;
    datagrams from any other address are counted in `others` and never read.

    Args:
        address: (host, port) to bind; port 0 picks a free one (see `address`).
    """

    def __init__(self, address: tuple[str, int]) -> None:
        super().__init__()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(address)
        except OSError as e:
            self._sock.close()
            raise ConfigError(f"--targets udp:{address[0]}:{address[1]}: cannot bind ({e})") from e
        self._sock.setblocking(False)
        #: the bound (host, port)
        self.address: tuple[str, int] = self._sock.getsockname()
        #: datagrams from another sender than the stream's (never read)
        self.others = 0
        self._peer: tuple[str, int] | None = None

    def due(self, t: float) -> list[Target]:
        """Read every waiting datagram (without blocking), then the targets due at ``t``."""
        while True:
            try:
                data, sender = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            if self._peer is not None and (sender[0], sender[1]) != self._peer:
                self.others += 1
                continue
            before = len(self._waiting)
            for line in data.decode("utf-8", errors="replace").splitlines():
                self._add(line)
            if self._peer is None and len(self._waiting) > before:
                self._peer = (sender[0], sender[1])  # the stream's source from now on
        return self._pop_due(t)

    def close(self) -> None:
        """Release the socket."""
        self._sock.close()


class LineTargets(_Queued):
    """Targets from a text stream, one JSON object per line (``--targets stdin``).

    A daemon thread reads the stream, so the RSI cycle never waits for it.
    """

    def __init__(self, stream: IO[str]) -> None:
        super().__init__()
        self._lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._reader = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._reader.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self._lines.put(line)

    def due(self, t: float) -> list[Target]:
        """The lines read so far, then the targets due at ``t``."""
        while True:
            try:
                self._add(self._lines.get_nowait())
            except queue.Empty:
                break
        return self._pop_due(t)

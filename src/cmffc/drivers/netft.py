"""ATI Net F/T over RDT (Raw Data Transfer): the sensor's own UDP stream, and an emulator.

The protocol (ATI's Net F/T manual, "RDT"), all fields big-endian:

* request to the sensor's port 49152, 8 bytes: ``uint16 header = 0x1234``, ``uint16
  command`` (0: stop, 2: start real-time streaming, 0x42: set the software bias),
  ``uint32 sample_count`` (0: stream until stopped);
* each record from the sensor, 36 bytes: ``uint32 rdt_sequence``, ``uint32
  ft_sequence``, ``uint32 status`` (0: healthy), then ``int32 Fx, Fy, Fz, Tx, Ty, Tz`` in
  counts; force = counts / counts-per-force (the sensor's configuration, 1e6 by default),
  torque = counts / counts-per-torque.

`NetFtForce` is a force source of the RSI client (``--force-source
netft:HOST[:PORT]``): it starts the stream, keeps the newest healthy record, turns it into
newtons in the sensor frame and passes it through the same input stage as the
simulation (`cmffc.control.input_stage.Compensation`: bias, tool weight for the
measured pose, filter), which also turns it into the base frame. `NetFtEmulator` is a
sensor on a thread for tests and for trying the client without hardware.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cmffc.control.input_stage import Compensation
from cmffc.exceptions import ConfigError

__all__ = [
    "COMMAND_BIAS",
    "COMMAND_START",
    "COMMAND_STOP",
    "RDT_PORT",
    "NetFtEmulator",
    "NetFtForce",
    "pack_record",
    "request",
    "unpack_record",
]

RDT_PORT = 49152
HEADER = 0x1234
COMMAND_STOP, COMMAND_START, COMMAND_BIAS = 0x0000, 0x0002, 0x0042
_REQUEST = struct.Struct(">HHI")
_RECORD = struct.Struct(">III6i")


def request(command: int, count: int = 0) -> bytes:
    """An RDT request datagram."""
    return _REQUEST.pack(HEADER, command, count)


def pack_record(rdt_sequence: int, ft_sequence: int, status: int, counts: np.ndarray) -> bytes:
    """An RDT record datagram (what the sensor sends)."""
    return _RECORD.pack(
        rdt_sequence & 0xFFFFFFFF, ft_sequence & 0xFFFFFFFF, status, *(int(c) for c in counts)
    )


def unpack_record(data: bytes) -> tuple[int, int, int, np.ndarray]:
    """(rdt_sequence, ft_sequence, status, counts (6,)) of a record.

    Raises:
        ConfigError: the datagram is not 36 bytes.
    """
    if len(data) != _RECORD.size:
        raise ConfigError(f"an RDT record has {_RECORD.size} bytes, not {len(data)}")
    rdt, ft, status, *counts = _RECORD.unpack(data)
    return rdt, ft, status, np.array(counts, dtype=float)


class NetFtForce:
    """The RSI client's force from an ATI Net F/T (see the module doc).

    Args:
        address: the sensor's (host, port).
        compensation: bias, tool weight and filter, applied in the sensor frame, and the
            turn into the base frame (with the measured tool rotation: the sensor frame is
            the tool frame). Default: no compensation, only the turn.
        counts_per_force: counts per newton (the sensor's configuration).
        counts_per_torque: counts per newton-metre.
        sign: +1, or −1 if the sensor reports the force the tool exerts on the object
            (cmffc wants the force on the tool).
        stale_after: a record older than this [s] is no reading.
        bind: the local (host, port) to receive on (default: any free port).
    """

    def __init__(
        self,
        address: tuple[str, int],
        compensation: Compensation | None = None,
        counts_per_force: float = 1e6,
        counts_per_torque: float = 1e6,
        sign: float = 1.0,
        stale_after: float = 0.05,
        bind: tuple[str, int] = ("0.0.0.0", 0),
    ) -> None:
        for name, value in (
            ("counts_per_force", counts_per_force),
            ("counts_per_torque", counts_per_torque),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"Net F/T {name} = {value!r}; it must be finite and > 0")
        if sign not in (1.0, -1.0):
            raise ConfigError(f"--force-sign {sign!r}; use 1 or -1")
        self.address = address
        self.compensation = compensation or Compensation(None)
        self.scale = np.repeat([1.0 / counts_per_force, 1.0 / counts_per_torque], 3) * sign
        self.stale_after = stale_after
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self._last: np.ndarray | None = None
        self._sequence = -1
        self._time = -math.inf
        self.faults = 0
        self.sock.sendto(request(COMMAND_START), address)

    def close(self) -> None:
        """Stop the stream and close the socket."""
        try:
            self.sock.sendto(request(COMMAND_STOP), self.address)
        finally:
            self.sock.close()

    def read(self, packet: Any, pose: np.ndarray) -> np.ndarray | None:
        """The newest healthy reading, compensated, in the base frame; None if stale."""
        del packet
        while True:
            try:
                data = self.sock.recv(64)
            except BlockingIOError:
                break
            try:
                rdt, _, status, counts = unpack_record(data)
            except ConfigError:
                continue
            if status != 0:
                self.faults += 1
                self._last = None  # a sensor that reports a fault gives no reading
                continue
            if rdt > self._sequence or self._sequence - rdt > 2**31:  # newer, or wrapped
                self._sequence, self._last = rdt, counts * self.scale
                self._time = time.perf_counter()
        if self._last is None or time.perf_counter() - self._time > self.stale_after:
            return None
        result: np.ndarray = self.compensation(self._last, pose[:3, :3])
        return result


class NetFtEmulator:
    """A Net F/T on a thread: answers RDT requests with records of ``wrench(t)``.

    Args:
        wrench: the reading in the sensor frame [N; N·m] at time t [s] since the start.
        rate: records per second while streaming.
        counts_per_force: counts per newton; ``counts_per_torque`` likewise.
        bind: the (host, port) to listen on (port 0: any free one; see `address`).
    """

    def __init__(
        self,
        wrench: Callable[[float], np.ndarray],
        rate: float = 1000.0,
        counts_per_force: float = 1e6,
        counts_per_torque: float = 1e6,
        bind: tuple[str, int] = ("127.0.0.1", 0),
    ) -> None:
        self.wrench, self.period = wrench, 1.0 / rate
        self.scale = np.repeat([counts_per_force, counts_per_torque], 3)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.settimeout(min(self.period, 0.01))
        self.address: tuple[str, int] = self.sock.getsockname()
        self.status = 0
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def _serve(self) -> None:
        client: tuple[str, int] | None = None
        start = time.perf_counter()
        next_time = start
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(64)
                if len(data) == _REQUEST.size:
                    header, command, _ = _REQUEST.unpack(data)
                    if header == HEADER:
                        client = peer if command == COMMAND_START else None
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            now = time.perf_counter()
            if client is not None and now >= next_time:
                counts = np.round(np.asarray(self.wrench(now - start)) * self.scale)
                self.sent += 1
                try:
                    self.sock.sendto(pack_record(self.sent, self.sent, self.status, counts), client)
                except OSError:
                    return
                next_time = now + self.period

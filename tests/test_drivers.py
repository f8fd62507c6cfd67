"""The shared driver layer: addresses, real-time set-up, response times."""

from __future__ import annotations

import os

import numpy as np
import pytest

from cmffc import ConfigError
from cmffc.drivers import realtime
from cmffc.drivers.udp import ResponseTimes, parse_robot_address


def test_a_robot_address_is_resolved_with_or_without_a_port():
    assert parse_robot_address("127.0.0.1:6510") == ("127.0.0.1", 6510)
    assert parse_robot_address("127.0.0.1") == ("127.0.0.1", None)
    assert parse_robot_address("localhost")[0] == "127.0.0.1"
    assert parse_robot_address(None) is None
    with pytest.raises(ConfigError, match=r"--robot '127\.0\.0\.1:0'"):
        parse_robot_address("127.0.0.1:0")
    with pytest.raises(ConfigError, match="cannot resolve"):
        parse_robot_address("no-such-host.invalid")


def test_realtime_reports_what_the_os_refuses_and_never_fails(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    monkeypatch.setattr(
        realtime.ctypes, "CDLL", lambda *a, **k: (_ for _ in ()).throw(OSError("no libc"))
    )
    warnings = realtime.enter_realtime(0)
    assert len(warnings) == 4
    assert "SCHED_FIFO priority 80 refused" in warnings[0]
    assert "CAP_SYS_NICE" in warnings[0]
    assert "cannot pin the loop to core 0" in warnings[1]
    assert "memory not locked" in warnings[2]
    assert "transparent huge pages not disabled" in warnings[3]


def test_realtime_elsewhere_than_linux_is_a_warning(monkeypatch):
    monkeypatch.setattr(realtime.sys, "platform", "darwin")
    (warning,) = realtime.enter_realtime()
    assert "not on Linux" in warning


def test_response_times_keep_their_capacity_and_give_percentiles():
    times = ResponseTimes(4)
    for _ in range(6):
        times.add(0)  # perf_counter_ns() - 0: large, but finite
    assert times.count == 4
    assert np.all(np.isfinite(times.percentiles()))
    assert np.all(np.isnan(ResponseTimes(3).percentiles()))
    assert ResponseTimes(3).summary() == "no cycles"


def test_the_polling_receive_reads_the_clock_once_before_sleeping(monkeypatch):
    # a second clock reading between "is there time to sleep?" and "sleep this long"
    # could fall past the first and hand settimeout a negative time (a soak hit it)
    from cmffc.drivers import udp

    ticks = iter(np.arange(0.0, 10.0, 0.01))
    monkeypatch.setattr(udp.time, "perf_counter", lambda: float(next(ticks)))

    class Socket:
        def __init__(self):
            self.timeouts = []

        def settimeout(self, value):
            if value is not None and value < 0:
                raise ValueError("Timeout value out of range")
            self.timeouts.append(value)

        def setblocking(self, flag):
            pass

    sock = Socket()
    # due 0.015 s, no spin, the clock 0, 0.01, 0.02, ...: one reading after the give-up's
    # leaves 0.005 s to sleep; a third reading would have left -0.005
    assert udp.receive_polling(sock, lambda: b"package", 1.0, 0.015, 0.0) == b"package"
    assert sock.timeouts[0] == pytest.approx(0.005)

"""Stopping a session as people stop programs: Ctrl-C, SIGTERM, and kill -9.

Each driver (rsi, egm, ur) and each emulator runs against its peer in a process of its
own, over loopback and in lock-step (so nothing here depends on the machine's speed). One
of the two is sent a signal mid-session, once its journal shows it is well into the
session. The stopped side must end in order and write its log with every cycle up to the
signal (at least 99 % of those its peer counted) and its end-of-session report; after
kill -9, its journal must hold all but at most the last second of cycles.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from cmffc.stopping import STOP, StopRequested, exit_status, stop_on_signals
from test_rsi_loop import CLI, free_port, wait_for
from test_ur import fresh_host

CYCLE = {"rsi": 0.004, "egm": 0.004, "ur": 0.002}
#: rows a journal may lack after kill -9: one second of cycles (it is flushed each second)
SECOND = {name: round(1.0 / cycle) for name, cycle in CYCLE.items()}
#: rows the stopped side logs before the signal: well into contact (more than a flush)
BEFORE_SIGNAL = 600


def _rows(path: Path) -> int:
    """Data rows in a CSV file being written (the header and a partial last line left out)."""
    if not path.exists():
        return 0
    text = path.read_text()
    return max(0, text.count("\n") - 1)


def _wait_ready(process: subprocess.Popen, marker: str) -> str:
    seen = ""
    while True:
        line = process.stdout.readline()
        if not line:
            raise AssertionError(f"no {marker!r} in:\n{seen}")
        seen += line
        if marker in line:
            return seen


def _start(interface: str, tmp_path: Path) -> tuple[subprocess.Popen, subprocess.Popen]:
    """The client and the emulator of ``interface``, in lock-step, logging into c/ and e/."""
    client_out, emulator_out = str(tmp_path / "c"), str(tmp_path / "e")
    lock = ["--lockstep"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True}
    if interface == "ur":
        host = fresh_host()
        emulator = subprocess.Popen(
            [*CLI, "emulate-ur", "--host", host, "--duration", "60", "--scenario",
             "cmffc-critical", *lock, "--wait", "600", "--out", emulator_out],
            **pipes,
        )  # fmt: skip
        _wait_ready(emulator, "RTDE on")
        client = subprocess.Popen(
            [*CLI, "ur", "cmffc-critical", "--host", host, *lock, "--stop-after", "2",
             "--wait", "60", "--out", client_out],
            **pipes,
        )  # fmt: skip
        return client, emulator
    port = free_port()
    common = [*lock, "--config", _rsi_config()] if interface == "rsi" else lock
    client = subprocess.Popen(
        [*CLI, interface, "cmffc-critical", *common, "--listen", f"127.0.0.1:{port}",
         "--stop-after", "2", "--wait", "600", "--out", client_out],
        **pipes,
    )  # fmt: skip
    _wait_ready(client, "listening on")
    timeout = ["--timeout", "50"] if interface == "rsi" else ["--timeout", "2"]
    emulator = subprocess.Popen(
        [*CLI, f"emulate-{interface}", "--scenario", "cmffc-critical", *common, "--target",
         f"127.0.0.1:{port}", "--duration", "60", *timeout, "--out", emulator_out],
        **pipes,
    )  # fmt: skip
    return client, emulator


def _rsi_config() -> str:
    from importlib import resources

    return str(resources.files("cmffc.drivers.rsi") / "data" / "cmffc_EthernetConfig.xml")


def _log(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")


def _finish(process: subprocess.Popen) -> str:
    out, _ = process.communicate(timeout=300)
    return out


SLOW = pytest.mark.slow  # the other pairings of each kind: the slower tier


@pytest.mark.parametrize(
    ("interface", "signum"),
    [
        ("rsi", signal.SIGINT),
        ("egm", signal.SIGTERM),
        ("ur", signal.SIGINT),
        pytest.param("rsi", signal.SIGTERM, marks=SLOW),
        pytest.param("egm", signal.SIGINT, marks=SLOW),
        pytest.param("ur", signal.SIGTERM, marks=SLOW),
    ],
)
def test_a_driver_stopped_by_a_signal_writes_its_log_and_report(tmp_path, interface, signum):
    client, emulator = _start(interface, tmp_path)
    journal = tmp_path / "c" / f"{interface}-client.csv"
    try:
        wait_for(lambda: _rows(journal) >= BEFORE_SIGNAL, "the client's journal", 300)
        client.send_signal(signum)
        out = _finish(client)
        emulator.send_signal(signal.SIGTERM)  # in lock-step it would wait for an answer
        robot = _finish(emulator)
    finally:
        client.kill()
        emulator.kill()
    assert client.returncode == exit_status(signum) == 128 + signum, out
    name = signal.Signals(signum).name
    assert f"stopped by {name}" in out, out
    log = _log(journal)  # the finished log, written at the orderly end
    answered = _log(tmp_path / "e" / f"{interface}-emulator.csv")["answered"]
    peer = int(np.count_nonzero(answered))  # the cycles the robot got an answer in
    assert peer >= BEFORE_SIGNAL, robot
    assert log.size >= 0.99 * peer, (log.size, peer)
    assert np.all(np.isfinite(log["contact_force"][1:]))
    report = (tmp_path / "c" / f"{interface}-client-report.txt").read_text()
    assert f"stopped by {name}" in report
    assert f"cycles {log.size}," in report
    if interface == "ur":  # the orderly stop: the counter went to -1, the program ended
        assert "the program ended" in robot or "program stopped" in robot, robot


@pytest.mark.parametrize(
    ("interface", "signum"),
    [
        ("egm", signal.SIGINT),
        pytest.param("rsi", signal.SIGTERM, marks=SLOW),
        pytest.param("ur", signal.SIGTERM, marks=SLOW),
    ],
)
def test_an_emulator_stopped_by_a_signal_writes_its_log_and_report(tmp_path, interface, signum):
    client, emulator = _start(interface, tmp_path)
    journal = tmp_path / "e" / f"{interface}-emulator.csv"
    try:
        wait_for(lambda: _rows(journal) >= BEFORE_SIGNAL, "the emulator's journal", 300)
        emulator.send_signal(signum)
        robot = _finish(emulator)
        out = _finish(client)  # it ends when the robot falls silent
    finally:
        client.kill()
        emulator.kill()
    assert emulator.returncode == 128 + signum, robot
    assert f"stopped by {signal.Signals(signum).name}" in robot, robot
    log = _log(journal)
    heard = _log(tmp_path / "c" / f"{interface}-client.csv").size  # the client's cycles
    assert heard >= BEFORE_SIGNAL, out
    assert log.size >= 0.99 * heard, (log.size, heard)
    report = (tmp_path / "e" / f"{interface}-emulator-report.txt").read_text()
    assert "stopped by" in report


@pytest.mark.parametrize(
    ("interface", "side"),
    [
        ("egm", "client"),
        ("rsi", "emulator"),
        pytest.param("rsi", "client", marks=SLOW),
        pytest.param("ur", "client", marks=SLOW),
        pytest.param("egm", "emulator", marks=SLOW),
        pytest.param("ur", "emulator", marks=SLOW),
    ],
)
def test_after_kill_9_the_journal_holds_all_but_the_last_second(tmp_path, interface, side):
    client, emulator = _start(interface, tmp_path)
    killed, peer = (client, emulator) if side == "client" else (emulator, client)
    folder, other = ("c", "e") if side == "client" else ("e", "c")
    journal = tmp_path / folder / f"{interface}-{side}.csv"
    try:
        wait_for(lambda: _rows(journal) >= BEFORE_SIGNAL, f"the {side}'s journal", 300)
        killed.kill()  # SIGKILL: nothing of the process runs after it
        killed.wait(timeout=60)
        if side == "client":
            peer.send_signal(signal.SIGTERM)  # in lock-step it would wait for an answer
        out = _finish(peer)
    finally:
        client.kill()
        emulator.kill()
    assert killed.returncode == -signal.SIGKILL
    log = _log(journal)
    peer_log = _log(
        tmp_path / other / f"{interface}-{'emulator' if side == 'client' else 'client'}.csv"
    )
    counted = int(np.count_nonzero(peer_log["answered"])) if side == "client" else peer_log.size
    assert counted >= BEFORE_SIGNAL, out
    assert log.size >= counted - SECOND[interface], (log.size, counted)
    # the rows it holds are the session's, in order
    assert np.all(np.diff(log["t"]) > 0)


def test_a_signal_cuts_a_long_wait_short_and_a_second_exits_at_once(tmp_path):
    # a client that waits for a robot that never comes: Ctrl-C ends the wait at once
    client = subprocess.Popen(
        [*CLI, "egm", "cmffc-critical", "--listen", f"127.0.0.1:{free_port()}",
         "--wait", "600", "--out", str(tmp_path / "c")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    _wait_ready(client, "listening on")
    client.send_signal(signal.SIGINT)
    out = _finish(client)
    assert client.returncode == 130, out
    assert "stopped by SIGINT (Ctrl-C)" in out
    assert (tmp_path / "c" / "egm-client-report.txt").exists()


def test_the_second_signal_exits_at_once_with_the_same_status():
    # in this process: the first signal only asks; the second leaves through os._exit,
    # so a child process shows it
    code = (
        "import os, signal, time\n"
        "from cmffc.stopping import stop_on_signals\n"
        "with stop_on_signals() as stop:\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    assert stop.requested\n"
        "    print('asked', flush=True)\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    time.sleep(30)\n"
        "print('not reached')\n"
    )
    import sys

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout == "asked\n", done.stdout + done.stderr
    assert done.returncode == 128 + signal.SIGTERM  # the first signal's status
    assert "again: exiting at once" in done.stderr


def test_a_wait_marked_as_such_is_cut_short_by_the_signal():
    import os

    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as stop:
        started = time.monotonic()
        with pytest.raises(StopRequested, match="SIGTERM"), stop.waiting():  # noqa: PT012
            os.kill(os.getpid(), signal.SIGTERM)  # the handler raises inside the wait:
            time.sleep(30)  # this sleep is cut short
        assert time.monotonic() - started < 25
        assert stop.requested
        with pytest.raises(StopRequested):  # a stop asked for: no new wait begins
            stop.__enter__()
    assert not STOP.requested  # cleared when the block ends
    assert signal.getsignal(signal.SIGTERM) is before  # the handler put back


def test_cmffc_simulate_stopped_by_ctrl_c_writes_what_ran(tmp_path):
    from cmffc.scenario import cases as paper

    file = tmp_path / "long.toml"
    file.write_text(
        paper.scenario_text("cmffc-critical").replace("duration = 5.0 ", "duration = 3600.0 ")
    )
    run = subprocess.Popen(
        [*CLI, "simulate", str(file), "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    _wait_ready(run, "Ctrl-C stops it")
    run.send_signal(signal.SIGINT)
    out = _finish(run)
    assert run.returncode == 130, out
    assert "warning: the run was stopped by SIGINT (Ctrl-C) at t = " in out
    log = np.atleast_1d(_log(tmp_path / "o" / "cmffc-critical.csv"))
    assert log.size >= 1
    assert log["t"][-1] < 3600.0 - 1.0  # it did stop early
    assert (tmp_path / "o" / "cmffc-critical.png").exists()


def test_run_loop_ends_after_the_sample_in_which_the_signal_came():
    import os

    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    built = build(paper.scenario("cmffc-critical"))
    step = built.controller.step
    calls = []

    def stepping(sample):
        calls.append(sample.t)
        if len(calls) == 100:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C in the middle of sample 99
        return step(sample)

    built.controller.step = stepping
    with stop_on_signals():
        result = built.run()
    assert result.t.size == 100  # sample 99 done and logged, no sample after it
    assert result.meta["stopped"] == "stopped by SIGINT (Ctrl-C)"
    assert np.all(np.isfinite(result.contact_force))


def test_a_journal_file_holds_whole_rows_at_every_moment(tmp_path):
    # what a kill -9 at any point would leave: whole lines, at most a second's rows behind
    from cmffc.drivers.journal import Journal

    path = tmp_path / "log.csv"
    journal = Journal(path, ("t", "contact_force", "status"), cycle=0.004)  # 250 rows a flush
    for k in range(1000):
        journal.append((k * 0.004, 1.0 / 3.0 + k, "force" if k % 2 else "approach, then x"))
        text = path.read_bytes().decode()
        assert text.endswith("\r\n")
        rows = text.count("\r\n") - 1
        assert k + 1 - rows < journal.flush_every  # behind by less than a second's rows
    journal.close()
    import csv

    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "contact_force", "status"]
    assert len(rows) == 1001
    assert float(rows[8][1]) == 1.0 / 3.0 + 7  # repr(float): read back exactly
    assert rows[1][2] == "approach, then x"  # quoted as the csv module writes it

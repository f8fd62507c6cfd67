"""RSI over loopback UDP: client and emulator in separate processes, and fault handling."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from cmffc import paper
from cmffc.rsi.cli import _scenario, _with_dt
from cmffc.rsi.client import ClientSettings, RsiClient, TagForce
from cmffc.rsi.config import parse_config
from cmffc.rsi.emulator import EmulatorSettings, RobotEmulator
from cmffc.rsi.protocol import parse_sensor_packet
from cmffc.rsi.session import CorrectionLimits
from cmffc.scenario import build, loads

CONFIG_PATH = str(resources.files("cmffc") / "rsi" / "data" / "cmffc_EthernetConfig.xml")
CONFIG = parse_config(Path(CONFIG_PATH).read_bytes(), "shipped.xml")
LIMITS = CorrectionLimits(per_cycle_mm=3.0, per_cycle_deg=0.7, total_mm=50.0, total_deg=10.0)
CLI = [sys.executable, "-m", "cmffc.cli"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def simulated(case_text: str, cycle: float, duration: float) -> np.ndarray:
    spec = _with_dt(loads(case_text), cycle)
    sim = spec.simulation.model_copy(
        update={"servo_substeps": round(cycle / 0.001), "duration": duration}
    )
    return build(spec.model_copy(update={"simulation": sim})).run().force_x


def cpu(index: int) -> list[str]:
    """Pin each process to a core of its own where there are two."""
    return ["--cpu", str(index)] if len(os.sched_getaffinity(0)) >= 2 else []


def run_pair(tmp_path, scenario: str, config: str, cycle_ms: int, mode: str, duration: float):
    port = free_port()
    common = ["--config", config, "--cycle", str(cycle_ms), "--mode", mode]
    client = subprocess.Popen(
        [*CLI, "rsi", scenario, *common, "--listen", f"127.0.0.1:{port}", *cpu(1),
         "--out", str(tmp_path / "c")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    time.sleep(1.5)  # let the client bind before the robot starts sending
    emulator = subprocess.run(
        [*CLI, "emulate-rsi", "--scenario", scenario, *common, "--target", f"127.0.0.1:{port}",
         "--duration", str(duration), *cpu(0), "--out", str(tmp_path / "e")],
        capture_output=True, text=True, timeout=duration + 30,
    )  # fmt: skip
    out, _ = client.communicate(timeout=30)
    data = np.genfromtxt(tmp_path / "e" / "rsi-emulator.csv", delimiter=",", names=True)
    return emulator, client.returncode, out, data


def test_client_and_emulator_reproduce_the_simulator_trace_at_12_ms(tmp_path):
    emulator, code, out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 12, "absolute", 5.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "late 0," in emulator.stdout
    assert "dropped late 0" in out
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.012, 5.0)
    assert data["force_x"].size == reference.size
    # stated tolerance: 1e-4 N (numbers travel as text with 6 decimals of mm and N)
    assert np.max(np.abs(data["force_x"] - reference)) < 1e-4
    assert reference.max() > 1.0  # the run did press the object


def test_relative_corrections_give_the_same_physics(tmp_path):
    emulator, _code, _out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 12, "relative", 3.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert "late 0," in emulator.stdout
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.012, 3.0)
    # relative corrections add each cycle's rounding (1e-6 mm): 1e-3 N over 250 cycles
    assert np.max(np.abs(data["force_x"] - reference)) < 1e-3


def test_a_4_ms_session_answers_nearly_every_cycle(tmp_path):
    emulator, code, out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 4, "absolute", 2.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    # the real-time target (under 0.1 % late) is measured by benchmarks/rsi_soak.py over
    # 10 minutes; a loaded test machine is allowed 1 % here
    assert np.mean(data["answered"] == 0) < 0.01


def test_axis_corrections_drive_the_joint_space_cmffc(tmp_path):
    axis_config = tmp_path / "axis.xml"
    axis_config.write_text(
        Path(CONFIG_PATH).read_text().replace("RKorr.X", "AKorr.A1").replace("RKorr.Y", "AKorr.A2")
        .replace("RKorr.Z", "AKorr.A3").replace("RKorr.A", "AKorr.A4")
        .replace("RKorr.B", "AKorr.A5").replace("RKorr.C", "AKorr.A6")
    )  # fmt: skip
    text = (paper.scenario_text("cmffc-critical").replace('type = "cmffc"', 'type = "cmffc-joint"')
            .replace('type = "resolved-acceleration"', 'type = "computed-torque"'))  # fmt: skip
    scenario = tmp_path / "joint.toml"
    scenario.write_text(text)
    emulator, _code, out, data = run_pair(
        tmp_path, str(scenario), str(axis_config), 12, "absolute", 3.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert "axis corrections (AKorr)" in out
    reference = simulated(text, 0.012, 3.0)
    assert np.max(np.abs(data["force_x"] - reference)) < 1e-3


class FakeRobot:
    """A socket that plays the robot by hand: crafted packets, collected answers."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.target = ("127.0.0.1", port)
        built = _scenario("cmffc-critical", 0.012)
        self.emulator = RobotEmulator(built, CONFIG, self.target,
                                      EmulatorSettings(0.012, "absolute", LIMITS, 1.0))  # fmt: skip
        self.q = built.q0
        self.pose = built.robot.pose(built.q0)

    def packet(self, ipoc: int) -> bytes:
        return self.emulator._packet(ipoc, self.q, self.pose, np.zeros(6), self.q, 0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)

    def answer(self) -> int | None:
        try:
            return parse_sensor_packet(self.sock.recv(65535), CONFIG)[0]
        except TimeoutError:
            return None


def start_client(**overrides):
    port = free_port()
    built = _scenario("cmffc-critical", 0.012)
    settings = ClientSettings(
        0.012, "absolute", LIMITS, stop_after=0.5, wait_first=5.0, **overrides
    )
    client = RsiClient(built, CONFIG, ("127.0.0.1", port), settings, TagForce(CONFIG))
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("report", client.run()))
    thread.start()
    time.sleep(0.2)
    return FakeRobot(port), thread, result


def test_faulty_packets_are_survived_and_counted():
    robot, thread, result = start_client()
    robot.send(robot.packet(1000))
    assert robot.answer() == 1000
    for bad in (b"\x00garbage", b"<Rob>" + b"<a>" * 30 + b"</a>" * 30 + b"<IPOC>1</IPOC></Rob>",
                b'<!DOCTYPE r [<!ENTITY a "b">]><Rob><IPOC>&a;</IPOC></Rob>'):  # fmt: skip
        robot.send(bad)  # malformed, too deep, entities: each one cycle apart
        time.sleep(0.03)
    robot.send(robot.packet(1012))
    assert robot.answer() == 1012  # still serving after malformed packets
    for old in (1012, 1000):  # duplicated, then reordered (older than answered)
        robot.send(robot.packet(old))
        time.sleep(0.03)
    assert robot.answer() is None
    robot.send(robot.packet(1060))  # four packets lost: answered, time from IPOC
    assert robot.answer() == 1060
    for ipoc in (1072, 1084, 1096):  # a burst: only the newest is answered
        robot.send(robot.packet(ipoc))
    assert robot.answer() == 1096
    assert robot.answer() is None
    thread.join(timeout=5)  # the robot stops sending: the client ends by itself
    report = result["report"]
    assert report.malformed == 3
    assert report.out_of_order == 2
    assert report.answered == 4
    assert report.superseded == 2
    assert "stopped sending" in report.stopped
    np.testing.assert_allclose(report.t[:4], [0.0, 0.012, 0.060, 0.096])


def test_an_answer_that_misses_its_deadline_is_never_sent():
    robot, thread, result = start_client(margin=0.012)  # every answer is too late
    for ipoc in (1000, 1012, 1024):
        robot.send(robot.packet(ipoc))
        assert robot.answer() is None
    thread.join(timeout=5)
    assert result["report"].dropped_late == 3
    assert result["report"].answered == 0


def test_a_robot_far_from_the_scenario_start_is_refused():
    robot, thread, _result = start_client()
    robot.q = robot.q + np.radians([5.0, 0, 0, 0, 0, 0])
    errors = []
    original = threading.excepthook
    threading.excepthook = lambda args: errors.append(args.exc_value)
    try:
        robot.send(robot.packet(1000))
        thread.join(timeout=5)
    finally:
        threading.excepthook = original
    assert errors
    assert "start pose" in str(errors[0])


def test_the_emulator_stops_after_timeout_late_answers_in_a_row():
    port = free_port()  # nobody answers there
    out = subprocess.run(
        [*CLI, "emulate-rsi", "--config", CONFIG_PATH, "--cycle", "12", "--target",
         f"127.0.0.1:{port}", "--timeout", "5", "--duration", "5"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 1
    assert "RSI timeout: 6 late answers in a row" in out.stdout
    assert "cycles 6," in out.stdout


def test_the_emulator_enforces_its_correction_limits():
    port = free_port()
    answers = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    answers.bind(("127.0.0.1", port))
    answers.settimeout(2.0)
    built = _scenario("cmffc-critical", 0.012)
    tight = CorrectionLimits(per_cycle_mm=3.0, per_cycle_deg=0.7, total_mm=2.0, total_deg=1.0)
    emulator = RobotEmulator(built, CONFIG, ("127.0.0.1", port),
                             EmulatorSettings(0.012, "absolute", tight, 0.6))  # fmt: skip
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("r", emulator.run()))
    thread.start()
    try:
        while thread.is_alive():
            try:
                data, addr = answers.recvfrom(65535)
            except TimeoutError:
                break
            ipoc = data.split(b"<IPOC>")[1].split(b"<")[0].decode()
            answers.sendto(f'<Sen Type="cmffc"><RKorr X="100" Y="0" Z="0" A="0" B="0" C="0"/>'
                           f"<IPOC>{ipoc}</IPOC></Sen>".encode(), addr)  # fmt: skip
    finally:
        thread.join(timeout=10)
        answers.close()
    report = result["r"]
    assert report.limited > 0
    moved = report.position[: report.cycles, 0] - report.position[0, 0]
    # the robot settles at the 2 mm limit, not at the 100 mm asked for (a 2 mm step in one
    # cycle overshoots a little on the way: that is the servo, not the limit)
    assert moved[-1] == pytest.approx(0.002, abs=1e-5)
    assert moved.max() < 0.004


@pytest.mark.parametrize("bad", [["--cycle", "10"], ["--mode", "sideways"]])
def test_bad_rsi_options_are_one_line_and_status_2(bad):
    command = [*CLI, "emulate-rsi", "--config", CONFIG_PATH, "--target", "127.0.0.1:9", *bad]
    out = subprocess.run([*command, "--duration", "0.1"], capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1

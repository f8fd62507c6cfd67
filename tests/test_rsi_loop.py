"""RSI over loopback UDP: client and emulator in separate processes, and fault handling."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from cmffc.cli.rsi import _scenario, _with_dt
from cmffc.control.types import Diagnostics
from cmffc.drivers.rsi.client import ClientSettings, RsiClient, RsiCycle
from cmffc.drivers.rsi.config import parse_config
from cmffc.drivers.rsi.emulator import EmulatorSettings, RobotEmulator
from cmffc.drivers.rsi.force import TagForce
from cmffc.drivers.rsi.protocol import parse_sensor_packet
from cmffc.drivers.rsi.session import CorrectionLimits
from cmffc.scenario import build, loads
from cmffc.scenario import cases as paper

CONFIG_PATH = str(resources.files("cmffc.drivers.rsi") / "data" / "cmffc_EthernetConfig.xml")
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


def wait_for(condition, what: str, timeout: float = 60.0) -> None:
    """Wait until ``condition()`` holds: a readiness signal, never a guessed sleep."""
    give_up = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > give_up:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


def run_pair(
    tmp_path,
    scenario: str,
    config: str,
    cycle_ms: int,
    mode: str,
    duration: float,
    client_cycle_ms: int | None = None,
    extra: tuple[str, ...] = (),
    stdin_text: str | None = None,
    client_extra: tuple[str, ...] = (),
    emulator_extra: tuple[str, ...] = (),
    command: str = "rsi",
):
    """Client (``cmffc COMMAND``) and emulator in separate processes over loopback, in lock-step.

    The emulator waits for each answer (same packets, physics and code paths otherwise),
    so the trace is the same on an idle and on a loaded machine; the emulator starts
    once the client has said that it listens.
    """
    port = free_port()
    common = ["--config", config, "--mode", mode, "--lockstep", *extra]
    client = subprocess.Popen(
        [
            *CLI,
            command,
            scenario,
            *common,
            *client_extra,
            "--cycle",
            str(client_cycle_ms or cycle_ms),
            "--listen",
            f"127.0.0.1:{port}",
            "--stop-after",
            "2",
            "--wait",  # the emulator builds its scenario first: slow on a loaded machine
            "600",
            "--out",
            str(tmp_path / "c"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        stdin=subprocess.DEVNULL if stdin_text is None else subprocess.PIPE,
    )
    if stdin_text is not None:  # the whole stream at once: its targets say when they apply
        client.stdin.write(stdin_text)
        client.stdin.close()
        client.stdin = None  # communicate() must not flush it
    first = client.stdout.readline()
    while first and "listening on" not in first.splitlines()[-1]:  # warnings come first
        line = client.stdout.readline()
        if not line:
            break
        first += line  # printed once the socket is bound
    assert "listening on" in first, first + client.stdout.read()
    emulator = subprocess.Popen(
        [
            *CLI,
            "emulate-rsi",
            "--scenario",
            scenario,
            *common,
            *emulator_extra,
            "--cycle",
            str(cycle_ms),
            "--target",
            f"127.0.0.1:{port}",
            "--duration",
            str(duration),
            "--timeout",
            "0",
            "--out",
            str(tmp_path / "e"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, _ = client.communicate(timeout=duration * 60 + 120)
    if client.returncode != 0:  # a refused client: the robot would wait for it in vain
        emulator.kill()
    robot_out, robot_err = emulator.communicate(timeout=120)
    emulator = subprocess.CompletedProcess(emulator.args, emulator.returncode, robot_out, robot_err)
    csv = tmp_path / "e" / "rsi-emulator.csv"
    data = np.genfromtxt(csv, delimiter=",", names=True) if csv.exists() else None
    return emulator, client.returncode, first + out, data


def test_client_and_emulator_reproduce_the_simulator_trace_at_12_ms(tmp_path):
    emulator, code, out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 12, "absolute", 2.5
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "late 0," in emulator.stdout
    assert "dropped late 0" in out
    # 2.5 s: the approach, the contact at 1.6 s, the peak and the settling (0.74 s)
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.012, 2.5)
    assert data["contact_force"].size == reference.size
    # stated tolerance: 1e-4 N (numbers travel as text with 6 decimals of mm and N)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert reference.max() > 1.0  # the run did press the object


def test_a_4_ms_session_reproduces_the_simulator_trace(tmp_path):
    emulator, code, out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 4, "absolute", 2.5
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert np.all(data["answered"] == 1)
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.004, 2.5)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert reference.max() > 0.5


def _delayed(tmp_path, command_delay: float, sensor_delay: float) -> tuple[Path, str]:
    """The paper's press with a command and a sensor delay, as a scenario file."""
    import tomli_w

    spec = paper.scenario("cmffc-critical").replace(
        {
            "simulation.command_delay": command_delay,
            "sensor.delay": sensor_delay,
            "sensor.tare_samples": 0,  # an ideal sensor: the tag carries the true wrench
        }
    )
    text = tomli_w.dumps(spec.model_dump(mode="json", exclude_none=True))
    path = tmp_path / "delayed.toml"
    path.write_text(text)
    return path, text


def test_a_delayed_session_reproduces_the_simulator_with_the_same_delay(tmp_path):
    # 8 ms of command delay and 4 ms of sensor delay at 4 ms: the emulator delays the
    # corrections and the force tag as the simulator delays the command and the reading
    path, text = _delayed(tmp_path, 0.008, 0.004)
    emulator, code, out, data = run_pair(tmp_path, str(path), CONFIG_PATH, 4, "absolute", 2.5)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "emulating 8 ms of command delay and 4 ms of sensor delay" in emulator.stdout
    assert "latency assumed: command 8 ms, sensor 4 ms" in out
    reference = simulated(text, 0.004, 2.5)
    undelayed = simulated(paper.scenario_text("cmffc-critical"), 0.004, 2.5)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert np.max(np.abs(reference - undelayed)) > 0.01  # the delay did change the trace


def test_identify_latency_recovers_the_emulator_s_delay_and_bandwidth(tmp_path):
    # the acceptance: 8 ms of command delay at 4 ms, the servo at 50 rad/s
    path, _ = _delayed(tmp_path, 0.008, 0.0)
    emulator, code, out, _ = run_pair(
        tmp_path, str(path), CONFIG_PATH, 4, "absolute", 0.8, command="identify-latency"
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    lag = float(out.split("lag from command to servo")[1].split("ms")[0])
    bandwidth = float(out.split("servo bandwidth")[1].split("rad/s")[0])
    assert abs(lag - 8.0) <= 4.0  # within one cycle (it finds 8 to the servo period)
    assert bandwidth == pytest.approx(50.0, rel=0.1)
    assert "[simulation]\ncommand_delay = " in out
    assert "[servo]\nbandwidth = " in out
    logged = np.genfromtxt(tmp_path / "c" / "latency.csv", delimiter=",", names=True)
    assert np.ptp(logged["command"]) == pytest.approx(5e-4, rel=1e-3)  # the 0.5-mm step


# the slower tier (13 s): a polishing job over RSI is checked fast by the sphere job's test
@pytest.mark.slow
def test_the_polishing_job_runs_over_rsi_against_the_emulator(tmp_path):
    # the shipped plane job with a shorter stroke (0.1 m) to keep the test short; the
    # stroke needs more than the default 50-mm total correction
    scenario = tmp_path / "polish.toml"
    scenario.write_text(_short_stroke("polish-plane-ur5"))
    emulator, code, out, data = run_pair(
        tmp_path,
        str(scenario),
        CONFIG_PATH,
        4,
        "absolute",
        5.0,
        extra=("--max-correction-mm", "250"),
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert np.all(data["answered"] == 1)
    t, force = data["t"], data["contact_force"]
    stroke = (t >= 2.4) & (t <= 4.2)  # inside the stroke (from about 1.8 s to 4.3 s)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[t >= 1.5].min() > 0.0  # no contact loss once pressing
    travel = data["actual_x"][-1] - data["actual_x"][0]
    assert travel == pytest.approx(0.1, abs=0.002)  # the whole stroke, along base x


def _short_stroke(case: str) -> str:
    return (
        paper.scenario_text(case)
        .replace("length = 0.2", "length = 0.1")
        .replace("duration = 7.5", "duration = 5.0")
    )


def test_the_sphere_job_runs_over_rsi_turning_the_tool_with_the_normal(tmp_path):
    scenario = tmp_path / "sphere.toml"
    scenario.write_text(_short_stroke("polish-sphere-ur5"))
    emulator, code, out, data = run_pair(
        tmp_path,
        str(scenario),
        CONFIG_PATH,
        4,
        "absolute",
        5.0,
        extra=("--max-correction-mm", "250", "--max-correction-deg", "45"),
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "limited 0," in out
    t, force = data["t"], data["contact_force"]
    stroke = (t >= 2.4) & (t <= 4.2)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[t >= 1.5].min() > 0.0
    # the client logs the measured force along the normal it controls (it turns too)
    client = np.genfromtxt(tmp_path / "c" / "rsi-client.csv", delimiter=",", names=True)
    inside = (client["t"] >= 2.4) & (client["t"] <= 4.2)
    assert np.sqrt(np.mean((client["contact_force"][inside] - 10.0) ** 2)) <= 0.03 * 10.0
    # 0.1 m along a great circle of R 0.25 m: the tool point moves 0.25 sin(0.4) along x
    travel = data["actual_x"][-1] - data["actual_x"][0]
    assert travel == pytest.approx(0.25 * np.sin(0.1 / 0.25), abs=0.003)


# the slower tier: 25 s; the client's compensation of a raw reading is checked fast over RTDE
@pytest.mark.slow
def test_a_raw_sensor_over_rsi_is_tared_and_gravity_compensated_by_the_client(tmp_path):
    # the emulator sends what the scenario's sensor reads (tool frame, 1.5-kg tool, noise);
    # the client tares, compensates and filters it as the scenario's [sensor] says
    scenario = tmp_path / "sphere.toml"
    scenario.write_text(_short_stroke("polish-sphere-ur5"))
    limits = ("--max-correction-mm", "250", "--max-correction-deg", "45")
    errors = {}
    for name, client in (("compensated", ("--compensate",)), ("raw", ("--force-frame", "tool"))):
        emulator, code, out, data = run_pair(
            tmp_path / name,
            str(scenario),
            CONFIG_PATH,
            4,
            "absolute",
            5.0,
            extra=limits,
            client_extra=client,
            emulator_extra=("--sensor",),
        )
        assert emulator.returncode == 0, emulator.stdout + emulator.stderr
        assert code == 0, out
        t, force = data["t"], data["contact_force"]  # the true normal force
        stroke = (t >= 2.4) & (t <= 4.2)
        errors[name] = np.sqrt(np.mean((force[stroke] - 10.0) ** 2))
        if name == "compensated":
            assert force[t >= 1.5].min() > 0.0
    assert errors["compensated"] <= 0.03 * 10.0
    # the tool's 14.7-N weight, turned with the tool, is read as contact force otherwise
    assert errors["raw"] > 10.0 * errors["compensated"]


# the slower tier: 15 s; targets are checked fast in test_targets and test_polishing
@pytest.mark.slow
def test_a_target_stream_on_stdin_drives_the_tool_over_rsi(tmp_path):
    import json

    text = paper.scenario_text("polish-plane-ur5")
    text = text[: text.index("[path]")] + text[text.index("[simulation]") :]
    text = text.replace("duration = 7.5", "duration = 4.5")
    scenario = tmp_path / "targets.toml"
    scenario.write_text(text)
    built = build(loads(text))
    u = np.array([1.0, 0.0, 0.0])  # along the tilted plane (it turns about base x)
    lines = ["this is no target"]  # counted and skipped; the session goes on
    for k in range(101):  # 30 mm along the surface over 1 s, then 15 N
        position = built.plane.point + 0.03 * (k / 100) * u
        lines.append(json.dumps({"t": 2.0 + k * 0.01, "position": position.tolist()}))
    lines.append(json.dumps({"t": 3.0, "force": 15.0}))
    emulator, code, out, data = run_pair(
        tmp_path,
        str(scenario),
        CONFIG_PATH,
        4,
        "absolute",
        4.5,
        client_extra=("--targets", "stdin"),
        stdin_text="\n".join(lines) + "\n",
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "targets applied 102, rejected 1 (last: target 'this is no target': not JSON" in out
    t, force = data["t"], data["contact_force"]
    travel = data["actual_x"][-1] - data["actual_x"][0]
    assert travel == pytest.approx(0.03, abs=1e-3)
    assert np.mean(force[t >= 4.0]) == pytest.approx(15.0, rel=0.02)
    assert force[t >= 1.5].min() > 0.0


@pytest.mark.slow  # the slower tier, 10 s; the adaptive estimate is checked fast in test_adaptive
def test_a_first_contact_over_rsi_estimates_the_object_for_tuning(tmp_path):
    # the docs' way to tune a real robot: press once with the adaptive policy, read the
    # estimate the client prints, put it in [controller.object_model]
    text = (
        paper.scenario_text("cmffc-critical")
        .replace('damping_policy = "critical"', 'damping_policy = "adaptive"')
        .replace("stiffness = 1000.0", "stiffness = 10000.0")
        .replace("damping = 10.0", "damping = 100.0")
    )
    scenario = tmp_path / "estimate.toml"
    scenario.write_text(text)
    assert loads(text).object.stiffness == 1e4  # the replacement hit the object
    emulator, code, out, _data = run_pair(tmp_path, str(scenario), CONFIG_PATH, 4, "absolute", 3.0)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    line = next(x for x in out.splitlines() if "object estimate (adaptive)" in x)
    km = float(line.split("Km ")[1].split(" ")[0])
    bm = float(line.split("Bm ")[1].split(" ")[0])
    # the joint velocity over RSI is a difference of readings (second order, no lag): at
    # 4 ms the fit of the impact's samples reads Km within 2 % (10200), Bm within 5 % (95.1)
    assert km == pytest.approx(1e4, rel=0.05)
    assert bm == pytest.approx(100.0, rel=0.1)
    log = np.genfromtxt(tmp_path / "c" / "rsi-client.csv", delimiter=",", names=True)
    assert np.isfinite(log["object_stiffness_estimate"]).any()


def test_a_client_at_the_wrong_cycle_is_refused(tmp_path):
    _emulator, code, out, _data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 12, "absolute", 1.0, client_cycle_ms=4
    )
    assert code == 2, out
    assert "advances by 12 ms" in out
    assert "--cycle 12" in out


def test_a_client_that_never_hears_a_robot_fails():
    port = free_port()
    out = subprocess.run(
        [
            *CLI,
            "rsi",
            "cmffc-critical",
            "--cycle",
            "12",
            "--listen",
            f"127.0.0.1:{port}",
            "--wait",
            "0.3",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1
    assert "no robot was heard" in out.stdout


# the slower tier: 5 s
@pytest.mark.slow
def test_relative_corrections_give_the_same_physics(tmp_path):
    emulator, _code, _out, data = run_pair(
        tmp_path, "cmffc-critical", CONFIG_PATH, 12, "relative", 3.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert "late 0," in emulator.stdout
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.012, 3.0)
    # relative corrections add each cycle's rounding (1e-6 mm): 1e-3 N over 250 cycles
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-3


def test_axis_corrections_drive_the_joint_space_cmffc(tmp_path):
    axis_config = tmp_path / "axis.xml"
    axis_config.write_text(
        Path(CONFIG_PATH)
        .read_text()
        .replace("RKorr.X", "AKorr.A1")
        .replace("RKorr.Y", "AKorr.A2")
        .replace("RKorr.Z", "AKorr.A3")
        .replace("RKorr.A", "AKorr.A4")
        .replace("RKorr.B", "AKorr.A5")
        .replace("RKorr.C", "AKorr.A6")
    )
    text = (
        paper.scenario_text("cmffc-critical")
        .replace('type = "cmffc"', 'type = "cmffc-joint"')
        .replace('type = "resolved-acceleration"', 'type = "computed-torque"')
    )
    scenario = tmp_path / "joint.toml"
    scenario.write_text(text)
    emulator, _code, out, data = run_pair(
        tmp_path, str(scenario), str(axis_config), 12, "absolute", 3.0
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert "axis corrections (AKorr)" in out
    reference = simulated(text, 0.012, 3.0)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-3


class FakeRobot:
    """A socket that plays the robot by hand: crafted packets, collected answers."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.target = ("127.0.0.1", port)
        built = _scenario("cmffc-critical", 0.012)
        self.emulator = RobotEmulator(
            built.robot,
            built.plane,
            built.servo,
            built.q0,
            CONFIG,
            self.target,
            EmulatorSettings(0.012, "absolute", LIMITS, 1.0),
        )
        self.q = built.q0
        self.pose = built.robot.pose(built.q0)

    def packet(self, ipoc: int) -> bytes:
        return self.emulator._packet(ipoc, self.q, self.pose, np.zeros(6), self.q, 0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)

    def answer(self) -> int:
        """The next answer's IPOC (waiting as long as a loaded machine may need)."""
        self.sock.settimeout(60.0)
        return parse_sensor_packet(self.sock.recv(65535), CONFIG)[0]

    def nothing_waiting(self) -> bool:
        """No answer has arrived (checked once the client has handled what was sent)."""
        self.sock.setblocking(False)
        try:
            self.sock.recv(65535)
        except BlockingIOError:
            return True
        return False


class Gate:
    """Wraps a controller so that a test can hold one cycle while it sends more packets."""

    def __init__(self, inner) -> None:
        self.inner, self.output = inner, inner.output
        self.armed, self.entered, self.release = False, threading.Event(), threading.Event()

    def reset(self, sample):
        self.inner.reset(sample)

    def diagnostics(self) -> Diagnostics:
        return self.inner.diagnostics()

    def step(self, sample):
        if self.armed:
            self.armed = False
            self.entered.set()
            self.release.wait(60.0)
        return self.inner.step(sample)


def start_client(**overrides):
    port = free_port()
    built = _scenario("cmffc-critical", 0.012)
    settings = ClientSettings(
        0.012, "absolute", LIMITS, stop_after=0.5, wait_first=60.0, **overrides
    )
    gate = Gate(built.controller)
    logic = RsiCycle(
        gate,
        built.robot,
        built.q0,
        CONFIG,
        settings,
        TagForce(CONFIG),
        lambda: built.supervisor.normal,
    )
    client = RsiClient(logic, ("127.0.0.1", port))
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("report", client.run()))
    thread.start()
    assert client.ready.wait(60.0)
    return FakeRobot(port), thread, result, client, gate


def test_a_second_sender_gets_no_answer_and_does_not_move_the_robot():
    """A forger's well-formed packets (the next IPOCs, a 300-N force) are never answered."""

    def session(forge: bool) -> tuple[list[tuple[float, ...]], object]:
        robot, thread, result, client, gate = start_client()
        del gate
        forger = FakeRobot(robot.target[1])
        answers = []
        for k in range(20):
            ipoc = 1000 + 12 * k
            force = 1.0 if k > 5 else 0.0
            wrench = np.array([0, 0, force, 0, 0, 0.0])
            robot.send(robot.emulator._packet(ipoc, robot.q, robot.pose, wrench, robot.q, 0))
            robot.sock.settimeout(60.0)
            answers.append(parse_sensor_packet(robot.sock.recv(65535), CONFIG)[1])
            if forge:
                wrench = np.array([0, 0, 300.0, 0, 0, 0])  # the next IPOC, a 300-N force
                forger.send(
                    forger.emulator._packet(ipoc + 12, robot.q, robot.pose, wrench, robot.q, 0)
                )
                wait_for(lambda k=k: client.report.others == k + 1, "the forger to be counted")
        thread.join(timeout=60)
        assert forger.nothing_waiting()  # nothing ever came back to the forger
        return answers, result["report"]

    clean, _ = session(False)
    forged, report = session(True)
    assert report.others == 20
    assert report.answered == 20
    assert "127.0.0.1:" in report.other_senders[0]
    np.testing.assert_allclose(np.array(forged), np.array(clean), atol=1e-9)


def test_faulty_packets_are_survived_and_counted():
    robot, thread, result, client, gate = start_client()
    robot.send(robot.packet(1000))
    assert robot.answer() == 1000
    bad = (
        b"\x00garbage",
        b"<Rob>" + b"<a>" * 30 + b"</a>" * 30 + b"<IPOC>1</IPOC></Rob>",
        b'<!DOCTYPE r [<!ENTITY a "b">]><Rob><IPOC>&a;</IPOC></Rob>',
    )
    for count, packet in enumerate(bad, 1):  # malformed, too deep, entities: one at a time
        robot.send(packet)
        wait_for(lambda c=count: client.report.malformed == c, "the client to reject it")
    robot.send(robot.packet(1012))
    assert robot.answer() == 1012  # still serving after malformed packets
    for count, old in enumerate((1012, 1000), 1):  # duplicated, then reordered (older)
        robot.send(robot.packet(old))
        wait_for(lambda c=count: client.report.out_of_order == c, "the client to ignore it")
    assert robot.nothing_waiting()
    gate.armed = True
    robot.send(robot.packet(1060))  # four packets lost: answered, time from IPOC
    assert gate.entered.wait(60.0)
    for ipoc in (1072, 1084, 1096):  # a burst while the client computes 1060
        robot.send(robot.packet(ipoc))
    gate.release.set()
    assert robot.answer() == 1060
    assert robot.answer() == 1096  # only the newest of the burst is answered
    thread.join(timeout=60)  # the robot stops sending: the client ends by itself
    assert robot.nothing_waiting()
    report = result["report"]
    assert report.malformed == 3
    assert report.out_of_order == 2
    assert report.answered == 4
    assert report.superseded == 2
    assert "stopped sending" in report.stopped
    np.testing.assert_allclose(report.t[:4], [0.0, 0.012, 0.060, 0.096])


def test_an_answer_that_misses_its_deadline_is_never_sent():
    robot, thread, result, client, _gate = start_client(margin=0.012)  # every answer is late
    for count, ipoc in enumerate((1000, 1012, 1024), 1):
        robot.send(robot.packet(ipoc))
        wait_for(lambda c=count: client.report.dropped_late == c, "the client to drop it")
        assert robot.nothing_waiting()
    thread.join(timeout=60)
    assert result["report"].dropped_late == 3
    assert result["report"].answered == 0


def test_a_robot_far_from_the_scenario_start_is_refused():
    robot, thread, _result, _client, _gate = start_client()
    robot.q = robot.q + np.radians([5.0, 0, 0, 0, 0, 0])
    errors = []
    original = threading.excepthook
    threading.excepthook = lambda args: errors.append(args.exc_value)
    try:
        robot.send(robot.packet(1000))
        thread.join(timeout=60)
    finally:
        threading.excepthook = original
    assert errors
    assert "start pose" in str(errors[0])


def test_the_emulator_stops_after_timeout_late_answers_in_a_row():
    port = free_port()  # nobody answers there
    out = subprocess.run(
        [
            *CLI,
            "emulate-rsi",
            "--config",
            CONFIG_PATH,
            "--cycle",
            "12",
            "--target",
            f"127.0.0.1:{port}",
            "--timeout",
            "5",
            "--duration",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert "RSI timeout: 6 late answers in a row" in out.stdout
    assert "cycles 6," in out.stdout


def test_the_emulator_enforces_its_correction_limits():
    port = free_port()
    answers = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    answers.bind(("127.0.0.1", port))
    answers.settimeout(60.0)
    built = _scenario("cmffc-critical", 0.012)
    tight = CorrectionLimits(per_cycle_mm=3.0, per_cycle_deg=0.7, total_mm=2.0, total_deg=1.0)
    settings = EmulatorSettings(0.012, "absolute", tight, 0.6, lockstep=True)
    emulator = RobotEmulator(
        built.robot, built.plane, built.servo, built.q0, CONFIG, ("127.0.0.1", port), settings
    )
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("r", emulator.run()))
    thread.start()
    try:
        for _ in range(50):  # the 0.6-s run's 50 cycles, each answered in lock-step
            data, addr = answers.recvfrom(65535)
            ipoc = data.split(b"<IPOC>")[1].split(b"<")[0].decode()
            answers.sendto(
                f'<Sen Type="cmffc"><RKorr X="100" Y="0" Z="0" A="0" B="0" C="0"/>'
                f"<IPOC>{ipoc}</IPOC></Sen>".encode(),
                addr,
            )
    finally:
        thread.join(timeout=60)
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
    out = subprocess.run(
        [*command, "--duration", "0.1"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1


def test_a_static_log_recorded_over_rsi_identifies_the_tool(tmp_path):
    # the robot program turns the tool through 10 orientations, 5 cycles still at each;
    # the force element is the raw sensor (tool weight, bias, noise): the recorder holds
    # the robot (zero corrections) and logs the standstills, identify-tool reads the log
    from cmffc.drivers.rsi.force import TagForce
    from cmffc.drivers.rsi.record import Hold, StaticRecorder
    from cmffc.studies.identify import identify_tool, write_static_log
    from cmffc.world.sensor import SimulatedSensor, ToolLoad

    built = _scenario("cmffc-critical", 0.012)
    packets = RobotEmulator(
        built.robot,
        built.plane,
        built.servo,
        built.q0,
        CONFIG,
        ("127.0.0.1", 9),
        EmulatorSettings(0.012, "absolute", LIMITS, 1.0),
    )
    tool = ToolLoad(1.5, np.array([0.01, -0.02, 0.08]))
    sensor = SimulatedSensor(
        tool, np.array([0.8, -0.3, 1.2, 0.02, -0.01, 0.03]), noise=0.05, torque_noise=0.005, seed=3
    )
    recorder = StaticRecorder(TagForce(CONFIG, None, "raw"), built.robot)
    start = built.robot.pose(built.q0)
    settings = ClientSettings(0.012, "absolute", LIMITS, start_tolerance_deg=np.inf)
    cycle = RsiCycle(Hold(start), built.robot, built.q0, CONFIG, settings, recorder)
    rng = np.random.default_rng(1)
    ipoc = 1000
    for _ in range(10):
        q = built.q0 + np.radians(rng.uniform(-40, 40, 6)) * [0.3, 0.3, 0.3, 1, 1, 1]
        for _still in range(5):
            pose = built.robot.pose(q)
            reading = sensor.read(np.zeros(6), pose[:3, :3])
            answer = cycle(packets._packet(ipoc, q, pose, reading, q, 0))
            assert answer is not None
            _, correction = parse_sensor_packet(answer, CONFIG)
            assert np.allclose(correction, 0.0)  # the robot goes where its program says
            ipoc += 12
    assert recorder.count == 10 * 4  # the first cycle at each pose is a move, not still
    log = tmp_path / "static.csv"
    write_static_log(log, *recorder.log())
    from cmffc.studies.identify import read_static_log

    fit = identify_tool(*read_static_log(log))
    assert fit.tool.mass == pytest.approx(1.5, rel=0.02)
    assert np.linalg.norm(fit.tool.center_of_mass - tool.center_of_mass) <= 0.002


# the slower tier: 4 s
@pytest.mark.slow
def test_record_static_holds_the_robot_and_writes_the_log(tmp_path):
    log = tmp_path / "static.csv"
    emulator, code, out, data = run_pair(
        tmp_path,
        "cmffc-critical",
        CONFIG_PATH,
        12,
        "absolute",
        1.0,
        client_extra=("--record-static", str(log)),
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert f"next: cmffc identify-tool {log}" in out
    rows = np.genfromtxt(log, delimiter=",", names=True)
    assert rows.size == data.size - 1  # every cycle but the first is a standstill
    assert np.ptp(data["actual_x"]) < 1e-9  # held: the emulated robot never moved


@pytest.mark.slow  # the slower tier: a mesh part's planned job over RSI, 8 s in lock-step
def test_a_planned_job_on_a_mesh_part_runs_over_rsi(tmp_path):
    pytest.importorskip("trimesh")
    example = Path(__file__).parents[1] / "examples" / "mesh" / "polish-freeform-cl-ur5.toml"
    text = example.read_text().replace("duration = 36.0", "duration = 8.0")
    text = text.replace('"freeform-part.stl"', f'"{example.parent / "freeform-part.stl"}"')
    text = text.replace('"freeform-part.cls"', f'"{example.parent / "freeform-part.cls"}"')
    scenario = tmp_path / "job.toml"
    scenario.write_text(text)
    emulator, code, out, data = run_pair(
        tmp_path,
        str(scenario),
        CONFIG_PATH,
        4,
        "absolute",
        8.0,
        extra=("--max-correction-mm", "250", "--max-correction-deg", "45"),
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    t, force = data["t"], data["contact_force"]
    # the air move to the first row, the approach along its normal, then its strokes
    assert force[t < 2.0].max() == 0.0
    stroke = (t >= 3.5) & (t <= 7.5)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0


@pytest.mark.slow  # the slower tier: the plane job over RSI in lock-step, 7.5 s
def test_a_robot_session_s_log_gives_simulate_s_removal_map(tmp_path):
    # a real session's removal is read from its log after the run (cmffc removal LOG)
    from cmffc.analysis.removal import removal
    from cmffc.cli.removal import read_log
    from cmffc.scenario import build, loads
    from cmffc.scenario.removal import process_of, removal_of

    text = paper.scenario_text("polish-plane-ur5") + (
        '\n[process]\npreston = 1e-12\npad = "flat"\npad_radius = 0.008\nspindle_speed = 600.0\n'
    )
    scenario = tmp_path / "plane.toml"
    scenario.write_text(text)
    emulator, code, out, _data = run_pair(
        tmp_path,
        str(scenario),
        CONFIG_PATH,
        4,
        "absolute",
        7.5,
        extra=("--max-correction-mm", "250"),  # the 0.2-m stroke: past RSI's default 50 mm
        client_extra=("--mcap", str(tmp_path / "session.mcap")),
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    session = read_log(tmp_path / "c" / "rsi-client.csv")
    # the session's MCAP log: a message of each kind per cycle, read by mcap's own reader
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (tmp_path / "session.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        wrenches = [
            d.wrench.force
            for _, channel, _, d in reader.iter_decoded_messages()
            if channel.topic == "/cmffc/contact_wrench"
        ]
    assert len(wrenches) == len(session["t"])
    n = loads(text).object.direction  # the plane's normal is -direction
    n = -np.asarray(n) / np.linalg.norm(n)
    along = np.array([w.x * n[0] + w.y * n[1] + w.z * n[2] for w in wrenches])
    np.testing.assert_allclose(along, np.nan_to_num(session["contact_force"]), atol=1e-9)
    spec = loads(text)
    built = build(spec)
    simulated = built.run().columns()
    expected = removal_of(spec, built.plane, simulated)
    # the session's depth on the same sites
    got = removal(session, built.plane, process_of(spec), expected.sites)
    difference = np.sqrt(np.mean((got.depth - expected.depth) ** 2))
    assert difference <= 0.01 * np.sqrt(np.mean(expected.depth**2))
    assert got.summary().removed_volume == pytest.approx(
        expected.summary().removed_volume, rel=0.01
    )
    # and the command on the session's log writes its map
    rc = subprocess.run(
        [
            *CLI,
            "removal",
            str(tmp_path / "c" / "rsi-client.csv"),
            str(scenario),
            "--out",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert rc.returncode == 0, rc.stdout + rc.stderr
    assert (tmp_path / "r" / "polish-plane-ur5_removal.npz").is_file()

"""Universal Robots over RTDE: the protocol, the emulated controller, the driver, ur-rtde."""

from __future__ import annotations

import functools
import gc
import itertools
import os
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
import pytest

from cmffc.drivers.cycle import CorrectionLimits, CycleSettings
from cmffc.drivers.ur import rtde
from cmffc.drivers.ur.client import OUTPUT_NAMES, UrCycle, UrForce
from cmffc.drivers.ur.program import Program, program_text
from cmffc.exceptions import ConfigError
from cmffc.scenario import cases as paper
from test_rsi_loop import _delayed, _scenario, _short_stroke, simulated

CLI = [sys.executable, "-m", "cmffc.cli"]
LIMITS = CorrectionLimits(per_cycle_mm=1.0, per_cycle_deg=0.5, total_mm=50.0, total_deg=10.0)
_hosts = itertools.count(1)


def fresh_host() -> str:
    """A loopback address of its own (the RTDE port is fixed at 30004 for ur-rtde)."""
    return f"127.0.{os.getpid() % 250 + 1}.{next(_hosts)}"


# ------------------------------------------------------------------ the protocol
def test_a_stream_cuts_packages_split_and_joined_anyhow():
    recipe = rtde.Recipe.of(3, ["timestamp", "actual_q", "robot_mode"], rtde.OUTPUTS)
    one = recipe.pack({"timestamp": 1.5, "actual_q": [0.1] * 6, "robot_mode": 7})
    two = rtde.text_message("hello", "test")
    data = one + two + one
    for cut in (1, 2, 5, len(one), len(one) + 3):
        stream = rtde.Stream()
        packages = stream.feed(data[:cut]) + stream.feed(data[cut:])
        assert [p.kind for p in packages] == [
            rtde.DATA_PACKAGE,
            rtde.TEXT_MESSAGE,
            rtde.DATA_PACKAGE,
        ]
    values = recipe.unpack(packages[0].payload)
    assert values["timestamp"] == 1.5
    assert values["robot_mode"] == 7
    assert values["actual_q"] == pytest.approx((0.1,) * 6)
    # the bytes are the RTDE guide's: big-endian size, type 'U', recipe id, doubles, int32
    assert one[:4] == struct.pack("!HBB", 3 + 1 + 8 + 48 + 4, ord("U"), 3)


def test_a_data_package_of_another_recipe_or_size_is_refused():
    recipe = rtde.Recipe.of(2, ["timestamp"], rtde.OUTPUTS)
    with pytest.raises(rtde.RtdeError, match="recipe 2"):
        recipe.unpack(bytes([5]) + struct.pack("!d", 1.0))
    with pytest.raises(rtde.RtdeError, match="packs 8"):
        recipe.unpack(bytes([2]) + b"\x00" * 4)


def test_the_program_is_filled_in_and_read_back():
    text = program_text(24, 0.002, 0.05, 500, 20)
    assert "{" not in text.split("def cmffc_servo")[1]  # every placeholder filled in
    program = Program.parse(text)
    assert program == Program(24, 20.0, 0.002, 0.05, 500.0)
    assert Program.parse("movej([0, 0, 0, 0, 0, 0])") is None
    with pytest.raises(ConfigError, match="lookahead"):
        program_text(0, 0.002, 0.5, 300, 10)


# ------------------------------------------------------------------ the cycle alone
class Robot:
    """Crafted data packages of the scenario's start pose."""

    def __init__(self, frequency: float = 500.0) -> None:
        self.built = _scenario("cmffc-critical", 1.0 / frequency)
        self.step = 1.0 / frequency
        self.timestamp = 100.0
        self.output = rtde.Recipe.of(1, OUTPUT_NAMES, rtde.OUTPUTS)
        names = ["input_int_register_0"] + [f"input_double_register_{i}" for i in range(6)]
        self.inputs = rtde.Recipe.of(2, names, rtde.INPUTS)
        pose = self.built.robot.pose(self.built.q0)
        self.pose = [*pose[:3, 3].tolist(), *pin.log3(pose[:3, :3]).tolist()]

    def package(self, runtime: int = 2, skip: int = 0, force: float = 0.0) -> bytes:
        self.timestamp += self.step * (1 + skip)
        values = {
            "timestamp": self.timestamp, "actual_q": self.built.q0.tolist(),
            "actual_TCP_pose": self.pose, "actual_TCP_force": [0, 0, force, 0, 0, 0],
            "ft_raw_wrench": [0.0] * 6, "robot_mode": 7, "safety_mode": 1,
            "runtime_state": runtime,
        }  # fmt: skip
        return self.output.pack(values)[3:]  # the payload, as the session hands it over

    def cycle(self, cycle: float | None = None, wait_first: float = 30.0) -> UrCycle:
        b = self.built
        settings = CycleSettings(cycle or self.step, "pose", LIMITS, wait_first=wait_first)
        return UrCycle(
            b.controller, b.robot, b.q0, settings, UrForce(), self.output, self.inputs,
            lambda: b.supervisor.normal,
        )  # fmt: skip


def test_the_cycle_waits_for_the_program_then_counts_its_commands():
    robot = Robot()
    cycle = robot.cycle()
    answer = cycle(robot.package(runtime=1))  # the program is not running yet
    values = robot.inputs.unpack(answer[3:])
    assert values["input_int_register_0"] == 0  # the program waits on it
    assert not cycle.started
    counters = [
        robot.inputs.unpack(cycle(robot.package())[3:])["input_int_register_0"] for _ in range(3)
    ]
    assert counters == [1, 2, 3]
    assert cycle.report.cycles == 3
    # the commanded pose starts at the start pose
    first = robot.inputs.unpack(cycle(robot.package())[3:])
    np.testing.assert_allclose(first["input_double_register_1"], robot.pose[1], atol=1e-3)


def test_a_skipped_package_is_a_longer_step_and_the_frequency_is_checked():
    robot = Robot()
    cycle = robot.cycle()
    for i in range(20):
        cycle(robot.package(skip=1 if i == 5 else 0))
    assert cycle.report.t[5] - cycle.report.t[4] == pytest.approx(0.004)  # skipped one
    assert cycle.report.malformed == 0
    slow = Robot(125.0)
    wrong = slow.cycle(cycle=0.002)  # a client at 500 Hz against a CB3
    for _ in range(16):  # the check needs 16 steps
        wrong(slow.package())
    with pytest.raises(ConfigError, match="--frequency 125"):
        wrong(slow.package())


def test_a_stopped_program_or_a_protective_stop_ends_the_session():
    robot = Robot()
    cycle = robot.cycle()
    cycle(robot.package())
    assert cycle(robot.package(runtime=1)) is None
    assert "program stopped" in cycle.program_ended


def test_a_program_that_never_runs_ends_the_session_with_a_reason():
    robot = Robot()
    cycle = robot.cycle(wait_first=0.1)
    answers = [cycle(robot.package(runtime=1)) for _ in range(60)]  # 0.12 s, never PLAYING
    assert answers[0] is not None
    assert answers[-1] is None
    assert "remote control" in cycle.program_ended


# ------------------------------------------------------------------ over loopback
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS is Linux's")
def test_the_emulator_judges_an_input_by_when_the_kernel_received_it():
    # the emulator's RTDE thread may read an input package late; the kernel's time stamps
    # its arrival, which is what a real controller's window sees
    from cmffc.drivers.udp import timestamped
    from cmffc.drivers.ur.emulator import kernel_arrival

    server = socket.create_server(("127.0.0.1", 0))
    sender = socket.create_connection(server.getsockname())
    receiver, _ = server.accept()
    try:
        timestamped(receiver)
        # Linux turns receive time stamps on for the whole stack in a deferred work item
        # (net_enable_timestamp): a segment that arrives right after the first socket
        # asks may come without one. Wait until a probe comes stamped, as the emulator's
        # sockets are long before a client's first package.
        for _ in range(200):
            sender.sendall(b"probe")
            probe, stamped, _, _ = receiver.recvmsg(100, 64)
            assert probe == b"probe"
            if stamped:
                break
            time.sleep(0.01)
        before = time.perf_counter()
        sender.sendall(b"input package")
        time.sleep(0.5)  # the reading thread is late by at least this
        data, ancillary, _, _ = receiver.recvmsg(100, 64)
        arrival = kernel_arrival(ancillary)
        read = time.perf_counter()
        assert data == b"input package"
        assert ancillary, "no SO_TIMESTAMPNS data on a TCP read"
        # 0.25 s of margin: a pause between the two clock readings makes it later
        assert before <= arrival <= read - 0.25
        assert kernel_arrival([]) >= read  # no time stamp: the time of the call
    finally:
        for s in (sender, receiver, server):
            s.close()


def rtde_request(sock: socket.socket, stream: rtde.Stream, kind: int, payload: bytes = b""):
    """Send an RTDE control package and return its reply's payload (others are skipped)."""
    sock.sendall(rtde.encode(kind, payload))
    while True:
        for p in stream.feed(sock.recv(65536)):
            if p.kind == kind:
                return p.payload


def start_emulator(host: str, *extra: str, duration: float = 5.0) -> subprocess.Popen:
    emulator = subprocess.Popen(
        [*CLI, "emulate-ur", "--host", host, "--duration", str(duration), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    first = emulator.stdout.readline()
    assert "RTDE on" in first, first + emulator.stdout.read()
    return emulator


def run_ur_pair(
    tmp_path, scenario: str, duration: float, extra=(), emulator_extra=(), client_extra=()
):
    """``cmffc ur`` and ``cmffc emulate-ur`` in separate processes over loopback, lock-step."""
    host = fresh_host()
    emulator = start_emulator(
        host, "--scenario", scenario, "--lockstep", "--out", str(tmp_path / "e"),
        "--wait", "600", *extra, *emulator_extra, duration=duration,
    )  # fmt: skip
    client = subprocess.run(
        [*CLI, "ur", scenario, "--host", host, "--lockstep", "--stop-after", "5", "--wait",
         "60", "--out", str(tmp_path / "c"), *extra, *client_extra],
        capture_output=True, text=True, timeout=duration * 60 + 300,
    )  # fmt: skip
    out, _ = emulator.communicate(timeout=300)
    data = np.genfromtxt(tmp_path / "e" / "ur-emulator.csv", delimiter=",", names=True)
    return emulator, out, client, data


@pytest.mark.parametrize("frequency", [500, 125])
def test_client_and_emulator_reproduce_the_simulator_trace(tmp_path, frequency):
    cycle = 1.0 / frequency
    freq = ("--frequency", str(frequency))
    emulator, out, client, data = run_ur_pair(tmp_path, "cmffc-critical", 2.5, extra=freq)
    assert emulator.returncode == 0, out
    assert client.returncode == 0, client.stdout + client.stderr
    assert "late 0," in out
    assert "dropped late 0" in client.stdout
    # 2.5 s: the approach, the contact at 1.6 s, the peak and the settling (0.74 s)
    reference = simulated(paper.scenario_text("cmffc-critical"), cycle, 2.5)
    assert data["contact_force"].size == reference.size
    # stated tolerance: 1e-4 N (poses travel as doubles: m and rotation vectors)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert reference[-1] > 0.9  # the run did press the object (Fd = 1 N)


def test_the_sphere_job_runs_over_rtde(tmp_path):
    scenario = tmp_path / "sphere.toml"
    scenario.write_text(_short_stroke("polish-sphere-ur5"))
    limits = ("--max-correction-mm", "250", "--max-correction-deg", "45")
    emulator, out, client, data = run_ur_pair(tmp_path, str(scenario), 5.0, extra=limits)
    assert emulator.returncode == 0, out
    assert client.returncode == 0, client.stdout + client.stderr
    assert "limited 0," in client.stdout
    t, force = data["t"], data["contact_force"]
    stroke = (t >= 2.4) & (t <= 4.2)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[t >= 1.5].min() > 0.0  # no contact loss once pressing


def test_the_raw_reading_in_ft_raw_wrench_is_compensated_by_the_client(tmp_path):
    # the emulator puts what the scenario's sensor reads (tool frame, 1.5-kg tool, bias,
    # noise) in ft_raw_wrench; --compensate tares, compensates and filters it
    scenario = tmp_path / "sphere.toml"
    scenario.write_text(_short_stroke("polish-sphere-ur5"))
    limits = ("--max-correction-mm", "250", "--max-correction-deg", "45")
    emulator, out, client, data = run_ur_pair(
        tmp_path, str(scenario), 5.0, extra=limits, emulator_extra=("--sensor",),
        client_extra=("--compensate",),
    )  # fmt: skip
    assert emulator.returncode == 0, out
    assert client.returncode == 0, client.stdout + client.stderr
    t, force = data["t"], data["contact_force"]  # the true normal force
    stroke = (t >= 2.4) & (t <= 4.2)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[t >= 1.5].min() > 0.0


# the slower tier: 2.5 s; identify-latency is checked fast over RSI
@pytest.mark.slow
def test_identify_latency_over_rtde_recovers_the_emulator_s_delay(tmp_path):
    path, _ = _delayed(tmp_path, 0.008, 0.0)
    host = fresh_host()
    emulator = start_emulator(
        host, "--scenario", str(path), "--lockstep", "--wait", "600", duration=0.8
    )
    client = subprocess.run(
        [*CLI, "identify-latency", str(path), "--interface", "ur", "--host", host,
         "--cycle", "2", "--lockstep", "--stop-after", "5", "--wait", "60"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    out, _ = emulator.communicate(timeout=300)
    assert emulator.returncode == 0, out
    assert client.returncode == 0, client.stdout + client.stderr
    lag = float(client.stdout.split("lag from command to servo")[1].split("ms")[0])
    bandwidth = float(client.stdout.split("servo bandwidth")[1].split("rad/s")[0])
    assert abs(lag - 8.0) <= 2.0  # within one cycle
    assert bandwidth == pytest.approx(50.0, rel=0.1)


def test_no_robot_heard_exits_1():
    out = subprocess.run(
        [*CLI, "ur", "cmffc-critical", "--host", fresh_host(), "--wait", "0.5"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 1
    assert "no robot was heard" in out.stdout


def test_a_client_at_another_frequency_is_refused_by_the_controller_version():
    host = fresh_host()
    emulator = start_emulator(host, "--frequency", "125", "--wait", "20")
    try:
        out = subprocess.run(
            [*CLI, "ur", "cmffc-critical", "--host", host, "--frequency", "500"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        emulator.kill()
        emulator.communicate()
    assert out.returncode != 0
    assert "--frequency 125" in out.stdout + out.stderr


def test_the_watchdog_stops_the_program_when_the_client_goes_quiet():
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "60")
    try:
        sock = socket.create_connection((host, 30004), timeout=10)
        stream = rtde.Stream()

        request = functools.partial(rtde_request, sock, stream)

        request(rtde.REQUEST_PROTOCOL_VERSION, struct.pack("!H", 2))
        names = ["input_int_register_0"] + [f"input_double_register_{i}" for i in range(6)]
        reply = request(rtde.SETUP_INPUTS, rtde.join(names))
        inputs = rtde.Recipe(reply[0], tuple(names), tuple(rtde.split_names(reply[1:])))
        assert request(rtde.START) == b"\x01"
        with socket.create_connection((host, 30002), timeout=10) as script:
            script.sendall(program_text(0, 0.002, 0.03, 300, 10).encode())
        robot = Robot()
        pose = dict(zip(names[1:], robot.pose, strict=True))
        for counter in range(1, 51):  # 0.1 s of commands at the start pose, then nothing
            try:
                sock.sendall(inputs.pack({"input_int_register_0": counter, **pose}))
            except (BrokenPipeError, ConnectionResetError):
                break  # on a loaded machine this loop may be slower than the watchdog
            time.sleep(0.002)
        out, _ = emulator.communicate(timeout=120)
        sock.close()
    finally:
        emulator.kill()
    assert emulator.returncode == 1
    assert "RTDE watchdog: input_int_register_0 not updated" in out


def test_in_lockstep_an_answer_from_before_the_program_ran_is_not_the_first_cycle_s():
    # a client busy sending the program reads the packages it missed and answers the newest,
    # an idle one, with the counter 0; that answer may arrive after the program's first
    # package: taken as its answer, every later answer would pair with the package before
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "60", "--lockstep", "--frequency", "125")
    try:
        sock = socket.create_connection((host, 30004), timeout=10)
        stream = rtde.Stream()
        waiting: list = []

        request = functools.partial(rtde_request, sock, stream)

        def next_package(timeout):
            sock.settimeout(timeout)
            try:
                while not waiting:
                    waiting.extend(
                        p for p in stream.feed(sock.recv(65536)) if p.kind == rtde.DATA_PACKAGE
                    )
            except TimeoutError:
                return None
            return output.unpack(waiting.pop(0).payload)

        request(rtde.REQUEST_PROTOCOL_VERSION, struct.pack("!H", 2))
        out_names = ["timestamp", "runtime_state"]
        reply = request(rtde.SETUP_OUTPUTS, struct.pack("!d", 125.0) + rtde.join(out_names))
        output = rtde.Recipe(reply[0], tuple(out_names), tuple(rtde.split_names(reply[1:])))
        names = ["input_int_register_0"] + [f"input_double_register_{i}" for i in range(6)]
        reply = request(rtde.SETUP_INPUTS, rtde.join(names))
        inputs = rtde.Recipe(reply[0], tuple(names), tuple(rtde.split_names(reply[1:])))
        assert request(rtde.START) == b"\x01"
        with socket.create_connection((host, 30002), timeout=10) as script:
            script.sendall(program_text(0, 0.008, 0.03, 300, 10).encode())
        pose = dict(zip(names[1:], Robot().pose, strict=True))
        first = next_package(30.0)
        while first is not None and first["runtime_state"] != 2:  # PLAYING
            first = next_package(30.0)  # the idle packages: not answered
        assert first is not None, "the program never ran"
        sock.sendall(inputs.pack({"input_int_register_0": 0, **pose}))  # the stale answer
        assert next_package(0.5) is None, "the stale answer moved the emulator on a cycle"
        sock.sendall(inputs.pack({"input_int_register_0": 1, **pose}))  # the first's answer
        second = next_package(30.0)
        assert second is not None
        assert second["timestamp"] == pytest.approx(first["timestamp"] + 0.008)
        sock.sendall(inputs.pack({"input_int_register_0": -1, **pose}))  # the end
        sock.close()
    finally:
        emulator.kill()
        emulator.communicate(timeout=60)


# ------------------------------------------------------------------ code written by others
def ur_rtde(module: str):
    """ur-rtde's module (cmffc[ur]); the test is skipped where ur-rtde has no wheel."""
    return pytest.importorskip(module, reason="ur-rtde (cmffc[ur]) has no wheel for this Python")


def test_ur_rtde_reads_the_emulator_at_500_hz(tmp_path):
    rtde_receive = ur_rtde("rtde_receive")
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "20")
    variables = ["timestamp", "actual_q", "actual_TCP_pose", "actual_TCP_force", "runtime_state"]
    try:
        receive = rtde_receive.RTDEReceiveInterface(host, 500.0, variables)
        assert receive.startFileRecording(
            str(tmp_path / "rec.csv"), ["timestamp", "actual_TCP_pose"]
        )
        time.sleep(1.0)
        receive.stopFileRecording()
        pose = receive.getActualTCPPose()
        receive.disconnect()
    finally:
        emulator.kill()
        emulator.communicate()
    data = np.genfromtxt(tmp_path / "rec.csv", delimiter=",", names=True)
    # ur-rtde records its newest state on its own 500-Hz clock, so a phase slip between
    # its clock and the packages shows as a repeat and a skip, and a loaded machine
    # skips more: what holds anywhere is that every timestamp it decoded is one of the
    # emulator's (a multiple of 2 ms), that they never go back, and that it kept up
    # with a stream (each package is counted one by one in the next test)
    steps = np.diff(data["timestamp"])
    assert steps.size > 100
    np.testing.assert_allclose(steps / 0.002, np.round(steps / 0.002), atol=1e-6)
    assert steps.min() >= 0.0
    distinct = np.unique(np.round(data["timestamp"] / 0.002))
    assert distinct.size > 100  # of about 500 in the second recorded
    built = _scenario("cmffc-critical", 0.002)
    start = built.robot.pose(built.q0)
    np.testing.assert_allclose(pose[:3], start[:3, 3], atol=1e-9)
    np.testing.assert_allclose(pin.exp3(np.array(pose[3:])), start[:3, :3], atol=1e-9)


def read_timestamps(host: str, frequency: float, packages: int) -> np.ndarray:
    """The timestamps of ``packages`` data packages, read one by one from the socket.

    A reader of its own, written from the RTDE guide here and not from cmffc's driver,
    that keeps every package: ur-rtde's getters and recording keep the newest only.
    """
    with socket.create_connection((host, 30004), timeout=10) as sock:
        buffer = b""

        def package() -> tuple[int, bytes]:
            nonlocal buffer
            while len(buffer) < 3 or len(buffer) < struct.unpack("!H", buffer[:2])[0]:
                buffer += sock.recv(65536)
            size, kind = struct.unpack("!HB", buffer[:3])
            payload, buffer = buffer[3:size], buffer[size:]
            return kind, payload

        sock.sendall(struct.pack("!HBH", 5, ord("V"), 2))
        assert package() == (ord("V"), b"\x01")
        names = b"timestamp"
        sock.sendall(struct.pack("!HBd", 3 + 8 + len(names), ord("O"), frequency) + names)
        kind, payload = package()
        assert (kind, payload[1:]) == (ord("O"), b"DOUBLE")
        sock.sendall(struct.pack("!HB", 3, ord("S")))
        assert package() == (ord("S"), b"\x01")
        out = []
        while len(out) < packages:
            kind, payload = package()
            if kind == ord("U"):
                out.append(struct.unpack("!Bd", payload)[1])
    return np.array(out)


def test_every_package_advances_the_timestamp_by_its_recipe_s_period():
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "20")
    try:
        fast = read_timestamps(host, 500.0, 300)
        slow = read_timestamps(host, 125.0, 50)  # a divisor of the controller's rate
    finally:
        emulator.kill()
        emulator.communicate()
    np.testing.assert_allclose(np.diff(fast), 0.002, atol=1e-9)
    np.testing.assert_allclose(np.diff(slow), 0.008, atol=1e-9)


def test_an_unknown_output_is_not_found_and_the_dashboard_reports_the_state():
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "20")
    try:
        with socket.create_connection((host, 30004), timeout=10) as sock:
            names = b"timestamp,no_such_variable,"  # ur-rtde 1.6.5's trailing comma
            sock.sendall(struct.pack("!HBH", 5, ord("V"), 2))
            sock.recv(100)
            sock.sendall(struct.pack("!HBd", 3 + 8 + len(names), ord("O"), 500.0) + names)
            reply = sock.recv(100)
        assert reply[2:3] == b"O"
        assert reply[3] == 0  # refused
        assert reply[4:] == b"DOUBLE,NOT_FOUND"  # the empty name ignored
        with socket.create_connection((host, 29999), timeout=10) as dash:
            lines = dash.makefile("rw", newline="\n")
            assert lines.readline().startswith("Connected: Universal Robots Dashboard Server")
            for command, reply in (
                ("robotmode", "Robotmode: RUNNING"),
                ("programState", "STOPPED <unnamed>"),
                ("safetystatus", "Safetystatus: NORMAL"),
            ):
                lines.write(command + "\n")
                lines.flush()
                assert lines.readline().strip() == reply
    finally:
        emulator.kill()
        emulator.communicate()


def test_ur_rtde_watches_the_arm_move_along_the_approach_while_cmffc_drives_it(tmp_path):
    rtde_receive = ur_rtde("rtde_receive")
    host = fresh_host()
    emulator = start_emulator(host, "--wait", "60", "--lockstep", duration=3.0)
    client = subprocess.Popen(
        [*CLI, "ur", "cmffc-critical", "--host", host, "--lockstep", "--stop-after", "5"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        receive = rtde_receive.RTDEReceiveInterface(host, 500.0, ["timestamp", "actual_TCP_pose"])
        assert receive.startFileRecording(
            str(tmp_path / "rec.csv"), ["timestamp", "actual_TCP_pose"]
        )
        out, _ = client.communicate(timeout=600)
        receive.stopFileRecording()
        receive.disconnect()
    finally:
        emulator.kill()
        emulator.communicate()
        client.kill()
    assert client.returncode == 0, out
    data = np.genfromtxt(tmp_path / "rec.csv", delimiter=",", names=True)
    position = np.column_stack([data[f"actual_TCP_pose_{i}"] for i in range(3)])
    height = position @ _scenario("cmffc-critical", 0.002).plane.normal  # above the part
    assert height.max() - height.min() > 1e-3  # it moved along the approach
    assert height[-1] < height[0] - 1e-3  # towards the part, against its normal


def test_ur_rtde_io_is_refused_the_registers_cmffc_holds_and_takes_the_upper_range():
    # ur-rtde's IO interface asks for input registers 18..23 (lower range) or 42..47
    # (upper); cmffc's program holds 18..24 here, so the lower range is IN_USE
    rtde_io = ur_rtde("rtde_io")
    host = fresh_host()
    # a session longer than the test: it is ended by a signal once the registers are
    # checked (a lock-step session of 2 s had ended, in about 0.2 s, before the second
    # interface could connect, once cmffc's cycle and plant had become faster)
    emulator = start_emulator(host, "--wait", "60", "--lockstep", duration=600.0)
    client = subprocess.Popen(
        [*CLI, "ur", "cmffc-critical", "--host", host, "--lockstep", "--stop-after", "5",
         "--registers", "18"],  # ur-rtde's IO interface claims 18..23 in its lower range
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        give_up = time.monotonic() + 120
        while "RTDE at" not in (line := client.stdout.readline()) and time.monotonic() < give_up:
            assert line, "cmffc ur ended before it was set up"
        with pytest.raises(RuntimeError):
            rtde_io.RTDEIOInterface(host, False, False)  # ur-rtde's lower range: IN_USE
        # the refused interface's connection holds the inputs it did get (the standard
        # outputs' masks) until it is gone, as on a real controller; wait for that
        gc.collect()
        give_up, upper = time.monotonic() + 60, None
        while upper is None:
            try:
                upper = rtde_io.RTDEIOInterface(host, False, True)  # the upper range is free
            except RuntimeError:
                if time.monotonic() > give_up:
                    raise
                time.sleep(0.2)
        assert upper.setStandardDigitalOut(1, True)
        upper.disconnect()
        emulator.send_signal(signal.SIGTERM)  # the robot ends the session in order
        out, _ = client.communicate(timeout=600)
    finally:
        emulator.kill()
        emulator.communicate()
        client.kill()
    assert client.returncode == 0, out

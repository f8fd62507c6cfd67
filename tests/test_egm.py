"""ABB EGM: messages, the cycle, client and emulator over loopback, and abb-robot-client."""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import threading

import numpy as np
import pinocchio as pin
import pytest
from pinocchio import exp3

pytest.importorskip("google.protobuf")

from cmffc.drivers.cycle import CorrectionLimits, CycleSettings
from cmffc.drivers.egm.client import EgmClient, EgmCycle, EgmForce, pose_from_egm, pose_to_egm
from cmffc.drivers.egm.messages import MESSAGES, EgmRobot, EgmSensor
from cmffc.exceptions import ConfigError
from cmffc.scenario import cases as paper
from test_rsi_loop import (
    CLI,
    _delayed,
    _scenario,
    _short_stroke,
    free_port,
    simulated,
    wait_for,
)

LIMITS = CorrectionLimits(per_cycle_mm=3.0, per_cycle_deg=0.7, total_mm=50.0, total_deg=10.0)
HEADER = MESSAGES["EgmHeader"]
DATA = HEADER.MessageType.Value("MSGTYPE_DATA")
CORRECTION = HEADER.MessageType.Value("MSGTYPE_CORRECTION")


# ------------------------------------------------------------------ the messages
def test_the_messages_are_those_of_abb_robot_client():
    # a proto built from a descriptor written out by hand, checked against the generated
    # module of a package written by others: field names, numbers, labels, types
    theirs = pytest.importorskip("abb_robot_client._egm_protobuf.egm_pb2")
    from google.protobuf import descriptor_pb2

    def fields(descriptor) -> list[tuple]:
        proto = descriptor_pb2.DescriptorProto()
        descriptor.CopyToProto(proto)
        return [
            (f.name, f.number, f.label, f.type, f.type_name, f.default_value) for f in proto.field
        ]

    for name, ours in MESSAGES.items():
        assert fields(ours.DESCRIPTOR) == fields(theirs.DESCRIPTOR.message_types_by_name[name])
    assert set(MESSAGES) == set(theirs.DESCRIPTOR.message_types_by_name)
    # and a message one side writes, the other reads
    sent = EgmRobot()
    sent.header.seqno, sent.header.tm, sent.header.mtype = 7, 4_000_000_000, DATA
    sent.feedBack.joints.joints.extend([1.0, -2.0, 3.0, 0.5, 0.25, -0.125])
    sent.measuredForce.fcActive = True
    sent.measuredForce.force.extend([0.0, 0.0, 12.5, 0.0, 0.0, 0.0])
    read = theirs.EgmRobot.FromString(sent.SerializeToString())
    assert read.header.tm == 4_000_000_000
    assert list(read.feedBack.joints.joints) == [1.0, -2.0, 3.0, 0.5, 0.25, -0.125]
    assert read.measuredForce.fcActive
    assert read.measuredForce.force[2] == 12.5


def test_a_pose_goes_out_as_a_unit_quaternion_and_comes_back():
    rng = np.random.default_rng(3)
    for _ in range(20):
        axis = rng.normal(size=3)
        angle = rng.uniform(0, math.pi)
        pose = np.eye(4)
        pose[:3, :3] = exp3(axis / np.linalg.norm(axis) * angle)
        pose[:3, 3] = rng.uniform(-1, 1, 3)
        message = MESSAGES["EgmPose"]()
        pose_to_egm(pose, message)
        q = message.orient
        assert math.isclose(q.u0**2 + q.u1**2 + q.u2**2 + q.u3**2, 1.0, rel_tol=1e-12)
        assert q.u0 >= 0.0
        assert not message.HasField("euler")  # the proto prefers Euler angles: never sent
        np.testing.assert_allclose(pose_from_egm(message), pose, atol=1e-12)


def test_the_quaternion_is_pinocchio_s_in_every_branch_of_the_conversion():
    # written out in floats for speed: checked against Pinocchio's, up to the sign, on
    # rotations whose largest component is each of w, x, y, z (angles near and at pi)
    rng = np.random.default_rng(11)
    rotations = [exp3(np.array(v) * math.pi) for v in np.eye(3)]  # half turns: w = 0
    for _ in range(200):
        axis = rng.normal(size=3)
        rotations.append(exp3(axis / np.linalg.norm(axis) * rng.uniform(0, math.pi)))
    for rotation in rotations:
        pose = np.eye(4)
        pose[:3, :3] = rotation
        message = MESSAGES["EgmPose"]()
        pose_to_egm(pose, message)
        ours = np.array(
            [message.orient.u0, message.orient.u1, message.orient.u2, message.orient.u3]
        )
        theirs = pin.Quaternion(rotation)
        theirs = np.array([theirs.w, theirs.x, theirs.y, theirs.z])
        assert min(np.abs(ours - theirs).max(), np.abs(ours + theirs).max()) < 1e-12
        # and back: Pinocchio's matrix of our quaternion, then ours of a scaled one
        np.testing.assert_allclose(pin.Quaternion(*ours).matrix(), rotation, atol=1e-12)
        message.orient.u0, message.orient.u1 = 3.0 * ours[0], 3.0 * ours[1]
        message.orient.u2, message.orient.u3 = 3.0 * ours[2], 3.0 * ours[3]
        np.testing.assert_allclose(pose_from_egm(message)[:3, :3], rotation, atol=1e-12)


# ------------------------------------------------------------------ the cycle alone
class Robot:
    """Crafted EgmRobot messages for the scenario's start pose."""

    def __init__(self, cycle_ms: int = 4, tm: int = 2**32 - 10) -> None:
        self.built = _scenario("cmffc-critical", cycle_ms / 1000)
        self.seqno, self.tm, self.step = 0, tm, cycle_ms
        self.q = self.built.q0.copy()
        self.pose = self.built.robot.pose(self.q)

    def message(self, force: float = 0.0, active: bool = True, pose=None) -> bytes:
        m = EgmRobot()
        self.seqno += 1
        m.header.seqno, m.header.tm, m.header.mtype = self.seqno, self.tm % 2**32, DATA
        self.tm += self.step
        m.feedBack.joints.joints.extend(np.degrees(self.q).tolist())
        pose_to_egm(self.pose if pose is None else pose, m.feedBack.cartesian)
        m.measuredForce.fcActive = active
        m.measuredForce.force.extend([0.0, 0.0, force, 0.0, 0.0, 0.0])
        return m.SerializeToString()


def cycle_for(robot: Robot, cycle: float = 0.004, **settings) -> EgmCycle:
    b = robot.built
    return EgmCycle(
        b.controller,
        b.robot,
        b.q0,
        CycleSettings(cycle, "pose", LIMITS, **settings),
        EgmForce(),
        lambda: b.supervisor.normal,
    )


def test_the_cycle_answers_with_a_correction_through_the_wrap_of_tm():
    robot = Robot(tm=2**32 - 10)  # the third message's tm wraps past 2^32
    cycle = cycle_for(robot)
    answers = [EgmSensor.FromString(cycle(robot.message())) for _ in range(6)]
    assert [a.header.seqno for a in answers] == [1, 2, 3, 4, 5, 6]  # cmffc's own
    assert all(a.header.mtype == CORRECTION for a in answers)
    assert all(a.planned.HasField("cartesian") for a in answers)
    assert not any(a.planned.cartesian.HasField("euler") for a in answers)
    np.testing.assert_allclose(cycle.report.t[:6], np.arange(6) * 0.004, atol=1e-12)
    first = pose_from_egm(answers[0].planned.cartesian)
    np.testing.assert_allclose(first[:3, 3], robot.pose[:3, 3], atol=1e-9)  # starts still


def test_the_cycle_ignores_duplicates_and_counts_them():
    robot = Robot()
    cycle = cycle_for(robot)
    data = robot.message()
    assert cycle(data) is not None
    assert cycle(data) is None  # the same seqno again
    assert cycle.report.out_of_order == 1
    assert cycle(b"\x08\x01garbage") is None
    assert cycle.report.malformed == 1


def test_a_robot_at_another_cycle_is_refused_by_its_tm():
    robot = Robot(cycle_ms=8)
    cycle = cycle_for(robot)  # the client was told 4 ms
    for _ in range(16):  # the first message and 15 steps of 8 ms
        cycle(robot.message())
    with pytest.raises(ConfigError, match=r"advances by 8 ms.*give --cycle 8"):
        cycle(robot.message())  # the 16th step decides


def test_the_older_proto_is_recognised_not_read_as_no_force():
    robot = Robot()
    cycle = cycle_for(robot)
    m = EgmRobot.FromString(robot.message())
    m.ClearField("measuredForce")
    old = b"".join(b"\x09" + struct.pack("<d", v) for v in (0, 0, 5.0, 0, 0, 0))
    data = m.SerializeToString() + b"\x4a" + bytes([len(old)]) + old  # force = 1, the old way
    with pytest.raises(ConfigError, match=r"older egm\.proto"):
        cycle(data)


def test_force_control_inactive_means_no_reading():
    robot = Robot()
    cycle = cycle_for(robot)
    cycle(robot.message(force=5.0, active=False))
    assert cycle.force.inactive == 1
    assert cycle.report.status[0] == "sensor-fault"  # the guard holds the tool


def test_a_frame_set_up_otherwise_is_refused_before_the_robot_moves():
    robot = Robot()
    cycle = cycle_for(robot)
    shifted = robot.pose.copy()
    shifted[:3, 3] += [0.0, 0.0, 0.1]  # a work object 100 mm off
    with pytest.raises(ConfigError, match="correction frame, tool and work object"):
        cycle(robot.message(pose=shifted))


# ------------------------------------------------------------------ one robot per session
def test_a_second_sender_gets_no_answer_and_does_not_move_the_robot():
    """A forger's well-formed messages (next seqnos, 300 N) are counted, never answered."""

    def session(forge: bool) -> tuple[list[bytes], object]:
        port = free_port()
        robot, forger = Robot(), Robot()
        # lock-step and a long silence: on a loaded machine neither a late answer nor a
        # slow test thread may end the session (the forger is what is measured)
        cycle = cycle_for(robot, stop_after=3.0, lockstep=True)
        client = EgmClient(cycle, ("127.0.0.1", port))
        result: dict = {}
        thread = threading.Thread(target=lambda: result.setdefault("r", client.run()))
        thread.start()
        assert client.ready.wait(60)
        a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        a.settimeout(60)
        answers = []
        for k in range(20):
            a.sendto(robot.message(force=1.0 if k > 5 else 0.0), ("127.0.0.1", port))
            answers.append(a.recv(65535))
            if forge:
                forger.seqno, forger.tm = robot.seqno, robot.tm - robot.step  # the next ones
                b.sendto(forger.message(force=300.0), ("127.0.0.1", port))
                wait_for(lambda k=k: client.report.others == k + 1, "the forger to be counted")
        thread.join(timeout=60)
        b.setblocking(False)
        with pytest.raises(BlockingIOError):
            b.recv(65535)  # nothing ever came back to the forger
        a.close()
        b.close()
        return answers, result["r"]

    clean, _ = session(False)
    forged, report = session(True)
    assert report.others == 20
    assert report.answered == 20
    for x, y in zip(clean, forged, strict=True):
        p, q = EgmSensor.FromString(x), EgmSensor.FromString(y)
        np.testing.assert_allclose(
            pose_from_egm(q.planned.cartesian), pose_from_egm(p.planned.cartesian), atol=1e-12
        )


# ------------------------------------------------------------------ client and emulator
def run_egm_pair(
    tmp_path,
    scenario: str,
    duration: float,
    extra=(),
    emulator_extra=(),
    command=("egm",),
    client_extra=(),
):
    """``cmffc egm`` and ``cmffc emulate-egm`` in separate processes over loopback, lock-step."""
    port = free_port()
    common = ["--lockstep", *extra]
    client = subprocess.Popen(
        [*CLI, *command, scenario, *common, *client_extra, "--listen", f"127.0.0.1:{port}",
         "--stop-after", "2",
         "--wait", "600", "--out", str(tmp_path / "c")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    first = client.stdout.readline()
    while first and "listening on" not in first.splitlines()[-1]:  # warnings come first
        line = client.stdout.readline()
        if not line:
            break
        first += line
    assert "listening on" in first, first + client.stdout.read()
    emulator = subprocess.run(
        [*CLI, "emulate-egm", "--scenario", scenario, *common, *emulator_extra, "--target",
         f"127.0.0.1:{port}", "--duration", str(duration), "--timeout", "600",
         "--out", str(tmp_path / "e")],
        capture_output=True, text=True, timeout=duration * 60 + 300,
    )  # fmt: skip
    out, _ = client.communicate(timeout=300)
    data = np.genfromtxt(tmp_path / "e" / "egm-emulator.csv", delimiter=",", names=True)
    return emulator, client.returncode, first + out, data


def test_client_and_emulator_reproduce_the_simulator_trace_at_4_ms(tmp_path):
    emulator, code, out, data = run_egm_pair(tmp_path, "cmffc-critical", 2.5)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "late 0," in emulator.stdout
    assert "dropped late 0" in out
    assert "other senders 0" in out
    # 2.5 s: the approach, the contact at 1.6 s, the peak and the settling (0.74 s)
    reference = simulated(paper.scenario_text("cmffc-critical"), 0.004, 2.5)
    assert data["contact_force"].size == reference.size
    # stated tolerance: 1e-4 N (poses travel as doubles in mm and quaternions)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert reference[-1] > 0.9  # the run did press the object (Fd = 1 N)


def test_the_sphere_job_runs_over_egm(tmp_path):
    scenario = tmp_path / "sphere.toml"
    scenario.write_text(_short_stroke("polish-sphere-ur5"))
    limits = ("--max-correction-mm", "250", "--max-correction-deg", "45")
    emulator, code, out, data = run_egm_pair(tmp_path, str(scenario), 5.0, extra=limits)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "limited 0," in out
    t, force = data["t"], data["contact_force"]
    stroke = (t >= 2.4) & (t <= 4.2)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[t >= 1.5].min() > 0.0  # no contact loss once pressing
    travel = data["actual_x"][-1] - data["actual_x"][0]
    assert travel == pytest.approx(0.25 * np.sin(0.1 / 0.25), abs=0.003)


def test_no_robot_heard_exits_1(tmp_path):
    out = subprocess.run(
        [*CLI, "egm", "cmffc-critical", "--listen", f"127.0.0.1:{free_port()}", "--wait", "0.3"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 1
    assert "no robot was heard" in out.stdout


def test_the_emulator_against_abb_robot_client(tmp_path):
    """Our IRC5 against the EGM client of abb-robot-client: it reads every field it checks."""
    egm = pytest.importorskip("abb_robot_client.egm")
    port = free_port()
    client = egm.EGM(port=port)
    emulator = subprocess.Popen(
        [*CLI, "emulate-egm", "--scenario", "cmffc-critical", "--lockstep", "--target",
         f"127.0.0.1:{port}", "--duration", "1.0", "--timeout", "600",
         "--out", str(tmp_path / "e")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    built = _scenario("cmffc-critical", 0.004)
    start = built.robot.pose(built.q0)
    states = []
    while emulator.poll() is None or len(states) < 250:
        ok, state = client.receive_from_robot(timeout=1.0)
        if not ok:
            if emulator.poll() is not None:
                break
            continue
        states.append(state)
        pos, orient = state.cartesian  # hold the pose the robot reports at the start
        if len(states) == 1:
            held = (pos.copy(), orient.copy())
        client.send_to_robot_cart(*held)
    out, err = emulator.communicate(timeout=300)
    client.close()
    assert emulator.returncode == 0, out + err
    assert "late 0," in out
    assert len(states) == 250
    first = states[0]
    assert first.motors_on
    assert first.rapid_running
    np.testing.assert_allclose(np.radians(first.joint_angles), built.q0, atol=1e-12)
    np.testing.assert_allclose(first.cartesian[0], start[:3, 3] * 1e3, atol=1e-9)
    assert first.measured_force is not None
    assert first.measured_force.shape == (6,)
    assert all(s.robot_message.mciConvergenceMet for s in states)
    seqnos = [s.robot_message.header.seqno for s in states]
    assert seqnos == list(range(1, 251))
    data = np.genfromtxt(tmp_path / "e" / "egm-emulator.csv", delimiter=",", names=True)
    assert np.all(data["answered"] == 1)
    np.testing.assert_allclose(data["planned_z"], start[2, 3], atol=1e-9)  # held still


def test_an_unknown_cycle_is_refused_on_the_command_line():
    out = subprocess.run(
        [*CLI, "egm", "cmffc-critical", "--cycle", "5"], capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert out.returncode != 0
    assert "multiple of 4 ms" in out.stderr + out.stdout


@pytest.mark.parametrize("command", ["egm", "rsi"])
def test_a_negative_spin_is_refused_naming_the_option(command):
    out = subprocess.run(
        [*CLI, command, "cmffc-critical", "--spin", "-1"], capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert out.returncode != 0
    assert "--spin -1" in out.stderr + out.stdout


# the slower tier: 5 s; delays over a driver are checked fast over RSI
@pytest.mark.slow
def test_a_delayed_egm_session_reproduces_the_simulator_with_the_same_delay(tmp_path):
    path, text = _delayed(tmp_path, 0.008, 0.004)
    emulator, code, out, data = run_egm_pair(tmp_path, str(path), 2.5)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "emulating 8 ms of command delay and 4 ms of sensor delay" in emulator.stdout
    assert "latency assumed: command 8 ms, sensor 4 ms" in out
    reference = simulated(text, 0.004, 2.5)
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4


# the slower tier: 4 s; identify-latency is checked fast over RSI
@pytest.mark.slow
def test_identify_latency_over_egm_recovers_the_emulator_s_delay(tmp_path):
    path, _ = _delayed(tmp_path, 0.008, 0.0)
    emulator, code, out, _ = run_egm_pair(
        tmp_path, str(path), 0.8, command=("identify-latency", "--interface", "egm")
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    lag = float(out.split("lag from command to servo")[1].split("ms")[0])
    bandwidth = float(out.split("servo bandwidth")[1].split("rad/s")[0])
    assert abs(lag - 8.0) <= 4.0  # within one cycle
    assert bandwidth == pytest.approx(50.0, rel=0.1)


def test_the_force_sign_and_frame_of_measured_force():
    robot = Robot()
    m = EgmRobot.FromString(robot.message(force=5.0))
    pose = robot.pose
    np.testing.assert_allclose(EgmForce().read(m, pose), [0, 0, 5.0, 0, 0, 0])
    np.testing.assert_allclose(EgmForce(sign=-1.0).read(m, pose), [0, 0, -5.0, 0, 0, 0])
    in_tool = EgmForce("tool").read(m, pose)
    np.testing.assert_allclose(in_tool[:3], pose[:3, :3] @ [0, 0, 5.0], atol=1e-12)
    with pytest.raises(ConfigError, match="--force-sign"):
        EgmForce(sign=2.0)


# the slower tier: 6 s; recordings are checked fast in test_recording
@pytest.mark.slow
def test_a_session_s_rerun_recording_holds_its_log(tmp_path):
    pytest.importorskip("rerun", reason="recordings need cmffc[viz]")
    from test_recording import columns

    rrd = tmp_path / "session.rrd"
    emulator, code, out, _ = run_egm_pair(
        tmp_path, "cmffc-critical", 2.5, client_extra=("--rerun", str(rrd))
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    log = np.genfromtxt(tmp_path / "c" / "egm-client.csv", delimiter=",", names=True)
    series = columns(rrd, "/plots/force/contact")
    np.testing.assert_allclose(series["time"], log["t"], atol=1e-9)
    force = np.array([v[0] if v else np.nan for v in series["Scalars:scalars"]])
    np.testing.assert_allclose(force, log["contact_force"], rtol=1e-9, equal_nan=True)
    wrist = columns(rrd, "/world/arm/link6")["Transform3D:translation"]
    assert np.ptp(np.array([v[0] for v in wrist]), axis=0).max() > 0.001  # the approach

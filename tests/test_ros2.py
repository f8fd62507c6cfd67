"""ROS 2 (cmffc[ros2]): the node against the emulated arm and against a node of the tests'.

Each test runs its processes on a ROS domain of its own (``ROS_DOMAIN_ID``), on
loopback only, so that tests running side by side do not hear each other.
"""

from __future__ import annotations

import itertools
import os
import random
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="ROS 2 tests need cmffc[ros2] (Python 3.11)")


CLI = [sys.executable, "-m", "cmffc.cli"]


_DOMAINS = itertools.count(random.randrange(40))


@pytest.fixture
def domain(monkeypatch):
    """A ROS domain of this test's own, on loopback, for it and the processes it starts.

    Each worker takes its own 40 domains, one after the other, so that a test never
    shares one with the previous test's processes while they end.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    number = 1 + (int(worker or 0) * 40 + next(_DOMAINS) % 40) % 200
    monkeypatch.setenv("ROS_DOMAIN_ID", str(number))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return number


def simulated(case: str, rate: float, duration: float) -> np.ndarray:
    from cmffc.cli.session import with_dt
    from cmffc.scenario import build
    from cmffc.scenario.cases import scenario

    spec = with_dt(scenario(case), 1.0 / rate)
    sim = spec.simulation.model_copy(
        update={"servo_substeps": round(1.0 / rate / 0.001), "duration": duration}
    )
    return build(spec.model_copy(update={"simulation": sim})).run().contact_force


def run_pair(tmp_path, case: str, rate: float, duration: float, *extra: str):
    """``cmffc ros2`` and ``cmffc emulate-ros2`` in lock-step, in two processes."""
    client = subprocess.Popen(
        [*CLI, "ros2", case, "--rate", str(rate), "--lockstep", "--out", str(tmp_path / "c"),
         "--stop-after", "120", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    emulator = subprocess.run(
        [*CLI, "emulate-ros2", "--scenario", case, "--rate", str(rate), "--lockstep",
         "--duration", str(duration), "--out", str(tmp_path / "e"), "--wait", "120", *extra],
        capture_output=True, text=True, timeout=duration * 60 + 180,
    )  # fmt: skip
    out, _ = client.communicate(timeout=180)
    data = np.genfromtxt(tmp_path / "e" / "ros2-emulator.csv", delimiter=",", names=True)
    return emulator, client.returncode, out, data


def test_a_lock_step_press_over_ros_2_reproduces_the_simulator(tmp_path, domain):
    emulator, code, out, data = run_pair(tmp_path, "cmffc-critical", 250.0, 2.5)
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    assert "late 0," in emulator.stdout
    reference = simulated("cmffc-critical", 250.0, 2.5)
    assert data["contact_force"].size == reference.size, emulator.stdout + out
    # doubles travel as they are: the IK to 1e-12 is all that differs
    assert np.max(np.abs(data["contact_force"] - reference)) < 1e-4
    assert reference.max() > 0.5
    client = np.genfromtxt(tmp_path / "c" / "ros2-client.csv", delimiter=",", names=True)
    assert client["t"].size == reference.size  # every state was a cycle


@pytest.mark.slow  # the slower tier: the sphere job over ROS 2, 7.5 s in lock-step
def test_the_sphere_job_over_ros_2_meets_the_polishing_targets(tmp_path, domain):
    emulator, code, out, data = run_pair(
        tmp_path, "polish-sphere-ur5", 250.0, 7.5, "--command-type", "trajectory"
    )
    assert emulator.returncode == 0, emulator.stdout + emulator.stderr
    assert code == 0, out
    t, force = data["t"], data["contact_force"]
    stroke = (t >= 3.0) & (t <= 7.0)
    assert np.sqrt(np.mean((force[stroke] - 10.0) ** 2)) <= 0.03 * 10.0
    assert force[(t >= 2.5)].min() > 0.0  # no contact loss once pressing


# -- a robot node written here, from the ROS 2 and ros2_control documentation ----------


class PlayedArm:
    """A ros2_control arm as its broadcasters and forward controller behave.

    A ``joint_state_broadcaster`` publishes ``sensor_msgs/JointState`` at the controller
    manager's rate; a ``force_torque_sensor_broadcaster`` publishes
    ``geometry_msgs/WrenchStamped``; a ``forward_position_controller`` takes
    ``std_msgs/Float64MultiArray`` on ``/forward_position_controller/commands``, one
    position per joint in its configured order, and the hardware reaches it by the next
    read. The wrench is a spring pressing back along ``normal``: ``stiffness`` times the
    tool point's depth into a wall (``depth(q)`` [m], 0 in front of it).
    """

    def __init__(self, names, q0, depth, normal, stiffness, rate, states=None):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("played_arm", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.names, self.q = list(names), np.array(q0, dtype=float)
        self.depth, self.normal, self.stiffness = depth, np.asarray(normal, float), stiffness
        self.rate, self.limit = rate, states
        self.state_pub = self.node.create_publisher(JointState, "/joint_states", 10)
        self.wrench_pub = self.node.create_publisher(WrenchStamped, "/ft_sensor/wrench", 10)
        self.node.create_subscription(
            Float64MultiArray, "/forward_position_controller/commands", self._command, 10
        )
        self.forces: list[float] = []
        self.commands = 0
        self.sent = 0
        self.JointState, self.WrenchStamped = JointState, WrenchStamped

    def _command(self, message):
        self.q = np.asarray(message.data, dtype=float)
        self.commands += 1

    def publish(self, t):
        sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
        force = self.stiffness * max(0.0, self.depth(self.q))
        self.forces.append(force)
        wrench = self.WrenchStamped()
        wrench.header.stamp.sec, wrench.header.stamp.nanosec = sec, nanosec
        wrench.header.frame_id = "base"
        f = force * self.normal
        wrench.wrench.force.x, wrench.wrench.force.y, wrench.wrench.force.z = map(float, f)
        self.wrench_pub.publish(wrench)
        state = self.JointState()
        state.header.stamp.sec, state.header.stamp.nanosec = sec, nanosec
        state.name = self.names
        state.position = [float(v) for v in self.q]
        self.state_pub.publish(state)
        self.sent += 1

    def play(self, duration, until=lambda arm: False, each=lambda arm, k: None, client=None):
        """Publish at ``rate`` on its own clock; each command answers the last state.

        Fails if no node subscribes to the joint states within a minute (twice the
        client's own wait for a first state), with the ``client`` process's output.
        """
        k = 0
        give_up = time.monotonic() + 60.0
        while self.node.count_subscribers("/joint_states") == 0:
            if time.monotonic() > give_up:
                said = ""
                if client is not None:
                    client.kill()
                    said = client.communicate(timeout=30)[0]
                raise AssertionError(f"no node subscribed to /joint_states in 60 s:\n{said}")
            self.executor.spin_once(timeout_sec=0.05)
        while k * (1.0 / self.rate) < duration and not until(self):
            if self.limit is not None and k >= self.limit:
                break
            each(self, k)
            before = self.commands
            self.publish(k / self.rate)
            give_up = time.monotonic() + 5.0
            while self.commands == before and time.monotonic() < give_up:
                self.executor.spin_once(timeout_sec=0.001)
            k += 1

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _arm_for(case: str):
    from cmffc.scenario import build
    from cmffc.scenario.cases import scenario

    built = build(scenario(case))
    robot = built.robot
    names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    return built, names


def test_a_node_written_from_the_ros_docs_is_pressed_to_the_desired_force(tmp_path, domain):
    built, names = _arm_for("cmffc-critical")
    robot = built.robot
    wall = robot.pose(built.q0)[0, 3] + 0.02  # the scenario's object: 20 mm along base +x
    client = subprocess.Popen(
        [*CLI, "ros2", "cmffc-critical", "--rate", "100", "--lockstep", "--stop-after", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    arm = PlayedArm(
        names, built.q0, lambda q: robot.pose(q)[0, 3] - wall, [-1.0, 0.0, 0.0], 1e3, 100.0
    )
    try:
        arm.play(5.0, client=client)
    finally:
        arm.close()
    out, _ = client.communicate(timeout=120)
    assert client.returncode == 0, out
    forces = np.array(arm.forces)
    assert forces.max() > 0.5  # it touched
    assert np.mean(forces[-50:]) == pytest.approx(1.0, rel=0.02)  # Fd of cmffc-critical


def test_the_node_says_what_it_does_and_takes_targets_on_its_own_topics(tmp_path, domain):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped

    built, names = _arm_for("cmffc-critical")
    robot = built.robot
    wall = robot.pose(built.q0)[0, 3] + 0.02
    client = subprocess.Popen(
        [*CLI, "ros2", "cmffc-critical", "--rate", "100", "--lockstep", "--stop-after", "1",
         "--targets", "ros"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    arm = PlayedArm(
        names, built.q0, lambda q: robot.pose(q)[0, 3] - wall, [-1.0, 0.0, 0.0], 1e3, 100.0
    )
    statuses, used = [], []
    arm.node.create_subscription(DiagnosticStatus, "/cmffc/status", statuses.append, 10)
    arm.node.create_subscription(
        WrenchStamped, "/cmffc/contact_wrench", lambda m: used.append(m.wrench.force.x), 10
    )
    target = arm.node.create_publisher(WrenchStamped, "/cmffc/target_wrench", 10)

    def at(arm, k):
        if k == 400:  # 4 s in, the force settled at 1 N: ask for 1.5 N along the normal
            message = WrenchStamped()
            message.header.frame_id = "base"
            message.wrench.force.x = -1.5
            target.publish(message)

    try:
        arm.play(8.0, each=at, client=client)
    finally:
        arm.close()
    out, _ = client.communicate(timeout=120)
    assert client.returncode == 0, out
    assert "targets applied 1, rejected 0" in out, out
    forces = np.array(arm.forces)
    assert np.mean(forces[350:400]) == pytest.approx(1.0, rel=0.02)
    # the controller takes the new desired force, and presses harder: CMFFC's own steady
    # state (Kd X = Kf (F - Fd) along the force axis, X the compliance) lies below it
    desired = [dict((v.key, v.value) for v in s.values).get("desired_force") for s in statuses]
    assert float(desired[-1]) == pytest.approx(1.5)
    assert float(desired[300]) == pytest.approx(1.0)
    assert np.mean(forces[-50:]) > 1.3
    modes = {s.message for s in statuses}
    assert {"approach", "force"} <= modes
    # the wrench the controller used is the arm's, along -x: each one published is one
    # the arm sent (the last few may still be on their way when the arm closes)
    sent = -np.array(arm.forces)
    assert len(used) > 0.9 * len(sent)
    assert all(np.min(np.abs(sent - value)) <= 1e-9 * max(1.0, abs(value)) for value in used)
    assert min(used) == pytest.approx(sent.min(), rel=0.01)


def test_a_node_that_stops_publishing_joint_states_ends_the_session(tmp_path, domain):
    # on the real clock (no lock-step), at 10 Hz: 3 cycles are 300 ms, longer than a busy
    # machine keeps the played arm from publishing
    built, names = _arm_for("cmffc-critical")
    client = subprocess.Popen(
        [*CLI, "ros2", "cmffc-critical", "--rate", "10", "--stop-after", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    arm = PlayedArm(names, built.q0, lambda q: -1.0, [-1.0, 0.0, 0.0], 0.0, 10.0, states=30)
    try:
        arm.play(10.0, client=client)
    finally:
        arm.close()
    out, _ = client.communicate(timeout=120)
    assert "the joint states stopped" in out, out
    assert "3 cycles of 100 ms" in out
    assert "cycles 30," in out  # every state it got was a cycle, none after


def test_a_second_command_publisher_is_reported_and_ends_the_session(tmp_path, domain):
    from std_msgs.msg import Float64MultiArray

    built, names = _arm_for("cmffc-critical")
    client = subprocess.Popen(
        [*CLI, "ros2", "cmffc-critical", "--rate", "100", "--lockstep", "--stop-after", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    arm = PlayedArm(names, built.q0, lambda q: -1.0, [-1.0, 0.0, 0.0], 0.0, 100.0)
    arm.node.create_publisher(Float64MultiArray, "/forward_position_controller/commands", 10)
    try:
        arm.play(5.0, until=lambda a: client.poll() is not None, client=client)
    finally:
        arm.close()
    out, _ = client.communicate(timeout=120)
    assert "another node publishes on /forward_position_controller/commands" in out, out


def test_joint_states_without_the_model_s_joints_are_refused(tmp_path, domain):
    built, names = _arm_for("cmffc-critical")
    client = subprocess.Popen(
        [*CLI, "ros2", "cmffc-critical", "--rate", "100", "--lockstep", "--stop-after", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    renamed = [f"joint_{i}" for i in range(len(names))]
    arm = PlayedArm(renamed, built.q0, lambda q: -1.0, [-1.0, 0.0, 0.0], 0.0, 100.0, states=5)
    done = threading.Event()
    try:
        arm.play(2.0, until=lambda a: client.poll() is not None or done.is_set(), client=client)
    finally:
        arm.close()
    out, _ = client.communicate(timeout=120)
    assert client.returncode == 2, out
    assert "without the model's" in out
    assert names[0] in out


def test_the_emulated_arm_follows_a_controller_node_written_from_the_ros_docs(tmp_path, domain):
    # a controller as the ros2_control docs show one: it reads /joint_states and, for each,
    # publishes the joint positions to reach on the forward position controller's topic
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    built, names = _arm_for("cmffc-critical")
    target = np.array(built.q0, dtype=float)
    target[0] += 0.02  # 20 mrad on the first joint, in free air before the object
    emulator = subprocess.Popen(
        [*CLI, "emulate-ros2", "--scenario", "cmffc-critical", "--rate", "100", "--lockstep",
         "--duration", "2", "--out", str(tmp_path / "e"), "--wait", "120"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("docs_controller", context=context)
    publisher = node.create_publisher(
        Float64MultiArray, "/forward_position_controller/commands", 10
    )
    states = []

    def on_state(message):
        states.append(list(message.name))
        publisher.publish(Float64MultiArray(data=[float(v) for v in target]))

    node.create_subscription(JointState, "/joint_states", on_state, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        while emulator.poll() is None:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    out, _ = emulator.communicate(timeout=60)
    assert emulator.returncode == 0, out
    assert "late 0," in out
    assert states[0] == names  # the model's joints by name
    log = np.genfromtxt(tmp_path / "e" / "ros2-emulator.csv", delimiter=",", names=True)
    assert log["answered"].all()
    # the arm's own servo took it to the commanded joints' tool point
    wanted = built.robot.pose(target)[:3, 3]
    reached = np.array([log["actual_x"][-1], log["actual_y"][-1], log["actual_z"][-1]])
    np.testing.assert_allclose(reached, wanted, atol=1e-4)


def test_the_contact_wrench_is_published_in_the_task_frame_with_the_frame_beside_it():
    # in-process, with a node that keeps what is published: no DDS needed
    from cmffc.cli.session import scenario_at
    from cmffc.drivers.cycle import CorrectionLimits, CycleSettings
    from cmffc.drivers.ros2.client import TASK_FRAME_ID, Ros2Cycle, _StatePublishers

    class Kept:
        def __init__(self):
            self.messages = []

        def publish(self, message):
            self.messages.append(message)

    class Node:
        def __init__(self):
            self.topics = {}

        def create_publisher(self, kind, topic, depth):
            return self.topics.setdefault(topic, Kept())

    for case, frame_id in (("polish-sphere-ur5", TASK_FRAME_ID), ("cmffc-critical", "base")):
        built = scenario_at(case, 0.004)
        limits = CorrectionLimits(10.0, 10.0, 1000.0, 360.0)
        cycle = Ros2Cycle(
            built.controller, built.robot, built.q0, CycleSettings(0.004, "joint", limits),
            lambda b=built: b.supervisor.normal, None, None,
            lambda b=built: b.supervisor.task_rotation,
        )  # fmt: skip
        report = cycle.new_report()
        base = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])  # N, N·m in the base frame
        cycle(0.0, built.q0, base)
        node = Node()
        _StatePublishers(node, cycle)(None, report)
        wrench = node.topics["~/contact_wrench"].messages[-1]
        task = node.topics["~/task_frame"].messages[-1]
        assert wrench.header.frame_id == frame_id
        assert task.header.frame_id == "base"
        import pinocchio as pin

        o = task.pose.orientation
        axes = pin.Quaternion(o.w, o.x, o.y, o.z).toRotationMatrix()
        expected = built.supervisor.task_rotation
        np.testing.assert_allclose(axes, np.eye(3) if expected is None else expected, atol=1e-12)
        f, t = wrench.wrench.force, wrench.wrench.torque
        np.testing.assert_allclose(axes @ [f.x, f.y, f.z], base[:3], atol=1e-12)
        np.testing.assert_allclose(axes @ [t.x, t.y, t.z], base[3:], atol=1e-12)
        p = task.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], built.robot.pose(built.q0)[:3, 3], atol=1e-9)

"""``cmffc emulate-ros2``: a simulated ros2_control arm on ROS 2 topics.

Each cycle the scenario's plant publishes ``/joint_states`` (``sensor_msgs/JointState``,
the model's joints by name, stamped with the plant's time) and the F/T wrench
(``geometry_msgs/WrenchStamped``: the true contact wrench in ``base``, or with
``--sensor`` the simulated sensor's raw reading in ``ft_sensor``), and takes the newest
command from the forward position controller's topic (``std_msgs/Float64MultiArray``) or
a trajectory topic (its first point): the joint positions the robot's own servo then
tracks. The plant's servo is the scenario's: a Cartesian servo tracks the commanded
joints' tool pose, a joint servo the joints, each with Eqs. (9)-(10)'s differences.

Lock-step (``--lockstep``) waits for one command per state: the same physics as the
simulator, on any load. Otherwise the plant keeps the real clock at ``--rate`` and a
late command leaves the last one in force.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.control.types import Command, Diagnostics, Output, Sample
from cmffc.drivers.emulation import RawSensor, log_columns, pose_reference
from cmffc.drivers.journal import LoopJournal
from cmffc.drivers.ros2.client import Ros2Topics, joint_order, ros_node
from cmffc.drivers.udp import wait_until
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import prepare as prepare_kernels
from cmffc.model.robot import Robot
from cmffc.model.spatial import CommandDifferences, JointReference
from cmffc.sim.loop import Settings, StopLoop, run_loop
from cmffc.sim.plant import ServoedArm
from cmffc.sim.results import SimulationResult
from cmffc.sim.servo import ComputedTorque, ResolvedAcceleration
from cmffc.stopping import STOP
from cmffc.world.sensor import SimulatedSensor
from cmffc.world.surfaces import Surface

__all__ = ["Ros2Emulator", "Ros2EmulatorReport", "Ros2EmulatorSettings"]


#: How long [s] the arm waits for the controller to take its wrench before it starts anyway.
WRENCH_GRACE = 1.0


@dataclass(frozen=True)
class Ros2EmulatorSettings:
    """How the emulated arm behaves.

    Attributes:
        rate: the joint states' rate [Hz].
        duration: how long to run [s].
        topics: the topic names and the command's type.
        lockstep: wait for one command per state (up to ``lockstep_wait`` [s]).
        lockstep_wait: the longest wait for a command in lock-step [s].
        wait_first: how long to wait for the controller's node to appear [s].
        servo_period: the robot's own servo period [s].
        command_delay: how long a command takes to reach the servo [s].
        sensor_delay: how old the force is [s].
    """

    rate: float
    duration: float
    topics: Ros2Topics = field(default_factory=Ros2Topics)
    lockstep: bool = False
    lockstep_wait: float = 60.0
    wait_first: float = 30.0
    servo_period: float = 0.001
    command_delay: float = 0.0
    sensor_delay: float = 0.0

    @property
    def cycle(self) -> float:
        """The state period [s]."""
        return 1.0 / self.rate


@dataclass
class Ros2EmulatorReport:
    """What the emulated arm did (times [s], forces [N], positions [m])."""

    cycles: int = 0
    late: int = 0
    overruns: int = 0
    stopped: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    answered: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    #: per answered cycle: from the state's publication to its command's arrival [µs]
    round_trip: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def round_trip_summary(self) -> str:
        """The DDS round trip's median and tails, or that there was none to measure."""
        values = self.round_trip[np.isfinite(self.round_trip)]
        if values.size == 0:
            return "round trip: none measured"
        p50, p99, p999 = np.percentile(values, [50, 99, 99.9])
        return (
            f"round trip (state published -> command received): median {p50:.0f} us, "
            f"p99 {p99:.0f} us, p99.9 {p999:.0f} us, max {values.max():.0f} us over "
            f"{values.size} cycles"
        )

    #: the columns of the emulator's log (``ros2-emulator.csv``)
    COLUMNS = ("t", "contact_force", "actual_x", "actual_y", "actual_z", "answered")

    def columns(self) -> dict[str, np.ndarray]:
        """The log as `COLUMNS`."""
        p = self.position
        arrays = (self.t, self.force, p[:, 0], p[:, 1], p[:, 2], self.answered)
        return log_columns(self.COLUMNS, arrays, self.cycles)


class Ros2Emulator:
    """The arm's side of ROS 2; see the module doc.

    Args:
        robot: the arm.
        plane: the object.
        servo: the robot's own servo (the scenario's).
        q0: the start pose [rad].
        settings: rate, duration, topics, lock-step.
        sensor: a simulated F/T sensor (the wrench is then its raw reading in
            ``ft_sensor``); None: the true wrench in ``base``.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        servo: ResolvedAcceleration | ComputedTorque,
        q0: np.ndarray,
        settings: Ros2EmulatorSettings,
        sensor: SimulatedSensor | None = None,
    ) -> None:
        if settings.topics.command_type not in ("position", "trajectory"):
            raise ConfigError(
                f"--command-type {settings.topics.command_type!r}; use 'position' or 'trajectory'"
            )
        self.robot, self.plane, self.servo = robot, plane, servo
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.settings, self.sensor = settings, sensor
        self.names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
        self.ticks = max(1, round(settings.cycle / settings.servo_period))

    def run(self, log_to: Path | None = None) -> Ros2EmulatorReport:
        """Emulate until the duration ends, the controller is gone, or a signal."""
        with ros_node("emulated_arm") as (node, executor):
            return self._run(node, executor, log_to)

    def _run(self, node: Any, executor: Any, log_to: Path | None) -> Ros2EmulatorReport:
        st = self.settings
        report = Ros2EmulatorReport()
        prepare_kernels()  # before the first message: a cold cache compiles for seconds
        period = st.cycle / self.ticks
        arm = ServoedArm(self.robot, self.plane, self.q0, st.cycle, self.servo, self.ticks,
                         local_force=True, command_delay=round(st.command_delay / period),
                         sensor_delay=round(st.sensor_delay / period))  # fmt: skip
        session = _Session(self, node, executor, report)
        session.wait_for_controller()
        raw = None if self.sensor is None else RawSensor(self.sensor)

        def row(log: SimulationResult, k: int) -> tuple[float, ...]:
            p = log.position[k]
            return (log.t[k], log.contact_force[k], p[0], p[1], p[2], float(session.answered[k]))

        journal = None if log_to is None else LoopJournal(log_to, report.COLUMNS, row, st.cycle)
        try:
            log = run_loop(arm, session, Settings(st.duration, st.cycle, self.ticks),
                           self.plane.normal, name="emulated ros2_control arm", sensor=raw,
                           after_sample=session.after_sample, on_sample=journal)  # fmt: skip
        finally:
            if journal is not None:
                journal.close()
        cycles = len(log.t)
        report.cycles, report.t, report.position = cycles, log.t, log.position
        report.force, report.answered = log.contact_force, session.answered[:cycles]
        report.round_trip = session.round_trip[:cycles]
        report.stopped = str(log.meta.get("stopped", f"duration of {st.duration:g} s reached"))
        return report


class _Session:
    """The emulated arm as the closed loop's controller: publish, wait, servo."""

    output: Output = "cartesian"

    def __init__(self, emulator: Ros2Emulator, node: Any, executor: Any,
                 report: Ros2EmulatorReport) -> None:  # fmt: skip
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        e, st = emulator, emulator.settings
        self.emulator, self.node, self.executor, self.report = e, node, executor, report
        topics = st.topics
        self.states = node.create_publisher(JointState, topics.joint_states, 10)
        self.wrenches = node.create_publisher(WrenchStamped, topics.wrench, 10)
        self.commands: list[np.ndarray] = []
        self._order: tuple[tuple[str, ...], np.ndarray] | None = None
        if topics.command_type == "position":
            from std_msgs.msg import Float64MultiArray

            node.create_subscription(Float64MultiArray, topics.command, self._on_position, 10)
        else:
            from trajectory_msgs.msg import JointTrajectory

            node.create_subscription(JointTrajectory, topics.command, self._on_trajectory, 10)
        self.joints = e.q0.copy()
        self.cartesian = isinstance(e.servo, ResolvedAcceleration)
        start = e.robot.pose(e.q0)
        self.differences = (
            CommandDifferences(st.cycle, start[:3, 3], start[:3, :3])
            if self.cartesian
            else CommandDifferences(st.cycle, e.q0)
        )
        self.answered = np.zeros(round(st.duration / st.cycle) + 1, dtype=bool)
        self.round_trip = np.full(self.answered.size, np.nan)
        self._arrived = math.nan
        self.k = 0
        self.next_time = time.perf_counter()
        self.frame = "base" if e.sensor is None else topics.sensor_frame

    def _on_position(self, message: Any) -> None:
        data = np.asarray(message.data, dtype=float)
        if data.shape == (len(self.emulator.names),) and np.all(np.isfinite(data)):
            self.commands.append(data)  # the controller's joint order is the model's here
            self._arrived = time.perf_counter()

    def _on_trajectory(self, message: Any) -> None:
        if not message.points:
            return
        key = tuple(message.joint_names)
        if self._order is None or self._order[0] != key:
            order = joint_order(self.emulator.names, list(key), "the trajectory")
            self._order = (key, order)
        q = np.asarray(message.points[0].positions, dtype=float)[self._order[1]]
        if np.all(np.isfinite(q)):
            self.commands.append(q)
            self._arrived = time.perf_counter()

    def wait_for_controller(self) -> None:
        """Wait until the controller's node listens to the states and commands the arm.

        The states' and the wrench's publishers must each have matched the controller's
        subscription (``get_subscription_count``: matched readers, not only the graph's
        names), or the first messages can go to nobody: a lock-step controller then waits
        for the first cycle's wrench forever. A controller that takes its force elsewhere
        (``--force-source udp:``) never subscribes to the wrench; after a second without
        one the arm starts anyway.
        """
        st = self.emulator.settings
        start = time.perf_counter()
        deadline = start + st.wait_first
        topics = st.topics
        while time.perf_counter() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if (
                self.states.get_subscription_count() >= 1
                and self.node.count_publishers(topics.command) >= 1
                and (
                    self.wrenches.get_subscription_count() >= 1
                    or time.perf_counter() - start > WRENCH_GRACE
                )
            ):
                return
            if STOP.requested:
                raise StopLoop(STOP.reason())
        raise ConfigError(
            f"no controller subscribed to {topics.joint_states} and publishing on "
            f"{topics.command} in {st.wait_first:g} s"
        )

    def reset(self, sample: Sample) -> None:
        """The session starts with the first cycle."""
        del sample
        self.next_time = time.perf_counter()

    def diagnostics(self) -> Diagnostics:
        """Nothing the loop reports."""
        return Diagnostics()

    def _publish(self, t: float, q: np.ndarray, wrench: np.ndarray) -> None:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
        state = JointState()
        state.header.stamp.sec, state.header.stamp.nanosec = sec, nanosec
        state.header.frame_id = "base"
        state.name = self.emulator.names
        state.position = [float(v) for v in q]
        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = sec, nanosec
        w.header.frame_id = self.frame
        f, tq = w.wrench.force, w.wrench.torque
        f.x, f.y, f.z, tq.x, tq.y, tq.z = (float(v) for v in wrench)
        self.wrenches.publish(w)  # the wrench first: the state is the cycle
        self.states.publish(state)

    def step(self, sample: Sample) -> Command:
        """Publish this cycle's state, take the command, and return the servo's reference."""
        e, report, k, st = self.emulator, self.report, self.k, self.emulator.settings
        wrench = sample.wrench if sample.wrench is not None else np.zeros(6)
        self._publish(sample.t, sample.q, wrench)
        sent = time.perf_counter()
        if st.lockstep:
            deadline = time.perf_counter() + st.lockstep_wait
            while not self.commands and time.perf_counter() < deadline:
                if STOP.requested:
                    raise StopLoop(STOP.reason())
                self.executor.spin_once(timeout_sec=0.01)
            if not self.commands:
                raise StopLoop(f"no command in {st.lockstep_wait:g} s (lock-step)")
        else:
            due = self.next_time + st.cycle
            while time.perf_counter() < due - 0.0005:
                self.executor.spin_once(timeout_sec=0.0002)
                if self.commands:
                    break
        if self.commands:
            self.joints = self.commands.pop()
            self.commands.clear()
            if k < self.answered.size:
                self.answered[k] = True
                if self._arrived >= sent:  # this state's answer, not a late one's
                    self.round_trip[k] = (self._arrived - sent) * 1e6
        else:
            report.late += 1
        self.k = k + 1
        position = e.robot.pose(sample.q)[:3, 3]
        none, ones = np.zeros(6), np.ones(6)
        if self.cartesian:
            ref = pose_reference(e.robot.pose(self.joints), self.differences)
            return Command("approach", none, ones, position, cartesian=ref)
        velocity, acceleration = self.differences(self.joints)
        joint = JointReference(self.joints.copy(), velocity, acceleration)
        return Command("approach", none, ones, position, joint=joint)

    def after_sample(self, k: int) -> None:
        """Keep the real clock (or, in lock-step, none)."""
        del k
        st = self.emulator.settings
        self.next_time += st.cycle
        if st.lockstep:
            self.next_time = time.perf_counter()
        elif not math.isinf(self.next_time):
            self.report.overruns += wait_until(self.next_time)

"""``cmffc ros2``: the controller as a ROS 2 node in front of a ros2_control arm.

Each ``sensor_msgs/JointState`` on the joint-state topic is one control cycle. The node
matches the message's joints to the model's by name (a missing joint is refused, naming
it), reads the newest ``geometry_msgs/WrenchStamped``, runs the shared robot cycle
(`cmffc.drivers.cycle.RobotCycle`: the controller, the guard, the supervisor, the
limits, the log) and answers with joint positions: a ``std_msgs/Float64MultiArray`` in
the controller's joint order (``forward_position_controller``), or a one-point
``trajectory_msgs/JointTrajectory`` whose ``time_from_start`` is one cycle.

A Cartesian controller's pose is turned into joint positions by Newton's method on the
pose error (from the last command's joints, to 1e-12 in the pose's log); a joint
controller's (``cmffc-joint``) are sent as they are.

The wrench's ``frame_id`` says what it is: the robot's base (``base``, ``base_link`` or
``world``: used as it is), the tool's frame (``--tool-frame``, default ``tool0``: a
compensated wrench at the tool point, turned into the base frame), or the sensor's frame
(``--sensor-frame``, default ``ft_sensor``: a raw reading, tared, gravity-compensated and
filtered by the scenario's ``[sensor]`` stage). Any other frame is refused.

The session stops, holding the last command (the robot's own controller keeps holding
it), when joint states stop for 3 cycles, when the wrench is older than 5 of its
periods, or when another node publishes on the command topic. In lock-step (``--lockstep``,
against ``cmffc emulate-ros2 --lockstep``) nothing is late: the session ends after
``--stop-after`` seconds without a state.

All topics use reliable delivery with a depth of 10, as ros2_control's broadcasters and
forward controllers do by default.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from cmffc.control.types import Controller, TargetTaking
from cmffc.drivers.cycle import CycleSettings, RobotCycle, SessionReport, TargetFeed
from cmffc.drivers.targets import Target
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot

__all__ = [
    "BASE_FRAMES",
    "Ros2Cycle",
    "Ros2Session",
    "Ros2Topics",
    "RosTargets",
    "joint_order",
    "require_rclpy",
    "ros_node",
    "solve_ik",
]

#: A wrench in one of these frames is in the robot's base frame.
BASE_FRAMES = ("base", "base_link", "world")

#: The ``frame_id`` of ``~/contact_wrench`` when it is given in the task frame.
TASK_FRAME_ID = "cmffc_task"

#: Joint states the stamps are checked over before the rate is judged.
RATE_CHECK = 20


def require_rclpy() -> Any:
    """rclpy, or a `ConfigError` saying how to install it."""
    try:
        import rclpy
    except ImportError as e:
        raise ConfigError(
            "cmffc ros2 needs ROS 2's rclpy and its messages: pip install 'cmffc[ros2]' "
            "(ROS 2 Jazzy's wheels, Python 3.11)"
        ) from e
    return rclpy


@contextmanager
def ros_node(name: str) -> Iterator[tuple[Any, Any]]:
    """A node ``name`` and its executor in a context of their own, shut down on leaving.

    rclpy's own signal handlers stay off: cmffc's (`cmffc.stopping`) keep a stopped
    session's log.
    """
    rclpy = require_rclpy()
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.context.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def joint_order(model_names: list[str], names: list[str], what: str) -> np.ndarray:
    """Where each of the model's joints is in a message's ``names``.

    Raises:
        ConfigError: a model joint the message does not name (naming it and what the
            message has).
    """
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in model_names if n not in index]
    if missing:
        raise ConfigError(
            f"{what} names joints {names}, without the model's {missing}; the scenario's "
            f"model has {model_names} (remap or rename the joints)"
        )
    return np.array([index[n] for n in model_names], dtype=np.int64)


def solve_ik(
    robot: Robot,
    target: np.ndarray,
    q: np.ndarray,
    data: Any = None,
    tolerance: float = 1e-12,
    steps: int = 20,
) -> np.ndarray:
    """Joint angles [rad] whose tool pose is ``target`` (4x4), by Newton from ``q``.

    ``data``: a Pinocchio data to compute in (default: a new one; the robot's own is the
    controller's).

    Raises:
        ConfigError: no convergence in ``steps`` (a pose out of reach or at a singularity).
    """
    model, frame = robot.model, robot.tool_frame_id
    data = model.createData() if data is None else data
    wanted = pin.SE3(target[:3, :3], target[:3, 3])
    q = np.array(q, dtype=float)
    for _ in range(steps):
        pin.forwardKinematics(model, data, q)
        current = pin.updateFramePlacement(model, data, frame)
        error = pin.log6(current.actInv(wanted)).vector
        if float(np.linalg.norm(error)) < tolerance:
            return q
        jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
        q = q + np.linalg.lstsq(jacobian, error, rcond=None)[0]
    raise ConfigError(
        f"the commanded tool pose {np.round(target[:3, 3], 4).tolist()} m has no joint "
        "solution near the last command (out of reach, or at a singularity)"
    )


class Ros2Cycle(RobotCycle):
    """One ROS 2 cycle as a function: the joint state and wrench in, joint positions out.

    Args:
        controller: the controller (Cartesian output: its pose is solved for joints).
        robot: the model.
        q0: the start pose [rad].
        settings: cycle, limits, waits.
        normal: the outward normal to log the contact force along.
        targets: runtime targets; None: none.
        target_sink: what takes them.
        task_frame: the task frame's axes in the base frame (columns, 3×3) at each cycle,
            or None where they are the base frame's (``lambda:
            built.supervisor.task_rotation``); ``~/contact_wrench`` is given in it.
    """

    def __init__(
        self,
        controller: Controller,
        robot: Robot,
        q0: np.ndarray,
        settings: CycleSettings,
        normal: Callable[[], np.ndarray] | None = None,
        targets: TargetFeed | None = None,
        target_sink: TargetTaking | None = None,
        task_frame: Callable[[], np.ndarray | None] | None = None,
    ) -> None:
        kind = "cartesian" if controller.output == "cartesian" else "axis"
        if controller.output not in ("cartesian", "joint"):
            raise ConfigError(
                f"cmffc ros2 sends joint positions: use controller.type 'cmffc' or "
                f"'cmffc-joint'; this controller has {controller.output} output"
            )
        super().__init__(controller, robot, q0, settings, kind, normal, targets, target_sink)
        self.command_q = self.q0.copy()
        self._ik = robot.model.createData()
        self.last_wrench: np.ndarray | None = None
        self.task_frame = task_frame

    def new_report(self) -> SessionReport:
        """Start a session: the logs, and the command at the start pose."""
        self.command_q = np.asarray(self.q0, dtype=float).copy()
        return super().new_report()

    def __call__(self, t: float, q: np.ndarray, wrench: np.ndarray | None) -> np.ndarray:
        """The joint positions [rad] (model order) to send for the state at ``t`` [s]."""
        if not self.started:
            self.start(q)
        self.last_wrench = wrench
        self.step(t, q, None, wrench)
        if self.kind == "cartesian":
            self.command_q = solve_ik(self.robot, self.command_pose, self.command_q, self._ik)
        else:
            self.command_q = self.q0 + np.radians(self.absolute)
        return self.command_q


class RosTargets:
    """Runtime targets from the node's ``~/target_wrench`` and ``~/target_pose`` topics.

    A ``geometry_msgs/WrenchStamped`` (base frame) sets the desired wrench (its force
    along the normal), a ``geometry_msgs/PoseStamped`` (base frame) the tool's target
    pose; each applies in the cycle after it arrives, within the safety limits as a
    ``--targets`` stream's (`cmffc.drivers.targets`).
    """

    def __init__(self) -> None:
        self.rejected = 0
        self.last_error = ""
        self._waiting: list[Target] = []

    def add_wrench(self, message: Any) -> None:
        """Queue a ``WrenchStamped`` as a desired wrench."""
        f, t = message.wrench.force, message.wrench.torque
        values = np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float)
        if message.header.frame_id not in ("", *BASE_FRAMES) or not np.all(np.isfinite(values)):
            self.rejected += 1
            self.last_error = (
                f"~/target_wrench in frame {message.header.frame_id!r} or not finite; give "
                "it in the base frame"
            )
            return
        self._waiting.append(Target(wrench=values))

    def add_pose(self, message: Any) -> None:
        """Queue a ``PoseStamped`` as the tool's target pose."""
        p, o = message.pose.position, message.pose.orientation
        quaternion = np.array([o.w, o.x, o.y, o.z], dtype=float)
        norm = float(np.linalg.norm(quaternion))
        if message.header.frame_id not in ("", *BASE_FRAMES) or not abs(norm - 1.0) < 1e-3:
            self.rejected += 1
            self.last_error = (
                f"~/target_pose in frame {message.header.frame_id!r} or with a quaternion of "
                f"norm {norm:.4g}; give a unit quaternion in the base frame"
            )
            return
        w, x, y, z = quaternion / norm
        pose = np.eye(4)
        pose[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
        pose[:3, 3] = (p.x, p.y, p.z)
        self._waiting.append(Target(pose=pose))

    def due(self, t: float) -> list[Target]:
        """The targets that arrived since the last cycle."""
        del t
        out, self._waiting = self._waiting, []
        return out


@dataclass(frozen=True)
class Ros2Topics:
    """The topics and what goes on them.

    Attributes:
        joint_states: the ``sensor_msgs/JointState`` topic.
        wrench: the ``geometry_msgs/WrenchStamped`` topic.
        command: the command topic.
        command_type: ``"position"`` (``Float64MultiArray``) or ``"trajectory"``
            (``JointTrajectory``).
        command_joints: the controller's joint order (default: the model's).
        sensor_frame: the ``frame_id`` of a raw sensor reading.
        tool_frame: the ``frame_id`` of a compensated wrench in the tool's frame (at the
            tool point): it is turned into the base frame with the tool's orientation.
        force_sign: -1 if the wrench is the force the tool exerts on the object.
    """

    joint_states: str = "/joint_states"
    wrench: str = "/ft_sensor/wrench"
    command: str = "/forward_position_controller/commands"
    command_type: str = "position"
    command_joints: tuple[str, ...] = ()
    sensor_frame: str = "ft_sensor"
    tool_frame: str = "tool0"
    force_sign: float = 1.0


class Ros2Session:
    """A `Ros2Cycle` served on ROS 2 topics until the session ends; see the module doc.

    Args:
        cycle: the cycle to run.
        topics: the topics.
        rate: the joint states' expected rate [Hz] (checked against their stamps).
        compensate: the input stage for a raw sensor's reading (``frame_id`` the sensor
            frame), or None (such a reading is then refused).
        wrench_period: the wrench's own period [s] (a wrench 5 periods old stops the
            session; None: the joint states' cycle).
        ros_targets: the targets taken from ``~/target_wrench`` and ``~/target_pose``
            (``--targets ros``; the cycle's target feed), or None.
        force_source: a force stream outside ROS (``--force-source udp:HOST:PORT``,
            `cmffc.drivers.force.UdpForce`) read instead of the wrench topic, or None.
    """

    def __init__(
        self,
        cycle: Ros2Cycle,
        topics: Ros2Topics,
        rate: float,
        compensate: Any = None,
        wrench_period: float | None = None,
        ros_targets: RosTargets | None = None,
        force_source: Any = None,
    ) -> None:
        if topics.command_type not in ("position", "trajectory"):
            raise ConfigError(
                f"--command-type {topics.command_type!r}; use 'position' or 'trajectory'"
            )
        self.cycle, self.topics, self.rate = cycle, topics, rate
        self.compensate, self.ros_targets = compensate, ros_targets
        self.force_source = force_source
        self.wrench_period = wrench_period or cycle.settings.cycle
        self.journal: Any = None
        self.model_names = [cycle.robot.model.names[j] for j in range(1, cycle.robot.model.njoints)]
        self._order: tuple[tuple[str, ...], np.ndarray] | None = None
        # the newest wrench: values, frame_id, when it came (perf_counter s), its stamp [s]
        self._wrench: tuple[np.ndarray, str, float, float] | None = None
        self._stamps: list[float] = []

    # ------------------------------------------------------------ the messages
    def _joints(self, names: list[str]) -> np.ndarray:
        key = tuple(names)
        if self._order is None or self._order[0] != key:
            self._order = (key, joint_order(self.model_names, names, self.topics.joint_states))
        return self._order[1]

    def _force(self, pose: np.ndarray) -> np.ndarray | None:
        if self.force_source is not None:
            reading: np.ndarray | None = self.force_source.read(None, pose)
            return reading
        if self._wrench is None:
            return None
        values, frame, _, _ = self._wrench
        values = values * self.topics.force_sign
        if frame in BASE_FRAMES:
            base: np.ndarray = values
            return base
        if frame == self.topics.tool_frame:
            r = pose[:3, :3]
            turned: np.ndarray = np.concatenate((r @ values[:3], r @ values[3:]))
            return turned
        if frame == self.topics.sensor_frame:
            if self.compensate is None:
                raise ConfigError(
                    f"the wrench on {self.topics.wrench} is in {frame!r}, the sensor's frame: a "
                    "raw reading; its compensation needs a [sensor] in the scenario"
                )
            out: np.ndarray = self.compensate(values, pose[:3, :3])
            return out
        raise ConfigError(
            f"the wrench on {self.topics.wrench} has frame_id {frame!r}; cmffc takes "
            f"{', '.join(BASE_FRAMES)} (the base), {self.topics.tool_frame!r} (--tool-frame, "
            f"the tool's frame) or {self.topics.sensor_frame!r} (--sensor-frame, a raw "
            "sensor reading)"
        )

    def _check_rate(self, stamp: float) -> None:
        stamps = self._stamps
        if len(stamps) > RATE_CHECK:
            return
        stamps.append(stamp)
        if len(stamps) <= RATE_CHECK:
            return
        step = float(np.median(np.diff(stamps)))
        expected = 1.0 / self.rate
        if abs(step - expected) > 0.25 * expected:
            raise ConfigError(
                f"the joint states' stamps advance by {step * 1e3:.3g} ms, but --rate says "
                f"{self.rate:g} Hz ({expected * 1e3:.3g} ms): give --rate {1.0 / step:.4g}"
            )

    # ------------------------------------------------------------ the session
    def run(self) -> SessionReport:
        """Serve the cycle until the session ends; returns its report."""
        with ros_node("cmffc") as (node, executor):
            return self._serve(node, executor)

    def _serve(self, node: Any, executor: Any) -> SessionReport:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        from cmffc.stopping import STOP

        topics, cycle = self.topics, self.cycle
        report = cycle.new_report()
        publish = self._publisher(node)
        states: list[Any] = []
        node.create_subscription(JointState, topics.joint_states, states.append, 10)

        def on_wrench(message: Any) -> None:
            f, tq = message.wrench.force, message.wrench.torque
            values = np.array([f.x, f.y, f.z, tq.x, tq.y, tq.z])
            stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
            self._wrench = (values, message.header.frame_id, time.perf_counter(), stamp)

        node.create_subscription(WrenchStamped, topics.wrench, on_wrench, 10)
        if self.ros_targets is not None:
            from geometry_msgs.msg import PoseStamped

            targets = self.ros_targets
            node.create_subscription(WrenchStamped, "~/target_wrench", targets.add_wrench, 10)
            node.create_subscription(PoseStamped, "~/target_pose", targets.add_pose, 10)
        tell = _StatePublishers(node, cycle)
        settings = cycle.settings
        started = time.perf_counter()
        last = math.nan
        checked = 0.0
        k = 0
        first_stamp = math.nan
        while not report.stopped:
            if STOP.requested:  # Ctrl-C or SIGTERM: what ran is kept
                report.stopped = STOP.reason()
                break
            executor.spin_once(timeout_sec=0.001 if states else 0.01)
            now = time.perf_counter()
            if not states:
                if math.isnan(last):
                    if now - started > settings.wait_first:
                        report.stopped = (
                            f"no joint state on {topics.joint_states} in {settings.wait_first:g} s"
                        )
                elif settings.lockstep and now - last > settings.stop_after:
                    report.stopped = f"no joint state for {settings.stop_after:g} s"
                elif (
                    settings.lockstep
                    and now - checked > 0.25
                    and node.count_publishers(topics.joint_states) == 0
                ):
                    report.stopped = (
                        f"the arm's node is gone: nothing publishes {topics.joint_states}"
                    )
                elif not settings.lockstep and now - last > 3.0 * settings.cycle:
                    report.stopped = (
                        f"the joint states stopped: none for {(now - last) * 1e3:.3g} ms (3 "
                        f"cycles of {settings.cycle * 1e3:g} ms); the last command is held"
                    )
                if now - checked > 0.25 and not math.isnan(last):
                    checked = now
                    self._check_publishers(node, report)
                continue
            received = time.perf_counter_ns()
            message = states.pop(0)
            if states:  # states queued up while the last cycle ran: the newest counts
                report.superseded += len(states)
                message = states.pop()
                states.clear()
            stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
            if math.isnan(first_stamp):
                first_stamp = stamp
            self._check_rate(stamp)
            if self.force_source is None:
                self._await_wrench(executor, stamp)
            if (
                self.force_source is None
                and not settings.lockstep
                and self._wrench is not None
                and now - self._wrench[2] > 5.0 * self.wrench_period
            ):
                report.stopped = (
                    f"the wrench on {topics.wrench} is {(now - self._wrench[2]) * 1e3:.3g} ms "
                    f"old (over 5 of its {self.wrench_period * 1e3:g}-ms periods); the last "
                    "command is held"
                )
                break
            q = np.asarray(message.position, dtype=float)[self._joints(list(message.name))]
            pose = cycle.robot.pose(q)
            t = round((stamp - first_stamp) / settings.cycle) * settings.cycle
            command = cycle(t, q, self._force(pose))
            publish(command, message.header.stamp)
            report.answered += 1
            report.times.add(received)
            tell(message.header.stamp, report)  # after the command: it never waits for these
            last = now
            k += 1
            if k % 100 == 0:
                self._check_publishers(node, report)
        return report

    def _await_wrench(self, executor: Any, stamp: float) -> None:
        """Let the state's own wrench arrive: the two topics' messages race each other.

        A wrench stamped as the state is waited for (in lock-step until it comes, else
        for at most a tenth of a cycle, the newest one being used then).
        """
        settings = self.cycle.settings
        limit = settings.stop_after if settings.lockstep else 0.1 * settings.cycle
        give_up = time.perf_counter() + limit
        while (self._wrench is None or self._wrench[3] < stamp - 1e-9) and (
            time.perf_counter() < give_up
        ):
            executor.spin_once(timeout_sec=0.0002)

    def _check_publishers(self, node: Any, report: SessionReport) -> None:
        count = node.count_publishers(self.topics.command)
        if count > 1:
            report.stopped = (
                f"another node publishes on {self.topics.command} ({count} publishers): two "
                "controllers must not command one arm; the session ends"
            )

    def _publisher(self, node: Any) -> Callable[[np.ndarray, Any], None]:
        topics = self.topics
        names = list(topics.command_joints) or self.model_names
        order = joint_order(self.model_names, names, "--command-joints")
        back = np.empty(len(names), dtype=np.int64)
        back[order] = np.arange(len(order))
        if topics.command_type == "position":
            from std_msgs.msg import Float64MultiArray

            pub = node.create_publisher(Float64MultiArray, topics.command, 10)

            def send(q: np.ndarray, stamp: Any) -> None:
                del stamp
                message = Float64MultiArray()
                message.data = [float(q[i]) for i in back]
                pub.publish(message)

            return send
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        pub = node.create_publisher(JointTrajectory, topics.command, 10)
        step = self.cycle.settings.cycle
        span = Duration(sec=int(step), nanosec=round((step - int(step)) * 1e9))

        def send_trajectory(q: np.ndarray, stamp: Any) -> None:
            message = JointTrajectory()
            message.header.stamp = stamp
            message.joint_names = names
            point = JointTrajectoryPoint()
            point.positions = [float(q[i]) for i in back]
            point.time_from_start = span
            message.points = [point]
            pub.publish(message)

        return send_trajectory


class _StatePublishers:
    """What the node does, on its own topics (rqt, PlotJuggler, foxglove read them).

    ``~/contact_wrench`` (``WrenchStamped``: the wrench the controller used, in the task
    frame, ``frame_id`` ``cmffc_task``, or ``base`` where the task frame is the base's),
    ``~/task_frame`` (``PoseStamped``, base frame: the task frame's axes, at the tool point),
    ``~/command_pose`` (``PoseStamped``: the commanded tool pose), ``~/damping`` and
    ``~/selection`` (``Float64MultiArray``: the desired damping per axis, the selection S),
    ``~/status`` (``diagnostic_msgs/DiagnosticStatus``: the mode; the guard; the desired
    force; the object estimate; the states superseded so far).
    """

    def __init__(self, node: Any, cycle: Ros2Cycle) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from std_msgs.msg import Float64MultiArray

        self.cycle = cycle
        self.types = (WrenchStamped, PoseStamped, Float64MultiArray, DiagnosticStatus, KeyValue)
        self.wrench = node.create_publisher(WrenchStamped, "~/contact_wrench", 10)
        self.task = node.create_publisher(PoseStamped, "~/task_frame", 10)
        self.pose = node.create_publisher(PoseStamped, "~/command_pose", 10)
        self.damping = node.create_publisher(Float64MultiArray, "~/damping", 10)
        self.selection = node.create_publisher(Float64MultiArray, "~/selection", 10)
        self.status = node.create_publisher(DiagnosticStatus, "~/status", 10)

    def __call__(self, stamp: Any, report: SessionReport) -> None:
        wrench_type, pose_type, array_type, status_type, pair = self.types
        cycle, k = self.cycle, report.cycles - 1
        command = cycle.command
        axes = None if cycle.task_frame is None else cycle.task_frame()
        wrench = wrench_type()
        wrench.header.stamp = stamp
        wrench.header.frame_id = "base" if axes is None else TASK_FRAME_ID
        used = cycle.last_wrench
        if used is not None:
            if axes is not None:  # base -> task: the axes' components
                used = np.concatenate((axes.T @ used[:3], axes.T @ used[3:]))
            f, t = wrench.wrench.force, wrench.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in used)
        self.wrench.publish(wrench)
        task = pose_type()
        task.header.stamp, task.header.frame_id = stamp, "base"
        tool = report.position[k] if 0 <= k < report.t.size else np.zeros(3)
        task.pose.position.x, task.pose.position.y, task.pose.position.z = (float(v) for v in tool)
        x, y, z, w = pin.Quaternion(np.eye(3) if axes is None else axes).coeffs().tolist()
        o = task.pose.orientation
        o.x, o.y, o.z, o.w = x, y, z, w
        self.task.publish(task)
        pose = pose_type()
        pose.header.stamp, pose.header.frame_id = stamp, "base"
        target = (
            cycle.command_pose if cycle.kind == "cartesian" else cycle.robot.pose(cycle.command_q)
        )
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            float(v) for v in target[:3, 3]
        )
        x, y, z, w = pin.Quaternion(target[:3, :3]).coeffs().tolist()
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = x, y, z, w
        self.pose.publish(pose)
        if command is not None:
            self.damping.publish(array_type(data=[float(v) for v in command.damping]))
            self.selection.publish(array_type(data=[float(v) for v in command.selection]))
        status = status_type()
        status.name, status.hardware_id = "cmffc", "ros2_control arm"
        guard = str(report.status[k]) if 0 <= k < report.status.size else ""
        status.level = status_type.WARN if guard else status_type.OK
        status.message = command.mode if command is not None else "fault"
        values = [("guard", guard), ("superseded", str(report.superseded))]
        if command is not None:
            values.append(("desired_force", repr(float(command.desired_force))))
        if 0 <= k < report.stiffness_estimate.size and math.isfinite(report.stiffness_estimate[k]):
            values.append(("object_stiffness", repr(float(report.stiffness_estimate[k]))))
            values.append(("object_damping", repr(float(report.damping_estimate[k]))))
        status.values = [pair(key=key, value=value) for key, value in values]
        self.status.publish(status)

"""The plant: the rigid arm and the object of Eq. (12), integrated by Runge–Kutta–Gill.

`Plant` is the physics (the state derivative under held joint torques);
`ServoedArm` is that physics under the robot's own position servo, one controller
sample at a time: what the closed loop of `cmffc.sim.loop` drives in a simulation,
and what every robot emulator drives behind its interface.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, NamedTuple, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from cmffc.control.types import Command
from cmffc.exceptions import ConfigError, SimulationDiverged, SingularityError
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.robot import Robot, RobotState
from cmffc.model.spatial import CartesianReference, JointReference
from cmffc.world.surfaces import Plane, Surface

__all__ = [
    "MAX_JOINT_SPEED",
    "DelayLine",
    "Measurement",
    "Plant",
    "SampledPlant",
    "Servo",
    "ServoedArm",
    "rkg_step",
]

_R2 = np.sqrt(0.5)

#: Joint speed [rad/s] above which a run counts as diverged: some hundred times what an
#: industrial arm can do (its fastest axes turn at about 10 rad/s).
MAX_JOINT_SPEED = 1000.0


def rkg_step(f: Callable[[np.ndarray], np.ndarray], y: np.ndarray, h: float) -> np.ndarray:
    """One Runge–Kutta–Gill step of size ``h`` for ``y' = f(y)`` (fourth order)."""
    stage = compiled_kernel("rkg_stage")
    if stage is not None:  # the same arithmetic as below, one compiled call per stage
        k1, z = stage(y, y, f(y), h, 1)
        k2, z = stage(y, k1, f(z), h, 2)
        k3, z = stage(y, k2, f(z), h, 3)
        last = compiled_kernel("rkg_last")
        assert last is not None  # the stages' backend gives both
        out: np.ndarray = last(y, k1, k2, k3, f(z), h)
        return out
    k1 = h * f(y)
    k2 = h * f(y + 0.5 * k1)
    k3 = h * f(y + (_R2 - 0.5) * k1 + (1.0 - _R2) * k2)
    k4 = h * f(y - _R2 * k2 + (1.0 + _R2) * k3)
    result: np.ndarray = y + (k1 + 2.0 * (1.0 - _R2) * k2 + 2.0 * (1.0 + _R2) * k3 + k4) / 6.0
    return result


class Servo(Protocol):
    """An inner servo: a reference and the measured state in, joint torques [N·m] out."""

    def torque(self, ref: Any, state: RobotState) -> np.ndarray:
        """Joint torques that track ``ref`` (the reference type the servo is made for)."""
        ...


class Plant:
    """The arm and the object: state derivative, measurements, integration.

    The state is ``y = (q, q̇)`` [rad, rad/s].
    """

    def __init__(self, robot: Robot, plane: Surface) -> None:
        self.robot, self.plane, self.n = robot, plane, robot.n
        # a flat object's contact law as numbers, for the compiled kernel (Plane's own
        # law only: a subclass may change it)
        self._flat: tuple[Any, ...] | None = None
        self._scratch: tuple[np.ndarray, ...] | None = None  # the compiled step's buffers
        if type(plane) is Plane:
            layer = plane.layer_depth
            self._flat = (
                plane.normal, float(plane.normal @ plane.point), plane.stiffness,
                plane.damping, math.inf if layer is None else layer, plane.inner_stiffness,
                plane.inner_damping, plane.friction, plane.slip_speed,
            )  # fmt: skip

    def advance(self, y: np.ndarray, tau: np.ndarray, h: float, steps: int) -> np.ndarray:
        """The state after ``steps`` Runge–Kutta–Gill steps of ``h`` [s] under held ``tau``."""
        flat = self._flat
        stage = compiled_kernel("rkg_arm_stage") if flat is not None else None
        if flat is not None and stage is not None:  # a flat object: compiled arithmetic
            last = compiled_kernel("rkg_arm_last")
            torque = compiled_kernel("flat_contact_torque")
            assert last is not None  # one backend gives all three
            assert torque is not None
            n, dynamics, arguments = self.n, self.robot.forward_dynamics_at_tool, (tau, *flat)
            if self._scratch is None:  # the stages' k and points, and the torques: reused
                self._scratch = (*(np.empty(2 * n) for _ in range(5)), np.empty(n))
            k1, k2, k3, za, zb, total = self._scratch

            def qdd(z: np.ndarray) -> np.ndarray:
                # derivative()'s second half: two Pinocchio calls (the tool Jacobian with
                # the tool point, then ABA) and the kernel for the contact force's torques
                # between them, with the tool's velocity taken as J q̇ (no second pass)
                return dynamics(z[:n], z[n:], torque, arguments, total)

            for _ in range(steps):
                stage(y, y, y, qdd(y), h, 1, k1, za)
                stage(y, k1, za, qdd(za), h, 2, k2, zb)
                stage(y, k2, zb, qdd(zb), h, 3, k3, za)
                y_next = np.empty(2 * n)  # the new state: the caller keeps it
                last(y, k1, k2, k3, za, qdd(za), h, y_next)
                y = y_next
            return y
        for _ in range(steps):
            y = rkg_step(lambda z: self.derivative(z, tau), y, h)
        return y

    def wrench(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The object's wrench on the tool [N; N·m] at joint state (q, q̇)."""
        position, velocity = self.robot.tool_point_motion(q, qd)
        return self.plane.wrench(position, velocity)

    def wrench_and_pose(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`wrench()` and the tool pose (4×4 [m]) at (q, q̇), from one kinematic pass."""
        pose, position, velocity = self.robot.tool_pose_and_motion(q, qd)
        return self.plane.wrench(position, velocity), pose

    def derivative(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ẏ = (q̇, q̈) under joint torques ``tau`` [N·m] and the object's force."""
        q, qd = y[: self.n], y[self.n :]
        position, velocity = self.robot.tool_point_motion(q, qd)
        force = self.plane.force(position, velocity)
        out = np.empty(2 * self.n)
        out[: self.n] = qd
        out[self.n :] = self.robot.forward_dynamics_unchecked(q, qd, tau, force)
        return out


T = TypeVar("T")


class DelayLine(Generic[T]):
    """Values that arrive a fixed number of ticks after they are sent.

    `at()` gives the latest value arrived, and ``initial`` until the first arrives.

    Args:
        steps: the delay in ticks (servo periods), ≥ 0.
        initial: what there is before anything has arrived (None: set by the first send).
    """

    def __init__(self, steps: int, initial: T | None = None) -> None:
        if not (isinstance(steps, int) and steps >= 0):
            raise ConfigError(f"delay = {steps!r} servo periods; it must be a whole number >= 0")
        self.steps = steps
        self._queue: deque[tuple[int, T]] = deque()
        self._current: T | None = initial

    def send(self, tick: int, value: T) -> None:
        """Send ``value`` at ``tick``: it arrives at ``tick + steps``."""
        self._queue.append((tick + self.steps, value))

    def at(self, tick: int) -> T:
        """What has arrived by ``tick`` (the latest), or the initial value before that.

        Raises:
            ValueError: nothing has arrived and there is no initial value.
        """
        queue = self._queue
        while queue and queue[0][0] <= tick:
            self._current = queue.popleft()[1]
        if self._current is None:
            raise ValueError("DelayLine.at: nothing has arrived and no initial value was given")
        return self._current


class Measurement(NamedTuple):
    """What a plant shows at a sampling instant.

    Attributes:
        q: joint angles [rad], (n,).
        qd: joint velocities [rad/s], (n,).
        wrench: the object's true wrench on the tool [N; N·m], base frame, (6,).
        pose: the tool pose, 4×4, base frame [m].
        contact_force: the contact force along the local normal [N], or None to log
            the wrench's part along the first contact's normal (a flat object).
        sensed: the wrench and the pose as the force sensor reports them now (a delayed
            sensor's are older), or None: ``wrench`` and ``pose``.
    """

    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray
    pose: np.ndarray
    contact_force: float | None
    sensed: tuple[np.ndarray, np.ndarray] | None = None


class SampledPlant(Protocol):
    """What the closed loop drives: measured at each sample, then held for one sample."""

    joints: int

    def measure(self) -> Measurement:
        """The state at this sampling instant."""
        ...

    def hold(self, command: Command, t: float) -> None:
        """Apply ``command`` until the next sample (``t`` [s] is this sample's time)."""


class ServoedArm:
    """The arm and the object under the robot's own position servo, a sample at a time.

    A position command goes to the servo, which runs ``servo_substeps`` times per sample
    and holds its torque in between; a torque command is applied directly. The plant is
    integrated with ``integration_substeps`` Runge–Kutta–Gill steps per servo period.

    Args:
        robot: the arm.
        plane: the object.
        q0: the start pose [rad], within the joint limits; the arm starts at rest.
        dt: the controller's sample time [s].
        servo: the servo for position commands (None for a torque controller).
        servo_substeps: servo updates per sample, ≥ 1.
        integration_substeps: Runge–Kutta–Gill steps per servo update, ≥ 1.
        local_force: log the contact force along the local normal even on a flat object.
        command_delay: servo periods a command takes to reach the servo, ≥ 0 (until the
            first arrives, the servo holds the start pose).
        sensor_delay: servo periods by which the sensed wrench and pose lag, ≥ 0.

    Raises:
        ConfigError: a start pose that is not finite or outside the joint limits, or a
            delay that is not a whole number ≥ 0.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        q0: npt.ArrayLike,
        dt: float,
        servo: Servo | None = None,
        servo_substeps: int = 1,
        integration_substeps: int = 1,
        local_force: bool = False,
        command_delay: int = 0,
        sensor_delay: int = 0,
    ) -> None:
        self.robot, self.plane, self.servo = robot, plane, servo
        self.plant = Plant(robot, plane)
        self.joints = robot.n
        self.y = np.concatenate((_start(robot, q0), np.zeros(robot.n)))
        self.substeps, self.integration_substeps = servo_substeps, integration_substeps
        self.dt = float(dt)
        self.h = dt / servo_substeps / integration_substeps
        self.local_force = local_force or not plane.flat
        self._tick = 0
        self._start = self.robot.pose(self.y[: self.joints])
        self._commands: DelayLine[Command] | None = (
            DelayLine(command_delay) if command_delay else None
        )
        self._sensed: DelayLine[tuple[np.ndarray, np.ndarray]] | None = None
        if sensor_delay:
            self._sensed = DelayLine(sensor_delay, self._view())

    def measure(self) -> Measurement:
        """The joint state, the true wrench and the tool pose now."""
        n = self.joints
        q, qd = self.y[:n].copy(), self.y[n:].copy()
        local = None
        if self.local_force:  # along the local normal, not the first contact's
            local = self._normal_force(q, qd)
        wrench, pose = self._wrench_and_pose(q, qd)
        sensed = None if self._sensed is None else self._sensed.at(self._tick)
        return Measurement(q, qd, wrench, pose, local, sensed)

    def _view(self) -> tuple[np.ndarray, np.ndarray]:
        """What the force sensor sees now: the wrench on the tool and the tool pose."""
        n, y = self.joints, self.y
        q, qd = y[:n].copy(), y[n:].copy()
        return self._wrench_and_pose(q, qd)

    # the physics: what another engine's plant replaces (`cmffc.sim.mujoco.MujocoArm`)
    def _advance(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The state one servo period after ``y`` under held joint torques ``tau``."""
        return self.plant.advance(y, tau, self.h, self.integration_substeps)

    def _wrench(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The object's wrench on the tool [N; N·m], base frame, at the current state."""
        return self.plant.wrench(q, qd)

    def _wrench_and_pose(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`_wrench()` and the tool pose (4×4 [m]): what a measurement takes, in one pass."""
        return self.plant.wrench_and_pose(q, qd)

    def _normal_force(self, q: np.ndarray, qd: np.ndarray) -> float:
        """The contact force along the local normal [N] at the current state."""
        return self.plane.normal_force(*self.robot.tool_point_motion(q, qd))

    def _held(self, command: Command) -> Command:
        """``command`` holding the start pose at rest: what the servo has before the first."""
        zero, q0 = np.zeros(6), self.y[: self.joints].copy()
        if command.joint is not None:
            still = np.zeros(self.joints)
            return command._replace(joint=JointReference(q0, still, still))
        start = self._start
        return command._replace(
            cartesian=CartesianReference(start[:3, 3].copy(), start[:3, :3].copy(), zero, zero)
        )

    def hold(self, command: Command, t: float) -> None:
        """One sample of ``command`` under the servo (it arrives ``command_delay`` later).

        Raises:
            SimulationDiverged: the state became non-finite or impossibly fast.
        """
        n, line = self.joints, self._commands
        if line is not None:
            if self._tick == 0:
                line = self._commands = DelayLine(line.steps, self._held(command))
            line.send(self._tick, command)
        try:
            for _ in range(self.substeps):
                active = command if line is None else line.at(self._tick)
                tau = self._torque(active, self.y[:n], self.y[n:])
                self.y = self._advance(self.y, tau)
                self._tick += 1
                if self._sensed is not None:
                    self._sensed.send(self._tick, self._view())
        except SingularityError:
            if _speed(self.y, n) <= MAX_JOINT_SPEED:
                raise
        y = self.y
        speed = _speed(y, n)
        if not speed <= MAX_JOINT_SPEED:
            raise SimulationDiverged(t + self.dt, speed)

    def _torque(self, command: Command, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if command.torque is not None:
            return command.torque
        ref = command.cartesian if command.cartesian is not None else command.joint
        if ref is None or self.servo is None:
            raise ConfigError("a position command needs a servo: pass servo=... to simulate()")
        return self.servo.torque(ref, self.robot.state(q, qd))


def _speed(y: np.ndarray, n: int) -> float:
    """The largest joint speed [rad/s] of state ``y``; NaN if any part of it is not finite."""
    values = y.tolist()
    if not math.isfinite(sum(values)):
        return math.nan
    return float(max(map(abs, values[n:])))


def _start(robot: Robot, q0: npt.ArrayLike) -> np.ndarray:
    q = np.asarray(q0, dtype=float)
    if q.shape != (robot.n,) or not np.all(np.isfinite(q)):
        raise ConfigError(f"q0 must be {robot.n} finite joint angles [rad], got {q0!r}")
    outside = np.flatnonzero((q < robot.lower_limits) | (q > robot.upper_limits))
    if outside.size:
        i = int(outside[0])
        raise ConfigError(
            f"q0[{i}] = {q[i]:.4f} rad is outside joint {i + 1}'s limits "
            f"[{robot.lower_limits[i]:.4f}, {robot.upper_limits[i]:.4f}] rad"
        )
    return q

"""Inner position servos: what turns a position command into joint torques.

These stand for the robot's own, "technically opened" servo of section 2.2: the
resolved acceleration controller of Eq. (8) in Cartesian space, and joint-space
computed torque. Both use the exact model (M, H, G, J, J̇q̇) of the robot.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError
from cmffc.robot import Robot, RobotState
from cmffc.spatial import CartesianReference, JointReference, cartesian_error
from cmffc.validation import positive_gains

__all__ = ["ComputedTorque", "ResolvedAcceleration", "ServoType", "make_servo", "servo_gains"]


class ResolvedAcceleration:
    r"""Resolved acceleration control, Eq. (8), position and orientation.

    .. math:: \tau = M J^{-1}\{\ddot x_c + K_v(\dot x_c - \dot x) + K_p(x_c - x)
              - \dot J \dot\theta\} + H + G

    With an exact model each Cartesian axis follows :math:`\ddot e + K_v\dot e + K_p e = 0`
    (plus the external wrench filtered through :math:`M_x^{-1}`).

    Args:
        robot: the arm.
        kp: position gains per Cartesian axis [1/s²], (6,) or scalar, > 0.
        kv: velocity gains per axis [1/s], (6,) or scalar, > 0.
    """

    def __init__(self, robot: Robot, kp: npt.ArrayLike, kv: npt.ArrayLike) -> None:
        self.robot = robot
        self.kp = positive_gains(kp, 6, "servo kp")
        self.kv = positive_gains(kv, 6, "servo kv")

    def torque(self, ref: CartesianReference, state: RobotState) -> np.ndarray:
        """Joint torques [N·m] that track ``ref`` from the measured ``state``."""
        err = cartesian_error(ref.position, ref.rotation, state.pose)
        acc = ref.acceleration + self.kv * (ref.velocity - state.velocity) + self.kp * err
        acc -= state.jacobian_dot_qdot
        tau: np.ndarray = state.inertia @ (state.jacobian_inverse @ acc)
        tau += state.coriolis
        tau += state.gravity
        return tau


class ComputedTorque:
    r"""Joint-space computed torque control.

    .. math:: \tau = M\{\ddot\theta_c + K_v(\dot\theta_c - \dot\theta)
              + K_p(\theta_c - \theta)\} + H + G

    Args:
        robot: the arm.
        kp: position gains per joint [1/s²], (n,) or scalar, > 0.
        kv: velocity gains per joint [1/s], (n,) or scalar, > 0.
    """

    def __init__(self, robot: Robot, kp: npt.ArrayLike, kv: npt.ArrayLike) -> None:
        self.robot = robot
        self.kp = positive_gains(kp, robot.n, "servo kp")
        self.kv = positive_gains(kv, robot.n, "servo kv")

    def torque(self, ref: JointReference, state: RobotState) -> np.ndarray:
        """Joint torques [N·m] that track ``ref`` from the measured ``state``."""
        acc = ref.qdd + self.kv * (ref.qd - state.qd) + self.kp * (ref.q - state.q)
        tau: np.ndarray = state.inertia @ acc + state.coriolis + state.gravity
        return tau


ServoType = Literal["resolved-acceleration", "computed-torque"]


def servo_gains(bandwidth: float) -> tuple[float, float]:
    """Critically damped servo gains from a bandwidth ω [rad/s]: kp = ω² [1/s²], kv = 2ω [1/s].

    The one place where a scenario's ``servo.bandwidth`` becomes gains (simulator and RSI
    emulator alike).
    """
    if not (np.isfinite(bandwidth) and bandwidth > 0):
        raise ConfigError(f"servo bandwidth = {bandwidth!r} rad/s; it must be finite and > 0")
    return bandwidth * bandwidth, 2.0 * bandwidth


def make_servo(
    robot: Robot, kind: ServoType, bandwidth: float
) -> ResolvedAcceleration | ComputedTorque:
    """The inner servo ``kind`` for ``robot`` with the gains of :func:`servo_gains`."""
    kp, kv = servo_gains(bandwidth)
    if kind == "resolved-acceleration":
        return ResolvedAcceleration(robot, kp, kv)
    if kind == "computed-torque":
        return ComputedTorque(robot, kp, kv)
    raise ConfigError(f"servo type {kind!r}; use 'resolved-acceleration' or 'computed-torque'")

"""Inner position servos: what turns a position command into joint torques.

These stand for the robot's own, "technically opened" servo of section 2.2: the
resolved acceleration controller of Eq. (8) in Cartesian space, and joint-space
computed torque. Both use the exact model (M, H, G, J, J̇q̇) of the robot.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cmffc.control.types import JointReference
from cmffc.robot import Robot, RobotState
from cmffc.trajectory import CartesianReference
from cmffc.validation import positive_gains

__all__ = ["ComputedTorque", "ResolvedAcceleration", "cartesian_error"]


def cartesian_error(
    ref_position: np.ndarray, ref_rotation: np.ndarray, pose: np.ndarray
) -> np.ndarray:
    r"""Pose error (position [m]; rotation vector [rad]) of a reference from ``pose``, base frame.

    The rotation part is :math:`\log(R_{ref} R^T)`, the rotation that takes the tool's
    orientation to the reference, as a base-frame rotation vector.
    """
    err = np.empty(6)
    err[:3] = ref_position - pose[:3, 3]
    err[3:] = pin.log3(ref_rotation @ pose[:3, :3].T)
    return err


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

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
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.robot import Robot, RobotState
from cmffc.model.spatial import CartesianReference, JointReference, cartesian_error
from cmffc.validation import positive_gains

__all__ = ["ComputedTorque", "ResolvedAcceleration", "ServoType", "make_servo", "servo_gains"]


class ResolvedAcceleration:
    r"""Resolved acceleration control, Eq. (8), position and orientation.

    $$
    \tau = M J^{-1}\{\ddot x_c + K_v(\dot x_c - \dot x) + K_p(x_c - x)
    - \dot J \dot\theta\} + H + G
    $$

    With an exact model each Cartesian axis follows $\ddot e + K_v\dot e + K_p e = 0$
    (plus the external wrench filtered through $M_x^{-1}$).

    A redundant arm (n > 6) uses the dynamically consistent generalised inverse
    $\bar J = M^{-1}J^T M_x$ for $J^{-1}$ and adds a posture torque in the
    null space, $(I - J^T\bar J^T) M\{K_{pn}(q_r - q) - K_{vn}\dot q\}$, which
    holds the elbow near ``posture`` without any effect on the tool's motion
    ($J M^{-1}(I - J^T\bar J^T) = 0$).

    Args:
        robot: the arm.
        kp: position gains per Cartesian axis [1/s²], (6,) or scalar, > 0.
        kv: velocity gains per axis [1/s], (6,) or scalar, > 0.
        posture: joint angles the null space is held near [rad], (n,) (redundant arms;
            default: the first measured pose).
        posture_kp: the posture's stiffness [1/s²], > 0 (default: the mean of ``kp``/4).
        posture_kv: its damping [1/s], > 0 (default: critical for ``posture_kp``).
    """

    def __init__(
        self,
        robot: Robot,
        kp: npt.ArrayLike,
        kv: npt.ArrayLike,
        posture: npt.ArrayLike | None = None,
        posture_kp: float | None = None,
        posture_kv: float | None = None,
    ) -> None:
        self.robot = robot
        self._six = robot.n == 6  # the kernels' arm: six joints
        self.kp = positive_gains(kp, 6, "servo kp")
        self.kv = positive_gains(kv, 6, "servo kv")
        self.posture = None if posture is None else np.asarray(posture, dtype=float).copy()
        pkp = float(np.mean(self.kp)) / 4.0 if posture_kp is None else float(posture_kp)
        pkv = 2.0 * np.sqrt(pkp) if posture_kv is None else float(posture_kv)
        self.posture_kp = float(positive_gains(pkp, 1, "servo posture_kp")[0])
        self.posture_kv = float(positive_gains(pkv, 1, "servo posture_kv")[0])

    def torque(self, ref: CartesianReference, state: RobotState) -> np.ndarray:
        r"""Joint torques [N·m] that track ``ref`` from the measured ``state``.

        The joint accelerations $\ddot q = J^{-1}\{\dots\}$ of Eq. (8), then
        $M\ddot q + H + G$ in one recursive Newton-Euler pass
        (`RobotState.inverse_dynamics`): the same torques as forming M, for less.
        """
        kernel = compiled_kernel("servo_acceleration") if self._six else None
        if kernel is not None:  # the same arithmetic as below, in one compiled call
            qdd, j_inv = np.empty(6), state.known_jacobian_inverse
            if j_inv is None:  # the inverse too, in the same call; kept in the state
                inverting = compiled_kernel("servo_acceleration_inverting")
                j_inv = np.empty((6, 6))
                measure = inverting(  # type: ignore[misc]
                    ref.position, ref.rotation, ref.velocity, ref.acceleration, state.pose,
                    state.jacobian, state.qd, state.jacobian_dot_qdot, self.kp, self.kv,
                    qdd, j_inv,
                )  # fmt: skip
                state.adopt_jacobian_inverse(j_inv, measure)  # refused near a singularity
            else:
                kernel(
                    ref.position, ref.rotation, ref.velocity, ref.acceleration, state.pose,
                    state.jacobian, state.qd, state.jacobian_dot_qdot, j_inv, self.kp,
                    self.kv, qdd,
                )  # fmt: skip
            return state.inverse_dynamics(qdd)
        err = cartesian_error(ref.position, ref.rotation, state.pose)
        acc = ref.acceleration + self.kv * (ref.velocity - state.velocity) + self.kp * err
        acc -= state.jacobian_dot_qdot
        tau = state.inverse_dynamics(state.jacobian_inverse @ acc)
        if state.q.size > 6:  # the null space of a redundant arm: hold the posture
            if self.posture is None:
                self.posture = state.q.copy()
            wanted = state.inertia @ (
                self.posture_kp * (self.posture - state.q) - self.posture_kv * state.qd
            )
            j, j_bar = state.jacobian, state.jacobian_inverse
            tau += wanted - j.T @ (j_bar.T @ wanted)
        return tau


class ComputedTorque:
    r"""Joint-space computed torque control.

    $$
    \tau = M\{\ddot\theta_c + K_v(\dot\theta_c - \dot\theta)
    + K_p(\theta_c - \theta)\} + H + G
    $$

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
        tau: np.ndarray = state.inverse_dynamics(acc)  # M acc + H + G, one RNEA pass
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
    """The inner servo ``kind`` for ``robot`` with the gains of `servo_gains()`."""
    kp, kv = servo_gains(bandwidth)
    if kind == "resolved-acceleration":
        return ResolvedAcceleration(robot, kp, kv)
    if kind == "computed-torque":
        return ComputedTorque(robot, kp, kv)
    raise ConfigError(f"servo type {kind!r}; use 'resolved-acceleration' or 'computed-torque'")

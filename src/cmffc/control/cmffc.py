r"""Position-based compliance model following force control (CMFFC), Eqs. (3)–(7), (9), (10), (19).

The compliance model $B_d\dot X + K_d X = u$, $X = x - x_d$,
$u = SF + (I-S)K_f(F - F_d)$ (Eq. 3, whose printed "$X = AX + Bu$" lacks the
dot on the left), is discretised exactly for ``u`` held over a sample (Eq. 5):

$$
X(k) = e^{-B_d^{-1}K_d\Delta t}X(k-1) - (e^{-B_d^{-1}K_d\Delta t} - I)K_d^{-1}u(k)
$$

which gives the position command of Eq. (6). Misprints resolved here:

* Eq. (19) drops the $K_d^{-1}$ of Eq. (6); it is restored (Eq. 19 is Eq. 6 with
  $\tilde B_d$, and without $K_d^{-1}$ its units would not even match).
* Eq. (7) prints $e^{+(B_d^{-1}K_d)\Delta t}$; the exponent is negative as in Eq. (6)
  (with a positive exponent the command would grow without bound).

Since $B_d$ and $K_d$ are diagonal, the matrix exponential is the element-wise
exponential of the diagonal; the tests check it against ``scipy.linalg.expm``.
The command's velocity and acceleration are the backward differences of Eqs. (9), (10).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cmffc.control.damping import ConstantDamping, DampingPolicy, PolicySample, model_gains
from cmffc.control.supervisor import FORCE, Phase, Supervisor
from cmffc.control.types import Command, Diagnostics, Output, Sample, reading
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.robot import Robot
from cmffc.model.spatial import CartesianReference, CommandDifferences, JointReference

__all__ = ["CartesianCmffc", "JointCmffc", "compliance_step", "discretise"]


def discretise(
    damping: np.ndarray, stiffness: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    r"""Exact zero-order-hold discretisation of the diagonal model $B_d\dot X + K_d X = u$.

    Args:
        damping: diagonal of $B_d$ [N·s/m], > 0.
        stiffness: diagonal of $K_d$ [N/m], ≥ 0. Where it is 0 the model is the
            integrator $B_d\dot X = u$ (the limit of the formula below).
        dt: sampling time [s].

    Returns:
        ``(phi, gamma)`` with $X(k) = \phi X(k-1) + \gamma u(k)$:
        $\phi = e^{-K_d\Delta t/B_d}$ and $\gamma = (1-\phi)/K_d$ [m/N]
        ($\Delta t/B_d$ where $K_d = 0$; computed with ``expm1``, so that a
        small $K_d$ loses no digits).
    """
    if damping.ndim == 1 and damping.shape == np.shape(stiffness) and damping.size <= 6:
        # a controller's diagonal, every sample: six floats cost a tenth of the array calls
        phis, gammas = [], []
        try:
            for b, k in zip(damping.tolist(), stiffness.tolist(), strict=True):
                a = k / b * dt
                phis.append(math.exp(-a))
                # (1 - e^-a)/Kd = (dt/Bd)(1 - e^-a)/a, with (1 - e^-a)/a -> 1 as a -> 0
                gammas.append(dt / b * (-math.expm1(-a) / a if a > 0.0 else 1.0))
        except (ZeroDivisionError, OverflowError):
            pass  # Bd = 0 or an overflow: the array form gives its inf or NaN
        else:
            return np.array(phis), np.array(gammas)
    rate = stiffness / damping * dt
    phi = np.exp(-rate)
    ratio = np.divide(-np.expm1(-rate), rate, out=np.ones_like(rate), where=rate > 0)
    return phi, dt / damping * ratio


def compliance_step(
    previous: np.ndarray, u: np.ndarray, damping: np.ndarray, stiffness: np.ndarray, dt: float
) -> np.ndarray:
    """One step of Eq. (5): X(k) from X(k-1) and the input u(k) held over the sample."""
    phi, gamma = discretise(damping, stiffness, dt)
    result: np.ndarray = phi * previous + gamma * u
    return result


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _rotation6(rotation: np.ndarray) -> np.ndarray:
    """diag(R, R): a wrench's or a small offset's (translation; rotation vector) rotation."""
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = rotation
    return out


class _PoseQueries:
    """A controller's answers to its damping policy (`PolicyContext`), on demand.

    One per controller, pointed at each sample in turn: the policy asks only for what it
    needs (a constant damping asks for nothing, and no robot state is computed).
    """

    def __init__(self, controller: _CmffcBase, sample: Sample) -> None:
        self._controller, self.sample = controller, sample

    def cartesian_inertia(self) -> np.ndarray:
        """The diagonal of Mx along the model's axes: the task frame's, if any."""
        c, sample = self._controller, self.sample
        if c.inertia is not None:
            return c.inertia(sample)
        r = c.supervisor.task_rotation
        state = c.robot.state(sample.q, sample.qd)
        if r is None:
            return state.cartesian_inertia_diagonal
        block = _rotation6(r)
        out: np.ndarray = np.diag(block.T @ state.cartesian_inertia @ block).copy()
        return out

    def tool_motion(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool point's position [m] and linear velocity [m/s], base frame."""
        state = self._controller.robot.state(self.sample.q, self.sample.qd)
        return state.pose[:3, 3], state.velocity[:3]


class _CmffcBase:
    """Shared parts of the two CMFFC forms: parameters, damping policy, model input u."""

    def __init__(
        self,
        robot: Robot,
        supervisor: Supervisor,
        *,
        stiffness: npt.ArrayLike,
        damping: npt.ArrayLike,
        force_gain: npt.ArrayLike,
        dt: float,
        policy: DampingPolicy | None = None,
        inertia: Callable[[Sample], np.ndarray] | None = None,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt = {dt!r} s; the sampling time must be finite and > 0")
        self.robot = robot
        self.supervisor = supervisor
        self.gains = model_gains(stiffness, damping, force_gain)
        self.stiffness, self.damping, self.force_gain = self.gains
        self.dt = float(dt)
        self.policy: DampingPolicy = ConstantDamping() if policy is None else policy
        self.inertia = inertia
        self._queries: _PoseQueries | None = None

    def set_target(
        self,
        pose: np.ndarray | None = None,
        wrench: np.ndarray | None = None,
        position: np.ndarray | None = None,
        force: float | None = None,
    ) -> None:
        """A runtime target pose (or position) and wrench: see `Supervisor.set_target()`."""
        self.supervisor.set_target(pose, wrench, position, force)

    def diagnostics(self) -> Diagnostics:
        """How often the damping policy raised the damping to a floor since `reset()`."""
        return Diagnostics(damping_floored=self.policy.floored)

    def _command(
        self,
        phase: Phase,
        damping: np.ndarray,
        cartesian: CartesianReference | None = None,
        joint: JointReference | None = None,
    ) -> Command:
        stiffness, viscosity = self.policy.estimates
        sup = self.supervisor
        # every field in `Command`'s order: positional, half the cost of keywords (0.5 us)
        return Command(
            phase.mode,  # mode
            damping,  # damping
            phase.selection,  # selection
            phase.desired.position,  # desired_position
            cartesian,  # cartesian
            joint,  # joint
            None,  # torque
            "",  # status
            sup.desired_force,  # desired_force
            stiffness,  # object_stiffness_estimate
            viscosity,  # object_damping_estimate
            sup.segment,  # segment
        )

    def _damping(self, phase: Phase, sample: Sample, wrench: np.ndarray) -> np.ndarray:
        """The policy's Bd for this sample."""
        sup = self.supervisor
        if self._queries is None:
            self._queries = _PoseQueries(self, sample)
        self._queries.sample = sample
        view = PolicySample(
            sample.t,
            phase.mode,
            phase.selection,
            wrench,
            sup.normal,
            sup.desired_force,
            not sample.t < sup.path_start,
        )
        return self.policy.damping(self.gains, view, self._queries)

    def _model_input(
        self, phase: Phase, wrench: np.ndarray, desired: np.ndarray | None = None
    ) -> np.ndarray:
        """The model's input u = S F + (I − S) Kf (F − Fd), in the frame of ``wrench``."""
        s = phase.selection
        target = self.supervisor.desired_wrench if desired is None else desired
        u: np.ndarray = s * wrench + (1.0 - s) * self.force_gain * (wrench - target)
        return u


class CartesianCmffc(_CmffcBase):
    r"""CMFFC in Cartesian space, Eq. (6) (Eq. 19 with critical damping), for a Cartesian servo.

    Each `step()` turns one force sample into a Cartesian position command with the
    finite-difference velocity and acceleration of Eqs. (9)–(10). Orientation is handled
    as a rotation-vector offset $X_\omega = \log(R R_d^T)$ of the command from the
    desired orientation.

    Args:
        robot: the arm (for the Cartesian inertia of the critical damping).
        supervisor: mode, selection matrix and desired pose.
        stiffness: $K_d$ per axis [N/m; N·m/rad], > 0.
        damping: $B_d$ per axis [N·s/m; N·m·s/rad], > 0 (constant damping).
        force_gain: $K_f$ per axis, > 0.
        dt: sampling time Δt [s].
        policy: how Bd follows the sample (`DampingPolicy`:
            the critical damping of Eq. 18, the adaptive policy, ...); None: constant.
        inertia: where a policy takes the diagonal of Mx from (a function of the sample);
            None: the robot's at the measured pose. A reduced model of the loop
            (`cmffc.analysis.contact`) freezes it at the contact pose.
    """

    output: Output = "cartesian"

    def reset(self, sample: Sample) -> None:
        """Start from rest at the supervisor's initial desired pose."""
        self.supervisor.reset()
        self.policy.reset()
        ref = self.supervisor.start_reference(sample.t)
        self._differences = CommandDifferences(self.dt, ref.position, ref.rotation)
        self._offset = np.zeros(6)  # X(k-1) = x(k-1) - x_d(k-1), rotation as a vector
        self._previous_offset = np.zeros(3)  # X(k-2), translation: for the rate at a switch
        self._desired = ref

    @property
    def last_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The last commanded tool position [m] and rotation matrix."""
        d = self._differences
        return d.position, cast(np.ndarray, d.rotation)  # a Cartesian command has one

    def rebase(
        self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray | None = None
    ) -> None:
        """Continue the recursion of Eq. (6) from this command instead of the computed one.

        A safety guard calls it after limiting or holding a command, so that X(k-1) is
        what was really commanded (no wind-up), and so that the next finite difference of
        Eqs. (9)-(10) starts from it; ``velocity`` [m/s; rad/s] is the command's velocity
        (zero if not given).
        """
        self._offset = np.empty(6)
        self._offset[:3] = position - self._desired.position
        self._offset[3:] = pin.log3(rotation @ self._desired.rotation.T)
        self._differences.rebase(position, rotation, velocity)

    def step(self, sample: Sample) -> Command:
        """The position command for one sample (Eqs. 6, 9, 10)."""
        wrench = sample.wrench
        # `reading`'s check, its common case inline: a sum of floats is finite only if
        # every one is
        if wrench is None or wrench.shape != (6,) or not math.isfinite(sum(wrench.tolist())):
            wrench = reading(sample, "CartesianCmffc")
        sup = self.supervisor
        before = sup.mode
        # the rate matters only at the switch into force control: not computed once there
        rate = None if before == FORCE else (self._offset[:3] - self._previous_offset) / self.dt
        phase = sup.update(sample.t, wrench, self._offset[:3], rate)
        if sup.mode != before and sup.transferred is not None:  # the switch took X over
            self._offset[:3] = self._offset[:3] - sup.on_force_axes(self._offset[:3])
        damping = self._damping(phase, sample, wrench)
        stiffness = self.policy.model_stiffness(self.gains, phase.selection)
        r = sup.task_rotation
        desired = phase.desired
        kernel = compiled_kernel("cartesian_command")
        if kernel is not None:  # the same arithmetic as below, in one compiled call
            d, empty = self._differences, np.empty
            offset, position, rotation = empty(6), empty(3), empty((3, 3))
            velocity, acceleration = empty(6), empty(6)
            kernel(
                self._offset, wrench, sup.desired_wrench, phase.selection, self.force_gain,
                damping, stiffness, self.dt, _EYE3 if r is None else r, r is not None,
                desired.position, desired.rotation, d.position, d.rotation, d.velocity,
                offset, position, rotation, velocity, acceleration,
            )  # fmt: skip
            # the kernel filled new arrays: they become sample k-1 as they are (a rebase
            # without its copies and checks)
            d.position, d.rotation, d.velocity = position, rotation, velocity
            # (a view: the kernel's offset is a new array, and only the newest is written)
            self._previous_offset = self._offset[:3]
            self._offset, self._desired = offset, desired
            return self._command(
                phase,
                damping,
                cartesian=CartesianReference(position, rotation, velocity, acceleration),
            )
        if r is None:
            u = self._model_input(phase, wrench)
            offset = compliance_step(self._offset, u, damping, stiffness, self.dt)
        else:  # the model runs in the task frame: S, Bd, Kd, Kf are per task axis
            block = _rotation6(r)
            u = self._model_input(phase, block.T @ wrench, block.T @ sup.desired_wrench)
            local = compliance_step(block.T @ self._offset, u, damping, stiffness, self.dt)
            offset = block @ local
        position = desired.position + offset[:3]
        rotation = pin.exp3(offset[3:]) @ desired.rotation
        velocity, acceleration = self._differences(position, rotation)
        self._previous_offset = self._offset[:3].copy()
        self._offset, self._desired = offset, desired
        return self._command(
            phase, damping, cartesian=CartesianReference(position, rotation, velocity, acceleration)
        )


class JointCmffc(_CmffcBase):
    r"""CMFFC in joint space, Eq. (7) (exponent sign fixed), for a joint servo.

    $$
    \theta(k) = \theta_d(k) + J^{-1}e^{-B_d^{-1}K_d\Delta t}J\{\theta(k-1)
    - \theta_d(k-1)\} - J^{-1}\{e^{-B_d^{-1}K_d\Delta t} - I\}K_d^{-1}u(k)
    $$

    with J at the measured pose. The desired joint angles $\theta_d(k)$ follow the
    supervisor's desired pose by one closed-loop inverse-kinematics step per sample. The
    arguments are those of `CartesianCmffc`.
    """

    output: Output = "joint"

    def reset(self, sample: Sample) -> None:
        """Start from rest at the measured joint angles."""
        self.supervisor.reset()
        self.policy.reset()
        self._theta_d = sample.q.copy()
        self._differences = CommandDifferences(self.dt, sample.q)

    def step(self, sample: Sample) -> Command:
        """The joint position command for one sample (Eqs. 7, 9, 10 in joint space)."""
        wrench = reading(sample, "JointCmffc")
        phase = self.supervisor.update(sample.t, wrench)
        damping = self._damping(phase, sample, wrench)
        stiffness = self.policy.model_stiffness(self.gains, phase.selection)
        u = self._model_input(phase, wrench)
        # theta_d follows the desired pose by one checked inverse-kinematics step a sample
        theta_d = self.robot.ik_step(self._theta_d, phase.desired.position, phase.desired.rotation)
        jac = self.robot.state(sample.q, sample.qd).jacobian
        theta_previous = self._differences.position
        offset = compliance_step(
            jac @ (theta_previous - self._theta_d), u, damping, stiffness, self.dt
        )
        theta = theta_d + np.linalg.solve(jac, offset)
        velocity, acceleration = self._differences(theta)
        self._theta_d = theta_d
        return self._command(phase, damping, joint=JointReference(theta, velocity, acceleration))

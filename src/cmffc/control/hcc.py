r"""Torque-based hybrid compliance/force control (HCC), Eqs. (11) and (16).

$$
\tau = J^T[B_d(\dot x_d - \dot x) + SK_d(x_d - x) + (I-S)\{K_f(F - F_d) - F\}]
+ H - MJ^{-1}\dot J\dot\theta + G \qquad (11)
$$

Eq. (16) is Eq. (11) with $\tilde B_d$ of Eq. (15); it is printed without the ``+``
between the damping and the stiffness terms, a misprint restored here. With the exact
model the closed loop is Eq. (13):
$M_x\ddot x + B_d(\dot x - \dot x_d) + SK_d(x - x_d) = SF + (I-S)K_f(F - F_d)$.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cmffc.control.damping import CriticalDamping, model_gains
from cmffc.control.supervisor import APPROACH, Supervisor
from cmffc.control.types import Command, Diagnostics, Output, Sample, wrench_problem
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot, RobotState
from cmffc.model.spatial import cartesian_error

__all__ = ["Hcc"]


class Hcc:
    """Torque-based HCC (Eq. 11; Eq. 16 with critical damping from Eq. 15).

    Args:
        robot: the arm.
        supervisor: mode, selection matrix and desired pose.
        stiffness: $K_d$ per axis [N/m; N·m/rad], > 0.
        damping: $B_d$ per axis [N·s/m; N·m·s/rad], > 0.
        force_gain: $K_f$ per axis, > 0.
        critical: pose-following critical damping (Eq. 15), or None for constant damping.
    """

    output: Output = "torque"

    def __init__(
        self,
        robot: Robot,
        supervisor: Supervisor,
        *,
        stiffness: npt.ArrayLike,
        damping: npt.ArrayLike,
        force_gain: npt.ArrayLike,
        critical: CriticalDamping | None = None,
    ) -> None:
        if critical is not None and critical.law != "hcc":
            raise ConfigError("HCC uses the critical damping of Eq. (15): law='hcc'")
        self.robot = robot
        self.supervisor = supervisor
        self.stiffness, self.damping, self.force_gain = model_gains(stiffness, damping, force_gain)
        self.critical = critical
        #: samples with a missing or non-finite force reading
        self.faults = 0

    def reset(self, sample: Sample) -> None:
        """Start again in the approach mode."""
        del sample
        self.supervisor.reset()
        self.faults = 0
        if self.critical is not None:
            self.critical.reset()

    def diagnostics(self) -> Diagnostics:
        """Sensor faults braked through and floored critical-damping samples since reset."""
        floored = self.critical.floored if self.critical is not None else 0
        return Diagnostics(damping_floored=floored, sensor_faults=self.faults)

    def step(self, sample: Sample) -> Command:
        r"""The joint torques for one sample.

        A missing or non-finite force reading is a sensor fault: the torque then only
        brakes the tool ($\tau = -J^T B_d \dot x$ plus the model terms), the mode
        does not advance, and the command's status says ``"sensor-fault"``.
        """
        state = self.robot.state(sample.q, sample.qd)
        force = sample.wrench
        if force is None or wrench_problem(force):
            self.faults += 1
            return self._brake(state)
        phase = self.supervisor.update(sample.t, force)
        damping = self.damping
        if self.critical is not None and phase.mode != APPROACH:
            damping = self.critical.apply(
                damping,
                state.cartesian_inertia_diagonal,
                self.stiffness,
                self.force_gain,
                phase.selection,
            )
        s = phase.selection
        desired = phase.desired
        wrench = (
            damping * (desired.velocity - state.velocity)
            + s * self.stiffness * cartesian_error(desired.position, desired.rotation, state.pose)
            + (1.0 - s) * (self.force_gain * (force - self.supervisor.desired_wrench) - force)
        )
        return Command(
            mode=phase.mode,
            damping=damping,
            selection=s,
            desired_position=desired.position,
            torque=self._torque(state, wrench),
            desired_force=self.supervisor.desired_force,
            segment=self.supervisor.segment,
        )

    @staticmethod
    def _torque(state: RobotState, wrench: np.ndarray) -> np.ndarray:
        """Eq. (11) around the Cartesian wrench [N; N·m] the law asks for."""
        bias = state.jacobian_inverse @ state.jacobian_dot_qdot
        tau: np.ndarray = state.jacobian.T @ wrench + state.coriolis - state.inertia @ bias
        tau += state.gravity
        return tau

    def _brake(self, state: RobotState) -> Command:
        mode = self.supervisor.mode
        return Command(
            mode=mode,
            damping=self.damping,
            selection=np.ones(6),
            desired_position=state.pose[:3, 3].copy(),
            torque=self._torque(state, -self.damping * state.velocity),
            status="sensor-fault",
            desired_force=self.supervisor.desired_force,
            segment=self.supervisor.segment,
        )

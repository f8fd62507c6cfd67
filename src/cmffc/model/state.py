"""A sample's robot quantities at one (q, q̇), and the linear algebra they need.

`RobotState` holds what `cmffc.model.robot.Robot.state()` computes in one kinematic
Pinocchio pass, and asks the robot for the joint-space dynamics when they are first
needed; the Jacobian inverse and the Cartesian inertia $M_x = J^{-T} M J^{-1}$ of
Eqs. (2), (15) and (18) are derived from it on first use, with the singularity check.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from cmffc.exceptions import ModelError, SingularityError
from cmffc.model._linalg import inverse
from cmffc.model.kernels import active as compiled_kernel

__all__ = [
    "Dynamics",
    "RobotState",
    "cartesian_inertia_from",
    "checked_inverse",
    "singularity_measure",
]


def _singular_error(q: np.ndarray, measure: float, threshold: float, what: str) -> SingularityError:
    return SingularityError(
        f"the arm is too near a singular pose for {what}: singularity measure of the tool "
        f"Jacobian {measure:.3g} < threshold {threshold:.3g} at "
        f"q = {np.array2string(np.asarray(q), precision=4)} rad; move away from the "
        "singularity or lower singular_value_threshold",
        q,
        measure,
        threshold,
    )


def singularity_measure(jacobian: np.ndarray) -> float:
    r"""The singularity measure cmffc uses: $\sigma_h = (\sum_i \sigma_i^{-2})^{-1/2}$.

    $\sigma_i$ are the singular values of the 6×n tool Jacobian. For a square
    Jacobian $\sigma_h = 1/\lVert J^{-1}\rVert_F$, which costs no more than the
    inverse the controllers need anyway. It is not the smallest singular value but bounds
    it, $\sigma_h \le \sigma_{min} \le \sqrt{6}\,\sigma_h$, and is 0 at a singularity.
    """
    sigma = np.linalg.svd(jacobian, compute_uv=False)
    if sigma.size < 6 or sigma[-1] <= 0.0:
        return 0.0
    return float(1.0 / np.sqrt(np.sum(sigma**-2)))


def checked_inverse(jacobian: np.ndarray, q: np.ndarray, threshold: float) -> np.ndarray:
    r"""$J^{-1}$ of a square tool Jacobian, refused near a singularity.

    Args:
        jacobian: the 6×6 tool Jacobian (m/rad rows, then dimensionless).
        q: the pose [rad], only to report it in an error.
        threshold: smallest `singularity_measure()` accepted ($1/\lVert J^{-1}\rVert_F$).

    Raises:
        SingularityError: the measure is below ``threshold``, or J is exactly singular.
    """
    kernel = compiled_kernel("jacobian_inverse")
    if kernel is not None:  # the inverse and its measure in one compiled call
        out = np.empty(jacobian.shape)
        _check_measure(kernel(jacobian, out), q, threshold)
        return out
    j_inv = inverse(jacobian)
    if j_inv is None:
        raise _singular_error(q, 0.0, threshold, "inverting the Jacobian")
    flat = j_inv.ravel()
    measure = 1.0 / math.sqrt(float(flat @ flat))
    if not measure >= threshold:
        raise _singular_error(q, measure, threshold, "inverting the Jacobian")
    return j_inv


def _check_measure(measure: float, q: np.ndarray, threshold: float) -> None:
    """Refuse a kernel's inverse whose measure is below ``threshold`` (0.0: J singular)."""
    if measure == 0.0 or not measure >= threshold:  # exactly singular even at threshold 0
        raise _singular_error(q, measure, threshold, "inverting the Jacobian")


def cartesian_inertia_from(
    jacobian: np.ndarray, inertia: np.ndarray, q: np.ndarray, threshold: float
) -> np.ndarray:
    r"""Cartesian (operational-space) inertia of the tool, $M_x = J^{-T} M J^{-1}$.

    For a 6-axis arm this is the paper's $M_x(\theta)$ (Eq. 2 and Eq. 15); for a
    redundant arm the general $\Lambda = (J M^{-1} J^T)^{-1}$, which equals it when
    ``J`` is square.

    Args:
        jacobian: tool Jacobian, 6×n (linear rows in m/rad, angular rows dimensionless).
        inertia: joint-space inertia M(q), n×n [kg·m² for revolute joints].
        q: the pose [rad], only to report it in an error.
        threshold: smallest `singularity_measure()` accepted.

    Returns:
        The 6×6 Cartesian inertia [kg for the linear block, kg·m² for the angular one].

    Raises:
        SingularityError: the singularity measure of ``jacobian`` is below ``threshold``.
    """
    if jacobian.shape[0] == jacobian.shape[1]:
        return _mx_from_inverse(checked_inverse(jacobian, q, threshold), inertia)
    measure = singularity_measure(jacobian)
    if not measure >= threshold:
        raise _singular_error(q, measure, threshold, "the Cartesian inertia")
    mx = np.linalg.inv(jacobian @ np.linalg.solve(inertia, jacobian.T))
    result: np.ndarray = 0.5 * (mx + mx.T)
    return result


def _mx_from_inverse(j_inv: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    mx = j_inv.T @ inertia @ j_inv
    result: np.ndarray = 0.5 * (mx + mx.T)
    return result


class Dynamics(Protocol):
    """What a `RobotState` asks the robot that made it for, on first use (at its q, q̇).

    `cmffc.model.robot.Robot` is one. Each method returns a new array and needs no
    earlier pass: it computes at the (q, q̇) it is given, whatever was computed before.
    """

    def inertia_at(self, q: np.ndarray) -> np.ndarray:
        """M(q), n×n [kg·m²], armature included."""
        ...

    def nonlinear_at(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """H(q, q̇) + G(q) [N·m], (n,)."""
        ...

    def gravity_at(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N·m], (n,)."""
        ...

    def inverse_dynamics_at(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M(q) q̈ + H(q, q̇) + G(q) [N·m], (n,): no friction, no external wrench."""
        ...


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


class RobotState:
    r"""Every quantity a controller sample needs at one (q, q̇), computed on demand.

    Treat it as read-only: `Robot.state()` hands the same object to every caller in a
    sample. Its kinematic pass gives the pose, the Jacobian and $\dot J\dot q$; the
    joint-space dynamics (M, H, G) are computed on first use, by the robot that made
    the state (a servo that needs only the torques of an acceleration, `inverse_dynamics`,
    gets them from one recursive Newton-Euler pass without forming M). The tool twist,
    the Jacobian inverse and the Cartesian inertia are computed from the rest on first
    use.

    Attributes:
        q: joint angles [rad], (n,).
        qd: joint velocities [rad/s], (n,).
        pose: tool pose in the base frame, 4×4 homogeneous transform [m].
        jacobian: geometric tool Jacobian in the base frame, 6×n, rows (linear; angular).
        jacobian_dot_qdot: $\dot J \dot q$ [m/s²; rad/s²], (6,).
        inertia: joint-space inertia M(q), n×n.
        coriolis: Coriolis and centrifugal torques H(q, q̇) [N·m], (n,), gravity excluded.
        gravity: gravity torques G(q) [N·m], (n,).
        singular_value_threshold: threshold on `singularity_measure()`.
        velocity: tool twist $J\dot q$ (linear [m/s]; angular [rad/s]), (6,).
        nonlinear: H + G [N·m], (n,): what a computed-torque servo adds.
    """

    __slots__ = (
        "_coriolis",
        "_gravity",
        "_inertia",
        "_jacobian_inverse",
        "_mx",
        "_nonlinear",
        "_source",
        "_velocity",
        "jacobian",
        "jacobian_dot_qdot",
        "pose",
        "q",
        "qd",
        "singular_value_threshold",
    )

    def __init__(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pose: np.ndarray,
        jacobian: np.ndarray,
        jacobian_dot_qdot: np.ndarray,
        inertia: np.ndarray,
        coriolis: np.ndarray,
        gravity: np.ndarray,
        singular_value_threshold: float = 1e-4,
        velocity: np.ndarray | None = None,
    ) -> None:
        self.q, self.qd, self.pose, self.jacobian = q, qd, pose, jacobian
        self._velocity = velocity
        self.jacobian_dot_qdot = jacobian_dot_qdot
        self._inertia: np.ndarray | None = inertia
        self._coriolis: np.ndarray | None = coriolis
        self._nonlinear: np.ndarray | None = None
        self._gravity: np.ndarray | None = gravity
        self._source: Dynamics | None = None
        self.singular_value_threshold = singular_value_threshold
        self._jacobian_inverse: np.ndarray | None = None
        self._mx: np.ndarray | None = None

    @classmethod
    def from_pass(
        cls,
        q: np.ndarray,
        qd: np.ndarray,
        pose: np.ndarray,
        jacobian: np.ndarray,
        jacobian_dot_qdot: np.ndarray,
        source: Dynamics,
        singular_value_threshold: float,
    ) -> RobotState:
        """A state from a kinematic pass (`Robot.state`); ``source`` gives the dynamics.

        M, H and G are asked of ``source`` at (q, q̇) when first needed, and kept.
        """
        state = cls.__new__(cls)
        state.q, state.qd, state.pose, state.jacobian = q, qd, pose, jacobian
        state.jacobian_dot_qdot, state._source = jacobian_dot_qdot, source
        state._inertia, state._coriolis, state._nonlinear = None, None, None
        state._gravity, state._velocity = None, None
        state.singular_value_threshold = singular_value_threshold
        state._jacobian_inverse, state._mx = None, None
        return state

    def _dynamics(self) -> Dynamics:
        source = self._source
        assert source is not None  # a state made from arrays has all of M, H, G
        return source

    @property
    def inertia(self) -> np.ndarray:
        """M(q), n×n [kg·m²] (computed on first use where the state came from a robot)."""
        inertia = self._inertia
        if inertia is None:
            inertia = self._inertia = _frozen(self._dynamics().inertia_at(self.q))
        return inertia

    @property
    def gravity(self) -> np.ndarray:
        """G(q) [N·m], (n,) (computed on first use where the state came from a robot)."""
        if self._gravity is None:
            self._gravity = _frozen(self._dynamics().gravity_at(self.q))
        return self._gravity

    @property
    def velocity(self) -> np.ndarray:
        r"""The tool twist $J\dot q$ [m/s; rad/s], (6,) (computed on first use)."""
        if self._velocity is None:
            self._velocity = _frozen(self.jacobian @ self.qd)
        return self._velocity

    @property
    def coriolis(self) -> np.ndarray:
        """H(q, q̇) [N·m], (n,), gravity excluded (computed on first use)."""
        if self._coriolis is None:
            self._coriolis = _frozen(self.nonlinear - self.gravity)
        return self._coriolis

    @property
    def nonlinear(self) -> np.ndarray:
        """H + G [N·m], (n,) (computed on first use)."""
        if self._nonlinear is None:
            if self._coriolis is not None:  # a state made from arrays
                self._nonlinear = _frozen(self._coriolis + self.gravity)
            else:
                self._nonlinear = _frozen(self._dynamics().nonlinear_at(self.q, self.qd))
        return self._nonlinear

    def inverse_dynamics(self, qdd: np.ndarray) -> np.ndarray:
        r"""The joint torques $M\ddot q + H + G$ [N·m] that give accelerations ``qdd``.

        No friction and no external wrench: what a computed-torque servo asks for.
        From the robot that made the state, one recursive Newton-Euler pass (M and H + G
        are not formed); else from the state's arrays.

        Args:
            qdd: joint accelerations [rad/s²], (n,).
        """
        if self._source is not None:
            return self._source.inverse_dynamics_at(self.q, self.qd, qdd)
        tau: np.ndarray = self.inertia @ qdd + self.nonlinear
        return tau

    @property
    def known_jacobian_inverse(self) -> np.ndarray | None:
        """$J^{-1}$ if it has been computed for this state, else None (nothing computed)."""
        return self._jacobian_inverse

    def adopt_jacobian_inverse(self, j_inv: np.ndarray, measure: float) -> None:
        """Keep $J^{-1}$ computed elsewhere (a fused kernel) with its singularity measure.

        Raises:
            SingularityError: ``measure`` is below the threshold (0.0: J is singular).
        """
        if measure == 0.0 or not measure >= self.singular_value_threshold:
            _check_measure(measure, self.q, self.singular_value_threshold)  # raises
        self._jacobian_inverse = j_inv

    @property
    def jacobian_inverse(self) -> np.ndarray:
        r"""$J^{-1}$, n×6, or for a redundant arm its dynamically consistent analogue.

        For n > 6 joints it is $\bar J = M^{-1} J^T M_x$ (with $J \bar J = I$;
        it is $J^{-1}$ when J is square).

        Raises:
            SingularityError: the pose is too near a singularity.
            ModelError: the arm has fewer than six joints.
        """
        if self._jacobian_inverse is None:
            rows, n = self.jacobian.shape
            if n < rows:
                raise ModelError(f"the tool's six axes need at least 6 joints; this arm has {n}")
            if n == rows:
                self._jacobian_inverse = checked_inverse(
                    self.jacobian, self.q, self.singular_value_threshold
                )
            else:
                mobility = np.linalg.solve(self.inertia, self.jacobian.T)  # M^-1 J^T
                self._jacobian_inverse = mobility @ self.cartesian_inertia
        return self._jacobian_inverse

    @property
    def cartesian_inertia_diagonal(self) -> np.ndarray:
        r"""Diagonal of $M_x$ (the $M_{xi}$ of Eqs. 15 and 18), (6,).

        For a square Jacobian, $M_{xi} = c_i^T M c_i$ with $c_i$ the i-th
        column of $J^{-1}$, without forming the whole $M_x$.
        """
        if self._mx is None and self.jacobian.shape[0] == self.jacobian.shape[1]:
            if self._jacobian_inverse is None:
                both = compiled_kernel("inverse_and_diagonal")
                if both is not None:  # J^-1 (kept for the servo) and the diagonal at once
                    j_inv, fused = np.empty(self.jacobian.shape), np.empty(6)
                    measure = both(self.jacobian, self.inertia, j_inv, fused)
                    if measure == 0.0 or not measure >= self.singular_value_threshold:
                        _check_measure(measure, self.q, self.singular_value_threshold)  # raises
                    self._jacobian_inverse = j_inv
                    return fused
            j_inv = self.jacobian_inverse
            kernel = compiled_kernel("inertia_diagonal")
            if kernel is not None:
                out = np.empty(6)
                kernel(j_inv, self.inertia, out)
                return out
            diagonal: np.ndarray = (j_inv * (self.inertia @ j_inv)).sum(axis=0)
            return diagonal
        return np.diag(self.cartesian_inertia).copy()

    @property
    def cartesian_inertia(self) -> np.ndarray:
        """Cartesian inertia $M_x = J^{-T} M J^{-1}$, 6×6 (see `cartesian_inertia_from`)."""
        if self._mx is None:
            if self.jacobian.shape[0] == self.jacobian.shape[1]:
                self._mx = _mx_from_inverse(self.jacobian_inverse, self.inertia)
            else:
                self._mx = cartesian_inertia_from(
                    self.jacobian, self.inertia, self.q, self.singular_value_threshold
                )
        return self._mx

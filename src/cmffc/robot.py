r"""The robot: a Pinocchio model with a tool frame, and every kinematic and dynamic query.

All rigid-body kinematics and dynamics go through Pinocchio. Conventions, used
throughout cmffc:

* joint angles ``q`` [rad], velocities ``qd`` [rad/s], accelerations ``qdd`` [rad/s²],
  torques ``tau`` [N·m] (prismatic joints: m, m/s, m/s², N);
* Cartesian quantities are those of the **tool point** expressed in the **base frame**;
  six-vectors are ordered (linear; angular): velocity (m/s; rad/s), wrench (N; N·m);
* the joint-space dynamics are

  .. math:: M(q)\ddot q + H(q, \dot q) + G(q) = \tau + \tau_f(\dot q) + J^T(q) F

  with :math:`\tau_f` the joint friction (zero unless the robot has friction) and
  :math:`F` the external wrench acting on the tool (Eq. 2 of Nagata et al. 2010 in joint
  space).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cmffc import _linalg
from cmffc.exceptions import ConfigError, ModelError, SingularityError

__all__ = [
    "JointFriction",
    "Robot",
    "RobotState",
    "cartesian_inertia_from",
    "singularity_measure",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_TOOL_FRAME_NAME = "cmffc_tool"
_FLOAT = np.dtype(np.float64)


@dataclass(frozen=True)
class JointFriction:
    r"""Viscous and Coulomb joint friction, referred to the joint (output) side.

    The friction torque acting on joint ``i`` is

    .. math:: \tau_{f,i} = -\left(b_i \dot q_i + c_i(\dot q_i)\right),\quad
       c_i = c_i^+ \text{ if } \dot q_i > 0,\ c_i^- \text{ if } \dot q_i < 0,\ 0 \text{ else,}

    which is the model of Corke's Robotics Toolbox (no stiction).

    Attributes:
        viscous: viscous coefficients ``b`` [N·m·s/rad], shape (n,).
        coulomb_positive: Coulomb torque ``c⁺`` while the joint turns positively [N·m], (n,).
        coulomb_negative: Coulomb torque ``c⁻`` while the joint turns negatively [N·m]
            (a negative number for a torque that opposes the motion), (n,).
    """

    viscous: np.ndarray
    coulomb_positive: np.ndarray
    coulomb_negative: np.ndarray

    def torque(self, qd: np.ndarray) -> np.ndarray:
        """Friction torque acting on the joints [N·m] at joint velocity ``qd`` [rad/s]."""
        coulomb = np.where(
            qd > 0.0, self.coulomb_positive, np.where(qd < 0.0, self.coulomb_negative, 0.0)
        )
        torque: np.ndarray = -(self.viscous * qd + coulomb)
        return torque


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
    r"""The singularity measure cmffc uses: :math:`\sigma_h = (\sum_i \sigma_i^{-2})^{-1/2}`.

        :math:`\sigma_i` are the singular values of the 6×n tool Jacobian. For a square
        Jacobian :math:`\sigma_h = 1/\lVert J^{-1}
    Vert_F`, which costs no more than the
        inverse the controllers need anyway; it bounds the smallest singular value,
        :math:`\sigma_h \le \sigma_{min} \le \sqrt{6}\,\sigma_h`, and is 0 at a singularity.
    """
    sigma = np.linalg.svd(jacobian, compute_uv=False)
    if sigma.size < 6 or sigma[-1] <= 0.0:
        return 0.0
    return float(1.0 / np.sqrt(np.sum(sigma**-2)))


def _checked_inverse(jacobian: np.ndarray, q: np.ndarray, threshold: float) -> np.ndarray:
    j_inv = _linalg.inverse(jacobian)
    if j_inv is None:
        raise _singular_error(q, 0.0, threshold, "inverting the Jacobian")
    flat = j_inv.ravel()
    measure = 1.0 / math.sqrt(float(flat @ flat))
    if not measure >= threshold:
        raise _singular_error(q, measure, threshold, "inverting the Jacobian")
    return j_inv


def cartesian_inertia_from(
    jacobian: np.ndarray, inertia: np.ndarray, q: np.ndarray, threshold: float
) -> np.ndarray:
    r"""Cartesian (operational-space) inertia of the tool, :math:`M_x = J^{-T} M J^{-1}`.

    For a 6-axis arm this is the paper's :math:`M_x(\theta)` (Eq. 2 and Eq. 15); for a
    redundant arm the general :math:`\Lambda = (J M^{-1} J^T)^{-1}`, which equals it when
    ``J`` is square.

    Args:
        jacobian: tool Jacobian, 6×n (linear rows in m/rad, angular rows dimensionless).
        inertia: joint-space inertia M(q), n×n [kg·m² for revolute joints].
        q: the pose [rad], only to report it in an error.
        threshold: smallest :func:`singularity_measure` accepted.

    Returns:
        The 6×6 Cartesian inertia [kg for the linear block, kg·m² for the angular one].

    Raises:
        SingularityError: the singularity measure of ``jacobian`` is below ``threshold``.
    """
    if jacobian.shape[0] == jacobian.shape[1]:
        return _mx_from_inverse(_checked_inverse(jacobian, q, threshold), inertia)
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


class RobotState:
    r"""Every quantity a controller sample needs at one (q, q̇), computed in one pass.

    Treat it as read-only: :meth:`Robot.state` hands the same object to every caller in a
    sample. The Jacobian inverse and the Cartesian inertia are computed on first use.

    Attributes:
        q: joint angles [rad], (n,).
        qd: joint velocities [rad/s], (n,).
        pose: tool pose in the base frame, 4×4 homogeneous transform [m].
        jacobian: geometric tool Jacobian in the base frame, 6×n, rows (linear; angular).
        jacobian_dot_qdot: :math:`\dot J \dot q` [m/s²; rad/s²], (6,).
        inertia: joint-space inertia M(q), n×n.
        coriolis: Coriolis and centrifugal torques H(q, q̇) [N·m], (n,), gravity excluded.
        gravity: gravity torques G(q) [N·m], (n,).
        singular_value_threshold: threshold on :func:`singularity_measure`.
        velocity: tool twist :math:`J\dot q` (linear [m/s]; angular [rad/s]), (6,).
    """

    __slots__ = (
        "_jacobian_inverse",
        "_mx",
        "coriolis",
        "gravity",
        "inertia",
        "jacobian",
        "jacobian_dot_qdot",
        "pose",
        "q",
        "qd",
        "singular_value_threshold",
        "velocity",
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
        self.velocity = jacobian @ qd if velocity is None else velocity
        self.jacobian_dot_qdot, self.inertia = jacobian_dot_qdot, inertia
        self.coriolis, self.gravity = coriolis, gravity
        self.singular_value_threshold = singular_value_threshold
        self._jacobian_inverse: np.ndarray | None = None
        self._mx: np.ndarray | None = None

    @property
    def jacobian_inverse(self) -> np.ndarray:
        """:math:`J^{-1}`, n×6 (square Jacobians only).

        Raises:
            SingularityError: the pose is too near a singularity.
            ModelError: the arm does not have six joints.
        """
        if self._jacobian_inverse is None:
            if self.jacobian.shape[0] != self.jacobian.shape[1]:
                raise ModelError(f"J^-1 needs a 6-joint arm; this one has {self.q.size}")
            self._jacobian_inverse = _checked_inverse(
                self.jacobian, self.q, self.singular_value_threshold
            )
        return self._jacobian_inverse

    @property
    def cartesian_inertia_diagonal(self) -> np.ndarray:
        r"""Diagonal of :math:`M_x` (the :math:`M_{xi}` of Eqs. 15 and 18), (6,).

        For a square Jacobian, :math:`M_{xi} = c_i^T M c_i` with :math:`c_i` the i-th
        column of :math:`J^{-1}`, without forming the whole :math:`M_x`.
        """
        if self._mx is None and self.jacobian.shape[0] == self.jacobian.shape[1]:
            j_inv = self.jacobian_inverse
            diagonal: np.ndarray = (j_inv * (self.inertia @ j_inv)).sum(axis=0)
            return diagonal
        return np.diag(self.cartesian_inertia).copy()

    @property
    def cartesian_inertia(self) -> np.ndarray:
        """Cartesian inertia :math:`M_x = J^{-T} M J^{-1}`, 6×6 (see `cartesian_inertia_from`)."""
        if self._mx is None:
            if self.jacobian.shape[0] == self.jacobian.shape[1]:
                self._mx = _mx_from_inverse(self.jacobian_inverse, self.inertia)
            else:
                self._mx = cartesian_inertia_from(
                    self.jacobian, self.inertia, self.q, self.singular_value_threshold
                )
        return self._mx


class Robot:
    """A serial arm: a Pinocchio model, a tool frame and optional joint friction.

    Build one with :func:`cmffc.robots.puma560` or :meth:`Robot.from_urdf`. Each query
    takes the joint state as arguments; :meth:`state` computes all of them at once for
    a controller sample, sharing Pinocchio's forward kinematics.

    Args:
        model: a fixed-base Pinocchio model whose joints each have one coordinate.
        tool_frame: name of the frame in ``model`` that the tool is attached to.
        tool: optional 4×4 transform [m] of the tool point in ``tool_frame``.
        friction: optional joint friction added to the dynamics.
        name: a human-readable name.
        singular_value_threshold: smallest singular value of the tool Jacobian below
            which :meth:`cartesian_inertia` raises :class:`SingularityError`.

    Raises:
        ModelError: the model has joints with more than one coordinate, or no frame
            ``tool_frame``.
        ConfigError: ``tool`` is not a rigid transform, or the friction does not match.
    """

    def __init__(
        self,
        model: pin.Model,
        tool_frame: str,
        *,
        tool: npt.ArrayLike | None = None,
        friction: JointFriction | None = None,
        name: str | None = None,
        singular_value_threshold: float = 1e-4,
    ) -> None:
        if model.nq != model.nv:
            raise ModelError(
                f"model {model.name!r} has nq={model.nq} coordinates for nv={model.nv} "
                "velocities; cmffc supports fixed-base arms of revolute or prismatic joints "
                "(a URDF 'continuous' joint must be given limits as a 'revolute' joint)"
            )
        if not model.existFrame(tool_frame):
            names = [f.name for f in model.frames]
            raise ModelError(f"no frame {tool_frame!r} in model {model.name!r}; frames: {names}")
        if not (np.isfinite(singular_value_threshold) and singular_value_threshold > 0):
            raise ConfigError(
                f"singular_value_threshold = {singular_value_threshold!r}; it must be a finite "
                "number > 0"
            )
        self.model = pin.Model(model)
        self.name = name or model.name
        self.friction = friction
        self.singular_value_threshold = float(singular_value_threshold)
        self.tool_frame = tool_frame
        self._fid = self._attach_tool(tool_frame, tool)
        if friction is not None and friction.viscous.shape != (self.n,):
            raise ConfigError(
                f"friction has {friction.viscous.shape} coefficients for a {self.n}-joint arm"
            )
        self.data = self.model.createData()
        self._n = self.n
        self._zero = np.zeros(self.n)
        self._state_key = b""
        self._state: RobotState | None = None

    def _attach_tool(self, tool_frame: str, tool: npt.ArrayLike | None) -> int:
        parent_id = self.model.getFrameId(tool_frame)
        if tool is None:
            return int(parent_id)
        transform = np.asarray(tool, dtype=float)
        if transform.shape != (4, 4) or not np.all(np.isfinite(transform)):
            raise ConfigError(f"tool must be a finite 4x4 transform, got shape {transform.shape}")
        rot = transform[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0:
            raise ConfigError("tool's upper-left 3x3 block is not a rotation matrix")
        parent = self.model.frames[parent_id]
        placement = parent.placement * pin.SE3(rot, transform[:3, 3])
        frame = pin.Frame(
            _TOOL_FRAME_NAME, parent.parentJoint, parent_id, placement, pin.FrameType.OP_FRAME
        )
        return int(self.model.addFrame(frame))

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        tool_frame: str,
        *,
        tool: npt.ArrayLike | None = None,
        friction: JointFriction | None = None,
        singular_value_threshold: float = 1e-4,
    ) -> Robot:
        """Build a robot from a URDF file.

        Args:
            path: the URDF file.
            tool_frame: name of a link or joint of the URDF that carries the tool.
            tool: optional 4×4 transform [m] of the tool point in ``tool_frame``.
            friction: optional joint friction.
            singular_value_threshold: see :class:`Robot`.

        Raises:
            ModelError: the file cannot be read or parsed, or has no frame ``tool_frame``.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as e:
            raise ModelError(f"cannot build a model from URDF {str(path)!r}: {e}") from e
        return cls(
            model,
            tool_frame,
            tool=tool,
            friction=friction,
            name=model.name,
            singular_value_threshold=singular_value_threshold,
        )

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nv)

    @property
    def lower_limits(self) -> np.ndarray:
        """Lower joint limits [rad], (n,)."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def upper_limits(self) -> np.ndarray:
        """Upper joint limits [rad], (n,)."""
        return np.array(self.model.upperPositionLimit)

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, n={self.n}, tool_frame={self.tool_frame!r}, "
            f"friction={'on' if self.friction is not None else 'off'})"
        )

    # ------------------------------------------------------------------ queries
    def _vec(self, value: npt.ArrayLike, what: str, size: int | None = None) -> np.ndarray:
        size = self._n if size is None else size
        if type(value) is np.ndarray and value.dtype == _FLOAT and value.shape == (size,):
            return value  # the common case, checked cheaply
        arr = np.asarray(value, dtype=float)
        if arr.shape != (size,):
            raise ConfigError(f"{what} must have shape ({size},), got {arr.shape}")
        return arr

    def pose(self, q: npt.ArrayLike) -> np.ndarray:
        """Tool pose in the base frame: 4×4 homogeneous transform [m] at joint angles q [rad]."""
        q = self._vec(q, "q")
        pin.forwardKinematics(self.model, self.data, q)
        return np.array(pin.updateFramePlacement(self.model, self.data, self._fid).homogeneous)

    def jacobian(self, q: npt.ArrayLike) -> np.ndarray:
        """Geometric Jacobian of the tool point, base frame, 6×n, rows (linear; angular)."""
        q = self._vec(q, "q")
        return np.array(pin.computeFrameJacobian(self.model, self.data, q, self._fid, _LWA))

    def jacobian_dot_qdot(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        r""":math:`\dot J(q, \dot q)\,\dot q` [m/s²; rad/s²], (6,).

        It is the tool's classical acceleration at zero joint acceleration.
        """
        q, qd = self._vec(q, "q"), self._vec(qd, "qd")
        pin.forwardKinematics(self.model, self.data, q, qd, self._zero)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self._fid, _LWA)
        return np.array(acc.vector)

    def tool_point_motion(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool point position [m] and linear velocity [m/s] in the base frame, (3,) each.

        One kinematic pass; no argument checks (it is the plant's hot path).
        """
        pin.forwardKinematics(self.model, self.data, q, qd)
        placement = pin.updateFramePlacement(self.model, self.data, self._fid)
        velocity = pin.getFrameVelocity(self.model, self.data, self._fid, _LWA)
        return np.array(placement.translation), np.array(velocity.linear)

    def inertia(self, q: npt.ArrayLike) -> np.ndarray:
        """Joint-space inertia M(q), n×n, motor armature included."""
        q = self._vec(q, "q")
        return self._inertia(q)

    def _inertia(self, q: np.ndarray) -> np.ndarray:
        # Pinocchio's Python crba returns the full symmetric matrix (checked by the tests).
        return np.array(pin.crba(self.model, self.data, q))

    def coriolis(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> np.ndarray:
        """Coriolis and centrifugal torques H(q, q̇) [N·m], (n,); gravity and friction excluded."""
        q, qd = self._vec(q, "q"), self._vec(qd, "qd")
        nle = np.array(pin.nonLinearEffects(self.model, self.data, q, qd))
        coriolis: np.ndarray = nle - pin.computeGeneralizedGravity(self.model, self.data, q)
        return coriolis

    def gravity(self, q: npt.ArrayLike) -> np.ndarray:
        """Gravity torques G(q) [N·m], (n,): the torques that hold the arm still."""
        q = self._vec(q, "q")
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def cartesian_inertia(self, q: npt.ArrayLike) -> np.ndarray:
        """Cartesian inertia of the tool :math:`M_x = J^{-T} M J^{-1}`, 6×6.

        Raises:
            SingularityError: q is too near a singular pose (see :class:`Robot`).
        """
        q = self._vec(q, "q")
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._fid, _LWA)
        return cartesian_inertia_from(jac, self._inertia(q), q, self.singular_value_threshold)

    def friction_torque(self, qd: npt.ArrayLike) -> np.ndarray:
        """Friction torque acting on the joints [N·m] at velocity qd (zeros without friction)."""
        qd = self._vec(qd, "qd")
        return self._zero.copy() if self.friction is None else self.friction.torque(qd)

    def _external_torque(self, q: np.ndarray, wrench: npt.ArrayLike | None) -> np.ndarray:
        if wrench is None:
            return self._zero
        w = self._vec(wrench, "wrench", 6)
        jac = pin.computeFrameJacobian(self.model, self.data, q, self._fid, _LWA)
        return np.asarray(jac.T @ w)

    def forward_dynamics(
        self,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        tau: npt.ArrayLike,
        wrench: npt.ArrayLike | None = None,
    ) -> np.ndarray:
        """Joint accelerations q̈ [rad/s²] under joint torques tau [N·m].

        Args:
            q: joint angles [rad].
            qd: joint velocities [rad/s].
            tau: joint driving torques [N·m].
            wrench: optional external wrench acting on the tool (force [N]; moment [N·m]),
                base frame, applied at the tool point.
        """
        q, qd, tau = self._vec(q, "q"), self._vec(qd, "qd"), self._vec(tau, "tau")
        total = tau + self._external_torque(q, wrench)
        if self.friction is not None:
            total = total + self.friction.torque(qd)
        return np.array(pin.aba(self.model, self.data, q, qd, total))

    def forward_dynamics_unchecked(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, force: np.ndarray | None
    ) -> np.ndarray:
        """:meth:`forward_dynamics` for the simulator's hot path, with a pure tool force.

        No argument checks: ``q``, ``qd``, ``tau`` must be float arrays of shape (n,), and
        ``force`` [N] (base frame, at the tool point) a (3,) array or None for no contact;
        the tool Jacobian is only computed when there is a force.
        """
        total = tau
        if force is not None:
            jac = pin.computeFrameJacobian(self.model, self.data, q, self._fid, _LWA)
            total = tau + force @ jac[:3]
        if self.friction is not None:
            total = total + self.friction.torque(qd)
        return np.array(pin.aba(self.model, self.data, q, qd, total))

    def inverse_dynamics(
        self,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        qdd: npt.ArrayLike,
        wrench: npt.ArrayLike | None = None,
    ) -> np.ndarray:
        """Joint torques τ [N·m] giving accelerations qdd [rad/s²]; see :meth:`forward_dynamics`."""
        q, qd, qdd = self._vec(q, "q"), self._vec(qd, "qd"), self._vec(qdd, "qdd")
        tau = np.array(pin.rnea(self.model, self.data, q, qd, qdd))
        tau -= self._external_torque(q, wrench)
        if self.friction is not None:
            tau -= self.friction.torque(qd)
        return tau

    def state(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> RobotState:
        """All of a sample's queries at (q, q̇) in one Pinocchio pass; see :class:`RobotState`.

        Called again with the same (q, q̇) — as the controller and the servo do within one
        sample — it returns the same object instead of computing it again.
        """
        q, qd = self._vec(q, "q"), self._vec(qd, "qd")
        key = q.tobytes() + qd.tobytes()
        if key == self._state_key and self._state is not None:
            return self._state
        model, data = self.model, self.data
        # computeAllTerms runs kinematics, CRBA, the nonlinear effects, the joint Jacobians
        # and gravity in one call; its RNEA pass at zero acceleration leaves the bias
        # accelerations that make J̇q̇ in data.a (the tests check this against J̇ itself).
        pin.computeAllTerms(model, data, q, qd)
        pose = pin.updateFramePlacement(model, data, self._fid).homogeneous
        jdqd = pin.getFrameClassicalAcceleration(model, data, self._fid, _LWA).vector
        gravity = data.g.copy()
        state = RobotState(
            q.copy(),
            qd.copy(),
            pose,
            pin.getFrameJacobian(model, data, self._fid, _LWA),
            jdqd,
            data.M.copy(),
            data.nle - gravity,
            gravity,
            self.singular_value_threshold,
            pin.getFrameVelocity(model, data, self._fid, _LWA).vector,
        )
        self._state_key, self._state = key, state
        return state

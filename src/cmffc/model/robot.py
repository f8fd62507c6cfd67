r"""The robot: a Pinocchio model with a tool frame, and every kinematic and dynamic query.

All rigid-body kinematics and dynamics go through Pinocchio. Conventions, used
throughout cmffc:

* joint angles ``q`` [rad], velocities ``qd`` [rad/s], accelerations ``qdd`` [rad/s²],
  torques ``tau`` [N·m] (prismatic joints: m, m/s, m/s², N);
* Cartesian quantities are those of the **tool point** expressed in the **base frame**;
  six-vectors are ordered (linear; angular): velocity (m/s; rad/s), wrench (N; N·m);
* the joint-space dynamics are

  $$
  M(q)\ddot q + H(q, \dot q) + G(q) = \tau + \tau_f(\dot q) + J^T(q) F
  $$

  with $\tau_f$ the joint friction (zero unless the robot has friction) and
  $F$ the external wrench acting on the tool (Eq. 2 of Nagata et al. 2010 in joint
  space).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cmffc.exceptions import ConfigError, ModelError
from cmffc.model.state import (
    RobotState,
    cartesian_inertia_from,
    checked_inverse,
    singularity_measure,
)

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

    $$
    \tau_{f,i} = -\left(b_i \dot q_i + c_i(\dot q_i)\right),\quad
    c_i = c_i^+ \text{ if } \dot q_i > 0,\ c_i^- \text{ if } \dot q_i < 0,\ 0 \text{ else,}
    $$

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


class Robot:
    """A serial arm: a Pinocchio model, a tool frame and optional joint friction.

    Build one with `cmffc.model.robots.puma560()` or `Robot.from_urdf()`. Each query
    takes the joint state as arguments; `state()` computes all of them at once for
    a controller sample, sharing Pinocchio's forward kinematics.

    Args:
        model: a fixed-base Pinocchio model whose joints each have one coordinate.
        tool_frame: name of the frame in ``model`` that the tool is attached to.
        tool: optional 4×4 transform [m] of the tool point in ``tool_frame``.
        friction: optional joint friction added to the dynamics.
        name: a human-readable name.
        singular_value_threshold: smallest singularity measure of the tool Jacobian
            (`cmffc.model.state.singularity_measure()`, which lies between σ_min/√6 and
            σ_min) below which J⁻¹ and `cartesian_inertia()` raise
            `SingularityError`.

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
        #: the URDF the model was read from (its meshes), or None (a built model)
        self.urdf: Path | None = None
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
        self._tool_placement: tuple[pin.Data, pin.SE3] | None = None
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
        locked_joints: Sequence[str] = (),
    ) -> Robot:
        """Build a robot from a URDF file.

        Args:
            path: the URDF file.
            tool_frame: name of a link or joint of the URDF that carries the tool.
            tool: optional 4×4 transform [m] of the tool point in ``tool_frame``.
            friction: optional joint friction.
            singular_value_threshold: see `Robot`.
            locked_joints: joints removed from the model, held at zero (a gripper's
                fingers), so that the arm has only the joints the controller moves.

        Raises:
            ModelError: the file cannot be read or parsed, has no frame ``tool_frame``,
                or no joint of a name in ``locked_joints`` (the joints are listed).
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"URDF file {str(path)!r} does not exist")
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as e:
            raise ModelError(f"cannot build a model from URDF {str(path)!r}: {e}") from e
        if locked_joints:
            names = [model.names[i] for i in range(1, model.njoints)]
            unknown = [j for j in locked_joints if j not in names]
            if unknown:
                raise ModelError(
                    f"no joint {unknown[0]!r} to lock in {str(path)!r}; joints: {names}"
                )
            ids = [model.getJointId(j) for j in locked_joints]
            model = pin.buildReducedModel(model, ids, pin.neutral(model))
        robot = cls(
            model,
            tool_frame,
            tool=tool,
            friction=friction,
            name=model.name,
            singular_value_threshold=singular_value_threshold,
        )
        robot.urdf = Path(path)
        return robot

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nv)

    @property
    def tool_frame_id(self) -> int:
        """The Pinocchio frame id of the tool point (the frame `pose()` reports)."""
        return self._fid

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
        r"""$\dot J(q, \dot q)\,\dot q$ [m/s²; rad/s²], (6,).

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

    def __getstate__(self) -> dict[str, Any]:
        # a copy (pickle, deepcopy) gets data of its own: the held placement is not its
        state = self.__dict__.copy()
        state["_tool_placement"] = None
        return state

    def _placement(self, data: pin.Data) -> pin.SE3:
        """The tool frame's placement in ``data`` (a reference: it follows each pass)."""
        held = self._tool_placement
        if held is None or held[0] is not data:  # first use, or a new data (a copy)
            held = self._tool_placement = (data, data.oMf[self._fid])
        return held[1]

    def tool_pose_and_motion(
        self, q: np.ndarray, qd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tool pose (4×4 [m]) with `tool_point_motion()`'s point [m] and velocity [m/s].

        One kinematic pass for what a plant's measurement needs; no argument checks.
        """
        pin.forwardKinematics(self.model, self.data, q, qd)
        placement = pin.updateFramePlacement(self.model, self.data, self._fid)
        velocity = pin.getFrameVelocity(self.model, self.data, self._fid, _LWA)
        pose = np.array(placement.homogeneous)
        return pose, np.array(placement.translation), np.array(velocity.linear)

    def inertia(self, q: npt.ArrayLike) -> np.ndarray:
        """Joint-space inertia M(q), n×n, motor armature included."""
        q = self._vec(q, "q")
        return self._inertia(q)

    def _inertia(self, q: np.ndarray) -> np.ndarray:
        # Pinocchio's Python crba returns the full symmetric matrix (checked by the tests),
        # by value: a new array, no copy needed
        result: np.ndarray = pin.crba(self.model, self.data, q)
        return result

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
        """Cartesian inertia of the tool $M_x = J^{-T} M J^{-1}$, 6×6.

        Raises:
            SingularityError: q is too near a singular pose (see `Robot`).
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
        """`forward_dynamics()` for the simulator's hot path, with a pure tool force.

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

    def forward_dynamics_at_tool(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        torques: Callable[..., None],
        arguments: tuple[Any, ...],
        total: np.ndarray,
    ) -> np.ndarray:
        """q̈ [rad/s²] under the joint torques [N·m] that ``torques`` writes into ``total``.

        The simulator's hot path on a flat object: one kinematic pass gives the tool
        Jacobian (6×n, base frame) and the tool point [m] (valid during the call only),
        from which ``torques(jacobian, qd, point, *arguments, total)`` makes the total
        driving torques (the servo's and the contact force's) in ``total`` (n,);
        friction is added as in `forward_dynamics()`; no argument checks.
        """
        data = self.data
        jacobian = pin.computeFrameJacobian(self.model, data, q, self._fid, _LWA)
        torques(jacobian, qd, self._placement(data).translation, *arguments, total)
        if self.friction is not None:
            total = total + self.friction.torque(qd)
        result: np.ndarray = pin.aba(self.model, data, q, qd, total)
        return result

    def inverse_dynamics(
        self,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        qdd: npt.ArrayLike,
        wrench: npt.ArrayLike | None = None,
    ) -> np.ndarray:
        """Joint torques τ [N·m] giving accelerations qdd [rad/s²]; see `forward_dynamics()`."""
        q, qd, qdd = self._vec(q, "q"), self._vec(qd, "qd"), self._vec(qdd, "qdd")
        tau = np.array(pin.rnea(self.model, self.data, q, qd, qdd))
        tau -= self._external_torque(q, wrench)
        if self.friction is not None:
            tau -= self.friction.torque(qd)
        return tau

    def state(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> RobotState:
        """A sample's queries at (q, q̇) from one kinematic pass; see `RobotState`.

        The pass gives the tool pose, Jacobian and J̇q̇; the state asks this robot for
        M, H and G (`inertia_at`, ...) only if a caller needs them, and a servo's torques
        come from one recursive Newton-Euler pass (`inverse_dynamics_at`). Called again
        with the same (q, q̇) — as the controller and the servo do within one sample — it
        returns the same object instead of computing it again.
        """
        n = self._n
        # `_vec`'s check, inline: the common case (float arrays of the right shape) is cheap
        if not (type(q) is np.ndarray and q.dtype == _FLOAT and q.shape == (n,)):
            q = self._vec(q, "q")
        if not (type(qd) is np.ndarray and qd.dtype == _FLOAT and qd.shape == (n,)):
            qd = self._vec(qd, "qd")
        key = q.tobytes() + qd.tobytes()
        if key == self._state_key and self._state is not None:
            return self._state
        model, data, fid = self.model, self.data, self._fid
        # the kinematics at (q, q̇, q̈ = 0): the placements, the velocities and the bias
        # accelerations that make J̇q̇ (the tests check it against J̇ itself); then the
        # joint Jacobians from those placements. computeAllTerms would add M, H + G and G
        # (about 2 us for six joints) that a position servo's RNEA does not need.
        pin.forwardKinematics(model, data, q, qd, self._zero)
        pin.computeJointJacobians(model, data)
        pose = pin.updateFramePlacement(model, data, fid).homogeneous
        arrays = (
            q.copy(),
            qd.copy(),
            pose,
            pin.getFrameJacobian(model, data, fid, _LWA),
            pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector,
        )
        # one object is shared by every caller of the sample: read-only (setflags costs
        # half of the flags attribute's 0.2 us)
        for array in arrays:
            array.setflags(write=False)
        state = RobotState.from_pass(*arrays, self, self.singular_value_threshold)
        self._state_key, self._state = key, state
        return state

    # `cmffc.model.state.Dynamics`: what a state asks for on first use (no argument checks;
    # each computes at the q, q̇ it is given and returns a new array)

    def inertia_at(self, q: np.ndarray) -> np.ndarray:
        """M(q), n×n, armature included; for `RobotState` (no checks)."""
        return self._inertia(q)

    def nonlinear_at(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """H(q, q̇) + G(q) [N·m], (n,); for `RobotState` (no checks)."""
        result: np.ndarray = pin.nonLinearEffects(self.model, self.data, q, qd)
        return result

    def gravity_at(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N·m], (n,); for `RobotState` (no checks)."""
        result: np.ndarray = pin.computeGeneralizedGravity(self.model, self.data, q)
        return result

    def inverse_dynamics_at(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """M(q) q̈ + H + G [N·m], (n,) by RNEA (armature included); for `RobotState`."""
        result: np.ndarray = pin.rnea(self.model, self.data, q, qd, qdd)
        return result

    def ik_step(self, q: npt.ArrayLike, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        r"""One Newton step of closed-loop inverse kinematics towards a tool pose.

        $$
        q' = q + J^{-1}(q)\,e,\qquad e = (p^* - p(q);\ \log(R^* R(q)^T))
        $$

        Args:
            q: joint angles to start from [rad], (n,).
            position: wanted tool point [m], base frame, (3,).
            rotation: wanted tool orientation, 3×3.

        Raises:
            SingularityError: ``q`` is too near a singular pose to invert J.
        """
        q = self._vec(q, "q")
        model, data, fid = self.model, self.data, self._fid
        # kinematics only: computeFrameJacobian runs the forward kinematics and places the
        # tool frame (data.oMf), an eighth of computeAllTerms' cost
        jacobian = pin.computeFrameJacobian(model, data, q, fid, _LWA)
        tool = data.oMf[fid]
        error = np.empty(6)
        error[:3] = position - tool.translation
        error[3:] = pin.log3(rotation @ tool.rotation.T)
        if jacobian.shape[0] != jacobian.shape[1]:  # redundant: the state's consistent inverse
            inverse = self.state(q, np.zeros(self.n)).jacobian_inverse
        else:
            inverse = checked_inverse(jacobian, q, self.singular_value_threshold)
        result: np.ndarray = q + inverse @ error
        return result

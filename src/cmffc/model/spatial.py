r"""Spatial helpers below every block of the diagram: references, pose errors, Eqs. (9)–(10).

Nothing here knows a robot, a controller or a servo; controllers, servos, the safety
guard and the RSI emulator all build on it, so each formula stands in one place:

* `CartesianReference` and `JointReference`, the references a servo tracks;
* `cartesian_error()`, the pose error a servo or HCC feeds back;
* `CommandDifferences`, the backward differences of Eqs. (9) and (10) that give a
  sampled position command its velocity and acceleration;
* `axis_rotation()` and `minimal_rotation()`, the rotations that carry a frame
  along a curved surface;
* `abc_to_rotation()` and `rotation_to_abc()`, KUKA's A, B, C angles
  ($R = R_z(A) R_y(B) R_x(C)$, degrees), used by the sensor mount, the static logs
  and the RSI driver.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

__all__ = [
    "CartesianReference",
    "CommandDifferences",
    "JointReference",
    "abc_to_rotation",
    "axis_rotation",
    "cartesian_error",
    "cross3",
    "minimal_rotation",
    "rotation_to_abc",
    "xyzabc_to_pose",
]


class CartesianReference(NamedTuple):
    """A reference pose with its derivatives, base frame.

    Attributes:
        position: tool point [m], (3,).
        rotation: tool orientation, 3×3 rotation matrix.
        velocity: (linear [m/s]; angular [rad/s]), (6,).
        acceleration: (linear [m/s²]; angular [rad/s²]), (6,).
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class JointReference(NamedTuple):
    """A joint-space reference: angles [rad], velocities [rad/s], accelerations [rad/s²]."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def cartesian_error(
    ref_position: np.ndarray, ref_rotation: np.ndarray, pose: np.ndarray
) -> np.ndarray:
    r"""Pose error (position [m]; rotation vector [rad]) of a reference from ``pose``, base frame.

    The rotation part is $\log(R_{ref} R^T)$, the rotation that takes the tool's
    orientation to the reference, as a base-frame rotation vector.
    """
    err = np.empty(6)
    err[:3] = ref_position - pose[:3, 3]
    err[3:] = pin.log3(ref_rotation @ pose[:3, :3].T)
    return err


class CommandDifferences:
    r"""Velocity and acceleration of a sampled command by backward differences, Eqs. (9)–(10).

    $$
    \dot x(k) = \{x(k) - x(k-1)\}/\Delta t,\qquad
    \ddot x(k) = \{\dot x(k) - \dot x(k-1)\}/\Delta t
    $$

    For a Cartesian pose the angular part of $\dot x$ is the rotation vector
    $\log(R(k) R(k-1)^T)/\Delta t$ (base frame); for a joint command (``rotation``
    None) the difference is taken element by element.

    Args:
        dt: sampling time Δt [s], > 0.
        position: the command before the first sample: tool position [m], (3,), or joint
            angles [rad], (n,).
        rotation: the tool orientation before the first sample (3×3), or None for a joint
            command.
    """

    def __init__(self, dt: float, position: np.ndarray, rotation: np.ndarray | None = None) -> None:
        self.dt = float(dt)
        self.rebase(position, rotation)

    def rebase(
        self,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        velocity: np.ndarray | None = None,
        copy: bool = True,
    ) -> None:
        """Continue from this command (and its velocity; zero if not given) as sample k-1.

        ``copy=False`` keeps the arrays themselves, for a caller that never changes them
        afterwards (the safety guard passing a command through: a hot path).
        """
        keep = np.copy if copy else np.asarray
        self.position = keep(position)
        self.rotation = None if rotation is None else keep(rotation)
        size = position.size if rotation is None else 6
        self.velocity = np.zeros(size) if velocity is None else keep(velocity)

    def __call__(
        self, position: np.ndarray, rotation: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The velocity and acceleration of command ``k``; it becomes sample k-1."""
        dt = self.dt
        if rotation is None or self.rotation is None:
            velocity = (position - self.position) / dt
        else:
            velocity = np.empty(6)
            velocity[:3] = (position - self.position) / dt
            velocity[3:] = pin.log3(rotation @ self.rotation.T) / dt
            self.rotation = rotation
        acceleration = (velocity - self.velocity) / dt
        self.position, self.velocity = position, velocity
        return velocity, acceleration


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors, on plain floats (``np.cross`` costs ~10 µs)."""
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the unit ``axis`` (Rodrigues), on plain floats."""
    x, y, z = axis.tolist()
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    return np.array(
        [
            [c + v * x * x, v * x * y - s * z, v * x * z + s * y],
            [v * x * y + s * z, c + v * y * y, v * y * z - s * x],
            [v * x * z - s * y, v * y * z + s * x, c + v * z * z],
        ]
    )


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation that carries the unit vector ``a`` onto the unit vector ``b``."""
    axis = cross3(a, b)
    sine = math.sqrt(float(axis @ axis))
    if sine < 1e-12:
        return np.eye(3)
    return axis_rotation(axis / sine, math.atan2(sine, float(a @ b)))


def _abc_rows(a_deg: float, b_deg: float, c_deg: float) -> list[list[float]]:
    """The rows of $R_z(A) R_y(B) R_x(C)$ as floats (A, B, C in degrees)."""
    a, b, c = math.radians(a_deg), math.radians(b_deg), math.radians(c_deg)
    ca, sa, cb, sb, cc, sc = (
        math.cos(a),
        math.sin(a),
        math.cos(b),
        math.sin(b),
        math.cos(c),
        math.sin(c),
    )
    return [
        [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
        [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
        [-sb, cb * sc, cb * cc],
    ]


def abc_to_rotation(a_deg: float, b_deg: float, c_deg: float) -> np.ndarray:
    """KUKA's A, B, C [deg] as a rotation matrix $R_z(A) R_y(B) R_x(C)$."""
    return np.array(_abc_rows(a_deg, b_deg, c_deg))


def xyzabc_to_pose(
    x_mm: float, y_mm: float, z_mm: float, a_deg: float, b_deg: float, c_deg: float
) -> np.ndarray:
    """A KUKA frame (X, Y, Z [mm]; A, B, C [deg]) as a 4×4 transform [m].

    One array made from floats: a driver reads one each cycle (1.6 µs; 3.2 µs when the
    rotation is made first and copied into an identity).
    """
    top, middle, bottom = _abc_rows(a_deg, b_deg, c_deg)
    top.append(x_mm * 1e-3)
    middle.append(y_mm * 1e-3)
    bottom.append(z_mm * 1e-3)
    return np.array([top, middle, bottom, [0.0, 0.0, 0.0, 1.0]])


def rotation_to_abc(r: np.ndarray) -> tuple[float, float, float]:
    """A rotation matrix as KUKA's A, B, C [deg] (the inverse of `abc_to_rotation()`)."""
    b = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    a = math.atan2(r[1, 0], r[0, 0])
    c = math.atan2(r[2, 1], r[2, 2])
    return math.degrees(a), math.degrees(b), math.degrees(c)

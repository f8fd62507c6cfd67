r"""Compiled kernels for the controller's hot path, and the switch between them and numpy.

A controller sample makes dozens of numpy calls on 3- and 6-vectors and 6×6 matrices, and
each costs about a microsecond of Python-level overhead whatever its size. The kernels
here do the same arithmetic in one compiled call each, with numba:

* ``cartesian_command``: Eq. (6)'s step in the task frame (the model input, the exact
  discretisation of Eqs. 19-20, the offset rotated back), the command pose and its
  differences, Eqs. (9)-(10);
* ``jacobian_inverse``: $J^{-1}$ of a 6×6 Jacobian by Gauss-Jordan elimination with partial
  pivoting, with cmffc's singularity measure $1/\lVert J^{-1}\rVert_F$;
* ``inertia_diagonal``: the diagonal of $M_x = J^{-T} M J^{-1}$ from $J^{-1}$ and M
  (``inverse_and_diagonal``: both in one call, as the critical damping asks for them);
* ``servo_acceleration``: the joint accelerations of the resolved-acceleration servo of
  Eq. (8) for a 6-joint arm, which a simulation runs at every servo step (its torques
  are then one RNEA pass; ``servo_acceleration_inverting``: with its $J^{-1}$);
* ``great_circle``, ``carried``: a polishing path's sample on a sphere, carried along
  the great circle with the task frame, the desired force and the path's motion
  (`cmffc.world.surfaces.Sphere.along`, `cmffc.control.supervisor.Supervisor`),
  ``along_sphere``: both in one call, from the path's displacement, and
  ``line_on_sphere``: the same for a straight stroke, its profile included;
* ``rkg_stage``, ``rkg_last``: the vector arithmetic of a Runge-Kutta-Gill step between
  its four evaluations of the dynamics (`cmffc.sim.plant.rkg_step`), which stay in
  Pinocchio; ``rkg_arm_stage``, ``rkg_arm_last``: the same for an arm's state from its
  joint accelerations alone (`cmffc.sim.plant.Plant.advance`);
* ``flat_contact_torque``: a flat object's contact force on the tool point (Eq. 12 and
  friction, `cmffc.world.surfaces.Plane.force`) mapped to the joints, $\tau + J_v^T f$,
  between the plant's two Pinocchio calls (the tool Jacobian, then ABA).
* ``cartesian_correction``: a robot driver's Cartesian correction to the commanded pose
  (mm, KUKA's A, B, C) within its per-cycle and total limits
  (`cmffc.drivers.cycle.correction_to`, `CorrectionLimits.clamp`), every cycle.

numba is optional (``pip install 'cmffc[fast]'``). Without it, or with the backend set to
``"python"``, cmffc runs the numpy code these kernels replace, which stays the reference:
the tests hold the two to 1e-12 (see docs/benchmarks.md for what each saves).

The backend is chosen by the environment variable ``CMFFC_KERNELS`` (``auto``, the
default: numba when it is installed; ``numba``; ``python``) or by `use()`. The first use of
a kernel in a process compiles it, or loads it from numba's cache (about 0.5 s with
numba's import); numba is never imported by ``import cmffc``.
"""

from __future__ import annotations

import math
import os
from typing import Any, Literal

import numpy as np

from cmffc.exceptions import ConfigError

__all__ = [
    "BACKENDS",
    "active",
    "backend",
    "prepare",
    "python_source",
    "use",
]

Backend = Literal["auto", "numba", "python"]
BACKENDS: tuple[str, ...] = ("auto", "numba", "python")

#: Below this rotation angle [rad] exp and log use their Taylor series (as Pinocchio does).
_SMALL_ANGLE = 1e-4


# --------------------------------------------------------------------------------------
# The kernels' source, in the subset of Python numba compiles. Run uncompiled (the
# ``python_source`` of each), they give the same numbers, slowly: the tests use that to
# check the source itself where numba is not installed.
# --------------------------------------------------------------------------------------


def _exp3(w0: float, w1: float, w2: float, out: np.ndarray) -> None:
    """Rodrigues' formula: the rotation matrix of the rotation vector w [rad] into ``out``."""
    t2 = w0 * w0 + w1 * w1 + w2 * w2
    if t2 < _SMALL_ANGLE * _SMALL_ANGLE:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0  # sin t / t
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0  # (1 - cos t) / t^2
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        h = math.sin(0.5 * t)
        b = 2.0 * h * h / t2
    out[0, 0] = 1.0 - b * (w1 * w1 + w2 * w2)
    out[1, 1] = 1.0 - b * (w0 * w0 + w2 * w2)
    out[2, 2] = 1.0 - b * (w0 * w0 + w1 * w1)
    out[0, 1] = b * w0 * w1 - a * w2
    out[1, 0] = b * w0 * w1 + a * w2
    out[0, 2] = b * w0 * w2 + a * w1
    out[2, 0] = b * w0 * w2 - a * w1
    out[1, 2] = b * w1 * w2 - a * w0
    out[2, 1] = b * w1 * w2 + a * w0


def _log3(r: np.ndarray, out: np.ndarray, at: int) -> None:
    """The rotation vector [rad] of the rotation matrix ``r`` into ``out[at:at + 3]``.

    The angle is atan2(sin, cos) of the skew and trace parts, so that no digits are lost
    near 0 (where acos would lose them); near π the axis comes from the symmetric part.
    """
    v0 = 0.5 * (r[2, 1] - r[1, 2])
    v1 = 0.5 * (r[0, 2] - r[2, 0])
    v2 = 0.5 * (r[1, 0] - r[0, 1])
    c = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    t = math.atan2(s, c)
    if c > 0.0 or s > 1e-6:
        factor = 1.0 + t * t / 6.0 + 7.0 * t**4 / 360.0 if t < _SMALL_ANGLE else t / s
        out[at], out[at + 1], out[at + 2] = factor * v0, factor * v1, factor * v2
        return
    # near pi: (R + R^T)/2 - c I = (1 - c) a a^T; its largest diagonal gives the axis a
    d0, d1, d2 = r[0, 0] - c, r[1, 1] - c, r[2, 2] - c
    k = 0 if d0 >= d1 and d0 >= d2 else (1 if d1 >= d2 else 2)
    scale = math.sqrt(max(r[k, k] - c, 0.0) * (1.0 - c))
    a0 = (0.5 * (r[0, k] + r[k, 0]) - (c if k == 0 else 0.0)) / scale
    a1 = (0.5 * (r[1, k] + r[k, 1]) - (c if k == 1 else 0.0)) / scale
    a2 = (0.5 * (r[2, k] + r[k, 2]) - (c if k == 2 else 0.0)) / scale
    if a0 * v0 + a1 * v1 + a2 * v2 < 0.0:  # the skew part, however small, says the sense
        a0, a1, a2 = -a0, -a1, -a2
    out[at], out[at + 1], out[at + 2] = t * a0, t * a1, t * a2


def _mul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """The 3×3 product a b (of the upper-left 3×3 blocks), into ``out`` (3×3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


def _mul3t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 3×3 product a bᵀ (of the upper-left 3×3 blocks: a pose's rotation, say)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[j, 0] + a[i, 1] * b[j, 1] + a[i, 2] * b[j, 2]
    return out


def _cartesian_command(
    offset: np.ndarray,
    wrench: np.ndarray,
    desired_wrench: np.ndarray,
    selection: np.ndarray,
    force_gain: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    dt: float,
    rotation: np.ndarray,
    rotated: bool,
    desired_position: np.ndarray,
    desired_rotation: np.ndarray,
    last_position: np.ndarray,
    last_rotation: np.ndarray,
    last_velocity: np.ndarray,
    new_offset: np.ndarray,
    position: np.ndarray,
    command_rotation: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
) -> None:
    r"""One Cartesian CMFFC sample from the model input to the command's differences.

    Args:
        offset: X(k-1), the command's offset from the desired pose (translation [m];
            rotation vector [rad]), base frame, (6,).
        wrench: the measured wrench F [N; N·m], base frame, (6,).
        desired_wrench: $F_d$ [N; N·m], base frame, (6,).
        selection: S per model axis, in [0, 1], (6,).
        force_gain: $K_f$ per model axis, (6,).
        damping: $\tilde B_d$ per model axis [N·s/m; N·m·s/rad], (6,).
        stiffness: $K_d$ per model axis [N/m; N·m/rad], (6,).
        dt: sampling time [s].
        rotation: the task frame's rotation (the model's axes in the base frame); read
            only when ``rotated``.
        rotated: whether the model runs along the task frame's axes.
        desired_position: the desired tool point $x_d(k)$ [m], base frame, (3,).
        desired_rotation: the desired tool orientation, 3×3.
        last_position: the command of sample k-1 [m], (3,).
        last_rotation: its orientation, 3×3.
        last_velocity: its velocity [m/s; rad/s], (6,).
        new_offset: out: X(k), (6,).
        position: out: the command $x_d + X$ [m], (3,).
        command_rotation: out: its orientation $e^{X_\omega} R_d$, 3×3.
        velocity: out: Eq. (9) [m/s; rad/s], (6,).
        acceleration: out: Eq. (10) [m/s²; rad/s²], (6,).

    The results of sample k go into the arrays the caller makes (``out``): a result
    returned by a compiled function costs about four times its allocation.
    """
    w = np.empty(6)
    fd = np.empty(6)
    x = np.empty(6)
    if rotated:  # into the task frame: diag(R, R)^T times each 6-vector
        for half in range(0, 6, 3):
            for i in range(3):
                sw = 0.0
                sf = 0.0
                sx = 0.0
                for j in range(3):
                    rji = rotation[j, i]
                    sw += rji * wrench[half + j]
                    sf += rji * desired_wrench[half + j]
                    sx += rji * offset[half + j]
                w[half + i], fd[half + i], x[half + i] = sw, sf, sx
    else:
        for i in range(6):
            w[i], fd[i], x[i] = wrench[i], desired_wrench[i], offset[i]
    local = np.empty(6)
    for i in range(6):
        s = selection[i]
        u = s * w[i] + (1.0 - s) * force_gain[i] * (w[i] - fd[i])
        b, k = damping[i], stiffness[i]
        a = k / b * dt
        phi = math.exp(-a)
        gamma = dt / b * (-math.expm1(-a) / a if a > 0.0 else 1.0)
        local[i] = phi * x[i] + gamma * u
    if rotated:  # back to the base frame
        for half in range(0, 6, 3):
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += rotation[i, j] * local[half + j]
                new_offset[half + i] = acc
    else:
        for i in range(6):
            new_offset[i] = local[i]
    for i in range(3):
        position[i] = desired_position[i] + new_offset[i]
    turn = np.empty((3, 3))
    _exp3(new_offset[3], new_offset[4], new_offset[5], turn)
    _mul3(turn, desired_rotation, command_rotation)
    step = _mul3t(command_rotation, last_rotation)  # R(k) R(k-1)^T
    for i in range(3):
        velocity[i] = (position[i] - last_position[i]) / dt
    _log3(step, velocity, 3)
    for i in range(3, 6):
        velocity[i] = velocity[i] / dt
    for i in range(6):
        acceleration[i] = (velocity[i] - last_velocity[i]) / dt


def _jacobian_inverse(jacobian: np.ndarray, inv: np.ndarray) -> float:
    r"""$J^{-1}$ of a square Jacobian into ``inv``; returns the measure $1/\lVert J^{-1}\rVert_F$.

    Gauss-Jordan elimination with partial pivoting. The measure is 0.0 where J is exactly
    singular or the inverse overflows (the inverse is then meaningless).
    """
    n = jacobian.shape[0]
    m = jacobian.copy()
    for i in range(n):
        for j in range(n):
            inv[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        best = abs(m[c, c])
        for r in range(c + 1, n):
            if abs(m[r, c]) > best:
                best, p = abs(m[r, c]), r
        if best == 0.0:
            return 0.0
        if p != c:
            for j in range(n):
                m[c, j], m[p, j] = m[p, j], m[c, j]
                inv[c, j], inv[p, j] = inv[p, j], inv[c, j]
        d = 1.0 / m[c, c]
        for j in range(n):
            m[c, j] *= d
            inv[c, j] *= d
        for r in range(n):
            if r != c:
                f = m[r, c]
                if f != 0.0:
                    for j in range(n):
                        m[r, j] -= f * m[c, j]
                        inv[r, j] -= f * inv[c, j]
    total = 0.0
    for i in range(n):
        for j in range(n):
            total += inv[i, j] * inv[i, j]
    if not (total > 0.0 and total < math.inf):
        return 0.0
    return 1.0 / math.sqrt(total)


def _inertia_diagonal(j_inv: np.ndarray, inertia: np.ndarray, out: np.ndarray) -> None:
    r"""The diagonal of $M_x = J^{-T} M J^{-1}$ [kg; kg·m²] from $J^{-1}$ (n×6) and M (n×n).

    $M_{xi} = c_i^T M c_i$ with $c_i$ the i-th column of $J^{-1}$; into ``out`` (6,).
    """
    n, cols = j_inv.shape
    for i in range(cols):
        total = 0.0
        for r in range(n):
            row = 0.0
            for j in range(n):
                row += inertia[r, j] * j_inv[j, i]
            total += j_inv[r, i] * row
        out[i] = total


def _inverse_and_diagonal(
    jacobian: np.ndarray, inertia: np.ndarray, inv: np.ndarray, diagonal: np.ndarray
) -> float:
    """`_jacobian_inverse` and `_inertia_diagonal` in one call (into ``inv``, ``diagonal``)."""
    measure = _jacobian_inverse(jacobian, inv)
    _inertia_diagonal(inv, inertia, diagonal)
    return measure


def _servo_acceleration(
    ref_position: np.ndarray,
    ref_rotation: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    pose: np.ndarray,
    jacobian: np.ndarray,
    qd: np.ndarray,
    jacobian_dot_qdot: np.ndarray,
    j_inv: np.ndarray,
    kp: np.ndarray,
    kv: np.ndarray,
    qdd: np.ndarray,
) -> None:
    r"""The joint accelerations [rad/s²] the resolved-acceleration servo of Eq. (8) asks for.

    $\ddot q = J^{-1}\{\ddot x_c + K_v(\dot x_c - \dot x) + K_p e - \dot J\dot q\}$
    with $e$ = (position error [m]; $\log(R_c R^T)$ [rad]) and $\dot x = J\dot q$, all in
    the base frame, for a 6-joint arm, into ``qdd``; the servo's torques are then
    $M\ddot q + H + G$ (`RobotState.inverse_dynamics`).

    Args:
        ref_position: the command's tool point [m], (3,).
        ref_rotation: its orientation, 3×3.
        ref_velocity: its twist [m/s; rad/s], (6,).
        ref_acceleration: its acceleration [m/s²; rad/s²], (6,).
        pose: the measured tool pose, 4×4 [m].
        jacobian: the tool Jacobian J, 6×6, base frame.
        qd: the measured joint velocities [rad/s], (6,).
        jacobian_dot_qdot: $\dot J\dot q$ [m/s²; rad/s²], (6,).
        j_inv: $J^{-1}$, 6×6.
        kp: position gains per axis [1/s²], (6,).
        kv: velocity gains per axis [1/s], (6,).
        qdd: out: the joint accelerations [rad/s²], (6,).
    """
    err = np.empty(6)
    for i in range(3):
        err[i] = ref_position[i] - pose[i, 3]
    turn = _mul3t(ref_rotation, pose)  # R_c R^T
    _log3(turn, err, 3)
    acc = np.empty(6)
    for i in range(6):
        velocity = 0.0
        for j in range(6):
            velocity += jacobian[i, j] * qd[j]
        acc[i] = (
            ref_acceleration[i] + kv[i] * (ref_velocity[i] - velocity) + kp[i] * err[i]
        ) - jacobian_dot_qdot[i]
    for i in range(6):
        total = 0.0
        for j in range(6):
            total += j_inv[i, j] * acc[j]
        qdd[i] = total


def _servo_acceleration_inverting(
    ref_position: np.ndarray,
    ref_rotation: np.ndarray,
    ref_velocity: np.ndarray,
    ref_acceleration: np.ndarray,
    pose: np.ndarray,
    jacobian: np.ndarray,
    qd: np.ndarray,
    jacobian_dot_qdot: np.ndarray,
    kp: np.ndarray,
    kv: np.ndarray,
    qdd: np.ndarray,
    j_inv: np.ndarray,
) -> float:
    """`_servo_acceleration` with its $J^{-1}$ made here, into ``j_inv``; returns its measure.

    The caller refuses the accelerations if the measure (`_jacobian_inverse`'s) is too
    small.
    """
    measure = _jacobian_inverse(jacobian, j_inv)
    _servo_acceleration(
        ref_position, ref_rotation, ref_velocity, ref_acceleration, pose, jacobian, qd,
        jacobian_dot_qdot, j_inv, kp, kv, qdd,
    )  # fmt: skip
    return measure


def _great_circle(
    start: np.ndarray, center: np.ndarray, tangent: np.ndarray, distance: float
) -> tuple[np.ndarray, np.ndarray]:
    r"""A point ``distance`` [m] along the great circle from ``start`` towards ``tangent``.

    The circle is about ``center`` at ``start``'s radius; the rotation (3×3) carries
    ``start``'s normal there: about $n_0 \times \hat t$ by distance / radius, with
    $\hat t$ the tangent's part perpendicular to $n_0$ (`cmffc.world.surfaces.Sphere.along`).
    """
    r0, r1, r2 = start[0] - center[0], start[1] - center[1], start[2] - center[2]
    radius = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    n0, n1, n2 = r0 / radius, r1 / radius, r2 / radius
    along = tangent[0] * n0 + tangent[1] * n1 + tangent[2] * n2
    t0, t1, t2 = tangent[0] - along * n0, tangent[1] - along * n1, tangent[2] - along * n2
    size = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    t0, t1, t2 = t0 / size, t1 / size, t2 / size
    x, y, z = n1 * t2 - n2 * t1, n2 * t0 - n0 * t2, n0 * t1 - n1 * t0
    angle = distance / radius
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    rotation = np.empty((3, 3))
    rotation[0, 0], rotation[0, 1], rotation[0, 2] = (
        c + v * x * x,
        v * x * y - s * z,
        v * x * z + s * y,
    )
    rotation[1, 0], rotation[1, 1], rotation[1, 2] = (
        v * x * y + s * z,
        c + v * y * y,
        v * y * z - s * x,
    )
    rotation[2, 0], rotation[2, 1], rotation[2, 2] = (
        v * x * z - s * y,
        v * y * z + s * x,
        c + v * z * z,
    )
    point = np.empty(3)
    for i in range(3):
        point[i] = center[i] + (rotation[i, 0] * r0 + rotation[i, 1] * r1 + rotation[i, 2] * r2)
    return point, rotation


def _carried(
    turn: np.ndarray,
    task0: np.ndarray,
    normal: np.ndarray,
    force: float,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    rotation: np.ndarray,
    task: np.ndarray,
    wanted: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    turned: np.ndarray,
) -> None:
    """A path's sample carried along the surface by ``turn`` (3×3), into the last five.

    ``task`` = ``turn @ task0`` (the task frame), ``wanted`` = ``force * (turn @ normal)``
    [N] (the desired force), ``vel`` and ``acc``: the velocity [m/s] and acceleration
    [m/s²] turned, as 6-vectors with zero rotation, and ``turned`` = ``turn @ rotation``
    (the desired orientation).
    """
    _mul3(turn, task0, task)
    _mul3(turn, rotation, turned)
    for i in range(3, 6):
        vel[i] = 0.0
        acc[i] = 0.0
    for i in range(3):
        wanted[i] = force * (
            turn[i, 0] * normal[0] + turn[i, 1] * normal[1] + turn[i, 2] * normal[2]
        )
        vel[i] = turn[i, 0] * velocity[0] + turn[i, 1] * velocity[1] + turn[i, 2] * velocity[2]
        acc[i] = (
            turn[i, 0] * acceleration[0]
            + turn[i, 1] * acceleration[1]
            + turn[i, 2] * acceleration[2]
        )


def _along_sphere(
    start: np.ndarray,
    center: np.ndarray,
    shift: np.ndarray,
    task0: np.ndarray,
    normal: np.ndarray,
    force: float,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    rotation: np.ndarray,
    point: np.ndarray,
    task: np.ndarray,
    wanted: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    turned: np.ndarray,
) -> None:
    """A path's displacement ``shift`` [m] from ``start`` mapped onto a sphere, and carried.

    `_great_circle` at the displacement's length towards its direction (no move for a
    zero one), then `_carried` by its rotation: the ``point`` [m] (3,), then `_carried`'s
    five results, into the last six arguments. `cmffc.control.supervisor.Supervisor` on a
    `Sphere`, in one call.
    """
    distance = math.sqrt(shift[0] * shift[0] + shift[1] * shift[1] + shift[2] * shift[2])
    if distance > 0.0:
        tangent = np.empty(3)
        for i in range(3):
            tangent[i] = shift[i] / distance
        moved, turn = _great_circle(start, center, tangent, distance)
    else:
        moved, turn = start.copy(), np.eye(3)
    for i in range(3):
        point[i] = moved[i]
    _carried(turn, task0, normal, force, velocity, acceleration, rotation, task, wanted, vel,
             acc, turned)  # fmt: skip


def _line_profile(t: float, length: float, speed: float, ramp: float) -> tuple[float, float, float]:
    """`cmffc.control.paths.LinePath`'s distance [m], speed [m/s] and acceleration [m/s²].

    At ``t`` [s] after the stroke's start: up to ``speed`` over ``ramp`` [s] (∫smoothstep),
    on at it, and down to rest at ``length`` [m]; its operations, in its order.
    """
    total = length / speed + ramp
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t < ramp:
        r = t / ramp
        a, b, c = _smooth_ramp(r)
        return speed * ramp * a, speed * b, speed / ramp * c
    if t <= total - ramp:
        return 0.5 * speed * ramp + speed * (t - ramp), speed, 0.0
    if t < total:
        r = (total - t) / ramp
        a, b, c = _smooth_ramp(r)
        return length - speed * ramp * a, speed * b, -speed / ramp * c
    return length, 0.0, 0.0


def _smooth_ramp(r: float) -> tuple[float, float, float]:
    """∫smoothstep, smoothstep and its derivative at r in [0, 1] (`paths._ramp`)."""
    return (
        r**4 * (2.5 - 3.0 * r + r * r),
        r**3 * (10.0 - 15.0 * r + 6.0 * r * r),
        r**2 * (30.0 - 60.0 * r + 30.0 * r * r),
    )


def _line_on_sphere(
    t: float,
    length: float,
    speed: float,
    ramp: float,
    direction: np.ndarray,
    start: np.ndarray,
    center: np.ndarray,
    task0: np.ndarray,
    normal: np.ndarray,
    force: float,
    rotation: np.ndarray,
    point: np.ndarray,
    task: np.ndarray,
    wanted: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    turned: np.ndarray,
) -> None:
    """A straight stroke's sample at ``t`` [s] mapped onto a sphere: `_along_sphere` of it.

    The stroke is `cmffc.control.paths.LinePath`'s (``length`` [m], ``speed`` [m/s],
    ``ramp`` [s], unit ``direction``): its displacement, velocity and acceleration are
    the profile's distance, speed and acceleration along the direction, made here instead
    of as three arrays in Python. The other arguments are `_along_sphere`'s.
    """
    s, sd, sdd = _line_profile(t, length, speed, ramp)
    shift = np.empty(3)
    velocity = np.empty(3)
    acceleration = np.empty(3)
    for i in range(3):
        shift[i] = s * direction[i]
        velocity[i] = sd * direction[i]
        acceleration[i] = sdd * direction[i]
    _along_sphere(start, center, shift, task0, normal, force, velocity, acceleration, rotation,
                  point, task, wanted, vel, acc, turned)  # fmt: skip


#: Gill's coefficients of the Runge-Kutta-Gill step, as `cmffc.sim.plant.rkg_step` forms them
_R2 = math.sqrt(0.5)
_GILL_A, _GILL_B, _GILL_C = _R2 - 0.5, 1.0 - _R2, 1.0 + _R2
_GILL_D, _GILL_E = 2.0 * (1.0 - _R2), 2.0 * (1.0 + _R2)


def _rkg_stage(
    y: np.ndarray, k_last: np.ndarray, derivative: np.ndarray, h: float, stage: int
) -> tuple[np.ndarray, np.ndarray]:
    r"""A Runge-Kutta-Gill stage: $k_s = h f$ and the point of the next evaluation.

    Stage 1: $y + k_1/2$; stage 2: $y + (\sqrt{1/2} - 1/2) k_1 + (1 - \sqrt{1/2}) k_2$;
    stage 3: $y - \sqrt{1/2}\,k_2 + (1 + \sqrt{1/2}) k_3$ (``k_last`` is the stage's
    previous k; unused in stage 1). The operations are numpy's, in its order.
    """
    n = y.size
    k = np.empty(n)
    z = np.empty(n)
    for i in range(n):
        ki = h * derivative[i]
        k[i] = ki
        if stage == 1:
            z[i] = y[i] + 0.5 * ki
        elif stage == 2:
            z[i] = y[i] + _GILL_A * k_last[i] + _GILL_B * ki
        else:
            z[i] = y[i] - _R2 * k_last[i] + _GILL_C * ki
    return k, z


def _rkg_last(
    y: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    k3: np.ndarray,
    derivative: np.ndarray,
    h: float,
) -> np.ndarray:
    """The Runge-Kutta-Gill step's result from its four stages ($k_4 = h f$)."""
    n = y.size
    out = np.empty(n)
    for i in range(n):
        k4 = h * derivative[i]
        out[i] = y[i] + (k1[i] + _GILL_D * k2[i] + _GILL_E * k3[i] + k4) / 6.0
    return out


def _rkg_arm_stage(
    y: np.ndarray,
    k_last: np.ndarray,
    z: np.ndarray,
    acceleration: np.ndarray,
    h: float,
    stage: int,
    k: np.ndarray,
    out: np.ndarray,
) -> None:
    r"""`_rkg_stage` for an arm's state $y = (q, \dot q)$, from the joint accelerations.

    The derivative at the stage's point ``z`` is $(\dot q_z, \ddot q)$, with
    $\ddot q$ = ``acceleration`` (n,): the plant gives only that, and no (2n,) vector
    is assembled for it. The stage's k and the next point go into ``k`` and ``out``
    (arrays other than the inputs). The operations are `_rkg_stage`'s, in its order.
    """
    size = y.size
    n = acceleration.size
    for i in range(size):
        ki = h * (z[n + i] if i < n else acceleration[i - n])
        k[i] = ki
        if stage == 1:
            out[i] = y[i] + 0.5 * ki
        elif stage == 2:
            out[i] = y[i] + _GILL_A * k_last[i] + _GILL_B * ki
        else:
            out[i] = y[i] - _R2 * k_last[i] + _GILL_C * ki


def _rkg_arm_last(
    y: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    k3: np.ndarray,
    z: np.ndarray,
    acceleration: np.ndarray,
    h: float,
    out: np.ndarray,
) -> None:
    """`_rkg_last` for an arm's state, from the last stage's point and accelerations."""
    size = y.size
    n = acceleration.size
    for i in range(size):
        k4 = h * (z[n + i] if i < n else acceleration[i - n])
        out[i] = y[i] + (k1[i] + _GILL_D * k2[i] + _GILL_E * k3[i] + k4) / 6.0


def _flat_contact_torque(
    jacobian: np.ndarray,
    qd: np.ndarray,
    position: np.ndarray,
    tau: np.ndarray,
    normal: np.ndarray,
    level: float,
    stiffness: float,
    damping: float,
    layer: float,
    inner_stiffness: float,
    inner_damping: float,
    friction: float,
    slip_speed: float,
    out: np.ndarray,
) -> None:
    r"""The joint torques $\tau + J_v^T f$ with a flat object's force f on the tool point.

    The law is `cmffc.world.surfaces.Plane.force`'s (Eq. 12 along the plane's outward
    ``normal``, the layer, regularised Coulomb friction), at the tool point ``position``
    [m] with the velocity $v = J_v\dot q$ [m/s] ($J_v$ the Jacobian's linear rows, base
    frame, ``jacobian`` 6×n): depth $\delta$ = ``level`` − n·p [m], force
    $K_m\delta - B_m n\cdot v$ (below a top layer ``layer`` [m] thick,
    $K_m t + K_2(\delta - t) - B_2 n\cdot v$; ``layer`` = inf for one material), none
    where it is not > 0. The torques [N·m] go into ``out`` (n,); ``tau``'s where there is
    no contact force.
    """
    n = tau.size
    v0 = v1 = v2 = 0.0
    for j in range(n):
        out[j] = tau[j]
        v0 += jacobian[0, j] * qd[j]
        v1 += jacobian[1, j] * qd[j]
        v2 += jacobian[2, j] * qd[j]
    n0, n1, n2 = normal[0], normal[1], normal[2]
    depth = level - (n0 * position[0] + n1 * position[1] + n2 * position[2])
    if depth <= 0.0:
        return
    along = n0 * v0 + n1 * v1 + n2 * v2
    if depth > layer:
        force = stiffness * layer + inner_stiffness * (depth - layer) + inner_damping * -along
    else:
        force = stiffness * depth + damping * -along
    if not force > 0.0:  # pulling (or NaN): no contact force, as Plane.force gives None
        return
    f0, f1, f2 = force * n0, force * n1, force * n2
    if friction > 0.0:
        s0, s1, s2 = v0 - along * n0, v1 - along * n1, v2 - along * n2
        speed = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + slip_speed * slip_speed)
        scale = friction * force / speed
        f0, f1, f2 = f0 - scale * s0, f1 - scale * s1, f2 - scale * s2
    for j in range(n):
        out[j] = tau[j] + (f0 * jacobian[0, j] + f1 * jacobian[1, j] + f2 * jacobian[2, j])


def _cartesian_correction(
    start_rotation: np.ndarray,
    start_position: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
    previous: np.ndarray,
    per_cycle: np.ndarray,
    total: np.ndarray,
    out: np.ndarray,
) -> bool:
    """A driver's Cartesian correction to a commanded pose, within its limits.

    `cmffc.drivers.cycle.correction_to` then `CorrectionLimits.clamp` in one call: the
    correction (mm; KUKA's A, B, C in degrees of $R R_{start}^T$) that takes the start
    pose (``start_rotation``, ``start_position`` [m]) to the command (``position`` [m],
    ``rotation``), moved from ``previous`` by at most ``per_cycle`` and kept within
    ``total`` per component, into ``out``. Returns whether a limit cut a component.
    """
    # the three entries of R R_start^T that A, B, C need, and the two more of B's hypot
    r00 = rotation[0, 0] * start_rotation[0, 0] + rotation[0, 1] * start_rotation[0, 1]
    r00 += rotation[0, 2] * start_rotation[0, 2]
    r10 = rotation[1, 0] * start_rotation[0, 0] + rotation[1, 1] * start_rotation[0, 1]
    r10 += rotation[1, 2] * start_rotation[0, 2]
    r20 = rotation[2, 0] * start_rotation[0, 0] + rotation[2, 1] * start_rotation[0, 1]
    r20 += rotation[2, 2] * start_rotation[0, 2]
    r21 = rotation[2, 0] * start_rotation[1, 0] + rotation[2, 1] * start_rotation[1, 1]
    r21 += rotation[2, 2] * start_rotation[1, 2]
    r22 = rotation[2, 0] * start_rotation[2, 0] + rotation[2, 1] * start_rotation[2, 1]
    r22 += rotation[2, 2] * start_rotation[2, 2]
    to_radians = math.pi / 180.0  # math.degrees divides by it
    b = math.atan2(-r20, math.hypot(r00, r10)) / to_radians
    a = math.atan2(r10, r00) / to_radians
    c = math.atan2(r21, r22) / to_radians
    out[0] = (position[0] - start_position[0]) * 1000.0
    out[1] = (position[1] - start_position[1]) * 1000.0
    out[2] = (position[2] - start_position[2]) * 1000.0
    out[3], out[4], out[5] = a, b, c
    hit = False
    for i in range(6):
        p, w, step, limit = previous[i], out[i], per_cycle[i], total[i]
        value = p + step if w - p > step else (p - step if w - p < -step else w)
        value = limit if value > limit else (-limit if value < -limit else value)
        if value != w:
            out[i], hit = value, True
    return hit


# --------------------------------------------------------------------------------------
# The switch
# --------------------------------------------------------------------------------------

_SOURCES = {
    "cartesian_command": _cartesian_command,
    "jacobian_inverse": _jacobian_inverse,
    "inertia_diagonal": _inertia_diagonal,
    "inverse_and_diagonal": _inverse_and_diagonal,
    "servo_acceleration": _servo_acceleration,
    "servo_acceleration_inverting": _servo_acceleration_inverting,
    "great_circle": _great_circle,
    "carried": _carried,
    "along_sphere": _along_sphere,
    "line_on_sphere": _line_on_sphere,
    "rkg_stage": _rkg_stage,
    "rkg_last": _rkg_last,
    "rkg_arm_stage": _rkg_arm_stage,
    "rkg_arm_last": _rkg_arm_last,
    "flat_contact_torque": _flat_contact_torque,
    "cartesian_correction": _cartesian_correction,
}
_compiled: dict[str, Any] | None = None
_chosen: str | None = None
#: what `active()` hands out: None until resolved, {} for the numpy code, else the kernels
_in_use: dict[str, Any] | None = None


def _numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use(name: Backend | str) -> str:
    """Choose the kernels' backend for this process: ``auto``, ``numba`` or ``python``.

    Returns the backend now in use (``numba`` or ``python``; ``auto`` resolves to numba
    when it is installed).

    Raises:
        ConfigError: ``name`` is not one of `BACKENDS`, or ``numba`` is asked for and
            numba is not installed.
    """
    global _chosen, _in_use
    if name not in BACKENDS:
        raise ConfigError(
            f"kernel backend {name!r} (CMFFC_KERNELS or kernels.use); use one of {BACKENDS}"
        )
    if name == "auto":
        name = "numba" if _numba_available() else "python"
    elif name == "numba" and not _numba_available():
        raise ConfigError(
            "kernel backend 'numba' asked for (CMFFC_KERNELS or kernels.use), but numba is "
            "not installed: pip install 'cmffc[fast]', or use 'python' or 'auto'"
        )
    _chosen, _in_use = name, None
    return name


def backend() -> str:
    """The backend in use: ``numba`` or ``python`` (first call: from ``CMFFC_KERNELS``)."""
    if _chosen is None:
        return use(os.environ.get("CMFFC_KERNELS", "auto").strip().lower() or "auto")
    return _chosen


def _kernels() -> dict[str, Any]:
    global _compiled
    if _compiled is None:
        import numba

        # error_model="numpy": a division by zero gives inf or NaN, as the numpy code does,
        # and the safety guard reports the non-finite command, instead of raising midway
        jit = numba.njit(cache=True, error_model="numpy", nogil=True)
        # the kernels call these helpers: compiled, they take their place for good (numba
        # reads a kernel's globals whenever it compiles it for new argument types).
        # Inlined: a call between two compiled functions counts each array argument's
        # references in and out (measured: `_carried` 154 ns a call, 26 ns inlined; the
        # sphere's path sample 0.73 us, 0.30 inlined); a cold compile takes about 16 s
        # instead of about 10, once per installation (cache=True)
        helpers = ("_exp3", "_log3", "_mul3", "_mul3t", "_jacobian_inverse", "_inertia_diagonal",
                   "_great_circle", "_carried", "_servo_acceleration", "_smooth_ramp",
                   "_line_profile", "_along_sphere")  # fmt: skip
        inline = numba.njit(cache=True, error_model="numpy", nogil=True, inline="always")
        globals().update({name: inline(globals()[name]) for name in helpers})
        _compiled = {name: jit(source) for name, source in _SOURCES.items()}
        for name, kernel in _compiled.items():  # compile (or load from the cache) now
            _warm(name, kernel)
    return _compiled


def _frozen(array: np.ndarray) -> np.ndarray:
    out = array.copy()
    out.setflags(write=False)
    return out


def _outputs(*shapes: int | tuple[int, int]) -> list[np.ndarray]:
    """New arrays of these shapes: a kernel's outputs, as its callers make them."""
    return [np.empty(shape) for shape in shapes]


def _warm(name: str, kernel: Any) -> None:
    """Compile ``kernel`` for the argument types cmffc calls it with (or load them).

    numba compiles a kernel once per argument type, and a read-only array is a type of
    its own: `Robot.state`'s arrays are read-only, a kernel's results are not. A type
    met first during a run would be loaded (or compiled) then, inside a driver's cycle:
    each is made here instead (`tests/test_kernels.py` runs the shipped jobs and a
    driver cycle and checks that no kernel gained a type).
    """
    eye, pose = np.eye(3), np.eye(4)
    three, six, square = np.zeros(3), np.zeros(6), np.eye(6)
    frozen_eye, frozen_six, frozen_square = _frozen(eye), _frozen(six), _frozen(square)
    if name == "cartesian_command":
        for rotation in (eye, frozen_eye):  # a task frame's, or the identity (read-only)
            kernel(six, six, six, six, six + 1, six + 1, six, 0.01, rotation, True, three,
                   eye, three, eye, six, *_outputs(6, 3, (3, 3), 6, 6))  # fmt: skip
    elif name == "jacobian_inverse":
        kernel(square, np.empty((6, 6)))
        kernel(frozen_square, np.empty((6, 6)))  # a state's Jacobian
    elif name == "inverse_and_diagonal":
        kernel(square, square, *_outputs((6, 6), 6))
        kernel(frozen_square, frozen_square, *_outputs((6, 6), 6))  # a state's J and M
    elif name == "inertia_diagonal":
        kernel(square, square, np.empty(6))
        kernel(square, frozen_square, np.empty(6))  # J^-1 made here, a state's inertia
    elif name == "servo_acceleration":
        kernel(three, eye, six, six, pose, square, six, six, square, six, six, np.empty(6))
        # the reference is the controller's; the rest a state's, but for its J^-1
        kernel(three, eye, six, six, _frozen(pose), frozen_square, frozen_six, frozen_six,
               square, six, six, np.empty(6))  # fmt: skip
    elif name == "servo_acceleration_inverting":
        kernel(three, eye, six, six, pose, square, six, six, six, six, *_outputs(6, (6, 6)))
        kernel(three, eye, six, six, _frozen(pose), frozen_square, frozen_six, frozen_six,
               six, six, *_outputs(6, (6, 6)))  # fmt: skip
    elif name == "great_circle":
        kernel(three + 1.0, three, np.array([1.0, 0.0, 0.0]), 0.01)
    elif name == "carried":
        for task0 in (eye, frozen_eye):
            kernel(eye, task0, three, 1.0, three, three, eye, *_outputs((3, 3), 3, 6, 6, (3, 3)))
    elif name == "along_sphere":
        for rotation in (eye, frozen_eye):  # a task frame's, or the identity (read-only)
            kernel(three + 1.0, three, three, rotation, three, 1.0, three, three, eye,
                   *_outputs(3, (3, 3), 3, 6, 6, (3, 3)))  # fmt: skip
    elif name == "line_on_sphere":
        for rotation in (eye, frozen_eye):  # a task frame's, or the identity (read-only)
            kernel(0.5, 0.1, 0.02, 0.5, np.array([1.0, 0.0, 0.0]), three + 1.0, three, rotation,
                   three, 1.0, eye, *_outputs(3, (3, 3), 3, 6, 6, (3, 3)))  # fmt: skip
    elif name == "rkg_stage":
        kernel(six, six, six, 0.001, 1)
    elif name == "rkg_last":
        kernel(six, six, six, six, six, 0.001)
    elif name == "rkg_arm_stage":
        kernel(six, six, six, three, 0.001, 1, *_outputs(6, 6))
    elif name == "rkg_arm_last":
        kernel(six, six, six, six, six, three, 0.001, np.empty(6))
    elif name == "cartesian_correction":
        # the command's pose is a controller's (writable) or a guard's hold (read-only)
        for position in (three, _frozen(three)):
            for rotation in (eye, frozen_eye):
                kernel(eye, three, position, rotation, six, six + 1.0, six + 1.0, np.empty(6))
    else:  # flat_contact_torque
        kernel(square, six, three, six, np.array([0.0, 0.0, 1.0]), 0.0, 1.0, 0.0, math.inf,
               1.0, 0.0, 0.0, 1e-3, np.empty(6))  # fmt: skip


def active(name: str) -> Any | None:
    """The compiled kernel ``name`` if the numba backend is in use, else None.

    A caller runs its numpy code when it gets None: that code is the reference the
    kernel is held to. Called on every sample: after the first call it is one lookup.
    """
    if _in_use is None:
        _resolve()
    return None if not _in_use else _in_use[name]


def prepare() -> str:
    """Load the kernels now (numba's import and its cache, about 0.5 s), not at first use.

    A robot driver calls it before its first cycle, so that the first answer is not late
    by the load. Returns the backend in use (``numba`` or ``python``).
    """
    _resolve()
    return backend()


def _resolve() -> None:
    global _in_use
    _in_use = _kernels() if backend() == "numba" else {}


def python_source(name: str) -> Any:
    """A kernel's source as a plain Python function (slow; for the tests)."""
    return _SOURCES[name]

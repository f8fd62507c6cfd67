"""The compiled kernels (cmffc.model.kernels) against the numpy code they replace.

The numpy code is the reference: the kernels must give its numbers to 1e-12 relative,
call by call and over whole runs, and where numba is missing the kernels' own source is
still checked, run as plain Python.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator

import numpy as np
import pinocchio as pin
import pytest
from tests.conftest import assert_close, random_poses

import cmffc
from cmffc.control.cmffc import compliance_step
from cmffc.exceptions import ConfigError, SingularityError
from cmffc.model import CartesianReference, RobotState, kernels
from cmffc.model.robots import puma560
from cmffc.model.spatial import cartesian_error
from cmffc.model.state import checked_inverse, singularity_measure
from cmffc.sim.servo import ResolvedAcceleration

EPS = float(np.finfo(float).eps)
numba_installed = kernels._numba_available()
needs_numba = pytest.mark.skipif(not numba_installed, reason="numba is not installed")


@pytest.fixture
def backend_restored() -> Iterator[None]:
    before = kernels.backend()
    yield
    kernels.use(before)


def _implementations() -> list[object]:
    """The kernel sources as plain Python, and compiled where numba is installed."""
    found: list[object] = ["source"]
    if numba_installed:
        found.append("numba")
    return found


def _kernel(name: str, how: object):
    if how == "source":
        return kernels.python_source(name)
    kernels.use("numba")
    compiled = kernels.active(name)
    assert compiled is not None
    return compiled


def _returning(kernel, *shapes):
    """``kernel`` as a function that returns its outputs (it fills arrays its caller makes)."""

    def call(*args):
        outputs = [np.empty(shape) for shape in shapes]
        kernel(*args, *outputs)
        return tuple(outputs)

    return call


_COMMAND = (6, 3, (3, 3), 6, 6)  # cartesian_command's outputs
_CARRIED = ((3, 3), 3, 6, 6, (3, 3))  # carried's


def _reference_command(offset, wrench, fd, s, kf, b, kd, dt, r, dp, dr, lp, lr, lv):
    """CartesianCmffc.step's numpy path (Eq. 6 in the task frame, Eqs. 9-10)."""
    if r is None:
        u = s * wrench + (1.0 - s) * kf * (wrench - fd)
        new = compliance_step(offset, u, b, kd, dt)
    else:
        block = np.zeros((6, 6))
        block[:3, :3] = block[3:, 3:] = r
        w = block.T @ wrench
        u = s * w + (1.0 - s) * kf * (w - block.T @ fd)
        new = block @ compliance_step(block.T @ offset, u, b, kd, dt)
    position = dp + new[:3]
    rotation = pin.exp3(new[3:]) @ dr
    velocity = np.r_[(position - lp) / dt, pin.log3(rotation @ lr.T) / dt]
    return new, position, rotation, velocity, (velocity - lv) / dt


def _draw(rng: np.random.Generator, rotated: bool):
    s = rng.integers(0, 2, 6).astype(float)
    stiffness = rng.uniform(0.0, 1e4, 6) * (rng.random(6) > 0.2)  # Kd = 0: the integrator
    desired_rotation = pin.exp3(rng.normal(size=3))
    return (
        rng.normal(size=6) * 1e-3,
        rng.normal(size=6) * 10.0,
        rng.normal(size=6) * 5.0,
        s,
        rng.uniform(0.1, 2.0, 6),
        rng.uniform(10.0, 3000.0, 6),
        stiffness,
        0.01,
        pin.exp3(rng.normal(size=3)) if rotated else None,
        rng.normal(size=3),
        desired_rotation,
        rng.normal(size=3),
        pin.exp3(rng.normal(size=3) * 1e-3) @ desired_rotation,
        rng.normal(size=6) * 1e-2,
    )


@pytest.mark.parametrize("how", _implementations())
@pytest.mark.parametrize("rotated", [False, True])
def test_cartesian_command_matches_the_numpy_step(how, rotated, rng, backend_restored) -> None:
    kernel = _returning(_kernel("cartesian_command", how), *_COMMAND)
    for _ in range(40 if how == "source" else 400):
        args = _draw(rng, rotated)
        r = args[8]
        got = kernel(*args[:8], np.eye(3) if r is None else r, rotated, *args[9:])
        want = _reference_command(*args)
        for name, a, b in zip(("offset", "position", "rotation"), got[:3], want[:3], strict=True):
            assert_close(a, b, 1e-12, f"{how}: {name}")
        # the differences of Eqs. (9)-(10) divide by dt the rounding of R(k) R(k-1)^T's
        # entries (a few eps each, however the product is summed): that much absolute
        velocity_atol = 16.0 * EPS / args[7]
        np.testing.assert_allclose(got[3], want[3], rtol=1e-12, atol=velocity_atol)
        np.testing.assert_allclose(got[4], want[4], rtol=1e-12, atol=2 * velocity_atol / args[7])


@pytest.mark.parametrize("how", _implementations())
def test_jacobian_inverse_and_inertia_diagonal(how, rng, backend_restored) -> None:
    invert_into, both_into = _kernel("jacobian_inverse", how), _kernel("inverse_and_diagonal", how)
    diagonal = _returning(_kernel("inertia_diagonal", how), 6)

    def invert(jacobian):
        inverse = np.empty((6, 6))
        return inverse, invert_into(jacobian, inverse)

    def both(jacobian, inertia):
        inverse, out = np.empty((6, 6)), np.empty(6)
        return inverse, both_into(jacobian, inertia, inverse, out), out

    for _ in range(100):
        jacobian = rng.normal(size=(6, 6))
        m = rng.normal(size=(6, 6))
        inertia = m @ m.T + np.eye(6)
        want = np.linalg.inv(jacobian)
        inverse, measure = invert(np.asfortranarray(jacobian))  # Pinocchio's layout
        # an inverse's error is the condition number times the rounding
        assert_close(inverse, want, 1e-14 * np.linalg.cond(jacobian), f"{how}: inverse")
        assert measure == pytest.approx(1.0 / np.linalg.norm(want), rel=1e-12)
        mx = want.T @ inertia @ want
        assert_close(diagonal(want, inertia)[0], np.diag(mx), 1e-12, f"{how}: Mx diagonal")
        both_inverse, both_measure, both_diagonal = both(np.asfortranarray(jacobian), inertia)
        assert_close(both_inverse, want, 1e-14 * np.linalg.cond(jacobian), f"{how}: fused")
        assert both_measure == pytest.approx(measure, rel=1e-12)
        assert_close(both_diagonal, np.diag(mx), 1e-12 * np.linalg.cond(jacobian) ** 2)
    assert invert(np.zeros((6, 6)))[1] == 0.0  # exactly singular: measure 0
    assert both(np.zeros((6, 6)), np.eye(6))[1] == 0.0


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.99e-4, 1.01e-4, 0.5, 3.0, math.pi - 1e-7, math.pi])
def test_exp_and_log_of_the_kernels_against_pinocchio(angle, rng) -> None:
    # the plain-Python source of the helpers (compiled ones once numba has run)
    for _ in range(20):
        axis = rng.normal(size=3)
        w = axis / np.linalg.norm(axis) * angle
        rotation = np.empty((3, 3))
        kernels._exp3(*w, rotation)
        assert_close(rotation, pin.exp3(w), 1e-14, "exp")
        out = np.zeros(4)
        kernels._log3(pin.exp3(w), out, 1)
        if angle < math.pi:
            # near pi the axis is known to sqrt(eps) / (pi - angle) from the skew part
            tolerance = 4 * EPS if angle < 3.0 else 1e-7 * max(1.0, 1e-7 / (math.pi - angle))
            np.testing.assert_allclose(out[1:], w, atol=tolerance)
        else:  # at pi, w and -w are the same rotation
            assert min(np.abs(out[1:] - w).max(), np.abs(out[1:] + w).max()) < 1e-7


def test_backend_choice(backend_restored) -> None:
    with pytest.raises(ConfigError, match=r"'fast'.*CMFFC_KERNELS.*auto.*numba.*python"):
        kernels.use("fast")
    assert kernels.use("python") == "python"
    assert kernels.active("cartesian_command") is None
    assert kernels.use("auto") == ("numba" if numba_installed else "python")
    if not numba_installed:
        with pytest.raises(ConfigError, match=r"numba is not installed.*cmffc\[fast\]"):
            kernels.use("numba")


@pytest.mark.parametrize("backend", ["python", *(["numba"] if numba_installed else [])])
def test_singular_jacobian_refused_by_either_path(backend, backend_restored) -> None:
    kernels.use(backend)
    jacobian = np.eye(6)
    jacobian[5, 5] = 1e-9
    with pytest.raises(SingularityError, match="singularity measure"):
        checked_inverse(jacobian, np.zeros(6), 1e-4)
    with pytest.raises(SingularityError, match="measure of the tool Jacobian 0 <"):
        checked_inverse(np.zeros((6, 6)), np.zeros(6), 1e-4)
    # and where the critical damping asks for Mx first (one fused call on numba)
    zero = np.zeros(6)
    state = RobotState(zero, zero, np.eye(4), jacobian, zero, np.eye(6), zero, zero, 1e-4)
    with pytest.raises(SingularityError, match="singularity measure"):
        _ = state.cartesian_inertia_diagonal
    # and where the servo asks first (the inverse made in the servo's call on numba)
    servo = ResolvedAcceleration(puma560(), kp=900.0, kv=60.0)
    ref = CartesianReference(np.zeros(3), np.eye(3), zero, zero)
    state = RobotState(zero, zero, np.eye(4), jacobian, zero, np.eye(6), zero, zero, 1e-4)
    with pytest.raises(SingularityError, match="singularity measure"):
        servo.torque(ref, state)
    assert state.known_jacobian_inverse is None  # not kept


@needs_numba
@pytest.mark.parametrize(
    ("case", "changes", "rel"),
    [
        ("cmffc-critical", {}, 1e-12),
        # the task frame turns with the sphere; its adaptive policy feeds each rounding
        # back: on the numpy path alone, the object's stiffness 1 ulp larger moves the
        # 10-s job's force by 3.3e-9 N, as much as the kernels' last digits do
        ("polish-sphere-ur5", {"simulation.duration": 3.5}, 1e-9),  # its stroke from 1.8 s
    ],
)
def test_runs_give_the_same_traces_with_either_backend(case, changes, rel, backend_restored):
    results = {}
    for backend in ("python", "numba"):
        kernels.use(backend)
        results[backend] = cmffc.build(cmffc.case(case).replace(changes)).run()
    a, b = results["python"], results["numba"]
    assert np.array_equal(a.status, b.status)
    fd = float(np.max(np.abs(a.desired_force)))
    np.testing.assert_allclose(b.contact_force, a.contact_force, rtol=0, atol=rel * fd)
    assert_close(b.command_position, a.command_position, rel, "command position")
    assert_close(b.q, a.q, rel, "joint angles")
    assert_close(b.damping, a.damping, 1e3 * rel, "damping")


@needs_numba
def test_a_zero_damping_gives_a_non_finite_offset_not_an_exception(backend_restored) -> None:
    # as the numpy code does: the guard then reports the command as not finite
    kernel = _returning(_kernel("cartesian_command", "numba"), *_COMMAND)
    args = list(_draw(np.random.default_rng(3), False))
    args[5] = np.zeros(6)
    got = kernel(*args[:8], np.eye(3), False, *args[9:])
    with np.errstate(divide="ignore", invalid="ignore"):
        want = _reference_command(*args)
    assert not np.all(np.isfinite(got[0]))
    assert np.array_equal(np.isfinite(got[0]), np.isfinite(want[0]))


@pytest.mark.parametrize("how", _implementations())
def test_servo_acceleration_gives_eq8_s_torques_with_m_formed(how, rng, backend_restored) -> None:
    robot = puma560()
    servo = ResolvedAcceleration(robot, kp=[900.0, 800, 700, 600, 500, 400], kv=60.0)
    kernel = _returning(_kernel("servo_acceleration", how), 6)
    inverting = _kernel("servo_acceleration_inverting", how)
    twin = puma560()  # a second arm: states of its own (a robot keeps its last state)
    checked = 0
    for q in random_poses(robot, rng, 60):
        qd = rng.normal(size=6)
        s = robot.state(q, qd)
        if singularity_measure(s.jacobian) < 1e-2:  # the servo refuses these poses
            continue
        checked += 1
        parts = (s.q, s.qd, s.pose, s.jacobian, s.jacobian_dot_qdot, s.inertia, s.coriolis)
        ref = CartesianReference(
            s.pose[:3, 3] + rng.normal(size=3) * 1e-3,
            pin.exp3(rng.normal(size=3) * 1e-3) @ s.pose[:3, :3],
            rng.normal(size=6) * 0.1,
            rng.normal(size=6),
        )
        # Eq. (8) as printed: M J^-1 {...} + H + G, with M and H + G formed
        error = cartesian_error(ref.position, ref.rotation, s.pose)
        wanted = ref.acceleration + servo.kv * (ref.velocity - s.velocity) + servo.kp * error
        wanted -= s.jacobian_dot_qdot
        want = s.inertia @ np.linalg.solve(s.jacobian, wanted) + s.coriolis + s.gravity
        kernels.use("python")  # the numpy servo, on a state of arrays and on a robot's
        assert_close(servo.torque(ref, RobotState(*parts, s.gravity)), want, 1e-12, "numpy")
        assert_close(servo.torque(ref, twin.state(q, qd)), want, 1e-12, "numpy, RNEA")
        fresh = RobotState(*parts, s.gravity)
        qdd = kernel(
            ref.position, ref.rotation, ref.velocity, ref.acceleration, fresh.pose,
            fresh.jacobian, fresh.qd, fresh.jacobian_dot_qdot, fresh.jacobian_inverse,
            servo.kp, servo.kv,
        )[0]  # fmt: skip
        assert_close(s.inertia @ qdd + s.nonlinear, want, 1e-12, f"{how}: servo")
        qdd, j_inv = np.empty(6), np.empty((6, 6))
        measure = inverting(
            ref.position, ref.rotation, ref.velocity, ref.acceleration, fresh.pose,
            fresh.jacobian, fresh.qd, fresh.jacobian_dot_qdot, servo.kp, servo.kv, qdd, j_inv,
        )  # fmt: skip
        assert_close(s.inertia @ qdd + s.nonlinear, want, 1e-12, f"{how}: servo, inverting")
        assert_close(j_inv, fresh.jacobian_inverse, 1e-12, f"{how}: its inverse")
        assert math.isclose(measure, singularity_measure(s.jacobian), rel_tol=1e-9)
        if how == "numba":  # and through the servo itself, with J^-1 known or not
            kernels.use("numba")
            for known in (False, True):
                pose = q + 1e-9 * known  # a new pose: a new state, of a Pinocchio pass
                kernels.use("python")
                want = servo.torque(ref, twin.state(pose, qd))
                kernels.use("numba")
                state = robot.state(pose, qd)
                assert state.known_jacobian_inverse is None
                if known:
                    assert state.jacobian_inverse is not None
                assert_close(servo.torque(ref, state), want, 1e-12, f"servo, J^-1 {known}")
                assert state.known_jacobian_inverse is not None  # kept for later callers
    assert checked >= 20


@pytest.mark.parametrize("how", _implementations())
def test_rkg_stages_match_the_numpy_step(how, rng, backend_restored) -> None:
    from cmffc.sim.plant import rkg_step

    stage, last = _kernel("rkg_stage", how), _kernel("rkg_last", how)
    for size in (2, 12, 14):
        a = rng.normal(size=(size, size))

        def f(z, a=a):
            return np.tanh(a @ z)  # a nonlinear field: each stage sees a new point

        y, h = rng.normal(size=size), float(rng.uniform(1e-4, 1e-2))
        kernels.use("python")
        want = rkg_step(f, y, h)
        k1, z = stage(y, y, f(y), h, 1)
        k2, z = stage(y, k1, f(z), h, 2)
        k3, z = stage(y, k2, f(z), h, 3)
        assert_close(last(y, k1, k2, k3, f(z), h), want, 1e-12, f"{how}: RKG step")
        if how == "numba":  # and through rkg_step itself
            kernels.use("numba")
            assert_close(rkg_step(f, y, h), want, 1e-12, "rkg_step on numba")


def test_a_driver_cycle_loads_the_kernels_before_its_first_packet(backend_restored) -> None:
    from cmffc.cli.session import scenario_at
    from cmffc.drivers.cycle import CorrectionLimits, CycleSettings, RobotCycle

    built = scenario_at("cmffc-critical", 0.004)
    kernels.use("auto")  # forgets what was loaded: `active` would load at its first call
    assert kernels._in_use is None
    limits = CorrectionLimits(3.0, 0.7, 250.0, 45.0)
    RobotCycle(built.controller, built.robot, built.q0,
               CycleSettings(0.004, "absolute", limits), "cartesian")  # fmt: skip
    assert kernels._in_use is not None  # loaded (or resolved to numpy) already
    assert kernels.prepare() == ("numba" if numba_installed else "python")


_NEW_TYPES = """
import cmffc
from cmffc.model import kernels
kernels.use("numba")
compiled = kernels._kernels()
warmed = {name: set(k.signatures) for name, k in compiled.items()}
for case, changes in [
    ("cmffc-critical", {"simulation.duration": 2.0}),
    ("polish-sphere-ur5", {"simulation.duration": 3.5}),  # its stroke starts at 1.8 s
    ("polish-plane-ur5", {"simulation.duration": 3.5}),
    ("polish-sphere-panda", {"simulation.duration": 3.5}),
]:
    cmffc.build(cmffc.case(case).replace(changes)).run()
# the emulators' servo, on the reference their commander makes from the corrections
from cmffc.drivers.cycle import CorrectionLimits
from cmffc.drivers.emulation import Commander
built = cmffc.build(cmffc.case("cmffc-critical"))
q0 = built.q0
limits = CorrectionLimits(3.0, 0.7, 250.0, 45.0)
probe = Commander(built.robot.pose(q0), q0, 0.004, limits, "cartesian")
probe.take((0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
built.servo.torque(probe.reference(), built.robot.state(q0, 0.0 * q0))
# a driver's cycle on the same press: its correction's kernel, on the controller's commands
import numpy as np
from cmffc.drivers.cycle import CycleSettings, RobotCycle
built = cmffc.build(cmffc.case("cmffc-critical"))
cycle = RobotCycle(built.controller, built.robot, built.q0,
                   CycleSettings(0.004, "absolute", limits), "cartesian")
cycle.start(built.q0)
for k in range(1, 200):
    cycle.step(0.004 * k, built.q0, None, np.array([0.0, 0.0, -0.05 * k, 0.0, 0.0, 0.0]))
for name, k in compiled.items():
    for signature in set(k.signatures) - warmed[name]:
        print(name, signature)
"""


@needs_numba
def test_no_kernel_meets_an_argument_type_it_was_not_warmed_for() -> None:
    # a new type is compiled (or loaded from the cache) when it is met: inside a
    # driver's cycle that took 2-5 ms, late answers in a UR soak at 500 Hz
    import subprocess
    import sys

    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", _NEW_TYPES], capture_output=True, text=True, timeout=600, env=env
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == "", f"types met after the warm-up:\n{done.stdout}"


@pytest.mark.parametrize("how", _implementations())
def test_great_circle_and_carried_match_the_numpy_code(how, rng, backend_restored) -> None:
    from cmffc.model.spatial import axis_rotation, cross3

    circle, carried = _kernel("great_circle", how), _returning(_kernel("carried", how), *_CARRIED)
    for _ in range(50):
        center, start = rng.normal(size=3), rng.normal(size=3)
        tangent, distance = rng.normal(size=3), float(rng.uniform(0.0, 0.5))
        # Sphere.along's numpy code
        r = start - center
        radius = math.sqrt(float(r @ r))
        n0 = r / radius
        t = tangent - float(tangent @ n0) * n0
        turn = axis_rotation(cross3(n0, t / math.sqrt(float(t @ t))), distance / radius)
        point, rotation = circle(start, center, tangent, distance)
        assert_close(rotation, turn, 1e-12, f"{how}: great-circle rotation")
        assert_close(point, center + turn @ r, 1e-12, f"{how}: great-circle point")
        # Supervisor._along_path's numpy code
        task0, base = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3))
        normal, velocity, acceleration = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        task, force, vel, acc, turned = carried(
            turn, task0, normal, 7.0, velocity, acceleration, base
        )
        assert_close(task, turn @ task0, 1e-12, "task frame")
        assert_close(force, 7.0 * (turn @ normal), 1e-12, "desired force")
        assert_close(vel, np.concatenate((turn @ velocity, np.zeros(3))), 1e-12, "velocity")
        assert_close(acc, np.concatenate((turn @ acceleration, np.zeros(3))), 1e-12, "accel")
        assert_close(turned, turn @ base, 1e-12, "orientation")


@pytest.mark.parametrize("how", _implementations())
def test_cartesian_correction_is_correction_to_then_clamp(how, rng, backend_restored) -> None:
    from cmffc.drivers.cycle import CorrectionLimits, correction_to

    kernel = _kernel("cartesian_correction", how)
    limits = CorrectionLimits(per_cycle_mm=1.0, per_cycle_deg=0.2, total_mm=8.0, total_deg=3.0)
    per_cycle, total = (np.array(b) for b in limits.bounds("cartesian"))
    hits = 0
    for _ in range(200):
        start = np.eye(4)
        start[:3, :3], start[:3, 3] = pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.5
        # commands near the start, within the limits or past them, from a last correction
        # near this one or far from it
        turn = pin.exp3(rng.normal(size=3) * rng.choice([1e-4, 1e-2, 0.05]))
        rotation = turn @ start[:3, :3]
        position = start[:3, 3] + rng.normal(size=3) * rng.choice([1e-4, 2e-3, 1e-2])
        raw = correction_to(start, position, rotation)
        previous = raw + rng.normal(size=6) * rng.choice([0.0, 0.02, 1.0])
        wanted, hit = limits.clamp("cartesian", previous, raw)
        out = np.empty(6)
        got = kernel(
            np.ascontiguousarray(start[:3, :3]), np.ascontiguousarray(start[:3, 3]),
            position, rotation, previous, per_cycle, total, out,
        )  # fmt: skip
        assert_close(out, wanted, 1e-12, f"{how}: the clamped correction")
        assert bool(got) == hit, f"{how}: limit hit {got} != {hit}"
        hits += hit
    assert 20 < hits < 180  # both outcomes were drawn


@pytest.mark.parametrize("how", _implementations())
def test_along_sphere_is_the_great_circle_then_carried(how, rng, backend_restored) -> None:
    fused = _returning(_kernel("along_sphere", how), 3, *_CARRIED)
    circle = kernels.python_source("great_circle")
    carried = _returning(kernels.python_source("carried"), *_CARRIED)
    for k in range(40):
        center, start, shift = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        shift *= 0.0 if k == 0 else rng.uniform(0.0, 0.5) / np.linalg.norm(shift)  # 0: no move
        task0, base = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3))
        normal, velocity, acceleration = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        distance = math.sqrt(float(shift @ shift))
        if distance > 0.0:
            point, turn = circle(start, center, shift / distance, distance)
        else:
            point, turn = start.copy(), np.eye(3)
        want = (point, *carried(turn, task0, normal, 7.0, velocity, acceleration, base))
        got = fused(start, center, shift, task0, normal, 7.0, velocity, acceleration, base)
        names = ("point", "task", "force", "vel", "acc", "rot")
        for name, a, b in zip(names, got, want, strict=True):
            assert_close(a, b, 1e-12, f"{how}: along_sphere {name}")
    # through the supervisor: the sphere job's whole run, either backend (above)


@pytest.mark.parametrize("how", _implementations())
def test_line_on_sphere_is_the_strokes_sample_along_the_sphere(how, rng, backend_restored) -> None:
    from cmffc.control.paths import LinePath

    line = _returning(_kernel("line_on_sphere", how), 3, *_CARRIED)
    along = _returning(kernels.python_source("along_sphere"), 3, *_CARRIED)
    path = LinePath(rng.normal(size=3), 0.12, 0.03, 0.4)
    # every part of the profile: before, the ramp up, the cruise, the ramp down, after
    for t in (-0.1, 0.0, 0.1, 0.39, 0.4, 2.0, 4.1, 4.35, 4.4, 5.0, *rng.uniform(0, 4.5, 20)):
        center, start = rng.normal(size=3), rng.normal(size=3)
        task0, base = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3))
        normal = rng.normal(size=3)
        shift, velocity, acceleration = path(float(t))
        want = along(start, center, shift, task0, normal, 7.0, velocity, acceleration, base)
        got = line(float(t), path.length, path.speed, path.ramp_time, path.direction, start,
                   center, task0, normal, 7.0, base)  # fmt: skip
        for name, a, b in zip(("point", "task", "force", "vel", "acc", "rot"), got, want,
                              strict=True):  # fmt: skip
            assert_close(a, b, 1e-12, f"{how}: line_on_sphere {name} at t = {t}")


def _planes_through(point: np.ndarray, rng: np.random.Generator) -> list[object]:
    """Flat objects through ``point`` (so a pose near it touches): plain, rubbing, layered."""
    from cmffc.world.surfaces import Plane

    normal = rng.normal(size=3)
    surface = point + 2e-3 * normal / np.linalg.norm(normal)  # the tool 2 mm deep
    return [
        Plane(surface, normal, 5e3, 40.0),
        Plane(surface, normal, 5e3, 40.0, friction=0.3, slip_speed=2e-3),
        Plane(surface, normal, 2e3, 10.0, 1e-3, 2e4, 80.0, friction=0.1),  # through a layer
    ]


@pytest.mark.parametrize("how", _implementations())
def test_flat_contact_torque_matches_the_plants_derivative(how, rng, backend_restored) -> None:
    # the kernel's law against Plane.force and the numpy derivative's J^T f, pulling and
    # pressing, in and out of contact, with friction and through a layer
    from cmffc.sim.plant import Plant

    robot = puma560()
    torque = _kernel("flat_contact_torque", how)
    touching = 0
    for q in random_poses(robot, rng, 12):
        for plane in _planes_through(robot.pose(q)[:3, 3], rng):
            plant = Plant(robot, plane)
            assert plant._flat is not None
            for _ in range(4):
                qd, tau = rng.normal(size=6), rng.normal(size=6) * 10.0
                kernels.use("python")
                want = plant.derivative(np.concatenate((q, qd)), tau)[6:]
                total = np.empty(6)
                got = robot.forward_dynamics_at_tool(q, qd, torque, (tau, *plant._flat), total)
                assert_close(got, want, 1e-12, f"{how}: q'' on a flat object")
                touching += plane.force(*robot.tool_point_motion(q, qd)) is not None
    assert 40 <= touching <= 130  # both sides of the contact were met


@pytest.mark.parametrize("how", _implementations())
def test_arm_rkg_stages_match_the_numpy_step(how, rng, backend_restored) -> None:
    from cmffc.sim.plant import Plant, rkg_step

    robot = puma560()
    stage, last = _kernel("rkg_arm_stage", how), _kernel("rkg_arm_last", how)
    for q in random_poses(robot, rng, 5):
        plane = _planes_through(robot.pose(q)[:3, 3], rng)[1]
        plant = Plant(robot, plane)
        y, tau, h = np.concatenate((q, rng.normal(size=6))), rng.normal(size=6), 1e-3
        kernels.use("python")
        want = rkg_step(lambda z: plant.derivative(z, tau), y, h)  # noqa: B023

        def qdd(z):
            return plant.derivative(z, tau)[6:]  # noqa: B023

        k1, k2, k3, za, zb, got = (np.empty(12) for _ in range(6))
        stage(y, y, y, qdd(y), h, 1, k1, za)
        stage(y, k1, za, qdd(za), h, 2, k2, zb)
        stage(y, k2, zb, qdd(zb), h, 3, k3, za)
        last(y, k1, k2, k3, za, qdd(za), h, got)
        assert_close(got, want, 1e-12, f"{how}: arm RKG step")
        if how == "numba":  # and through Plant.advance, three steps
            for _ in range(2):
                want = rkg_step(lambda z: plant.derivative(z, tau), want, h)  # noqa: B023
            kernels.use("numba")
            assert_close(plant.advance(y, tau, h, 3), want, 1e-12, "Plant.advance on numba")


def test_the_tool_point_follows_each_pass_in_a_copy_of_the_robot_too() -> None:
    # forward_dynamics_at_tool reads a placement it holds on to: a copy must not read the
    # original's (deepcopy and pickle give the copy data of its own)
    import copy
    import pickle

    robot = puma560()
    q, qd, tau = np.array([0.1, -0.5, 0.3, 0.2, 0.4, -0.1]), np.full(6, 0.2), np.ones(6)
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def torques(jacobian, velocity, point, total):
        seen.append((jacobian.copy(), point.copy()))
        total[:] = tau

    robot.forward_dynamics_at_tool(q, qd, torques, (), np.empty(6))
    for twin in (copy.deepcopy(robot), pickle.loads(pickle.dumps(robot)), robot):
        for dq in (0.1, -0.2):
            got = twin.forward_dynamics_at_tool(q + dq, qd, torques, (), np.empty(6))
            jacobian, point = seen[-1]
            assert_close(point, twin.pose(q + dq)[:3, 3], 1e-14, "tool point")
            assert_close(jacobian, twin.jacobian(q + dq), 1e-14, "tool Jacobian")
            assert_close(got, twin.forward_dynamics(q + dq, qd, tau), 1e-12, "q''")


def test_a_measurement_takes_the_pose_and_wrench_of_one_pass(rng) -> None:
    from cmffc.sim.plant import Plant

    robot = puma560()
    for q in random_poses(robot, rng, 5):
        plant = Plant(robot, _planes_through(robot.pose(q)[:3, 3], rng)[1])
        qd = rng.normal(size=6) * 1e-3  # slow: pressing, not pulling away
        wrench, pose = plant.wrench_and_pose(q, qd)
        assert_close(pose, robot.pose(q), 1e-14, "pose")
        assert_close(wrench, plant.wrench(q, qd), 1e-14, "wrench")
        assert np.any(wrench != 0.0)

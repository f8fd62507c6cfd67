"""The Robot API: identities, finite differences, a second arm from URDF, and errors."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cmffc import ConfigError, ModelError, Robot, SingularityError
from cmffc.model.robot import singularity_measure
from cmffc.model.robots import puma560
from conftest import assert_close, random_poses

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import arm6  # noqa: E402


@pytest.fixture(scope="module")
def arm6_robot():
    return Robot.from_urdf(DATA / "arm6.urdf", "tool0")


@pytest.fixture(scope="module")
def arm6_rtb():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import roboticstoolbox as rtb

    links = [
        rtb.RevoluteDH(
            d=d, a=a, alpha=alpha, m=m, r=list(com), I=list(inertia), qlim=list(lim), G=1.0, Jm=0.0
        )
        for d, a, alpha, m, com, inertia, lim in arm6.LINKS
    ]
    return rtb.DHRobot(links, name="arm6")


@pytest.fixture(scope="module", params=["puma560", "arm6"])
def any_robot(request, arm6_robot):
    return puma560(friction=True) if request.param == "puma560" else arm6_robot


def _rotation_log(r: np.ndarray) -> np.ndarray:
    return np.array(pin.log3(r))


def test_urdf_file_on_disk_is_the_one_its_generator_writes():
    assert (DATA / "arm6.urdf").read_text() == arm6.urdf_text()


def test_urdf_arm_matches_toolbox_dh_model_in_every_query(arm6_robot, arm6_rtb, rng):
    assert arm6_robot.n == 6
    for q in random_poses(arm6_robot, rng, 25):
        qd = rng.uniform(-2, 2, 6)
        tau = rng.uniform(-10, 10, 6)
        np.testing.assert_allclose(arm6_robot.pose(q), arm6_rtb.fkine(q).A, atol=1e-9)
        np.testing.assert_allclose(arm6_robot.jacobian(q), arm6_rtb.jacob0(q), atol=1e-9)
        np.testing.assert_allclose(
            arm6_robot.jacobian_dot_qdot(q, qd), arm6_rtb.jacob0_dot(q, qd) @ qd, atol=1e-9
        )
        np.testing.assert_allclose(arm6_robot.inertia(q), arm6_rtb.inertia(q), atol=1e-9)
        np.testing.assert_allclose(arm6_robot.gravity(q), arm6_rtb.gravload(q), atol=1e-9)
        np.testing.assert_allclose(
            arm6_robot.coriolis(q, qd), arm6_rtb.coriolis(q, qd) @ qd, atol=1e-9
        )
        np.testing.assert_allclose(
            arm6_robot.forward_dynamics(q, qd, tau), arm6_rtb.accel(q, qd, tau), atol=1e-7
        )
        jac = arm6_rtb.jacob0(q)
        if np.linalg.svd(jac, compute_uv=False)[-1] > 1e-2:
            expected = arm6_rtb.inertia_x(q, Ji=np.linalg.inv(jac))
            np.testing.assert_allclose(
                arm6_robot.cartesian_inertia(q), expected, rtol=1e-6, atol=1e-6
            )


def test_jacobian_is_the_derivative_of_the_pose(any_robot, rng):
    h = 1e-6
    for q in random_poses(any_robot, rng, 10):
        pose = any_robot.pose(q)
        jac = any_robot.jacobian(q)
        for i in range(any_robot.n):
            dq = np.zeros(any_robot.n)
            dq[i] = h
            plus, minus = any_robot.pose(q + dq), any_robot.pose(q - dq)
            np.testing.assert_allclose(
                jac[:3, i], (plus[:3, 3] - minus[:3, 3]) / (2 * h), atol=1e-7
            )
            omega = _rotation_log(plus[:3, :3] @ minus[:3, :3].T) / (2 * h)
            np.testing.assert_allclose(jac[3:, i], omega, atol=1e-7)
        assert pose.shape == (4, 4)


def test_jacobian_dot_qdot_matches_finite_differences_of_the_jacobian(any_robot, rng):
    h = 1e-6
    for q in random_poses(any_robot, rng, 10):
        qd = rng.uniform(-2, 2, any_robot.n)
        jdot = (any_robot.jacobian(q + h * qd) - any_robot.jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(any_robot.jacobian_dot_qdot(q, qd), jdot @ qd, atol=1e-6)


def test_coriolis_is_the_velocity_product_term_of_inverse_dynamics(any_robot, rng):
    # H(q, qd) = tau(q, qd, 0) - tau(q, 0, 0) on a frictionless arm; and it is quadratic in qd.
    robot = Robot(any_robot.model, any_robot.tool_frame)
    for q in random_poses(robot, rng, 5):
        qd = rng.uniform(-2, 2, robot.n)
        zero = np.zeros(robot.n)
        h = robot.inverse_dynamics(q, qd, zero) - robot.inverse_dynamics(q, zero, zero)
        np.testing.assert_allclose(robot.coriolis(q, qd), h, atol=1e-10)
        np.testing.assert_allclose(robot.coriolis(q, 2 * qd), 4 * h, atol=1e-9)


def test_forward_and_inverse_dynamics_round_trip_with_wrench_and_friction(any_robot, rng):
    for q in random_poses(any_robot, rng, 10):
        qd = rng.uniform(-2, 2, any_robot.n)
        qdd = rng.uniform(-5, 5, any_robot.n)
        wrench = rng.uniform(-20, 20, 6)
        tau = any_robot.inverse_dynamics(q, qd, qdd, wrench)
        np.testing.assert_allclose(any_robot.forward_dynamics(q, qd, tau, wrench), qdd, atol=1e-8)


def test_wrench_on_tool_acts_as_virtual_work_through_pose_finite_differences(any_robot, rng):
    # A static wrench F on the tool must be balanced by tau = G - (dp/dq)^T F, where dp/dq is
    # found from finite differences of the pose alone (no Jacobian code involved).
    h = 1e-6
    for q in random_poses(any_robot, rng, 5):
        wrench = rng.uniform(-20, 20, 6)
        work = np.zeros(any_robot.n)
        for i in range(any_robot.n):
            dq = np.zeros(any_robot.n)
            dq[i] = h
            plus, minus = any_robot.pose(q + dq), any_robot.pose(q - dq)
            dp = (plus[:3, 3] - minus[:3, 3]) / (2 * h)
            dtheta = _rotation_log(plus[:3, :3] @ minus[:3, :3].T) / (2 * h)
            work[i] = wrench[:3] @ dp + wrench[3:] @ dtheta
        zero = np.zeros(any_robot.n)
        tau = any_robot.inverse_dynamics(q, zero, zero, wrench)
        np.testing.assert_allclose(tau, any_robot.gravity(q) - work, atol=1e-6)
        qdd = any_robot.forward_dynamics(q, zero, any_robot.gravity(q) - work, wrench)
        # the finite-difference torque error (~1e-9 N m) is divided by the small wrist inertia
        np.testing.assert_allclose(qdd, zero, atol=1e-4)


def test_state_gives_the_same_numbers_as_the_single_queries(any_robot, rng):
    for q in random_poses(any_robot, rng, 5):
        qd = rng.uniform(-2, 2, any_robot.n)
        s = any_robot.state(q, qd)
        assert_close(s.pose, any_robot.pose(q), what="pose")
        assert_close(s.jacobian, any_robot.jacobian(q), what="J")
        assert_close(s.jacobian_dot_qdot, any_robot.jacobian_dot_qdot(q, qd), what="Jdot qd")
        assert_close(s.inertia, any_robot.inertia(q), what="M")
        assert_close(s.coriolis, any_robot.coriolis(q, qd), rel=1e-10, what="H")
        assert_close(s.gravity, any_robot.gravity(q), what="G")
        assert_close(s.cartesian_inertia, any_robot.cartesian_inertia(q), rel=1e-10, what="Mx")


def test_cartesian_inertia_is_symmetric_positive_definite_and_inverts_operational_mobility():
    robot = puma560()
    q = np.array([0.1, 0.7, -2.9, 0.3, 0.8, 0.2])
    mx = robot.cartesian_inertia(q)
    np.testing.assert_array_equal(mx, mx.T)
    assert np.all(np.linalg.eigvalsh(mx) > 0)
    jac, m = robot.jacobian(q), robot.inertia(q)
    np.testing.assert_allclose(mx @ (jac @ np.linalg.solve(m, jac.T)), np.eye(6), atol=1e-9)


def test_cartesian_inertia_raises_singularity_error_below_the_threshold_and_not_above():
    q = np.array([0.0, 0.785, -3.14, 0.0, 1e-3, 0.0])  # the wrist is almost straight
    sigma_all = np.linalg.svd(puma560().jacobian(q), compute_uv=False)
    sigma = 1.0 / np.sqrt(np.sum(sigma_all**-2.0))  # the documented measure
    assert sigma == pytest.approx(singularity_measure(puma560().jacobian(q)))
    assert sigma <= sigma_all[-1] <= np.sqrt(6) * sigma
    above = puma560(singular_value_threshold=0.5 * sigma)
    mx = above.cartesian_inertia(q)
    assert np.all(np.isfinite(mx))
    below = puma560(singular_value_threshold=2.0 * sigma)
    with pytest.raises(SingularityError, match="singular") as info:
        below.cartesian_inertia(q)
    assert info.value.measure == pytest.approx(sigma, rel=1e-6)
    np.testing.assert_array_equal(info.value.q, q)
    with pytest.raises(SingularityError):
        puma560().cartesian_inertia(np.array([0.0, 0.785, -3.14, 0.0, 0.0, 0.0]))


def test_singularity_error_is_an_arithmetic_error():
    assert issubclass(SingularityError, ArithmeticError)


def test_from_urdf_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        Robot.from_urdf(tmp_path / "nope.urdf", "tool0")


def test_from_urdf_unparsable_file_is_a_model_error(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ModelError, match="cannot build"):
        Robot.from_urdf(bad, "a")


def test_unknown_tool_frame_is_a_model_error_that_lists_the_frames():
    with pytest.raises(ModelError, match=r"no frame 'hand'.*tool0"):
        Robot.from_urdf(DATA / "arm6.urdf", "hand")


def test_tool_that_is_not_a_rigid_transform_is_refused():
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ConfigError, match="rotation"):
        puma560(tool=bad)
    with pytest.raises(ConfigError, match="4x4"):
        puma560(tool=np.eye(3))


def test_wrong_shape_of_joint_vector_is_a_config_error_naming_the_argument():
    with pytest.raises(ConfigError, match=r"q must have shape \(6,\)"):
        puma560().pose(np.zeros(5))
    with pytest.raises(ValueError, match="wrench"):
        puma560().forward_dynamics(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(3))


@pytest.mark.parametrize("threshold", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_singular_value_threshold_is_refused(threshold):
    with pytest.raises(ConfigError, match="singular_value_threshold"):
        puma560(singular_value_threshold=threshold)


def test_state_is_computed_once_per_sample_and_again_when_the_state_changes():
    robot = puma560()
    q, qd = np.array([0.1, 0.8, -3.0, 0.2, 0.7, 0.3]), np.full(6, 0.2)
    first = robot.state(q, qd)
    assert robot.state(q.copy(), qd.copy()) is first  # the servo reuses the controller's
    q2 = q.copy()
    q2[0] += 1e-12
    second = robot.state(q2, qd)
    assert second is not first
    np.testing.assert_array_equal(second.q, q2)
    q[0] = 9.0  # mutating the caller's array does not change the stored state
    np.testing.assert_array_equal(first.q[0], 0.1)


def test_a_state_s_dynamics_are_those_of_its_own_pose_when_asked_after_the_robot_moved_on(
    any_robot, rng
):
    # M, H, G are computed on first use: by then the robot has made other states
    poses = random_poses(any_robot, rng, 4)
    speeds = rng.uniform(-2, 2, (4, any_robot.n))
    states = [any_robot.state(q, qd) for q, qd in zip(poses, speeds, strict=True)]
    reference = [  # one full dynamics pass each, on a data of its own
        _all_terms(any_robot, q, qd) for q, qd in zip(poses, speeds, strict=True)
    ]
    for state, (m, nle, g) in zip(reversed(states), reversed(reference), strict=True):
        qdd = rng.uniform(-3, 3, any_robot.n)
        assert_close(state.inverse_dynamics(qdd), m @ qdd + nle, rel=1e-12, what="RNEA")
        assert_close(state.inertia, m, rel=1e-12, what="M")
        assert_close(state.gravity, g, rel=1e-12, what="G")
        assert_close(state.coriolis, nle - g, rel=1e-10, what="H")
        assert_close(state.nonlinear, nle, rel=1e-12, what="H + G")
        for array in (state.inertia, state.gravity, state.coriolis, state.nonlinear):
            assert not array.flags.writeable  # shared by the sample's callers


def _all_terms(robot, q, qd):
    data = robot.model.createData()
    pin.computeAllTerms(robot.model, data, q, qd)
    return data.M.copy(), data.nle.copy(), data.g.copy()


def test_state_velocity_is_the_tool_twist(any_robot, rng):
    for q in random_poses(any_robot, rng, 5):
        qd = rng.uniform(-2, 2, any_robot.n)
        s = any_robot.state(q, qd)
        assert_close(s.velocity, any_robot.jacobian(q) @ qd, rel=1e-12, what="J qd")
        np.testing.assert_allclose(s.jacobian_inverse @ s.jacobian, np.eye(6), atol=1e-9)
        assert_close(
            s.cartesian_inertia_diagonal,
            np.diag(any_robot.cartesian_inertia(q)),
            rel=1e-10,
            what="diag Mx",
        )


def test_unchecked_forward_dynamics_with_a_tool_force_equals_the_checked_one(any_robot, rng):
    for q in random_poses(any_robot, rng, 5):
        qd = rng.uniform(-2, 2, any_robot.n)
        tau = rng.uniform(-5, 5, any_robot.n)
        force = rng.uniform(-10, 10, 3)
        wrench = np.concatenate((force, np.zeros(3)))
        np.testing.assert_allclose(
            any_robot.forward_dynamics_unchecked(q, qd, tau, force),
            any_robot.forward_dynamics(q, qd, tau, wrench),
            atol=1e-10,
        )
        np.testing.assert_allclose(
            any_robot.forward_dynamics_unchecked(q, qd, tau, None),
            any_robot.forward_dynamics(q, qd, tau),
            atol=1e-12,
        )


def test_the_shared_sample_state_is_read_only():
    robot = puma560()
    s = robot.state(np.array([0.1, 0.7, -2.9, 0.3, 0.8, 0.2]), np.zeros(6))
    for name in (
        "q",
        "qd",
        "pose",
        "jacobian",
        "jacobian_dot_qdot",
        "inertia",
        "coriolis",
        "gravity",
        "velocity",
    ):
        with pytest.raises(ValueError, match="read-only"):
            getattr(s, name)[0] = 1.0


def test_the_plain_float_rotations_equal_numpy_s_formulas():
    import math

    from cmffc.model.spatial import axis_rotation, cross3, minimal_rotation

    rng = np.random.default_rng(11)
    for _ in range(200):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(cross3(a, b), np.cross(a, b), rtol=1e-12, atol=1e-15)
        axis = a / np.linalg.norm(a)
        angle = float(rng.uniform(-math.pi, math.pi))
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rodrigues = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
        np.testing.assert_allclose(axis_rotation(axis, angle), rodrigues, atol=1e-14)
        u, v = axis, b / np.linalg.norm(b)
        turn = minimal_rotation(u, v)
        np.testing.assert_allclose(turn @ u, v, atol=1e-12)
        np.testing.assert_allclose(turn @ turn.T, np.eye(3), atol=1e-12)

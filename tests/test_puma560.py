"""The PUMA560 model against roboticstoolbox-python, the paper's toolbox."""

from __future__ import annotations

import numpy as np
import pytest

from cmffc.model.robots import puma560
from cmffc.model.robots.puma560 import QN
from conftest import random_poses

TOL = 1e-9
N_POSES = 40


@pytest.fixture(scope="module")
def robot():
    return puma560()


@pytest.fixture(scope="module")
def robot_friction():
    return puma560(friction=True)


@pytest.fixture(scope="module")
def rtb_nofriction(rtb_puma):
    return rtb_puma.nofriction(True, True)


@pytest.fixture(scope="module")
def states(robot, rng):
    q = random_poses(robot, rng, N_POSES)
    qd = rng.uniform(-2.0, 2.0, q.shape)
    return list(zip(q, qd, strict=True))


def test_nominal_pose_is_the_toolbox_qn(robot, rtb_puma):
    np.testing.assert_allclose(QN, rtb_puma.qn, atol=0)
    np.testing.assert_allclose(robot.pose(QN), rtb_puma.fkine(rtb_puma.qn).A, atol=TOL)


def test_joint_limits_are_the_toolbox_limits(robot, rtb_puma):
    np.testing.assert_allclose(robot.lower_limits, rtb_puma.qlim[0], atol=1e-12)
    np.testing.assert_allclose(robot.upper_limits, rtb_puma.qlim[1], atol=1e-12)


def test_pose_matches_toolbox_fkine(robot, rtb_puma, states):
    for q, _ in states:
        np.testing.assert_allclose(robot.pose(q), rtb_puma.fkine(q).A, atol=TOL)


def test_jacobian_matches_toolbox_jacob0(robot, rtb_puma, states):
    for q, _ in states:
        np.testing.assert_allclose(robot.jacobian(q), rtb_puma.jacob0(q), atol=TOL)


def test_jacobian_dot_qdot_matches_toolbox_jacob0_dot(robot, rtb_puma, states):
    for q, qd in states:
        expected = rtb_puma.jacob0_dot(q, qd) @ qd
        np.testing.assert_allclose(robot.jacobian_dot_qdot(q, qd), expected, atol=TOL)


def test_inertia_with_armature_matches_toolbox(robot, rtb_puma, states):
    for q, _ in states:
        np.testing.assert_allclose(robot.inertia(q), rtb_puma.inertia(q), atol=TOL)


def test_coriolis_vector_matches_toolbox_coriolis_matrix_times_qd(robot, rtb_puma, states):
    for q, qd in states[:15]:  # the toolbox's coriolis() is slow
        np.testing.assert_allclose(robot.coriolis(q, qd), rtb_puma.coriolis(q, qd) @ qd, atol=TOL)


def test_gravity_matches_toolbox_gravload(robot, rtb_puma, states):
    for q, _ in states:
        np.testing.assert_allclose(robot.gravity(q), rtb_puma.gravload(q), atol=TOL)


def test_cartesian_inertia_matches_toolbox_pieces(robot, rtb_puma, states):
    checked = 0
    for q, _ in states:
        jac = rtb_puma.jacob0(q)
        if np.linalg.svd(jac, compute_uv=False)[-1] < 1e-2:
            continue
        j_inv = np.linalg.inv(jac)
        expected = rtb_puma.inertia_x(q, Ji=j_inv)
        np.testing.assert_allclose(robot.cartesian_inertia(q), expected, rtol=1e-6, atol=1e-6)
        checked += 1
    assert checked >= N_POSES // 2


def test_forward_dynamics_without_friction_matches_toolbox_accel(
    robot, rtb_nofriction, states, rng
):
    for q, qd in states:
        tau = rng.uniform(-20.0, 20.0, 6)
        np.testing.assert_allclose(
            robot.forward_dynamics(q, qd, tau), rtb_nofriction.accel(q, qd, tau), atol=1e-8
        )


def test_forward_dynamics_with_friction_matches_toolbox_accel(
    robot_friction, rtb_puma, states, rng
):
    for q, qd in states:
        tau = rng.uniform(-20.0, 20.0, 6)
        np.testing.assert_allclose(
            robot_friction.forward_dynamics(q, qd, tau), rtb_puma.accel(q, qd, tau), atol=1e-8
        )


@pytest.mark.parametrize("friction", [False, True])
def test_inverse_dynamics_matches_toolbox_rne(friction, rtb_puma, rtb_nofriction, states, rng):
    robot = puma560(friction=friction)
    reference = rtb_puma if friction else rtb_nofriction
    for q, qd in states:
        qdd = rng.uniform(-5.0, 5.0, 6)
        np.testing.assert_allclose(
            robot.inverse_dynamics(q, qd, qdd), reference.rne(q, qd, qdd), atol=TOL
        )


def test_a_state_s_servo_torques_match_toolbox_rne_even_with_friction_in_the_arm(
    robot_friction, rtb_nofriction, states, rng
):
    # what a computed-torque servo asks for: M q'' + H + G with armature, never friction
    for q, qd in states:
        qdd = rng.uniform(-5.0, 5.0, 6)
        state = robot_friction.state(q, qd)
        np.testing.assert_allclose(
            state.inverse_dynamics(qdd), rtb_nofriction.rne(q, qd, qdd), atol=TOL
        )


def test_friction_torque_matches_toolbox_friction(robot_friction, rtb_puma, states):
    for _, qd in states:
        np.testing.assert_allclose(
            robot_friction.friction_torque(qd), rtb_puma.friction(qd), atol=TOL
        )


def test_friction_is_off_by_default_and_changes_dynamics_when_on(robot, robot_friction):
    qd = np.full(6, 0.5)
    tau = np.zeros(6)
    assert robot.friction is None
    np.testing.assert_array_equal(robot.friction_torque(qd), np.zeros(6))
    assert not np.allclose(
        robot.forward_dynamics(QN, qd, tau), robot_friction.forward_dynamics(QN, qd, tau)
    )


def test_tool_transform_moves_the_tool_point_as_the_toolbox_tool(rtb_puma, states):
    tool = np.eye(4)
    tool[:3, 3] = (0.01, -0.02, 0.15)
    robot = puma560(tool=tool)
    import copy

    reference = copy.deepcopy(rtb_puma)
    reference.tool = tool
    for q, qd in states[:10]:
        np.testing.assert_allclose(robot.pose(q), reference.fkine(q).A, atol=TOL)
        np.testing.assert_allclose(robot.jacobian(q), reference.jacob0(q), atol=TOL)
        np.testing.assert_allclose(
            robot.jacobian_dot_qdot(q, qd), reference.jacob0_dot(q, qd) @ qd, atol=TOL
        )

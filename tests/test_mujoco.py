"""The MuJoCo plant (cmffc[mujoco]) against the Pinocchio model and plant."""

from __future__ import annotations

import numpy as np
import pytest

from cmffc.model.robots import named_robot, puma560
from cmffc.world.surfaces import Plane

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs cmffc[mujoco]")

from cmffc.sim.mujoco import MujocoModel, mjcf  # noqa: E402


def random_poses(robot, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lower, upper = robot.lower_limits, robot.upper_limits
    lower = np.where(np.isfinite(lower), lower, -np.pi)
    upper = np.where(np.isfinite(upper), upper, np.pi)
    return [lower + (upper - lower) * rng.random(robot.n) for _ in range(count)]


ARMS = {
    "puma560": puma560,
    "ur5": lambda: named_robot("ur5"),
    "panda": lambda: named_robot("panda"),
}


@pytest.mark.parametrize("name", sorted(ARMS))
def test_inertia_gravity_and_tool_pose_equal_pinocchio_s_at_20_random_poses(name):
    robot = ARMS[name]()
    model = MujocoModel(robot)
    for q in random_poses(robot, 20, seed=1):
        m_pin, m_mj = robot.inertia(q), model.inertia(q)
        scale = np.abs(m_pin).max()
        np.testing.assert_allclose(m_mj, m_pin, rtol=0, atol=1e-9 * scale)
        g_pin, g_mj = robot.gravity(q), model.gravity(q)
        np.testing.assert_allclose(g_mj, g_pin, rtol=0, atol=1e-9 * max(np.abs(g_pin).max(), 1.0))
        np.testing.assert_allclose(model.tool_pose(q), robot.pose(q), atol=1e-12)


def test_the_puma560_s_two_links_are_repaired_exactly_not_balanced():
    text = mjcf(puma560())
    assert 'balanceinertia="false"' in text
    assert "<fixed " in text  # link 3's excess about its axis rides on a tendon
    # link 1 keeps only its inertia about the fixed axis; the mass put on the axis is tiny
    model = MujocoModel(puma560())
    assert model.model.body_mass[1] == pytest.approx(1e-6)


def test_numbers_are_written_at_full_precision():
    robot = puma560()
    text = mjcf(robot)
    mass = float(robot.model.inertias[2].mass)
    com = np.array(robot.model.inertias[2].lever)
    assert repr(float(com[0])) in text
    assert repr(mass) in text


# ------------------------------------------------------------------ the plant
def hold_force(robot, plane, q0, force, seconds, *, slide_speed=0.0, substeps=10):
    """A Cartesian impedance that pushes ``force`` [N] into ``plane`` and slides along x.

    Joint torques straight to the MuJoCo plant (no servo): the normal axis has no
    stiffness, so at rest the contact carries exactly the pushed force.
    """
    from cmffc.control.types import Command
    from cmffc.model.spatial import cartesian_error
    from cmffc.sim.mujoco import MujocoArm

    dt, start, n = 1e-3, robot.pose(q0), plane.normal
    arm = MujocoArm(robot, plane, q0, dt, None, 1, substeps)
    kp = np.array([2000.0, 2000.0, 0.0, 200.0, 200.0, 200.0])
    kd = np.array([200.0, 200.0, 200.0, 20.0, 20.0, 20.0])
    log = []
    for k in range(round(seconds / dt)):
        t = k * dt
        m = arm.measure()
        state = robot.state(m.q, m.qd)
        moving = t > 0.5 and slide_speed > 0
        target = start[:3, 3] + np.array([slide_speed * max(0.0, t - 0.5), 0.0, 0.0])
        velocity = np.array([slide_speed if moving else 0.0, 0, 0, 0, 0, 0])
        wrench = kp * cartesian_error(target, start[:3, :3], m.pose)
        wrench += kd * (velocity - state.velocity)
        wrench[:3] -= force * n
        tau = robot.gravity(m.q) + state.jacobian.T @ wrench
        command = Command("force", np.zeros(6), np.zeros(6), np.zeros(3), None, None, tau)
        arm.hold(command, t)
        log.append((m.wrench.copy(), plane.penetration(m.pose[:3, 3])))
    return log


@pytest.mark.parametrize("stiffness", [1e3, 1e4, 1e5, 1e6])
def test_a_force_held_on_the_part_sinks_it_by_f_over_km(stiffness):
    from cmffc.model.robots.puma560 import QN

    robot, q0 = puma560(), np.array(QN)
    plane = Plane(robot.pose(q0)[:3, 3], [0.0, 0.0, 1.0], stiffness, 50.0)
    log = hold_force(robot, plane, q0, 10.0, 3.0 if stiffness < 5e3 else 1.0)
    wrench, depth = log[-1]
    assert wrench[2] == pytest.approx(10.0, rel=1e-3)  # at rest: what is pushed
    assert depth == pytest.approx(wrench[2] / stiffness, rel=0.01)
    quiet = np.array([w[2] for w, _ in log[-100:]])
    assert quiet.std() < 1e-3 * 10.0


def test_a_sliding_tool_meets_coulomb_s_friction_with_a_steady_normal_force():
    from cmffc.model.robots.puma560 import QN

    robot, q0 = puma560(), np.array(QN)
    plane = Plane(robot.pose(q0)[:3, 3], [0.0, 0.0, 1.0], 1e4, 100.0, friction=0.3)
    log = hold_force(robot, plane, q0, 10.0, 2.0, slide_speed=0.05)
    sliding = np.array([w for w, _ in log[1000:]])
    normal, along = sliding[:, 2], sliding[:, 0]
    assert normal.std() < 0.01 * 10.0  # (with MuJoCo's default friction rows: ±6 N)
    np.testing.assert_allclose(-along, 0.3 * normal, rtol=0.01)


@pytest.mark.parametrize("force", [5.0, 30.0])  # within the 1-mm layer, and through it
def test_a_layered_part_gives_as_its_layers_say(force):
    from cmffc.model.robots.puma560 import QN

    robot, q0 = puma560(), np.array(QN)
    layered = Plane(robot.pose(q0)[:3, 3], [0, 0, 1.0], 1e4, 50.0, 1e-3, 1e6, 500.0)
    log = hold_force(robot, layered, q0, force, 1.5)
    wrench, depth = log[-1]
    assert wrench[2] == pytest.approx(force, rel=1e-3)
    assert depth == pytest.approx(layered.depth_for(wrench[2]), rel=0.01)
    assert (depth > 1e-3) == (force > 10.0)


# ------------------------------------------------------------------ scenarios on MuJoCo
def run_on(name: str, plant: str, **changes):
    from cmffc.scenario import build, cases

    built = build(cases.scenario(name).replace({"simulation.plant": plant, **changes}))
    return built, built.run()


def test_cmffc_critical_on_mujoco_matches_the_pinocchio_plant():
    _, ours = run_on("cmffc-critical", "pinocchio")
    built, theirs = run_on("cmffc-critical", "mujoco")
    f, g = ours.contact_force, theirs.contact_force
    assert g[-1] == pytest.approx(f[-1], rel=0.01)
    assert theirs.summary().contact_losses == 0
    assert g.max() == pytest.approx(f.max(), rel=0.10)
    # at rest the force over the penetration (the logged tool position) is Km
    depth = np.array([built.plane.penetration(p) for p in theirs.position[-20:]])
    assert np.mean(g[-20:]) / np.mean(depth) == pytest.approx(built.plane.stiffness, rel=0.01)


CYLINDER = {"object.shape": "cylinder", "object.axis": [1.0, 1.0, 0.0]}


@pytest.mark.parametrize(
    ("job", "changes"),
    [
        ("polish-sphere-ur5", {}),
        ("polish-plane-ur5", {}),
        ("polish-sphere-panda", {}),
        ("polish-sphere-ur5", CYLINDER),  # along a helix on a cylinder's side
    ],
    ids=["sphere-ur5", "plane-ur5", "sphere-panda", "cylinder-ur5"],
)
def test_the_polishing_jobs_on_mujoco_meet_the_polishing_targets(job, changes):
    built, result = run_on(job, "mujoco", **changes)
    s = built.path_summary(result)
    assert s.force_rms_error <= 0.03 * result.desired_force
    assert s.contact_losses == 0
    assert s.path_error_rms <= 1e-3
    assert s.tool_angle_error_max_deg <= 2.0


@pytest.mark.slow  # the slower tier, 9 s; the three polishing jobs on MuJoCo stay fast
def test_a_scanned_part_runs_on_mujoco_as_an_hfield_and_ends_at_the_same_force():
    from pathlib import Path

    from cmffc.scenario import build, load

    spec, folder = load(
        Path(__file__).parents[1] / "examples" / "heightfield" / "polish-heightfield-ur5.toml"
    )
    finals = []
    for plant in ("pinocchio", "mujoco"):
        built = build(spec.replace({"simulation.plant": plant}), folder)
        assert ("<hfield " in built_xml(built)) == (plant == "mujoco")
        finals.append(built.run().contact_force[-1])
    # the stroke itself is not held to the polishing targets on MuJoCo's hfield: the
    # contact spikes where the tool crosses the triangles' edges (docs/plants.md)
    assert finals[1] == pytest.approx(finals[0], rel=0.01)


def built_xml(built) -> str:
    if built.settings.plant != "mujoco":
        return ""
    return mjcf(built.robot, built.plane, timestep=1e-4)

"""Checks a scenario's schema cannot make: a reachable approach, a run that can be integrated."""

from __future__ import annotations

import numpy as np

from cmffc.analysis.stability import AxisLoop, effective_mass, rkg_substeps_needed, stable
from cmffc.control.damping import critical_damping
from cmffc.control.references import Approach414
from cmffc.exceptions import ConfigError, SingularityError
from cmffc.model.robot import Robot
from cmffc.scenario.schema import Scenario
from cmffc.scenario.shapes import MeshSpec
from cmffc.sim.loop import Settings
from cmffc.sim.servo import servo_gains
from cmffc.world.surfaces import Surface

__all__ = ["MAX_FORCE_AXIS_ANGLE_DEG", "check_force_axes", "check_numerics", "check_reachable"]

#: Largest angle [deg] between the object's normal and the force axes' span that is allowed.
MAX_FORCE_AXIS_ANGLE_DEG = 1.0


def check_force_axes(scenario: Scenario, normal: np.ndarray) -> None:
    """The force axes must contain the object's normal, or the force is not regulated.

    Force control acts along the chosen base axes; a normal outside their span leaves
    part of the contact force under compliance control, and the force ends below Fd
    (a plane tilted 45° with ``force_axes = [2]`` ends 37 % short).

    Raises:
        ConfigError: the normal is more than `MAX_FORCE_AXIS_ANGLE_DEG` off the span
            of the translational force axes.
    """
    axes = [a for a in scenario.controller.force_axes if a < 3]
    inside = float(np.linalg.norm(normal[axes])) if axes else 0.0
    angle = float(np.degrees(np.arccos(min(1.0, inside))))
    if angle > MAX_FORCE_AXIS_ANGLE_DEG:
        names = ["x", "y", "z"]
        wanted = sorted({*axes, *(i for i in range(3) if abs(normal[i]) > 1e-9)})
        raise ConfigError(
            f"the object's normal {np.round(normal, 3).tolist()} is {angle:.1f} deg off the "
            f"force axes {scenario.controller.force_axes} (controller.force_axes): force "
            "control acts along base axes only, so the force would end below "
            f"desired_force; use force_axes = {wanted} "
            f"(base {', '.join(names[i] for i in wanted)}) or align object.direction"
        )


def check_reachable(
    robot: Robot,
    q0: np.ndarray,
    approach: Approach414,
    scenario: Scenario,
    depth: float,
    distance: float | None = None,
) -> None:
    """The approach must touch the object in time, along a path the arm can follow.

    Args:
        robot: the arm.
        q0: start joint angles [rad].
        approach: the approach motion.
        scenario: for the key names and the run's duration.
        depth: how far past the surface the path is followed [m].
        distance: the gap from the start to the surface along the approach [m]; None:
            ``object.distance`` (a mesh part has none: give the first hit's).

    Raises:
        ConfigError: contact after the end of the run, a singular pose or a joint limit on
            the way.
    """
    obj, sim = scenario.object, scenario.simulation
    if distance is None:
        if isinstance(obj, MeshSpec):
            raise ConfigError("check_reachable: a mesh part has no object.distance; give distance")
        distance = obj.distance
    place = "object.position" if isinstance(obj, MeshSpec) else "object.distance"
    contact_time = approach.time_to_travel(distance)
    if contact_time >= sim.duration:
        raise ConfigError(
            f"the approach reaches the object ({place}: {distance:.4g} m away) at "
            f"t = {contact_time:.2f} s, after the end of the run (simulation.duration = "
            f"{sim.duration} s): lengthen the run, speed up or move the object closer"
        )
    q = q0.copy()
    lo, hi = robot.lower_limits, robot.upper_limits
    for travel in np.linspace(0.0, distance + depth, 50):
        target = approach.start + travel * approach.direction
        for _ in range(3):  # Newton steps of closed-loop inverse kinematics
            try:
                q = robot.ik_step(q, target, approach.rotation)
            except SingularityError as e:
                raise ConfigError(
                    f"the approach path meets a singular pose {travel * 1000:.1f} mm from the "
                    f"start (measure {e.measure:.2g}): choose another robot.q0_deg or direction"
                ) from e
        if np.any(q < lo) or np.any(q > hi):
            joint = int(np.flatnonzero((q < lo) | (q > hi))[0]) + 1
            raise ConfigError(
                f"the approach path leaves joint {joint}'s limits {travel * 1000:.1f} mm from "
                f"the start: choose another robot.q0_deg, object.direction or {place}"
            )


def _axis_value(value: float | list[float], axis: int) -> float:
    return float(value[axis] if isinstance(value, list) else value)


def _loops(
    scenario: Scenario, robot: Robot, q0: np.ndarray, plane: Surface, settings: Settings
) -> list[tuple[AxisLoop, str]]:
    """The loops along the object's normal, each with the keys that change it."""
    state = robot.state(q0, np.zeros(robot.n))
    mass = effective_mass(state.jacobian, state.inertia, plane.normal)
    c = scenario.controller
    if scenario.servo is not None:
        km, bm = plane.hardest[0] / mass, plane.hardest[1] / mass
        kp, kv = servo_gains(scenario.servo.bandwidth)
        period = settings.dt / settings.servo_substeps
        keys = "servo.bandwidth, simulation.servo_substeps"
        return [
            (AxisLoop("the servo in free space", kp, kv, 0.0, 0.0, period), keys),
            (
                AxisLoop("the servo in contact", kp, kv, km, bm, period),
                keys + ", object.stiffness, object.damping",
            ),
        ]
    # HCC acts through J^T on all six axes: the held gains couple through Mx^-1
    mobility = np.linalg.inv(state.cartesian_inertia)
    kd, bd, kf = (
        np.broadcast_to(np.asarray(v, dtype=float), (6,)).copy()
        for v in (c.stiffness, c.damping, c.force_gain)
    )
    force = np.zeros(6, dtype=bool)
    force[c.force_axes] = True
    bd_force = bd.copy()
    if c.damping_policy == "critical":
        mx = state.cartesian_inertia_diagonal
        for i in c.force_axes:
            tilde = critical_damping(
                float(mx[i]),
                float(kd[i]),
                plane.hardest[0],
                plane.hardest[1],
                float(kf[i]),
                0.0,
                law="hcc",
            )
            bd_force[i] = max(c.damping_floor, float(tilde))
    spring = np.zeros((6, 6))
    spring[:3, :3] = np.outer(plane.normal, plane.normal)
    # force mode (S = 0 on the force axes): held wrench -Bd v + (S Kd) e + (Kf - 1) F
    feedthrough = np.diag(np.where(force, kf - 1.0, 0.0)) @ spring
    held_x = mobility @ (np.diag(np.where(force, 0.0, kd)) + feedthrough * plane.hardest[0])
    held_v = mobility @ (np.diag(bd_force) + feedthrough * plane.hardest[1])
    keys = "controller.stiffness, controller.damping, controller.force_gain, simulation.dt"
    return [
        (
            AxisLoop(
                "the HCC loop in free space",
                mobility @ np.diag(kd),
                mobility @ np.diag(bd),
                0.0 * mobility,
                0.0 * mobility,
                settings.dt,
            ),
            keys,
        ),
        (
            AxisLoop(
                "the HCC force loop in contact",
                held_x,
                held_v,
                mobility @ spring * plane.hardest[0],
                mobility @ spring * plane.hardest[1],
                settings.dt,
            ),
            keys + ", object.stiffness, object.damping",
        ),
    ]


def check_numerics(
    scenario: Scenario, robot: Robot, q0: np.ndarray, plane: Surface, settings: Settings
) -> str:
    """Refuse a run that would blow up for numerical reasons; return the likely physical cause.

    See `cmffc.analysis.stability`. A loop whose exact solution is stable but whose
    Runge–Kutta–Gill integration is not is refused with the ``integration_substeps`` that
    would resolve it; a servo unstable in free space at its own rate is refused too. A
    loop that is unstable in itself (sampled physics) is returned as the likely cause,
    for the message of a run that diverges.

    Raises:
        ConfigError: the integration step or the servo rate cannot resolve the loops.
    """
    hints = []
    substeps = settings.integration_substeps
    for loop, keys in _loops(scenario, robot, q0, plane, settings):
        exact = loop.exact_radius()
        if stable(exact) and not stable(loop.integrated_radius(substeps)):
            needed = rkg_substeps_needed(loop)
            h = loop.period / substeps
            rate = loop.fastest_rate
            raise ConfigError(
                f"simulation.integration_substeps = {substeps} cannot resolve {loop.name}: its "
                f"fastest rate is {rate:.3g} 1/s against a Runge-Kutta-Gill step of "
                f"{h * 1e3:.3g} ms (rate x step = {rate * h:.3g}, stable below about 2.8); "
                + (
                    f"raise simulation.integration_substeps to at least {needed}"
                    if needed is not None
                    else "no practical step resolves it"
                )
                + f", or change {keys}"
            )
        if not stable(exact):
            if loop.name == "the servo in free space" and scenario.servo is not None:
                raise ConfigError(
                    f"{loop.name} is unstable at its own rate (spectral radius {exact:.3g} per "
                    f"{loop.period * 1e3:.3g} ms period; servo.bandwidth x period = "
                    f"{scenario.servo.bandwidth * loop.period:.3g}): lower servo.bandwidth or "
                    "raise simulation.servo_substeps"
                )
            hints.append(
                f"{loop.name} is unstable at its sample rate (spectral radius "
                f"{exact:.4g} per {loop.period * 1e3:.3g} ms); change {keys}"
            )
    return "; ".join(hints) or (
        "no sampled loop along the normal is unstable by the linear check; a stiff or fast "
        "contact may still need more simulation.integration_substeps"
    )

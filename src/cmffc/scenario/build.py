"""A validated scenario → the robot, object, controller, servo and timing of a run."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.analysis.metrics import PathSummary, SegmentSummary, summarise_job, summarise_path
from cmffc.control.cmffc import CartesianCmffc, JointCmffc
from cmffc.control.damping import DampingPolicy
from cmffc.control.hcc import Hcc
from cmffc.control.input_stage import Compensation
from cmffc.control.references import Approach414
from cmffc.control.safety import Guard, Limits
from cmffc.control.supervisor import JobSupervisor, Supervisor
from cmffc.control.types import Controller, Sample, TargetTaking
from cmffc.exceptions import ConfigError, SimulationDiverged
from cmffc.model.robot import Robot
from cmffc.model.robots import load_robot
from cmffc.model.robots.named import ARMS
from cmffc.model.spatial import abc_to_rotation
from cmffc.scenario.checks import check_force_axes, check_numerics, check_reachable
from cmffc.scenario.objects import approach_distance, job_of, path_of, task_rotation, workpiece
from cmffc.scenario.policies import (
    IMPACT_MARGIN,
    FirstImpact,
    adaptive_policy,
    critical_policy,
    first_impact,
    tuned_design,
    with_design,
)
from cmffc.scenario.schema import RobotSpec, SafetySpec, Scenario, ServoSpec, load
from cmffc.sim.loop import Settings, simulate
from cmffc.sim.plant import Servo
from cmffc.sim.results import SimulationResult
from cmffc.sim.sensing import SensorPipeline
from cmffc.sim.servo import make_servo
from cmffc.world.sensor import Mount, SimulatedSensor, ToolLoad
from cmffc.world.surfaces import Surface

__all__ = ["Built", "build", "cartesian_controller", "robot_of", "run", "sensor_mount"]


@dataclass
class Built:
    """A scenario turned into the objects of a run.

    Attributes:
        scenario: the scenario as it was given.
        robot: the arm.
        plane: the workpiece (any `Surface`).
        controller: what runs each sample: the safety guard around the controller, or
            the controller itself.
        servo: the robot's position servo (None for a torque controller).
        settings: the timing.
        q0: the start pose [rad].
        approach: the approach motion.
        supervisor: the controller's supervisor (modes, desired pose, path).
        guard: the safety guard (None if disabled or for a controller without one).
        resolved: the scenario the controller was built from: ``scenario`` itself, or
            with the tuned policy's gains written in.
        target_sink: what takes a runtime target (a planner's stream): the guard of a
            Cartesian CMFFC controller (its commands stay guarded), or the controller
            itself when unguarded; None for a controller that takes none.
        folder: where the scenario's relative paths resolve.
        divergence_hint: what a divergence of this run would most likely come from
            (see `cmffc.analysis.stability`).
        sensor: the F/T sensor and the controller's input stage (None: the true wrench).
    """

    scenario: Scenario
    robot: Robot
    plane: Surface
    controller: Controller
    servo: Servo | None
    settings: Settings
    q0: np.ndarray
    approach: Approach414
    supervisor: Supervisor
    guard: Guard | None
    resolved: Scenario
    target_sink: TargetTaking | None
    folder: Path
    divergence_hint: str = ""
    sensor: SensorPipeline | None = None

    def first_impact(self) -> FirstImpact | None:
        """The approach's first impact on the stiffest object to expect (None: no CMFFC).

        Its `FirstImpact.warning()` is what to say before a run when the impact exceeds
        the guard's force limit.
        """
        if self.resolved.controller.type != "cmffc":
            return None
        return first_impact(self.resolved, self.robot, self.q0, self.approach)

    def reduced_controller(self, inertia: Callable[[Sample], np.ndarray]) -> Controller:
        """A fresh copy of the run's Cartesian controller whose policy reads Mx from ``inertia``.

        For the reduced-order run of `cmffc.analysis.contact.predict()`.
        """
        return cartesian_controller(
            self.resolved, self.robot, self.approach, self.plane, inertia, self.folder
        )

    def path_summary(self, result: SimulationResult) -> PathSummary:
        """The stroke's metrics of a run of this scenario (`summarise_path()`).

        For a planned job, the worst segment's (`job_summary()`): the largest force RMS
        error, force error, path error and tool angle, and the contact losses within the
        segments summed.

        Raises:
            ConfigError: the scenario has no ``[path]``, or the stroke never started.
        """
        path, spec = self.supervisor.path, self.scenario.path
        if isinstance(self.supervisor, JobSupervisor) and spec is not None:
            segments = self.job_summary(result)
            worst = max(segments, key=lambda s: s.path.force_rms_error).path
            return PathSummary(
                worst.force_rms_error,
                max(s.path.force_max_error for s in segments),
                sum(s.contact_losses for s in segments),
                max(s.path.path_error_rms for s in segments),
                max(s.path.tool_angle_error_max_deg for s in segments),
                sum(s.path.samples for s in segments),
            )
        if path is None or spec is None:
            raise ConfigError("summarise_path: the scenario has no [path]")
        start = self.supervisor.path_start
        return summarise_path(result, path, start, self.plane, self.robot, spec.tilt)

    def job_summary(self, result: SimulationResult) -> list[SegmentSummary]:
        """Each segment's metrics of a planned job's run (`summarise_job()`).

        Raises:
            ConfigError: the scenario's path is not a planned job, or no segment started.
        """
        sup, spec = self.supervisor, self.scenario.path
        if not isinstance(sup, JobSupervisor) or spec is None:
            raise ConfigError("job_summary: the scenario's path is not planned on a mesh part")
        return summarise_job(result, sup.windows, sup.contacts, self.plane, self.robot, spec.tilt)

    def run(self) -> SimulationResult:
        """Simulate the scenario.

        Raises:
            SimulationDiverged: the state became non-finite or impossibly fast; the message
                names the time and the likely cause.
        """
        try:
            result = simulate(
                self.robot,
                self.plane,
                self.controller,
                self.q0,
                servo=self.servo,
                settings=self.settings,
                name=self.scenario.name or "scenario",
                sensor=self.sensor,
            )
        except SimulationDiverged as e:
            raise SimulationDiverged(e.t, e.speed, self.divergence_hint) from e
        if self.scenario.controller.task_frame == "object":
            # damping and selection are per task axis (z: the normal, into the object)
            result.meta["frame"] = "task"
        return result


def robot_of(spec: RobotSpec, folder: Path) -> Robot:
    """The arm of ``[robot]`` (model files relative to ``folder``).

    Raises:
        ConfigError: naming robot.model, when it cannot be loaded.
    """
    try:
        return load_robot(
            spec.model,
            tool_frame=spec.tool_frame,
            locked_joints=spec.locked_joints,
            friction=spec.friction,
            folder=folder,
        )
    except ConfigError as e:
        raise ConfigError(f"robot.model = {spec.model!r}: {e}") from e


def start_pose(spec: RobotSpec, robot: Robot) -> np.ndarray:
    """The scenario's start pose [rad]: ``robot.q0_deg``, or a named arm's own.

    Raises:
        ConfigError: no start pose, one of the wrong length, or one outside the limits.
    """
    degrees = spec.q0_deg
    if degrees is None:
        if spec.model not in ARMS:
            raise ConfigError("robot.q0_deg is required (only a named arm has a start pose)")
        degrees = list(ARMS[spec.model].start_deg)
    if len(degrees) != robot.n:
        raise ConfigError(f"robot.q0_deg has {len(degrees)} angles for a {robot.n}-joint arm")
    q0 = np.radians(degrees)
    lo, hi = robot.lower_limits, robot.upper_limits
    for i in np.flatnonzero((q0 < lo) | (q0 > hi)):
        raise ConfigError(
            f"robot.q0_deg[{i}] = {degrees[i]} deg is outside joint {i + 1}'s limits "
            f"[{np.degrees(lo[i]):.1f}, {np.degrees(hi[i]):.1f}] deg"
        )
    return q0


#: The first impact lasts at most this many servo time constants (1/ω) or samples.
IMPACT_TIME_CONSTANTS = 5


def _limits(scenario: Scenario, impact: FirstImpact | None = None) -> Limits | None:
    """The guard's limits of ``[safety]`` (None: no guard).

    With ``impact`` (the approach's first impact on the stiffest object to expect), the
    guard does not back the tool off up to `IMPACT_MARGIN` times its bound during the
    impact, which lasts at most 5 servo time constants or 5 samples
    (`cmffc.control.safety`).
    """
    spec = scenario.safety or SafetySpec()
    if not spec.enabled:
        return None
    c, dt = scenario.controller, scenario.simulation.dt
    limit = spec.force_limit or 10.0 * c.desired_force
    hold, window = 0.0, 0.0
    if impact is not None and IMPACT_MARGIN * impact.bound > limit:
        hold = min(IMPACT_MARGIN * impact.bound, 0.999 * spec.max_force_reading)
        bandwidth = scenario.servo.bandwidth if scenario.servo is not None else math.inf
        window = IMPACT_TIME_CONSTANTS * max(dt, 1.0 / bandwidth)
    return Limits(
        force_limit=limit,
        max_step=spec.max_speed * dt,
        max_rotation_step=spec.max_rotation_speed * dt,
        backoff_speed=spec.backoff_speed,
        max_force_reading=spec.max_force_reading,
        impact_limit=hold,
        impact_window=window,
    )


def _check_frames(scenario: Scenario, plane: Surface) -> None:
    c = scenario.controller
    if c.task_frame == "base":
        check_force_axes(scenario, plane.normal)
    elif 2 not in c.force_axes:
        raise ConfigError(
            f"controller.force_axes = {c.force_axes} with task_frame = 'object': "
            "the object's normal is task axis 2; include it"
        )
    if c.type != "cmffc" and scenario.safety is not None and scenario.safety.enabled:
        raise ConfigError(
            "safety: the guard works on Cartesian position commands; controller.type = "
            f"{c.type!r} has none (set safety.enabled = false)"
        )
    if c.type == "hcc" and scenario.simulation.command_delay > 0.0:
        raise ConfigError(
            "simulation.command_delay delays a position command on its way to the servo; "
            "controller.type = 'hcc' sends joint torques (set it to 0)"
        )
    if c.damping_policy in ("tuned", "adaptive") and c.type != "cmffc":
        raise ConfigError(
            f"controller.damping_policy = {c.damping_policy!r} needs controller.type = "
            f"'cmffc', not {c.type!r}"
        )


def build(scenario: Scenario, folder: Path | None = None) -> Built:
    """Build the robot, object, controller, servo and settings of ``scenario``.

    Raises:
        ConfigError: anything the file's schema cannot say: a start pose outside the joint
            limits, an object the approach never reaches in time or along a feasible path,
            a controller without the servo it needs.
    """
    folder = folder or Path.cwd()
    robot = robot_of(scenario.robot, folder)
    q0 = start_pose(scenario.robot, robot)
    start = robot.pose(q0)
    direction = np.asarray(scenario.object.direction) / np.linalg.norm(scenario.object.direction)
    plane = workpiece(scenario, start[:3, 3], direction, folder)
    a = scenario.approach
    approach = Approach414(start, direction, a.speed, a.ramp_time)
    _check_frames(scenario, plane)
    force = 10.0 * scenario.controller.desired_force
    gap = approach_distance(scenario, plane, start[:3, 3])
    check_reachable(robot, q0, approach, scenario, plane.depth_for(force), gap)
    resolved = scenario
    if scenario.controller.damping_policy == "tuned":  # the design's gains, written in
        resolved = with_design(scenario, tuned_design(scenario, robot, q0, approach, plane))
    c, sim = resolved.controller, resolved.simulation
    servo: Servo | None = None
    guard: Guard | None = None
    sink: TargetTaking | None = None
    controller: Controller
    if c.type == "cmffc":
        servo = _servo(resolved.servo, robot, c.type)
        cmffc, guard = _cartesian(resolved, robot, q0, approach, plane, None, folder)
        controller, supervisor, sink = guard or cmffc, cmffc.supervisor, guard or cmffc
    else:
        supervisor = _supervisor(resolved, approach, plane, folder)
        gains: dict[str, Any] = {
            "stiffness": c.stiffness,
            "damping": c.damping,
            "force_gain": c.force_gain,
        }
        critical = critical_policy(resolved, direction) if c.damping_policy == "critical" else None
        if c.type == "hcc":
            if resolved.servo is not None:
                raise ConfigError("servo: a torque-based hcc controller takes no servo section")
            controller = Hcc(robot, supervisor, critical=critical, **gains)
        else:
            servo = _servo(resolved.servo, robot, c.type)
            controller = JointCmffc(robot, supervisor, dt=sim.dt, policy=critical, **gains)
    if isinstance(supervisor, JobSupervisor):  # every waypoint reached, or no run
        from cmffc.analysis.reach import reach
        from cmffc.scenario.planning import check_reach

        check_reach(reach(robot, q0, start[:3, :3], supervisor.job.segments))
    substeps = sim.servo_substeps if servo else 1
    sensor_delay = resolved.sensor.delay if resolved.sensor is not None else 0.0
    settings = Settings(
        sim.duration,
        sim.dt,
        substeps,
        sim.integration_substeps,
        sim.command_delay,
        sensor_delay,
        sim.plant,
        sim.mujoco_substeps,
        sim.mujoco_mesh,
    )
    hint = check_numerics(resolved, robot, q0, plane, settings)
    return Built(
        scenario,
        robot,
        plane,
        controller,
        servo,
        settings,
        q0,
        approach,
        supervisor,
        guard,
        resolved,
        sink,
        folder,
        hint,
        _sensor(resolved),
    )


def _sensor(scenario: Scenario) -> SensorPipeline | None:
    spec = scenario.sensor
    if spec is None:
        return None
    tool = ToolLoad(spec.tool_mass, np.asarray(spec.tool_center_of_mass))
    mount = sensor_mount(spec)
    sensor = SimulatedSensor(
        tool, np.asarray(spec.bias), spec.noise, spec.torque_noise, spec.seed, mount
    )
    compensation = Compensation(
        tool if spec.gravity_compensation else None,
        None,
        spec.filter_cutoff,
        scenario.simulation.dt,
        mount=mount,
    )
    return SensorPipeline(sensor, compensation, spec.tare_samples)


def sensor_mount(spec: Any) -> Mount:
    """The `Mount` of a ``[sensor]`` section."""
    return Mount(abc_to_rotation(*spec.mount_abc_deg), np.asarray(spec.mount_offset))


def _supervisor(
    scenario: Scenario,
    approach: Approach414,
    plane: Surface,
    folder: Path | None = None,
    stop_time: Callable[[float, float], float] | None = None,
) -> Supervisor:
    c = scenario.controller
    common: dict[str, Any] = {
        "force_axes": tuple(c.force_axes),
        "compliance_phase": c.type != "hcc" and c.damping_policy != "adaptive",
        "contact_threshold": c.contact_threshold,
        "switch_ratio": c.switch_ratio,
        "switch_time": None if c.switch_time == "auto" else float(c.switch_time),
        "target": "rest" if c.damping_policy == "adaptive" else "balanced",
        "transfer": c.switch_transfer == "offset",
        "task_rotation": task_rotation(scenario, plane.normal),
        "stop_time": stop_time,
    }
    job = job_of(scenario, plane, folder)
    if job is not None:  # a planned job: segments on the part, air moves between them
        return JobSupervisor(approach, plane, c.desired_force, job, **common)
    return Supervisor(
        approach,
        plane,
        c.desired_force,
        path=path_of(scenario, plane.normal, folder),
        tilt=math.radians(scenario.path.tilt) if scenario.path else 0.0,
        **common,
    )


def _cartesian(
    scenario: Scenario,
    robot: Robot,
    q0: np.ndarray,
    approach: Approach414,
    plane: Surface,
    inertia: Callable[[Sample], np.ndarray] | None,
    folder: Path | None,
) -> tuple[CartesianCmffc, Guard | None]:
    """The Cartesian CMFFC controller of ``scenario`` and its guard (None if disabled)."""
    c = scenario.controller
    policy: DampingPolicy | None = None
    stop_time = None
    if c.damping_policy == "adaptive":
        adaptive = adaptive_policy(scenario, robot, q0, approach)
        policy, stop_time = adaptive, adaptive.stop_time  # the stop from the first contact
    elif c.damping_policy == "critical":
        policy = critical_policy(scenario, -plane.normal)
    supervisor = _supervisor(scenario, approach, plane, folder, stop_time)
    cmffc = CartesianCmffc(
        robot,
        supervisor,
        dt=scenario.simulation.dt,
        policy=policy,
        inertia=inertia,
        stiffness=c.stiffness,
        damping=c.damping,
        force_gain=c.force_gain,
    )
    limits = _limits(scenario, first_impact(scenario, robot, q0, approach))
    return cmffc, None if limits is None else Guard(cmffc, limits, scenario.simulation.dt)


def cartesian_controller(
    scenario: Scenario,
    robot: Robot,
    approach: Approach414,
    plane: Surface,
    inertia: Callable[[Sample], np.ndarray] | None = None,
    folder: Path | None = None,
) -> Controller:
    """A fresh Cartesian CMFFC controller of ``scenario``, behind its guard if enabled.

    ``inertia`` is passed to `CartesianCmffc` (a reduced
    model of the loop freezes Mx at the contact pose); ``folder`` is where the scenario's
    relative paths (a waypoint file) resolve (default: the working directory).
    """
    q0 = start_pose(scenario.robot, robot)
    cmffc, guard = _cartesian(scenario, robot, q0, approach, plane, inertia, folder)
    return guard or cmffc


def _servo(spec: ServoSpec | None, robot: Robot, controller_type: str) -> Servo:
    if spec is None:
        raise ConfigError(f"controller.type = {controller_type!r} needs a [servo] section")
    wanted = "resolved-acceleration" if controller_type == "cmffc" else "computed-torque"
    if spec.type != wanted:
        raise ConfigError(
            f"servo.type = {spec.type!r}; a {controller_type} controller needs {wanted!r}"
        )
    return make_servo(robot, spec.type, spec.bandwidth)


def run(path: str | Path) -> SimulationResult:
    """Load, build and simulate a scenario file; returns the result."""
    scenario, folder = load(path)
    return build(scenario, folder).run()

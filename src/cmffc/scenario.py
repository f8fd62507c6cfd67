"""Scenario files (TOML) → validated objects → a runnable closed loop.

A scenario says everything a run needs: the robot and its start pose, the object, the
approach, the controller and its damping policy, the inner servo and the timing. It is
validated once, by pydantic, when it is loaded: unknown keys, wrong types, missing values
and out-of-range numbers are refused with the file and the key path in the message.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pinocchio as pin
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from cmffc.control import CartesianCmffc, CriticalDamping, Hcc, JointCmffc, Supervisor
from cmffc.control.safety import Guard, Limits
from cmffc.environment import Plane
from cmffc.exceptions import ConfigError, SingularityError
from cmffc.robot import Robot
from cmffc.servo import ComputedTorque, ResolvedAcceleration
from cmffc.simulate import Controller, Servo, Settings, simulate
from cmffc.trajectory import Approach414

__all__ = ["Built", "Scenario", "build", "load", "loads", "run"]

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
PerAxis = Positive | Annotated[list[Positive], Field(min_length=6, max_length=6)]


class _Strict(BaseModel):
    # strict: a boolean or a string is not silently read as a number
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class RobotSpec(_Strict):
    """The arm: ``model`` is ``"puma560"`` or a URDF path (relative to the scenario file)."""

    model: str = "puma560"
    tool_frame: str | None = None
    friction: bool = False
    q0_deg: Annotated[list[Finite], Field(min_length=1)]


class ObjectSpec(_Strict):
    """The spring–damper object of Eq. (12), a plane facing the approach."""

    distance: Positive
    direction: Annotated[list[Finite], Field(min_length=3, max_length=3)] = [1.0, 0.0, 0.0]
    stiffness: Positive
    damping: NonNegative

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: list[float]) -> list[float]:
        if not np.linalg.norm(v) > 1e-9:
            raise ValueError("the approach direction must be a non-zero vector")
        return v


class ApproachSpec(_Strict):
    """The 4-1-4 approach: speed [m/s] reached after ramp_time [s]."""

    speed: Positive
    ramp_time: Positive


class ControllerSpec(_Strict):
    """The force controller, its damping policy and the supervisor's thresholds.

    The force-mode selection matrix is given either as ``force_axes`` (the axes under
    force control) or as ``selection``, its diagonal of 0 (force) and 1 (compliance).
    """

    type: Literal["cmffc", "cmffc-joint", "hcc"]
    damping_policy: Literal["constant", "critical"] = "constant"
    desired_force: Positive
    stiffness: PerAxis
    damping: PerAxis
    force_gain: PerAxis
    force_axes: Annotated[list[Annotated[int, Field(ge=0, le=5)]], Field(min_length=1)] = [0]
    selection: Annotated[list[Literal[0, 1]], Field(min_length=6, max_length=6)] | None = None
    contact_threshold: Positive = 0.05
    switch_ratio: Annotated[float, Field(gt=0, le=1)] = 0.8
    switch_time: NonNegative | Literal["auto"] = "auto"
    damping_floor: Positive = 1.0

    @field_validator("force_axes")
    @classmethod
    def _unique(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"force_axes {v} names an axis twice")
        return v

    @model_validator(mode="after")
    def _selection_agrees(self) -> ControllerSpec:
        if self.contact_threshold >= self.desired_force:
            raise ValueError(
                f"contact_threshold = {self.contact_threshold} N must be below desired_force = "
                f"{self.desired_force} N"
            )
        if self.selection is None:
            return self
        axes = [i for i, s in enumerate(self.selection) if s == 0]
        if not axes:
            raise ValueError("selection has no 0: no axis would be under force control")
        if "force_axes" in self.model_fields_set and axes != self.force_axes:
            raise ValueError(f"selection {self.selection} and force_axes {self.force_axes} differ")
        return self.model_copy(update={"force_axes": axes})


class ServoSpec(_Strict):
    """The inner servo: gains from a bandwidth [rad/s] (kp = w², kv = 2w, critically damped)."""

    type: Literal["resolved-acceleration", "computed-torque"] = "resolved-acceleration"
    bandwidth: Positive


class SafetySpec(_Strict):
    """The safety guard (:mod:`cmffc.control.safety`) around a Cartesian CMFFC controller."""

    enabled: bool = True
    force_limit: Positive | None = None  # N; default 10 x the desired force
    max_speed: Positive = 0.25  # m/s, the reduced speed of ISO 10218 for collaborative work
    max_rotation_speed: Positive = 1.0  # rad/s
    backoff_speed: Positive = 0.01  # m/s
    max_force_reading: Positive = 500.0  # N, a typical 6-axis F/T sensor range


class SimulationSpec(_Strict):
    """Timing: see :class:`cmffc.simulate.Settings`."""

    duration: Positive = 5.0
    dt: Positive = 0.01
    servo_substeps: Annotated[int, Field(ge=1)] = 10
    integration_substeps: Annotated[int, Field(ge=1)] = 1


class Scenario(_Strict):
    """A whole scenario file."""

    name: str
    description: str = ""
    robot: RobotSpec
    object: ObjectSpec
    approach: ApproachSpec
    controller: ControllerSpec
    servo: ServoSpec | None = None
    safety: SafetySpec | None = None
    simulation: SimulationSpec = SimulationSpec()


@dataclass
class Built:
    """A scenario turned into the objects of a run."""

    scenario: Scenario
    robot: Robot
    plane: Plane
    controller: Controller
    servo: Servo | None
    settings: Settings
    q0: np.ndarray

    def run(self) -> Any:
        """Simulate the scenario; returns a :class:`cmffc.results.SimulationResult`."""
        result = simulate(self.robot, self.plane, self.controller, self.q0, servo=self.servo,
                          settings=self.settings, name=self.scenario.name)  # fmt: skip
        result.meta["damping_floored"] = getattr(
            getattr(self.controller, "critical", None), "floored", 0
        )
        if isinstance(self.controller, Guard):
            result.meta["safety_counts"] = dict(self.controller.counts)
            result.meta["safety_events"] = list(self.controller.events)
        result.meta["desired_force"] = self.scenario.controller.desired_force
        return result


def _format_error(e: ValidationError, source: str) -> str:
    parts = []
    for err in e.errors():
        key = ".".join(str(p) for p in err["loc"])
        parts.append(f"{key}: {err['msg']} (got {err.get('input')!r})")
    return f"{source}: " + "; ".join(parts)


def loads(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and validate scenario TOML text; errors name ``source`` and the key path."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML: {e}") from e
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_error(e, source)) from e


def load(path: str | Path) -> tuple[Scenario, Path]:
    """Read and validate a scenario file; returns it with its folder (for relative paths)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read scenario file {str(path)!r}: {e.strerror}") from e
    return loads(text, str(path)), path.parent


def _robot(spec: RobotSpec, folder: Path) -> Robot:
    if spec.model == "puma560":
        from cmffc.robots import puma560

        return puma560(friction=spec.friction)
    if spec.tool_frame is None:
        raise ConfigError("robot.tool_frame is required with a URDF robot.model")
    if spec.friction:
        raise ConfigError("robot.friction is only known for the built-in puma560")
    return Robot.from_urdf(folder / spec.model, spec.tool_frame)


def _start_pose(spec: RobotSpec, robot: Robot) -> np.ndarray:
    if len(spec.q0_deg) != robot.n:
        raise ConfigError(f"robot.q0_deg has {len(spec.q0_deg)} angles for a {robot.n}-joint arm")
    q0 = np.radians(spec.q0_deg)
    lo, hi = robot.lower_limits, robot.upper_limits
    for i in np.flatnonzero((q0 < lo) | (q0 > hi)):
        raise ConfigError(
            f"robot.q0_deg[{i}] = {spec.q0_deg[i]} deg is outside joint {i + 1}'s limits "
            f"[{np.degrees(lo[i]):.1f}, {np.degrees(hi[i]):.1f}] deg"
        )
    return q0


def _check_reachable(robot: Robot, q0: np.ndarray, approach: Approach414, scenario: Scenario,
                     depth: float) -> None:  # fmt: skip
    """The approach must touch the object in time, along a path the arm can follow."""
    obj, sim = scenario.object, scenario.simulation
    contact_time = approach.time_to_travel(obj.distance)
    if contact_time >= sim.duration:
        raise ConfigError(
            f"the approach reaches the object (object.distance = {obj.distance} m) at "
            f"t = {contact_time:.2f} s, after the end of the run (simulation.duration = "
            f"{sim.duration} s): lengthen the run, speed up or move the object closer"
        )
    q = q0.copy()
    lo, hi = robot.lower_limits, robot.upper_limits
    for travel in np.linspace(0.0, obj.distance + depth, 50):
        target = approach.start + travel * approach.direction
        for _ in range(3):  # Newton steps of closed-loop inverse kinematics
            state = robot.state(q, np.zeros(robot.n))
            error = np.concatenate(
                (target - state.pose[:3, 3], pin.log3(approach.rotation @ state.pose[:3, :3].T))
            )
            try:
                q = q + state.jacobian_inverse @ error
            except SingularityError as e:
                raise ConfigError(
                    f"the approach path meets a singular pose {travel * 1000:.1f} mm from the "
                    f"start (measure {e.measure:.2g}): choose another robot.q0_deg or direction"
                ) from e
        if np.any(q < lo) or np.any(q > hi):
            joint = int(np.flatnonzero((q < lo) | (q > hi))[0]) + 1
            raise ConfigError(
                f"the approach path leaves joint {joint}'s limits {travel * 1000:.1f} mm from "
                "the start: choose another robot.q0_deg, object.direction or object.distance"
            )


def _guard(scenario: Scenario, controller: CartesianCmffc) -> Controller:
    spec = scenario.safety or SafetySpec()
    if not spec.enabled:
        return controller
    c, dt = scenario.controller, scenario.simulation.dt
    limits = Limits(
        force_limit=spec.force_limit or 10.0 * c.desired_force,
        max_step=spec.max_speed * dt,
        max_rotation_step=spec.max_rotation_speed * dt,
        backoff_speed=spec.backoff_speed,
        max_force_reading=spec.max_force_reading,
    )
    return Guard(controller, limits, dt)


def build(scenario: Scenario, folder: Path | None = None) -> Built:
    """Build the robot, object, controller, servo and settings of ``scenario``.

    Raises:
        ConfigError: anything the file's schema cannot say: a start pose outside the joint
            limits, an object the approach never reaches in time or along a feasible path,
            a controller without the servo it needs.
    """
    robot = _robot(scenario.robot, folder or Path.cwd())
    q0 = _start_pose(scenario.robot, robot)
    start = robot.pose(q0)
    obj, c = scenario.object, scenario.controller
    direction = np.asarray(obj.direction) / np.linalg.norm(obj.direction)
    plane = Plane(start[:3, 3] + obj.distance * direction, -direction, obj.stiffness, obj.damping)
    approach = Approach414(start, direction, scenario.approach.speed, scenario.approach.ramp_time)
    _check_reachable(robot, q0, approach, scenario, 10.0 * c.desired_force / obj.stiffness)
    hcc = c.type == "hcc"
    supervisor = Supervisor(
        approach, plane, c.desired_force, force_axes=tuple(c.force_axes),
        compliance_phase=not hcc, contact_threshold=c.contact_threshold,
        switch_ratio=c.switch_ratio,
        switch_time=None if c.switch_time == "auto" else float(c.switch_time),
    )  # fmt: skip
    critical = None
    if c.damping_policy == "critical":
        km, bm = np.zeros(6), np.zeros(6)
        km[:3], bm[:3] = obj.stiffness * direction**2, obj.damping * direction**2
        critical = CriticalDamping("hcc" if hcc else "cmffc", tuple(c.force_axes), km, bm,
                                   floor=c.damping_floor)  # fmt: skip
    sim = scenario.simulation
    gains = {"stiffness": c.stiffness, "damping": c.damping, "force_gain": c.force_gain}
    controller: Controller
    servo: Servo | None = None
    if c.type != "cmffc" and scenario.safety is not None and scenario.safety.enabled:
        raise ConfigError(
            "safety: the guard works on Cartesian position commands; controller.type = "
            f"{c.type!r} has none (set safety.enabled = false)"
        )
    if hcc:
        if scenario.servo is not None:
            raise ConfigError("servo: a torque-based hcc controller takes no servo section")
        controller = Hcc(robot, supervisor, critical=critical, **gains)
    elif c.type == "cmffc":
        servo = _servo(scenario.servo, robot, c.type)
        cmffc = CartesianCmffc(robot, supervisor, dt=sim.dt, critical=critical, **gains)
        controller = _guard(scenario, cmffc)
    else:
        servo = _servo(scenario.servo, robot, c.type)
        controller = JointCmffc(robot, supervisor, dt=sim.dt, critical=critical, **gains)
    settings = Settings(sim.duration, sim.dt, sim.servo_substeps if servo else 1,
                        sim.integration_substeps)  # fmt: skip
    return Built(scenario, robot, plane, controller, servo, settings, q0)


def _servo(spec: ServoSpec | None, robot: Robot, controller_type: str) -> Servo:
    if spec is None:
        raise ConfigError(f"controller.type = {controller_type!r} needs a [servo] section")
    w = spec.bandwidth
    wanted = "resolved-acceleration" if controller_type == "cmffc" else "computed-torque"
    if spec.type != wanted:
        raise ConfigError(f"servo.type = {spec.type!r}; a {controller_type} controller needs "
                          f"{wanted!r}")  # fmt: skip
    if spec.type == "resolved-acceleration":
        return ResolvedAcceleration(robot, w * w, 2.0 * w)
    return ComputedTorque(robot, w * w, 2.0 * w)


def run(path: str | Path) -> Any:
    """Load, build and simulate a scenario file; returns the result."""
    scenario, folder = load(path)
    return build(scenario, folder).run()

"""The closed loop: a sampled controller, held commands, a plant, and the log.

Timing (section 4 of the paper): the controller is sampled every ``dt`` and its output
is held (zero-order hold) until the next sample. `run_loop()` is that loop for any
plant (`SampledPlant`): the arm under its servo
(`ServoedArm`) in `simulate()` and in every robot emulator, or
the reduced model of `cmffc.analysis.contact.predict()`. The loop knows neither which
controller nor which plant it runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from cmffc.control.types import Controller, Sample, TargetTaking
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.sim.plant import SampledPlant, Servo, ServoedArm
from cmffc.sim.results import SimulationResult
from cmffc.stopping import STOP
from cmffc.world.surfaces import Surface

__all__ = [
    "PLANTS",
    "FunctionSensor",
    "SensorModel",
    "Settings",
    "StopLoop",
    "make_arm",
    "run_loop",
    "simulate",
]


#: The plants a simulation can run on.
PLANTS = ("pinocchio", "mujoco")

#: How a mesh part is given to MuJoCo: a tangent patch moved each servo period under the
#: tool, or the part resampled as an hfield (`cmffc.sim.mujoco.mjcf`).
MESH_CONTACTS = ("patch", "hfield")


@dataclass(frozen=True)
class Settings:
    """Timing of a simulation.

    Attributes:
        duration: simulated time [s] (the paper: 5).
        dt: controller sampling time [s] (the paper: 0.01).
        servo_substeps: inner-servo updates per controller sample, ≥ 1.
        integration_substeps: Runge–Kutta–Gill steps per servo update, ≥ 1.
        command_delay: how long a command takes to reach the servo [s], ≥ 0 (rounded to
            the servo period).
        sensor_delay: how old the force reading is when the controller gets it [s], ≥ 0
            (rounded to the servo period).
        plant: the physics: ``"pinocchio"`` (cmffc's own: `cmffc.sim.plant.ServoedArm`)
            or ``"mujoco"`` (`cmffc.sim.mujoco.MujocoArm`, cmffc[mujoco]).
        mujoco_substeps: MuJoCo steps per servo update, ≥ 1 (the MuJoCo plant only;
            the Pinocchio plant integrates with ``integration_substeps``).
        mujoco_mesh: how a mesh part is given to MuJoCo: ``"patch"`` or ``"hfield"``
            (`cmffc.sim.mujoco.mjcf`'s ``mesh``).
    """

    duration: float = 5.0
    dt: float = 0.01
    servo_substeps: int = 10
    integration_substeps: int = 1
    command_delay: float = 0.0
    sensor_delay: float = 0.0
    plant: str = "pinocchio"
    mujoco_substeps: int = 10
    mujoco_mesh: str = "patch"

    def __post_init__(self) -> None:
        for name in ("duration", "dt"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} = {value!r} s; it must be finite and > 0")
        for name in ("command_delay", "sensor_delay"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} = {value!r} s; it must be finite and >= 0")
        for name in ("servo_substeps", "integration_substeps", "mujoco_substeps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"{name} = {value!r}; it must be a whole number >= 1")
        if self.plant not in PLANTS:
            raise ConfigError(f"plant = {self.plant!r}; it must be one of {', '.join(PLANTS)}")
        if self.mujoco_mesh not in MESH_CONTACTS:
            raise ConfigError(
                f"mujoco_mesh = {self.mujoco_mesh!r}; it must be one of {', '.join(MESH_CONTACTS)}"
            )

    @property
    def samples(self) -> int:
        """Number of controller samples."""
        return round(self.duration / self.dt)

    @property
    def servo_period(self) -> float:
        """The servo's period [s]: Δt / servo_substeps."""
        return self.dt / self.servo_substeps

    @property
    def command_delay_steps(self) -> int:
        """The command delay in servo periods (rounded)."""
        return round(self.command_delay / self.servo_period)

    @property
    def sensor_delay_steps(self) -> int:
        """The sensor delay in servo periods (rounded)."""
        return round(self.sensor_delay / self.servo_period)


class SensorModel(Protocol):
    """What the controller reads the force through: a sensor and the controller's input.

    `cmffc.sim.sensing.SensorPipeline` is one (a simulated F/T sensor with the
    input stage); `FunctionSensor` makes one of a function (faults for tests).
    """

    def reset(self) -> None:
        """Start a run again (noise sequence, tare, filter state)."""

    def read(self, t: float, wrench: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
        """The controller's reading [N; N·m] (or None) of the true wrench at ``pose``."""
        ...


class FunctionSensor:
    """A sensor that is a function ``reading(t, wrench)`` of the time and the true wrench.

    Args:
        reading: returns the reading [N; N·m], base frame, or None for a dropped one.
    """

    def __init__(self, reading: Callable[[float, np.ndarray], np.ndarray | None]) -> None:
        self._reading = reading

    def reset(self) -> None:
        """Nothing to reset."""

    def read(self, t: float, wrench: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
        """``reading(t, wrench)``."""
        return self._reading(t, wrench)


class StopLoop(Exception):
    """Raised by a controller (a robot interface's stand-in) to end the run early.

    The loop keeps the samples logged so far; the message says why it stopped.
    """


def run_loop(
    plant: SampledPlant,
    controller: Controller,
    settings: Settings,
    normal: np.ndarray,
    *,
    name: str = "simulation",
    sensor: SensorModel | None = None,
    before_step: Callable[[float], None] | None = None,
    after_sample: Callable[[int], None] | None = None,
    on_sample: Callable[[SimulationResult, int], None] | None = None,
) -> SimulationResult:
    """Run ``controller`` against ``plant`` for ``settings.samples`` samples; log each one.

    Args:
        plant: what the commands act on.
        controller: what turns each sample into a command.
        settings: the timing (the sample count and Δt).
        normal: the object's outward normal at the first contact, base frame (the log's
            contact-force axis).
        name: the result's name.
        sensor: what the controller reads instead of the true wrench (the log keeps the
            true contact force).
        before_step: called with the sample's time before the controller's step (to
            hand it a runtime target).
        after_sample: called with the sample's index once the plant has moved (to keep
            a real clock); it may raise `StopLoop` to end the run after this sample.
        on_sample: called with the log and the sample's index once the sample is
            recorded (to write the log as the run goes: `cmffc.drivers.journal`).

    Returns:
        The log; a run ended by `StopLoop`, or by a stop signal (`cmffc.stopping`:
        Ctrl-C or SIGTERM under `stop_on_signals`), keeps the samples before it, with
        the reason in ``meta["stopped"]``.
    """
    result = SimulationResult.allocate(name, settings.samples, plant.joints, normal)
    if sensor is not None:
        sensor.reset()
    for k in range(settings.samples):
        if k and STOP.requested:  # Ctrl-C or SIGTERM: the samples so far are the run
            result = result.head(k)
            result.meta["stopped"] = STOP.reason()
            break
        t = k * settings.dt
        m = plant.measure()
        seen, at = m.sensed or (m.wrench, m.pose)  # a delayed sensor reports the past
        reading = seen if sensor is None else sensor.read(t, seen, at)
        sample = Sample(t, m.q, m.qd, reading)
        if k == 0:
            controller.reset(sample)
        if before_step is not None:
            before_step(t)
        try:
            command = controller.step(sample)
        except StopLoop as stop:
            result = result.head(k)
            result.meta["stopped"] = str(stop)
            break
        result.record(k, sample._replace(wrench=m.wrench), command, m.pose, m.contact_force)
        plant.hold(command, t)
        if on_sample is not None:
            on_sample(result, k)
        if after_sample is not None:
            try:
                after_sample(k)
            except StopLoop as stop:  # the sample is done and logged; stop after it
                result = result.head(k + 1)
                result.meta["stopped"] = str(stop)
                break
    result.diagnostics = controller.diagnostics()
    return result


def make_arm(
    robot: Robot,
    plane: Surface,
    q0: npt.ArrayLike,
    settings: Settings,
    servo: Servo | None = None,
    local_force: bool = False,
) -> ServoedArm:
    """The arm under its servo on ``settings.plant``'s physics, at rest at ``q0`` [rad].

    Raises:
        ConfigError: a bad start pose, or a plant that cannot run this arm and object
            (MuJoCo not installed, an object it cannot model).
    """
    delays = settings.command_delay_steps, settings.sensor_delay_steps
    if settings.plant == "mujoco":
        from cmffc.sim.mujoco import MujocoArm  # MuJoCo is loaded only when asked for

        return MujocoArm(
            robot,
            plane,
            q0,
            settings.dt,
            servo,
            settings.servo_substeps,
            settings.mujoco_substeps,
            local_force,
            *delays,
            mesh=settings.mujoco_mesh,
        )
    return ServoedArm(
        robot,
        plane,
        q0,
        settings.dt,
        servo,
        settings.servo_substeps,
        settings.integration_substeps,
        local_force,
        *delays,
    )


def simulate(
    robot: Robot,
    plane: Surface,
    controller: Controller,
    q0: npt.ArrayLike,
    *,
    servo: Servo | None = None,
    settings: Settings | None = None,
    name: str = "simulation",
    sensor: SensorModel | None = None,
    targets: Callable[[float], tuple[Any, Any]] | None = None,
    target_sink: TargetTaking | None = None,
) -> SimulationResult:
    """Run the closed loop from rest at ``q0`` [rad] and log every sample.

    Args:
        robot: the arm (plant and, usually, the controller's model too).
        plane: the object.
        controller: what turns each sample into a command (`Controller`).
        q0: initial joint angles [rad]; the arm starts at rest.
        servo: inner servo for position commands (required if the controller sends them).
        settings: timing; defaults to `Settings`.
        name: a label stored in the result.
        sensor: what the controller reads instead of the true wrench
            (`SensorModel`: `cmffc.sim.sensing.SensorPipeline`, or a
            `FunctionSensor` for faults). The log keeps the true contact force.
        targets: a runtime target stream: ``targets(t)`` returns ``(pose, wrench)`` (either
            may be None), handed to ``target_sink.set_target`` before each step.
        target_sink: what takes the targets (``Built.target_sink``: the guard, or the
            controller itself); required with ``targets``.

    Raises:
        ConfigError: ``targets`` without a ``target_sink``, or a bad start pose.
        SimulationDiverged: the state became non-finite or impossibly fast.
    """
    settings = settings or Settings()
    before_step = None
    if targets is not None:
        if target_sink is None:
            raise ConfigError(
                "simulate: targets need a target_sink, what takes them (Built.target_sink)"
            )
        sink, plan = target_sink, targets

        def before_step(t: float) -> None:
            pose, wrench = plan(t)
            sink.set_target(pose, wrench)

    arm = make_arm(robot, plane, q0, settings, servo)
    return run_loop(
        arm, controller, settings, plane.normal, name=name, sensor=sensor, before_step=before_step
    )

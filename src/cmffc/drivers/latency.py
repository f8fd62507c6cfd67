"""The latency of robot interfaces: what each is assumed to lag, and the step that measures it.

`INTERFACE_LATENCY` holds the lag cmffc assumes for each interface until it is measured,
with its source (the docs' "Latency" page explains each). `StepTest` is the test signal
of `cmffc identify-latency`: a controller like any other, so it runs over every robot
interface; `cmffc.analysis.latency.fit_latency` reads the interface's lag and its servo's
bandwidth off the response the robot reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmffc.control.types import Command, Diagnostics, Output, Sample
from cmffc.exceptions import ConfigError
from cmffc.model.spatial import CartesianReference, CommandDifferences

__all__ = ["INTERFACE_LATENCY", "InterfaceLatency", "StepTest", "assumed_latency"]


@dataclass(frozen=True)
class InterfaceLatency:
    """The lag an interface is assumed to have until `cmffc identify-latency` measures it.

    Attributes:
        name: the interface, as the docs name it.
        cycle: its cycle [s].
        command_delay: the assumed lag from a command to the servo [s].
        source: where the figure comes from.
    """

    name: str
    cycle: float
    command_delay: float
    source: str


#: The assumed lag of each interface (keys: the drivers' names).
INTERFACE_LATENCY: dict[str, InterfaceLatency] = {
    "rsi": InterfaceLatency(
        "KUKA RSI",
        0.004,
        0.004,
        "the correction answered in one interpolation cycle is applied in the next one "
        "(KUKA.RSI manual's signal flow); measure your robot's",
    ),
    "egm": InterfaceLatency(
        "ABB EGM",
        0.004,
        0.020,
        "users report 16-25 ms of closed-loop lag at 4 ms, and 40-80 ms on busy setups "
        "(abb_libegm issues 49, 58 and 111); part of it is the servo's own response",
    ),
    "rtde": InterfaceLatency(
        "Universal Robots RTDE (servoL/servoJ)",
        0.002,
        0.002,
        "one 2-ms cycle of transport; servoL's lookahead_time (0.03-0.2 s, URScript manual) "
        "is a filter whose lag grows with it: measure it (identify-latency --interface ur)",
    ),
}


def assumed_latency(interface: str, command_delay: float, sensor_delay: float) -> str:
    """The line a driver prints about the latency it assumes.

    Args:
        interface: a key of `INTERFACE_LATENCY`.
        command_delay: the scenario's ``simulation.command_delay`` [s].
        sensor_delay: the scenario's ``sensor.delay`` [s].
    """
    known = INTERFACE_LATENCY[interface]
    line = (
        f"latency assumed: command {command_delay * 1e3:g} ms, sensor {sensor_delay * 1e3:g} ms "
        "(the scenario's simulation.command_delay and sensor.delay)"
    )
    if command_delay == 0.0:
        line += (
            f"; {known.name} typically lags {known.command_delay * 1e3:g} ms ({known.source}): "
            "run cmffc identify-latency and paste its keys, or the design assumes none"
        )
    return line


class StepTest:
    """Holds the start pose for ``hold``, then steps ``step`` along ``axis`` over ``ramp``.

    The step follows a quintic smoothstep (continuous in position, velocity and
    acceleration), so that a real robot takes it without a jerk; a step of a few tenths
    of a millimetre in free space is enough for the fit.

    Args:
        start: the tool's start pose, 4×4, base frame [m] (what the interface's
            corrections are measured from).
        axis: the step's direction, base frame (normalised here), (3,).
        step: the step's size [m], > 0.
        hold: how long the start is held first [s], ≥ 0.
        ramp: how long the step takes [s], > 0.
        dt: the interface's cycle [s].
    """

    output: Output = "cartesian"

    def __init__(self, start: np.ndarray, axis: np.ndarray, step: float, hold: float,
                 ramp: float, dt: float) -> None:  # fmt: skip
        direction = np.asarray(axis, dtype=float)
        if direction.shape != (3,) or not np.linalg.norm(direction) > 1e-9:
            raise ConfigError(f"step axis = {axis!r}; give a non-zero 3-vector")
        for name, value in (("step", step), ("ramp", ramp), ("dt", dt)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"step test {name} = {value!r}; it must be finite and > 0")
        if not (math.isfinite(hold) and hold >= 0):
            raise ConfigError(f"step test hold = {hold!r} s; it must be finite and >= 0")
        self.start, self.axis = (
            np.asarray(start, dtype=float),
            direction / np.linalg.norm(direction),
        )
        self.step_size, self.hold, self.ramp, self.dt = step, hold, ramp, dt
        self._differences = CommandDifferences(dt, self.start[:3, 3], self.start[:3, :3])

    def reset(self, sample: Sample) -> None:
        """Start at rest at the start pose."""
        del sample
        self._differences = CommandDifferences(self.dt, self.start[:3, 3], self.start[:3, :3])

    def position(self, t: float) -> np.ndarray:
        """The commanded tool position [m] at the time ``t`` [s]."""
        r = min(max((t - self.hold) / self.ramp, 0.0), 1.0)
        out: np.ndarray = (
            self.start[:3, 3] + self.step_size * r**3 * (10 - 15 * r + 6 * r * r) * self.axis
        )
        return out

    def step(self, sample: Sample) -> Command:
        """The step's command for this cycle."""
        position, rotation = self.position(sample.t), self.start[:3, :3]
        velocity, acceleration = self._differences(position, rotation)
        reference = CartesianReference(position, rotation, velocity, acceleration)
        return Command("approach", np.zeros(6), np.ones(6), position, cartesian=reference)

    def diagnostics(self) -> Diagnostics:
        """Nothing is counted."""
        return Diagnostics()

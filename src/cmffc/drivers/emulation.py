"""What every robot emulator shares: the commanded pose from corrections, a raw sensor."""

from __future__ import annotations

import numpy as np

from cmffc.drivers.cycle import CorrectionLimits, apply_correction
from cmffc.model.spatial import CartesianReference, CommandDifferences, JointReference
from cmffc.world.sensor import SimulatedSensor

__all__ = ["Commander", "RawSensor", "log_columns", "pose_reference"]


def log_columns(
    names: tuple[str, ...], arrays: tuple[np.ndarray, ...], cycles: int
) -> dict[str, np.ndarray]:
    """An emulator's log for its CSV file: the first ``cycles`` of each array, as floats."""
    return {c: np.asarray(a[:cycles], dtype=float) for c, a in zip(names, arrays, strict=True)}


class RawSensor:
    """The simulated sensor's raw reading (sensor frame, tool weight, bias, noise) as the loop's."""

    def __init__(self, sensor: SimulatedSensor) -> None:
        self.sensor = sensor

    def reset(self) -> None:
        """Restart the noise sequence."""
        self.sensor.reset()

    def read(self, t: float, wrench: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """What the sensor wired into RSI reads of ``wrench`` at ``pose``."""
        del t
        return self.sensor.read(wrench, pose[:3, :3])


def pose_reference(pose: np.ndarray, differences: CommandDifferences) -> CartesianReference:
    """A servo reference at ``pose`` (4x4 [m]), its velocity and acceleration by Eqs. (9)-(10).

    The position and rotation are contiguous copies, not views of the 4x4: the servo's
    kernel is warmed for those, and a view is another argument type, compiled when first
    met (seconds on a cold cache, inside a session).
    """
    position, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
    velocity, acceleration = differences(position, rotation)
    return CartesianReference(position, rotation, velocity, acceleration)


class Commander:
    """The robot's commanded pose from the corrections, with Eqs. (9)-(10) derivatives.

    Args:
        start: the start pose (4x4, base frame, m).
        q0: the start joint angles [rad].
        cycle: the interface's cycle [s] (the differences' step).
        limits: the robot's correction limits.
        kind: ``"cartesian"`` (offsets mm, A B C deg) or ``"axis"`` (offsets deg).
        relative: each correction adds to the last (RSI relative mode), else it is the
            offset from the start.
    """

    def __init__(
        self,
        start: np.ndarray,
        q0: np.ndarray,
        cycle: float,
        limits: CorrectionLimits,
        kind: str,
        relative: bool = False,
    ) -> None:
        self.start, self.q0, self.kind = start, q0.copy(), kind
        self.limits, self.relative = limits, relative
        self.offset = np.zeros(6)
        self.joints = q0.copy()
        if kind == "cartesian":
            self._differences = CommandDifferences(cycle, start[:3, 3], start[:3, :3])
        else:
            self._differences = CommandDifferences(cycle, q0)

    def take(self, answer: tuple[float, ...]) -> int:
        """Apply a correction (mm, deg); returns 1 if the correction limits cut it."""
        wanted = self.offset + answer if self.relative else np.asarray(answer, dtype=float)
        self.offset, hit = self.limits.clamp(self.kind, self.offset, wanted)
        return int(hit)

    def reference(self) -> CartesianReference | JointReference:
        """The servo reference for this cycle."""
        if self.kind == "cartesian":
            return pose_reference(apply_correction(self.start, self.offset), self._differences)
        self.joints = self.q0 + np.radians(self.offset)
        velocity, acceleration = self._differences(self.joints)
        return JointReference(self.joints, velocity, acceleration)

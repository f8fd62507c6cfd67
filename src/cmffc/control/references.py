"""Reference motions in Cartesian space: the 4-1-4 approach of section 4.1, and a hold."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError
from cmffc.model.spatial import CartesianReference

__all__ = ["Approach414", "CartesianReference", "Hold"]


@dataclass(frozen=True)
class Hold:
    """Stay at a pose: zero velocity and acceleration."""

    position: np.ndarray
    rotation: np.ndarray

    def __call__(self, t: float) -> CartesianReference:
        """The reference at time ``t`` [s]."""
        return CartesianReference(self.position, self.rotation, np.zeros(6), np.zeros(6))


class Approach414:
    r"""Straight-line approach: a quartic speed-up from standstill, then constant speed.

    These are the first two segments of a 4-1-4 profile (quartic, linear, quartic), as in
    section 4.1: the path length is

    $$
    s(t) = v\left(\frac{t^3}{T^2} - \frac{t^4}{2T^3}\right),\ t \le T;\qquad
    s(t) = \frac{vT}{2} + v(t - T),\ t > T,
    $$

    which starts with zero speed and acceleration and reaches speed ``v`` with zero
    acceleration at ``T`` (continuous in position, velocity and acceleration).

    Args:
        start: 4×4 start pose of the tool [m].
        direction: direction of motion in the base frame (normalised here).
        speed: final speed ``v`` [m/s], > 0 (the paper: 0.0184).
        ramp_time: ``T`` [s], > 0 (the paper: 1).
        start_time: when the motion starts [s]; before it the reference rests at
            ``start`` (a re-approach after an air move starts later than 0).
    """

    def __init__(
        self,
        start: npt.ArrayLike,
        direction: npt.ArrayLike,
        speed: float,
        ramp_time: float,
        start_time: float = 0.0,
    ) -> None:
        pose = np.asarray(start, dtype=float)
        d = np.asarray(direction, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ConfigError("approach start must be a finite 4x4 pose")
        if d.shape != (3,) or not np.linalg.norm(d) > 1e-12:
            raise ConfigError(f"approach direction must be a non-zero 3-vector, got {direction!r}")
        if not (np.isfinite(speed) and speed > 0):
            raise ConfigError(f"approach speed = {speed!r} m/s; it must be finite and > 0")
        if not (np.isfinite(ramp_time) and ramp_time > 0):
            raise ConfigError(f"approach ramp_time = {ramp_time!r} s; it must be finite and > 0")
        self.start = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()
        self.direction = d / np.linalg.norm(d)
        self.speed = float(speed)
        self.ramp_time = float(ramp_time)
        if not math.isfinite(start_time):
            raise ConfigError(f"approach start_time = {start_time!r} s; it must be finite")
        self.start_time = float(start_time)

    def path(self, t: float) -> tuple[float, float, float]:
        """Path length s [m], speed ṡ [m/s] and acceleration s̈ [m/s²] at time t [s]."""
        v, ramp = self.speed, self.ramp_time
        t = t - self.start_time
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= ramp:
            return 0.5 * v * ramp + v * (t - ramp), v, 0.0
        r = t / ramp
        return (
            v * ramp * (r**3 - 0.5 * r**4),
            v * (3.0 * r**2 - 2.0 * r**3),
            v / ramp * (6.0 * r - 6.0 * r**2),
        )

    def __call__(self, t: float) -> CartesianReference:
        """The reference at time ``t`` [s]."""
        s, sd, sdd = self.path(t)
        vel = np.zeros(6)
        acc = np.zeros(6)
        vel[:3] = sd * self.direction
        acc[:3] = sdd * self.direction
        return CartesianReference(self.start + s * self.direction, self.rotation, vel, acc)

    def time_to_travel(self, distance: float) -> float:
        """Time [s] at which the path length reaches ``distance`` [m] (≥ 0)."""
        half = 0.5 * self.speed * self.ramp_time
        if distance >= half:
            return self.start_time + self.ramp_time + (distance - half) / self.speed
        lo, hi = self.start_time, self.start_time + self.ramp_time
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.path(mid)[0] < distance else (lo, mid)
        return 0.5 * (lo + hi)

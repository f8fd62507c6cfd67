"""Motion along the surface under force: the path the desired position follows.

Once the force mode has settled, the supervisor moves the desired position along the
object's surface (the force axis keeps the force along the normal, the others keep the
position). :class:`LinePath` is a straight stroke of ``length`` at ``speed`` along a
direction in the surface's plane, with smooth start and stop: the speed rises along a
quintic smoothstep over ``ramp_time`` (so the acceleration is continuous), cruises, and
falls the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError

__all__ = ["LinePath"]


def _ramp(r: float) -> tuple[float, float, float]:
    """∫smoothstep, smoothstep and its derivative at r in [0, 1]."""
    s = r**4 * (2.5 - 3.0 * r + r * r)
    v = r**3 * (10.0 - 15.0 * r + 6.0 * r * r)
    a = r**2 * (30.0 - 60.0 * r + 30.0 * r * r)
    return s, v, a


@dataclass(frozen=True)
class LinePath:
    """A straight stroke along the surface (see the module doc).

    Attributes:
        direction: the stroke's direction in the base frame (projected onto the surface's
            plane and normalised by :meth:`on_plane`), (3,).
        length: the stroke's length [m], > 0.
        speed: the cruising tangential speed [m/s], > 0.
        ramp_time: the time to reach the speed (and to stop) [s], > 0, with
            ``speed * ramp_time <= length``.
        dwell: the time after the force mode's switch before the stroke starts [s], ≥ 0.
    """

    direction: np.ndarray
    length: float
    speed: float
    ramp_time: float
    dwell: float = 0.5

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 1e-9:
            raise ConfigError(f"path direction = {self.direction!r}; give a non-zero 3-vector")
        object.__setattr__(self, "direction", d / np.linalg.norm(d))
        for name in ("length", "speed", "ramp_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"path {name} = {value!r}; it must be finite and > 0")
        if not (math.isfinite(self.dwell) and self.dwell >= 0):
            raise ConfigError(f"path dwell = {self.dwell!r} s; it must be finite and >= 0")
        if self.speed * self.ramp_time > self.length:
            raise ConfigError(
                f"path: speed {self.speed} m/s x ramp_time {self.ramp_time} s = "
                f"{self.speed * self.ramp_time:.3g} m exceeds the length {self.length} m; "
                "lower the speed or the ramp time"
            )

    def on_plane(self, normal: npt.ArrayLike) -> LinePath:
        """This path with its direction projected onto the plane of ``normal``.

        Raises:
            ConfigError: the direction is along the normal.
        """
        n = np.asarray(normal, dtype=float)
        n = n / np.linalg.norm(n)
        d = self.direction - (self.direction @ n) * n
        if not np.linalg.norm(d) > 1e-6:
            raise ConfigError("path direction is along the object's normal; give one along "
                              "the surface")  # fmt: skip
        return LinePath(d, self.length, self.speed, self.ramp_time, self.dwell)

    @property
    def duration(self) -> float:
        """The stroke's duration [s] (from its start, without the dwell)."""
        return self.length / self.speed + self.ramp_time

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement [m], velocity [m/s] and acceleration [m/s²] at ``t`` [s] after its start."""
        v, ramp, total = self.speed, self.ramp_time, self.duration
        if t <= 0.0:
            s, sd, sdd = 0.0, 0.0, 0.0
        elif t < ramp:
            a, b, c = _ramp(t / ramp)
            s, sd, sdd = v * ramp * a, v * b, v / ramp * c
        elif t <= total - ramp:
            s, sd, sdd = 0.5 * v * ramp + v * (t - ramp), v, 0.0
        elif t < total:
            a, b, c = _ramp((total - t) / ramp)
            s, sd, sdd = self.length - v * ramp * a, v * b, -v / ramp * c
        else:
            s, sd, sdd = self.length, 0.0, 0.0
        d = self.direction
        return s * d, sd * d, sdd * d

"""Motion along the surface under force: the path the desired position follows.

Once the force mode has settled, the supervisor moves the desired position along the
object's surface (the force axis keeps the force along the normal, the others keep the
position). `LinePath` is a straight stroke of ``length`` at ``speed`` along a
direction in the surface's plane, with smooth start and stop: the speed rises along a
quintic smoothstep over ``ramp_time`` (so the acceleration is continuous), cruises, and
falls the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError

__all__ = [
    "CORNER_DEG",
    "CirclePath",
    "LinePath",
    "Path",
    "SurfaceJob",
    "SurfaceSegment",
    "WaypointPath",
    "raster",
    "tool_rotation",
]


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
            plane and normalised by `on_plane()`), (3,).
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
    _along: tuple[float, float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 1e-9:
            raise ConfigError(f"path direction = {self.direction!r}; give a non-zero 3-vector")
        object.__setattr__(self, "direction", d / np.linalg.norm(d))
        # the direction as floats, for the three vectors of each sample (not a field)
        object.__setattr__(self, "_along", tuple(self.direction.tolist()))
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
            raise ConfigError(
                "path direction is along the object's normal; give one along the surface"
            )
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
        x, y, z = self._along  # the products s d, in plain floats: as numpy's, cheaper
        array = np.array
        return (
            array((s * x, s * y, s * z)),
            array((sd * x, sd * y, sd * z)),
            array((sdd * x, sdd * y, sdd * z)),
        )


def _stroke(length: float, speed: float, ramp: float, t: float) -> tuple[float, float, float]:
    """Distance, speed and acceleration at ``t`` of a stop-to-stop smooth stroke."""
    total = length / speed + ramp
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t < ramp:
        a, b, c = _ramp(t / ramp)
        return speed * ramp * a, speed * b, speed / ramp * c
    if t <= total - ramp:
        return 0.5 * speed * ramp + speed * (t - ramp), speed, 0.0
    if t < total:
        a, b, c = _ramp((total - t) / ramp)
        return length - speed * ramp * a, speed * b, -speed / ramp * c
    return length, 0.0, 0.0


@dataclass(frozen=True)
class WaypointPath:
    """Straight strokes between waypoints on the surface, each from rest to rest.

    Waypoints are displacements from the rest point in the surface's tangent plane,
    base frame (3,) each, the first being the origin. Each segment is a smooth stroke
    (as `LinePath`) at ``speed``, slower where a segment is shorter than
    ``speed · ramp_time`` (so that it can start and stop). A raster is a waypoint path:
    `raster()`.

    Attributes:
        points: the waypoints (N, 3) [m], the first (0, 0, 0).
        speed: the cruising speed [m/s], > 0.
        ramp_time: the time to reach the speed, and to stop [s], > 0.
        dwell: the time in force mode before the path starts [s], ≥ 0.
    """

    points: np.ndarray
    speed: float
    ramp_time: float
    dwell: float = 0.5

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.all(np.isfinite(p)):
            raise ConfigError("path waypoints: give at least 2 finite points (N, 3) [m]")
        object.__setattr__(self, "points", p - p[0])
        for name in ("speed", "ramp_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"path {name} = {value!r}; it must be finite and > 0")
        if not (math.isfinite(self.dwell) and self.dwell >= 0):
            raise ConfigError(f"path dwell = {self.dwell!r} s; it must be finite and >= 0")
        lengths = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        if np.any(lengths <= 0.0):
            raise ConfigError("path waypoints: two consecutive waypoints coincide")
        speeds = np.minimum(self.speed, lengths / self.ramp_time)
        times = lengths / speeds + self.ramp_time
        object.__setattr__(self, "_lengths", lengths)
        object.__setattr__(self, "_speeds", speeds)
        object.__setattr__(self, "_starts", np.concatenate(([0.0], np.cumsum(times))))

    @property
    def direction(self) -> np.ndarray:
        """The first segment's direction (the task frame's x), (3,)."""
        d = self.points[1] - self.points[0]
        out: np.ndarray = d / np.linalg.norm(d)
        return out

    @property
    def duration(self) -> float:
        """The path's duration [s] (without the dwell)."""
        return float(self._starts[-1])  # type: ignore[attr-defined]

    def on_plane(self, normal: npt.ArrayLike) -> WaypointPath:
        """This path with its waypoints projected onto the plane of ``normal``."""
        n = np.asarray(normal, dtype=float)
        n = n / np.linalg.norm(n)
        points = self.points - np.outer(self.points @ n, n)
        return WaypointPath(points, self.speed, self.ramp_time, self.dwell)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement [m], velocity [m/s] and acceleration [m/s²] at ``t`` [s]."""
        starts = self._starts  # type: ignore[attr-defined]
        i = int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.points) - 2))
        a, b = self.points[i], self.points[i + 1]
        length = float(self._lengths[i])  # type: ignore[attr-defined]
        s, sd, sdd = _stroke(
            length,
            float(self._speeds[i]),  # type: ignore[attr-defined]
            self.ramp_time,
            t - float(starts[i]),
        )
        d = (b - a) / length
        return a + s * d, sd * d, sdd * d


def raster(
    direction: npt.ArrayLike,
    across: npt.ArrayLike,
    length: float,
    rows: int,
    spacing: float,
    speed: float,
    ramp_time: float,
    dwell: float = 0.5,
) -> WaypointPath:
    """A zig-zag from the rest point: ``rows`` strokes, each stroke and step rest to rest.

    The strokes are ``length`` [m] long along ``direction`` and ``spacing`` [m] apart
    along ``across``.

    Raises:
        ConfigError: fewer than 1 row, or a spacing that is not > 0.
    """
    if not (isinstance(rows, int) and rows >= 1):
        raise ConfigError(f"path rows = {rows!r}; it must be a whole number >= 1")
    if not (math.isfinite(spacing) and spacing > 0):
        raise ConfigError(f"path spacing = {spacing!r} m; it must be finite and > 0")
    u = np.asarray(direction, dtype=float)
    v = np.asarray(across, dtype=float)
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    points = [np.zeros(3)]
    for row in range(rows):
        end = (length if row % 2 == 0 else 0.0) * u + row * spacing * v
        points.append(end)
        if row + 1 < rows:
            points.append(end + spacing * v)
    return WaypointPath(np.array(points), speed, ramp_time, dwell)


@dataclass(frozen=True)
class CirclePath:
    r"""A circle on the surface, from rest to rest, starting along ``direction``.

    It leaves the rest point along ``direction`` (u) and turns towards ``across`` (v):
    displacement $r\sin\theta\,u + r(1 - \cos\theta)\,v$ with θ = s/r, s the arc
    length along a smooth stroke of ``turns`` · 2πr.

    Attributes:
        direction: u, unit, (3,).
        across: v, unit, perpendicular to u, (3,).
        radius: r [m], > 0.
        speed: the cruising speed [m/s], > 0.
        ramp_time: the time to reach the speed, and to stop [s], > 0.
        turns: how many times round, > 0.
        dwell: the time in force mode before the path starts [s], ≥ 0.
    """

    direction: np.ndarray
    across: np.ndarray
    radius: float
    speed: float
    ramp_time: float
    turns: float = 1.0
    dwell: float = 0.5

    def __post_init__(self) -> None:
        for name in ("radius", "speed", "ramp_time", "turns"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"path {name} = {value!r}; it must be finite and > 0")
        if self.speed * self.ramp_time > self.length:
            raise ConfigError(
                f"path: speed x ramp_time exceeds the circle's length "
                f"{self.length:.3g} m; lower the speed or the ramp time"
            )

    @property
    def length(self) -> float:
        """The arc length [m]."""
        return 2.0 * math.pi * self.radius * self.turns

    @property
    def duration(self) -> float:
        """The path's duration [s] (without the dwell)."""
        return self.length / self.speed + self.ramp_time

    def on_plane(self, normal: npt.ArrayLike) -> CirclePath:
        """This path (its axes are built on the surface already)."""
        del normal
        return self

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement [m], velocity [m/s] and acceleration [m/s²] at ``t`` [s]."""
        s, sd, sdd = _stroke(self.length, self.speed, self.ramp_time, t)
        r, theta = self.radius, s / self.radius
        u, v = self.direction, self.across
        c, n = math.cos(theta), math.sin(theta)
        shift = r * n * u + r * (1.0 - c) * v
        tangent = c * u + n * v
        inward = -n * u + c * v  # towards the circle's centre
        return shift, sd * tangent, sdd * tangent + (sd * sd / r) * inward


#: A path along the surface: a straight stroke, strokes between waypoints, or a circle.
Path = LinePath | WaypointPath | CirclePath


#: A polyline turning by more than this [deg] at a waypoint is two strokes, rest to rest.
CORNER_DEG = 20.0


@dataclass(frozen=True)
class SurfaceSegment:
    """One contact segment of a planned job: waypoints on the part, with its normals.

    Attributes:
        points: the waypoints on the part's surface (N, 3) [m], base frame, N ≥ 2.
        normals: the part's outward unit normals there (N, 3).
        speed: this segment's cruising speed [m/s] (a CL file's feed), or None: the job's.
        feeds: a feed per waypoint [m/s] (N,) that the cruise follows (each step between
            two waypoints at the mean of theirs), or None: one speed. A feed schedule
            (`cmffc plan --even-removal`) gives one.
    """

    points: np.ndarray
    normals: np.ndarray
    speed: float | None = None
    feeds: np.ndarray | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        n = np.asarray(self.normals, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.all(np.isfinite(p)):
            raise ConfigError("a path segment needs at least 2 finite waypoints (N, 3) [m]")
        if n.shape != p.shape or not np.all(np.isfinite(n)):
            raise ConfigError("a path segment needs one finite normal per waypoint (N, 3)")
        length = np.linalg.norm(n, axis=1)
        if np.any(length < 1e-9):
            raise ConfigError("a path segment's normal is zero")
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        keep = np.concatenate(([True], steps > 1e-9))  # repeated waypoints merged
        object.__setattr__(self, "points", p[keep])
        object.__setattr__(self, "normals", (n / length[:, None])[keep])
        if self.feeds is not None:
            f = np.asarray(self.feeds, dtype=float)
            if f.shape != (len(p),) or not np.all(np.isfinite(f)) or not np.all(f > 0):
                raise ConfigError(
                    f"a path segment's feeds must be one finite speed > 0 [m/s] per waypoint "
                    f"({len(p)}), got shape {f.shape}"
                )
            object.__setattr__(self, "feeds", f[keep])
        if len(self.points) < 2:
            raise ConfigError("a path segment's waypoints all coincide")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ConfigError(f"a path segment's speed = {self.speed!r} m/s; it must be > 0")

    @property
    def length(self) -> float:
        """The polyline's length [m]."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))


class _Stroke:
    """A run of a segment's polyline without corners, traversed from rest to rest.

    With feeds (a speed per step, (N − 1,)), the stroke's smooth profile runs on a warped
    arc σ, dσ = ds · speed / feed: at cruise σ̇ = speed, and so ṡ = the step's feed.
    """

    def __init__(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        speed: float,
        ramp: float,
        feeds: np.ndarray | None = None,
    ):
        self.points, self.normals = points, normals
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        self.arc = np.concatenate(([0.0], np.cumsum(steps)))
        self.scale = np.ones(len(steps)) if feeds is None else feeds / speed  # ds/dσ per step
        self.warped = np.concatenate(([0.0], np.cumsum(steps / self.scale)))
        self.length = float(self.arc[-1])
        span = float(self.warped[-1])
        self.speed = min(speed, span / ramp)
        self.span = span
        self.ramp = ramp
        self.duration = span / self.speed + ramp

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Point, normal, unit tangent, speed ṡ and acceleration s̈ at ``t`` [s] into it."""
        sigma, sd, sdd = _stroke(self.span, self.speed, self.ramp, t)
        w = self.warped
        i = int(np.clip(np.searchsorted(w, sigma, side="right") - 1, 0, len(w) - 2))
        r = (sigma - w[i]) / (w[i + 1] - w[i])
        a, b = self.points[i], self.points[i + 1]
        n = (1.0 - r) * self.normals[i] + r * self.normals[i + 1]
        tangent = (b - a) / (self.arc[i + 1] - self.arc[i])
        k = float(self.scale[i])
        return a + r * (b - a), n / np.linalg.norm(n), tangent, k * sd, k * sdd


def _strokes(segment: SurfaceSegment, speed: float, ramp: float) -> list[_Stroke]:
    """The segment's polyline cut at its corners (turns over `CORNER_DEG`)."""
    p, n = segment.points, segment.normals
    d = np.diff(p, axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.degrees(np.arccos(np.clip(np.sum(d[:-1] * d[1:], axis=1), -1.0, 1.0)))
    cuts = [0, *(int(i) + 1 for i in np.flatnonzero(turn > CORNER_DEG)), len(p) - 1]
    f = segment.feeds
    steps = None if f is None else 0.5 * (f[:-1] + f[1:])
    return [
        _Stroke(p[a : b + 1], n[a : b + 1], speed, ramp, None if steps is None else steps[a:b])
        for a, b in pairwise(cuts)
    ]


@dataclass(frozen=True)
class SurfaceJob:
    """A planned job: contact segments on the part, and air moves between them.

    Each segment is worked under force control: the tool comes down along the normal of
    its first waypoint, presses, dwells, then follows its waypoints as strokes from rest
    to rest (a turn over `CORNER_DEG` is a stop), at ``speed`` (slower on a stroke
    shorter than ``speed · ramp_time``). Between segments the tool lifts ``clearance``
    along the normal, moves clear of the part at ``air_speed``, and comes down again
    (`cmffc.control.supervisor.JobSupervisor`).

    Attributes:
        segments: the contact segments, in order, ≥ 1.
        speed: the stroke's cruising speed [m/s], > 0.
        ramp_time: the time to reach it, and to stop [s], > 0.
        dwell: the time in force mode before each segment's strokes start [s], ≥ 0.
        clearance: how far the tool lifts off between segments, and how far above the
            next segment's first waypoint its approach starts [m], > 0.
        air_speed: the speed of the moves in the air [m/s], > 0.
        tilt: the tool's lean along the travel direction (a lead angle) [rad], reached
            over each stroke's ramp and taken back over its last.
    """

    segments: tuple[SurfaceSegment, ...]
    speed: float
    ramp_time: float
    dwell: float = 0.5
    clearance: float = 0.01
    air_speed: float = 0.05
    tilt: float = 0.0

    def __post_init__(self) -> None:
        if not self.segments:
            raise ConfigError("a job needs at least one segment")
        for name in ("speed", "ramp_time", "clearance", "air_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"path {name} = {value!r}; it must be finite and > 0")
        if not (math.isfinite(self.dwell) and self.dwell >= 0):
            raise ConfigError(f"path dwell = {self.dwell!r} s; it must be finite and >= 0")
        if not (math.isfinite(self.tilt) and abs(self.tilt) < 0.5 * math.pi):
            raise ConfigError(f"path tilt = {self.tilt!r} rad; it must be below pi/2 in size")
        strokes = [_strokes(s, s.speed or self.speed, self.ramp_time) for s in self.segments]
        object.__setattr__(self, "_strokes", strokes)

    def strokes(self, k: int) -> list[_Stroke]:
        """Segment ``k``'s strokes."""
        out: list[_Stroke] = self._strokes[k]  # type: ignore[attr-defined]
        return out

    def duration(self, k: int) -> float:
        """How long segment ``k``'s strokes take [s] (without its approach and dwell)."""
        return float(sum(s.duration for s in self.strokes(k)))

    def at(
        self, k: int, t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
        """Segment ``k`` at ``t`` [s] into its strokes.

        Returns the point [m] and normal on the part, the unit tangent of travel, the
        speed [m/s] and acceleration [m/s²] along it, and the lean [rad] (the tilt,
        smoothly in and out over each stroke's ramps).
        """
        strokes = self.strokes(k)
        for stroke in strokes:
            if t <= stroke.duration or stroke is strokes[-1]:
                point, normal, tangent, sd, sdd = stroke(t)
                ramp = stroke.ramp
                inside = min(t / ramp, (stroke.duration - t) / ramp, 1.0)
                lean = self.tilt * _smooth(max(0.0, inside))
                return point, normal, tangent, sd, sdd, lean
            t -= stroke.duration
        raise AssertionError("unreachable")  # pragma: no cover

    @property
    def length(self) -> float:
        """The contact segments' total length [m]."""
        return float(sum(s.length for s in self.segments))


def _smooth(r: float) -> float:
    """Quintic smoothstep on [0, 1]."""
    r = min(max(r, 0.0), 1.0)
    return r**3 * (10.0 - 15.0 * r + 6.0 * r * r)


def tool_rotation(start: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The tool's orientation along ``normal``: ``start`` turned the least way to −normal.

    A planned job holds the tool so at each segment's first waypoint (its z axis along
    the inward normal), and the reach study plans every waypoint so.
    """
    from cmffc.model.spatial import minimal_rotation

    start = np.asarray(start, dtype=float)
    out: np.ndarray = minimal_rotation(start[:, 2], -np.asarray(normal, dtype=float)) @ start
    return out

"""The workpiece and the path of a scenario: ``[object]`` and ``[path]`` as objects of a run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cmffc.control.paths import (
    CirclePath,
    LinePath,
    SurfaceJob,
    SurfaceSegment,
    WaypointPath,
    raster,
)
from cmffc.control.paths import Path as Path_
from cmffc.control.planning import Plan, cl_segments, mesh_boundary, mesh_raster, read_cl
from cmffc.exceptions import ConfigError
from cmffc.model.spatial import abc_to_rotation
from cmffc.scenario.schema import Scenario
from cmffc.scenario.shapes import (
    ClSpec,
    HeightFieldSpec,
    MeshBoundarySpec,
    MeshRasterSpec,
    MeshSpec,
    WaypointsSpec,
)
from cmffc.world.heightfield import HeightField, load_heightfield
from cmffc.world.mesh import LoadedMesh, MeshSurface, load_mesh, placed
from cmffc.world.surfaces import Cylinder, Plane, Sphere, Surface

__all__ = [
    "approach_distance",
    "job_of",
    "path_of",
    "plan_of",
    "task_rotation",
    "with_feeds",
    "workpiece",
]


def task_rotation(scenario: Scenario, normal: np.ndarray) -> np.ndarray | None:
    """The task frame's axes (columns, base frame) of ``controller.task_frame``.

    ``"object"``: z into the surface (−normal), x along the path's direction (or base x,
    or base y if x is along the normal) on the surface, y = z × x. ``"base"``: None.
    """
    if scenario.controller.task_frame == "base":
        return None
    z = -np.asarray(normal, dtype=float)
    hints = [np.asarray(scenario.path.direction, float)] if scenario.path else []
    for hint in [*hints, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]:
        x = hint - (hint @ z) * z
        if np.linalg.norm(x) > 1e-6:
            x = x / np.linalg.norm(x)
            return np.column_stack([x, np.cross(z, x), z])
    raise AssertionError("unreachable: base x or y is off any normal")  # pragma: no cover


def path_of(scenario: Scenario, normal: np.ndarray, folder: Path | None) -> Path_ | None:
    """The ``[path]`` of ``scenario`` on the surface of ``normal`` (at the first contact)."""
    p = scenario.path
    if p is None:
        return None
    direction = np.asarray(p.direction, dtype=float)
    if p.shape == "line":
        return LinePath(direction, p.length, p.speed, p.ramp_time, p.dwell)
    n = np.asarray(normal, dtype=float)
    u = direction - (direction @ n) * n
    if not np.linalg.norm(u) > 1e-6:
        raise ConfigError("path direction is along the object's normal; give one along the surface")
    u = u / np.linalg.norm(u)
    v = np.cross(-n, u)  # the task frame's y: z into the surface, x along u
    if p.shape == "circle":
        return CirclePath(u, v, p.radius, p.speed, p.ramp_time, p.turns, p.dwell)
    if p.shape == "raster":
        return raster(u, v, p.length, p.rows, p.spacing, p.speed, p.ramp_time, p.dwell)
    if not isinstance(p, WaypointsSpec):  # planned on a mesh: a job, not a stroke
        return None
    uv = _waypoints((folder or Path.cwd()) / p.file)
    points = np.outer(uv[:, 0], u) + np.outer(uv[:, 1], v)
    return WaypointPath(points, p.speed, p.ramp_time, p.dwell)


def _waypoints(path: Path) -> np.ndarray:
    """The (N, 2) waypoints u, v [m] of a CSV file, the origin prepended if missing."""
    import csv

    if not path.is_file():
        raise ConfigError(f"path.file {str(path)!r} does not exist")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"u", "v"} <= set(rows[0]):
        raise ConfigError(f"{path}: a waypoint file needs the columns u, v [m]")
    try:
        uv = np.array([[float(r["u"]), float(r["v"])] for r in rows])
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: a waypoint is not a number") from None
    if np.linalg.norm(uv[0]) > 0.0:
        uv = np.vstack([[0.0, 0.0], uv])
    return uv


def workpiece(
    scenario: Scenario, start: np.ndarray, direction: np.ndarray, folder: Path | None = None
) -> Surface:
    """The workpiece of ``[object]``: its surface meets the approach ``distance`` away.

    A mesh part is placed by its ``position`` and ``rotation``; the approach line's first
    hit on it is the contact.
    """
    obj = scenario.object
    if isinstance(obj, MeshSpec):
        return _mesh(obj, start, direction, folder)
    contact = start + obj.distance * direction
    material = (obj.stiffness, obj.damping)
    if obj.shape == "sphere":
        center = contact + obj.radius * direction
        return Sphere(center, obj.radius, -direction, *material, friction=obj.friction)
    if obj.shape == "cylinder":
        center = contact + obj.radius * direction
        axis = np.asarray(obj.axis)
        return Cylinder(center, axis, obj.radius, -direction, *material, friction=obj.friction)
    if obj.shape == "heightfield":
        return _heightfield(obj, scenario, contact, direction, folder)
    sub = obj.substrate
    return Plane(
        contact,
        -direction,
        *material,
        layer_depth=sub.depth if sub else None,
        inner_stiffness=sub.stiffness if sub else None,
        inner_damping=sub.damping if sub else None,
        friction=obj.friction,
    )


def _heightfield(
    obj: HeightFieldSpec,
    scenario: Scenario,
    contact: np.ndarray,
    direction: np.ndarray,
    folder: Path | None,
) -> HeightField:
    """The ``[object]`` height field, its surface at u = v = 0 on the approach's contact point."""
    from scipy.interpolate import RectBivariateSpline

    u, v, height = load_heightfield((folder or Path.cwd()) / obj.file)
    normal = -direction
    hints = [np.asarray(obj.u_axis, float)] if obj.u_axis else [np.eye(3)[0], np.eye(3)[1]]
    axis = next((h for h in hints if np.linalg.norm(h - (h @ normal) * normal) > 1e-6), hints[0])
    if u.size >= 4 and v.size >= 4 and u[0] <= 0.0 <= u[-1] and v[0] <= 0.0 <= v[-1]:
        # the spline is linear in the heights: shifting them shifts the surface
        height = height - float(RectBivariateSpline(u, v, height, kx=3, ky=3, s=0).ev(0.0, 0.0))
    field = HeightField(
        u, v, height, contact, normal, axis, obj.stiffness, obj.damping, friction=obj.friction
    )
    _check_on_grid(scenario, field, folder)
    return field


def _check_on_grid(scenario: Scenario, field: HeightField, folder: Path | None) -> None:
    """Refuse a path that leaves the height field's grid (there is no part there)."""
    path = path_of(scenario, field.normal, folder)
    if path is None:
        return
    for t in np.linspace(0.0, path.duration, 400):
        shift = path(float(t))[0]
        u, v = (field.coordinates(field.point + shift)[:2]).tolist()
        if not field.contains(u, v):
            raise ConfigError(
                f"[path] leaves the height field at u = {u:.4f} m, v = {v:.4f} m (t = "
                f"{t:.2f} s into the stroke); the grid covers u in [{field.grid_u[0]:g}, "
                f"{field.grid_u[-1]:g}] m, v in [{field.grid_v[0]:g}, {field.grid_v[-1]:g}] m"
            )


_LOADED: dict[tuple[str, int, int, str], LoadedMesh] = {}


def _mesh(obj: MeshSpec, start: np.ndarray, direction: np.ndarray, folder: Path | None) -> Surface:
    """The ``[object]`` mesh part, read once per file (a sweep builds it again and again)."""
    file = ((folder or Path.cwd()) / obj.file).resolve()
    stat = file.stat() if file.is_file() else None
    key = (str(file), stat.st_mtime_ns if stat else 0, stat.st_size if stat else 0, obj.units)
    loaded = _LOADED.get(key)
    if loaded is None:
        loaded = load_mesh(file, obj.units)
        if len(_LOADED) > 8:
            _LOADED.clear()
        _LOADED[key] = loaded
    rotation = abc_to_rotation(*obj.rotation)
    sub = obj.substrate
    surface = MeshSurface(
        placed(loaded.vertices, obj.position, rotation),
        loaded.faces,
        start,
        direction,
        obj.stiffness,
        obj.damping,
        friction=obj.friction,
        feature_angle=obj.feature_angle,
        layer_depth=sub.depth if sub else None,
        inner_stiffness=sub.stiffness if sub else None,
        inner_damping=sub.damping if sub else None,
        name=f"object.file {obj.file!r}",
    )
    surface.notes = loaded.notes
    return surface


def approach_distance(scenario: Scenario, surface: Surface, start: np.ndarray) -> float:
    """The gap [m] from the start tool point to the surface along the approach.

    ``object.distance``, or for a mesh part the distance to the approach line's first hit.
    """
    obj = scenario.object
    if isinstance(obj, MeshSpec):
        return float(np.linalg.norm(surface.point - np.asarray(start, dtype=float)))
    return float(obj.distance)


def plan_of(scenario: Scenario, surface: Surface, folder: Path | None = None) -> Plan | None:
    """The planned path of ``[path]`` on a mesh part (rows, outline or CL data), or None.

    Raises:
        ConfigError: what the planner or the CL reader refuses.
    """
    p, obj = scenario.path, scenario.object
    if not isinstance(p, MeshRasterSpec | MeshBoundarySpec | ClSpec):
        return None
    if not (isinstance(obj, MeshSpec) and isinstance(surface, MeshSurface)):
        raise ConfigError(f"path.shape = {p.shape!r} needs object.shape = 'mesh'")
    key = (p.model_dump_json(), obj.model_dump_json(), str(folder))
    for known, plan in _PLANS:  # a build plans once: the supervisor and the reach share it
        if known[0] is surface and known[1] == key:
            return plan
    plan = _plan(p, obj, surface, folder)
    _PLANS.insert(0, ((surface, key), plan))
    del _PLANS[4:]
    return plan


_PLANS: list[tuple[tuple[Surface, tuple[str, str, str]], Plan]] = []


def _plan(
    p: MeshRasterSpec | MeshBoundarySpec | ClSpec,
    obj: MeshSpec,
    surface: MeshSurface,
    folder: Path | None,
) -> Plan:
    if isinstance(p, MeshRasterSpec):
        return mesh_raster(
            surface,
            obj.direction,
            p.direction,
            p.spacing,
            p.point_spacing,
            margin=p.margin,
            region_angle=p.region_angle,
            around_holes=p.around_holes,
        )
    if isinstance(p, MeshBoundarySpec):
        return mesh_boundary(
            surface, obj.direction, p.point_spacing, margin=p.margin, region_angle=p.region_angle
        )
    file = (folder or Path.cwd()) / p.file
    cl = read_cl(file)
    rotation = abc_to_rotation(*obj.rotation)
    segments = cl_segments(cl, surface, rotation, obj.position, str(file))
    return Plan(tuple(segments))


def job_of(scenario: Scenario, surface: Surface, folder: Path | None = None) -> SurfaceJob | None:
    """The job of a planned ``[path]`` (its segments and timing), or None for a stroke."""
    plan = plan_of(scenario, surface, folder)
    p = scenario.path
    if plan is None or p is None:
        return None
    assert isinstance(p, MeshRasterSpec | MeshBoundarySpec | ClSpec)
    segments = plan.segments
    if p.feeds is not None:
        segments = with_feeds(segments, (folder or Path.cwd()) / p.feeds)
    return SurfaceJob(
        segments,
        p.speed,
        p.ramp_time,
        p.dwell,
        p.clearance,
        p.air_speed,
        math.radians(p.tilt),
    )


def with_feeds(segments: tuple[SurfaceSegment, ...], file: Path) -> tuple[SurfaceSegment, ...]:
    """The segments with the feeds of ``file`` (``path.feeds``: segment, waypoint, speed).

    Raises:
        ConfigError: a missing file, a bad value, or feeds that do not match the plan's
            waypoints one for one (the part or the plan changed since they were written).
    """
    import csv
    from dataclasses import replace

    if not file.is_file():
        raise ConfigError(f"path.feeds {str(file)!r} does not exist")
    rows = list(csv.DictReader(file.read_text().splitlines()))
    if not rows or not {"segment", "waypoint", "speed"} <= set(rows[0]):
        raise ConfigError(f"path.feeds {str(file)!r} needs the columns segment, waypoint, speed")
    feeds: list[list[float]] = [[] for _ in segments]
    for line, row in enumerate(rows, start=2):
        try:
            k, j, v = int(row["segment"]), int(row["waypoint"]), float(row["speed"])
        except (TypeError, ValueError):
            raise ConfigError(
                f"{file}:{line}: segment, waypoint and speed must be numbers"
            ) from None
        if not (0 <= k < len(segments)) or j != len(feeds[k]):
            raise ConfigError(
                f"{file}:{line}: segment {k}, waypoint {j} is not the plan's next waypoint; "
                "the feeds were written for another plan (run cmffc plan --even-removal again)"
            )
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{file}:{line}: speed = {row['speed']!r} m/s; it must be > 0")
        feeds[k].append(v)
    for k, (seg, f) in enumerate(zip(segments, feeds, strict=True)):
        if len(f) != len(seg.points):
            raise ConfigError(
                f"path.feeds {str(file)!r} gives segment {k} {len(f)} feeds for its "
                f"{len(seg.points)} waypoints; the feeds were written for another plan"
            )
    return tuple(replace(s, feeds=np.array(f)) for s, f in zip(segments, feeds, strict=True))

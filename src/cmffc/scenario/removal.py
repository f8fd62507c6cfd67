"""A scenario's removal: its ``[process]`` read, its part's sites, its log's map.

The worked region the statistics are taken over (`cmffc.analysis.removal.Sites.region`):

- the sites within half the rows' spacing of the contact's track for a raster
  (``raster``, ``mesh-raster``), within half the contact radius for any other path;
- on a mesh part also only the vertices of the region's faces (those facing the approach
  within ``path.region_angle``, 80° by default), ``path.margin`` inside its edge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from cmffc.analysis.removal import LOG_COLUMNS, Process, RemovalMap, Sites, grid_sites
from cmffc.analysis.removal import mesh_sites as _mesh_sites
from cmffc.analysis.removal import removal as _removal
from cmffc.control.planning import _boundary_edges, _distance_to_segments, region_faces
from cmffc.exceptions import ConfigError
from cmffc.scenario.schema import Scenario
from cmffc.scenario.shapes import MeshBoundarySpec, MeshRasterSpec, RasterSpec
from cmffc.world.mesh import MeshSurface
from cmffc.world.surfaces import Surface

__all__ = ["RPM", "mesh_sites", "process_of", "removal_of"]

#: One revolution per minute [rad/s].
RPM = 2.0 * math.pi / 60.0


def process_of(scenario: Scenario) -> Process | None:
    """The scenario's removal process in SI units, or None without ``[process]``."""
    p = scenario.process
    if p is None:
        return None
    threshold = p.contact_threshold
    if threshold is None:
        threshold = scenario.controller.contact_threshold
    return Process(
        preston=p.preston,
        pad=p.pad,
        pad_radius=p.pad_radius or 0.0,
        ball_radius=p.ball_radius or 0.0,
        effective_modulus=p.effective_modulus(),
        spindle_speed=p.spindle_speed * RPM,
        orbit_eccentricity=p.orbit_eccentricity,
        orbit_speed=p.orbit_speed * RPM,
        target_depth=p.target_depth,
        contact_threshold=threshold,
    )


def _band(scenario: Scenario, process: Process) -> float:
    """How far from the track the worked region reaches [m]."""
    path = scenario.path
    if isinstance(path, RasterSpec | MeshRasterSpec):
        return 0.5 * path.spacing
    return 0.5 * process.contact_radius(scenario.controller.desired_force)


def mesh_sites(scenario: Scenario, surface: MeshSurface) -> Sites:
    """A mesh part's sites, its region the planned one (``path.margin`` inside its edge)."""
    path = scenario.path
    angle, margin = 80.0, 0.0
    if isinstance(path, MeshRasterSpec | MeshBoundarySpec):
        angle, margin = path.region_angle, path.margin
    faces = region_faces(surface, scenario.object.direction, angle)
    on = np.zeros(len(surface.vertices), dtype=bool)
    on[surface.faces[faces].ravel()] = True
    if margin > 0.0:
        inside = _distance_to_segments(surface.vertices[on], _boundary_edges(surface, faces))
        on[np.flatnonzero(on)[inside < margin - 1e-9]] = False
    return _mesh_sites(surface.vertices, surface.faces, surface.corner_normals, on)


def _feet(surface: Surface, columns: Mapping[str, np.ndarray], threshold: float) -> np.ndarray:
    """The contact points of the log's samples in contact [m], (K, 3)."""
    force = np.asarray(columns["contact_force"], dtype=float)
    position = np.stack([np.asarray(columns[c], dtype=float) for c in LOG_COLUMNS[2:]], axis=1)
    out = []
    for x in position[np.isfinite(force) & (force > threshold)]:
        out.append(x + surface.penetration(x) * surface.surface_normal(x))
    return np.array(out).reshape(-1, 3)


def removal_of(
    scenario: Scenario,
    surface: Surface,
    columns: Mapping[str, np.ndarray],
    source: str = "the log",
    snapshots: int = 0,
) -> RemovalMap | None:
    """The removal map of a logged run of ``scenario`` on ``surface``, or None.

    The log's columns (`cmffc.analysis.removal.LOG_COLUMNS`) are a force CSV's or a robot
    session's. None without ``[process]``. ``snapshots``: as
    `cmffc.analysis.removal.removal`'s.

    Raises:
        ConfigError: a log without the columns removal needs, or with no sample in
            contact.
    """
    process = process_of(scenario)
    if process is None:
        return None
    missing = [c for c in LOG_COLUMNS if c not in columns]
    if missing:
        raise ConfigError(
            f"{source} has no column {', '.join(missing)}; removal needs {', '.join(LOG_COLUMNS)}"
        )
    if isinstance(surface, MeshSurface):
        sites = mesh_sites(scenario, surface)
    else:
        feet = _feet(surface, columns, process.contact_threshold)
        if len(feet) == 0:
            raise ConfigError(
                f"{source}: no sample with a contact force above "
                f"{process.contact_threshold:g} N; nothing was removed"
            )
        force = np.asarray(columns["contact_force"], dtype=float)
        biggest = process.contact_radius(float(np.nanmax(force)))
        nominal = process.contact_radius(scenario.controller.desired_force)
        given = scenario.process.resolution if scenario.process else None
        spacing = given or 0.25 * nominal
        if spacing > 0.5 * nominal:
            raise ConfigError(
                f"process.resolution = {spacing:g} m is coarser than half the contact radius "
                f"({nominal:g} m at the desired force): the map would not resolve the "
                f"contact; use at most {0.5 * nominal:g} m"
            )
        facing = np.mean([surface.surface_normal(f) for f in feet[:: max(1, len(feet) // 200)]], 0)
        reach = biggest + process.orbit_eccentricity + 2.0 * spacing
        sites = grid_sites(surface, feet, facing, spacing, reach)
    result = _removal(columns, surface, process, sites, source, snapshots)
    return replace(result, sites=result.sites.within(result.track, _band(scenario, process)))

r"""What a job removes from the part: Preston's law over the contact, sample by sample.

The local removal rate is Preston's law,

$$\dot h(x) = k_p \, p(x) \, v_{rel}(x),$$

with ``k_p`` [m²/N] the process's coefficient, ``p`` [Pa] the contact pressure and
``v_rel`` [m/s] the speed of the tool's face over the part at ``x``. At every logged
sample in contact (force above `Process.contact_threshold`) the pressure is spread over
the contact around the contact point (the tool point carried back onto the surface along
its normal):

- a flat pad of radius ``a``: uniform, ``F/(π a²)``;
- a ball of radius ``R`` (Hertz): ``a = (3 F R / 4 E*)^(1/3)``,
  ``p(r) = p0 √(1 − r²/a²)``, ``p0 = 3F/(2π a²)``, with
  ``1/E* = (1 − ν_pad²)/E_pad + (1 − ν_part²)/E_part``.

The pressure is normalised on the points that carry it, so that it sums to the measured
force ``F``: where the pad overhangs the part's edge the force is carried by the part of
the pad still on it (the classic edge over-polish), and the volume a sample removes is
``k_p F v̄_rel Δt`` whatever the points' spacing (``v̄_rel`` the pressure-weighted mean
speed). The relative speed is the contact point's tangential speed along the path, plus a
spindle's ``ω × r`` about the tool's axis, plus an orbit (eccentricity ``e`` at speed
``ω_o``), averaged over the orbit's phase (the orbit turns much faster than the tool moves
along the path: its pad centre is offset by ``e`` and moves at ``e ω_o`` round the circle).

Removal is computed on points of the part with their share of its area: a mesh part's
vertices, or a grid on the part's other shapes (`grid_sites`). The log read is the force
CSV's (or a robot session's) columns ``t``, ``contact_force`` and ``actual_x, actual_y,
actual_z``: `cmffc simulate` and ``cmffc removal LOG`` run this one computation on the
same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cmffc.exceptions import CmffcError, ConfigError
from cmffc.world.surfaces import Surface

__all__ = [
    "LOG_COLUMNS",
    "ORBIT_PHASES",
    "Process",
    "RemovalMap",
    "RemovalSummary",
    "Sites",
    "grid_sites",
    "mesh_sites",
    "removal",
]

#: The log columns removal reads (the force CSV's and a robot session's).
LOG_COLUMNS = ("t", "contact_force", "actual_x", "actual_y", "actual_z")

#: The orbit's phases averaged per sample.
ORBIT_PHASES = 12


@dataclass(frozen=True)
class Process:
    """The removal process: Preston's coefficient, the tool's contact and its motion.

    Attributes:
        preston: Preston's coefficient k_p [m²/N] (removal rate per pressure and speed).
        pad: "flat" (uniform pressure over a disc) or "ball" (Hertz).
        pad_radius: the flat pad's radius [m].
        ball_radius: the ball's radius [m].
        effective_modulus: the ball contact's E* [Pa].
        spindle_speed: the tool's spin about its axis [rad/s].
        orbit_eccentricity: the orbit's radius [m].
        orbit_speed: the orbit's angular speed [rad/s].
        target_depth: the depth the job should remove [m], or None.
        contact_threshold: samples with a force above this [N] remove material.
    """

    preston: float
    pad: Literal["flat", "ball"]
    pad_radius: float = 0.0
    ball_radius: float = 0.0
    effective_modulus: float = 0.0
    spindle_speed: float = 0.0
    orbit_eccentricity: float = 0.0
    orbit_speed: float = 0.0
    target_depth: float | None = None
    contact_threshold: float = 0.5

    def __post_init__(self) -> None:
        """Check the values (a `Process` made in code is checked as one from a file)."""
        checks = {
            "preston": self.preston > 0,
            "pad_radius": self.pad != "flat" or self.pad_radius > 0,
            "ball_radius": self.pad != "ball" or self.ball_radius > 0,
            "effective_modulus": self.pad != "ball" or self.effective_modulus > 0,
            "spindle_speed": self.spindle_speed >= 0,
            "orbit_eccentricity": self.orbit_eccentricity >= 0,
            "orbit_speed": self.orbit_speed >= 0,
            "contact_threshold": self.contact_threshold >= 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ConfigError(f"process.{name} = {value!r} is not allowed for pad {self.pad!r}")
        if self.pad not in ("flat", "ball"):
            raise ConfigError(f"process.pad = {self.pad!r}; allowed: 'flat', 'ball'")

    def contact_radius(self, force: float) -> float:
        """The contact's radius [m] at normal force ``force`` [N]."""
        if self.pad == "flat":
            return self.pad_radius
        squeeze = 3.0 * max(force, 0.0) * self.ball_radius / (4.0 * self.effective_modulus)
        return float(squeeze ** (1.0 / 3.0))


@dataclass(frozen=True)
class Sites:
    """The points of the part where removal is computed.

    Attributes:
        points: base frame [m], (N, 3).
        normals: outward unit normals, (N, 3).
        area: each point's share of the surface [m²], (N,).
        spacing: their typical distance apart [m] (the flat pad's rim is smoothed over it).
        region: the points the statistics are taken over (the worked region), (N,) bool.
        faces: a mesh part's faces over the points (M, 3), or None for a grid.
    """

    points: np.ndarray
    normals: np.ndarray
    area: np.ndarray
    spacing: float
    region: np.ndarray
    faces: np.ndarray | None = None

    def within(self, track: np.ndarray, band: float) -> Sites:
        """These sites with the region cut to those within ``band`` [m] of ``track``."""
        from scipy.spatial import cKDTree

        if len(track) == 0:
            return replace(self, region=np.zeros(len(self.points), dtype=bool))
        distance, _ = cKDTree(track).query(self.points, distance_upper_bound=band)
        return replace(self, region=self.region & np.isfinite(distance))


def mesh_sites(
    points: np.ndarray, faces: np.ndarray, corner_normals: np.ndarray, region: np.ndarray
) -> Sites:
    """A mesh part's vertices, split at its sharp edges, with their share of its area.

    A vertex on a sharp edge (a box's, a hole's rim) is one site on each side of it, with
    that side's normal and a third of that side's adjacent faces' area: its top is not
    credited with the wall's area.

    Args:
        points: the vertices, base frame [m], (N, 3).
        faces: vertex indices, (M, 3).
        corner_normals: each face corner's normal (smooth within a side, split at sharp
            edges), (M, 3, 3).
        region: the worked vertices, (N,) bool.
    """
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    face_area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    vertex = faces.reshape(-1)
    normal = corner_normals.reshape(-1, 3)
    key = np.concatenate([vertex[:, None], np.round(normal * 1e6).astype(np.int64)], axis=1)
    _, site, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    area = np.zeros(len(site))
    np.add.at(area, inverse, np.repeat(face_area / 3.0, 3))
    site_faces = inverse.reshape(-1, 3)
    edges = np.linalg.norm(b - a, axis=1)
    region = np.asarray(region, dtype=bool)[vertex[site]]
    return Sites(
        points[vertex[site]], normal[site], area, float(np.median(edges)), region, site_faces
    )


def grid_sites(
    surface: Surface, feet: np.ndarray, facing: np.ndarray, spacing: float, reach: float
) -> Sites:
    """A square grid ``spacing`` [m] apart on the part, seen along ``facing``.

    The grid covers the contact points ``feet`` (N, 3) and ``reach`` [m] round them, on the
    plane across ``facing`` (the mean contact normal); each grid point is carried along
    −``facing`` onto the surface (Newton on the signed depth), its area the cell's over the
    cosine between its normal and ``facing``. Points the line misses, or where the surface
    turns more than 78° from ``facing``, are left out.
    """
    w = facing / np.linalg.norm(facing)
    u = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    fu, fv = feet @ u, feet @ v
    n_u = max(2, math.ceil((np.ptp(fu) + 2 * reach) / spacing) + 1)
    n_v = max(2, math.ceil((np.ptp(fv) + 2 * reach) / spacing) + 1)
    if n_u * n_v > 4_000_000:
        raise ConfigError(
            f"process.resolution = {spacing:g} m gives {n_u} x {n_v} grid points over the "
            "worked region; choose a coarser one"
        )
    # on the lattice of multiples of the spacing: two logs of one job share their sites
    gu = spacing * (math.floor((fu.min() - reach) / spacing) + np.arange(n_u + 1))
    gv = spacing * (math.floor((fv.min() - reach) / spacing) + np.arange(n_v + 1))
    uu, vv = np.meshgrid(gu, gv, indexing="ij")
    top = float(np.max(feet @ w)) + reach
    start = uu.reshape(-1, 1) * u + vv.reshape(-1, 1) * v + top * w
    points, normals, keep = [], [], []
    for g in start:
        s, ok, n = 0.0, False, w
        for _ in range(8):
            x = g - s * w
            depth = surface.penetration(x)
            if not math.isfinite(depth):
                break
            n = surface.surface_normal(x)
            slope = float(n @ w)
            if slope < 0.2:
                break
            s -= depth / slope
            if abs(depth) < 1e-10:
                ok = True
                break
        keep.append(ok)
        points.append(g - s * w)
        normals.append(n)
    mask = np.array(keep)
    p, n = np.array(points)[mask], np.array(normals)[mask]
    area = spacing**2 / np.clip(n @ w, 0.2, 1.0)
    return Sites(p, n, area, spacing, np.ones(len(p), dtype=bool))


@dataclass(frozen=True)
class RemovalSummary:
    """The removal metrics over the worked region.

    Attributes:
        removed_volume: the volume removed from the whole part [m³].
        removal_mean: the area-weighted mean depth over the region [m].
        removal_std_percent: the depth's standard deviation over its mean [%].
        coverage_percent: the share of the region's area with depth ≥ half the mean [%].
        target_error_percent: the depth's RMS difference from the target, over the target
            [%], or None without a target.
    """

    removed_volume: float
    removal_mean: float
    removal_std_percent: float
    coverage_percent: float
    target_error_percent: float | None

    def rows(self) -> list[tuple[str, float | None]]:
        """The metrics as (key, value) rows, in the summary's order."""
        return [(k, getattr(self, k)) for k in self.__dataclass_fields__]


@dataclass(frozen=True)
class RemovalMap:
    """The depth removed at each site, and where the tool went.

    Attributes:
        sites: the points, normals, areas and region.
        depth: the depth removed [m], (N,).
        track: the contact points of the samples in contact, base frame [m], (K, 3).
        track_volume: each of those samples' removed volume k_p·F·v̄_rel·Δt [m³], (K,).
        facing: the mean contact normal, (3,): the direction the map is seen from.
        target_depth: the process's target [m], or None.
        history: the depth as it grew: (time [s], depth [m] (N,)) pairs, when asked for.
    """

    sites: Sites
    depth: np.ndarray
    track: np.ndarray
    track_volume: np.ndarray
    facing: np.ndarray
    target_depth: float | None
    history: tuple[tuple[float, np.ndarray], ...] = ()

    def plot(self, title: str = "") -> Any:
        """The map in colour over the part, with the contact's track (a matplotlib figure)."""
        from cmffc.analysis.plotting import plot_removal

        s = self.sites
        return plot_removal(s.points, self.depth, s.region, self.facing, self.track, s.faces, title)

    def summary(self) -> RemovalSummary:
        """The metrics over the region (see `RemovalSummary`)."""
        region, area = self.sites.region, self.sites.area
        volume = float(np.sum(self.depth * area))
        if not np.any(region) or not np.sum(area[region]) > 0:
            return RemovalSummary(volume, 0.0, math.nan, 0.0, None)
        a, d = area[region], self.depth[region]
        mean = float(np.sum(a * d) / np.sum(a))
        std = float(np.sqrt(np.sum(a * (d - mean) ** 2) / np.sum(a)))
        covered = float(np.sum(a[d >= 0.5 * mean]) / np.sum(a)) if mean > 0 else 0.0
        target = None
        if self.target_depth is not None:
            rms = float(np.sqrt(np.sum(a * (d - self.target_depth) ** 2) / np.sum(a)))
            target = 100.0 * rms / self.target_depth
        std_percent = 100.0 * std / mean if mean > 0 else math.nan
        return RemovalSummary(volume, mean, std_percent, 100.0 * covered, target)

    def to_npz(self, path: str | Path) -> Path:
        """Write ``points``, ``normals``, ``area`` and ``depth`` (and ``region``) as .npz."""
        path = Path(path)
        tmp = path.with_name(f".{path.stem}.tmp.npz")
        np.savez(
            tmp,
            points=self.sites.points,
            normals=self.sites.normals,
            area=self.sites.area,
            depth=self.depth,
            region=self.sites.region,
        )
        tmp.replace(path)
        return path


def _log(columns: Mapping[str, np.ndarray], source: str) -> tuple[np.ndarray, ...]:
    missing = [c for c in LOG_COLUMNS if c not in columns]
    if missing:
        raise ConfigError(
            f"{source} has no column {', '.join(missing)}; removal needs {', '.join(LOG_COLUMNS)}"
        )
    t = np.asarray(columns["t"], dtype=float)
    force = np.asarray(columns["contact_force"], dtype=float)
    position = np.stack([np.asarray(columns[c], dtype=float) for c in LOG_COLUMNS[2:]], axis=1)
    if t.size < 2:
        raise ConfigError(f"{source} has {t.size} samples; removal needs at least 2")
    if not np.all(np.diff(t) > 0):
        raise ConfigError(f"{source}: the times t do not increase")
    return t, force, position


def _pressure(process: Process, r: np.ndarray, radius: float, rim: float) -> np.ndarray:
    """The pressure's shape at distances ``r`` [m] from the contact's centre (unscaled)."""
    if process.pad == "flat":
        # the disc's rim smoothed over one site spacing: the share of each site's cell
        # under the disc, so that a site's depth is its cell's mean
        flat: np.ndarray = np.clip((radius - r) / rim + 0.5, 0.0, 1.0)
        return flat
    ball: np.ndarray = np.sqrt(np.clip(1.0 - (r / radius) ** 2, 0.0, None))
    return ball


class _Contact:
    """The removal rate of one contact over the sites near it (the per-sample kernel)."""

    def __init__(self, process: Process, sites: Sites) -> None:
        from scipy.spatial import cKDTree

        self.process, self.sites = process, sites
        self.tree = cKDTree(sites.points)
        phases = ORBIT_PHASES if process.orbit_eccentricity > 0.0 else 1
        self.angles = 2.0 * np.pi * np.arange(phases) / phases
        self.rim = sites.spacing

    def rate(
        self, foot: np.ndarray, n: np.ndarray, v: np.ndarray, force: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The sites under a contact at ``foot`` and their removal rates [m/s].

        Args:
            foot: the contact point [m], (3,).
            n: the outward normal there, (3,).
            v: the contact point's velocity along the surface [m/s], (3,).
            force: the normal force [N].

        Returns the sites' indices (empty if none lies under the contact) and the rates.
        """
        process, sites, rim = self.process, self.sites, self.rim
        e, wo, ws = process.orbit_eccentricity, process.orbit_speed, process.spindle_speed
        radius = process.contact_radius(force)
        near = np.asarray(self.tree.query_ball_point(foot, radius + e + rim), dtype=np.int64)
        if near.size:
            near = near[sites.normals[near] @ n > 0.5]  # this side of the part
        if near.size == 0:
            return near, np.zeros(0)
        d = sites.points[near] - foot
        d -= np.outer(d @ n, n)
        a1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a1 /= np.linalg.norm(a1)
        a2 = np.cross(n, a1)
        rate = np.zeros(near.size)
        phases = len(self.angles)
        for phi in self.angles:
            offset = e * (math.cos(phi) * a1 + math.sin(phi) * a2)
            orbit = e * wo * (-math.sin(phi) * a1 + math.cos(phi) * a2)
            rel = d - offset
            shape = _pressure(process, np.linalg.norm(rel, axis=1), radius, rim)
            carried = float(shape @ sites.area[near])
            if not carried > 0.0:  # a contact smaller than the sites' spacing
                shape = np.zeros(near.size)
                shape[np.argmin(np.linalg.norm(rel, axis=1))] = 1.0
                carried = float(shape @ sites.area[near])
            pressure = shape * (force / carried)
            speed = np.linalg.norm(v + orbit + ws * np.cross(n, rel), axis=1)
            rate += process.preston * pressure * speed / phases
        return near, rate


def removal(
    columns: Mapping[str, np.ndarray],
    surface: Surface,
    process: Process,
    sites: Sites,
    source: str = "the log",
    snapshots: int = 0,
) -> RemovalMap:
    """The depth the logged job removed at each site (see the module doc).

    Args:
        columns: the log's columns by name (at least `LOG_COLUMNS`).
        surface: the part.
        process: Preston's coefficient, the pad and its motion.
        sites: where the depth is computed.
        source: the log's name for messages.
        snapshots: how many times to keep the depth as it grows (evenly over the log's
            time; 0: none), for a recording.

    Raises:
        ConfigError: a log without the columns, or with times that do not increase.
        CmffcError: a contact that falls outside the sites (they do not cover the part
            worked).
    """
    t, force, position = _log(columns, source)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    velocity = np.gradient(position, t, axis=0)
    contact = np.flatnonzero(np.isfinite(force) & (force > process.contact_threshold))
    kernel = _Contact(process, sites)
    depth = np.zeros(len(sites.points))
    track = np.empty((len(contact), 3))
    volumes = np.empty(len(contact))
    facing = np.zeros(3)
    history: list[tuple[float, np.ndarray]] = []
    marks = list(np.linspace(t[0], t[-1], snapshots + 1)[1:]) if snapshots > 0 else []
    for m, k in enumerate(contact):
        while marks and t[k] > marks[0]:
            history.append((float(marks.pop(0)), depth.copy()))
        x = position[k]
        n = surface.surface_normal(x)
        foot = x + surface.penetration(x) * n
        track[m] = foot
        facing += n
        v = velocity[k] - (velocity[k] @ n) * n
        near, rate = kernel.rate(foot, n, v, float(force[k]))
        if near.size == 0:
            raise CmffcError(
                f"{source}: the contact at t = {t[k]:g} s, {foot.round(4).tolist()} m, is off "
                "the part's sites: they do not cover the part the job worked"
            )
        depth[near] += rate * dt[k]
        volumes[m] = float(rate @ sites.area[near]) * dt[k]
    history += [(float(mark), depth.copy()) for mark in marks]
    if not np.linalg.norm(facing) > 0.0:
        facing = sites.normals.mean(axis=0)
    facing /= np.linalg.norm(facing)
    return RemovalMap(sites, depth, track, volumes, facing, process.target_depth, tuple(history))

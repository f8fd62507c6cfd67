r"""Paths planned on a part: rows sliced from its mesh, its outline, or a CAM's CL data.

**Rows** (`mesh_raster`), as ROS-Industrial's noether plans them: parallel planes
``spacing`` apart across the stroke direction cut the worked region of the mesh; each
cut is a row, split where it crosses a hole or leaves the region (and kept ``margin``
inside the region's edge); rows are resampled every ``point_spacing`` along their
length, moved onto the smooth surface (`cmffc.world.mesh.MeshSurface.foot`), and ordered
as a snake, every other row reversed. Neighbouring rows are joined in contact where the
step across stays on the region. With a ``margin``, a row cut at a hole goes on around
it, ``margin`` from its edge, the shorter way (at most π/2 times the straight step, a
half circle over the cut): the band along the hole is worked rather than skipped.
Elsewhere (a gap, a hole without a margin, where a point tool would fall in) the job
lifts off and comes down again: each run in contact is a segment
(`cmffc.control.paths.SurfaceSegment`).

**The outline** (`mesh_boundary`): one pass along each loop of the region's edge (the
outer edge first, then the holes), ``margin`` inside it.

**CL data** (`read_cl`): the tool path a CAM system wrote, as APT/ISO 4343-style records
(``GOTO/x,y,z[,i,j,k]``, ``RAPID``, ``FEDRAT``, ``UNITS``, ``MULTAX``, ``END``/``FINI``) or
as a CSV of ``x, y, z, i, j, k``. The tool vector (i, j, k) points from the part up the
tool: it is the normal the tool presses along.

The region of a part is the set of its faces whose normals lie within ``region_angle``
of the direction facing the approach (80° by default).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cmffc.control.paths import SurfaceSegment
from cmffc.exceptions import ConfigError
from cmffc.world.mesh import MeshSurface

__all__ = [
    "CL_DISTANCE",
    "EDGE_TOLERANCE",
    "ClPath",
    "Plan",
    "cl_segments",
    "mesh_boundary",
    "mesh_raster",
    "read_cl",
    "region_faces",
]

#: A CL point further than this [m] from the part is refused.
CL_DISTANCE = 1e-3

#: A point this near [m] the region's edge is on it (`_kept`).
EDGE_TOLERANCE = 2.5e-4


@dataclass(frozen=True)
class Plan:
    """A planned path: its contact segments, and how the rows were cut.

    Attributes:
        segments: the contact segments in working order.
        rows: how many rows (cuts) the region gave (0 for an outline).
        row_offsets: each row's plane offset across the stroke direction [m].
        across: the unit vector across the rows (the cutting planes' normal), (3,).
    """

    segments: tuple[SurfaceSegment, ...]
    rows: int = 0
    row_offsets: tuple[float, ...] = ()
    across: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def length(self) -> float:
        """The contact segments' total length [m]."""
        return float(sum(s.length for s in self.segments))

    @property
    def waypoints(self) -> int:
        """How many waypoints the segments have."""
        return int(sum(len(s.points) for s in self.segments))


def region_faces(surface: MeshSurface, direction: npt.ArrayLike, region_angle: float) -> np.ndarray:
    """The faces whose normals lie within ``region_angle`` [deg] of −``direction``, (M,) bool."""
    if not (math.isfinite(region_angle) and 0.0 < region_angle <= 90.0):
        raise ConfigError(f"path.region_angle = {region_angle!r} deg; allowed: (0, 90]")
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    mask: np.ndarray = surface.face_normals @ -d >= math.cos(math.radians(region_angle))
    return mask


def _boundary_edges(surface: MeshSurface, region: np.ndarray) -> np.ndarray:
    """The region's edge as segments (E, 2, 3) [m]: edges with a region face on one side only."""
    return _boundary(surface, region)[0]


def _boundary(surface: MeshSurface, region: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The region's edge segments (E, 2, 3) [m], wound as their region face, and that face (E,)."""
    faces = surface.faces
    out, owners = [], []
    for k in range(3):
        neighbour = surface.neighbours[:, k]
        inside = neighbour >= 0
        other = np.zeros(len(faces), dtype=bool)
        other[inside] = region[neighbour[inside]]
        edge_of = region & ~other
        a = faces[edge_of, (k + 1) % 3]
        b = faces[edge_of, (k + 2) % 3]
        out.append(np.stack([surface.vertices[a], surface.vertices[b]], axis=1))
        owners.append(np.flatnonzero(edge_of))
    return np.concatenate(out), np.concatenate(owners)


def _distance_to_segments(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Each point's distance [m] to the nearest of the segments (E, 2, 3)."""
    if len(edges) == 0:
        return np.full(len(points), np.inf)
    a, b = edges[:, 0], edges[:, 1]
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30)
    out = np.empty(len(points))
    for start in range(0, len(points), 256):  # in blocks: points × edges stays small
        p = points[start : start + 256, None, :]
        r = np.clip(np.einsum("pej,ej->pe", p - a[None], ab) / length2[None], 0.0, 1.0)
        nearest = a[None] + r[..., None] * ab[None]
        out[start : start + 256] = np.sqrt(np.min(np.sum((p - nearest) ** 2, axis=2), axis=1))
    return out


def _frame(direction: np.ndarray, stroke: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stroke direction u on the plane facing the approach, and v across it."""
    w = -direction / np.linalg.norm(direction)
    u = stroke - (stroke @ w) * w
    if not np.linalg.norm(u) > 1e-6:
        raise ConfigError("path.direction is along object.direction; give one across the part")
    u = u / np.linalg.norm(u)
    return u, np.cross(w, u)


def _slice(
    surface: MeshSurface, region: np.ndarray, across: np.ndarray, offset: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Where the plane x·across = offset cuts the region's faces (flat facets).

    Returns polylines, each with the face each of its pieces lies on ((N, 3), (N − 1,)).
    """
    index = np.flatnonzero(region)
    faces = surface.faces[index]
    v = surface.vertices
    height = v @ across - offset
    h = height[faces]  # (m, 3)
    crossing = (np.min(h, axis=1) < 0.0) & (np.max(h, axis=1) >= 0.0)
    links: dict[tuple[int, int], list[tuple[tuple[int, int], int]]] = {}
    points: dict[tuple[int, int], np.ndarray] = {}
    for tri, face in zip(faces[crossing], index[crossing], strict=True):
        keys = []
        for k in range(3):
            i, j = int(tri[k]), int(tri[(k + 1) % 3])
            hi, hj = height[i], height[j]
            if (hi < 0.0) != (hj < 0.0):
                key = (min(i, j), max(i, j))
                if key not in points:
                    r = hi / (hi - hj)
                    points[key] = v[i] + r * (v[j] - v[i])
                keys.append(key)
        if len(keys) == 2:
            links.setdefault(keys[0], []).append((keys[1], int(face)))
            links.setdefault(keys[1], []).append((keys[0], int(face)))
    lines: list[tuple[np.ndarray, np.ndarray]] = []
    seen: set[tuple[int, int]] = set()
    ends = [k for k, n in links.items() if len(n) == 1] + list(links)
    for first in ends:
        if first in seen:
            continue
        chain, on = [first], []
        seen.add(first)
        while True:
            nxt = [(k, f) for k, f in links[chain[-1]] if k not in seen]
            if not nxt:
                break
            chain.append(nxt[0][0])
            on.append(nxt[0][1])
            seen.add(nxt[0][0])
        if len(chain) >= 2:
            lines.append((np.array([points[k] for k in chain]), np.array(on)))
    return lines


def _at(
    line: np.ndarray, faces: np.ndarray, arc: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The points of a cut at arc lengths ``s`` [m], and the face each lies on."""
    piece = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(faces) - 1)
    span = np.maximum(arc[piece + 1] - arc[piece], 1e-15)
    r = np.clip((s - arc[piece]) / span, 0.0, 1.0)[:, None]
    return line[piece] + r * (line[piece + 1] - line[piece]), faces[piece]


def _onto(surface: MeshSurface, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points moved onto the smooth surface, the normals there, and the faces under them."""
    return surface.project(points)


def _onto_region(
    surface: MeshSurface, region: np.ndarray, points: np.ndarray, candidates: int = 8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points moved onto the patch of the region's nearest face.

    A point on the region's edge stays on the region's side: walking might choose the
    face beyond a sharp edge.
    """
    from scipy.spatial import cKDTree

    index = np.flatnonzero(region)
    v, f = surface.vertices, surface.faces[index]
    tree = cKDTree(v[f].mean(axis=1))
    _, near = tree.query(points, k=min(candidates, len(index)))
    near = np.atleast_2d(near).reshape(len(points), -1)
    best = np.full(len(points), np.inf)
    face = np.zeros(len(points), dtype=np.int64)
    for c in range(near.shape[1]):
        idx = near[:, c]
        a, b, cc = v[f[idx, 0]], v[f[idx, 1]], v[f[idx, 2]]
        e1, e2, d = b - a, cc - a, points - a
        g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        r1, r2 = (d * e1).sum(1), (d * e2).sum(1)
        det = g11 * g22 - g12 * g12
        b1, b2 = (g22 * r1 - g12 * r2) / det, (g11 * r2 - g12 * r1) / det
        w = np.clip(np.stack([1 - b1 - b2, b1, b2], 1), 0.0, None)
        w /= w.sum(1, keepdims=True)
        q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * cc
        distance = np.linalg.norm(points - q, axis=1)
        better = distance < best
        best[better], face[better] = distance[better], index[idx[better]]
    moved, normals = surface.on_faces(points, face)
    return moved, normals, face


def _kept(
    surface: MeshSurface,
    region: np.ndarray,
    edges: np.ndarray,
    points: np.ndarray,
    margin: float,
    faces: np.ndarray,
) -> np.ndarray:
    """Which points lie on the region and at least ``margin`` inside its edge.

    A point on the edge (within `EDGE_TOLERANCE`: a row's end, a step along the edge,
    which the smooth surface lifts off the facets' edge by up to their sag) counts as on
    the region when the margin is 0.
    """
    on: np.ndarray = (faces >= 0) & region[np.clip(faces, 0, None)]
    distance = _distance_to_segments(points, edges)
    out: np.ndarray = (
        on & (distance >= margin - 1e-9) if margin > 0.0 else on | (distance <= EDGE_TOLERANCE)
    )
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, end) index ranges where ``mask`` is true."""
    out, start = [], None
    for i, m in enumerate([*mask.tolist(), False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i))
            start = None
    return out


def mesh_raster(
    surface: MeshSurface,
    direction: npt.ArrayLike,
    stroke: npt.ArrayLike,
    spacing: float,
    point_spacing: float,
    *,
    margin: float = 0.0,
    region_angle: float = 80.0,
    around_holes: bool = True,
) -> Plan:
    """Rows on the part: parallel cuts ``spacing`` apart, as a snake (see the module doc).

    Args:
        surface: the part.
        direction: the approach direction (into the part); the region faces it.
        stroke: the rows' direction, projected onto the plane facing the approach.
        spacing: the distance between the rows [m], > 0.
        point_spacing: the distance between waypoints along a row [m], > 0.
        margin: how far inside the region's edge the rows end [m], ≥ 0.
        region_angle: the region's faces face the approach within this [deg].
        around_holes: with a margin, a row cut at a hole goes on round it in contact;
            False lifts over it.

    Raises:
        ConfigError: a spacing that is not > 0, a stroke direction along the approach, or
            a region that no row crosses.
    """
    for name, value in (("spacing", spacing), ("point_spacing", point_spacing)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"path.{name} = {value!r} m; it must be finite and > 0")
    if not (math.isfinite(margin) and margin >= 0):
        raise ConfigError(f"path.margin = {margin!r} m; it must be finite and >= 0")
    d = np.asarray(direction, dtype=float)
    u, v = _frame(d, np.asarray(stroke, dtype=float))
    region = region_faces(surface, d, region_angle)
    if not np.any(region):
        raise ConfigError(
            f"no face of {surface.name} faces the approach within {region_angle:g} deg"
        )
    edges = _boundary_edges(surface, region)
    corners = surface.vertices[np.unique(surface.faces[region])]
    low, high = float(np.min(corners @ v)) + margin, float(np.max(corners @ v)) - margin
    if not high > low:
        raise ConfigError(f"path.margin = {margin:g} m leaves nothing of the region to work")
    count = max(1, math.ceil((high - low) / spacing - 1e-9))
    first = low + 0.5 * ((high - low) - (count - 1) * spacing)
    offsets = [first + i * spacing for i in range(count)]
    rows: list[list[tuple[np.ndarray, np.ndarray]]] = []
    for offset in offsets:
        pieces = []
        for line, on in _slice(surface, region, v, offset):
            arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))))
            fine = np.linspace(
                0.0, arc[-1], max(2, math.ceil(arc[-1] / (0.25 * point_spacing)) + 1)
            )
            flat, under = _at(line, on, arc, fine)
            points, _ = surface.on_faces(flat, under)
            keep = _kept(surface, region, edges, points, margin, under)
            for a, b in _runs(keep):
                if b - a < 2:
                    continue
                length = fine[b - 1] - fine[a]
                samples = max(2, math.ceil(length / point_spacing) + 1)
                piece, faces = _at(line, on, arc, np.linspace(fine[a], fine[b - 1], samples))
                p, n = surface.on_faces(piece, faces)
                if float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) < 0.5 * point_spacing:
                    continue
                if float((p[-1] - p[0]) @ u) < 0.0:
                    p, n = p[::-1], n[::-1]
                pieces.append((p, n))
        pieces.sort(key=lambda pn: float(pn[0][0] @ u))
        rows.append(pieces)
    if not any(rows):
        raise ConfigError(f"no row crosses the region of {surface.name}: check path.spacing")
    ordered: list[tuple[np.ndarray, np.ndarray]] = []
    forward = True
    for pieces in rows:
        if not pieces:
            continue
        for p, n in pieces if forward else reversed(pieces):
            ordered.append((p, n) if forward else (p[::-1], n[::-1]))
        forward = not forward
    segments = _joined(
        surface, region, edges, ordered, spacing, point_spacing, margin, around_holes
    )
    return Plan(tuple(segments), count, tuple(offsets), v)


def _joined(
    surface: MeshSurface,
    region: np.ndarray,
    edges: np.ndarray,
    pieces: list[tuple[np.ndarray, np.ndarray]],
    spacing: float,
    point_spacing: float,
    margin: float,
    around_holes: bool,
) -> list[SurfaceSegment]:
    """The pieces joined in contact where the step between them stays on the region.

    A straight step is tried first (the snake's turn between rows). Where it leaves the
    region (a row cut at a hole), with ``margin`` > 0 and ``around_holes``, the step
    follows the region's edge ``margin`` inside it, the shorter way round (`_detour`): the
    tool stays down and works the band along the hole that a lifted row would leave.
    """
    # finely sampled, so that a row's end finds its place on the contour
    detours = around_holes and margin > 0.0
    contours = _contours(surface, region, 0.25 * point_spacing, margin) if detours else []
    out: list[tuple[list[np.ndarray], list[np.ndarray]]] = []
    for p, n in pieces:
        if out:
            end = out[-1][0][-1][-1]
            step = p[0] - end
            if 0.0 < float(np.linalg.norm(step)) <= 2.0 * spacing:
                count = max(2, math.ceil(np.linalg.norm(step) / point_spacing) + 1)
                link = end + np.linspace(0.0, 1.0, count)[:, None] * step
                lp, ln, lf = _onto_region(surface, region, link)
                if np.all(_kept(surface, region, edges, lp, margin, lf)):
                    out[-1][0].extend([lp[1:-1], p])
                    out[-1][1].extend([ln[1:-1], n])
                    continue
            detour = _detour(contours, end, p[0], point_spacing, margin)
            if detour is not None and len(detour):
                dp, dn, _ = _onto_region(surface, region, detour)
                out[-1][0].extend([dp, p])
                out[-1][1].extend([dn, n])
                continue
        out.append(([p], [n]))
    return [SurfaceSegment(np.concatenate(ps), np.concatenate(ns)) for ps, ns in out]


def _contours(
    surface: MeshSurface, region: np.ndarray, point_spacing: float, margin: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each loop of the region's edge moved ``margin`` [m] inside it, on the surface.

    Closed polylines (first point repeated last) with points about ``point_spacing`` [m]
    apart along the edge, outer loop first, with the normals.
    """
    out = []
    for loop, owners in _loops(*_boundary(surface, region)):
        arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))))
        count = max(4, math.ceil(arc[-1] / point_spacing) + 1)
        points, faces = _at(loop, owners, arc, np.linspace(0.0, arc[-1], count))
        points, normals = surface.on_faces(points, faces)  # on the region's side of the edge
        tangent = np.gradient(points, axis=0)
        inward = np.cross(normals, tangent)  # the faces lie left of their edges' winding
        inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-12)
        if margin == 0.0:
            moved, n = points, normals
        else:
            moved, n, _ = _onto(surface, points + margin * inward)
        if np.linalg.norm(moved[0] - moved[-1]) > 1e-9:
            moved, n = np.vstack([moved, moved[:1]]), np.vstack([n, n[:1]])
        out.append((moved, n))
    return out


def _detour(
    contours: list[tuple[np.ndarray, np.ndarray]],
    start: np.ndarray,
    end: np.ndarray,
    point_spacing: float,
    margin: float,
) -> np.ndarray | None:
    """The way from ``start`` to ``end`` along one margin contour, the shorter way round.

    Both points must lie on the same contour (within half a ``point_spacing`` or a third
    of the margin, whichever is larger: a row ends where the fine cut first reaches the
    margin); returns points every ``point_spacing`` [m] along it, the ends excluded (they
    are the pieces' own), not yet on the surface; or None.
    """
    reach = max(0.5 * point_spacing, margin / 3.0)
    for points, _ in contours:
        ring = points[:-1]  # closed: the last is the first
        count = len(ring)
        if count < 3:
            continue
        i = int(np.argmin(np.linalg.norm(ring - start, axis=1)))
        j = int(np.argmin(np.linalg.norm(ring - end, axis=1)))
        if (
            np.linalg.norm(ring[i] - start) > reach
            or np.linalg.norm(ring[j] - end) > reach
            or i == j
        ):
            continue
        forward = [(i + k) % count for k in range((j - i) % count + 1)]
        backward = [(i - k) % count for k in range((i - j) % count + 1)]
        idx = np.array(min(forward, backward, key=len))
        way = np.vstack([start, ring[idx], end])
        arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(way, axis=0), axis=1))))
        if arc[-1] > 0.5 * math.pi * float(np.linalg.norm(end - start)) + 2.0 * point_spacing:
            return None  # round a long way: lift over instead
        steps = max(2, math.ceil(arc[-1] / point_spacing) + 1)
        s = np.linspace(0.0, arc[-1], steps)[1:-1]
        pts = np.stack([np.interp(s, arc, way[:, k]) for k in range(3)], axis=1)
        return pts
    return None


def _loops(edges: np.ndarray, owners: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The region's edge segments chained into closed loops: points, and each piece's face."""
    start_of: dict[tuple[float, ...], list[int]] = {}
    for i, (a, _) in enumerate(edges):
        start_of.setdefault(tuple(np.round(a, 10)), []).append(i)
    used = np.zeros(len(edges), dtype=bool)
    loops = []
    for i in range(len(edges)):
        if used[i]:
            continue
        chain, faces = [edges[i][0]], []
        j = i
        while not used[j]:
            used[j] = True
            chain.append(edges[j][1])
            faces.append(int(owners[j]))
            nxt = [k for k in start_of.get(tuple(np.round(edges[j][1], 10)), []) if not used[k]]
            if not nxt:
                break
            j = nxt[0]
        if len(chain) >= 4:
            loops.append((np.array(chain), np.array(faces)))
    loops.sort(key=lambda loop: -float(np.sum(np.linalg.norm(np.diff(loop[0], axis=0), axis=1))))
    return loops


def mesh_boundary(
    surface: MeshSurface,
    direction: npt.ArrayLike,
    point_spacing: float,
    *,
    margin: float = 0.0,
    region_angle: float = 80.0,
) -> Plan:
    """One pass along each loop of the region's edge, ``margin`` inside it (outer loop first).

    Raises:
        ConfigError: a spacing that is not > 0, or a region without an edge (a closed part
            whose every face faces the approach).
    """
    if not (math.isfinite(point_spacing) and point_spacing > 0):
        raise ConfigError(f"path.point_spacing = {point_spacing!r} m; it must be finite and > 0")
    if not (math.isfinite(margin) and margin >= 0):
        raise ConfigError(f"path.margin = {margin!r} m; it must be finite and >= 0")
    region = region_faces(surface, direction, region_angle)
    contours = _contours(surface, region, point_spacing, margin)
    if not contours:
        raise ConfigError(f"the region of {surface.name} has no edge to follow")
    segments = [SurfaceSegment(points, normals) for points, normals in contours]
    return Plan(tuple(segments))


# -- CL data ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClPath:
    """A CL file as read: segments in the part's frame, and what was skipped.

    Attributes:
        segments: (points [m], tool vectors) per run of cutting moves, the part's frame.
        speeds: each segment's feed rate [m/s], or None where no FEDRAT came before it.
        lines: the file line of each segment's first point.
        skipped: the records that are not motion, by name, and how many of each.
    """

    segments: tuple[tuple[np.ndarray, np.ndarray], ...]
    speeds: tuple[float | None, ...]
    lines: tuple[tuple[int, ...], ...]
    skipped: dict[str, int]


_UNITS = {"MM": 1e-3, "INCHES": 0.0254, "INCH": 0.0254, "IN": 0.0254, "CM": 1e-2}


def _statements(text: str) -> list[tuple[int, str]]:
    """The file's statements with their first line numbers; ``$`` continues a line."""
    out: list[tuple[int, str]] = []
    pending, start = "", 0
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("$$", 1)[0].rstrip()  # $$ starts a comment
        if not line.strip():
            continue
        if not pending:
            start = number
        if line.endswith("$"):
            pending += line[:-1]
            continue
        out.append((start, (pending + line).strip()))
        pending = ""
    if pending:
        out.append((start, pending.strip()))
    return out


def _numbers(path: Path, line: int, what: str, body: str, counts: tuple[int, ...]) -> list[float]:
    parts = [p.strip() for p in body.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(
            f"{path}:{line}: {what}/{body}: the values must be numbers separated by commas"
        ) from None
    if len(values) not in counts:
        wanted = " or ".join(str(c) for c in counts)
        raise ConfigError(f"{path}:{line}: {what} needs {wanted} numbers, got {len(values)}")
    if not all(math.isfinite(x) for x in values):
        raise ConfigError(f"{path}:{line}: {what}/{body}: a value is not a finite number")
    return values


def _unit_vector(path: Path, line: int, ijk: list[float]) -> np.ndarray:
    vector = np.asarray(ijk, dtype=float)
    length = float(np.linalg.norm(vector))
    if abs(length - 1.0) > 1e-3:
        raise ConfigError(
            f"{path}:{line}: the tool vector {ijk} has length {length:.6g}; it must be a unit "
            "vector (within 1e-3)"
        )
    out: np.ndarray = vector / length
    return out


def read_cl(path: str | Path) -> ClPath:
    """The segments of a CL file: APT records (``.cls``, ``.apt``, ``.cl``) or a CSV.

    APT: ``UNITS/MM|INCHES`` (default MM), ``MULTAX/ON|OFF`` (with ON a ``GOTO`` gives
    x, y, z, i, j, k; with OFF x, y, z and the tool vector of the last ``TLAXIS/i,j,k``,
    by default 0, 0, 1), ``FEDRAT/f[,MMPM|IPM]`` (the feed of the moves that follow, in
    units per minute), ``RAPID`` (the next ``GOTO`` is reached in the air: a new
    segment), ``END`` or ``FINI`` (the end). Other records are skipped and counted.
    CSV: columns ``x, y, z, i, j, k`` [m; unit vector], an optional ``segment`` column
    (a new segment where it changes).

    Raises:
        ConfigError: a missing or unreadable file, a malformed record, unknown units, a
            tool vector that is not a unit vector, a value that is not a finite number, or
            no motion at all; each names the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"path.file {str(path)!r} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"path.file {str(path)!r}: not a readable text file ({e})") from None
    if path.suffix.lower() == ".csv":
        return _read_cl_csv(path, text)
    scale, multax, axis = 1e-3, False, np.array([0.0, 0.0, 1.0])
    feed: float | None = None
    rapid = False
    segments: list[tuple[list[np.ndarray], list[np.ndarray], list[int], float | None]] = []
    skipped: dict[str, int] = {}
    for line, statement in _statements(text):
        name, _, body = statement.partition("/")
        name = name.strip().upper()
        body = body.strip()
        if name in ("END", "FINI"):
            break
        if name == "UNITS":
            unit = body.upper()
            if unit not in _UNITS:
                raise ConfigError(f"{path}:{line}: UNITS/{body}: unknown units; use MM or INCHES")
            scale = _UNITS[unit]
        elif name == "MULTAX":
            flag = body.upper() or "ON"
            if flag not in ("ON", "OFF"):
                raise ConfigError(f"{path}:{line}: MULTAX/{body}: use MULTAX/ON or MULTAX/OFF")
            multax = flag == "ON"
        elif name == "TLAXIS":
            axis = _unit_vector(path, line, _numbers(path, line, "TLAXIS", body, (3,)))
        elif name == "FEDRAT":
            parts = [p.strip().upper() for p in body.split(",")]
            unit = parts[1] if len(parts) > 1 else "MMPM" if scale == 1e-3 else "IPM"
            if unit not in ("MMPM", "IPM"):
                raise ConfigError(f"{path}:{line}: FEDRAT/{body}: the unit must be MMPM or IPM")
            value = _numbers(path, line, "FEDRAT", parts[0], (1,))[0]
            if not value > 0:
                raise ConfigError(f"{path}:{line}: FEDRAT/{body}: the feed must be > 0")
            feed = value * (1e-3 if unit == "MMPM" else 0.0254) / 60.0
        elif name == "RAPID":
            rapid = True
        elif name == "GOTO":
            values = _numbers(path, line, "GOTO", body, (6,) if multax else (3, 6))
            point = np.asarray(values[:3]) * scale
            vector = _unit_vector(path, line, values[3:]) if len(values) == 6 else axis
            if rapid or not segments:
                segments.append(([], [], [], feed))
                rapid = False
            segments[-1][0].append(point)
            segments[-1][1].append(vector)
            segments[-1][2].append(line)
        elif re.fullmatch(r"[A-Z][A-Z0-9_]*", name):
            skipped[name] = skipped.get(name, 0) + 1
        else:
            raise ConfigError(f"{path}:{line}: {statement[:40]!r} is not an APT record")
    return _cl_path(path, segments, skipped)


def _cl_path(
    path: Path,
    segments: list[tuple[list[np.ndarray], list[np.ndarray], list[int], float | None]],
    skipped: dict[str, int],
) -> ClPath:
    kept = [s for s in segments if len(s[0]) >= 2]
    if not kept:
        raise ConfigError(f"{path}: no cutting moves (at least two GOTO points in a row)")
    return ClPath(
        tuple((np.array(p), np.array(n)) for p, n, _, _ in kept),
        tuple(f for _, _, _, f in kept),
        tuple(tuple(lines) for _, _, lines, _ in kept),
        skipped,
    )


def _read_cl_csv(path: Path, text: str) -> ClPath:
    rows = list(csv.DictReader(text.splitlines()))
    needed = ["x", "y", "z", "i", "j", "k"]
    if not rows or not set(needed) <= set(rows[0]):
        raise ConfigError(f"{path}: a CL CSV needs the columns x, y, z, i, j, k [m; unit vector]")
    segments: list[tuple[list[np.ndarray], list[np.ndarray], list[int], float | None]] = []
    previous = None
    for number, row in enumerate(rows, start=2):
        try:
            values = [float(row[c]) for c in needed]
        except (TypeError, ValueError):
            raise ConfigError(f"{path}:{number}: a value is not a number") from None
        if not all(math.isfinite(x) for x in values):
            raise ConfigError(f"{path}:{number}: a value is not a finite number")
        label = row.get("segment")
        if not segments or label != previous:
            segments.append(([], [], [], None))
            previous = label
        segments[-1][0].append(np.asarray(values[:3]))
        segments[-1][1].append(_unit_vector(path, number, values[3:]))
        segments[-1][2].append(number)
    return _cl_path(path, segments, {})


def cl_segments(
    cl: ClPath, surface: MeshSurface, rotation: np.ndarray, position: npt.ArrayLike, source: str
) -> list[SurfaceSegment]:
    """The CL path placed with the part, each point checked within `CL_DISTANCE` of it.

    Raises:
        ConfigError: a point further than `CL_DISTANCE` from the part (its file line).
    """
    out = []
    offset = np.asarray(position, dtype=float)
    for (points, vectors), lines, speed in zip(cl.segments, cl.lines, cl.speeds, strict=True):
        placed = points @ rotation.T + offset
        normals = vectors @ rotation.T
        for p, line in zip(placed, lines, strict=True):
            depth = surface.penetration(p)
            if not (math.isfinite(depth) and abs(depth) <= CL_DISTANCE):
                far = "off the part" if not math.isfinite(depth) else f"{abs(depth) * 1000:.2f} mm"
                raise ConfigError(
                    f"{source}:{line}: the CL point {np.round(p, 5).tolist()} m (placed with "
                    f"the part) is {far} from it; the most allowed is {CL_DISTANCE * 1000:g} mm"
                )
        out.append(SurfaceSegment(placed, normals, speed))
    return out

r"""A part from CAD: a triangle mesh, read as the smooth surface it was cut from.

A flat triangle lies inside the curved surface it approximates: the facets of an
82k-face icosphere of radius 0.25 m sit up to 17.8 µm inside the sphere, 0.18 N at
1e4 N/m, a ripple of that size at every edge a stroke crosses. `MeshSurface` reads the
mesh as a smooth surface through its vertices instead. On a face with vertices
$p_i$, corner normals $n_i$ and barycentric coordinates $b_i$ of the tool point's
foot on the face's plane, the surface point and its normal are

$$
s(b) = \sum_i b_i p_i + h(b)\, n(b),\qquad
h(b) = \sum_{i<j} b_i b_j \,\kappa_{ij},\quad
\kappa_{ij} = \tfrac12 (n_j - n_i)\cdot(p_j - p_i),\qquad
n(b) = \frac{\sum_i b_i n_i}{\lVert \sum_i b_i n_i \rVert}
$$

(a quadratic patch that vanishes at the vertices). On a sphere of radius R,
$\kappa_{ij} = |p_j - p_i|^2/(2R)$ and $h$ is the facet's sag
$R - |x - c|$ to second order: the identity
$R^2 - |x - c|^2 = \sum_{i<j} b_i b_j |p_i - p_j|^2$ for x in the plane of three
points of the sphere gives it. On a flat part the corner normals are equal and
$h = 0$. Neighbouring faces share their edges' $\kappa$ and normals, so the surface
is continuous across edges and its normal too.

**Sharp edges stay sharp.** A corner's normal averages (with Max's weights, exact on a
sphere) only the faces round its vertex whose normals lie within ``feature_angle`` of the
face's own: a box's faces keep their flat normals, so its edges are edges.

**Fast enough for the servo.** The plant asks for the depth up to 16 times per controller
sample. The face under the tool is found by walking from the last one across the edge
whose barycentric coordinate is most negative (a step or none per call); a k-d tree of
face centroids seeds the walk from the nearest face when the point moved more than two
mean edge lengths since the last query (walking from afar could end on the part's far
side, whose face also has the point over it). The arithmetic is on Python floats,
face by face, as `Plane`'s is.

The depth of a tool point x is $\delta = (s(b) - x)\cdot n(b)$. Past an open mesh's
border there is no part (no force, as off a height field's grid); outside a convex sharp
edge the depth is minus the distance to the edge.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError
from cmffc.model.spatial import minimal_rotation
from cmffc.world.surfaces import Surface

__all__ = [
    "MAX_FACES",
    "UNITS",
    "LoadedMesh",
    "MeshSurface",
    "load_mesh",
]

#: The length of each allowed ``units`` in metres.
UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "inch": 0.0254}

#: The most faces a part may have: 5 million take about 1.5 GB while the part is prepared.
MAX_FACES = 5_000_000

#: The largest mesh file read [bytes]: a binary STL of `MAX_FACES` faces is 250 MB.
MAX_FILE_BYTES = 1_000_000_000

#: A part larger than this [m] across is taken for one in the wrong units.
LARGEST_PART = 5.0
#: A part smaller than this [m] across is taken for one in the wrong units.
SMALLEST_PART = 1e-3

_WALK_STEPS = 64
_INSIDE = -1e-9  # barycentric tolerance: a point on an edge belongs to both faces


@dataclass(frozen=True)
class LoadedMesh:
    """A mesh file as read: its vertices in metres (the file's frame), faces, and notes.

    Attributes:
        vertices: (N, 3) [m], the file's frame, scaled by its ``units``.
        faces: (M, 3) vertex indices, wound so that the normals point out of the part.
        notes: what was fixed while reading (each a sentence naming the file).
    """

    vertices: np.ndarray
    faces: np.ndarray
    notes: tuple[str, ...]


def _check_stl_size(path: Path, data_size: int) -> None:
    """Refuse a binary STL whose size disagrees with its face count (truncated, or random)."""
    with path.open("rb") as f:
        head = f.read(84)
    if head[:5].lower() == b"solid" and b"facet" in path.read_bytes()[:4096].lower():
        return  # ASCII
    if len(head) < 84:
        raise ConfigError(
            f"object.file {str(path)!r}: {data_size} bytes is too short for an STL "
            "(a binary STL has an 84-byte header)"
        )
    count = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * count
    if data_size != expected:
        raise ConfigError(
            f"object.file {str(path)!r}: truncated or not an STL: its header says {count} "
            f"faces ({expected} bytes), the file has {data_size} bytes"
        )
    if count > MAX_FACES:
        raise ConfigError(
            f"object.file {str(path)!r}: {count} faces; the most cmffc loads is "
            f"{MAX_FACES} (decimate the mesh)"
        )


def load_mesh(path: str | Path, units: str = "m") -> LoadedMesh:
    """Read an STL (ASCII or binary), OBJ or PLY part, scaled from ``units`` to metres.

    The checks trimesh leaves out are made here: trimesh reads an empty, random or
    truncated STL as an empty scene and drops faces with NaN coordinates without a word.

    Args:
        path: the file.
        units: the file's length unit, a key of `UNITS` ("m", "mm", "inch").

    Returns:
        The vertices [m] and faces. Inconsistent winding, or a closed part whose normals
        point inwards, is fixed and said in ``notes``.

    Raises:
        ConfigError: a missing, empty, unreadable or truncated file; one with no faces, a
            coordinate that is not finite, a face of no area or a repeated vertex; a part
            whose size suggests the wrong ``units``; more than `MAX_FACES` faces.
    """
    path = Path(path)
    name = f"object.file {str(path)!r}"
    if units not in UNITS:
        raise ConfigError(f"object.units = {units!r}; use one of {', '.join(UNITS)}")
    if not path.is_file():
        raise ConfigError(f"{name} does not exist")
    suffix = path.suffix.lower()
    if suffix not in (".stl", ".obj", ".ply"):
        raise ConfigError(f"{name}: a part is an .stl, .obj or .ply file, not {suffix or 'none'}")
    size = path.stat().st_size
    if size == 0:
        raise ConfigError(f"{name} is empty")
    if size > MAX_FILE_BYTES:
        raise ConfigError(
            f"{name} is {size / 1e6:.0f} MB; the most cmffc loads is "
            f"{MAX_FILE_BYTES / 1e6:.0f} MB (decimate the mesh)"
        )
    if suffix == ".stl":
        _check_stl_size(path, size)
    try:
        import trimesh
    except ImportError:  # pragma: no cover - the extra is installed in the tests
        raise ConfigError(
            f"{name}: reading a mesh needs trimesh: pip install 'cmffc[mesh]'"
        ) from None
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds on a bad file
        raise ConfigError(f"{name}: not a readable mesh ({type(e).__name__}: {e})") from None
    if not isinstance(loaded, trimesh.Trimesh):  # an empty scene, a point cloud
        raise ConfigError(f"{name}: no triangles in it (an empty, truncated or random file?)")
    vertices = np.asarray(loaded.vertices, dtype=float)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[0] == 0 or faces.shape[1] != 3:
        raise ConfigError(f"{name}: no triangles in it (an empty, truncated or random file?)")
    if faces.shape[0] > MAX_FACES:
        raise ConfigError(
            f"{name}: {faces.shape[0]} faces; the most cmffc loads is {MAX_FACES} "
            "(decimate the mesh)"
        )
    bad = ~np.all(np.isfinite(vertices), axis=1)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        raise ConfigError(
            f"{name}: {int(bad.sum())} vertices have a coordinate that is not a number "
            f"(the first is vertex {first}: {vertices[first].tolist()})"
        )
    vertices = vertices * UNITS[units]
    return _prepared(name, vertices, faces, units)


def _prepared(name: str, vertices: np.ndarray, faces: np.ndarray, units: str) -> LoadedMesh:
    """Merge duplicate vertices, check size and faces, orient outwards."""
    import trimesh

    extent = float(np.max(np.ptp(vertices, axis=0)))
    if extent > LARGEST_PART or extent < SMALLEST_PART:
        guess = [u for u, s in UNITS.items() if SMALLEST_PART <= extent / UNITS[units] * s <= 2.0]
        hint = f" (units = {guess[0]!r}?)" if guess and guess[0] != units else ""
        raise ConfigError(
            f"{name}: the part is {extent:.4g} m across with units = {units!r}; a part "
            f"between {SMALLEST_PART * 1000:g} mm and {LARGEST_PART:g} m is expected{hint}"
        )
    mesh = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    degenerate = repeated | (area <= 1e-12 * extent * extent)
    if np.any(degenerate):
        first = int(np.flatnonzero(degenerate)[0])
        raise ConfigError(
            f"{name}: {int(degenerate.sum())} of {len(f)} faces are degenerate (no area, or "
            f"a vertex twice; the first is face {first}); remove them in the CAD export or "
            "with trimesh's Trimesh.update_faces(mesh.nondegenerate_faces())"
        )
    notes: list[str] = []
    before = f.copy()
    trimesh.repair.fix_winding(mesh)  # type: ignore[no-untyped-call]
    f = np.asarray(mesh.faces, np.int64)
    if not np.array_equal(before, f):
        changed = int(np.count_nonzero(np.any(before != f, axis=1)))
        notes.append(f"{name}: {changed} faces were wound against their neighbours; turned")
    if mesh.is_watertight and mesh.volume < 0.0:
        mesh.invert()
        f = np.asarray(mesh.faces, np.int64)
        notes.append(f"{name}: the closed part's normals pointed inwards; turned outwards")
    return LoadedMesh(np.asarray(mesh.vertices, float).copy(), f.copy(), tuple(notes))


def _corner_normals(
    vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray, feature_cos: float
) -> np.ndarray:
    """Each face corner's normal: the weighted face normals round its vertex.

    Only the faces whose normals lie within the feature angle of the corner's own face count.
    """
    m = len(faces)
    p = vertices[faces]  # (m, 3, 3)
    weight = np.empty((m, 3))
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        # Max's weights, sin θ / (|a| |b|): exact for vertices on a sphere (Max 1999)
        weight[:, k] = np.linalg.norm(np.cross(a, b), axis=1) / (
            np.einsum("ij,ij->i", a, a) * np.einsum("ij,ij->i", b, b)
        )
    corner_vertex = faces.ravel()  # corner c = 3 f + k
    order = np.argsort(corner_vertex, kind="stable")
    counts = np.bincount(corner_vertex, minlength=len(vertices))
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    sorted_counts = counts[corner_vertex[order]]
    # every pair (c, d) of corners at the same vertex: c's normal gathers d's face
    rep = np.repeat(np.arange(len(order)), sorted_counts)
    first_of = np.repeat(np.cumsum(sorted_counts) - sorted_counts, sorted_counts)
    partner_pos = starts[corner_vertex[order]][rep] + (np.arange(len(rep)) - first_of)
    c, d = order[rep], order[partner_pos]
    fc, fd = c // 3, d // 3
    keep = np.einsum("ij,ij->i", face_normals[fc], face_normals[fd]) >= feature_cos
    weights = weight.ravel()[d[keep]]
    out = np.zeros((3 * m, 3))
    np.add.at(out, c[keep], weights[:, None] * face_normals[fd[keep]])
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out.reshape(m, 3, 3)


def _neighbours(faces: np.ndarray) -> np.ndarray:
    """(M, 3): the face across the edge opposite each corner, or −1 at a border."""
    m = len(faces)
    edges = np.stack([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]], axis=1).reshape(
        -1, 2
    )  # edge k of face f is opposite corner k
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    same = np.all(ks[1:] == ks[:-1], axis=1)
    out = -np.ones(3 * m, dtype=np.int64)
    i = np.flatnonzero(same)
    a, b = order[i], order[i + 1]
    out[a] = b // 3
    out[b] = a // 3
    return out.reshape(m, 3)


def _sharp_edges(faces: np.ndarray, neighbours: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(M, 3): whether the edge opposite each corner is sharp (or a border).

    An edge is smooth when both faces give its two vertices the same corner normals.
    """
    m = len(faces)
    out = np.ones((m, 3), dtype=bool)
    for k in range(3):
        g = neighbours[:, k]
        inside = np.flatnonzero(g >= 0)
        smooth = np.ones(inside.size, dtype=bool)
        for j in ((k + 1) % 3, (k + 2) % 3):
            vertex = faces[inside, j]
            match = faces[g[inside]] == vertex[:, None]  # which corner of g it is
            theirs = corners[g[inside]][match]  # (inside, 3)
            smooth &= np.einsum("ij,ij->i", corners[inside, j], theirs) > 1.0 - 1e-12
        out[inside, k] = ~smooth
    return out


class MeshSurface(Surface):
    r"""A part given as a triangle mesh, read as a smooth surface (see the module doc).

    ``point`` and ``normal`` are those where the approach line first meets the smooth
    surface, so that the analysis, the checks and the logs read the part as its tangent
    plane there.

    Args:
        vertices: (N, 3) [m], base frame.
        faces: (M, 3) vertex indices, wound counter-clockwise seen from outside.
        origin: a point of the approach line, base frame [m] (the tool's start).
        direction: the approach direction (into the part), normalised here.
        stiffness: $K_m$ [N/m], > 0 (of the top layer if layered).
        damping: $B_m$ [N·s/m], ≥ 0.
        friction: Coulomb's μ ≥ 0 (as for `Plane`).
        slip_speed: the friction's regularising slip speed [m/s], > 0.
        feature_angle: faces meeting at more than this [deg] meet at a sharp edge.
        layer_depth: a top layer's thickness [m] (as `Plane`'s), or None.
        inner_stiffness: the substrate's stiffness [N/m] under a layer.
        inner_damping: the substrate's viscosity [N·s/m] under a layer.
        name: how errors name the part (its file).

    Attributes:
        notes: what was fixed in the file while reading it (`LoadedMesh.notes`).

    Raises:
        ConfigError: no faces, an index out of range, or an approach line that misses the
            part (the message says where it passes).
    """

    def __init__(
        self,
        vertices: npt.ArrayLike,
        faces: npt.ArrayLike,
        origin: npt.ArrayLike,
        direction: npt.ArrayLike,
        stiffness: float,
        damping: float,
        friction: float = 0.0,
        slip_speed: float = 1e-3,
        feature_angle: float = 30.0,
        layer_depth: float | None = None,
        inner_stiffness: float | None = None,
        inner_damping: float | None = None,
        name: str = "the mesh part",
    ) -> None:
        from scipy.spatial import cKDTree

        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise ConfigError(f"{name}: vertices must be finite (N, 3) [m]")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ConfigError(f"{name}: faces must be (M, 3) vertex indices, M >= 1")
        if f.min() < 0 or f.max() >= len(v):
            raise ConfigError(f"{name}: a face names a vertex outside 0..{len(v) - 1}")
        if not (math.isfinite(feature_angle) and 0.0 < feature_angle < 180.0):
            raise ConfigError(f"object.feature_angle = {feature_angle!r} deg; allowed: (0, 180)")
        self.name = name
        self.notes: tuple[str, ...] = ()
        self.vertices, self.faces = v, f
        self.feature_angle = float(feature_angle)
        e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
        cross = np.cross(e1, e2)
        self.face_areas = 0.5 * np.linalg.norm(cross, axis=1)
        self.face_normals = cross / (2.0 * self.face_areas[:, None])
        self.corner_normals = _corner_normals(
            v, f, self.face_normals, math.cos(math.radians(feature_angle))
        )
        self.neighbours = _neighbours(f)
        self.sharp = _sharp_edges(f, self.neighbours, self.corner_normals)
        p = v[f]
        cn = self.corner_normals
        self._kappa = np.stack(  # κ01, κ12, κ02 per face
            [
                0.5 * np.einsum("ij,ij->i", cn[:, 1] - cn[:, 0], p[:, 1] - p[:, 0]),
                0.5 * np.einsum("ij,ij->i", cn[:, 2] - cn[:, 1], p[:, 2] - p[:, 1]),
                0.5 * np.einsum("ij,ij->i", cn[:, 2] - cn[:, 0], p[:, 2] - p[:, 0]),
            ],
            axis=1,
        )
        gram = np.stack(
            [
                np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2)], 1),
                np.stack([np.einsum("ij,ij->i", e1, e2), np.einsum("ij,ij->i", e2, e2)], 1),
            ],
            axis=1,
        )
        inv = np.linalg.inv(gram)
        self._dual = np.einsum("fab,fbj->faj", inv, np.stack([e1, e2], axis=1))  # (m, 2, 3)
        self._e1, self._e2 = e1, e2
        self._tree = cKDTree(p.mean(axis=1))
        self.edge_length = float(np.mean(np.linalg.norm(e1, axis=1)))
        self._jump2 = (2.0 * self.edge_length) ** 2
        self._rows: dict[int, tuple[float, ...]] = {}
        self._face = 0
        self._key: tuple[float, float, float] | None = None
        self._result: tuple[float, float, float, float, int] = (-math.inf, 0.0, 0.0, 1.0, -1)
        self._along_cache: dict[tuple[float, ...], _March] = {}
        self._set_material(stiffness, damping, friction, slip_speed)
        self._set_layer(layer_depth, inner_stiffness, inner_damping)
        self.point, self.normal = self.first_hit(origin, direction)

    # -- geometry ------------------------------------------------------------------------

    def _set_layer(
        self, depth: float | None, stiffness: float | None, damping: float | None
    ) -> None:
        if depth is None:
            return
        if not (math.isfinite(depth) and depth > 0):
            raise ConfigError(f"object.substrate.depth = {depth!r} m; it must be > 0")
        if stiffness is None or not (math.isfinite(stiffness) and stiffness > 0):
            raise ConfigError(f"object.substrate.stiffness = {stiffness!r} N/m; it must be > 0")
        if damping is None or not (math.isfinite(damping) and damping >= 0):
            raise ConfigError(f"object.substrate.damping = {damping!r} N s/m; it must be >= 0")
        self.layer_depth = float(depth)
        self.inner_stiffness, self.inner_damping = float(stiffness), float(damping)

    @property
    def bounds(self) -> np.ndarray:
        """The part's axis-aligned bounds, base frame [m]: (2, 3), lower then upper."""
        return np.vstack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def _row(self, face: int) -> tuple[float, ...]:
        """A face's data as floats: origin, dual rows, edges, corner normals, κ, neighbours."""
        row = self._rows.get(face)
        if row is None:
            f = self.faces[face]
            row = tuple(
                [
                    *self.vertices[f[0]].tolist(),
                    *self._dual[face].ravel().tolist(),
                    *self._e1[face].tolist(),
                    *self._e2[face].tolist(),
                    *self.corner_normals[face].ravel().tolist(),
                    *self._kappa[face].tolist(),
                    *[float(n) for n in self.neighbours[face]],
                    *[float(e) for e in self.sharp[face]],
                ]
            )
            self._rows[face] = row
        return row

    def _seed(self, x: float, y: float, z: float) -> int:
        _, index = self._tree.query((x, y, z))
        return int(index)

    def _query(self, position: np.ndarray) -> tuple[float, float, float, float, int]:
        """(depth δ [m], nx, ny, nz, face) at ``position``; δ = −inf past an open border."""
        x, y, z = position.tolist()
        key = (x, y, z)
        if key == self._key:
            return self._result
        face = self._face
        last = self._key
        if last is None or (
            (x - last[0]) ** 2 + (y - last[1]) ** 2 + (z - last[2]) ** 2 > self._jump2
        ):  # a jump: walking from afar could end on another sheet of the part (its back)
            face = self._seed(x, y, z)
        result = self._locate(x, y, z, face)
        if result is None:  # lost (a jump): start again from the nearest centroid
            result = self._locate(x, y, z, self._seed(x, y, z))
            if result is None:  # pragma: no cover - a walk from the nearest face ends
                n = self.normal
                result = (-math.inf, float(n[0]), float(n[1]), float(n[2]), -1)
        self._key, self._result = key, result
        return result

    def _locate(
        self, x: float, y: float, z: float, face: int
    ) -> tuple[float, float, float, float, int] | None:
        visited: list[int] = []
        for _ in range(_WALK_STEPS):
            r = self._row(face)
            dx, dy, dz = x - r[0], y - r[1], z - r[2]
            b1 = r[3] * dx + r[4] * dy + r[5] * dz
            b2 = r[6] * dx + r[7] * dy + r[8] * dz
            b0 = 1.0 - b1 - b2
            low = min(b0, b1, b2)
            if low >= _INSIDE:
                self._face = face
                return self._on_face(r, face, x, y, z, b0, b1, b2)
            corner = 0 if b0 == low else (1 if b1 == low else 2)
            nxt = int(r[27 + corner])
            if nxt < 0:  # past the border of an open part: no part here
                self._face = face
                n = self.corner_normals[face, 0]
                return (-math.inf, float(n[0]), float(n[1]), float(n[2]), face)
            if nxt in visited:
                # outside a convex edge or vertex, where no face's plane has the point
                # over it: at a sharp edge minus the distance to the edge point (by
                # clamping); at a smooth one the patch goes on across it, clamped to it
                self._face = face
                if r[30 + corner] > 0.0:
                    return self._off_edge(face, nxt, x, y, z)
                b0, b1, b2 = max(b0, 0.0), max(b1, 0.0), max(b2, 0.0)
                total = b0 + b1 + b2
                return self._on_face(r, face, x, y, z, b0 / total, b1 / total, b2 / total)
            visited.append(face)
            face = nxt
        return None

    def _clamped(self, face: int, x: float, y: float, z: float) -> tuple[float, ...]:
        """The patch point over the foot of (x, y, z) on ``face``, clamped into it.

        Returns the point [m] and the height of (x, y, z) over the face's plane [m].
        """
        r = self._row(face)
        dx, dy, dz = x - r[0], y - r[1], z - r[2]
        b1 = r[3] * dx + r[4] * dy + r[5] * dz
        b2 = r[6] * dx + r[7] * dy + r[8] * dz
        b = [max(1.0 - b1 - b2, 0.0), max(b1, 0.0), max(b2, 0.0)]
        total = sum(b)
        b0, b1, b2 = b[0] / total, b[1] / total, b[2] / total
        fx = r[0] + b1 * r[9] + b2 * r[12]
        fy = r[1] + b1 * r[10] + b2 * r[13]
        fz = r[2] + b1 * r[11] + b2 * r[14]
        depth, nx, ny, nz, _ = self._on_face(r, face, fx, fy, fz, b0, b1, b2)
        n = self.face_normals[face]
        height = dx * n[0] + dy * n[1] + dz * n[2]
        return fx + depth * nx, fy + depth * ny, fz + depth * nz, height

    def _off_edge(
        self, face: int, other: int, x: float, y: float, z: float
    ) -> tuple[float, float, float, float, int]:
        """The depth near a sharp edge where neither face's plane has the point over it.

        Inside when behind both faces' planes (as deep as the nearer plane), else outside,
        at minus the distance to the nearer of the two clamped patch points.
        """
        best = None
        heights = []
        for f in (face, other):
            sx, sy, sz, height = self._clamped(f, x, y, z)
            heights.append((height, f))
            dx, dy, dz = x - sx, y - sy, z - sz
            distance = math.sqrt(dx * dx + dy * dy + dz * dz)
            if best is None or distance < best[0]:
                best = (distance, dx, dy, dz, f)
        assert best is not None
        top, f = max(heights)
        if top <= 0.0:  # behind both planes: inside, as deep as the nearer plane
            n = self.face_normals[f]
            return -top, float(n[0]), float(n[1]), float(n[2]), f
        distance, dx, dy, dz, f = best
        if distance == 0.0:
            n = self.face_normals[f]
            return 0.0, float(n[0]), float(n[1]), float(n[2]), f
        return -distance, dx / distance, dy / distance, dz / distance, f

    def _on_face(
        self,
        r: tuple[float, ...],
        face: int,
        x: float,
        y: float,
        z: float,
        b0: float,
        b1: float,
        b2: float,
    ) -> tuple[float, float, float, float, int]:
        nx = b0 * r[15] + b1 * r[18] + b2 * r[21]
        ny = b0 * r[16] + b1 * r[19] + b2 * r[22]
        nz = b0 * r[17] + b1 * r[20] + b2 * r[23]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        h = b0 * b1 * r[24] + b1 * b2 * r[25] + b0 * b2 * r[26]
        sx = r[0] + b1 * r[9] + b2 * r[12] + h * nx
        sy = r[1] + b1 * r[10] + b2 * r[13] + h * ny
        sz = r[2] + b1 * r[11] + b2 * r[14] + h * nz
        depth = (sx - x) * nx + (sy - y) * ny + (sz - z) * nz
        return depth, nx, ny, nz, face

    def foot(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The smooth surface's point under ``position`` and its outward normal, base frame."""
        depth, nx, ny, nz, _ = self._query(np.asarray(position, dtype=float))
        n = np.array([nx, ny, nz])
        if not math.isfinite(depth):
            raise ConfigError(
                f"{np.round(position, 4).tolist()} m lies past the border of {self.name}"
            )
        out: np.ndarray = np.asarray(position, dtype=float) + depth * n
        return out, n

    def project(self, points: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points (N, 3) [m] moved along the normal onto the smooth surface.

        Returns the surface points [m], the outward normals there and the index of the face
        under each; a point past an open part's border stays where it is, with face −1.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out, normals = np.empty_like(p), np.empty_like(p)
        faces = np.empty(len(p), dtype=np.int64)
        for i, x in enumerate(p):
            depth, nx, ny, nz, face = self._query(x)
            normals[i] = (nx, ny, nz)
            if math.isfinite(depth):
                out[i], faces[i] = x + depth * normals[i], face
            else:
                out[i], faces[i] = x, -1
        return out, normals, faces

    def on_faces(
        self, points: npt.ArrayLike, faces: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) [m] moved onto the smooth patches of the given faces (N,).

        Each point's foot on its face's plane (clamped into the triangle) is carried onto
        the face's patch; returns the surface points [m] and the outward normals there.
        A planner that knows which face a point came from uses this rather than
        `project`, which near a sharp edge may choose the face beyond it.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1)
        out, normals = np.empty_like(p), np.empty_like(p)
        for i, (x, face) in enumerate(zip(p, f, strict=True)):
            r = self._row(int(face))
            d = x - np.array(r[0:3])
            b1 = r[3] * d[0] + r[4] * d[1] + r[5] * d[2]
            b2 = r[6] * d[0] + r[7] * d[1] + r[8] * d[2]
            b = np.clip([1.0 - b1 - b2, b1, b2], 0.0, None)
            b = b / b.sum()
            flat = np.array(r[0:3]) + b[1] * np.array(r[9:12]) + b[2] * np.array(r[12:15])
            depth, nx, ny, nz, _ = self._on_face(r, int(face), *flat.tolist(), *b.tolist())
            normals[i] = (nx, ny, nz)
            out[i] = flat + depth * normals[i]  # the patch's point over the clamped foot
        return out, normals

    def penetration(self, position: np.ndarray) -> float:
        """Depth δ [m] of the tool point below the surface (negative outside; −inf off the part)."""
        return self._query(position)[0]

    def surface_normal(self, position: np.ndarray) -> np.ndarray:
        """The outward normal of the smooth surface under ``position``, (3,)."""
        _, nx, ny, nz, _ = self._query(position)
        return np.array([nx, ny, nz])

    def normal_force(self, position: np.ndarray, velocity: np.ndarray) -> float:
        """Magnitude of the contact force [N] (≥ 0) at tool position [m] and velocity [m/s]."""
        depth, nx, ny, nz, _ = self._query(position)
        if depth <= 0.0:
            return 0.0
        vx, vy, vz = velocity.tolist()
        force = self.spring_force(depth, -(nx * vx + ny * vy + nz * vz))
        return force if force > 0.0 else 0.0

    def curvatures(self, position: np.ndarray) -> tuple[float, float]:
        r"""The principal curvatures [1/m] of the smooth patch under ``position``.

        Along each edge the patch bends with the normal curvature $2\kappa_{ij}/L_{ij}^2$
        (1/R on a sphere); Euler's $k(\theta) = a\cos^2\theta + 2b\cos\theta
        \sin\theta + c\sin^2\theta$ through the three edges' directions gives the
        shape operator's (a, b, c), and its eigenvalues, larger first (convex positive).
        """
        face = self._query(np.asarray(position, dtype=float))[4]
        if face < 0:
            return 0.0, 0.0
        p = self.vertices[self.faces[face]]
        u = self._e1[face] / np.linalg.norm(self._e1[face])
        w = np.cross(self.face_normals[face], u)
        rows, values = [], []
        for (i, j), kappa in zip(((0, 1), (1, 2), (0, 2)), self._kappa[face], strict=True):
            e = p[j] - p[i]
            c, s = float(e @ u), float(e @ w)
            rows.append([c * c, 2.0 * c * s, s * s])
            values.append(2.0 * float(kappa))  # k(θ) L² = 2 κ
        a, b, c = np.linalg.solve(np.array(rows), np.array(values))
        k = np.sort(np.linalg.eigvalsh(np.array([[a, b], [b, c]])))[::-1]
        return float(k[0]), float(k[1])

    def first_hit(
        self, origin: npt.ArrayLike, direction: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where the line from ``origin`` along ``direction`` first meets the smooth surface.

        Returns the point [m] and the outward normal there.

        Raises:
            ConfigError: the line misses the part, or meets it from inside; the message
                says how near it passes.
        """
        o = np.asarray(origin, dtype=float)
        d = np.asarray(direction, dtype=float)
        d = d / np.linalg.norm(d)
        t = _ray_hits(o, d, self.vertices[self.faces])
        front = np.flatnonzero(np.isfinite(t) & (t >= 0.0))
        if front.size == 0:
            rel = self.vertices - o
            along = np.clip(rel @ d, 0.0, None)
            gap = np.linalg.norm(rel - np.outer(along, d), axis=1)
            i = int(np.argmin(gap))
            lo, hi = self.bounds
            raise ConfigError(
                f"the approach line from {np.round(o, 4).tolist()} m along "
                f"{np.round(d, 4).tolist()} misses {self.name}: it passes "
                f"{gap[i] * 1000:.1f} mm from it at nearest (vertex "
                f"{np.round(self.vertices[i], 4).tolist()} m); the part spans "
                f"{np.round(lo, 4).tolist()} .. {np.round(hi, 4).tolist()} m in the base "
                "frame: move object.position or the approach"
            )
        first = int(front[np.argmin(t[front])])
        if float(self.face_normals[first] @ d) > 0.0:
            raise ConfigError(
                f"the approach line from {np.round(o, 4).tolist()} m meets {self.name} from "
                "inside (the face it meets first faces away): the start lies inside the "
                "part, or the mesh's normals point inwards"
            )
        s = float(t[first])
        self._face = first
        self._key = None
        for _ in range(6):  # Newton on δ(o + s d) = 0: the smooth surface lies off the facet
            depth, nx, ny, nz, _ = self._query(o + s * d)
            slope = -(nx * d[0] + ny * d[1] + nz * d[2])
            if not math.isfinite(depth) or slope <= 1e-6:
                break
            s -= depth / slope
        point = o + s * d
        return point, self.surface_normal(point)

    # -- along the surface ---------------------------------------------------------------

    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests, under ``reference``, while pressing with ``force`` [N]."""
        point, n = self.foot(reference)
        out: np.ndarray = point - self.depth_for(force) * n
        return out

    def along(
        self, start: np.ndarray, tangent: np.ndarray, distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point ``distance`` [m] along the surface from ``start`` towards ``tangent``.

        The straightest line on the surface (a geodesic), marched in steps of a quarter of
        the mean edge (at most 1 mm) at ``start``'s depth; the rotation (3×3) is the
        smallest one that carries ``start``'s normal onto the normal there. Marches are
        kept, so a stroke that asks along one direction again and again steps on from
        where it was.
        """
        key = (*np.asarray(start, float).tolist(), *np.asarray(tangent, float).tolist())
        march = self._along_cache.get(key)
        if march is None:
            if len(self._along_cache) > 64:
                self._along_cache.clear()
            step = min(1e-3, 0.25 * self.edge_length)
            march = _March(self, np.asarray(start, float), np.asarray(tangent, float), step)
            self._along_cache[key] = march
        return march.at(distance)


class _March:
    """A geodesic marched from a start point along a tangent, extended on demand."""

    def __init__(self, surface: MeshSurface, start: np.ndarray, tangent: np.ndarray, step: float):
        self.surface, self.step = surface, step
        self.depth = surface.penetration(start)
        _, n0 = surface.foot(start)
        t = tangent - (tangent @ n0) * n0
        self.n0 = n0
        self.points: list[np.ndarray] = [start.copy()]
        self.normals: list[np.ndarray] = [n0]
        self.tangent = t / np.linalg.norm(t)

    def at(self, distance: float) -> tuple[np.ndarray, np.ndarray]:
        while (len(self.points) - 1) * self.step < distance:
            q = self.points[-1] + self.step * self.tangent
            foot, n = self.surface.foot(q)
            q = foot - self.depth * n
            chord = q - self.points[-1]
            t = chord - (chord @ n) * n
            self.tangent = t / np.linalg.norm(t)
            self.points.append(q)
            self.normals.append(n)
        i = min(int(distance / self.step), len(self.points) - 2) if len(self.points) > 1 else 0
        if len(self.points) == 1:
            return self.points[0].copy(), np.eye(3)
        r = distance / self.step - i
        point = (1.0 - r) * self.points[i] + r * self.points[i + 1]
        n = (1.0 - r) * self.normals[i] + r * self.normals[i + 1]
        n = n / np.linalg.norm(n)
        return point, minimal_rotation(self.n0, n)


def _ray_hits(origin: np.ndarray, direction: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Möller–Trumbore: the distance along the ray to each triangle, inf where it misses."""
    p0, p1, p2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = p1 - p0, p2 - p0
    pv = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - p0
    u = np.einsum("ij,ij->i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = (qv @ direction) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1.0 + 1e-12)
    return np.where(hit, t, np.inf)


def placed(vertices: np.ndarray, position: Sequence[float], rotation: np.ndarray) -> np.ndarray:
    """Vertices [m] of the file's frame placed in the base frame: R v + position."""
    out: np.ndarray = vertices @ np.asarray(rotation).T + np.asarray(position, dtype=float)
    return out

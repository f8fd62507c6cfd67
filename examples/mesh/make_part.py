"""Write freeform-part.stl: a free-form plate with a round hole, in millimetres.

The part is what a CAD export of a small mould insert looks like: a closed solid, 100 mm
by 60 mm, 15 mm thick under a free-form top (an 8-mm dome with a 2-mm wave across it),
with a hole of 10 mm radius through it at (10, 12) mm. The top is meshed ring by ring
between the hole's circle and the plate's outline (192 points round, 40 rings), so the hole
is round and the faces are about 0.3 mm to 2 mm across. Binary STL, millimetres, the
file's z up. Run it from this folder:

    python make_part.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

HALF = np.array([50.0, 30.0])  # the plate's half sizes [mm]
HOLE_CENTRE = np.array([10.0, 12.0])
HOLE_RADIUS = 10.0
THICKNESS = 15.0
AROUND, RINGS = 192, 40


def top_height(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The free-form top [mm] over (u, v) [mm]: a dome and a wave across it."""
    return 8.0 * np.exp(-(u * u + v * v) / (2 * 45.0**2)) + 2.0 * np.sin(2 * np.pi * u / 80.0)


def outline(theta: np.ndarray) -> np.ndarray:
    """Where the ray from the hole's centre at ``theta`` leaves the plate [mm]."""
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    with np.errstate(divide="ignore"):
        reach = np.min(
            np.where(d != 0, (np.sign(d) * HALF - HOLE_CENTRE) / np.where(d == 0, 1, d), np.inf),
            axis=1,
        )
    return HOLE_CENTRE + reach[:, None] * d


def part() -> trimesh.Trimesh:
    theta = np.linspace(0.0, 2 * np.pi, AROUND, endpoint=False)
    inner = HOLE_CENTRE + HOLE_RADIUS * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    outer = outline(theta)
    s = np.linspace(0.0, 1.0, RINGS + 1)[:, None, None] ** 1.3  # rings denser near the hole
    uv = (1 - s) * inner[None] + s * outer[None]  # (rings, around, 2)
    top = np.concatenate([uv, top_height(uv[..., 0], uv[..., 1])[..., None]], axis=2)
    bottom = np.concatenate([uv, np.full((*uv.shape[:2], 1), -THICKNESS)], axis=2)
    n = (RINGS + 1) * AROUND
    vertices = np.concatenate([top.reshape(-1, 3), bottom.reshape(-1, 3)])

    def index(ring: int, k: int, layer: int) -> int:
        return layer * n + ring * AROUND + k % AROUND

    faces = []
    for r in range(RINGS):
        for k in range(AROUND):
            a, b = index(r, k, 0), index(r, k + 1, 0)
            c, d = index(r + 1, k + 1, 0), index(r + 1, k, 0)
            faces += [[a, d, c], [a, c, b]]  # the top, seen from above
            faces += [[a + n, c + n, d + n], [a + n, b + n, c + n]]  # the bottom
    for ring, sign in ((0, 1), (RINGS, -1)):  # the hole's wall and the outer wall
        for k in range(AROUND):
            a, b = index(ring, k, 0), index(ring, k + 1, 0)
            c, d = index(ring, k + 1, 1), index(ring, k, 1)
            faces += [[a, b, c], [a, c, d]] if sign > 0 else [[a, c, b], [a, d, c]]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if mesh.volume < 0:  # outward normals, as a CAD export has them
        mesh.invert()
    return mesh


def main() -> None:
    mesh = part()
    assert mesh.is_watertight, "the part must be closed"
    out = Path("freeform-part.stl")  # in the folder it is run from
    mesh.export(out)
    print(f"wrote {out.name}: {len(mesh.faces)} faces, {mesh.volume / 1e3:.1f} cm^3, in mm")


if __name__ == "__main__":
    main()

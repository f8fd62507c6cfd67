"""Write freeform-part.cls: APT CL data for the free-form part, as a CAM post writes it.

The tool path is cmffc's own row plan on the part (rows 10 mm apart along the part's x,
waypoints every 2 mm, 2.5 mm kept from the edges and the hole, lifting over the hole as a
CAM that retracts there does), in the part's frame and in millimetres: ``UNITS/MM``,
``MULTAX/ON``, ``FEDRAT/2400,MMPM`` (40 mm/s), a ``RAPID`` before each segment's first
point, ``GOTO/x,y,z,i,j,k`` with the tool vector along the
part's outward normal, and the records a CAM post adds around them (``PARTNO``,
``CUTTER``, ``SPINDL``, ``COOLNT``), which cmffc skips and counts. Run it from this
folder, after make_part.py:

    python make_cl.py
"""

from __future__ import annotations

from pathlib import Path

from cmffc.control.planning import mesh_raster
from cmffc.world.mesh import MeshSurface, load_mesh


def main() -> None:
    part = load_mesh("freeform-part.stl", "mm")
    surface = MeshSurface(part.vertices, part.faces, [0.0, 0.0, 0.1], [0.0, 0.0, -1.0], 1e4, 0.0)
    plan = mesh_raster(
        surface, [0, 0, -1], [1, 0, 0], 0.010, 0.002, margin=0.0025, around_holes=False
    )
    lines = [
        "PARTNO/FREEFORM PLATE, CMFFC EXAMPLE",
        "UNITS/MM",
        "MULTAX/ON",
        "CUTTER/6.0000",
        "SPINDL/OFF",
        "COOLNT/OFF",
        "FEDRAT/2400.0000,MMPM",
    ]
    for segment in plan.segments:
        lines.append("RAPID")
        for p, n in zip(segment.points * 1000.0, segment.normals, strict=True):
            lines.append(f"GOTO/{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},{n[0]:.6f},{n[1]:.6f},{n[2]:.6f}")
    lines += ["END", "FINI"]
    out = Path("freeform-part.cls")  # in the folder it is run from
    out.write_text("\n".join(lines) + "\n")
    points = sum(len(s.points) for s in plan.segments)
    print(f"wrote {out.name}: {len(plan.segments)} segments, {points} points, in mm")


if __name__ == "__main__":
    main()

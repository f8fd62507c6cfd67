"""The scenario's variants: the object's ``shape`` and the path's ``shape``, one class each.

Each is a pydantic discriminated union on ``shape``: a key that belongs to another shape,
or one that a shape needs and lacks, is refused by the schema with the file and the key
path, like any other key. A missing ``shape`` is a plane (an object) or a line (a path).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

__all__ = [
    "PLANNED",
    "VARIANTS",
    "CircleSpec",
    "ClSpec",
    "CylinderSpec",
    "HeightFieldSpec",
    "LineSpec",
    "MeshBoundarySpec",
    "MeshRasterSpec",
    "MeshSpec",
    "ObjectSpec",
    "PathSpec",
    "PlaneSpec",
    "RasterSpec",
    "SphereSpec",
    "SubstrateSpec",
    "WaypointsSpec",
]

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


def key(description: str, unit: str | None = None, **kwargs: Any) -> Any:
    """A schema key: its description, unit (shown in the reference) and pydantic options."""
    extra: dict[str, Any] | None = {"unit": unit} if unit else None
    return Field(description=description, json_schema_extra=extra, **kwargs)


class Strict(BaseModel):
    """A section of a scenario: unknown keys refused, no silent type conversion, frozen."""

    # strict: a boolean or a string is not silently read as a number
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class SubstrateSpec(Strict):
    """What lies under a top layer: a soft coating over metal, a pad on a part."""

    depth: Positive = key(
        "thickness of the top layer (object.stiffness, object.damping) above the substrate", "m"
    )
    stiffness: Positive = key(
        "the substrate's stiffness; the spring force goes on from its value at the interface", "N/m"
    )
    damping: NonNegative = key("the substrate's viscosity", "N·s/m")


class _Material(Strict):
    """The spring–damper object of Eq. (12): what every shape has."""

    direction: Vector3 = key(
        "approach direction in the base frame (non-zero; normalised); the surface faces it",
        default=[1.0, 0.0, 0.0],
    )
    stiffness: Positive = key("the object's stiffness Km", "N/m")
    damping: NonNegative = key("the object's viscosity Bm", "N·s/m")
    friction: NonNegative = key(
        "Coulomb friction μ between tool and surface (regularised below 1 mm/s of slip)",
        default=0.0,
    )

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: list[float]) -> list[float]:
        if not np.linalg.norm(v) > 1e-9:
            raise ValueError("the approach direction must be a non-zero vector")
        return v


class _Object(_Material):
    """An analytic shape, placed by its gap from the start along the approach."""

    distance: Positive = key("gap from the start tool point to the surface, along direction", "m")


class PlaneSpec(_Object):
    """A plane facing the approach; ``[object.substrate]`` makes it layered."""

    shape: Literal["plane"] = key("the workpiece's shape", default="plane")
    substrate: SubstrateSpec | None = key(
        "a substrate under a top layer of the object's stiffness (omit: one material)",
        default=None,
    )


class SphereSpec(_Object):
    """A sphere whose centre lies on the approach line, ``distance + radius`` away."""

    shape: Literal["sphere"] = key("the workpiece's shape")
    radius: Positive = key("the sphere's radius", "m")


class CylinderSpec(_Object):
    """A cylinder met on its side: its axis crosses the approach line ``distance + radius`` away."""

    shape: Literal["cylinder"] = key("the workpiece's shape")
    radius: Positive = key("the cylinder's radius", "m")
    axis: Vector3 = key("the cylinder's axis direction, perpendicular to direction")

    @model_validator(mode="after")
    def _side_on(self) -> CylinderSpec:
        a, d = np.asarray(self.axis), np.asarray(self.direction)
        if not np.linalg.norm(a) > 1e-9:
            raise ValueError("object.axis must be a non-zero vector")
        if abs(float(a @ d)) > 1e-6 * float(np.linalg.norm(a) * np.linalg.norm(d)):
            raise ValueError(
                "object.axis must be perpendicular to object.direction (the approach meets "
                "the cylinder's side)"
            )
        return self


class HeightFieldSpec(_Object):
    """A scanned part: a grid of heights over the plane facing the approach.

    Its u = v = 0 lies on the approach line (`cmffc.world.heightfield.HeightField`).
    """

    shape: Literal["heightfield"] = key("the workpiece's shape")
    file: str = key(
        "the height field's grid: a CSV of u, v, height [m] or an .npz of u, v, height; "
        "relative to the scenario file. Heights are along the outward normal (-direction), "
        "shifted so that the surface at u = v = 0 lies distance away"
    )
    u_axis: Vector3 | None = key(
        "the height field's u axis in the base frame, projected onto the plane facing the "
        "approach (default: base x, or base y if x is along direction)",
        default=None,
    )


class MeshSpec(_Material):
    """A part from CAD: an STL, OBJ or PLY mesh placed in the base frame.

    The approach line's first hit on the part is the contact (there is no ``distance``);
    a line that misses the part is refused, naming where it passes
    (`cmffc.world.mesh.MeshSurface`).
    """

    shape: Literal["mesh"] = key("the workpiece's shape")
    file: str = key(
        "the part's mesh: STL (ASCII or binary), OBJ or PLY; relative to the scenario file "
        "(extra cmffc[mesh])"
    )
    units: Literal["m", "mm", "inch"] = key("the file's length unit", default="m")
    position: Vector3 = key(
        "where the file's origin lies in the robot's base frame", "m", default=[0.0, 0.0, 0.0]
    )
    rotation: Vector3 = key(
        "the file's axes in the base frame as A, B, C (KUKA's, as sensor.mount_abc_deg): "
        "R = Rz(A) Ry(B) Rx(C)",
        "deg",
        default=[0.0, 0.0, 0.0],
    )
    feature_angle: Annotated[float, Field(gt=0, lt=180, allow_inf_nan=False)] = key(
        "faces meeting at a larger angle meet at a sharp edge (a box's); below it the mesh "
        "is read as a smooth surface",
        "deg",
        default=30.0,
    )
    substrate: SubstrateSpec | None = key(
        "a substrate under a top layer of the object's stiffness (omit: one material)",
        default=None,
    )


class _Path(Strict):
    """A path along the surface under force: what every shape has."""

    direction: Vector3 = key(
        "the first stroke's direction (u) in the base frame (projected onto the surface)"
    )
    speed: Positive = key("the tangential cruising speed", "m/s")
    ramp_time: Positive = key("time to reach the speed, and to stop", "s", default=0.5)
    dwell: NonNegative = key("time in force mode before the stroke starts", "s", default=0.5)
    tilt: Annotated[float, Field(gt=-60.0, lt=60.0, allow_inf_nan=False)] = key(
        "the tool's lean from the normal along the path (a lead angle), about the axis "
        "across the first stroke, normal x direction; reached over the dwell",
        "deg",
        default=0.0,
    )


class LineSpec(_Path):
    """One stroke of ``length``."""

    shape: Literal["line"] = key("the path's kind", default="line")
    length: Positive = key("the stroke's length", "m")


class RasterSpec(_Path):
    """``rows`` strokes of ``length``, ``spacing`` apart: a zig-zag."""

    shape: Literal["raster"] = key("the path's kind")
    length: Positive = key("a stroke's length", "m")
    rows: Annotated[int, Field(ge=1)] = key("strokes of the raster", default=1)
    spacing: Positive = key("the distance between the strokes", "m")


class WaypointsSpec(_Path):
    """Strokes between the points of a CSV file (u along ``direction``, v across it)."""

    shape: Literal["waypoints"] = key("the path's kind")
    file: str = key("CSV of waypoints u, v [m] from the rest point; relative to the scenario file")


class CircleSpec(_Path):
    """``turns`` times round a circle of ``radius`` that leaves the rest point along u."""

    shape: Literal["circle"] = key("the path's kind")
    radius: Positive = key("the circle's radius", "m")
    turns: Positive = key("how many times round", default=1.0)


class _PlannedPath(_Path):
    """A path planned on a mesh part: contact segments, with air moves between them."""

    clearance: Positive = key(
        "how far the tool lifts off between segments, and how far above a segment's first "
        "waypoint its approach starts",
        "m",
        default=0.01,
    )
    air_speed: Positive = key("the speed of the moves in the air", "m/s", default=0.05)
    feeds: str | None = key(
        "a CSV of a feed per waypoint, columns segment, waypoint, speed [m/s], in the plan's "
        "order (as `cmffc plan --even-removal` writes it), relative to the scenario file; "
        "default: path.speed throughout",
        default=None,
    )


class MeshRasterSpec(_PlannedPath):
    """Rows planned on a mesh part: cut by parallel planes, split at holes, as a snake."""

    shape: Literal["mesh-raster"] = key("the path's kind")
    spacing: Positive = key("the distance between the rows, across direction", "m")
    point_spacing: Positive = key("the distance between waypoints along a row", "m", default=0.002)
    margin: NonNegative = key("how far inside the region's edge the rows end", "m", default=0.0)
    around_holes: bool = key(
        "with a margin, a row cut at a hole goes on round it, margin from its edge, in "
        "contact (the shorter way); false lifts over the hole",
        default=True,
    )
    region_angle: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)] = key(
        "the worked region: the faces whose normals lie within this angle of the direction "
        "facing the approach (-object.direction)",
        "deg",
        default=80.0,
    )


class MeshBoundarySpec(_PlannedPath):
    """One pass along each loop of a mesh part's region edge (the outer edge first)."""

    shape: Literal["mesh-boundary"] = key("the path's kind")
    direction: Vector3 = key(
        "the direction the tilt leans along at the start (the pass follows the edge)",
        default=[1.0, 0.0, 0.0],
    )
    point_spacing: Positive = key("the distance between waypoints", "m", default=0.002)
    margin: NonNegative = key("how far inside the region's edge the pass runs", "m", default=0.0)
    region_angle: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)] = key(
        "the worked region: faces within this angle of facing the approach", "deg", default=80.0
    )


class ClSpec(_PlannedPath):
    """A CAM system's tool path: APT CL data, or a CSV of points and tool vectors."""

    shape: Literal["cl"] = key("the path's kind")
    file: str = key(
        "the CL file, relative to the scenario file: APT records (.cls, .apt, .cl: GOTO, "
        "RAPID, FEDRAT, UNITS, MULTAX, END/FINI) or a CSV of x, y, z [m], i, j, k; in the "
        "part's frame, placed with it"
    )
    direction: Vector3 = key(
        "the direction the tilt leans along at the start (the CL points give the path)",
        default=[1.0, 0.0, 0.0],
    )
    speed: Positive = key("the cruising speed where the file gives no FEDRAT", "m/s")


def _shape(default: str) -> Any:
    def tag(value: Any) -> str:
        if isinstance(value, dict):
            return str(value.get("shape", default))
        return str(value.shape)  # a validated section

    return Discriminator(tag)


#: The variant classes of each section, by ``shape``.
VARIANTS: dict[str, dict[str, type[Strict]]] = {
    "object": {
        "plane": PlaneSpec,
        "sphere": SphereSpec,
        "cylinder": CylinderSpec,
        "heightfield": HeightFieldSpec,
        "mesh": MeshSpec,
    },
    "path": {
        "line": LineSpec,
        "raster": RasterSpec,
        "waypoints": WaypointsSpec,
        "circle": CircleSpec,
        "mesh-raster": MeshRasterSpec,
        "mesh-boundary": MeshBoundarySpec,
        "cl": ClSpec,
    },
}

#: The object of Eq. (12): one class per shape, chosen by ``shape`` (default ``"plane"``).
ObjectSpec = Annotated[
    Annotated[PlaneSpec, Tag("plane")]
    | Annotated[SphereSpec, Tag("sphere")]
    | Annotated[CylinderSpec, Tag("cylinder")]
    | Annotated[HeightFieldSpec, Tag("heightfield")]
    | Annotated[MeshSpec, Tag("mesh")],
    _shape("plane"),
]
#: The path kinds planned on a mesh part (``object.shape = "mesh"``).
PLANNED = ("mesh-raster", "mesh-boundary", "cl")
#: A path along the surface: one class per kind, chosen by ``shape`` (default ``"line"``).
PathSpec = Annotated[
    Annotated[LineSpec, Tag("line")]
    | Annotated[RasterSpec, Tag("raster")]
    | Annotated[WaypointsSpec, Tag("waypoints")]
    | Annotated[CircleSpec, Tag("circle")]
    | Annotated[MeshRasterSpec, Tag("mesh-raster")]
    | Annotated[MeshBoundarySpec, Tag("mesh-boundary")]
    | Annotated[ClSpec, Tag("cl")],
    _shape("line"),
]

"""3-D recordings of a run for the rerun viewer (cmffc[viz]); written headless.

`record()` writes a `.rrd` file of a `cmffc.sim.results.SimulationResult`: open it with
``rerun FILE.rrd``. On one timeline, ``time`` [s], it holds

* ``world/arm/<link>``: each link's pose, under the link's name in the robot's model,
  with its mesh where the model has one (a URDF's ``package://`` addresses resolved
  next to the URDF; the collision meshes stand in for COLLADA visuals, which rerun does
  not read), and ``world/arm/skeleton``, the line through the joints and the tool point
  (all a PUMA560 has: it has no URDF);
* ``world/tool``: the tool frame (its axes);
* ``world/contact/point`` and ``world/contact/force``: the contact point and the force on
  the tool, an arrow along the local normal whose length is the logged contact force
  (``force_scale`` metres per newton), present while the tool touches;
* ``world/path/actual`` and ``world/path/desired``: the tool point's path and the
  supervisor's desired one; ``world/object``: the workpiece (plane, sphere or cylinder);
* ``plots/force/contact`` and ``plots/force/desired`` [N], ``plots/damping/<axis>``
  [N·s/m; N·m·s/rad] and ``plots/mode`` (0 approach, 1 compliance, 2 force).

The values are the result's own: the contact-force series is the CSV's ``contact_force``
column at the CSV's times. rerun-sdk is imported only here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from cmffc.analysis.removal import RemovalMap
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.sim.results import SimulationResult
from cmffc.world.mesh import MeshSurface
from cmffc.world.surfaces import Cylinder, Plane, Sphere, Surface

__all__ = [
    "DEPTH_COLOURS",
    "MODES",
    "Trace",
    "depth_colours",
    "link_meshes",
    "record",
    "record_trace",
    "require_rerun",
]

#: The value ``plots/mode`` takes for each supervisor mode.
MODES = {"approach": 0.0, "compliance": 1.0, "force": 2.0}
_AXES = ("x", "y", "z", "rx", "ry", "rz")


def require_rerun() -> Any:
    """The ``rerun`` module, or a `ConfigError` saying how to install it."""
    try:
        import rerun
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ConfigError("--rerun needs rerun-sdk: pip install 'cmffc[viz]'") from e
    return rerun


def _resolve(address: str, urdf: Path) -> Path | None:
    """A mesh's file from its URDF address (``package://PKG/...`` or a path), or None."""
    if address.startswith("package://"):
        package, _, rest = address[len("package://") :].partition("/")
        for folder in urdf.resolve().parents:  # the package's folder is up the tree
            candidate = folder / rest if folder.name == package else folder / package / rest
            if candidate.is_file():
                return candidate
        return None
    path = Path(address.removeprefix("file://"))
    path = path if path.is_absolute() else urdf.parent / path
    return path if path.is_file() else None


def link_meshes(urdf: Path) -> dict[str, list[tuple[Path, np.ndarray, np.ndarray]]]:
    """Each URDF link's meshes: (file, 4×4 origin in the link frame, scale (3,)).

    The visual meshes where rerun reads them (STL, OBJ, glTF), else the collision ones.
    """
    import defusedxml.ElementTree as SafeET  # type: ignore[import-untyped]

    readable = (".stl", ".obj", ".glb", ".gltf")
    root = SafeET.parse(str(urdf)).getroot()
    out: dict[str, list[tuple[Path, np.ndarray, np.ndarray]]] = {}
    for link in root.iter("link"):
        for kind in ("visual", "collision"):
            found = []
            for element in link.findall(kind):
                mesh = element.find("geometry/mesh")
                if mesh is None or not mesh.get("filename", "").lower().endswith(readable):
                    continue
                path = _resolve(mesh.get("filename", ""), urdf)
                if path is None:
                    continue
                origin = element.find("origin")
                xyz = [0.0] * 3 if origin is None else origin.get("xyz", "0 0 0").split()
                rpy = [0.0] * 3 if origin is None else origin.get("rpy", "0 0 0").split()
                placement = np.eye(4)
                placement[:3, :3] = pin.rpy.rpyToMatrix(*(float(v) for v in rpy))
                placement[:3, 3] = [float(v) for v in xyz]
                scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                found.append((path, placement, scale))
            if found:
                out[link.get("name", "")] = found
                break
    return out


@dataclass(frozen=True)
class Trace:
    """What a recording draws, sample by sample (a simulation's or a robot session's).

    Attributes:
        name: the run's name.
        t: sample times [s], (samples,).
        q: joint angles [rad], (samples, n).
        contact_force: the contact force along the normal [N], (samples,).
        position: the tool point [m], base frame, (samples, 3).
        desired_position: the supervisor's desired tool point [m], (samples, 3), or None.
        desired_force: the desired force in use [N], (samples,), or None.
        damping: the desired damping per axis, (samples, 6), or None.
        mode: the supervisor's mode per sample, or None.
    """

    name: str
    t: np.ndarray
    q: np.ndarray
    contact_force: np.ndarray
    position: np.ndarray
    desired_position: np.ndarray | None = None
    desired_force: np.ndarray | None = None
    damping: np.ndarray | None = None
    mode: np.ndarray | None = None

    @classmethod
    def of(cls, result: SimulationResult) -> Trace:
        """A simulation's trace."""
        return cls(
            result.name,
            np.asarray(result.t, dtype=float),
            np.asarray(result.q, dtype=float),
            np.asarray(result.contact_force, dtype=float),
            np.asarray(result.position, dtype=float),
            np.asarray(result.desired_position, dtype=float),
            np.asarray(result.desired_force_trace, dtype=float),
            np.asarray(result.damping, dtype=float),
            np.asarray(result.mode),
        )


def _frames(robot: Robot) -> list[tuple[str, int]]:
    """The model's link frames (BODY frames: the URDF's links), name and id."""
    model = robot.model
    return [
        (f.name, i)
        for i, f in enumerate(model.frames)
        if f.type == pin.FrameType.BODY and f.name != "universe"
    ]


def record(
    result: SimulationResult,
    robot: Robot,
    surface: Surface,
    path: str | Path,
    *,
    force_scale: float = 0.01,
    name: str | None = None,
    planned: Sequence[np.ndarray] = (),
    removal: RemovalMap | None = None,
) -> Path:
    """Write ``result`` as a rerun recording to ``path`` (a ``.rrd`` file); returns it.

    Args:
        result: the run's log.
        robot: the arm it ran (its kinematics draw the links; the result holds q).
        surface: the workpiece (a mesh part is drawn as its mesh).
        path: the file to write.
        force_scale: the force arrow's length per newton [m/N].
        name: the recording's application id (default: the result's name).
        planned: a planned job's segments, each its waypoints [m] (n_k, 3), drawn as
            ``world/path/planned``.
        removal: the depth removed, with its history (`RemovalMap.history`): drawn as
            ``world/removal``, the part's sites coloured by depth, growing over time.

    Raises:
        ConfigError: rerun-sdk is not installed, or the file cannot be written.
    """
    return record_trace(
        Trace.of(result),
        robot,
        surface,
        path,
        force_scale=force_scale,
        name=name,
        planned=planned,
        removal=removal,
    )


def record_trace(
    trace: Trace,
    robot: Robot,
    surface: Surface,
    path: str | Path,
    *,
    force_scale: float = 0.01,
    name: str | None = None,
    planned: Sequence[np.ndarray] = (),
    removal: RemovalMap | None = None,
) -> Path:
    """Write ``trace`` as a rerun recording to ``path``; as `record()`."""
    rr = require_rerun()
    out = Path(path)
    if not out.parent.is_dir():
        raise ConfigError(f"--rerun {str(out)!r}: the folder {str(out.parent)!r} does not exist")
    rec = rr.RecordingStream(f"cmffc-{name or trace.name}")
    rec.save(out, default_blueprint=_layout())
    t = trace.t
    times = [rr.TimeColumn("time", duration=t)]
    model, data = robot.model, robot.model.createData()
    frames = _frames(robot)
    joints = model.njoints
    poses = {fid: np.empty((t.size, 4, 4)) for _, fid in frames}
    tool = np.empty((t.size, 4, 4))
    skeleton = np.empty((t.size, joints, 3))
    for k, q in enumerate(trace.q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        for _, fid in frames:
            poses[fid][k] = data.oMf[fid].homogeneous
        tool[k] = data.oMf[robot.tool_frame_id].homogeneous
        skeleton[k, :-1] = [data.oMi[j].translation for j in range(1, joints)]
        skeleton[k, -1] = tool[k, :3, 3]

    def transforms(entity: str, m: np.ndarray) -> None:
        rec.send_columns(
            entity, times, rr.Transform3D.columns(translation=m[:, :3, 3], mat3x3=m[:, :3, :3])
        )

    meshes = link_meshes(robot.urdf) if robot.urdf is not None else {}
    for link, fid in frames:
        entity = f"world/arm/{link}"
        transforms(entity, poses[fid])
        for i, (mesh, placement, scale) in enumerate(meshes.get(link, [])):
            child = f"{entity}/mesh{i}"
            rec.log(
                child,
                rr.Transform3D(translation=placement[:3, 3], mat3x3=placement[:3, :3], scale=scale),
                static=True,
            )
            rec.log(child, rr.Asset3D(path=mesh), static=True)
    rec.send_columns(
        "world/arm/skeleton",
        times,
        rr.LineStrips3D.columns(strips=list(skeleton)).partition([1] * t.size),
    )
    transforms("world/tool", tool)
    rec.log("world/tool", rr.TransformAxes3D(0.05), static=True)
    _contact(rec, rr, times, trace, surface, force_scale)
    rec.log("world/path/actual", rr.LineStrips3D([trace.position]), static=True)
    if trace.desired_position is not None:
        desired = trace.desired_position[np.all(np.isfinite(trace.desired_position), axis=1)]
        if desired.size:
            rec.log("world/path/desired", rr.LineStrips3D([desired]), static=True)
    if len(planned):
        rec.log(
            "world/path/planned", rr.LineStrips3D([np.asarray(p) for p in planned]), static=True
        )
    _workpiece(rec, rr, surface)
    _series(rec, rr, times, trace)
    if removal is not None:
        _removal(rec, rr, removal)
    rec.flush()
    rec.disconnect()
    return out


def _layout() -> Any:
    """The viewer's default layout: the 3-D scene beside force, damping and mode."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="arm, tool and part"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/plots/force", name="force [N]"),
                rrb.TimeSeriesView(origin="/plots/damping", name="desired damping"),
                rrb.TimeSeriesView(origin="/plots/mode", name="mode (0 approach, 2 force)"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="time"),
        collapse_panels=True,
    )


def _contact(
    rec: Any, rr: Any, times: list[Any], trace: Trace, surface: Surface, scale: float
) -> None:
    force, position = trace.contact_force, trace.position
    touching = np.isfinite(force) & (force > 0.0)
    normals = np.array([surface.surface_normal(p) for p in position])
    lengths = touching.astype(int).tolist()
    rec.send_columns(
        "world/contact/point",
        times,
        rr.Points3D.columns(positions=position[touching]).partition(lengths),
    )
    rec.send_columns(
        "world/contact/force",
        times,
        rr.Arrows3D.columns(
            origins=position[touching],
            vectors=(normals * (scale * np.where(touching, force, 0.0))[:, None])[touching],
        ).partition(lengths),
    )


def _series(rec: Any, rr: Any, times: list[Any], trace: Trace) -> None:
    rec.send_columns("plots/force/contact", times, rr.Scalars.columns(scalars=trace.contact_force))
    if trace.desired_force is not None and np.any(np.isfinite(trace.desired_force)):
        rec.send_columns(
            "plots/force/desired", times, rr.Scalars.columns(scalars=trace.desired_force)
        )
    if trace.damping is not None:
        for i, axis in enumerate(_AXES):
            rec.send_columns(
                f"plots/damping/{axis}", times, rr.Scalars.columns(scalars=trace.damping[:, i])
            )
    if trace.mode is not None:
        modes = [MODES.get(str(m), math.nan) for m in trace.mode]
        rec.send_columns("plots/mode", times, rr.Scalars.columns(scalars=modes))


#: The depth's colours, from none to the deepest (viridis's ends and middle), RGB.
DEPTH_COLOURS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]]
)


def depth_colours(depth: np.ndarray, top: float) -> np.ndarray:
    """Colours (N, 3) uint8 for depths [m] from 0 to ``top`` (above it: the top colour)."""
    r = np.clip(depth / top if top > 0 else np.zeros_like(depth), 0.0, 1.0)
    x = r * (len(DEPTH_COLOURS) - 1)
    i = np.minimum(x.astype(int), len(DEPTH_COLOURS) - 2)
    f = (x - i)[:, None]
    out: np.ndarray = ((1 - f) * DEPTH_COLOURS[i] + f * DEPTH_COLOURS[i + 1]).astype(np.uint8)
    return out


def _removal(rec: Any, rr: Any, removal: RemovalMap) -> None:
    """The part's sites coloured by the depth removed so far, at each snapshot's time.

    The colours span the region's final depths to their 99th percentile, as the map's.
    """
    sites = removal.sites
    judged = removal.depth[sites.region] if np.any(sites.region) else removal.depth
    top = float(np.percentile(judged, 99.0)) if judged.size else 0.0
    steps = removal.history or ((math.nan, removal.depth),)
    for time, depth in steps:
        if math.isfinite(time):
            rec.set_time("time", duration=time)
        colours = depth_colours(depth, top)
        if sites.faces is not None:
            rec.log(
                "world/removal",
                rr.Mesh3D(
                    vertex_positions=sites.points,
                    triangle_indices=sites.faces,
                    vertex_colors=colours,
                ),
                static=not math.isfinite(time),
            )
        else:
            rec.log(
                "world/removal",
                rr.Points3D(sites.points, colors=colours, radii=0.5 * sites.spacing),
                static=not math.isfinite(time),
            )


def _workpiece(rec: Any, rr: Any, surface: Surface) -> None:
    colour = [150, 150, 160, 120]
    if isinstance(surface, Plane):
        z = surface.normal
        x = np.cross([1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        rotation = np.column_stack((x, np.cross(z, x), z))
        centre = surface.point - 0.005 * z
        rec.log(
            "world/object",
            rr.Boxes3D(
                centers=[centre],
                half_sizes=[[0.3, 0.3, 0.005]],
                quaternions=[_xyzw(rotation)],
                colors=[colour],
            ),
            static=True,
        )
    elif isinstance(surface, Sphere):
        rec.log(
            "world/object",
            rr.Ellipsoids3D(
                centers=[surface.center], half_sizes=[[surface.radius] * 3], colors=[colour]
            ),
            static=True,
        )
    elif isinstance(surface, MeshSurface):
        rec.log(
            "world/object",
            rr.Mesh3D(
                vertex_positions=surface.vertices,
                triangle_indices=surface.faces,
                albedo_factor=colour,
            ),
            static=True,
        )
    elif isinstance(surface, Cylinder):
        z = surface.axis
        x = np.cross([1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        rotation = np.column_stack((x, np.cross(z, x), z))
        rec.log(
            "world/object",
            rr.Cylinders3D(
                centers=[surface.center],
                lengths=[0.6],
                radii=[surface.radius],
                quaternions=[_xyzw(rotation)],
                colors=[colour],
            ),
            static=True,
        )


def _xyzw(rotation: np.ndarray) -> list[float]:
    q = pin.Quaternion(rotation).normalized()
    return [q.x, q.y, q.z, q.w]

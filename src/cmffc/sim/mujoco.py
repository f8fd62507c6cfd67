r"""The MuJoCo plant: the same arm, object and servo on a physics engine written by others.

`mjcf()` writes a MuJoCo model of a `cmffc.model.robot.Robot` and its workpiece;
`MujocoArm` is a `cmffc.sim.plant.SampledPlant` that runs it under the scenario's own
servo (the same code as `cmffc.sim.plant.ServoedArm`, whose delays and hold it shares).
MuJoCo (`cmffc[mujoco]`) is imported only when one is built.

**The arm.** One body per Pinocchio joint, at the joint's placement, with the joint's
mass, centre of mass and full inertia written at full precision (MuJoCo's own writer
keeps 6 digits). The motor inertia $J_m G^2$ is the joint's ``armature``, the viscous
friction its ``damping``; the Coulomb friction, asymmetric on the PUMA560 while MuJoCo's
``frictionloss`` is symmetric, is applied as a generalised force each step, as
`cmffc.model.robot.JointFriction` defines it. Links need no meshes: only the tool
collides. MuJoCo refuses inertias that break the triangle inequality (A + B ≥ C) and
moving bodies without mass. Two exact repairs are made, and anything else is refused
with the reason (`balanceinertia` would change the dynamics):

* a body that turns about one fixed axis only (its parent is the fixed base) shows
  nothing but its inertia about that axis: its other principal moments and a mass on
  the axis are free to set (the PUMA560's link 1 has no mass and a singular inertia);
* an excess $\delta$ about a body's own joint axis $a_i$ is taken out of the body and put
  back as the armature of a fixed tendon whose length rate is $\omega_i \cdot a_i =
  \sum_j (a_j \cdot a_i)\,\dot q_j$, exact where those coefficients do not change with
  the pose (checked at random poses; the PUMA560's link 3).

**The object** keeps its $K_m$ [N/m] and $B_m$ [N·s/m] in physical units: the part
is a body on a slide joint along the surface's normal whose ``stiffness`` is $K_m$ and
``damping`` $B_m$, behind a stiff contact with a sphere at the tool point; the joint
takes the friction, as a clamped part does. On a curved part the slide's axis is set to
the local normal at the tool point before each servo period, so that the surface gives
along the normal it has there (a fixed axis would make a sphere twice as stiff 46°
away from it, by $1/\cos^2$). At rest the part's spring carries the force, so the
penetration is $F/K_m$ plus the contact's own softness, which the contact's settings
keep to 0.2 % of it or less (measured in the tests and in docs/plants.md). The part
has a small mass (`part_mass()`, 3 g or more), with gravity compensated, so that its
own mode stays integrable; the arm's effective mass at the tool is some kilograms.
Unlike Eq. (12), a part that the tool leaves springs back at the rate $K_m/B_m$
instead of at once. The geometry is the scenario's shape shrunk by the tool sphere's
radius, so that contact begins when the tool point reaches the nominal surface: a box
for a plane, a sphere, a capsule for a cylinder (its side is exact), and for a scanned
part an ``hfield`` sampled from its spline every `HFIELD_SPACING` (where MuJoCo's force
spikes as the tool crosses the triangles' edges: docs/plants.md). A mesh part is a box on
the smooth surface's tangent plane under the tool (`_mesh_patch`), moved there before each
servo period with the slide's axis, or, with ``mesh="hfield"``, resampled as an hfield.
A layered part's joint has no spring: its layered law
(`cmffc.world.surfaces.Surface.spring_force`) is applied to it as a force each step,
since MuJoCo's joint spring is linear. Coulomb's μ is MuJoCo's elliptic friction cone;
with three slide joints instead of one (a part free to move along the surface too), the
friction drags the light part and it sticks and slips (measured: 18 % of Fd RMS and 8
contact losses on the sphere polishing job).

**The contact's settings** were chosen by measurement, not derived: the normal rows'
time constant 2 h and impedance 0.999 and the part's mass, from four combinations, by
the static press at $K_m$ = 1e3 to 1e6 N/m and by `cmffc-critical`'s trace (an
impedance of 0.9999 with a part of 1 to 3 g chatters, ±3 N about 10 N at 1e4 and 1e5
N/m; 0.99 leaves 2 % of contact softness in the penetration at 1e5 and 1e6 N/m). The
friction rows have their own time constant (``solreffriction``) of 0.3 s: with the
normal rows' 0.2 ms, MuJoCo's elliptic cone trades the normal residual for the
tangential one and a tool sliding at 50 mm/s bounces (±6 N about 10 N at μ = 0.01 to
0.3; the polishing jobs lose contact tens of times); from 0.1 s to 0.5 s the sliding
friction is μ F_n to 0.1 % and the normal force is steady.

**Integration.** ``implicitfast`` (joint damping implicit) at ``servo period /
substeps`` (10 by default); the servo's torque is held over its period.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cmffc.exceptions import ConfigError, ModelError
from cmffc.model.robot import Robot
from cmffc.sim.loop import MESH_CONTACTS
from cmffc.sim.plant import Servo, ServoedArm, _start
from cmffc.world.heightfield import HeightField
from cmffc.world.mesh import MeshSurface
from cmffc.world.surfaces import Cylinder, Plane, Sphere, Surface

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "DEFAULT_SUBSTEPS",
    "TOOL_RADIUS",
    "MujocoArm",
    "MujocoModel",
    "mjcf",
    "part_mass",
    "pretty",
    "require_mujoco",
]

#: MuJoCo steps per servo period by default.
DEFAULT_SUBSTEPS = 10
#: Radius of the tool's contact sphere [m]; the part is shrunk by it.
TOOL_RADIUS = 1e-3
#: The contact's time constant in time steps (MuJoCo's solref[0] / timestep; ≥ 2).
CONTACT_TIME = 2.0
#: The friction rows' own time constant [s] (MuJoCo's solreffriction[0]).
FRICTION_TIME = 0.3
#: The contact's impedance d (MuJoCo's solimp, the same at every depth).
CONTACT_IMPEDANCE = 0.999
#: The part's least mass [kg].
PART_MASS = 3e-3
#: The mass [kg] put on a massless body that turns about a fixed axis (on that axis).
_AXIS_MASS = 1e-6
#: Relative margin [of the trace] by which repaired inertias satisfy A + B ≥ C.
_MARGIN = 1e-6
_POSES = 20  # random poses at which a tendon's coefficients are checked
_PART_EXTENT = 1.0  # half-size [m] of a plane's box and half-length of a cylinder


def require_mujoco() -> Any:
    """The `mujoco` module, or a `ConfigError` saying how to install it."""
    try:
        import mujoco
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ConfigError(
            "simulation.plant = 'mujoco' needs MuJoCo: pip install 'cmffc[mujoco]'"
        ) from e
    return mujoco


def _f(x: float) -> str:
    """``x`` at full precision (repr round-trips a float exactly)."""
    return repr(float(x))


def _v(values: npt.ArrayLike) -> str:
    return " ".join(_f(x) for x in np.asarray(values, dtype=float).ravel())


def _quat(rotation: np.ndarray) -> str:
    """MuJoCo's (w, x, y, z) of a rotation matrix."""
    q = pin.Quaternion(np.asarray(rotation, dtype=float)).normalized()
    return _v((q.w, q.x, q.y, q.z))


def _fullinertia(inertia: np.ndarray) -> str:
    """MuJoCo's ``fullinertia`` order: Ixx Iyy Izz Ixy Ixz Iyz."""
    i = inertia
    return _v((i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]))


def _triangle(inertia: np.ndarray) -> float:
    """The least (λi + λj − λk) over the principal moments: ≥ 0 for a physical inertia."""
    lam = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    return float(min(lam[0] + lam[1] - lam[2], lam[0] + lam[2] - lam[1], lam[1] + lam[2] - lam[0]))


def _valid(inertia: np.ndarray) -> bool:
    scale = max(float(np.trace(inertia)), 1e-300)
    lam = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    return bool(lam[0] > 1e-14 * scale and _triangle(inertia) >= _MARGIN * scale)


@dataclass(frozen=True)
class _Joint:
    """One Pinocchio joint as MuJoCo sees it."""

    index: int  # Pinocchio joint index (1..n)
    name: str
    body: str
    kind: str  # "hinge" or "slide"
    axis: np.ndarray  # in the joint frame
    placement: pin.SE3  # in the parent joint's frame
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # about the centre of mass, joint frame


@dataclass(frozen=True)
class _Tendon:
    """A fixed tendon that carries an inertia excess as armature."""

    body: str
    armature: float  # [kg·m²]
    coefficients: tuple[tuple[str, float], ...]  # (joint name, coefficient)


def _axis(model: pin.Model, i: int) -> tuple[str, np.ndarray]:
    joint = model.joints[i]
    data = joint.createData()
    joint.calc(data, np.zeros(joint.nq))
    s = np.asarray(data.S, dtype=float).reshape(6)
    linear, angular = s[:3], s[3:]
    if np.linalg.norm(linear) < 1e-12 and abs(np.linalg.norm(angular) - 1.0) < 1e-9:
        return "hinge", angular
    if np.linalg.norm(angular) < 1e-12 and abs(np.linalg.norm(linear) - 1.0) < 1e-9:
        return "slide", linear
    raise ModelError(
        f"joint {model.names[i]!r} ({joint.shortname()}) is neither a revolute nor a "
        "prismatic joint about one axis; MuJoCo's model is written for those only"
    )


def _body_names(model: pin.Model) -> dict[int, str]:
    """Each joint's body: the first BODY frame it carries (the URDF link), else linkI."""
    names: dict[int, str] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint not in names:
            names[frame.parentJoint] = frame.name
    return {i: names.get(i, f"link{i}") for i in range(1, model.njoints)}


def _joints(model: pin.Model) -> list[_Joint]:
    bodies = _body_names(model)
    out = []
    for i in range(1, model.njoints):
        kind, axis = _axis(model, i)
        inertia = model.inertias[i]
        out.append(
            _Joint(
                i,
                model.names[i],
                bodies[i],
                kind,
                axis,
                model.jointPlacements[i],
                float(inertia.mass),
                np.array(inertia.lever),
                np.array(inertia.inertia),
            )
        )
    return out


def _world_axes(model: pin.Model, joints: Sequence[_Joint], q: np.ndarray) -> np.ndarray:
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return np.array([data.oMi[j.index].rotation @ j.axis for j in joints])


def _repair(
    model: pin.Model, joints: list[_Joint], rng: np.random.Generator
) -> tuple[list[_Joint], list[_Tendon]]:
    """The joints with inertias MuJoCo accepts and the same dynamics, and the tendons."""
    fixed_axis = {j.index for j in joints if model.parents[j.index] == 0 and j.kind == "hinge"}
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    span = np.where(np.isfinite(upper - lower), upper - lower, 2.0 * np.pi)
    base = np.where(np.isfinite(lower), lower, -np.pi)
    poses = [base + span * rng.random(model.nq) for _ in range(_POSES)]
    axes = np.array([_world_axes(model, joints, q) for q in poses])  # (poses, n, 3)
    out, tendons = [], []
    for k, j in enumerate(joints):
        if j.index in fixed_axis and not (j.mass > 0 and _valid(j.inertia)):
            # only the inertia about the fixed axis shows: keep it, set the rest
            a = j.axis
            axial = max(float(a @ j.inertia @ a), 1e-12)
            if j.mass > 0:
                out.append(_replace(j, inertia=axial * np.eye(3)))
            else:  # a mass at the joint's origin, on the axis, never moves
                out.append(_replace(j, mass=_AXIS_MASS, com=np.zeros(3), inertia=axial * np.eye(3)))
            continue
        if j.mass <= 0:
            raise ModelError(
                f"link {j.body!r} (joint {j.name!r}) has no mass and does not turn about a "
                "fixed axis: MuJoCo refuses a moving body without mass, and adding one would "
                "change the dynamics"
            )
        if _valid(j.inertia):
            out.append(j)
            continue
        delta = _excess(j.inertia, j.axis)
        if delta is None or j.kind != "hinge":
            raise ModelError(
                f"link {j.body!r}: its inertia breaks MuJoCo's A + B >= C and no part of it "
                "about the joint axis can be taken out to fix it exactly"
            )
        coefficients = axes[:, : k + 1, :] @ axes[:, k, :][:, :, None]  # (poses, k+1, 1)
        c = coefficients[..., 0]
        if np.max(np.ptp(c, axis=0)) > 1e-9:
            raise ModelError(
                f"link {j.body!r}: its inertia breaks MuJoCo's A + B >= C by {delta:.4g} "
                "kg m^2 about its joint axis, and the rate of that axis is not a fixed "
                "combination of joint rates, so no tendon carries it exactly "
                f"(balanceinertia would change the link by {delta / np.trace(j.inertia):.2%})"
            )
        pairs = tuple(
            (joints[m].name, float(np.round(c[0, m], 12)))
            for m in range(k + 1)
            if abs(c[0, m]) > 1e-9 and joints[m].kind == "hinge"
        )
        tendons.append(_Tendon(j.body, delta, pairs))
        out.append(_replace(j, inertia=j.inertia - delta * np.outer(j.axis, j.axis)))
    return out, tendons


def _replace(j: _Joint, **changes: Any) -> _Joint:
    values = {f: getattr(j, f) for f in _Joint.__dataclass_fields__}
    values.update(changes)
    return _Joint(**values)


def _excess(inertia: np.ndarray, axis: np.ndarray) -> float | None:
    """The least δ ≥ 0 with ``inertia − δ a aᵀ`` valid, or None."""
    top = float(axis @ inertia @ axis)
    grid = np.linspace(0.0, top, 2001)[1:-1]
    ok = [d for d in grid if _valid(inertia - d * np.outer(axis, axis))]
    if not ok:
        return None
    hi = ok[0]
    lo = hi - (grid[1] - grid[0])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _valid(inertia - mid * np.outer(axis, axis)):
            hi = mid
        else:
            lo = mid
    return float(hi)


def part_mass(stiffness: float, damping: float, timestep: float) -> float:
    """The part's mass [kg]: max(`PART_MASS`, 2 h² K_m, 2 h B_m).

    So that h²K_m/m_p ≤ 1/2 (its spring integrates) and h B_m/m_p ≤ 1/2 (a part whose
    damper is much faster than a step chatters against the contact: measured, ±1.7 N
    about 10 N at B_m = 100 N·s/m with 3 g at h = 0.1 ms).
    """
    return max(PART_MASS, 2.0 * timestep**2 * stiffness, 2.0 * timestep * damping)


class _Part(NamedTuple):
    """The workpiece as MJCF: an asset it needs, its body, its contact pair."""

    asset: str
    body: str
    pair: str


def _part(surface: Surface, timestep: float, radius: float, mesh: str = "patch") -> _Part:
    """The part's body (slide joint, mass, geom) and its contact pair, as MJCF.

    ``mesh`` is how a mesh part is given to MuJoCo: ``"patch"`` (`_mesh_patch`) or
    ``"hfield"`` (`_mesh`).
    """
    if surface.layer_depth is not None and not isinstance(surface, Plane):
        raise ConfigError(
            f"object: a layered {type(surface).__name__} cannot run on the MuJoCo plant "
            "(layers are modelled on planes): use simulation.plant = 'pinocchio'"
        )
    if isinstance(surface, Plane):
        normal = surface.normal
        rotation = _frame_with_z(normal)
        half = (_PART_EXTENT, _PART_EXTENT, 0.05)
        centre = surface.point - (radius + half[2]) * normal
        geom = f'type="box" size="{_v(half)}" quat="{_quat(rotation)}"'
    elif isinstance(surface, Sphere):
        if surface.radius <= 2 * radius:
            raise ConfigError(f"object radius = {surface.radius!r} m is too small for MuJoCo")
        centre = surface.center
        geom = f'type="sphere" size="{_f(surface.radius - radius)}"'
    elif isinstance(surface, Cylinder):
        rotation = _frame_with_z(surface.axis)
        centre = surface.center
        geom = (
            f'type="capsule" size="{_f(surface.radius - radius)} {_f(_PART_EXTENT)}" '
            f'quat="{_quat(rotation)}"'
        )
    elif isinstance(surface, HeightField):
        return _heightfield(surface, timestep, radius)
    elif isinstance(surface, MeshSurface):
        if mesh == "patch":
            return _mesh_patch(surface, timestep, radius)
        return _mesh(surface, timestep, radius)
    else:
        raise ConfigError(
            f"object: a {type(surface).__name__} cannot run on the MuJoCo plant "
            "(plane, sphere, cylinder, height field and mesh can): use simulation.plant = "
            "'pinocchio'"
        )
    return _Part("", _part_body(surface, timestep, centre, geom), _pair(surface, timestep))


def _part_body(surface: Surface, timestep: float, centre: np.ndarray, geom: str) -> str:
    """The part's body: its slide joint, mass and geom.

    A layered part's spring and damper change at the layer, which MuJoCo's linear joint
    spring cannot do: its joint has none, and `MujocoArm` applies the layered law as a
    force on it each step (`cmffc.world.surfaces.Surface.spring_force`).
    """
    km, bm = surface.stiffness, surface.damping
    layered = surface.layer_depth is not None
    m = part_mass(max(km, surface.inner_stiffness), max(bm, surface.inner_damping), timestep)
    inertia = m * 1e-4
    joints = (
        f'<joint name="part" type="slide" axis="{_v(surface.normal)}" '
        f'stiffness="{_f(0.0 if layered else km)}" damping="{_f(0.0 if layered else bm)}"/>'
    )
    body = (
        f'<body name="part" pos="{_v(centre)}" gravcomp="1">{joints}'
        f'<inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{_v((inertia,) * 3)}"/>'
        f'<geom name="part" {geom} contype="0" conaffinity="0"/></body>'
    )
    return body


def _pair(surface: Surface, timestep: float) -> str:
    """The tool–part contact pair with the contact's settings."""
    mu = surface.friction
    condim = 3 if mu > 0 else 1
    pair = (
        f'<pair geom1="tool" geom2="part" condim="{condim}" '
        f'friction="{_f(mu)} {_f(mu)} 0 0 0" solref="{_f(CONTACT_TIME * timestep)} 1" '
        f'solreffriction="{_f(FRICTION_TIME)} 1" '
        f'solimp="{_f(CONTACT_IMPEDANCE)} {_f(CONTACT_IMPEDANCE)} 0.0001 0.5 2"/>'
    )
    return pair


#: The spacing [m] at which a height field's spline is sampled for MuJoCo's hfield.
HFIELD_SPACING = 1e-3


def _heightfield(surface: HeightField, timestep: float, radius: float) -> _Part:
    """A height field's part: the spline sampled on a uniform grid as an hfield."""
    gu, gv = surface.grid_u, surface.grid_v
    cols = max(4, round((gu[-1] - gu[0]) / HFIELD_SPACING) + 1)  # MuJoCo's x: along u
    rows = max(4, round((gv[-1] - gv[0]) / HFIELD_SPACING) + 1)  # y: along v
    u, v = np.linspace(gu[0], gu[-1], cols), np.linspace(gv[0], gv[-1], rows)
    h = surface._spline(u, v).T  # (rows, cols): v by u
    centre_u, centre_v = 0.5 * (gu[0] + gu[-1]), 0.5 * (gv[0] + gv[-1])
    frame = np.column_stack((surface.u_axis, surface.v_axis, surface.w_axis))
    # the geom's frame: at the grid's centre, its z the field's w, its floor at the lowest
    # height, lowered by the tool sphere's radius (exact where the surface is flat)
    origin = surface.origin + frame @ np.array([centre_u, centre_v, -radius])
    return _hfield_part(surface, timestep, h, u, v, frame, origin)


def _hfield_part(
    surface: Surface,
    timestep: float,
    height: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    frame: np.ndarray,
    origin: np.ndarray,
) -> _Part:
    """An hfield part: heights [m] (rows along v, columns along u) over a uniform grid.

    ``frame``'s columns are the grid's u, v and the heights' axis (base frame); ``origin``
    is the point of the grid's centre at height 0 [m].
    """
    low, high = float(height.min()), float(height.max())
    span = max(high - low, 1e-9)
    # in [0, 1]; MuJoCo's first row lies at +y (measured with mj_ray on a ramp): the rows
    # go from the largest v down
    elevation = ((height - low) / span)[::-1]
    centre = origin + low * frame[:, 2]  # the geom's floor at the lowest height
    rows, cols = height.shape
    asset = (
        f'<hfield name="part" nrow="{rows}" ncol="{cols}" '
        f'size="{_f(0.5 * (u[-1] - u[0]))} {_f(0.5 * (v[-1] - v[0]))} {_f(span)} 0.01" '
        f'elevation="{_v(elevation)}"/>'
    )
    geom = f'type="hfield" hfield="part" quat="{_quat(frame)}"'
    return _Part(asset, _part_body(surface, timestep, centre, geom), _pair(surface, timestep))


#: The half-sizes [m] of a mesh part's tangent patch: across the surface, and its depth.
PATCH_HALF = (0.02, 0.02, 0.01)


def _mesh_patch(surface: MeshSurface, timestep: float, radius: float) -> _Part:
    """A mesh part as a tangent patch: a box whose top is the smooth surface's tangent plane.

    The box lies one tool radius under the plane, so that the tool sphere's centre touches
    it where cmffc's tool point touches the part; `MujocoArm` moves it before each servo
    period to the tangent plane under the tool (`patch_pose`), as it turns the part's
    slide axis to the normal there. Built at the approach's point of contact.
    """
    geom = (
        f'type="box" size="{_v(PATCH_HALF)}" '
        f'pos="{_v(-(radius + PATCH_HALF[2]) * surface.normal)}" '
        f'quat="{_v(_quat_towards(surface.normal))}"'
    )
    return _Part("", _part_body(surface, timestep, surface.point, geom), _pair(surface, timestep))


def _quat_towards(normal: npt.ArrayLike) -> np.ndarray:
    """MuJoCo's (w, x, y, z) of the least rotation taking +z to the unit ``normal``."""
    n = np.asarray(normal, dtype=float)
    q = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), n).normalized()
    return np.array([q.w, q.x, q.y, q.z])


def patch_pose(
    surface: MeshSurface, position: np.ndarray, body: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Where the tangent patch goes for a tool point at ``position`` [m], base frame.

    Returns the box's centre relative to the part body's rest position ``body`` [m] and
    its quaternion (w, x, y, z). Past the part's open border (over a hole, off its edge)
    cmffc's surface has no point under the tool, and the patch is put 1 m below the
    body, out of reach, so that there is no contact there, as on cmffc's plant.
    """
    depth = surface.penetration(position)
    normal = surface.surface_normal(position)
    if not math.isfinite(depth):
        return -1.0 * surface.normal, _quat_towards(surface.normal)
    foot = position + depth * normal
    centre = foot - (radius + PATCH_HALF[2]) * normal - body
    return centre, _quat_towards(normal)


#: The most samples along each side of the hfield a mesh part is resampled into.
MESH_HFIELD_SAMPLES = 300


def _mesh(surface: MeshSurface, timestep: float, radius: float) -> _Part:
    """A mesh part as an hfield: the smooth surface's inner offset by the tool's radius.

    MuJoCo collides a sphere with a mesh geom through the mesh's convex hull, which
    fills holes and hollows; an hfield holds any part that the approach sees from one
    side. It is sampled over the footprint of the faces that face the approach (normal
    within 80° of it), on a grid at most `MESH_HFIELD_SAMPLES` wide and no finer than
    `HFIELD_SPACING`. Each sample is the point over the grid where the smooth surface lies
    ``radius`` below along its normal (Newton on the depth), so the tool sphere's centre
    touches the hfield where cmffc's tool point touches the part, on a slope too; grid
    points the part does not cover take the lowest height. Between samples MuJoCo's
    hfield is flat: at 1 mm spacing on a 0.25-m sphere its facets sag 0.5 µm.
    """
    w = surface.normal
    frame = _frame_with_z(w)
    local = (surface.vertices - surface.point) @ frame  # (u, v, w) of each vertex
    facing = surface.face_normals @ w > math.cos(math.radians(80.0))
    if not np.any(facing):  # pragma: no cover - the approach meets a face facing it
        facing[:] = True
    used = local[np.unique(surface.faces[facing])]
    lo, hi = used[:, :2].min(axis=0), used[:, :2].max(axis=0)
    spacing = max(HFIELD_SPACING, float(np.max(hi - lo)) / (MESH_HFIELD_SAMPLES - 1))
    cols = max(4, math.ceil((hi[0] - lo[0]) / spacing) + 1)
    rows = max(4, math.ceil((hi[1] - lo[1]) / spacing) + 1)
    u = np.linspace(lo[0], hi[0], cols)
    v = np.linspace(lo[1], hi[1], rows)
    top = float(local[:, 2].max()) + 0.01
    height = np.full((rows, cols), np.nan)
    for j, vj in enumerate(v):
        guess = top
        for i, ui in enumerate(u):
            found = _offset_height(surface, frame, float(ui), float(vj), guess, top, radius)
            if found is not None:
                height[j, i] = found
                guess = found + 0.002
    if not np.any(np.isfinite(height)):  # pragma: no cover - the approach's hit is on it
        raise ConfigError(f"{surface.name}: no part under the approach to resample for MuJoCo")
    height = np.where(np.isfinite(height), height, float(np.nanmin(height)))
    origin = surface.point + frame @ np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    return _hfield_part(surface, timestep, height, u, v, frame, origin)


def _offset_height(
    surface: MeshSurface,
    frame: np.ndarray,
    u: float,
    v: float,
    guess: float,
    top: float,
    radius: float,
) -> float | None:
    """The height w over (u, v) where the part lies ``radius`` deep; None off the part."""
    w_axis = frame[:, 2]
    for start in (guess, top):
        w = start
        for _ in range(12):
            depth = surface.penetration(surface.point + frame @ np.array([u, v, w]))
            if not math.isfinite(depth):
                break
            slope = float(
                surface.surface_normal(surface.point + frame @ np.array([u, v, w])) @ w_axis
            )
            if slope < 0.1:
                break
            step = (depth - radius) / slope  # δ grows by slope per metre down
            w += step
            if abs(step) < 1e-8:
                return w
    return None


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z``."""
    z = np.asarray(z, dtype=float) / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def mjcf(
    robot: Robot,
    surface: Surface | None = None,
    *,
    timestep: float = 1e-4,
    tool_radius: float = TOOL_RADIUS,
    seed: int = 0,
    mesh: str = "patch",
) -> str:
    """The MuJoCo model (MJCF text) of ``robot`` and, if given, its workpiece.

    Args:
        robot: the arm (its Pinocchio model, tool frame and friction).
        surface: the object, or None for the arm alone.
        timestep: MuJoCo's time step [s], > 0.
        tool_radius: the tool's contact sphere [m], > 0.
        seed: the random poses at which a tendon's coefficients are checked.
        mesh: how a mesh part is given to MuJoCo, one of `MESH_CONTACTS`: ``"patch"``,
            a box on the smooth surface's tangent plane under the tool, moved each
            servo period by `MujocoArm`; ``"hfield"``, the part resampled as an hfield
            (whose force spikes at its triangles' edges: docs/plants.md).

    Raises:
        ModelError: a joint or an inertia MuJoCo cannot take without changing the
            dynamics (the message says which and why).
        ConfigError: an object MuJoCo cannot model.
    """
    if not (math.isfinite(timestep) and timestep > 0):
        raise ConfigError(f"timestep = {timestep!r} s; it must be finite and > 0")
    if mesh not in MESH_CONTACTS:
        raise ConfigError(f"mujoco_mesh = {mesh!r}; it must be one of {', '.join(MESH_CONTACTS)}")
    model = robot.model
    joints, tendons = _repair(model, _joints(model), np.random.default_rng(seed))
    friction = robot.friction
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    tool = model.frames[robot.tool_frame_id]
    children: dict[int, list[_Joint]] = {}
    for j in joints:
        children.setdefault(int(model.parents[j.index]), []).append(j)

    def body(j: _Joint) -> str:
        k = j.index - 1
        p = j.placement
        limited = bool(np.isfinite(lower[k]) and np.isfinite(upper[k]))
        limits = f' range="{_f(lower[k])} {_f(upper[k])}"' if limited else ""
        damping = 0.0 if friction is None else float(friction.viscous[k])
        text = (
            f'<body name="{j.body}" pos="{_v(p.translation)}" quat="{_quat(p.rotation)}">'
            f'<inertial pos="{_v(j.com)}" mass="{_f(j.mass)}" '
            f'fullinertia="{_fullinertia(j.inertia)}"/>'
            f'<joint name="{j.name}" type="{j.kind}" axis="{_v(j.axis)}"{limits} '
            f'limited="{"true" if limited else "false"}" armature="{_f(model.armature[k])}" '
            f'damping="{_f(damping)}"/>'
        )
        for child in children.get(j.index, []):
            text += body(child)
        if tool.parentJoint == j.index:
            t = tool.placement
            text += (
                f'<body name="cmffc_tool" pos="{_v(t.translation)}" quat="{_quat(t.rotation)}">'
                f'<site name="tool"/><geom name="tool" type="sphere" size="{_f(tool_radius)}" '
                'contype="0" conaffinity="0" mass="0"/></body>'
            )
        return text + "</body>"

    arm = "".join(body(j) for j in children.get(0, []))
    asset, part, pair = (
        _Part("", "", "") if surface is None else _part(surface, timestep, tool_radius, mesh)
    )
    tendon = "".join(
        f'<fixed name="inertia_{t.body}" armature="{_f(t.armature)}">'
        + "".join(f'<joint joint="{n}" coef="{_f(c)}"/>' for n, c in t.coefficients)
        + "</fixed>"
        for t in tendons
    )
    g = model.gravity.linear
    return (
        f'<mujoco model="{robot.name}">'
        '<compiler angle="radian" inertiafromgeom="false" balanceinertia="false" '
        'fusestatic="false" autolimits="false"/>'
        f'<option timestep="{_f(timestep)}" integrator="implicitfast" gravity="{_v(g)}" '
        'cone="elliptic"/>'
        + (f"<asset>{asset}</asset>" if asset else "")
        + f"<worldbody>{arm}{part}</worldbody>"
        + (f"<tendon>{tendon}</tendon>" if tendon else "")
        + (f"<contact>{pair}</contact>" if pair else "")
        + '<sensor><force name="tool_force" site="tool"/>'
        '<torque name="tool_torque" site="tool"/></sensor></mujoco>'
    )


def pretty(xml: str) -> str:
    """``xml`` (an `mjcf()` text) indented, one element per line, numbers untouched."""
    from defusedxml.minidom import parseString  # type: ignore[import-untyped]

    text: str = parseString(xml).documentElement.toprettyxml(indent="  ")
    return text


class MujocoModel:
    """A compiled `mjcf()` with the arm's addresses in it.

    Args: as `mjcf()`.

    Attributes:
        model: the `mujoco.MjModel`.
        data: its `mujoco.MjData`.
        arm: the arm's joints' qpos (= qvel) addresses, (n,).
    """

    def __init__(self, robot: Robot, surface: Surface | None = None, **options: Any) -> None:
        mj = require_mujoco()
        self.xml = mjcf(robot, surface, **options)
        try:
            self.model: mujoco.MjModel = mj.MjModel.from_xml_string(self.xml)
        except ValueError as e:
            raise ModelError(f"MuJoCo refused the model of {robot.name!r}: {e}") from e
        self.data: mujoco.MjData = mj.MjData(self.model)
        names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
        ids = [mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_JOINT, n) for n in names]
        self.arm = np.array([self.model.jnt_qposadr[i] for i in ids])
        if not np.array_equal(self.arm, np.array([self.model.jnt_dofadr[i] for i in ids])):
            raise ModelError("the arm's MuJoCo joints have more than one coordinate")
        self._mj = mj

    def inertia(self, q: npt.ArrayLike) -> np.ndarray:
        """MuJoCo's joint-space inertia of the arm at ``q`` [rad], n×n (armature included)."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[self.arm] = np.asarray(q, dtype=float)
        d.qvel[:] = 0.0
        mj.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        if int(mj.__version__.split(".")[0]) >= 4:
            mj.mj_fullM(m, d, full)
        else:  # MuJoCo 3: the sparse matrix is an argument
            mj.mj_fullM(m, full, d.qM)
        arm: np.ndarray = full[np.ix_(self.arm, self.arm)]
        return arm

    def gravity(self, q: npt.ArrayLike) -> np.ndarray:
        """MuJoCo's gravity torques at ``q`` [rad] (its bias force at rest) [N·m], (n,)."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[self.arm] = np.asarray(q, dtype=float)
        d.qvel[:] = 0.0
        mj.mj_forward(m, d)
        return np.array(d.qfrc_bias[self.arm])

    def tool_pose(self, q: npt.ArrayLike) -> np.ndarray:
        """The tool site's pose at ``q`` [rad], 4×4, base frame [m]."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[self.arm] = np.asarray(q, dtype=float)
        mj.mj_kinematics(m, d)
        site = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, "tool")
        out = np.eye(4)
        out[:3, :3] = d.site_xmat[site].reshape(3, 3)
        out[:3, 3] = d.site_xpos[site]
        return out


class MujocoArm(ServoedArm):
    """The arm and the object in MuJoCo under the robot's own position servo.

    What `cmffc.sim.plant.ServoedArm` does (the servo's rate, its held torque, the
    command and sensor delays), with MuJoCo as the physics: the servo's torque and the
    Coulomb friction are applied as generalised forces for ``substeps`` MuJoCo steps per
    servo period, and the wrench is MuJoCo's force/torque sensor at the tool site.

    The arguments ``robot``, ``plane``, ``q0``, ``dt``, ``servo``, ``servo_substeps``,
    ``local_force``, ``command_delay`` and ``sensor_delay`` are those of `ServoedArm`.

    Args:
        substeps: MuJoCo steps per servo period, ≥ 1 (its time step is
            ``dt / servo_substeps / substeps``).
        tool_radius: the tool's contact sphere [m].
        mesh: how a mesh part is given to MuJoCo (`mjcf()`'s ``mesh``).

    Raises:
        ConfigError: MuJoCo is not installed, or the object cannot run on it.
        ModelError: the arm cannot be modelled exactly.
    """

    def __init__(
        self,
        robot: Robot,
        plane: Surface,
        q0: npt.ArrayLike,
        dt: float,
        servo: Servo | None = None,
        servo_substeps: int = 1,
        substeps: int = DEFAULT_SUBSTEPS,
        local_force: bool = False,
        command_delay: int = 0,
        sensor_delay: int = 0,
        tool_radius: float = TOOL_RADIUS,
        mesh: str = "patch",
    ) -> None:
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigError(f"mujoco substeps = {substeps!r}; it must be a whole number >= 1")
        q_start = _start(robot, q0)
        timestep = dt / servo_substeps / substeps
        self.mujoco = MujocoModel(
            robot, plane, timestep=timestep, tool_radius=tool_radius, mesh=mesh
        )
        m, d = self.mujoco.model, self.mujoco.data
        mj = self.mujoco._mj
        d.qpos[self.mujoco.arm] = q_start
        mj.mj_forward(m, d)
        self._site = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, "tool")
        self._force = int(m.sensor_adr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_SENSOR, "tool_force")])
        self._torque_at = int(m.sensor_adr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_SENSOR, "tool_torque")])
        self._coulomb = None if robot.friction is None else robot.friction
        part = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, "part")
        self._part_axis = None if plane.flat else m.jnt_axis[part]  # a view: written below
        self._layered = plane.layer_depth is not None
        self._part_q, self._part_v = int(m.jnt_qposadr[part]), int(m.jnt_dofadr[part])
        self._patch: MeshSurface | None = None
        if isinstance(plane, MeshSurface) and mesh == "patch":
            geom = mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, "part")
            self._patch = plane
            self._patch_pos, self._patch_quat = m.geom_pos[geom], m.geom_quat[geom]  # views
            # MuJoCo's compiler marks a geom that starts unrotated in its body as turning
            # with it (mjSAMEFRAME_BODYROT) and then reads no geom_quat: the patch turns
            m.geom_sameframe[geom] = 0
            self._patch_body = plane.point.copy()
            self._tool_radius = tool_radius
        super().__init__(
            robot,
            plane,
            q0,
            dt,
            servo,
            servo_substeps,
            substeps,
            local_force,
            command_delay,
            sensor_delay,
        )

    def _advance(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        mj, m, d, arm = self.mujoco._mj, self.mujoco.model, self.mujoco.data, self.mujoco.arm
        friction = self._coulomb
        if self._part_axis is not None:  # the part gives along the normal where the tool is
            tool = self.robot.pose(y[: self.joints])[:3, 3]
            self._part_axis[:] = self.plane.surface_normal(tool)
            if self._patch is not None:  # and a mesh part's patch lies under the tool
                pos, quat = patch_pose(self._patch, tool, self._patch_body, self._tool_radius)
                self._patch_pos[:], self._patch_quat[:] = pos, quat
        for _ in range(self.integration_substeps):
            applied = tau
            if friction is not None:  # Coulomb only: the viscous part is the joints' damping
                qd = d.qvel[arm]
                applied = tau - np.where(
                    qd > 0.0,
                    friction.coulomb_positive,
                    np.where(qd < 0.0, friction.coulomb_negative, 0.0),
                )
            d.qfrc_applied[arm] = applied
            if self._layered:
                # the part is pressed in by -q (its slide's axis is the outward normal)
                d.qfrc_applied[self._part_v] = self.plane.spring_force(
                    -float(d.qpos[self._part_q]), -float(d.qvel[self._part_v])
                )
            mj.mj_step(m, d)
        mj.mj_forward(m, d)  # the sensors at the new state
        return np.concatenate((d.qpos[arm], d.qvel[arm]))

    def _wrench(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The object's wrench on the tool [N; N·m], base frame, from the F/T sensor."""
        d = self.mujoco.data
        rotation = d.site_xmat[self._site].reshape(3, 3)
        force = d.sensordata[self._force : self._force + 3]
        torque = d.sensordata[self._torque_at : self._torque_at + 3]
        # the sensor reads what the tool body's parent exerts on it; the tool (massless)
        # is in balance, so the object exerts the opposite
        return np.concatenate((-(rotation @ force), -(rotation @ torque)))

    def _wrench_and_pose(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The F/T sensor's wrench (`_wrench()`) and the tool pose from Pinocchio (4×4 [m])."""
        return self._wrench(q, qd), self.robot.pose(q)

    def _normal_force(self, q: np.ndarray, qd: np.ndarray) -> float:
        position = self.robot.pose(q)[:3, 3]
        normal = self.plane.surface_normal(position)
        return max(0.0, float(self._wrench(q, qd)[:3] @ normal))

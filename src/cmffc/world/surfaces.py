r"""Contact models: the spring–damper object of Eq. (12), generalised to a plane.

Sign convention (used everywhere in cmffc): ``F`` is the force acting **on the end
effector**, base frame. For the paper's object, touched from the minus side of x,

$$
F = -B_m \dot x - K_m (x - x_m),\quad x \ge x_m \qquad (12)
$$

so ``F`` points along -x while pressing. A plane with outward unit normal ``n`` (pointing
out of the object, towards the tool) and penetration $\delta = n\cdot(p_m - p) \ge 0$
gives the force $F = n\,\max(0,\ K_m\delta + B_m\dot\delta)$ on the tool: Eq. (12)
for ``n = -x``, and it pushes, never pulls (the damper cannot hold the tool back while it
separates). The contact-force magnitude reported to users is that max(...) ≥ 0.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.spatial import axis_rotation, cross3

__all__ = ["Cylinder", "Plane", "Sphere", "Surface", "material"]


def _contact_force(
    normal_force: float,
    normal: np.ndarray,
    velocity: np.ndarray,
    friction: float,
    slip_speed: float,
) -> np.ndarray:
    """The force on the tool [N]: ``normal_force`` along ``normal``, and friction.

    With μ > 0 the friction is regularised Coulomb against the slip:
    −μ f_n v_t/√(|v_t|² + v_s²).
    """
    out: np.ndarray = normal_force * normal
    if friction > 0.0:
        slip = velocity - (normal @ velocity) * normal
        speed = math.sqrt(float(slip @ slip) + slip_speed**2)
        out = out - (friction * normal_force / speed) * slip
    return out


def material(
    stiffness: float, damping: float, friction: float = 0.0, slip_speed: float = 1e-3
) -> tuple[float, float, float, float]:
    """A workpiece's material as checked floats: Km [N/m], Bm [N·s/m], μ, slip speed [m/s].

    Raises:
        ConfigError: a stiffness that is not > 0, a damping or friction that is negative,
            a slip speed that is not > 0, or any of them not finite.
    """
    if not (np.isfinite(stiffness) and stiffness > 0):
        raise ConfigError(f"object stiffness = {stiffness!r} N/m; it must be finite and > 0")
    if not (np.isfinite(damping) and damping >= 0):
        raise ConfigError(f"object damping = {damping!r} N s/m; it must be finite and >= 0")
    if not (np.isfinite(friction) and friction >= 0):
        raise ConfigError(f"object friction = {friction!r}; it must be finite and >= 0")
    if not (np.isfinite(slip_speed) and slip_speed > 0):
        raise ConfigError(f"object slip speed = {slip_speed!r} m/s; it must be > 0")
    return float(stiffness), float(damping), float(friction), float(slip_speed)


class Surface(ABC):
    """A workpiece: its geometry, and Eq. (12) along the local normal, plus friction.

    One subclass per shape (`Plane`, `Sphere`, `Cylinder`,
    `HeightField`) gives the geometry; the contact law is
    shared. ``point`` and ``normal`` are the surface point the approach meets first and
    the outward normal there, so that the analysis, the checks and the logs can read a
    curved part as its tangent plane at the first contact.

    Attributes:
        point: the first contact's surface point, base frame [m], (3,).
        normal: the outward unit normal there (from the object towards the tool), (3,).
        stiffness: $K_m$ [N/m] (of the top layer if layered).
        damping: $B_m$ [N·s/m] (of the top layer if layered).
        friction: Coulomb's μ between tool and surface.
        slip_speed: the friction's regularising slip speed [m/s].
        layer_depth: a top layer's thickness [m], or None for one material.
        inner_stiffness: the substrate's stiffness [N/m] (the stiffness without a layer).
        inner_damping: the substrate's viscosity [N·s/m] (the viscosity without a layer).
        flat: the normal is the same everywhere (a plane).
    """

    point: np.ndarray
    normal: np.ndarray
    stiffness: float
    damping: float
    friction: float
    slip_speed: float
    layer_depth: float | None
    inner_stiffness: float
    inner_damping: float
    flat: ClassVar[bool] = False

    def _set_material(
        self, stiffness: float, damping: float, friction: float, slip_speed: float
    ) -> None:
        km, bm, mu, vs = material(stiffness, damping, friction, slip_speed)
        self.stiffness, self.damping, self.friction, self.slip_speed = km, bm, mu, vs
        self.inner_stiffness, self.inner_damping = km, bm
        self.layer_depth = None  # one material

    @abstractmethod
    def penetration(self, position: np.ndarray) -> float:
        """Depth δ [m] of the tool point below the surface (negative when outside)."""

    @abstractmethod
    def surface_normal(self, position: np.ndarray) -> np.ndarray:
        """The outward normal at the surface point nearest ``position``, (3,)."""

    @abstractmethod
    def curvatures(self, position: np.ndarray) -> tuple[float, float]:
        """The principal curvatures [1/m] at the surface point nearest ``position``.

        Positive where the surface bends away from the tool (convex, as a sphere seen
        from outside), negative where it bends towards it (a bowl); larger first.
        """

    @abstractmethod
    def along(
        self, start: np.ndarray, tangent: np.ndarray, distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point ``distance`` [m] along the surface from ``start`` towards ``tangent``.

        Returns the point [m] and the rotation (3×3) that carries ``start``'s normal, and a
        frame attached to it, there.
        """

    @abstractmethod
    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests, near ``reference``, while pressing with ``force`` [N] ≥ 0."""

    @property
    def hardest(self) -> tuple[float, float]:
        """The largest stiffness [N/m] and viscosity [N·s/m] of the object's materials."""
        return self.stiffness, self.damping

    def depth_for(self, force: float) -> float:
        """The penetration [m] at which the object's spring pushes with ``force`` [N] ≥ 0."""
        return force / self.stiffness

    def spring_force(self, depth: float, rate: float) -> float:
        r"""The object's force [N] at penetration δ = ``depth`` [m] and rate δ̇ = ``rate`` [m/s].

        $K_m\delta + B_m\dot\delta$; below a layer t thick (``layer_depth``),
        $K_m t + K_2(\delta - t) + B_2\dot\delta$. Not clipped: a contact force is this
        where it is > 0 (`normal_force`), and a part on a spring (MuJoCo's) feels it all.
        """
        layer = self.layer_depth
        if layer is not None and depth > layer:
            return (
                self.stiffness * layer
                + self.inner_stiffness * (depth - layer)
                + self.inner_damping * rate
            )
        return self.stiffness * depth + self.damping * rate

    def normal_force(self, position: np.ndarray, velocity: np.ndarray) -> float:
        """Magnitude of the contact force along the local normal [N] (≥ 0).

        Eq. (12) with the local depth and normal; `Plane` has its own, faster one.
        """
        depth = self.penetration(position)
        if depth <= 0.0:
            return 0.0
        n = self.surface_normal(position)
        force = self.stiffness * depth - self.damping * float(n @ velocity)
        return force if force > 0.0 else 0.0

    def force(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray | None:
        """Force on the tool [N], base frame: normal and friction; None without contact."""
        f = self.normal_force(position, velocity)
        if f <= 0.0:
            return None
        n = self.surface_normal(position)
        return _contact_force(f, n, velocity, self.friction, self.slip_speed)

    def wrench(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Wrench on the tool (force [N]; moment [N·m]) in the base frame, at the tool point."""
        out = np.zeros(6)
        force = self.force(position, velocity)
        if force is not None:
            out[:3] = force
        return out


@dataclass(frozen=True)
class Plane(Surface):
    r"""A flat spring–damper object (Eq. 12) occupying the half-space behind a plane.

    A layered object (a soft coating over metal, a pad on a part) has a top layer
    ``layer_depth`` thick with ``stiffness`` and ``damping``, over a substrate with
    ``inner_stiffness`` and ``inner_damping``. Below the layer the spring force goes on
    from its value at the interface, $K_m t + K_2(\delta - t)$, so it is continuous;
    the viscosity changes there to $B_2$.

    Args:
        point: a point of the undeformed surface, base frame [m] (the paper's $x_m$).
        normal: outward normal, pointing from the object towards the tool (normalised here).
        stiffness: $K_m$ [N/m], > 0 (of the top layer if layered).
        damping: $B_m$ [N·s/m], ≥ 0 (of the top layer if layered).
        layer_depth: the top layer's thickness t [m], > 0; None: one material.
        inner_stiffness: the substrate's $K_2$ [N/m], > 0 (with ``layer_depth``).
        inner_damping: the substrate's $B_2$ [N·s/m], ≥ 0 (with ``layer_depth``).
        friction: Coulomb's μ ≥ 0 between tool and surface. The tangential force is
            $-\mu f_n\, v_t/\sqrt{|v_t|^2 + v_s^2}$: Coulomb's law, regularised
            below the slip speed $v_s$ (so that it is smooth at zero slip).
        slip_speed: $v_s$ [m/s], > 0.
    """

    point: np.ndarray
    normal: np.ndarray
    stiffness: float
    damping: float
    layer_depth: float | None
    inner_stiffness: float
    inner_damping: float
    friction: float
    slip_speed: float
    _normal: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _level: float = field(init=False, repr=False, compare=False)
    flat: ClassVar[bool] = True

    def __init__(
        self,
        point: npt.ArrayLike,
        normal: npt.ArrayLike,
        stiffness: float,
        damping: float,
        layer_depth: float | None = None,
        inner_stiffness: float | None = None,
        inner_damping: float | None = None,
        friction: float = 0.0,
        slip_speed: float = 1e-3,
    ) -> None:
        p = np.asarray(point, dtype=float)
        n = np.asarray(normal, dtype=float)
        length = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigError(f"plane point must be 3 finite numbers [m], got {point!r}")
        if not (np.isfinite(length) and length > 1e-12):
            raise ConfigError(f"plane normal must be a non-zero 3-vector, got {normal!r}")
        stiffness, damping, friction, slip_speed = material(
            stiffness, damping, friction, slip_speed
        )
        if layer_depth is not None:
            if not (np.isfinite(layer_depth) and layer_depth > 0):
                raise ConfigError(
                    f"object layer depth = {layer_depth!r} m; it must be finite and > 0"
                )
            if inner_stiffness is None or not (
                np.isfinite(inner_stiffness) and inner_stiffness > 0
            ):
                raise ConfigError(
                    f"object inner stiffness = {inner_stiffness!r} N/m; a layered "
                    "object needs one, finite and > 0"
                )
            if inner_damping is None or not (np.isfinite(inner_damping) and inner_damping >= 0):
                raise ConfigError(
                    f"object inner damping = {inner_damping!r} N s/m; a layered "
                    "object needs one, finite and >= 0"
                )
        object.__setattr__(self, "friction", float(friction))
        object.__setattr__(self, "slip_speed", float(slip_speed))
        object.__setattr__(self, "layer_depth", None if layer_depth is None else float(layer_depth))
        object.__setattr__(
            self,
            "inner_stiffness",
            float(stiffness if inner_stiffness is None else inner_stiffness),
        )
        object.__setattr__(
            self, "inner_damping", float(damping if inner_damping is None else inner_damping)
        )
        object.__setattr__(self, "point", p)
        object.__setattr__(self, "normal", n / length)
        object.__setattr__(self, "stiffness", float(stiffness))
        object.__setattr__(self, "damping", float(damping))
        normal_floats = tuple(float(v) for v in n / length)
        object.__setattr__(self, "_normal", normal_floats)
        object.__setattr__(self, "_level", float(np.dot(normal_floats, p)))

    def penetration(self, position: np.ndarray) -> float:
        """Depth δ [m] of the tool point below the surface (negative when outside)."""
        return float(self.normal @ (self.point - position))

    def normal_force(self, position: np.ndarray, velocity: np.ndarray) -> float:
        """Magnitude of the contact force [N] (≥ 0) at tool position [m] and velocity [m/s]."""
        # plain floats: the plant calls this four times per integration step
        nx, ny, nz = self._normal
        px, py, pz = position.tolist()
        depth = self._level - (nx * px + ny * py + nz * pz)
        if depth <= 0.0:
            return 0.0
        vx, vy, vz = velocity.tolist()
        force = self.spring_force(depth, -(nx * vx + ny * vy + nz * vz))
        return force if force > 0.0 else 0.0

    @property
    def hardest(self) -> tuple[float, float]:
        """The largest stiffness [N/m] and viscosity [N·s/m] of the object's materials."""
        return max(self.stiffness, self.inner_stiffness), max(self.damping, self.inner_damping)

    def depth_for(self, force: float) -> float:
        """The penetration [m] at which the object's spring pushes with ``force`` [N] ≥ 0."""
        layer = self.layer_depth
        if layer is None or force <= self.stiffness * layer:
            return force / self.stiffness
        return layer + (force - self.stiffness * layer) / self.inner_stiffness

    def surface_normal(self, position: np.ndarray) -> np.ndarray:
        """The outward normal at the surface point nearest ``position`` (constant), (3,)."""
        del position
        return self.normal

    def curvatures(self, position: np.ndarray) -> tuple[float, float]:
        """The principal curvatures [1/m]: a plane has none."""
        del position
        return 0.0, 0.0

    def along(
        self, start: np.ndarray, tangent: np.ndarray, distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point along the surface, and the rotation of a frame carried there.

        The point lies ``distance`` [m] from ``start`` towards ``tangent``; on a plane the
        rotation is the identity.
        """
        t = tangent - (tangent @ self.normal) * self.normal
        out: np.ndarray = start + distance * t / np.linalg.norm(t)
        return out, np.eye(3)

    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests while pressing with ``force`` [N] (≥ 0).

        ``reference`` [m] is projected along the normal onto the surface, then pushed in by
        ``force / stiffness`` (`depth_for()` for a layered object): the paper's
        $x_m - F_d K_m^{-1}$ with its misprint resolved — with ``F`` the force on the
        tool, $F_d = -1$ N along x there, and the point lies $|F_d|/K_m$
        *inside* the object.
        """
        on_surface = reference + (self.normal @ (self.point - reference)) * self.normal
        result: np.ndarray = on_surface - self.depth_for(force) * self.normal
        return result


class Sphere(Surface):
    r"""A spherical spring–damper workpiece (Eq. 12 along the local normal), with friction.

    The penetration of the tool point p is $\delta = R - |p - c|$, the outward
    normal $n = (p - c)/|p - c|$; the force is that of `Plane` with this
    normal, friction included. ``normal`` and ``point`` are those of the surface point
    that the approach meets first (``contact_normal``), so that the analysis, the checks
    and the logs read the sphere as the plane tangent there.

    Args:
        center: the sphere's centre, base frame [m].
        radius: R [m], > 0.
        contact_normal: the outward normal at the first contact (the approach comes along
            its opposite), (3,).
        stiffness: $K_m$ [N/m], > 0.
        damping: $B_m$ [N·s/m], ≥ 0.
        friction: Coulomb's μ ≥ 0 (as for `Plane`).
        slip_speed: the friction's regularising slip speed [m/s], > 0.
    """

    def __init__(
        self,
        center: npt.ArrayLike,
        radius: float,
        contact_normal: npt.ArrayLike,
        stiffness: float,
        damping: float,
        friction: float = 0.0,
        slip_speed: float = 1e-3,
    ) -> None:
        if not (np.isfinite(radius) and radius > 0):
            raise ConfigError(f"sphere radius = {radius!r} m; it must be finite and > 0")
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        n = np.asarray(contact_normal, dtype=float)
        self.normal = n / np.linalg.norm(n)
        self.point = self.center + self.radius * self.normal
        self._set_material(stiffness, damping, friction, slip_speed)

    def surface_normal(self, position: np.ndarray) -> np.ndarray:
        """The outward normal at the surface point nearest ``position``, (3,)."""
        r = position - self.center
        out: np.ndarray = r / max(float(np.linalg.norm(r)), 1e-12)
        return out

    def curvatures(self, position: np.ndarray) -> tuple[float, float]:
        """The principal curvatures [1/m]: 1/R both ways (convex)."""
        del position
        return 1.0 / self.radius, 1.0 / self.radius

    def penetration(self, position: np.ndarray) -> float:
        """Depth δ [m] of the tool point below the surface (negative when outside)."""
        return self.radius - float(np.linalg.norm(position - self.center))

    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests while pressing with ``force`` [N].

        It lies radially below ``reference``.
        """
        n = self.surface_normal(reference)
        out: np.ndarray = self.center + (self.radius - self.depth_for(force)) * n
        return out

    def along(
        self, start: np.ndarray, tangent: np.ndarray, distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point along the great circle, and the rotation of a frame carried there.

        The point lies ``distance`` [m] from ``start`` along the great circle towards
        ``tangent``, at ``start``'s radius; the rotation (3×3) carries ``start``'s normal
        (and a frame attached to it) there.
        """
        kernel = compiled_kernel("great_circle")
        if kernel is not None:  # the same arithmetic as below, in one compiled call
            return kernel(start, self.center, tangent, distance)  # type: ignore[no-any-return]
        r = start - self.center
        radius = math.sqrt(float(r @ r))
        n0 = r / radius
        t = tangent - float(tangent @ n0) * n0
        axis = cross3(n0, t / math.sqrt(float(t @ t)))
        rotation = axis_rotation(axis, distance / radius)
        return self.center + rotation @ r, rotation


class Cylinder(Surface):
    r"""A cylindrical workpiece, met on its side.

    The penetration of p is $\delta = R - |r|$ with r the part of
    $p - c$ perpendicular to the unit axis a, the outward normal $r/|r|$.
    A stroke follows the surface's geodesic, a helix: along the axis it is straight, around
    it the frame turns about the axis.

    Args:
        center: a point of the axis, base frame [m].
        axis: the axis direction (normalised here), (3,).
        radius: R [m], > 0.
        contact_normal: the outward normal at the first contact, perpendicular to the axis.
        stiffness: $K_m$ [N/m], > 0.
        damping: $B_m$ [N·s/m], ≥ 0.
        friction: Coulomb's μ ≥ 0 (as for `Plane`).
        slip_speed: the friction's regularising slip speed [m/s], > 0.
    """

    def __init__(
        self,
        center: npt.ArrayLike,
        axis: npt.ArrayLike,
        radius: float,
        contact_normal: npt.ArrayLike,
        stiffness: float,
        damping: float,
        friction: float = 0.0,
        slip_speed: float = 1e-3,
    ) -> None:
        a = np.asarray(axis, dtype=float)
        if a.shape != (3,) or not np.linalg.norm(a) > 1e-9:
            raise ConfigError(f"cylinder axis = {axis!r}; give a non-zero 3-vector")
        self.axis = a / np.linalg.norm(a)
        n = np.asarray(contact_normal, dtype=float)
        if abs(float(self.axis @ n)) > 1e-6 * np.linalg.norm(n):
            raise ConfigError(
                "the cylinder's axis must be perpendicular to the approach "
                "(the approach meets its side)"
            )
        if not (np.isfinite(radius) and radius > 0):
            raise ConfigError(f"cylinder radius = {radius!r} m; it must be finite and > 0")
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.normal = n / np.linalg.norm(n)
        self.point = self.center + self.radius * self.normal
        self._set_material(stiffness, damping, friction, slip_speed)

    def _radial(self, position: np.ndarray) -> np.ndarray:
        r = position - self.center
        out: np.ndarray = r - (r @ self.axis) * self.axis
        return out

    def surface_normal(self, position: np.ndarray) -> np.ndarray:
        """The outward normal at the surface point nearest ``position``, (3,)."""
        r = self._radial(position)
        out: np.ndarray = r / max(float(np.linalg.norm(r)), 1e-12)
        return out

    def curvatures(self, position: np.ndarray) -> tuple[float, float]:
        """The principal curvatures [1/m]: 1/R around the axis, none along it."""
        del position
        return 1.0 / self.radius, 0.0

    def penetration(self, position: np.ndarray) -> float:
        """Depth δ [m] of the tool point below the surface (negative when outside)."""
        return self.radius - float(np.linalg.norm(self._radial(position)))

    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests while pressing with ``force`` [N] (radially)."""
        along = float((reference - self.center) @ self.axis)
        n = self.surface_normal(reference)
        out: np.ndarray = (
            self.center + along * self.axis + (self.radius - self.depth_for(force)) * n
        )
        return out

    def along(
        self, start: np.ndarray, tangent: np.ndarray, distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """A point along the helix through ``start`` towards ``tangent``, and the rotation.

        The axial share of the unit tangent moves the point along the axis, the
        circumferential share turns it (and the frame) about the axis at ``start``'s
        radius.
        """
        r = self._radial(start)
        radius = float(np.linalg.norm(r))
        n0 = r / radius
        t = tangent - (tangent @ n0) * n0
        t = t / np.linalg.norm(t)
        axial, around = float(t @ self.axis), float(t @ cross3(self.axis, n0))
        rotation = axis_rotation(self.axis, distance * around / radius)
        out: np.ndarray = start + (rotation @ r - r) + distance * axial * self.axis
        return out, rotation

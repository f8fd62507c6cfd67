r"""Contact models: the spring–damper object of Eq. (12), generalised to a plane.

Sign convention (used everywhere in cmffc): ``F`` is the force acting **on the end
effector**, base frame. For the paper's object, touched from the minus side of x,

.. math:: F = -B_m \dot x - K_m (x - x_m),\quad x \ge x_m \qquad (12)

so ``F`` points along -x while pressing. A plane with outward unit normal ``n`` (pointing
out of the object, towards the tool) and penetration :math:`\delta = n\cdot(p_m - p) \ge 0`
gives the force :math:`F = n\,\max(0,\ K_m\delta + B_m\dot\delta)` on the tool: Eq. (12)
for ``n = -x``, and it pushes, never pulls (the damper cannot hold the tool back while it
separates). The contact-force magnitude reported to users is that max(...) ≥ 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError

__all__ = ["Plane"]


@dataclass(frozen=True)
class Plane:
    r"""A flat spring–damper object (Eq. 12) occupying the half-space behind a plane.

    A layered object (a soft coating over metal, a pad on a part) has a top layer
    ``layer_depth`` thick with ``stiffness`` and ``damping``, over a substrate with
    ``inner_stiffness`` and ``inner_damping``. Below the layer the spring force goes on
    from its value at the interface, :math:`K_m t + K_2(\delta - t)`, so it is continuous;
    the viscosity changes there to :math:`B_2`.

    Args:
        point: a point of the undeformed surface, base frame [m] (the paper's :math:`x_m`).
        normal: outward normal, pointing from the object towards the tool (normalised here).
        stiffness: :math:`K_m` [N/m], > 0 (of the top layer if layered).
        damping: :math:`B_m` [N·s/m], ≥ 0 (of the top layer if layered).
        layer_depth: the top layer's thickness t [m], > 0; None: one material.
        inner_stiffness: the substrate's :math:`K_2` [N/m], > 0 (with ``layer_depth``).
        inner_damping: the substrate's :math:`B_2` [N·s/m], ≥ 0 (with ``layer_depth``).
        friction: Coulomb's μ ≥ 0 between tool and surface. The tangential force is
            :math:`-\mu f_n\, v_t/\sqrt{|v_t|^2 + v_s^2}`: Coulomb's law, regularised
            below the slip speed :math:`v_s` (so that it is smooth at zero slip).
        slip_speed: :math:`v_s` [m/s], > 0.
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
        if not (np.isfinite(stiffness) and stiffness > 0):
            raise ConfigError(f"object stiffness = {stiffness!r} N/m; it must be finite and > 0")
        if not (np.isfinite(damping) and damping >= 0):
            raise ConfigError(f"object damping = {damping!r} N s/m; it must be finite and >= 0")
        if layer_depth is not None:
            if not (np.isfinite(layer_depth) and layer_depth > 0):
                raise ConfigError(f"object layer depth = {layer_depth!r} m; it must be finite "
                                  "and > 0")  # fmt: skip
            if inner_stiffness is None or not (np.isfinite(inner_stiffness)
                                               and inner_stiffness > 0):  # fmt: skip
                raise ConfigError(f"object inner stiffness = {inner_stiffness!r} N/m; a layered "
                                  "object needs one, finite and > 0")  # fmt: skip
            if inner_damping is None or not (np.isfinite(inner_damping) and inner_damping >= 0):
                raise ConfigError(f"object inner damping = {inner_damping!r} N s/m; a layered "
                                  "object needs one, finite and >= 0")  # fmt: skip
        if not (np.isfinite(friction) and friction >= 0):
            raise ConfigError(f"object friction = {friction!r}; it must be finite and >= 0")
        if not (np.isfinite(slip_speed) and slip_speed > 0):
            raise ConfigError(f"object slip speed = {slip_speed!r} m/s; it must be > 0")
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
        speed = nx * vx + ny * vy + nz * vz
        layer = self.layer_depth
        if layer is not None and depth > layer:
            force = (self.stiffness * layer + self.inner_stiffness * (depth - layer)
                     - self.inner_damping * speed)  # fmt: skip
        else:
            force = self.stiffness * depth - self.damping * speed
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

    def force(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray | None:
        """Force on the tool [N], base frame: normal and friction; None without contact."""
        f = self.normal_force(position, velocity)
        if f <= 0.0:
            return None
        out: np.ndarray = f * self.normal
        if self.friction > 0.0:
            slip = velocity - (self.normal @ velocity) * self.normal
            speed = math.sqrt(float(slip @ slip) + self.slip_speed**2)
            out = out - (self.friction * f / speed) * slip
        return out

    def wrench(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Wrench on the tool (force [N]; moment [N·m]) in the base frame, at the tool point."""
        out = np.zeros(6)
        force = self.force(position, velocity)
        if force is not None:
            out[:3] = force
        return out

    def balanced_position(self, reference: np.ndarray, force: float) -> np.ndarray:
        """Where the tool point rests while pressing with ``force`` [N] (≥ 0).

        ``reference`` [m] is projected along the normal onto the surface, then pushed in by
        ``force / stiffness`` (:meth:`depth_for` for a layered object): the paper's
        :math:`x_m - F_d K_m^{-1}` with its misprint resolved — with ``F`` the force on the
        tool, :math:`F_d = -1` N along x there, and the point lies :math:`|F_d|/K_m`
        *inside* the object.
        """
        on_surface = reference + (self.normal @ (self.point - reference)) * self.normal
        result: np.ndarray = on_surface - self.depth_for(force) * self.normal
        return result

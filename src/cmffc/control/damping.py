r"""Desired damping: constant, or critically damped from the pose (Eqs. 14, 15 and 18).

For one Cartesian axis ``i`` in contact with the object of Eq. (12), with :math:`M_{xi}`
the i-th diagonal element of :math:`M_x = J^{-T} M J^{-1}`, the damping that makes the
axis critically damped is (assuming :math:`M_x` nearly diagonal, as the paper does)

* for torque-based HCC, Eq. (15):
  :math:`\tilde B_{di} = 2\sqrt{M_{xi}\,[S_i K_{di} + S_i K_{mi} + (1-S_i) K_{fi} K_{mi}]}
  - [S_i B_{mi} + (1-S_i) K_{fi} B_{mi}]`;
* for CMFFC, Eq. (18): the same with :math:`K_{di}` instead of :math:`S_i K_{di}` (the
  CMFFC model keeps its stiffness in force mode).

Both are the positive root of Eq. (14). When the root is not positive (a large
:math:`K_f B_m` against a small inertia) the damping is raised to a floor, and the
number of floored samples is counted: it is never used silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from cmffc.exceptions import ConfigError
from cmffc.validation import positive_gains

__all__ = ["CriticalDamping", "critical_damping", "model_gains"]


def model_gains(
    stiffness: npt.ArrayLike, damping: npt.ArrayLike, force_gain: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated per-axis :math:`K_d` [N/m; N·m/rad], :math:`B_d` [N·s/m; N·m·s/rad], :math:`K_f`.

    Each may be a scalar (every axis) or six values; all must be finite and > 0.
    """
    return (
        positive_gains(stiffness, 6, "desired stiffness Kd"),
        positive_gains(damping, 6, "desired damping Bd"),
        positive_gains(force_gain, 6, "force gain Kf"),
    )


def critical_damping(
    inertia: Any,
    stiffness: Any,
    object_stiffness: Any,
    object_damping: Any,
    force_gain: Any,
    selection: Any,
    *,
    law: str,
) -> Any:
    r"""Critical desired damping per axis, Eq. (15) (``law="hcc"``) or Eq. (18) (``"cmffc"``).

    Args:
        inertia: diagonal elements :math:`M_{xi}` of the Cartesian inertia [kg or kg·m²]
            (floats or numpy arrays of one shape, as every argument).
        stiffness: desired stiffness :math:`K_{di}` [N/m].
        object_stiffness: :math:`K_{mi}` [N/m].
        object_damping: :math:`B_{mi}` [N·s/m].
        force_gain: :math:`K_{fi}` (dimensionless).
        selection: :math:`S_i` in [0, 1].
        law: ``"hcc"`` or ``"cmffc"``.

    Returns:
        :math:`\tilde B_{di}` [N·s/m]; may be ≤ 0, see :class:`CriticalDamping` for the floor.
    """
    if law == "hcc":
        spring = selection * stiffness + selection * object_stiffness
    elif law == "cmffc":
        spring = stiffness + selection * object_stiffness
    else:
        raise ConfigError(f"critical damping law {law!r}; use 'hcc' (Eq. 15) or 'cmffc' (Eq. 18)")
    off = 1.0 - selection
    spring = spring + off * force_gain * object_stiffness
    viscous = selection * object_damping + off * force_gain * object_damping
    # ** 0.5 serves plain floats (the controllers' hot path) and arrays alike
    return 2.0 * (inertia * spring) ** 0.5 - viscous


@dataclass
class CriticalDamping:
    """Pose-following critical damping on chosen axes while in contact.

    Args:
        law: ``"hcc"`` (Eq. 15) or ``"cmffc"`` (Eq. 18).
        axes: the Cartesian axes (0..5) whose damping follows the pose (the paper: x only).
        object_stiffness: the object's stiffness seen by each axis, :math:`K_{mi}` [N/m], (6,).
        object_damping: the object's viscosity seen by each axis, :math:`B_{mi}` [N·s/m], (6,).
        floor: smallest damping used [N·s/m], > 0; raised samples are counted in ``floored``.
    """

    law: str
    axes: tuple[int, ...]
    object_stiffness: np.ndarray
    object_damping: np.ndarray
    floor: float = 1.0
    floored: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if self.law not in ("hcc", "cmffc"):
            raise ConfigError(f"critical damping law {self.law!r}; use 'hcc' or 'cmffc'")
        if not self.axes or any(a not in range(6) for a in self.axes):
            raise ConfigError(f"critical damping axes {self.axes!r}; give axes among 0..5")
        if not (np.isfinite(self.floor) and self.floor > 0):
            raise ConfigError(f"damping floor = {self.floor!r} N s/m; it must be finite and > 0")

    def apply(
        self,
        damping: np.ndarray,
        mx_diagonal: np.ndarray,
        stiffness: np.ndarray,
        force_gain: np.ndarray,
        selection: np.ndarray,
    ) -> np.ndarray:
        """Damping per axis with the chosen axes replaced by their critical value.

        Args:
            damping: the constant damping per axis [N·s/m; N·m·s/rad], (6,).
            mx_diagonal: diagonal of :math:`M_x` at the current pose, (6,).
            stiffness: :math:`K_d` per axis, (6,).
            force_gain: :math:`K_f` per axis, (6,).
            selection: S per axis, (6,).
        """
        out = damping.copy()
        raised = False
        for i in self.axes:  # usually one axis: plain float arithmetic beats numpy here
            tilde = critical_damping(
                float(mx_diagonal[i]),
                float(stiffness[i]),
                float(self.object_stiffness[i]),
                float(self.object_damping[i]),
                float(force_gain[i]),
                float(selection[i]),
                law=self.law,
            )
            if not tilde >= self.floor:
                tilde, raised = self.floor, True
            out[i] = tilde
        if raised:
            self.floored += 1
        return out

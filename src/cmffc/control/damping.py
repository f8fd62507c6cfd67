r"""Desired damping policies behind one protocol: constant, and critical (Eqs. 14, 15, 18).

For one Cartesian axis ``i`` in contact with the object of Eq. (12), with $M_{xi}$
the i-th diagonal element of $M_x = J^{-T} M J^{-1}$, the damping that makes the
axis critically damped is (assuming $M_x$ nearly diagonal, as the paper does)

* for torque-based HCC, Eq. (15):
  $\tilde B_{di} = 2\sqrt{M_{xi}\,[S_i K_{di} + S_i K_{mi} + (1-S_i) K_{fi} K_{mi}]}
  - [S_i B_{mi} + (1-S_i) K_{fi} B_{mi}]$;
* for CMFFC, Eq. (18): the same with $K_{di}$ instead of $S_i K_{di}$ (the
  CMFFC model keeps its stiffness in force mode).

Both are the positive root of Eq. (14). When the root is not positive (a large
$K_f B_m$ against a small inertia) the damping is raised to a floor, and the
number of floored samples is counted: it is never used silently.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from cmffc.control.types import Mode
from cmffc.exceptions import ConfigError
from cmffc.validation import positive_gains

__all__ = [
    "ConstantDamping",
    "CriticalDamping",
    "DampingPolicy",
    "Gains",
    "PolicyContext",
    "PolicySample",
    "critical_damping",
    "model_gains",
]


class Gains(NamedTuple):
    """The compliance model's gains per axis, validated once (`model_gains()`).

    Attributes:
        stiffness: $K_d$ [N/m; N·m/rad], (6,).
        damping: $B_d$ [N·s/m; N·m·s/rad], (6,): the constant damping.
        force_gain: $K_f$, (6,).
    """

    stiffness: np.ndarray
    damping: np.ndarray
    force_gain: np.ndarray


class PolicySample(NamedTuple):
    """What a damping policy reads at one controller sample.

    Attributes:
        t: time [s].
        mode: the supervisor's mode.
        selection: S per model axis (1 compliance, 0 force), (6,).
        wrench: the measured wrench on the tool [N; N·m], base frame, (6,).
        normal: the outward normal the force is held along now, base frame, unit (3,)
            (it turns on a curved part).
        desired_force: the desired contact force in use [N].
        sliding: the stroke along the surface has started (sliding excites no Km).
    """

    t: float
    mode: Mode
    selection: np.ndarray
    wrench: np.ndarray
    normal: np.ndarray
    desired_force: float
    sliding: bool


class PolicyContext(Protocol):
    """What a policy may ask of the controller at a sample; computed only when asked."""

    def cartesian_inertia(self) -> np.ndarray:
        """The diagonal of $M_x$ along the model's axes (task frame if any), (6,)."""
        ...

    def tool_motion(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool point's position [m] and velocity [m/s], base frame, (3,) each."""
        ...


class DampingPolicy(Protocol):
    """How a CMFFC controller chooses Bd (and the model's Kd) at each sample.

    A policy's settings are fixed when it is built; what it learns during a run is its
    own state, cleared by `reset()`. The controller calls these methods and nothing
    else: it never writes into a policy or asks which kind it is.

    Attributes:
        floored: samples since `reset()` in which a damping was raised to a floor.
        estimates: the policy's estimate of the object's stiffness [N/m] and viscosity
            [N·s/m], NaN for a policy that estimates nothing.
    """

    @property
    def floored(self) -> int:
        """Samples since `reset()` in which a damping was raised to a floor."""
        ...

    @property
    def estimates(self) -> tuple[float, float]:
        """The object's stiffness [N/m] and viscosity [N·s/m] as estimated (NaN: none)."""
        ...

    def reset(self) -> None:
        """Forget the run: the state of a new run from the same settings."""

    def damping(self, gains: Gains, sample: PolicySample, context: PolicyContext) -> np.ndarray:
        """The desired damping per model axis for this sample (6,)."""
        ...

    def model_stiffness(self, gains: Gains, selection: np.ndarray) -> np.ndarray:
        """The compliance model's stiffness per axis for this sample (6,)."""
        ...


def model_gains(
    stiffness: npt.ArrayLike, damping: npt.ArrayLike, force_gain: npt.ArrayLike
) -> Gains:
    """Validated per-axis $K_d$ [N/m; N·m/rad], $B_d$ [N·s/m; N·m·s/rad], $K_f$.

    Each may be a scalar (every axis) or six values; all must be finite and > 0.
    """
    return Gains(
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
        inertia: diagonal elements $M_{xi}$ of the Cartesian inertia [kg or kg·m²]
            (floats or numpy arrays of one shape, as every argument).
        stiffness: desired stiffness $K_{di}$ [N/m].
        object_stiffness: $K_{mi}$ [N/m].
        object_damping: $B_{mi}$ [N·s/m].
        force_gain: $K_{fi}$ (dimensionless).
        selection: $S_i$ in [0, 1].
        law: ``"hcc"`` or ``"cmffc"``.

    Returns:
        $\tilde B_{di}$ [N·s/m]; may be ≤ 0, see `CriticalDamping` for the floor.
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


class ConstantDamping:
    """The constant damping of the scenario (the paper's Eq. 6 with fixed $B_d$)."""

    floored = 0
    estimates = (math.nan, math.nan)

    def reset(self) -> None:
        """Nothing to forget."""

    def damping(self, gains: Gains, sample: PolicySample, context: PolicyContext) -> np.ndarray:
        """The given $B_d$."""
        return gains.damping

    def model_stiffness(self, gains: Gains, selection: np.ndarray) -> np.ndarray:
        """The given $K_d$."""
        return gains.stiffness


class CriticalDamping:
    """Pose-following critical damping on chosen axes while in contact (Eq. 15 or 18).

    Args:
        law: ``"hcc"`` (Eq. 15) or ``"cmffc"`` (Eq. 18).
        axes: the Cartesian axes (0..5) whose damping follows the pose (the paper: x only).
        object_stiffness: the object's stiffness seen by each axis, $K_{mi}$ [N/m], (6,).
        object_damping: the object's viscosity seen by each axis, $B_{mi}$ [N·s/m], (6,).
        floor: smallest damping used [N·s/m], > 0; raised samples are counted in
            `floored`.
    """

    estimates = (math.nan, math.nan)

    def __init__(
        self,
        law: str,
        axes: tuple[int, ...],
        object_stiffness: npt.ArrayLike,
        object_damping: npt.ArrayLike,
        floor: float = 1.0,
    ) -> None:
        if law not in ("hcc", "cmffc"):
            raise ConfigError(f"critical damping law {law!r}; use 'hcc' or 'cmffc'")
        if not axes or any(a not in range(6) for a in axes):
            raise ConfigError(f"critical damping axes {axes!r}; give axes among 0..5")
        if not (np.isfinite(floor) and floor > 0):
            raise ConfigError(f"damping floor = {floor!r} N s/m; it must be finite and > 0")
        self.law, self.axes, self.floor = law, tuple(axes), float(floor)
        self.object_stiffness = np.array(object_stiffness, dtype=float)
        self.object_damping = np.array(object_damping, dtype=float)
        self._floored = 0

    @property
    def floored(self) -> int:
        """Samples since `reset()` in which the critical damping was raised to the floor."""
        return self._floored

    def reset(self) -> None:
        """Start counting floored samples again."""
        self._floored = 0

    def damping(self, gains: Gains, sample: PolicySample, context: PolicyContext) -> np.ndarray:
        """The constant damping in the approach, the critical one in contact."""
        if sample.mode == "approach":
            return gains.damping
        return self.apply(
            gains.damping,
            context.cartesian_inertia(),
            gains.stiffness,
            gains.force_gain,
            sample.selection,
        )

    def model_stiffness(self, gains: Gains, selection: np.ndarray) -> np.ndarray:
        """The given $K_d$."""
        return gains.stiffness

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
            mx_diagonal: diagonal of $M_x$ at the current pose, (6,).
            stiffness: $K_d$ per axis, (6,).
            force_gain: $K_f$ per axis, (6,).
            selection: S per axis, (6,).
        """
        out = damping.copy()
        raised = False
        # usually one axis: plain float arithmetic beats numpy here, and one `tolist` of
        # each six-vector costs less than a float() of one of its elements
        mx, kd, kf, s = (
            mx_diagonal.tolist(),
            stiffness.tolist(),
            force_gain.tolist(),
            selection.tolist(),
        )
        km, bm = self.object_stiffness.tolist(), self.object_damping.tolist()
        for i in self.axes:
            tilde = critical_damping(mx[i], kd[i], km[i], bm[i], kf[i], s[i], law=self.law)
            if not tilde >= self.floor:
                tilde, raised = self.floor, True
            out[i] = tilde
        if raised:
            self._floored += 1
        return out

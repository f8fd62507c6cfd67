r"""Damping for an unknown object: estimate it online, re-tune as the estimate converges.

While in contact, the contact force along the normal is linear in the tool's inward
position s and speed ṡ (Eq. 12): :math:`f = K_m s + B_m \dot s + c` (c absorbs the unknown
surface position). :class:`ObjectEstimator` fits :math:`\theta = (c, K_m, B_m)` by recursive
least squares with exponential forgetting. It only uses samples with a contact force above
a threshold and with excitation: the tool has moved since the last update. Its estimates
are kept within physical bounds, and a covariance reset follows a jump of the object
(a coating worn through, say).

:class:`AdaptiveDamping` turns the estimate into the force axis's desired damping. The design
of :mod:`cmffc.tuning` (the sampled loop's fastest well-damped Bd) is computed in advance on a
log grid of object stiffness, with Kd and Kf kept. While the estimate has not converged, the
prior design holds. After convergence, Bd follows the design at the estimated stiffness
(interpolated in log–log). It never reads the true object.

**Experimental**, measured on the paper's press (Bm = Km/100 s, Fd = 1 N, 10 ms). The
estimates are exact to the digits printed for Km = 1e2…1e4, and the force then settles in
0.16–0.67 s. For Km ≥ 1e5 it does not work yet: the impact, handled by the stiff prior's
damping, bounces (294 N peak at 1e5), and the estimate runs to its bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cmffc.exceptions import ConfigError

__all__ = ["AdaptiveDamping", "ObjectEstimator"]

#: Prior variances of (c [N²], Km [(N/m)²], Bm [(N·s/m)²]): uninformative over the bounds.
_PRIOR_VARIANCE = (1e4, 1e14, 1e10)


@dataclass
class ObjectEstimator:
    """Recursive least squares for f = c + Km s + Bm ṡ, with forgetting and checks.

    Args:
        forgetting: λ in (0, 1]: the weight of a sample k steps old is λᵏ.
        force_threshold: smallest contact force that is used [N].
        min_motion: smallest motion of the tool since the last update that counts as
            excitation [m].
        stiffness_bounds: (low, high) the stiffness estimate stays in [N/m].
        damping_bound: largest viscosity estimate [N·s/m].
        settle: updates after which, with a relative change of the stiffness estimate
            below ``tolerance`` over the last ``settle`` updates, it counts as converged.
        tolerance: see ``settle``.
    """

    forgetting: float = 0.98
    force_threshold: float = 0.05
    min_motion: float = 1e-6
    stiffness_bounds: tuple[float, float] = (10.0, 1e8)
    damping_bound: float = 1e6
    settle: int = 8
    tolerance: float = 0.05
    theta: np.ndarray = field(init=False)
    _p: np.ndarray = field(init=False)
    _history: list[float] = field(init=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ConfigError(f"forgetting = {self.forgetting!r}; it must be in (0, 1]")
        self.reset()

    def reset(self) -> None:
        """Forget everything."""
        self.theta = np.zeros(3)
        self._p = np.diag(_PRIOR_VARIANCE)
        self._history = []
        self._last: float | None = None
        self._origin: float | None = None
        self.updates = 0

    @property
    def stiffness(self) -> float:
        """The stiffness estimate Km [N/m] (NaN before the first update)."""
        return float(self.theta[1]) if self.updates else math.nan

    @property
    def damping(self) -> float:
        """The viscosity estimate Bm [N·s/m] (NaN before the first update)."""
        return float(self.theta[2]) if self.updates else math.nan

    @property
    def converged(self) -> bool:
        """The stiffness estimate has settled (see ``settle`` and ``tolerance``)."""
        h = self._history
        if len(h) < self.settle:
            return False
        recent = h[-self.settle :]
        return max(recent) - min(recent) <= self.tolerance * abs(recent[-1])

    def update(self, position: float, speed: float, force: float) -> None:
        """One sample: inward position s [m], speed ṡ [m/s], contact force f [N]."""
        if not force > self.force_threshold:
            return
        if self._origin is None:
            self._origin = position  # positions relative to the first contact: c stays small
        if self._last is not None and abs(position - self._last) < self.min_motion:
            return  # no excitation: the regressor would not change
        self._last = position
        x = np.array([1.0, position - self._origin, speed])
        px = self._p @ x
        gain = px / (self.forgetting + x @ px)
        error = force - x @ self.theta
        theta = self.theta + gain * error
        self._p = (self._p - np.outer(gain, px)) / self.forgetting
        low, high = self.stiffness_bounds
        theta[1] = min(max(theta[1], low), high)
        theta[2] = min(max(theta[2], 0.0), self.damping_bound)
        if self.updates >= self.settle and self.converged:
            previous = self._history[-1]
            if abs(theta[1] - previous) > 0.5 * previous:  # the object changed: start again
                self._p = np.diag(_PRIOR_VARIANCE)
                self._history = []
        self.theta = theta
        self._history.append(float(theta[1]))
        self.updates += 1


@dataclass
class AdaptiveDamping:
    """Bd on one force axis from the online stiffness estimate (see the module doc).

    Args:
        axis: the force axis (0..5).
        normal: the object's outward normal (base frame, unit), (3,), the direction of the
            force that is measured; its position is not used.
        stiffness_grid: object stiffness values of the design table [N/m], increasing.
        damping_table: the designed Bd at each of them [N·s/m].
        prior_damping: Bd until the estimate has converged [N·s/m].
        estimator: the object estimator.
    """

    axis: int
    normal: np.ndarray
    stiffness_grid: np.ndarray
    damping_table: np.ndarray
    prior_damping: float
    estimator: ObjectEstimator = field(default_factory=ObjectEstimator)
    law: str = "cmffc"
    floored: int = 0

    def reset(self) -> None:
        """Forget the object."""
        self.estimator.reset()
        self.floored = 0

    def observe(self, position: np.ndarray, velocity: np.ndarray, wrench: np.ndarray) -> None:
        """Feed one sample: tool position [m], velocity [m/s], measured wrench [N; N·m]."""
        n = self.normal
        force = float(wrench[:3] @ n)  # the object pushes along its outward normal
        self.estimator.update(-float(position @ n), -float(velocity @ n), force)

    def design_damping(self, stiffness: float) -> float:
        """The designed Bd at object stiffness ``stiffness`` [N/m] (log–log interpolation)."""
        grid = self.stiffness_grid
        k = min(max(stiffness, grid[0]), grid[-1])
        return float(np.exp(np.interp(math.log(k), np.log(grid), np.log(self.damping_table))))

    def apply(self, damping: np.ndarray, mx_diagonal: np.ndarray, stiffness: np.ndarray,
              force_gain: np.ndarray, selection: np.ndarray) -> np.ndarray:  # fmt: skip
        """The damping per axis: the force axis's from the estimate (or the prior)."""
        del mx_diagonal, stiffness, force_gain, selection
        out = damping.copy()
        e = self.estimator
        out[self.axis] = self.design_damping(e.stiffness) if e.converged else self.prior_damping
        return out

r"""The online estimate of an unknown object: recursive least squares on Eq. (12).

In contact the force along the normal is linear in the tool's inward position s and speed
ṡ: $f = K_m s + B_m \dot s + c$, c absorbing the surface's unknown position.
`ObjectEstimator` fits $\theta = (c, K_m, B_m)$ with exponential forgetting,
on samples with a contact force and motion, and keeps its reported estimates within
physical bounds. A converged fit that mispredicts the force by more than
`CHANGE_ERROR` of it means the object changed (a coating pressed through to the
metal below): the fit starts again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmffc.exceptions import ConfigError

__all__ = ["CHANGE_ERROR", "EstimatorSettings", "ObjectEstimator"]

#: A converged fit whose prediction misses the measured force by more than this fraction
#: of it means that the object changed.
CHANGE_ERROR = 0.25
#: Scales of the regressor: position in mm, speed in 10 mm/s.
_S0, _V0 = 1e-3, 1e-2
#: Prior variances of (c [N²], Km·s0 [N²], Bm·v0 [N²]): uninformative over the bounds
#: (Km up to 1e8 N/m, Bm up to 1e6 N·s/m).
_PRIOR_VARIANCE = (1e4, 1e10, 1e8)
_PRIOR_DIAGONAL = np.array(_PRIOR_VARIANCE)


@dataclass(frozen=True)
class EstimatorSettings:
    """How `ObjectEstimator` fits.

    Attributes:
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
    min_motion: float = 1e-7
    stiffness_bounds: tuple[float, float] = (10.0, 1e8)
    damping_bound: float = 1e6
    settle: int = 8
    tolerance: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ConfigError(f"forgetting = {self.forgetting!r}; it must be in (0, 1]")


class ObjectEstimator:
    """Recursive least squares for f = c + Km s + Bm ṡ, with forgetting and checks.

    Args:
        settings: how it fits (default: `EstimatorSettings`).
    """

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self.reset()

    def reset(self) -> None:
        """Forget everything."""
        self._theta = np.zeros(3)
        self._p = np.diag(_PRIOR_VARIANCE)
        self._history: list[float] = []
        self._verdict: bool | None = None  # `converged`, until the history changes
        self._clipped: tuple[float, float] | None = None  # the estimates, until theta changes
        self._last: float | None = None
        self._origin: float | None = None
        self._updates = 0
        self._changes = 0

    def new_contact(self) -> None:
        """A contact elsewhere begins (a re-approach after an air move): forget c only.

        The surface lies at another place along another normal, so the intercept c (and
        the origin of s) starts again, with the prior's variance; Km and Bm are kept as
        the fit's start, but the estimate must settle again before it counts as
        converged (with an unknown c the first samples of a contact move it a lot).
        """
        self._origin, self._last = None, None
        self._history, self._verdict = [], None
        self._theta[0] = 0.0  # (Km and Bm, theta[1:], are kept: so are their estimates)
        self._p[0, :] = 0.0
        self._p[:, 0] = 0.0
        self._p[0, 0] = _PRIOR_VARIANCE[0]

    @property
    def updates(self) -> int:
        """The samples the fit has used since `reset()`."""
        return self._updates

    @property
    def changes(self) -> int:
        """The times the object was seen to change (each restarts the fit)."""
        return self._changes

    @property
    def stiffness(self) -> float:
        """The stiffness estimate Km [N/m], within the bounds (NaN before the first update)."""
        return self._estimates()[0]

    @property
    def damping(self) -> float:
        """The viscosity estimate Bm [N·s/m], within the bounds (NaN before the first update)."""
        return self._estimates()[1]

    @property
    def estimates(self) -> tuple[float, float]:
        """(`stiffness`, `damping`) [N/m; N·s/m] at once."""
        return self._estimates()

    def _estimates(self) -> tuple[float, float]:
        """(Km, Bm) clipped to their bounds, kept until the fit moves (asked every sample)."""
        if self._clipped is None:
            if not self._updates:
                self._clipped = (math.nan, math.nan)
            else:
                low, high = self.settings.stiffness_bounds
                self._clipped = (
                    min(max(float(self._theta[1]) / _S0, low), high),
                    min(max(float(self._theta[2]) / _V0, 0.0), self.settings.damping_bound),
                )
        return self._clipped

    @property
    def converged(self) -> bool:
        """The stiffness estimate has settled (see ``settle`` and ``tolerance``).

        The fit's own values are judged, before the bounds clip them: a fit pinned at a
        bound (a negative stiffness read as the lowest) has not settled on anything.
        """
        if self._verdict is None:  # asked every sample; the history changes at updates
            self._verdict = self._settled()
        return self._verdict

    def _settled(self) -> bool:
        h, settle = self._history, self.settings.settle
        if len(h) < settle:
            return False
        recent = h[-settle:]
        low, high = self.settings.stiffness_bounds
        if not all(low <= k <= high for k in recent):
            return False
        return max(recent) - min(recent) <= self.settings.tolerance * abs(recent[-1])

    def update(self, position: float, speed: float, force: float) -> None:
        """One sample: inward position s [m], speed ṡ [m/s], contact force f [N]."""
        st = self.settings
        if not force > st.force_threshold:
            return
        if self._origin is None:
            self._origin = position  # positions relative to the first contact: c stays small
        if self._last is not None and abs(position - self._last) < st.min_motion:
            return  # no excitation: the regressor would not change
        self._last = position
        # scaled regressor (N, mm, 10 mm/s): the three columns are of one order of magnitude
        x = np.array([1.0, (position - self._origin) / _S0, speed / _V0])
        px = self._p @ x
        gain = px / (st.forgetting + x @ px)
        error = force - x @ self._theta
        theta = self._theta + gain * error
        p = self._p - np.outer(gain, px)
        # forgetting inflates the covariance in directions the data no longer excite (a
        # steady press); past the prior's variance that is wind-up: stop forgetting there
        if np.all(np.diag(p) / st.forgetting <= _PRIOR_DIAGONAL):
            p = p / st.forgetting
        self._p = 0.5 * (p + p.T)
        # the fit itself stays unconstrained (clipping it would make it inconsistent, and
        # the intercept ran away so); the reported estimates are clipped to the bounds
        if self.converged and abs(error) > CHANGE_ERROR * force:
            # the converged model mispredicts the force: the object changed (a coating
            # pressed through to the metal below, say); forget it and fit again
            self._p = np.diag(_PRIOR_VARIANCE)
            self._history, self._verdict = [], None
            self._changes += 1
        self._theta = theta
        self._history.append(float(theta[1]) / _S0)  # unclipped: see converged
        self._updates += 1
        self._verdict, self._clipped = None, None  # both follow the fit

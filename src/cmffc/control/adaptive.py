r"""Damping for an unknown object: estimate it online, re-tune Bd as the estimate converges.

`AdaptiveDamping` runs the force axis without any model of the object. In force mode
Kd on the force axis is S·Kd, so the compliance model integrates the force error
($B_d\dot X = K_f(F - F_d)$) and the force converges to Fd wherever the desired
position rests. In contact Bd follows a design table over the object's stiffness at the
stiffest of what is known: a converged estimate of `
ObjectEstimator`, else the bound the first contact sample sets (the tool met the surface
within the last sample, so it is at most v·Δt deep and $K_m \gtrsim f/(v\Delta t)$).
Out of contact in force mode it seeks the object at the speed whose impact peak is safe.
The supervisor's stop after the first contact comes from `AdaptiveDamping.stop_time()`.

The tables are designed when the scenario is built (`cmffc.scenario.policies.
adaptive_policy()`); the policy never reads the true object. The reasoning behind each rule,
and what it was measured to do, is in the documentation's "Contact on any object" page.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cmffc.control.damping import Gains, PolicyContext, PolicySample
from cmffc.control.estimator import EstimatorSettings, ObjectEstimator
from cmffc.exceptions import ConfigError

__all__ = [
    "ALTERNATION_SAMPLES",
    "ALTERNATION_STEP",
    "DAMPING_FALL",
    "IMPACT_RISE",
    "LONG_STOP_SERVO_TIMES",
    "LOSS_SAMPLES",
    "STOP_STIFFNESS_RATIO",
    "AdaptiveDamping",
    "AdaptiveSettings",
]

#: Largest fall of the force axis's Bd in one sample in contact (×0.5): a sudden fall
#: would make the command jump (the model's rate is Kf·(F − Fd)/Bd).
DAMPING_FALL = 0.5
#: Samples in a row without contact force before the contact counts as lost: a tool
#: chattering on a hard surface reads zero at single samples between contacts.
LOSS_SAMPLES = 3
#: A rise of the contact force within one sample by more than this many Fd is an impact
#: (the surface, or a stiffer material below it): its Δf/(v·Δt) bounds the stiffness.
IMPACT_RISE = 0.5
#: A first contact whose stiffness bound f/(v·Δt) is below this many times the servo's
#: stiffness M·ω² is soft enough for a short stop (`AdaptiveDamping.stop_time()`).
STOP_STIFFNESS_RATIO = 4.0
#: The stop after a first contact as stiff as the servo or stiffer lasts this many of the
#: servo's time constants 1/ω: a quintic stop fed forward to a servo kp = ω², kv = 2ω
#: keeps pushing a tool that the part holds only if ωT ≥ 1.24 (derived in the docs).
LONG_STOP_SERVO_TIMES = 1.5
#: Samples in a row in contact whose force rises and falls by turns, each step above
#: `ALTERNATION_STEP` Fd: a period-2 oscillation (a pole of the sampled loop beyond
#: −1), the sign of a design too soft for the object; the design stiffness is doubled.
ALTERNATION_SAMPLES = 6
#: See `ALTERNATION_SAMPLES`.
ALTERNATION_STEP = 0.1


def _frozen(values: np.ndarray | list[float], name: str) -> np.ndarray:
    out = np.array(values, dtype=float)
    if out.ndim != 1 or out.size < 2 or not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ConfigError(f"adaptive {name}: give at least 2 finite values > 0")
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class AdaptiveSettings:
    """What an `AdaptiveDamping` is built with; it never changes during a run.

    Attributes:
        axis: the force axis (0..5).
        normal: the object's outward normal before the first sample (base frame, unit),
            (3,); the controller passes the current one at each sample.
        stiffness_grid: object stiffness values of the tables [N/m], increasing.
        damping_table: the designed Bd at each of them [N·s/m].
        speed_table: the largest re-approach speed at each stiffness [m/s]: the speed
            whose impact peak (`cmffc.analysis.contact.physical_peak_bound()`) is the
            allowed peak.
        prior_damping: Bd in contact until a stiffness is known [N·s/m], and in the
            approach.
        prior_speed: the re-approach speed while no stiffness is known [m/s].
        force_gain: Kf on the force axis: the force mode moves the tool towards the
            object at Kf·(Fd − F)/Bd.
        desired_force: Fd [N] until the first sample says otherwise.
        sample_time: the controller's Δt [s] (for the first impact's stiffness bound).
        prior_stiffness: the stiffest object expected [N/m].
        push_speed: the fastest the force mode may push into the object in contact [m/s]
            (inf: no cap).
        servo_stiffness: the servo's stiffness along the normal, M·ω² [N/m] (inf: none
            known, always the long stop).
        short_stop: the stop after a first contact softer than the servo [s] (NaN: 2Δt).
        long_stop: the stop after a first contact as stiff as the servo or stiffer [s].
        first_sample_gain: what the input stage's low-pass passes of a step at its first
            sample (1: no filter; `cmffc.control.input_stage.Compensation.
            first_sample_gain`): the stop time divides the first contact sample by it.
        estimator: how the object is fitted.
        sensor_delay: how many samples old a force reading is when it arrives (the
            scenario's ``sensor.delay``, rounded to samples): the fit pairs each reading
            with the tool's motion of that many samples before, not with the motion now
            (a reading 2 samples late at 4 ms took the fitted Bm from 100 to 13 N·s/m).
    """

    axis: int
    normal: np.ndarray
    stiffness_grid: np.ndarray
    damping_table: np.ndarray
    speed_table: np.ndarray
    prior_damping: float
    prior_speed: float
    force_gain: float
    desired_force: float
    sample_time: float
    prior_stiffness: float = math.inf
    push_speed: float = math.inf
    servo_stiffness: float = math.inf
    short_stop: float = math.nan
    long_stop: float = 0.02
    first_sample_gain: float = 1.0
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    sensor_delay: int = 0

    def __post_init__(self) -> None:
        if self.axis not in range(6):
            raise ConfigError(f"adaptive axis {self.axis!r}; give an axis among 0..5")
        normal = np.array(self.normal, dtype=float)
        normal.flags.writeable = False
        object.__setattr__(self, "normal", normal)
        for name in ("stiffness_grid", "damping_table", "speed_table"):
            object.__setattr__(self, name, _frozen(getattr(self, name), name))
        if not (self.damping_table.size == self.speed_table.size == self.stiffness_grid.size):
            raise ConfigError("adaptive tables: one damping and one speed per grid stiffness")
        if not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ConfigError(f"adaptive sample_time = {self.sample_time!r} s; it must be > 0")
        if not (isinstance(self.sensor_delay, int) and self.sensor_delay >= 0):
            raise ConfigError(
                f"adaptive sensor_delay = {self.sensor_delay!r} samples; give a whole number >= 0"
            )


@dataclass
class _State:
    """What an `AdaptiveDamping` learns during a run (cleared by ``reset``)."""

    desired_force: float
    in_contact: bool = False
    design_stiffness: float = math.nan  # the largest converged estimate so far [N/m]
    last_damping: float = math.nan  # Bd on the force axis at the last sample [N·s/m]
    changes: int = 0  # the estimator's count of object changes last seen
    push: float = 0.0  # Kf·(Fd − f) at the last sample [N]: the force mode's Bd·Ẋ
    impact_stiffness: float = math.nan  # the first contact's bound [N/m]
    alternation_raises: int = 0
    free: int = 0  # samples without contact force in a row
    last_force: float = 0.0
    last_rise: float = 0.0
    alternations: int = 0
    engaged: bool = False  # out of the approach (a later approach is a re-approach)
    frozen: bool = False  # the material is known: re-contacts do not fit it again
    # the tool's (position, velocity) of the last sensor_delay + 1 samples
    motion: deque[tuple[np.ndarray, np.ndarray]] = field(default_factory=deque)


class AdaptiveDamping:
    """The force axis's Bd and Kd from an online estimate of the object (see the module doc).

    Args:
        settings: the tables, the prior and the timing, fixed at build.
    """

    floored = 0

    def __init__(self, settings: AdaptiveSettings) -> None:
        self.settings = settings
        self.estimator = ObjectEstimator(settings.estimator)
        self._state = _State(settings.desired_force)
        # the tables' logarithms, taken once: the table is looked up at every sample
        self._logs = {
            name: np.log(getattr(settings, name))
            for name in ("stiffness_grid", "damping_table", "speed_table")
        }
        # each table's last lookup (stiffness, value): the design stiffness it is asked at
        # changes only when the estimate does, and a stroke asks at every sample
        self._looked_up: dict[str, tuple[float, float]] = {}
        # the last model stiffness: (the gains' Kd, S on the force axis, S·Kd there)
        self._stiffness: tuple[np.ndarray, float, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the object."""
        self.estimator.reset()
        self._state = _State(self.settings.desired_force)

    # ------------------------------------------------------------------ what it knows
    @property
    def estimates(self) -> tuple[float, float]:
        """The estimator's Km [N/m] and Bm [N·s/m] (NaN before its first update)."""
        return self.estimator.estimates

    @property
    def in_contact(self) -> bool:
        """Whether the tool counts as touching the object now."""
        return self._state.in_contact

    @property
    def design_stiffness(self) -> float:
        """The stiffness the design follows [N/m]: the largest converged estimate so far."""
        return self._state.design_stiffness

    @property
    def impact_stiffness(self) -> float:
        """The stiffness the first contact sample implies [N/m] (NaN before it)."""
        return self._state.impact_stiffness

    @property
    def alternation_raises(self) -> int:
        """Times a period-2 oscillation doubled the design stiffness."""
        return self._state.alternation_raises

    # ------------------------------------------------------------------ the protocol
    def damping(self, gains: Gains, sample: PolicySample, context: PolicyContext) -> np.ndarray:
        """Bd per axis: the force axis's from the estimate (or the prior), the others given."""
        st = self._state
        st.desired_force = sample.desired_force
        if sample.mode == "approach":
            if st.engaged:  # a re-approach (after an air move): the next contact is elsewhere
                # and is met as the first was (its own impact bound); the object's material,
                # once estimated, is kept: the fit stops (a new contact's first samples, with
                # the surface's place unknown again, read as a changed object). Not yet
                # estimated, the fit goes on from the new contact.
                if math.isfinite(st.design_stiffness):
                    st.frozen = True
                else:
                    self.estimator.new_contact()
                st.engaged, st.in_contact, st.free, st.alternations = False, False, 0, 0
                st.impact_stiffness, st.last_damping = math.nan, math.nan
        else:
            st.engaged = True
        if sample.sliding:  # the fit stops when the stroke starts: sliding excites no Km
            w = sample.wrench.tolist()  # (the whole: cheaper than a slice of it)
            nx, ny, nz = sample.normal.tolist()
            force = w[0] * nx + w[1] * ny + w[2] * nz  # wrench · normal, in plain floats
            st.in_contact = force > self.settings.estimator.force_threshold
        else:
            position, velocity = context.tool_motion()
            self.observe(position, velocity, sample.wrench, sample.normal)
        return self._apply(gains.damping, sample.selection)

    def model_stiffness(self, gains: Gains, selection: np.ndarray) -> np.ndarray:
        """Kd per axis: on the force axis S·Kd, so that the force mode integrates the error.

        Without the object the balanced position is unknown; with Kd = 0 in force mode
        the force converges to Fd wherever the desired position rests, whatever the
        object's and the servo's stiffness.
        """
        axis = self.settings.axis
        scale = float(selection[axis])
        kept = self._stiffness
        if kept is not None and kept[0] is gains.stiffness and kept[1] == scale:
            return kept[2]  # as the other policies do: the same array while it holds
        out = gains.stiffness.copy()
        out[axis] *= scale
        self._stiffness = (gains.stiffness, scale, out)
        return out

    # ------------------------------------------------------------------ the rules
    def observe(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        wrench: np.ndarray,
        normal: np.ndarray | None = None,
    ) -> None:
        """Feed one sample: tool position [m], velocity [m/s], measured wrench [N; N·m].

        ``normal`` is the outward normal the force is measured along (base frame, unit);
        by default the settings' (the approach's).
        """
        st, settings = self._state, self.settings
        n = settings.normal if normal is None else normal
        if settings.sensor_delay:  # the reading is of the motion sensor_delay samples ago
            st.motion.append((np.array(position), np.array(velocity)))
            if len(st.motion) > settings.sensor_delay + 1:
                st.motion.popleft()
            position, velocity = st.motion[0]
        force = float(wrench[:3] @ n)  # the object pushes along its outward normal
        rise, st.last_force = force - st.last_force, force
        if force > settings.estimator.force_threshold:
            speed = -float(velocity @ n)
            first = not st.in_contact and math.isnan(st.impact_stiffness)
            impact = first or rise > IMPACT_RISE * st.desired_force
            if impact and speed > 0.0:
                # the tool met the surface (or a stiffer material below it) within the last
                # sample, so it is at most v·Δt into it: Km ≳ Δf / (v·Δt) (the object's
                # damping adds, which errs on the stiff side)
                step = force if first else rise  # the first: all of it is new
                bound = min(self._contact_bound(step, speed), settings.prior_stiffness)
                if first:
                    st.impact_stiffness = bound
                    st.last_damping = math.nan  # its design applies at once
                elif not bound <= st.impact_stiffness:  # NaN-safe: only ever stiffer
                    st.impact_stiffness = bound
            st.in_contact, st.free = True, 0
            self._alternation(rise)
        else:  # contact is lost only after LOSS_SAMPLES samples without force in a row
            st.alternations = 0
            st.free += 1
            st.in_contact = st.in_contact and st.free < LOSS_SAMPLES
        st.push = settings.force_gain * st.desired_force * (1.0 - force / st.desired_force)
        if not st.frozen:
            self.estimator.update(-float(position @ n), -float(velocity @ n), force)

    def stop_time(self, force: float, speed: float) -> float:
        """How long the approach takes to stop at the first contact [s].

        Args:
            force: the contact force at the first sample above the threshold [N].
            speed: the approach's inward speed then [m/s].

        The tool met the part within the last sample, so the part's stiffness is at
        least f/(b₀·v·Δt), b₀ the input stage's first-sample gain. Below
        `STOP_STIFFNESS_RATIO` times the servo's stiffness the stop is the short
        one (the command's overtravel v·T/2 would press the part further), else the long
        one (the part holds the tool; a stop shorter than 1.24/ω pulls it off).
        """
        s = self.settings
        short = s.short_stop if math.isfinite(s.short_stop) else 2.0 * s.sample_time
        if not (speed > 0.0 and math.isfinite(short) and math.isfinite(s.servo_stiffness)):
            return s.long_stop
        bound = self._contact_bound(force / s.first_sample_gain, speed)
        if bound < STOP_STIFFNESS_RATIO * s.servo_stiffness:
            return min(short, s.long_stop)
        return s.long_stop

    def design_damping(self, stiffness: float) -> float:
        """The designed Bd at object stiffness ``stiffness`` [N/m] (log–log interpolation)."""
        return self._table("damping_table", stiffness)

    def reapproach_speed(self) -> float:
        """The speed at which the force mode seeks the object out of contact [m/s].

        It is the speed table's at the stiffest of what is known: the design stiffness,
        the first contact's bound and a converged estimate. An estimate that has not
        converged is not used (after one contact sample it is at its lower bound).
        """
        st, e = self._state, self.estimator
        converged = e.stiffness if e.converged else math.nan
        known = _stiffest(st.design_stiffness, st.impact_stiffness, converged)
        if not math.isfinite(known):
            return self.settings.prior_speed
        return self._table("speed_table", known)

    def _contact_bound(self, force: float, speed: float) -> float:
        """Km ≳ f/(v·Δt) [N/m]: a force that appeared within one sample at inward speed v."""
        return force / (speed * self.settings.sample_time)

    def _alternation(self, rise: float) -> None:
        """Count a force that rises and falls by turns; double the design at a cycle."""
        st = self._state
        step = ALTERNATION_STEP * st.desired_force
        turned = rise * st.last_rise < 0.0 and min(abs(rise), abs(st.last_rise)) > step
        st.last_rise = rise
        st.alternations = st.alternations + 1 if turned else 0
        if st.alternations < ALTERNATION_SAMPLES:
            return
        st.alternations = 0
        known = _stiffest(st.design_stiffness, self.estimator.stiffness, st.impact_stiffness)
        if math.isfinite(known):
            st.design_stiffness = min(2.0 * known, self.settings.prior_stiffness)
            st.alternation_raises += 1

    def _table(self, table: str, stiffness: float) -> float:
        """A table of the settings (``damping_table``, ``speed_table``) at ``stiffness``."""
        last = self._looked_up.get(table)
        if last is not None and last[0] == stiffness:
            return last[1]
        grid = self.settings.stiffness_grid
        k = min(max(stiffness, grid[0]), grid[-1])
        logs = self._logs
        value = float(np.exp(np.interp(math.log(k), logs["stiffness_grid"], logs[table])))
        self._looked_up[table] = (stiffness, value)
        return value

    def _push_cap(self) -> float:
        """The push speed allowed now [m/s].

        A stiffer material met at it adds at most the margin left to 1.2 Fd
        (`AdaptiveSettings.push_speed` is the speed for the whole 1.2 Fd).
        """
        st = self._state
        fd = st.desired_force
        peak = 1.2 * fd
        force = fd * (1.0 - st.push / (self.settings.force_gain * fd))
        return self.settings.push_speed * max(0.1, (peak - force) / peak)

    def _apply(self, damping: np.ndarray, selection: np.ndarray) -> np.ndarray:
        """The damping per axis: the force axis's from the estimate (or the prior)."""
        st, settings, e = self._state, self.settings, self.estimator
        axis = settings.axis
        out = damping.copy()
        if e.changes != st.changes:  # a new object: back to the prior until it converges
            st.changes, st.design_stiffness = e.changes, math.nan
            st.impact_stiffness = settings.prior_stiffness  # the first contact's bound is stale
        if e.converged and not e.stiffness <= st.design_stiffness:  # NaN-safe maximum
            st.design_stiffness = e.stiffness
        if st.in_contact:
            if math.isfinite(st.design_stiffness):
                wanted = self.design_damping(st.design_stiffness)
            elif math.isfinite(st.impact_stiffness):
                wanted = self.design_damping(st.impact_stiffness)
            else:
                wanted = settings.prior_damping
            if selection[axis] < 1.0 and st.push > 0.0:
                wanted = max(wanted, st.push / self._push_cap())
        elif selection[axis] < 1.0:  # force mode, no contact: seek it, slowly enough
            wanted = settings.force_gain * st.desired_force / self.reapproach_speed()
        else:
            wanted = settings.prior_damping
        if st.in_contact and math.isfinite(st.last_damping):
            wanted = max(wanted, DAMPING_FALL * st.last_damping)  # in contact Bd falls gradually
        st.last_damping = out[axis] = wanted
        return out


def _stiffest(*stiffnesses: float) -> float:
    """The largest of the finite values [N/m]; NaN if none is finite."""
    finite = [k for k in stiffnesses if math.isfinite(k)]
    return max(finite) if finite else math.nan

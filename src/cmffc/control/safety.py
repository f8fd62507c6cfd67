"""The guard between a force controller and the robot: sensor faults and command limits.

A force controller touches the world, so every Cartesian position command passes
through a `Guard` before it reaches a servo or a robot:

* **Sensor faults**: a wrench that is missing (``None``), not finite, or larger than the
  sensor can plausibly read is a fault. The inner controller is not stepped; the last
  safe command is held (same pose, zero velocity and acceleration); the fault is
  reported; control resumes at the first sane reading, from the held pose.
* **Force limit**: a contact force above ``force_limit`` makes the tool back off along
  the measured force at ``backoff_speed`` until the force is below the limit again. The
  inner controller is still stepped with the sample (so that its supervisor sees the
  contact and an estimator the force), and is then rebased onto the back-off command.
* **First impact**: during the first impact of an approach (while approaching, and for
  ``impact_window`` [s] after the controller leaves its approach) a force above
  ``force_limit`` but within ``impact_limit`` (the impact the approach itself implies,
  with a margin) does not back the tool off: the controller's own command goes through,
  step-limited, with the status ``first-impact``. That force is the approach's momentum
  meeting the object, not the controller's doing, and the compliance model already turns
  it into a retreat at Kf (F − Fd)/Bd. Anything that pulls the command back from the part
  makes the servo brake the arm against a stiff part, and the part throws the tool off: a
  back-off lifts the tool off (10 N on 1e6 N/m is 10 µm of penetration; one back-off
  sample at 10 mm/s and 10 ms is 100 µm), and so does merely stopping the command there
  (measured on the adaptive press at 1e6 N/m and the paper's speed: back-off 3 contact
  losses, stop 2, the controller's own command 0). A force above ``impact_limit``, or
  above the limit after the impact, backs off as before.
* **Command limits**: each sample's command may move at most ``max_step`` [m] and
  ``max_rotation_step`` [rad] from the previous one (so its finite-difference speed is
  bounded too); a limited command is fed back to the inner controller, so that its
  recursion continues from what was really commanded.
* **Non-finite output**: a command that is not finite is never sent: the last safe
  command is held and the fault reported.

Every event is counted in `Guard.counts`, listed (with its time) in
`Guard.events`, and named in the command's ``status``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import pinocchio as pin

from cmffc.control.types import (
    Command,
    Controller,
    Diagnostics,
    Output,
    Sample,
    Status,
    TargetTaking,
    checked_force,
)
from cmffc.exceptions import ConfigError
from cmffc.model.spatial import CartesianReference, CommandDifferences

__all__ = ["Guard", "Guarded", "Limits"]

OK: Status = ""
SENSOR_FAULT: Status = "sensor-fault"
FORCE_LIMIT: Status = "force-limit"
FIRST_IMPACT: Status = "first-impact"
STEP_LIMIT: Status = "step-limit"
BAD_COMMAND: Status = "bad-command"


class Guarded(Controller, TargetTaking, Protocol):
    """What a `Guard` wraps: a Cartesian position controller it can rebase.

    Attributes:
        damping: the constant damping per axis [N·s/m; N·m·s/rad], (6,) (a command the
            guard makes before the controller's first one carries it).
        last_pose: the last commanded tool position [m] and rotation.
    """

    damping: np.ndarray

    @property
    def last_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The last commanded tool position [m] and rotation matrix."""
        ...

    def rebase(
        self, position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray | None = None
    ) -> None:
        """Continue from this command [m; rotation; m/s, rad/s] instead of the computed one."""


@dataclass(frozen=True)
class Limits:
    """Limits of a `Guard`.

    Attributes:
        force_limit: contact force [N] above which the tool backs off, > 0.
        max_step: largest translation of the command in one sample [m], > 0.
        max_rotation_step: largest rotation of the command in one sample [rad], > 0.
        backoff_speed: speed of the back-off [m/s], > 0.
        max_force_reading: largest plausible force reading [N]; above it the sensor is
            taken as faulty (default 500 N, the range of a typical 6-axis F/T sensor).
        max_events: events kept in `Guard.events` (the counts are always kept).
        impact_limit: the largest force [N] the guard stops the tool at, rather than backing
            it off, during a first impact (0: always back off; see the module doc).
        impact_window: how long after the controller leaves its approach the first
            impact lasts at most [s], ≥ 0.
    """

    force_limit: float
    max_step: float
    max_rotation_step: float = 0.01
    backoff_speed: float = 0.01
    max_force_reading: float = 500.0
    max_events: int = 1000
    impact_limit: float = 0.0
    impact_window: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "force_limit",
            "max_step",
            "max_rotation_step",
            "backoff_speed",
            "max_force_reading",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"safety limit {name} = {value!r}; it must be finite and > 0")
        for name in ("impact_limit", "impact_window"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"safety limit {name} = {value!r}; it must be finite and >= 0")
        if self.force_limit >= self.max_force_reading:
            raise ConfigError(
                f"safety force_limit = {self.force_limit} N must be below max_force_reading "
                f"= {self.max_force_reading} N"
            )


class Guard:
    """Wraps a Cartesian position controller and makes its commands safe; see module doc.

    Args:
        controller: a controller whose commands are Cartesian (CMFFC, Eq. 6) and that can
            ``rebase(position, rotation)`` onto a limited command.
        limits: the limits.
        dt: sampling time [s], > 0.
    """

    output: Output = "cartesian"

    def __init__(self, controller: Guarded, limits: Limits, dt: float) -> None:
        if controller.output != "cartesian":
            raise ConfigError(
                f"{type(controller).__name__} cannot be guarded: the guard needs a Cartesian "
                f"position controller (CartesianCmffc), not one with {controller.output} output"
            )
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt = {dt!r} s; it must be finite and > 0")
        self.controller = controller
        self.limits = limits
        self.dt = float(dt)
        self.counts: dict[str, int] = {
            SENSOR_FAULT: 0,
            FORCE_LIMIT: 0,
            FIRST_IMPACT: 0,
            STEP_LIMIT: 0,
            BAD_COMMAND: 0,
        }
        self.events: list[tuple[float, str, str]] = []

    def set_target(
        self,
        pose: np.ndarray | None = None,
        wrench: np.ndarray | None = None,
        position: np.ndarray | None = None,
        force: float | None = None,
    ) -> None:
        """Pass a runtime target to the inner controller (its commands stay guarded).

        A target force [N] at or above ``force_limit`` is refused with a `ConfigError`
        that names the limit: the guard would back the tool off from it again and again.
        """
        limit = self.limits.force_limit
        if force is not None and not (math.isfinite(force) and abs(force) < limit):
            raise ConfigError(
                f"target force {force!r} N: it must be finite and below the guard's "
                f"force_limit = {limit:g} N (safety.force_limit)"
            )
        if wrench is not None:
            w = np.asarray(wrench, dtype=float)
            size = float(np.linalg.norm(w[:3])) if w.shape == (6,) else math.nan
            if not (math.isfinite(size) and size < limit):
                raise ConfigError(
                    f"target wrench with a force of {size:.6g} N: it must be finite and below "
                    f"the guard's force_limit = {limit:g} N (safety.force_limit)"
                )
        self.controller.set_target(pose, wrench, position, force)

    def diagnostics(self) -> Diagnostics:
        """The inner controller's diagnostics with the guard's counts and events added."""
        inner = self.controller.diagnostics()
        return replace(inner, safety_counts=dict(self.counts), safety_events=tuple(self.events))

    def reset(self, sample: Sample) -> None:
        """Reset the inner controller; the first safe command is its start pose, at rest."""
        self.controller.reset(sample)
        for kind in self.counts:
            self.counts[kind] = 0
        self.events.clear()
        position, rotation = self.controller.last_pose
        zero = np.zeros(6)
        self._last = CartesianReference(position.copy(), rotation.copy(), zero, zero)
        self._differences = CommandDifferences(self.dt, position, rotation)
        self._last_command: Command | None = None
        self._left_approach = math.nan  # when the controller left its approach [s]
        self._impact_over = False  # a back-off has ended the first impact

    def _in_first_impact(self, t: float) -> bool:
        """Whether sample time ``t`` [s] is within an approach's first impact."""
        if self._impact_over or self.limits.impact_limit <= self.limits.force_limit:
            return False
        last = self._last_command
        if last is None or last.mode == "approach":
            return True
        return t - self._left_approach <= self.limits.impact_window

    def _track_approach(self, t: float, force: float) -> None:
        """Follow the approach and its first impact after this sample's command."""
        last = self._last_command
        if last is None:
            return
        if last.mode == "approach":  # a (re-)approach: its first impact is to come
            self._left_approach, self._impact_over = math.nan, False
        elif math.isnan(self._left_approach):
            self._left_approach = t
        del force  # the impact may bounce: it ends with its window, not at a low sample

    def _report(self, t: float, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        if len(self.events) < self.limits.max_events:
            self.events.append((t, kind, detail))

    def step(self, sample: Sample) -> Command:
        """A safe command for one sample."""
        wrench = sample.wrench
        problem, force = checked_force(wrench, self.limits.max_force_reading)
        if problem or wrench is None:
            self._report(sample.t, SENSOR_FAULT, problem)
            return self._emit(self._last.position, self._last.rotation, SENSOR_FAULT)
        if (
            force > self.limits.force_limit
            and force <= self.limits.impact_limit
            and self._in_first_impact(sample.t)
        ):
            return self._impact_hold(sample, force)
        if force > self.limits.force_limit:
            self._impact_over = True
            self._report(sample.t, FORCE_LIMIT, f"contact force {force:.3g} N")
            # the inner controller must learn of the contact (mode, estimates), although
            # its command is replaced by the back-off: it is rebased onto that below
            self._last_command = self.controller.step(sample)
            away = wrench[:3] / force * (self.limits.backoff_speed * self.dt)
            return self._emit(self._last.position + away, self._last.rotation, FORCE_LIMIT)
        return self._own_command(sample, force)

    def _impact_hold(self, sample: Sample, force: float) -> Command:
        """The controller's own command during a first impact (no back-off), step-limited."""
        self._report(sample.t, FIRST_IMPACT, f"contact force {force:.3g} N in the first impact")
        command = self._own_command(sample, force)
        return command if command.status == BAD_COMMAND else command._replace(status=FIRST_IMPACT)

    def _own_command(self, sample: Sample, force: float) -> Command:
        """The inner controller's command, step-limited; the last safe one if not finite."""
        command = self.controller.step(sample)
        self._last_command = command
        # `_track_approach`, but for its common case (on from an approach already left)
        if command.mode == "approach" or self._left_approach != self._left_approach:  # NaN
            self._track_approach(sample.t, force)
        ref = command.cartesian
        if ref is not None:
            vx, vy, vz, wx, wy, wz = ref.velocity.tolist()
            linear2, angular2 = vx * vx + vy * vy + vz * vz, wx * wx + wy * wy + wz * wz
        if ref is None or not math.isfinite(linear2 + angular2):
            # the velocity is a difference of the pose: non-finite if any part of it is
            self._report(sample.t, BAD_COMMAND, "the controller's command is not finite")
            return self._emit(self._last.position, self._last.rotation, BAD_COMMAND)
        lim, dt = self.limits, self.dt
        if (
            math.sqrt(linear2) * dt <= lim.max_step
            and math.sqrt(angular2) * dt <= lim.max_rotation_step
        ):  # within the limits, `_limited`'s first case inline (the common one)
            self._last = ref
            d = self._differences
            d.position, d.rotation, d.velocity = ref.position, ref.rotation, ref.velocity
            return command
        return self._limited(sample.t, command, ref, linear2, angular2)

    def _limited(
        self,
        t: float,
        command: Command,
        ref: CartesianReference,
        linear2: float,
        angular2: float,
    ) -> Command:
        """``command`` itself when within the limits; else the nearest pose that is.

        The inner controller's velocity is the backward difference from the last emitted
        pose (the guard rebases it whenever it changes a command), so the step and the
        turn of this sample are its velocity times Δt: no second difference is needed.
        ``linear2`` and ``angular2`` are the velocity's squared norms [m²/s²; rad²/s²].
        """
        lim, dt = self.limits, self.dt
        length = math.sqrt(linear2) * dt
        angle = math.sqrt(angular2) * dt
        if length <= lim.max_step and angle <= lim.max_rotation_step:
            self._last = ref
            # the inner controller makes new arrays every sample: they become sample k-1
            # as they are (a rebase without its copies)
            d = self._differences
            d.position, d.rotation, d.velocity = ref.position, ref.rotation, ref.velocity
            return command
        last = self._last
        step = ref.position - last.position
        turn = ref.velocity[3:] * dt
        position = last.position + step * min(1.0, lim.max_step / max(length, 1e-300))
        turn = turn * min(1.0, lim.max_rotation_step / max(angle, 1e-300))
        rotation = pin.exp3(turn) @ last.rotation
        self._report(t, STEP_LIMIT, f"step {length:.3g} m, {angle:.3g} rad")
        return self._emit(position, rotation, STEP_LIMIT)

    def _emit(self, position: np.ndarray, rotation: np.ndarray, status: Status) -> Command:
        """A command the guard made, with the velocity and acceleration of Eqs. (9)-(10).

        The inner controller is rebased onto it, so that its recursion (and its next
        difference) continue from what was really commanded.
        """
        velocity, acceleration = self._differences(position, rotation)
        self._last = CartesianReference(position, rotation, velocity, acceleration)
        self.controller.rebase(position, rotation, velocity)
        base = self._last_command
        if base is None:  # a fault before the inner controller's first command
            return Command(
                "approach",
                self.controller.damping,
                np.ones(6),
                position,
                cartesian=self._last,
                status=status,
            )
        return base._replace(cartesian=self._last, status=status)

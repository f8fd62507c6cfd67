"""The supervisor of section 4: approach → (compliance →) force, with bumpless switches.

Modes (section 4.1 and 4.2 of the paper):

* ``approach``: trajectory tracking, S = I, the desired position follows the approach.
* ``compliance`` (CMFFC only): from the first contact, S = I and the desired position still
  follows the approach, so the compliance model absorbs the shock, until the contact force
  exceeds ``switch_ratio`` (80 %) of the desired force.
* ``force``: S = 0 on the force axes, and the desired position becomes the balanced
  position (`cmffc.world.surfaces.Plane.balanced_position()`). HCC enters it at contact.

A switch to force mode is bumpless: over a transition time T the selection weights S move
from 1 to 0 along a quintic smoothstep, and the desired position moves from the approach's
current position, velocity and acceleration to rest at the balanced position along a
quintic (matching position, velocity and acceleration at both ends). The position command
and its finite-difference velocity and acceleration thus stay continuous. By default T is
chosen so that the approach speed is shed over the remaining gap without overshooting
the balanced position (T = 2·gap/speed, for which the quintic is monotone), clipped to
[``min_switch_time``, ``max_switch_time``]; a fixed ``switch_time`` may be given instead,
and ``switch_time = 0`` is the paper's instantaneous switch.

In compliance mode the model's offset X ≈ −F/Kd grows with the force. The paper's switch
keeps it and moves x_d from the approach to the balanced position; the two do not move
together, and at large Fd the force drops at the switch (measured on the "Contact on any
object" page). With ``transfer`` the switch takes X over on the force axes: x_d starts
from the command itself (x_d + X, with its rate), X restarts from 0, and S on the force
axes goes to 0 at once: the model's input changes from F to Kf(F − Fd), which changes the
rate of X, not X, so the command stays continuous. (Blending S as well would rebuild the
offset towards −F/Kd while S is still near 1.)

With ``target = "rest"`` (the adaptive policy, which does not know the object) the
desired position does not go to a balanced position computed from an object model: it
comes to rest from the approach's motion over ``min_switch_time`` (or ``switch_time``, or
what ``stop_time`` chooses from the first contact force), at x + v·T/2 (the shortest
smooth stop), and the force loop alone (Kd = 0 in force mode) finds the force (coming
back to where the contact was detected pulls the tool off a stiff object).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import pairwise
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from cmffc.control.paths import LinePath, Path, SurfaceJob, _stroke, tool_rotation
from cmffc.control.references import Approach414
from cmffc.control.types import Mode
from cmffc.exceptions import ConfigError
from cmffc.model.kernels import active as compiled_kernel
from cmffc.model.spatial import CartesianReference, axis_rotation, cross3, minimal_rotation
from cmffc.world.surfaces import Sphere, Surface

__all__ = ["JobSupervisor", "Phase", "Supervisor"]

_EYE3 = np.eye(3)
_EYE3.setflags(write=False)

APPROACH: Mode = "approach"
COMPLIANCE: Mode = "compliance"
FORCE: Mode = "force"


class Phase(NamedTuple):
    """The supervisor's output at one sample.

    Attributes:
        mode: ``"approach"``, ``"compliance"`` or ``"force"``.
        selection: S per Cartesian axis, in [0, 1] (1 compliance, 0 force), (6,).
        desired: the desired pose with velocity and acceleration.
    """

    mode: Mode
    selection: np.ndarray
    desired: CartesianReference


def _smoothstep(r: float) -> float:
    """Quintic smoothstep 10r³-15r⁴+6r⁵, clipped to [0, 1]."""
    if r >= 1.0:
        return 1.0
    if r <= 0.0:
        return 0.0
    return r**3 * (10.0 - 15.0 * r + 6.0 * r**2)


class Supervisor:
    """Chooses the mode, the selection matrix S and the desired pose each sample.

    Args:
        approach: the reference motion until the force mode.
        plane: the object, a `Plane` or
            `Sphere` (its normal and stiffness give the balanced
            position; a path follows its surface).
        desired_force: magnitude of the desired contact force [N], > 0 (the paper: 1).
        force_axes: Cartesian axes put under force control (the paper: x only, ``(0,)``).
        compliance_phase: pass through the compliance mode (CMFFC) or go straight to force
            control at contact (HCC, section 4.1).
        contact_threshold: contact-force magnitude [N] that counts as contact, > 0.
        switch_ratio: fraction of the desired force that ends the compliance mode (0.8).
        switch_time: fixed duration of the switch [s], ≥ 0; None chooses it (see above).
        min_switch_time: shortest chosen switch [s], > 0.
        max_switch_time: longest chosen switch [s], ≥ ``min_switch_time``.
        target: where the desired position goes in force mode: ``"balanced"`` (the
            paper's balanced position, from ``plane``'s stiffness) or ``"rest"`` (it
            comes to rest from the approach's motion; ``plane`` gives only the normal).
        transfer: at the switch, take the compliance model's offset on the force axes into
            the desired motion (the switch starts from the command), so that the model's
            X starts from zero in force mode: bumpless at any Fd (see the module doc).
        path: a stroke along the surface, started ``path.dwell`` after the switch ends.
        task_rotation: the task frame's axes in the base frame (columns), 3×3; the force
            axes and S are then task axes. None: the base axes.
        tilt: the tool's lean from the normal during the path [rad], |tilt| < π/2: a
            rotation about the tool point and the axis across the first stroke
            (normal × direction), reached smoothly over the path's dwell (> 0) and
            carried along the surface with the normal.
        stop_time: with ``target = "rest"`` and no fixed ``switch_time``: the stop's
            duration [s] from the contact force at the switch [N] and the approach's
            inward speed then [m/s] (the adaptive policy's
            `stop_time()`); None:
            ``min_switch_time``.
    """

    def __init__(
        self,
        approach: Approach414,
        plane: Surface,
        desired_force: float,
        *,
        force_axes: tuple[int, ...] = (0,),
        compliance_phase: bool = True,
        contact_threshold: float = 0.05,
        switch_ratio: float = 0.8,
        switch_time: float | None = None,
        min_switch_time: float = 0.02,
        max_switch_time: float = 0.5,
        target: str = "balanced",
        transfer: bool = False,
        path: Path | None = None,
        task_rotation: np.ndarray | None = None,
        tilt: float = 0.0,
        stop_time: Callable[[float, float], float] | None = None,
    ) -> None:
        if not (np.isfinite(desired_force) and desired_force > 0):
            raise ConfigError(f"desired_force = {desired_force!r} N; it must be finite and > 0")
        if not (np.isfinite(contact_threshold) and 0 < contact_threshold < desired_force):
            raise ConfigError(
                f"contact_threshold = {contact_threshold!r} N; it must be > 0 and below the "
                f"desired force {desired_force} N"
            )
        if not (0.0 < switch_ratio <= 1.0):
            raise ConfigError(f"switch_ratio = {switch_ratio!r}; it must be in (0, 1]")
        if switch_time is not None and not (np.isfinite(switch_time) and switch_time >= 0):
            raise ConfigError(f"switch_time = {switch_time!r} s; it must be finite and >= 0")
        if not (np.isfinite(min_switch_time) and 0 < min_switch_time <= max_switch_time):
            raise ConfigError(
                f"min_switch_time = {min_switch_time!r} s, max_switch_time = "
                f"{max_switch_time!r} s; they must satisfy 0 < min <= max"
            )
        if target not in ("balanced", "rest"):
            raise ConfigError(f"target = {target!r}; it must be 'balanced' or 'rest'")
        if not force_axes or any(a not in range(6) for a in force_axes):
            raise ConfigError(f"force_axes = {force_axes!r}; give axes among 0..5")
        self.approach = approach
        self.plane = plane
        self.desired_force = float(desired_force)
        self._desired_force0 = self.desired_force
        self.force_axes = tuple(force_axes)
        self.compliance_phase = compliance_phase
        self.contact_threshold = float(contact_threshold)
        self.switch_ratio = float(switch_ratio)
        self.switch_time = switch_time
        self.min_switch_time = float(min_switch_time)
        self.max_switch_time = float(max_switch_time)
        self.target = target
        self.transfer = transfer
        self.path = None if path is None else path.on_plane(plane.normal)
        if not (math.isfinite(tilt) and abs(tilt) < 0.5 * math.pi):
            raise ConfigError(f"tilt = {tilt!r} rad; it must be finite and below pi/2 in size")
        if tilt != 0.0 and (self.path is None or not self.path.dwell > 0.0):
            raise ConfigError("a tilt needs a path with a dwell > 0 (the tool leans over it)")
        self.tilt = float(tilt)
        self.stop_time = stop_time
        #: the axis the tool leans about (base frame, at the rest point), or None
        self._lean_axis = None if self.path is None else np.cross(plane.normal, self.path.direction)
        self.task_rotation = None if task_rotation is None else np.asarray(task_rotation, float)
        self._task0 = self.task_rotation
        #: desired wrench on the tool (force; moment) [N; N·m], base frame: Fd along the
        #: plane normal
        self.desired_wrench = np.zeros(6)
        self.desired_wrench[:3] = self.desired_force * plane.normal
        self._force_mask = np.zeros(6, dtype=bool)
        self._force_mask[list(self.force_axes)] = True
        self.reset()

    def reset(self) -> None:
        """Start again in the approach mode (and the task frame and desired wrench too)."""
        self.task_rotation = self._task0
        self.desired_force = self._desired_force0  # a runtime target may have changed it
        self.desired_wrench[:3] = self.desired_force * self.plane.normal
        self.mode: Mode = APPROACH
        #: the normal the contact is detected and the switch is made along (unit, (3,))
        self.contact_normal = self.plane.normal
        self.contact_time: float | None = None
        self.switch_start: float | None = None
        self.transition_time = 0.0
        self._from: CartesianReference | None = None
        self._balanced = np.zeros(3)
        self._settled: Phase | None = None
        #: when the path's stroke starts [s] (set when the switch ends)
        self.path_start = math.inf
        self._target: np.ndarray | None = None
        self._target_turns = False  # a position target: the orientation turns with the normal
        #: the translation axes whose compliance offset the switch took over (3,), or None:
        #: the controller sets its X to zero there
        self.transferred: np.ndarray | None = None

    @property
    def normal(self) -> np.ndarray:
        """The outward normal the force is held along now (base frame, unit), (3,).

        It is the object's normal at the first contact, turned along a path or under a
        runtime target on a curved part.
        """
        w = self.desired_wrench.tolist()  # (the whole: a slice costs more than three more)
        f = self.desired_force
        return np.array((w[0] / f, w[1] / f, w[2] / f))  # as numpy divides, with fewer calls

    def start_reference(self, t: float) -> CartesianReference:
        """The desired pose a controller starts from at ``t`` [s] (after `reset`)."""
        return self.approach(t)

    @property
    def segment(self) -> int:
        """The index of the path's segment being worked: 0 from the contact on, −1 before."""
        return -1 if self.mode == APPROACH else 0

    def contact_force(self, wrench: np.ndarray) -> float:
        """Measured contact-force magnitude along the contact normal [N]."""
        fx, fy, fz = wrench[:3].tolist()
        nx, ny, nz = self.contact_normal.tolist()
        force: float = fx * nx + fy * ny + fz * nz  # plain floats: less than half the cost
        return force

    def update(
        self,
        t: float,
        wrench: np.ndarray,
        offset: np.ndarray | None = None,
        offset_rate: np.ndarray | None = None,
    ) -> Phase:
        """Advance the mode with the measured wrench on the tool at time ``t`` [s].

        ``offset`` [m] and ``offset_rate`` [m/s] are the compliance model's translation
        X = x − x_d and its rate (3,), given by a controller that lets the supervisor take
        them over at the switch (``transfer``); see `transferred`.
        """
        mode = self.mode
        if mode == FORCE:  # the force mode ends only at a reset: no contact force needed
            return self._phase(t)
        force = self.contact_force(wrench)
        if mode == APPROACH and force > self.contact_threshold:
            self.contact_time = t
            self.mode = COMPLIANCE
            if not self.compliance_phase:
                self._enter_force(t, offset, offset_rate, force)
        elif mode == COMPLIANCE and force > self.switch_ratio * self.desired_force:
            self._enter_force(t, offset, offset_rate, force)
        return self._phase(t)

    def _enter_force(
        self,
        t: float,
        offset: np.ndarray | None,
        offset_rate: np.ndarray | None,
        force: float,
    ) -> None:
        self.mode = FORCE
        self.switch_start = t
        ref = self.approach(t)
        if self.transfer and offset is not None:
            # the switch starts from the command, not from the approach: the compliance
            # offset on the force axes becomes part of the desired motion
            mask = self._force_mask[:3]
            velocity = ref.velocity.copy()
            rate = np.zeros(3) if offset_rate is None else offset_rate
            velocity[:3] += self.on_force_axes(rate)
            ref = CartesianReference(
                ref.position + self.on_force_axes(offset), ref.rotation, velocity, ref.acceleration
            )
            self.transferred = mask.copy()
        self._from = ref
        if self.target == "rest":
            if self.switch_time is not None:
                self.transition_time = self.switch_time
            elif self.stop_time is not None:
                approach_speed = -float(self.contact_normal @ ref.velocity[:3])
                self.transition_time = self._checked_stop(self.stop_time(force, approach_speed))
            else:
                self.transition_time = self.min_switch_time
            self._balanced = ref.position + ref.velocity[:3] * (0.5 * self.transition_time)
            return
        self._balanced = self.plane.balanced_position(ref.position, self.desired_force)
        if self.switch_time is not None:
            self.transition_time = self.switch_time
            return
        inward = -self.contact_normal
        gap = float(inward @ (self._balanced - ref.position))
        speed = float(inward @ ref.velocity[:3])
        wanted = 2.0 * gap / speed if gap > 0.0 and speed > 0.0 else 0.0
        self.transition_time = float(np.clip(wanted, self.min_switch_time, self.max_switch_time))

    @staticmethod
    def _checked_stop(duration: float) -> float:
        if not (math.isfinite(duration) and duration > 0.0):
            raise ConfigError(f"stop_time gave {duration!r} s; a stop lasts a finite time > 0")
        return float(duration)

    def on_force_axes(self, vector: np.ndarray) -> np.ndarray:
        """The part of a base-frame translation (3,) along the force axes (task or base)."""
        mask = self._force_mask[:3]
        r = self.task_rotation
        if r is None:
            return np.where(mask, vector, 0.0)
        out: np.ndarray = r @ np.where(mask, r.T @ vector, 0.0)
        return out

    def _phase(self, t: float) -> Phase:
        if self._settled is not None:
            return self._along_path(t, self._settled)
        selection = np.ones(6)
        start = self._from
        if start is None or self.switch_start is None:  # not in force mode yet
            return Phase(self.mode, selection, self.approach(t))
        duration = self.transition_time
        r = (t - self.switch_start) / duration if duration > 0.0 else 1.0
        # with the offset taken over the command is continuous already: S goes to 0 at once
        # (blending it would rebuild the offset, X -> -F/Kd, while S is still near 1)
        selection[self._force_mask] = 0.0 if self.transferred is not None else 1.0 - _smoothstep(r)
        position, velocity, acceleration = _quintic_to_rest(
            start.position, start.velocity[:3], start.acceleration[:3], self._balanced, duration, r
        )
        vel = np.zeros(6)
        acc = np.zeros(6)
        vel[:3], acc[:3] = velocity, acceleration
        phase = Phase(FORCE, selection, CartesianReference(position, start.rotation, vel, acc))
        if r >= 1.0:  # the switch is over: from now on the phase is constant (or a stroke)
            self._settled = phase
            if self.path is not None:  # no path: path_start stays infinite
                self.path_start = t + self.path.dwell
            return self._along_path(t, phase)
        return phase

    def set_target(
        self,
        pose: np.ndarray | None = None,
        wrench: np.ndarray | None = None,
        position: np.ndarray | None = None,
        force: float | None = None,
    ) -> None:
        """A runtime target from outside (an external planner, user code, a stream).

        Args:
            pose: the tool's target pose, 4×4, base frame [m]. Once the force mode has
                settled, the desired position follows its part along the surface (the
                normal stays force-controlled) and the desired orientation its rotation.
                Before that, the approach governs and the target waits. On a curved
                part the task frame and the desired wrench turn with the normal under
                the target, as along a path.
            position: the target position alone (3,) [m], base frame, instead of ``pose``:
                the tool keeps its orientation to the surface (turned with the normal).
            force: the desired force along the current normal [N], instead of ``wrench``.
            wrench: the desired wrench on the tool [N; N·m], (6,), base frame: only a force
                along the current normal is allowed (its size is the new Fd, > the
                contact threshold); a tangential force or a moment is refused.

        Raises:
            ConfigError: a pose that is not a finite rigid transform, a position off the
                object (off a height field's grid), both a pose and a position, or a wrench
                that is not a force along the normal.
        """
        if pose is not None and position is not None:
            raise ConfigError("set_target: give a pose or a position, not both")
        if force is not None:
            if wrench is not None:
                raise ConfigError("set_target: give a wrench or a force, not both")
            wrench = np.zeros(6)
            wrench[:3] = float(force) * self.desired_wrench[:3] / self.desired_force
        if wrench is not None:
            w = np.asarray(wrench, dtype=float)
            if w.shape != (6,) or not np.all(np.isfinite(w)):
                raise ConfigError(f"target wrench = {wrench!r}; give 6 finite numbers [N; N m]")
            n = self.desired_wrench[:3] / self.desired_force
            force = float(w[:3] @ n)
            off = float(np.linalg.norm(w[:3] - force * n)) + float(np.linalg.norm(w[3:]))
            if off > 1e-6 * max(1.0, abs(force)):
                raise ConfigError(
                    f"target wrench {np.round(w, 4).tolist()}: only a force along "
                    f"the normal {np.round(n, 4).tolist()} is controlled; drop "
                    "its tangential force and moment"
                )
            if not force > self.contact_threshold:
                raise ConfigError(
                    f"target force {force:g} N along the normal; it must exceed the contact "
                    f"threshold {self.contact_threshold:g} N"
                )
            self.desired_force = force
            self.desired_wrench[:3] = force * n
        if pose is not None:
            p = np.asarray(pose, dtype=float)
            rotation = p[:3, :3] if p.shape == (4, 4) else np.zeros((3, 3))
            if (
                p.shape != (4, 4)
                or not np.all(np.isfinite(p))
                or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
            ):
                raise ConfigError("target pose: give a finite 4x4 rigid transform [m]")
            self._check_on_object(p[:3, 3])
            self._target, self._target_turns = p.copy(), False
        if position is not None:
            x = np.asarray(position, dtype=float)
            if x.shape != (3,) or not np.all(np.isfinite(x)):
                raise ConfigError(f"target position = {position!r}; give 3 finite numbers [m]")
            self._check_on_object(x)
            self._target = np.eye(4)
            self._target[:3, 3] = x
            self._target_turns = True

    def _check_on_object(self, position: np.ndarray) -> None:
        if not math.isfinite(self.plane.penetration(position)):
            raise ConfigError(
                f"target position {np.round(position, 4).tolist()} m is off the "
                "object (outside the height field's grid)"
            )

    def _along_path(self, t: float, rest: Phase) -> Phase:
        """The settled phase, moved along the path on the surface once its dwell is over.

        On a curved surface the rotation that carries the rest point's normal along the
        path turns the desired orientation, the task frame and the desired wrench with it.
        A runtime target (`set_target()`) takes the place of the path.
        """
        if self._target is not None:
            d = rest.desired
            target = self._target[:3, 3]
            normal = self.plane.surface_normal(target)
            # the point under (or over) the target at the rest point's depth: along the
            # surface only, the normal stays under force control
            sink = self.plane.penetration(d.position) - self.plane.penetration(target)
            position = target - sink * normal
            turn = minimal_rotation(self.plane.normal, normal)
            if self._task0 is not None:
                self.task_rotation = turn @ self._task0
            self.desired_wrench[:3] = self.desired_force * normal
            rotation = turn @ d.rotation if self._target_turns else self._target[:3, :3].copy()
            return Phase(
                FORCE,
                rest.selection,
                CartesianReference(position, rotation, np.zeros(6), np.zeros(6)),
            )
        if self.path is None:
            return rest
        if t <= self.path_start:
            if self.tilt == 0.0:
                return rest
            d = rest.desired
            return Phase(
                FORCE,
                rest.selection,
                CartesianReference(
                    d.position, self._lean(t) @ d.rotation, d.velocity, d.acceleration
                ),
            )
        d = rest.desired
        sphere = self.plane if type(self.plane) is Sphere else None  # not a subclass's along
        if sphere is not None and compiled_kernel("along_sphere") is not None:
            return self._along_sphere(t, rest, sphere)
        shift, velocity, acceleration = self.path(t - self.path_start)
        distance = math.sqrt(float(shift @ shift))  # as np.linalg.norm computes it, cheaper
        if distance > 0.0:  # the displacement, mapped onto the surface from the rest point
            position, turn = self.plane.along(d.position, shift / distance, distance)
        else:
            position, turn = d.position.copy(), np.eye(3)
        base = self._lean(t) @ d.rotation if self.tilt != 0.0 else d.rotation
        kernel = compiled_kernel("carried")
        if kernel is not None:  # the same arithmetic as below, in one compiled call
            task0 = _EYE3 if self._task0 is None else self._task0
            empty = np.empty
            task, force, vel, acc, rotation = (
                empty((3, 3)), empty(3), empty(6), empty(6), empty((3, 3))
            )  # fmt: skip
            kernel(turn, task0, self.plane.normal, self.desired_force, velocity, acceleration,
                   base, task, force, vel, acc, rotation)  # fmt: skip
            if self._task0 is not None:
                self.task_rotation = task
            self.desired_wrench[:3] = force
            return Phase(FORCE, rest.selection, CartesianReference(position, rotation, vel, acc))
        if self._task0 is not None:
            self.task_rotation = turn @ self._task0
        self.desired_wrench[:3] = self.desired_force * (turn @ self.plane.normal)
        vel, acc = np.zeros(6), np.zeros(6)
        vel[:3], acc[:3] = turn @ velocity, turn @ acceleration  # along the surface
        rotation = turn @ base
        return Phase(FORCE, rest.selection, CartesianReference(position, rotation, vel, acc))

    def _along_sphere(self, t: float, rest: Phase, sphere: Sphere) -> Phase:
        """`_along_path` on a sphere in one compiled call: Sphere.along and the carrying.

        A straight stroke (`LinePath`) has its profile made in the same call.
        """
        path, d = self.path, rest.desired
        assert path is not None
        base = self._lean(t) @ d.rotation if self.tilt != 0.0 else d.rotation
        task0 = _EYE3 if self._task0 is None else self._task0
        empty = np.empty
        position, task, rotation = empty(3), empty((3, 3)), empty((3, 3))
        vel, acc = empty(6), empty(6)
        # the desired force goes straight into the first three of desired_wrench
        if type(path) is LinePath:
            line = compiled_kernel("line_on_sphere")
            assert line is not None  # the backend of along_sphere
            line(
                t - self.path_start, path.length, path.speed, path.ramp_time, path.direction,
                d.position, sphere.center, task0, sphere.normal, self.desired_force, base,
                position, task, self.desired_wrench, vel, acc, rotation,
            )  # fmt: skip
        else:
            shift, velocity, acceleration = path(t - self.path_start)
            fused = compiled_kernel("along_sphere")
            assert fused is not None
            fused(
                d.position, sphere.center, shift, task0, sphere.normal, self.desired_force,
                velocity, acceleration, base, position, task, self.desired_wrench, vel, acc,
                rotation,
            )  # fmt: skip
        if self._task0 is not None:
            self.task_rotation = task
        return Phase(FORCE, rest.selection, CartesianReference(position, rotation, vel, acc))

    def _lean(self, t: float) -> np.ndarray:
        """The tilt's rotation at ``t`` [s]: smoothly from none to ``tilt`` over the dwell."""
        assert self.path is not None
        assert self._lean_axis is not None
        dwell = self.path.dwell
        r = min(max((t - (self.path_start - dwell)) / dwell, 0.0), 1.0)
        return axis_rotation(self._lean_axis, self.tilt * _smoothstep(r))


def _quintic_to_rest(
    x0: np.ndarray, v0: np.ndarray, a0: np.ndarray, x1: np.ndarray, duration: float, r: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic from (x0, v0, a0) to rest at x1 over ``duration`` [s], at phase r in [0, 1]."""
    if r >= 1.0 or duration <= 0.0:
        return x1.copy(), np.zeros(3), np.zeros(3)
    T = duration
    h, vt, at = x1 - x0, v0 * T, a0 * T * T
    c3 = 10.0 * h - 6.0 * vt - 1.5 * at
    c4 = -15.0 * h + 8.0 * vt + 1.5 * at
    c5 = 6.0 * h - 3.0 * vt - 0.5 * at
    position = x0 + r * (vt + r * (0.5 * at + r * (c3 + r * (c4 + r * c5))))
    velocity = (vt + r * (at + r * (3.0 * c3 + r * (4.0 * c4 + r * 5.0 * c5)))) / T
    acceleration = (at + r * (6.0 * c3 + r * (12.0 * c4 + r * 20.0 * c5))) / (T * T)
    return position, velocity, acceleration


class _AirMove:
    """A move in the air through waypoints, each leg rest to rest, the tool turning on the way."""

    def __init__(
        self,
        points: list[np.ndarray],
        rotation_from: np.ndarray,
        rotation_to: np.ndarray,
        speed: float,
        ramp: float,
        start: float,
    ) -> None:
        self.points = [np.asarray(p, dtype=float) for p in points]
        self.rotation_from, self.rotation_to = rotation_from, rotation_to
        self.turn = np.asarray(pin.log3(rotation_from.T @ rotation_to), dtype=float)
        self.start = start
        self.legs: list[tuple[float, float, float]] = []  # (length, speed, duration)
        self._pairs: list[tuple[np.ndarray, np.ndarray]] = []
        for a, b in pairwise(self.points):
            length = float(np.linalg.norm(b - a))
            if length <= 1e-12:
                continue
            v = min(speed, length / ramp)
            self.legs.append((length, v, length / v + ramp))
            self._pairs.append((a, b))
        moving = sum(d for _, _, d in self.legs)
        # a pure turn still takes time: the larger angle at 1 rad/s over a ramp at least
        self.duration = max(
            moving, ramp + float(np.linalg.norm(self.turn)) if np.any(self.turn) else 0.0
        )
        self.ramp = ramp
        self.end = start + self.duration

    def __call__(self, t: float) -> CartesianReference:
        tau = t - self.start
        position, velocity, acceleration = self.points[-1].copy(), np.zeros(3), np.zeros(3)
        for (length, speed, duration), (a, b) in zip(self.legs, self._pairs, strict=True):
            if tau <= duration:
                s, sd, sdd = _stroke(length, speed, self.ramp, tau)
                d = (b - a) / length
                position, velocity, acceleration = a + s * d, sd * d, sdd * d
                break
            tau -= duration
        r = min(max((t - self.start) / self.duration, 0.0), 1.0) if self.duration > 0 else 1.0
        w = _smoothstep(r)
        rotation = self.rotation_from @ pin.exp3(self.turn * w)
        vel, acc = np.zeros(6), np.zeros(6)
        vel[:3], acc[:3] = velocity, acceleration
        return CartesianReference(position, rotation, vel, acc)


class JobSupervisor(Supervisor):
    """The supervisor of a planned job: segments on the part, air moves between them.

    For each segment of ``job`` (`cmffc.control.paths.SurfaceJob`) in turn: a move in the
    air to ``clearance`` above the segment's first waypoint along its normal, with the
    tool turned along that normal; the approach from there along the normal, at the
    scenario's approach speed (so every contact obeys the same first-contact rules); the
    compliance → force switch of `Supervisor`; the dwell; the strokes along the waypoints,
    the desired position at the rest depth under them, the tool, the task frame and the
    desired wrench turning with the normal. Then the tool lifts ``clearance`` off along
    the normal (the lift starts from the command: the compliance offset on the force axes
    is taken over, as at the switch), and the next segment begins. An air move whose
    straight line would pass within half the clearance of the part goes up, across and
    down instead. After the last segment the tool stays on the part, at its last point.

    `segment` is the segment being worked (from its contact until its lift), −1 in the
    air; `windows` holds each segment's (index, strokes' start, strokes' end) [s] and
    `contacts` each contact's (index, time) [s].

    Args:
        approach: the first approach; its start pose is where the job starts, and its
            speed and ramp time are those of every approach.
        plane: the part.
        desired_force: Fd [N], > 0.
        job: the segments and their timing.
        **options: as for `Supervisor` (not ``path`` nor ``tilt``: the job has them).
    """

    def __init__(
        self,
        approach: Approach414,
        plane: Surface,
        desired_force: float,
        job: SurfaceJob,
        **options: object,
    ) -> None:
        if "path" in options or "tilt" in options:
            raise ConfigError("JobSupervisor: the job carries the path and its tilt")
        self.job = job
        self._first = approach
        self.plane = plane
        self._plans = self._air_plans()
        super().__init__(approach, plane, desired_force, **options)  # type: ignore[arg-type]

    # -- planning the moves in the air ----------------------------------------------------

    def _tool_for(self, normal: np.ndarray) -> np.ndarray:
        """The tool's orientation along ``normal``: the start's, turned the least way."""
        return tool_rotation(self._first.rotation, normal)

    def _clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight line from ``a`` to ``b`` keeps half the clearance off the part."""
        margin = 0.5 * self.job.clearance
        for r in np.linspace(0.0, 1.0, 25):
            depth = self.plane.penetration(a + r * (b - a))
            if math.isfinite(depth) and depth > -margin:
                return False
        return True

    def _via(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """``a``, any points over the part, and ``b``: up, across and down if need be."""
        if self._clear(a, b):
            return [a, b]
        up = -self._first.direction
        for k in range(1, 200):
            rise = k * self.job.clearance
            a2, b2 = a + rise * up, b + rise * up
            if self._clear(a, a2) and self._clear(a2, b2) and self._clear(b2, b):
                return [a, a2, b2, b]
        raise ConfigError(
            "an air move between two segments finds no way clear of the part within "
            f"{200 * self.job.clearance:g} m above it"
        )

    def _air_plans(self) -> list[list[np.ndarray]]:
        """Each segment's way in through the air: from the start, or from the last lift."""
        c = self.job.clearance
        plans = []
        for k, seg in enumerate(self.job.segments):
            above = seg.points[0] + c * seg.normals[0]
            if k == 0:
                start = self._first.start
                plans.append(
                    self._via(start, above) if np.linalg.norm(above - start) > 1e-6 else [start]
                )
            else:
                prev = self.job.segments[k - 1]
                lifted = prev.points[-1] + c * prev.normals[-1]
                plans.append(self._via(lifted, above))
        return plans

    def estimated_duration(self, settle: float = 0.3) -> float:
        """The job's duration [s] before it runs: air moves, approaches, dwells, strokes.

        Each approach is counted to the clearance at the approach's speed, and each
        contact's switch to force mode as ``settle`` [s].
        """
        total = 0.0
        rotation = self._first.rotation
        position = self._first.start
        for k, seg in enumerate(self.job.segments):
            target = self._tool_for(seg.normals[0])
            way = self._plans[k]
            if k > 0:
                prev = self.job.segments[k - 1]
                way = [prev.points[-1] - self._sink * prev.normals[-1], *way]
            air = _AirMove(
                [position, *way[1:]] if len(way) > 1 else [position],
                rotation,
                target,
                self.job.air_speed,
                self._first.ramp_time,
                0.0,
            )
            approach = Approach414(
                np.eye(4), [0.0, 0.0, 1.0], self._first.speed, self._first.ramp_time
            )
            total += air.duration + approach.time_to_travel(self.job.clearance) + settle
            total += self.job.dwell + self.job.duration(k)
            rotation, position = target, seg.points[-1]
        return total

    # -- the state machine ----------------------------------------------------------------

    def reset(self) -> None:
        """Start again: the first air move, or the first approach."""
        super().reset()
        self.segment_index = 0
        self.windows: list[tuple[int, float, float]] = []
        self.contacts: list[tuple[int, float]] = []
        self._worked = -1
        self._follow = (math.inf, math.inf)
        self._sink = 0.0
        self._clear_transfer = False
        self._air: _AirMove | None = None
        self._last_ref: CartesianReference | None = None
        self._begin_segment(0, 0.0, self._first.start, self._first.rotation, self._plans[0])

    @property
    def segment(self) -> int:
        """The segment being worked (from its contact until its lift), −1 in the air."""
        return self._worked

    def start_reference(self, t: float) -> CartesianReference:
        """The desired pose at the start: the first air move's, or the first approach's."""
        return self._air(t) if self._air is not None else self.approach(t)

    def _begin_segment(
        self, k: int, t: float, position: np.ndarray, rotation: np.ndarray, points: list[np.ndarray]
    ) -> None:
        seg = self.job.segments[k]
        n0 = seg.normals[0]
        self.segment_index = k
        self.contact_normal = n0
        self.desired_wrench[:3] = self.desired_force * n0
        if self._task0 is not None:
            self.task_rotation = minimal_rotation(self.plane.normal, n0) @ self._task0
        self.mode = APPROACH
        self.switch_start, self._from, self._settled = None, None, None
        self.path_start = math.inf
        self._follow = (math.inf, math.inf)
        target = self._tool_for(n0)
        air = _AirMove(
            [position, *points[1:]] if len(points) > 1 else [position],
            rotation,
            target,
            self.job.air_speed,
            self._first.ramp_time,
            t,
        )
        self._air = air if air.duration > 0.0 else None
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = (target, air.points[-1]) if self._air else (rotation, position)
        self.approach = Approach414(
            pose, -n0, self._first.speed, self._first.ramp_time, start_time=air.end
        )

    def update(
        self,
        t: float,
        wrench: np.ndarray,
        offset: np.ndarray | None = None,
        offset_rate: np.ndarray | None = None,
    ) -> Phase:
        """Advance the job with the measured wrench at ``t`` [s] (see `Supervisor.update()`)."""
        if self._clear_transfer:
            self.transferred, self._clear_transfer = None, False
        if self._air is not None:
            if t < self._air.end:
                return self._remember(Phase(APPROACH, np.ones(6), self._air(t)))
            self._air = None
        last = self.segment_index == len(self.job.segments) - 1
        if self._settled is not None and t >= self._follow[1] and not last:
            return self._remember(self._lift(t, offset))
        before = self.mode
        phase = super().update(t, wrench, offset, offset_rate)
        if before == APPROACH and self.mode != APPROACH:
            self._worked = self.segment_index
            self.contacts.append((self.segment_index, t))
        return self._remember(phase)

    def _remember(self, phase: Phase) -> Phase:
        self._last_ref = phase.desired
        return phase

    def _lift(self, t: float, offset: np.ndarray | None) -> Phase:
        """End the segment in hand: lift off from the command, and plan the way to the next."""
        assert self._last_ref is not None
        k = self.segment_index
        seg = self.job.segments[k]
        ref = self._last_ref
        start = ref.position.copy()
        if offset is not None and self.transferred is not None:
            start = start + self.on_force_axes(offset)  # the command: X is taken over
            self._clear_transfer = True
        else:
            self.transferred = None
        self._worked = -1
        lifted = seg.points[-1] + self.job.clearance * seg.normals[-1]
        way = (
            [start, *self._plans[k + 1]]
            if np.linalg.norm(lifted - start) > 1e-9
            else self._plans[k + 1]
        )
        self._begin_segment(k + 1, t, start, ref.rotation, way)
        assert self._air is not None
        return Phase(APPROACH, np.ones(6), self._air(t))

    def _along_path(self, t: float, rest: Phase) -> Phase:
        """The settled phase, then the segment's strokes once its dwell is over."""
        k = self.segment_index
        seg = self.job.segments[k]
        if not math.isfinite(self._follow[0]):  # the switch has just ended
            begin = t + self.job.dwell
            end = begin + self.job.duration(k)
            self._follow = (begin, end)
            self.path_start = begin
            self.windows.append((k, begin, end))
            self._sink = float((seg.points[0] - rest.desired.position) @ seg.normals[0])
        if self._target is not None:
            return super()._along_path(t, rest)
        tau = t - self._follow[0]
        if tau <= 0.0:
            return rest
        point, normal, tangent, sd, sdd, lean = self.job.at(k, tau)
        turn = minimal_rotation(seg.normals[0], normal)
        rotation = turn @ rest.desired.rotation
        if lean != 0.0:
            rotation = axis_rotation(_unit(cross3(normal, tangent)), lean) @ rotation
        if self._task0 is not None:
            self.task_rotation = minimal_rotation(self.plane.normal, normal) @ self._task0
        self.desired_wrench[:3] = self.desired_force * normal
        self.contact_normal = normal
        vel, acc = np.zeros(6), np.zeros(6)
        vel[:3], acc[:3] = sd * tangent, sdd * tangent
        position = point - self._sink * normal
        return Phase(FORCE, rest.selection, CartesianReference(position, rotation, vel, acc))


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    out: np.ndarray = v / n if n > 1e-12 else np.array([0.0, 1.0, 0.0])
    return out

"""The controller contract: what passes between sensor, controller, servo and plant.

A controller is any object with ``reset(sample)``, ``step(sample) -> Command`` and
``diagnostics() -> Diagnostics`` (`Controller`). The simulator, the RSI client and
user code drive every controller through exactly these three calls; none of them probes
a controller's attributes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Protocol

import numpy as np

from cmffc.exceptions import SensorFault
from cmffc.model.spatial import CartesianReference, JointReference

__all__ = [
    "Command",
    "Controller",
    "Diagnostics",
    "JointReference",
    "Mode",
    "Output",
    "Sample",
    "Status",
    "TargetTaking",
    "checked_force",
    "reading",
    "wrench_problem",
]

#: The supervisor's modes (section 4 of the paper).
Mode = Literal["approach", "compliance", "force"]
#: What a safety guard did with a command; ``""`` when nothing.
Status = Literal["", "sensor-fault", "force-limit", "first-impact", "step-limit", "bad-command"]
#: The kind of command a controller emits.
Output = Literal["cartesian", "joint", "torque"]


class Sample(NamedTuple):
    """What a controller reads at one sampling instant.

    Attributes:
        t: time [s].
        q: measured joint angles [rad], (n,).
        qd: measured joint velocities [rad/s], (n,).
        wrench: measured wrench acting on the tool (force [N]; moment [N·m]), base frame;
            None when the sensor gave no reading for this sample.
    """

    t: float
    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray | None


class Command(NamedTuple):
    """What a controller outputs at one sample; exactly one of the three commands is set.

    Attributes:
        mode: the supervisor's mode: ``"approach"``, ``"compliance"`` or ``"force"``.
        damping: desired damping in use per Cartesian axis [N·s/m; N·m·s/rad], (6,).
        selection: the selection weights S in use per axis (1 compliance, 0 force), (6,).
        desired_position: the supervisor's desired tool position x_d [m], base frame, (3,).
        cartesian: a Cartesian position command for a Cartesian servo (Eq. 6 → Eq. 8).
        joint: a joint position command for a joint servo (Eq. 7 → computed torque).
        torque: joint torques [N·m] for a torque-controlled robot (Eq. 11/16).
        status: ``""`` for a normal command, else what a safety guard did (see
            `cmffc.control.safety`).
        desired_force: the desired contact-force magnitude in use [N] (NaN if none).
        object_stiffness_estimate: an adaptive policy's estimate of Km [N/m] (NaN if none).
        object_damping_estimate: its estimate of Bm [N·s/m] (NaN if none).
        segment: the index of the path's segment being worked (from its contact until
            the tool lifts off), −1 in the air.
    """

    mode: Mode
    damping: np.ndarray
    selection: np.ndarray
    desired_position: np.ndarray
    cartesian: CartesianReference | None = None
    joint: JointReference | None = None
    torque: np.ndarray | None = None
    status: Status = ""
    desired_force: float = math.nan
    object_stiffness_estimate: float = math.nan
    object_damping_estimate: float = math.nan
    segment: int = -1


@dataclass(frozen=True)
class Diagnostics:
    """What a controller counted during a run (read after it, not per sample).

    Attributes:
        damping_floored: samples in which the critical damping was below its floor and
            raised to it (`cmffc.control.damping.CriticalDamping`).
        sensor_faults: samples with a missing or non-finite force reading that the
            controller itself rode through (HCC brakes; a guard counts its own below).
        safety_counts: events of a safety guard by kind (``"sensor-fault"``, ...).
        safety_events: the first events of a guard as (time [s], kind, detail).
    """

    damping_floored: int = 0
    sensor_faults: int = 0
    safety_counts: Mapping[str, int] = field(default_factory=dict)
    safety_events: tuple[tuple[float, str, str], ...] = ()


class Controller(Protocol):
    """What the simulator, the RSI client or a user's loop needs of a controller.

    Attributes:
        output: the kind of command `step()` returns.
    """

    output: Output

    def reset(self, sample: Sample) -> None:
        """Prepare for a run starting at ``sample``."""

    def step(self, sample: Sample) -> Command:
        """Return the command for ``sample``."""
        ...

    def diagnostics(self) -> Diagnostics:
        """What the controller counted since `reset()`."""
        ...


class TargetTaking(Protocol):
    """A controller that takes runtime targets: a planner's pose, position and force.

    See `cmffc.control.supervisor.Supervisor.set_target()` for what each means.
    """

    def set_target(
        self,
        pose: np.ndarray | None = None,
        wrench: np.ndarray | None = None,
        position: np.ndarray | None = None,
        force: float | None = None,
    ) -> None:
        """Aim at this target from the next sample on."""


def wrench_problem(wrench: np.ndarray | None, max_force: float = math.inf) -> str:
    """What is wrong with a force reading: ``""`` if nothing, else a short description.

    A reading is faulty when it is missing (None), not six values, not finite, or its
    force magnitude exceeds ``max_force`` [N] (what the sensor can plausibly read).
    The one check shared by every controller and by the safety guard.
    """
    return checked_force(wrench, max_force)[0]


def checked_force(wrench: np.ndarray | None, max_force: float = math.inf) -> tuple[str, float]:
    """`wrench_problem()` and the reading's force magnitude |f| [N] (NaN if it has none).

    The safety guard reads both at every sample: one pass over the six values.
    """
    if wrench is None:
        return "no force reading", math.nan
    if wrench.shape != (6,):
        return f"force reading of shape {wrench.shape}", math.nan
    # plain floats: a NaN or an overflow shows up in the sums, without numpy warnings
    fx, fy, fz, mx, my, mz = wrench.tolist()
    force2 = fx * fx + fy * fy + fz * fz
    if not math.isfinite(force2 + mx * mx + my * my + mz * mz):
        return "non-finite force reading", math.nan
    force = math.sqrt(force2)
    if force2 > max_force * max_force:
        return f"force reading {force:.3g} N above {max_force:g} N", force
    return "", force


def reading(sample: Sample, who: str) -> np.ndarray:
    """The sample's wrench; a `SensorFault` if `wrench_problem()` finds one.

    Controllers that cannot hold a safe command themselves call this; wrap them in a
    `cmffc.control.safety.Guard` to ride through sensor faults instead.
    """
    wrench = sample.wrench
    # the hot path: a sum of plain floats is finite only if every element is
    if wrench is not None and wrench.shape == (6,) and math.isfinite(sum(wrench.tolist())):
        return wrench
    problem = wrench_problem(wrench)
    if problem or wrench is None:
        raise SensorFault(
            f"{who} got {problem} at t = {sample.t:.3f} s; wrap it in "
            "cmffc.control.safety.Guard to hold instead"
        )
    return wrench

"""The small typed values that pass between sensor, controller, servo and plant."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cmffc.exceptions import SensorFault
from cmffc.trajectory import CartesianReference

__all__ = ["Command", "JointReference", "Sample", "reading"]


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


class JointReference(NamedTuple):
    """A joint-space reference: angles [rad], velocities [rad/s], accelerations [rad/s²]."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Command(NamedTuple):
    """What a controller outputs at one sample; exactly one of the first three is set.

    Attributes:
        cartesian: a Cartesian position command for a Cartesian servo (Eq. 6 → Eq. 8).
        joint: a joint position command for a joint servo (Eq. 7 → computed torque).
        torque: joint torques [N·m] for a torque-controlled robot (Eq. 11/16).
        mode: the supervisor's mode: ``"approach"``, ``"compliance"`` or ``"force"``.
        damping: desired damping in use per Cartesian axis [N·s/m; N·m·s/rad], (6,).
        selection: the selection weights S in use per axis (1 compliance, 0 force), (6,).
        desired_position: the supervisor's desired tool position x_d [m], (3,).
        status: ``""`` for a normal command, else what a safety guard did (see
            :mod:`cmffc.control.safety`): ``"sensor-fault"``, ``"force-limit"``,
            ``"step-limit"`` or ``"bad-command"``.
    """

    mode: str
    damping: np.ndarray
    selection: np.ndarray
    desired_position: np.ndarray
    cartesian: CartesianReference | None = None
    joint: JointReference | None = None
    torque: np.ndarray | None = None
    status: str = ""


def reading(sample: Sample, who: str) -> np.ndarray:
    """The sample's wrench; a :class:`SensorFault` if it is missing or not finite.

    Controllers that cannot hold a safe command themselves call this; wrap them in a
    :class:`cmffc.control.safety.Guard` to ride through sensor faults instead.
    """
    wrench = sample.wrench
    # the sum of plain floats is NaN or infinite if any element is (and cheap)
    if wrench is None or not math.isfinite(sum(wrench.tolist())):
        raise SensorFault(
            f"{who} got {'no force reading' if wrench is None else 'a non-finite force reading'}"
            f" at t = {sample.t:.3f} s; wrap it in cmffc.control.safety.Guard to hold instead"
        )
    return wrench

"""Simulation results: preallocated logs with frame-named fields, CSV output, figures.

Every Cartesian quantity is in the **base frame**; six-vectors are ordered
(x, y, z, rx, ry, rz). The contact force is the one scalar that is not a base axis: it is
the magnitude of the object's force along the object's outward normal.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cmffc.control.types import Command, Diagnostics, Sample

if TYPE_CHECKING:
    from cmffc.analysis.metrics import Summary

__all__ = ["AXES", "SimulationResult"]

#: Names of the six Cartesian axes of the base frame, as used in column names and labels.
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(repr=False)
class SimulationResult:
    """The log of one closed-loop run, one row per controller sample.

    Attributes:
        name: the scenario or case name.
        t: sample times [s], (samples,).
        contact_force: magnitude of the object's force on the tool along the object's
            outward normal [N], ≥ 0, (samples,).
        normal: the object's outward normal (base frame, unit), (3,): the axis of
            ``contact_force``.
        damping: desired damping in use per base axis [N·s/m; N·m·s/rad], (samples, 6)
            (per task axis when the model ran in a task frame: ``meta["frame"] == "task"``).
        selection: the selection weights S per base (or task) axis (1 compliance … 0
            force), (samples, 6).
        mode: the supervisor's mode per sample.
        command_position: commanded tool point [m], (samples, 3); NaN for a torque or a
            joint command.
        command_velocity: its velocity, Eq. (9) (linear [m/s]; angular [rad/s]),
            (samples, 6); NaN where ``command_position`` is.
        command_acceleration: its acceleration, Eq. (10) [m/s²; rad/s²], (samples, 6).
        desired_position: the supervisor's desired tool point x_d [m], (samples, 3).
        desired_force_trace: the desired contact force in use per sample [N].
        object_stiffness_estimate: an adaptive policy's estimate of Km per sample [N/m]
            (NaN without one, or before its first update).
        object_damping_estimate: its estimate of Bm per sample [N·s/m].
        position: actual tool point [m], (samples, 3).
        q: joint angles [rad], (samples, n).
        status: what a safety guard did per sample (empty when nothing).
        segment: the index of the path's segment being worked per sample (from its
            contact until the tool lifts off; a single stroke is segment 0), −1 in the air.
        diagnostics: what the controller counted (floored damping, safety events).
        meta: free-form information a caller adds (parameters of a study, ...).
    """

    name: str
    t: np.ndarray
    contact_force: np.ndarray
    normal: np.ndarray
    damping: np.ndarray
    selection: np.ndarray
    mode: np.ndarray
    command_position: np.ndarray
    command_velocity: np.ndarray
    command_acceleration: np.ndarray
    desired_position: np.ndarray
    desired_force_trace: np.ndarray
    object_stiffness_estimate: np.ndarray
    object_damping_estimate: np.ndarray
    position: np.ndarray
    q: np.ndarray
    status: np.ndarray
    segment: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def allocate(cls, name: str, samples: int, n: int, normal: np.ndarray) -> SimulationResult:
        """An empty log for ``samples`` samples of an ``n``-joint arm (no growth per step)."""

        def nan(*shape: int) -> np.ndarray:
            return np.full((samples, *shape), np.nan)

        return cls(
            name=name,
            t=nan(),
            contact_force=nan(),
            normal=np.asarray(normal, dtype=float),
            damping=nan(6),
            selection=nan(6),
            mode=np.full(samples, "", dtype="<U10"),
            segment=np.full(samples, -1, dtype=int),
            command_position=nan(3),
            command_velocity=nan(6),
            command_acceleration=nan(6),
            desired_position=nan(3),
            desired_force_trace=nan(),
            object_stiffness_estimate=nan(),
            object_damping_estimate=nan(),
            position=nan(3),
            q=nan(n),
            status=np.full(samples, "", dtype="<U12"),
        )

    def record(
        self,
        k: int,
        sample: Sample,
        command: Command,
        pose: np.ndarray,
        contact_force: float | None = None,
    ) -> None:
        """Store sample ``k``: the measurement, the command and the tool pose.

        ``contact_force`` [N] is the force along the local normal if the object is curved;
        by default the wrench's component along `normal`.
        """
        self.t[k] = sample.t
        wrench = sample.wrench
        if contact_force is not None:
            self.contact_force[k] = contact_force
        else:
            self.contact_force[k] = (
                float(wrench[:3] @ self.normal) if wrench is not None else np.nan
            )
        self.damping[k] = command.damping
        self.selection[k] = command.selection
        self.mode[k] = command.mode
        self.segment[k] = command.segment
        ref = command.cartesian
        if ref is not None:
            self.command_position[k] = ref.position
            self.command_velocity[k] = ref.velocity
            self.command_acceleration[k] = ref.acceleration
        self.desired_position[k] = command.desired_position
        self.desired_force_trace[k] = command.desired_force
        self.object_stiffness_estimate[k] = command.object_stiffness_estimate
        self.object_damping_estimate[k] = command.object_damping_estimate
        self.position[k] = pose[:3, 3]
        self.q[k] = sample.q
        self.status[k] = command.status

    def head(self, samples: int) -> SimulationResult:
        """The log of the first ``samples`` samples (a run that ended early)."""
        cut = {
            f.name: getattr(self, f.name)[:samples]
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray) and f.name != "normal"
        }
        return replace(self, **cut)

    # ---------------------------------------------------------------- derived values
    @property
    def desired_force(self) -> float:
        """The desired contact force [N] (the last one in use; NaN if none was)."""
        finite = self.desired_force_trace[np.isfinite(self.desired_force_trace)]
        return float(finite[-1]) if finite.size else math.nan

    @property
    def force_axes(self) -> tuple[int, ...]:
        """Base axes that were under force control (S < 1) at some sample.

        If the run never left the compliance modes, the base axis nearest the object's
        normal.
        """
        axes = tuple(int(i) for i in np.flatnonzero(np.nanmin(self.selection, axis=0) < 1.0))
        return axes or (int(np.argmax(np.abs(self.normal))),)

    @property
    def dt(self) -> float:
        """Controller sampling time [s] (NaN for fewer than two samples)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else math.nan

    # ---------------------------------------------------------------- old names
    @property
    def force_x(self) -> np.ndarray:
        """Alias of `contact_force` (the paper's object has its normal along -x)."""
        return self.contact_force

    @property
    def damping_x(self) -> np.ndarray:
        """Alias of ``damping[:, 0]``: the damping along **base x**, whatever the force axis."""
        return self.damping[:, 0]

    @property
    def selection_x(self) -> np.ndarray:
        """Alias of ``selection[:, 0]`` (base x)."""
        return self.selection[:, 0]

    @property
    def x_command(self) -> np.ndarray:
        """Alias of ``command_position[:, 0]`` (base x) [m]."""
        return self.command_position[:, 0]

    @property
    def x_desired(self) -> np.ndarray:
        """Alias of ``desired_position[:, 0]`` (base x) [m]."""
        return self.desired_position[:, 0]

    # ---------------------------------------------------------------- output
    def __repr__(self) -> str:
        n = self.t.size
        if n == 0:
            return f"SimulationResult({self.name!r}, 0 samples)"
        force = self.contact_force
        return (
            f"SimulationResult({self.name!r}, {n} samples, t = {self.t[0]:g}..{self.t[-1]:g} s, "
            f"desired force {self.desired_force:g} N, peak {np.nanmax(force):.4g} N, "
            f"final {force[-1]:.4g} N)"
        )

    def summary(self) -> Summary:
        """The metrics of `cmffc.analysis.metrics.summarise()`."""
        from cmffc.analysis.metrics import summarise

        return summarise(self)

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns by name (base-frame axes named x, y, z, rx, ry, rz)."""
        cols: dict[str, np.ndarray] = {
            "t": self.t,
            "contact_force": self.contact_force,
            "desired_force": self.desired_force_trace,
            "mode": self.mode,
            "segment": self.segment
            if self.segment.size == self.t.size
            else np.full(self.t.size, -1),
            "status": self.status,
        }
        for i, axis in enumerate(AXES):
            cols[f"damping_{axis}"] = self.damping[:, i]
        for i, axis in enumerate(AXES):
            cols[f"selection_{axis}"] = self.selection[:, i]
        for prefix, values in (
            ("command", self.command_position),
            ("desired", self.desired_position),
            ("actual", self.position),
        ):
            for i, axis in enumerate(AXES[:3]):
                cols[f"{prefix}_{axis}"] = values[:, i]
        return cols

    def to_csv(self, path: str | Path) -> Path:
        """Write the log as CSV with a header row; written to a temporary name, then renamed.

        The file gets the ordinary permissions of a new file (the process's umask).
        """
        path = Path(path)
        cols = self.columns()
        names = list(cols)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with tmp.open("w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(names)
                for i in range(len(self.t)):
                    writer.writerow([_cell(cols[c][i]) for c in names])
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    def plot(self, fig: Any = None) -> Any:
        """Contact force (with a zoom on the contact transient) and damping, one time axis.

        Returns the matplotlib figure (see `cmffc.analysis.plotting.plot_result()`).
        """
        from cmffc.analysis.plotting import plot_result

        return plot_result(self, fig=fig)


def _cell(value: Any) -> str:
    if isinstance(value, str | np.str_):
        return str(value)
    return repr(float(value))

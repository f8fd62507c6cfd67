"""Simulation results: preallocated logs, CSV output, and the metrics of the paper's figures."""

from __future__ import annotations

import csv
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cmffc.control.types import Command, Sample

if TYPE_CHECKING:
    from cmffc.environment import Plane

__all__ = ["SimulationResult"]

CSV_COLUMNS = (
    "t", "force_x", "damping_x", "mode", "selection_x", "x_command", "x_desired", "x_actual",
    "y_actual", "z_actual", "status",
)  # fmt: skip


@dataclass
class SimulationResult:
    """The log of one closed-loop run, one row per controller sample.

    Attributes:
        name: the scenario or case name.
        t: sample times [s].
        force_x: contact-force magnitude along the object's normal [N], ≥ 0 (for the
            paper's object, the magnitude of the x force).
        damping_x: desired damping in x in use [N·s/m].
        mode: the supervisor's mode per sample.
        selection_x: S in x (1 compliance … 0 force).
        x_command: commanded tool x [m] (NaN for a torque controller).
        x_desired: the supervisor's desired x [m].
        position: actual tool point [m], (samples, 3).
        q: joint angles [rad], (samples, n).
        status: what a safety guard did per sample (empty when nothing).
        meta: free-form information about the run (parameters, counters).
    """

    name: str
    t: np.ndarray
    force_x: np.ndarray
    damping_x: np.ndarray
    mode: np.ndarray
    selection_x: np.ndarray
    x_command: np.ndarray
    x_desired: np.ndarray
    position: np.ndarray
    q: np.ndarray
    status: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def allocate(cls, name: str, samples: int, n: int) -> SimulationResult:
        """An empty log for ``samples`` samples of an ``n``-joint arm (no growth per step)."""
        nan = np.full(samples, np.nan)
        return cls(
            name=name,
            t=nan.copy(),
            force_x=nan.copy(),
            damping_x=nan.copy(),
            mode=np.full(samples, "", dtype="<U10"),
            selection_x=nan.copy(),
            x_command=nan.copy(),
            x_desired=nan.copy(),
            position=np.full((samples, 3), np.nan),
            q=np.full((samples, n), np.nan),
            status=np.full(samples, "", dtype="<U12"),
        )

    def record(
        self, k: int, sample: Sample, command: Command, pose: np.ndarray, plane: Plane
    ) -> None:
        """Store sample ``k``: the measurement, the command and the tool pose."""
        self.t[k] = sample.t
        wrench = sample.wrench
        self.force_x[k] = float(wrench[:3] @ plane.normal) if wrench is not None else np.nan
        self.damping_x[k] = command.damping[0]
        self.mode[k] = command.mode
        self.selection_x[k] = command.selection[0]
        if command.cartesian is not None:
            self.x_command[k] = command.cartesian.position[0]
        self.x_desired[k] = command.desired_position[0]
        self.position[k] = pose[:3, 3]
        self.q[k] = sample.q
        self.status[k] = command.status

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns by name."""
        return {
            "t": self.t,
            "force_x": self.force_x,
            "damping_x": self.damping_x,
            "mode": self.mode,
            "selection_x": self.selection_x,
            "x_command": self.x_command,
            "x_desired": self.x_desired,
            "x_actual": self.position[:, 0],
            "y_actual": self.position[:, 1],
            "z_actual": self.position[:, 2],
            "status": self.status,
        }

    def to_csv(self, path: str | Path) -> Path:
        """Write the log as CSV with a header row; written to a temporary name, then renamed."""
        path = Path(path)
        cols = self.columns()
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(CSV_COLUMNS)
                for i in range(len(self.t)):
                    writer.writerow([_cell(cols[c][i]) for c in CSV_COLUMNS])
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def plot(self, ax: Any = None) -> Any:
        """Plot the contact force against time (see :mod:`cmffc.plotting`)."""
        from cmffc.plotting import plot_force

        return plot_force(self, ax=ax)


def _cell(value: Any) -> str:
    if isinstance(value, str | np.str_):
        return str(value)
    return repr(float(value))

"""Metrics of a force response: what the paper's figures show, as numbers."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from cmffc.control.paths import Path
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.sim.results import SimulationResult
from cmffc.world.surfaces import Surface

__all__ = [
    "PathSummary",
    "SegmentSummary",
    "Summary",
    "summarise",
    "summarise_job",
    "summarise_path",
]


@dataclass(frozen=True)
class Summary:
    """Numbers that characterise one contact-force response.

    Attributes:
        contact_time: first sample with contact force > 0 [s] (NaN if never).
        peak_force: largest contact force [N].
        overshoot_percent: (peak − Fd)/Fd·100, ≥ 0.
        settling_time: time after contact until the force stays within ±2 % of Fd [s]
            (NaN if it never settles).
        contact_losses: times the force drops to zero after the first contact, within a
            segment being worked (a planned job's lifts between segments are not losses).
        steady_state_error: mean force over the last 0.5 s minus Fd [N].
        late_peak_to_peak: peak-to-peak force over the last 2 s [N] ("slack oscillation").
        oscillations: sign changes of (F − Fd) after contact, halved (≈ oscillation count).
        damping_min: smallest desired damping along the (first) force axis while in
            contact [N·s/m].
        damping_max: largest desired damping along that axis while in contact [N·s/m].
    """

    contact_time: float
    peak_force: float
    overshoot_percent: float
    settling_time: float
    contact_losses: int
    steady_state_error: float
    late_peak_to_peak: float
    oscillations: float
    damping_min: float
    damping_max: float

    def as_dict(self) -> dict[str, Any]:
        """The metrics by name."""
        return asdict(self)


def summarise(result: SimulationResult, desired_force: float | None = None) -> Summary:
    """Metrics of ``result``'s contact force against the desired force [N].

    Args:
        result: a run.
        desired_force: the force to judge against [N]; by default the run's own
            `desired_force`.

    Raises:
        ConfigError: no desired force is given and the run has none.
    """
    if desired_force is None:
        desired_force = result.desired_force
    if not (math.isfinite(desired_force) and desired_force > 0):
        raise ConfigError(
            f"desired_force = {desired_force!r} N; give a finite force > 0 (the run has none)"
        )
    t, f = result.t, result.contact_force
    touching = np.flatnonzero(f > 0.0)
    if touching.size == 0:
        nan = float("nan")
        return Summary(nan, 0.0, 0.0, nan, 0, float(-desired_force), 0.0, 0.0, nan, nan)
    first = int(touching[0])
    after = f[first:]
    in_contact = after > 0.0
    drops = in_contact[:-1] & ~in_contact[1:]
    segment = result.segment
    if segment.size == t.size and np.any(segment >= 0):
        # a job lifts off between its segments on purpose: only a drop within a segment
        # being worked is a loss
        worked = segment[first:]
        drops &= (worked[:-1] >= 0) & (worked[1:] == worked[:-1])
    losses = int(np.sum(drops))
    outside = np.flatnonzero(np.abs(after - desired_force) > 0.02 * desired_force)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == after.size - 1:
        settling = float("nan")
    else:
        settling = float(t[first + outside[-1] + 1] - t[first])
    peak = float(f.max())
    error = after - desired_force
    crossings = int(np.sum(np.signbit(error[:-1]) != np.signbit(error[1:])))
    contact_modes = result.mode != "approach"
    along = result.damping[:, result.force_axes[0]]
    damping = along[contact_modes] if np.any(contact_modes) else along
    return Summary(
        contact_time=float(t[first]),
        peak_force=peak,
        overshoot_percent=max(0.0, (peak - desired_force) / desired_force * 100.0),
        settling_time=settling,
        contact_losses=losses,
        steady_state_error=float(np.mean(f[t >= t[-1] - 0.5]) - desired_force),
        late_peak_to_peak=float(np.ptp(f[t >= t[-1] - 2.0])),
        oscillations=crossings / 2.0,
        damping_min=float(np.min(damping)),
        damping_max=float(np.max(damping)),
    )


@dataclass(frozen=True)
class PathSummary:
    """How well a stroke along the surface went (samples of the stroke, dwell excluded).

    Attributes:
        force_rms_error: RMS of (contact force − Fd) along the normal [N].
        force_max_error: largest |contact force − Fd| [N].
        contact_losses: times the force fell to zero during the stroke.
        path_error_rms: RMS of the tool point's distance from the desired path point,
            in the surface's local tangent plane [m].
        tool_angle_error_max_deg: largest angle between the tool's z axis and the
            direction into the surface at the tool point (the local normal) [deg]; with
            a ``path.tilt``, the largest difference between that angle and the tilt.
        samples: samples in the stroke.
    """

    force_rms_error: float
    force_max_error: float
    contact_losses: int
    path_error_rms: float
    tool_angle_error_max_deg: float
    samples: int

    def as_dict(self) -> dict[str, Any]:
        """The fields as a dict of plain numbers."""
        return asdict(self)


def summarise_path(
    result: SimulationResult,
    path: Path,
    path_start: float,
    surface: Surface,
    robot: Robot,
    tilt_deg: float = 0.0,
) -> PathSummary:
    """The stroke's metrics of a run along ``path``.

    Args:
        result: the run.
        path: the path the desired position followed.
        path_start: when the stroke started [s] (the supervisor's ``path_start``).
        surface: the workpiece (its local normals judge the path error and the tool's
            angle).
        robot: the arm (its tool's z axis at each sample).
        tilt_deg: the path's lead angle [deg]; the tool's angle is judged against it.

    Raises:
        ConfigError: the stroke never started.
    """
    inside = (result.t >= path_start) & (result.t <= path_start + path.duration)
    if not np.any(inside):
        raise ConfigError(
            "summarise_path: the stroke never started (the force mode did not "
            "settle before the run ended; lengthen simulation.duration)"
        )
    return _window_summary(result, inside, surface, robot, tilt_deg)


@dataclass(frozen=True)
class SegmentSummary:
    """How one contact segment of a planned job went.

    Attributes:
        segment: its index.
        contact_time: when the tool touched the part for it [s].
        contact_peak: the largest contact force from that touch until its strokes start
            [N] (the re-contact's impact and switch), to hold against the impact bound.
        path: its strokes' metrics (`PathSummary`; contact losses within its strokes).
        contact_losses: times the force fell to zero from its touch until the lift.
    """

    segment: int
    contact_time: float
    contact_peak: float
    path: PathSummary
    contact_losses: int

    def as_dict(self) -> dict[str, Any]:
        """The fields as a dict of plain numbers (the path's flattened in)."""
        out = {k: v for k, v in asdict(self).items() if k != "path"}
        out.update(self.path.as_dict())
        out["contact_losses"] = self.contact_losses
        return out


def _window_summary(
    result: SimulationResult,
    inside: np.ndarray,
    surface: Surface,
    robot: Robot,
    tilt_deg: float,
) -> PathSummary:
    """The `PathSummary` of the samples ``inside`` (a stroke, or a segment's strokes)."""
    fd = result.desired_force
    force = result.contact_force[inside]
    error = force - fd
    positions = result.position[inside]
    normals = np.array([surface.surface_normal(p) for p in positions])
    offset = positions - result.desired_position[inside]
    tangential = offset - normals * np.sum(offset * normals, axis=1)[:, None]
    axes = np.array([robot.pose(q)[:3, 2] for q in result.q[inside]])
    angles = np.degrees(np.arccos(np.clip(np.sum(axes * -normals, axis=1), -1.0, 1.0)))
    angles = np.abs(angles - abs(tilt_deg))
    touching = force > 0.0
    return PathSummary(
        float(np.sqrt(np.mean(error**2))),
        float(np.max(np.abs(error))),
        int(np.sum(touching[:-1] & ~touching[1:])),
        float(np.sqrt(np.mean(np.sum(tangential**2, axis=1)))),
        float(np.max(angles)),
        int(np.sum(inside)),
    )


def summarise_job(
    result: SimulationResult,
    windows: list[tuple[int, float, float]],
    contacts: list[tuple[int, float]],
    surface: Surface,
    robot: Robot,
    tilt_deg: float = 0.0,
) -> list[SegmentSummary]:
    """Each worked segment's metrics of a planned job's run.

    Args:
        result: the run.
        windows: each segment's (index, strokes' start, strokes' end) [s]
            (`cmffc.control.supervisor.JobSupervisor.windows`).
        contacts: each segment's (index, contact time) [s].
        surface: the part.
        robot: the arm.
        tilt_deg: the lead angle [deg] the tool's angle is judged against.

    Raises:
        ConfigError: no segment's strokes started.
    """
    touched = dict(contacts)
    out = []
    for k, begin, end in windows:
        inside = (result.t >= begin) & (result.t <= end)
        if not np.any(inside):
            continue
        start = touched.get(k, begin)
        impact = (result.t >= start) & (result.t < begin)
        peak = float(np.max(result.contact_force[impact])) if np.any(impact) else math.nan
        worked = result.segment == k
        force = result.contact_force[worked]
        force = force[np.argmax(force > 0.0) :] if np.any(force > 0.0) else force
        touching = force > 0.0
        losses = int(np.sum(touching[:-1] & ~touching[1:]))
        path = _window_summary(result, inside, surface, robot, tilt_deg)
        out.append(SegmentSummary(k, float(start), peak, path, losses))
    if not out:
        raise ConfigError(
            "summarise_job: no segment's strokes started (lengthen simulation.duration)"
        )
    return out

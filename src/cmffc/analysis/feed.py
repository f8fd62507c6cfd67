r"""An even removal: a feed schedule along a planned job, solved as a dwell-time problem.

The tool at waypoint ``j``, pressing the desired force along the normal and moving along
the path at the job's speed ``v₀``, removes at site ``i`` at the rate ``R_ij`` [m/s]
(Preston's law over its contact: `cmffc.analysis.removal`). Each waypoint stands for the
path ``Δs_j`` round it (half of each step to its neighbours), passed in the time
``Δs_j / v_j`` at its feed ``v_j``. The depth is then linear in the waypoints' dwell
factors ``x_j = v₀ / v_j`` (1 at the job's speed):

$$d_i = \sum_j R_{ij} \, \frac{\Delta s_j}{v_0} \, x_j .$$

The schedule minimises, over the worked region's sites weighted by their area, the depth's
relative difference from a target (``target_depth``, or the uniform feed's mean depth so
that the job keeps its removal and about its time), plus ``smoothing`` times the squared
differences of neighbouring factors along each segment (`SMOOTHING`, normalised by their
count), with ``x_j`` within ``[v₀/max_speed, v₀/min_speed]`` (bounded least squares,
`scipy.optimize.lsq_linear`). Where the normal turns by κ [rad/m] along the path, the feed
also stays below 90 % of the guard's rotation speed over κ, so that the guard never has
to limit the command.

The linear model is the cruise's: it leaves out the dwell at each segment's start and the
stops at a stroke's corners (each stroke runs from rest to rest). So the depth of the job
as planned (`job_depth`: its dwells, its ramps and its stops, the tool on the path at the
desired force) is computed at the feeds found, what the model missed is added as a fixed
term, and the problem is solved again (`ITERATIONS` times).

The rate is taken at the job's own speed: with a spindle or an orbit the relative speed is
mostly theirs and hardly changes with the feed. Without either, the relative speed is the
feed itself and the time under the pad goes as 1/feed: the depth does not depend on the
feed at all, and there is nothing to schedule (`even_feed` refuses). Neither model knows
the approach (the spindle runs while the force settles at the first contact) or the
controller's tracking: the simulated job shows them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmffc.analysis.removal import Process, Sites, _Contact
from cmffc.control.paths import SurfaceJob
from cmffc.exceptions import ConfigError

__all__ = ["ITERATIONS", "SMOOTHING", "FeedSchedule", "even_feed", "job_depth"]

#: The weight of the neighbouring feeds' differences against the depth's evenness.
SMOOTHING = 1.0

#: Solves, each with the stops' and dwells' depth at the last one's feeds.
ITERATIONS = 2


@dataclass(frozen=True)
class FeedSchedule:
    """A feed per waypoint, and the depths it is predicted to give.

    Attributes:
        feeds: each segment's feed per waypoint [m/s].
        before: the predicted depth [m] at the region's sites at the job's own speed.
        after: the predicted depth [m] with the schedule.
        area: those sites' areas [m²].
        time_before: the strokes' time at the job's speed [s].
        time_after: their time with the schedule [s].
    """

    feeds: tuple[np.ndarray, ...]
    before: np.ndarray
    after: np.ndarray
    area: np.ndarray
    time_before: float
    time_after: float

    def std_percent(self, depth: np.ndarray) -> float:
        """The area-weighted std/mean [%] of a depth over the region's sites."""
        a = self.area
        mean = float(np.sum(a * depth) / np.sum(a))
        std = float(np.sqrt(np.sum(a * (depth - mean) ** 2) / np.sum(a)))
        return 100.0 * std / mean if mean > 0 else math.nan


def _shares(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each waypoint's share of the path [m] and its unit tangent."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    share = np.zeros(len(points))
    share[:-1] += 0.5 * steps
    share[1:] += 0.5 * steps
    tangent = np.gradient(points, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-15)
    return share, tangent


def job_depth(job: SurfaceJob, kernel: _Contact, force: float, dt: float) -> np.ndarray:
    """The depth [m] at every site of the job as planned: its dwells and its strokes.

    Each segment's dwell at its first waypoint (the tool at rest, the spindle on), then
    its strokes sampled every ``dt`` [s] with their ramps and stops, the tool on the
    path at the force ``force`` [N]. The controller's tracking and the approach are left
    out.
    """
    depth = np.zeros(len(kernel.sites.points))
    for k, seg in enumerate(job.segments):
        near, rate = kernel.rate(seg.points[0], seg.normals[0], np.zeros(3), force)
        depth[near] += rate * job.dwell
        total = job.duration(k)
        for t in np.arange(0.5 * dt, total, dt):
            point, normal, tangent, speed, _, _ = job.at(k, float(t))
            near, rate = kernel.rate(point, normal, speed * tangent, force)
            depth[near] += rate * dt
    return depth


def _influence(
    job: SurfaceJob, kernel: _Contact, where: np.ndarray, force: float
) -> tuple[Any, list[np.ndarray]]:
    """The depth per dwell factor (sparse, region sites × waypoints) and the shares."""
    from scipy.sparse import csc_matrix

    rows, cols, values, shares = [], [], [], []
    j = 0
    for seg in job.segments:
        share, tangent = _shares(seg.points)
        shares.append(share)
        for p, n, ds, t in zip(seg.points, seg.normals, share, tangent, strict=True):
            near, rate = kernel.rate(p, n, job.speed * t, force)
            inside = where[near] >= 0
            rows.append(where[near[inside]])
            cols.append(np.full(int(np.count_nonzero(inside)), j))
            values.append(rate[inside] * ds / job.speed)
            j += 1
    shape = (int(np.max(where)) + 1, j)
    matrix = csc_matrix(
        (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))), shape=shape
    )
    return matrix, shares


def _smoothness(shares: list[np.ndarray], smoothing: float) -> Any:
    """The differences of neighbouring factors within each segment, weighted (sparse)."""
    from scipy.sparse import coo_matrix

    rows, cols, values, start, r = [], [], [], 0, 0
    for share in shares:
        for j in range(start, start + len(share) - 1):
            rows += [r, r]
            cols += [j, j + 1]
            values += [-1.0, 1.0]
            r += 1
        start += len(share)
    weight = math.sqrt(smoothing / max(r, 1))
    return coo_matrix((np.array(values) * weight, (rows, cols)), shape=(r, start)).tocsc()


def even_feed(
    job: SurfaceJob,
    sites: Sites,
    process: Process,
    force: float,
    min_speed: float,
    max_speed: float,
    target: float | None = None,
    smoothing: float = SMOOTHING,
    dt: float = 0.004,
    max_turn_rate: float = math.inf,
) -> FeedSchedule:
    """The feed schedule that evens the removal over the region (see the module doc).

    Args:
        job: the planned job (its speed is v₀; feeds it has are ignored).
        sites: the part's sites; the schedule evens the depth over ``sites.region``.
        process: Preston's law, the pad, the spindle and the orbit.
        force: the desired contact force [N].
        min_speed: the slowest feed allowed [m/s], > 0.
        max_speed: the fastest feed allowed [m/s], > min_speed.
        target: the depth to remove [m], or None: the uniform feed's mean.
        smoothing: the weight of the feed's smoothness, ≥ 0.
        dt: the time step [s] of the job's depth as planned (`job_depth`).
        max_turn_rate: the fastest the tool may turn [rad/s] (the guard's rotation
            limit): where the normal turns by κ [rad/m] along the path, the feed stays
            below 90 % of max_turn_rate/κ.

    Raises:
        ConfigError: no spindle and no orbit (the feed cancels), speeds out of order, or
            a region that the path does not touch.
    """
    from dataclasses import replace

    from scipy.optimize import lsq_linear
    from scipy.sparse import diags, vstack

    speed = job.speed
    if process.spindle_speed == 0.0 and process.orbit_speed == 0.0:
        raise ConfigError(
            "--even-removal needs process.spindle_speed or an orbit: without either the "
            "relative speed is the feed itself, and Preston's depth k_p·p·v·(length/v) does "
            "not depend on the feed"
        )
    if not (0.0 < min_speed <= speed <= max_speed and min_speed < max_speed):
        raise ConfigError(
            f"--min-speed {min_speed:g} and --max-speed {max_speed:g} m/s must bracket "
            f"path.speed = {speed:g} m/s, the first below the second"
        )
    region = np.flatnonzero(sites.region)
    where = np.full(len(sites.points), -1)
    where[region] = np.arange(len(region))
    kernel = _Contact(process, sites)
    plain = replace(job, segments=tuple(replace(s, feeds=None) for s in job.segments))
    a, shares = _influence(plain, kernel, where, force)
    weight = np.sqrt(sites.area[region] / np.sum(sites.area[region]))
    before = job_depth(plain, kernel, force, dt)[region]
    goal = target if target is not None else float(np.sum(weight**2 * before))
    if not goal > 0:
        raise ConfigError("the planned path does not touch the worked region: nothing to even")
    matrix = vstack([diags(weight / goal) @ a, _smoothness(shares, smoothing)]).tocsc()
    fastest = np.minimum(max_speed, 0.9 * max_turn_rate / _bending(plain))
    low = speed / np.maximum(fastest, speed)  # a turn too fast for v₀ keeps v₀ there
    x = np.ones(a.shape[1])
    depth, scheduled = before, plain
    for _ in range(ITERATIONS):
        # what the influence model leaves out (the dwells, the stops), at the current feeds
        rest = depth - a @ x
        rhs = np.concatenate(
            [weight * (goal - rest) / goal, np.zeros(matrix.shape[0] - len(region))]
        )
        x = lsq_linear(matrix, rhs, bounds=(low, speed / min_speed)).x
        scheduled = _with(plain, speed / x, shares)
        depth = job_depth(scheduled, kernel, force, dt)[region]
    return FeedSchedule(
        tuple(np.asarray(s.feeds) for s in scheduled.segments),
        before,
        depth,
        sites.area[region],
        float(sum(plain.duration(k) for k in range(len(plain.segments)))),
        float(sum(scheduled.duration(k) for k in range(len(scheduled.segments)))),
    )


def _bending(job: SurfaceJob) -> np.ndarray:
    """How fast the normal turns along the path at each waypoint [rad/m]."""
    out = []
    for seg in job.segments:
        steps = np.linalg.norm(np.diff(seg.points, axis=0), axis=1)
        turn = np.linalg.norm(np.diff(seg.normals, axis=0), axis=1) / steps
        per = np.zeros(len(seg.points))
        per[:-1] = turn
        per[1:] = np.maximum(per[1:], turn)
        out.append(per)
    return np.maximum(np.concatenate(out), 1e-12)


def _with(job: SurfaceJob, feeds: np.ndarray, shares: list[np.ndarray]) -> SurfaceJob:
    from dataclasses import replace

    out, k = [], 0
    for seg, share in zip(job.segments, shares, strict=True):
        out.append(replace(seg, feeds=feeds[k : k + len(share)]))
        k += len(share)
    return replace(job, segments=tuple(out))

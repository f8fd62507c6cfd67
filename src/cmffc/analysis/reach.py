"""Reach: can the arm put its tool on every waypoint of a planned path, as planned?

For each waypoint the tool's pose is the one the job commands there: the tool point on
the waypoint, the tool's z along the inward normal, turned from the start pose the least
way (`cmffc.control.supervisor.JobSupervisor`). Inverse kinematics (Newton steps of
`cmffc.model.robot.Robot.ik_step`, each waypoint from the last one's solution, as the arm
moves) finds the joint angles; a waypoint is reached when the pose is met to 10 µm and
1e-4 rad within the joint limits. Along the path it reports the smallest manipulability
√det(J Jᵀ) and the smallest joint-limit margin, and every configuration flip: a joint
that turns by more than `FLIP_RAD` between neighbouring waypoints of a segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cmffc.control.paths import SurfaceSegment, tool_rotation
from cmffc.exceptions import SingularityError
from cmffc.model.robot import Robot

__all__ = ["FLIP_RAD", "Flip", "Reach", "reach", "tool_rotation"]

#: A joint turning by more than this [rad] between neighbouring waypoints is a flip.
FLIP_RAD = math.radians(30.0)

_POSITION_TOLERANCE = 1e-5
_ROTATION_TOLERANCE = 1e-4
_NEWTON_STEPS = 30


@dataclass(frozen=True)
class Flip:
    """A configuration flip: a joint jumping between neighbouring waypoints.

    Attributes:
        segment: the segment's index.
        index: the waypoint's index in the segment (the one after the jump).
        joint: the joint (1-based, as robot manuals count).
        jump: how far it turns [rad].
    """

    segment: int
    index: int
    joint: int
    jump: float


@dataclass(frozen=True)
class Reach:
    """The reach study of a path (see the module doc).

    Attributes:
        segment: each waypoint's segment, (N,).
        index: each waypoint's index in its segment, (N,).
        points: the waypoints [m], (N, 3).
        reached: whether each is reached as planned, (N,).
        q: the joint angles [rad] at each (NaN where not reached), (N, n).
        manipulability: √det(J Jᵀ) at each (NaN where not reached), (N,).
        limit_margin: the smallest distance of a joint to its limits [rad], (N,).
        flips: the configuration flips along the path.
    """

    segment: np.ndarray
    index: np.ndarray
    points: np.ndarray
    reached: np.ndarray
    q: np.ndarray
    manipulability: np.ndarray
    limit_margin: np.ndarray
    flips: tuple[Flip, ...]

    @property
    def share(self) -> float:
        """The share of waypoints reached, 0..1."""
        return float(np.mean(self.reached)) if self.reached.size else 0.0

    @property
    def first_unreached(self) -> tuple[int, int, np.ndarray] | None:
        """The first waypoint not reached: (segment, index, point [m]), or None."""
        missed = np.flatnonzero(~self.reached)
        if missed.size == 0:
            return None
        i = int(missed[0])
        return int(self.segment[i]), int(self.index[i]), self.points[i]

    def smallest(self, values: np.ndarray) -> float:
        """The smallest of per-waypoint ``values`` over the reached waypoints (NaN if none)."""
        kept = values[self.reached]
        return float(np.min(kept)) if kept.size else math.nan


def _solve(
    robot: Robot, q: np.ndarray, point: np.ndarray, rotation: np.ndarray
) -> np.ndarray | None:
    """Newton's inverse kinematics from ``q``; None if it does not converge."""
    for _ in range(_NEWTON_STEPS):
        pose = robot.pose(q)
        error = float(np.linalg.norm(point - pose[:3, 3]))
        turn = rotation @ pose[:3, :3].T
        angle = math.acos(min(1.0, max(-1.0, (float(np.trace(turn)) - 1.0) / 2.0)))
        if error < _POSITION_TOLERANCE and angle < _ROTATION_TOLERANCE:
            return q
        try:
            q = robot.ik_step(q, point, rotation)
        except SingularityError:
            return None
        if not np.all(np.isfinite(q)):
            return None
    return None


def reach(
    robot: Robot, q0: np.ndarray, start_rotation: np.ndarray, segments: tuple[SurfaceSegment, ...]
) -> Reach:
    """The reach study of ``segments`` for ``robot`` starting at joint angles ``q0`` [rad].

    Args:
        robot: the arm.
        q0: the start joint angles [rad] (the first waypoint's inverse kinematics starts there).
        start_rotation: the tool's orientation at the start (3×3): each waypoint's is it,
            turned the least way to the inward normal (`tool_rotation`).
        segments: the path's segments.
    """
    lo, hi = robot.lower_limits, robot.upper_limits
    rows: list[tuple[int, int, np.ndarray]] = [
        (k, i, p) for k, seg in enumerate(segments) for i, p in enumerate(seg.points)
    ]
    n = len(rows)
    reached = np.zeros(n, dtype=bool)
    qs = np.full((n, robot.n), np.nan)
    manip = np.full(n, np.nan)
    margin = np.full(n, np.nan)
    flips: list[Flip] = []
    q = np.asarray(q0, dtype=float).copy()
    previous: tuple[int, np.ndarray] | None = None
    for row, (k, i, point) in enumerate(rows):
        normal = segments[k].normals[i]
        solution = _solve(robot, q, point, tool_rotation(start_rotation, normal))
        if solution is None or np.any(solution < lo) or np.any(solution > hi):
            previous = None
            continue
        q = solution
        reached[row] = True
        qs[row] = q
        jac = robot.jacobian(q)
        manip[row] = math.sqrt(max(0.0, float(np.linalg.det(jac @ jac.T))))
        margin[row] = float(np.min(np.minimum(q - lo, hi - q)))
        if previous is not None and previous[0] == k and i > 0:
            jumps = np.abs(q - previous[1])
            for j in np.flatnonzero(jumps > FLIP_RAD):
                flips.append(Flip(k, i, int(j) + 1, float(jumps[j])))
        previous = (k, q.copy())
    return Reach(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]).reshape(-1, 3),
        reached,
        qs,
        manip,
        margin,
        tuple(flips),
    )

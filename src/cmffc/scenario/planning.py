"""A planned job before it runs: its path on the part, the arm's reach, its time.

`plan()` builds what ``cmffc plan`` shows and ``cmffc simulate`` checks: the part, the
path planned on it (`cmffc.control.planning`), the job's segments and timing, and the
reach study (`cmffc.analysis.reach`). `check_reach()` refuses a job with a waypoint the arm
cannot reach as planned, naming the first one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cmffc.analysis.reach import Reach, reach
from cmffc.control.paths import SurfaceJob
from cmffc.control.planning import Plan
from cmffc.control.references import Approach414
from cmffc.control.supervisor import JobSupervisor
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.scenario.objects import job_of, plan_of, workpiece
from cmffc.scenario.schema import Scenario
from cmffc.world.mesh import MeshSurface

__all__ = ["PlannedJob", "check_reach", "plan"]


@dataclass(frozen=True)
class PlannedJob:
    """A scenario's planned job (see the module doc).

    Attributes:
        name: the scenario's name.
        robot: the arm.
        q0: its start joint angles [rad].
        surface: the part.
        plan: the planned path.
        job: its segments and timing.
        reach: the reach study of its waypoints.
        duration: the job's estimated time [s].
    """

    name: str
    robot: Robot
    q0: np.ndarray
    surface: MeshSurface
    plan: Plan
    job: SurfaceJob
    reach: Reach
    duration: float


def plan(scenario: Scenario, folder: Path | None = None) -> PlannedJob:
    """The planned job of ``scenario`` (a ``[path]`` planned on a mesh part).

    Raises:
        ConfigError: the scenario's path is not planned on a mesh part, or what the
            planner refuses.
    """
    from cmffc.scenario.build import robot_of, start_pose

    folder = folder or Path.cwd()
    robot = robot_of(scenario.robot, folder)
    q0 = start_pose(scenario.robot, robot)
    start = robot.pose(q0)
    direction = np.asarray(scenario.object.direction, dtype=float)
    direction = direction / np.linalg.norm(direction)
    surface = workpiece(scenario, start[:3, 3], direction, folder)
    if not isinstance(surface, MeshSurface):
        raise ConfigError(
            f"cmffc plan: object.shape = {scenario.object.shape!r}; a path is planned on a "
            "mesh part (object.shape = 'mesh')"
        )
    planned = plan_of(scenario, surface, folder)
    job = job_of(scenario, surface, folder)
    if planned is None or job is None:
        shape = scenario.path.shape if scenario.path else "none"
        raise ConfigError(
            f"cmffc plan: path.shape = {shape!r} is not planned on a part; use "
            "'mesh-raster', 'mesh-boundary' or 'cl' with object.shape = 'mesh'"
        )
    a = scenario.approach
    supervisor = JobSupervisor(
        Approach414(start, direction, a.speed, a.ramp_time),
        surface,
        scenario.controller.desired_force,
        job,
    )
    study = reach(robot, q0, start[:3, :3], job.segments)
    name = scenario.name or "plan"
    return PlannedJob(
        name, robot, q0, surface, planned, job, study, supervisor.estimated_duration()
    )


def check_reach(study: Reach) -> None:
    """Refuse a job whose waypoints the arm does not all reach as planned.

    Raises:
        ConfigError: naming the first waypoint not reached and how many are not.
    """
    first = study.first_unreached
    if first is None:
        return
    segment, index, point = first
    missed = int(np.sum(~study.reached))
    raise ConfigError(
        f"the arm does not reach waypoint {index} of segment {segment} at "
        f"{np.round(point, 4).tolist()} m with the tool along the normal (inverse "
        f"kinematics within the joint limits); {missed} of {study.reached.size} waypoints "
        "are out of reach: move object.position, or see cmffc plan"
    )

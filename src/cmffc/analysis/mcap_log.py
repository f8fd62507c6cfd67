"""A run as an MCAP log of ROS 2 messages (cmffc[mcap]): rosbag2's store, for foxglove.

The messages are written with the ``mcap`` and ``mcap-ros2-support`` libraries as CDR
with their ``ros2msg`` schemas, so no ROS installation is needed to write them, and
rosbag2, foxglove, PlotJuggler and rerun read them. Times are the run's own [s] from
0, as nanoseconds. The topics (base frame ``base``):

- ``/joint_states``: `sensor_msgs/msg/JointState`, the model's joints by name, their
  angles [rad] (velocity and effort left empty);
- ``/cmffc/contact_wrench``: `geometry_msgs/msg/WrenchStamped`, the contact force along
  the object's local outward normal at the tool point [N] (the log holds its normal
  component; the friction along the surface is not logged);
- ``/cmffc/tool_pose``: `geometry_msgs/msg/PoseStamped`, the tool frame from the joints;
- ``/cmffc/command_pose``: `geometry_msgs/msg/PoseStamped`, the commanded tool point
  with the tool's orientation (the log holds the command's position), while there is one;
- ``/cmffc/status``: `diagnostic_msgs/msg/DiagnosticStatus`, the supervisor's mode and
  what the guard did (level WARN while it acts), with the desired force [N] and the
  desired damping per axis as values.

A simulation (`write_mcap`) and a robot session (`write_trace_mcap`, from its report)
are written alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from cmffc.analysis.recording import Trace
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.sim.results import SimulationResult

__all__ = ["DEFINITIONS", "TOPICS", "write_mcap", "write_trace_mcap"]

_SEPARATOR = "=" * 80

_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"


def _text(main: str, *nested: tuple[str, str]) -> str:
    """A ros2msg schema: the message's own fields, then each type it uses."""
    parts = [main]
    for name, fields in nested:
        parts.append(f"{_SEPARATOR}\nMSG: {name}\n{fields}")
    return "\n".join(parts)


#: The message definitions written into the file (ROS 2 Jazzy's, field for field).
DEFINITIONS: dict[str, str] = {
    "sensor_msgs/msg/JointState": _text(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
    ),
    "geometry_msgs/msg/WrenchStamped": _text(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Wrench", "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    "geometry_msgs/msg/PoseStamped": _text(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        (
            "geometry_msgs/Pose",
            "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
        ),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    "diagnostic_msgs/msg/DiagnosticStatus": _text(
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\n"
        "string message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
        ("diagnostic_msgs/KeyValue", "string key\nstring value\n"),
    ),
}

#: topic -> message type.
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/cmffc/contact_wrench": "geometry_msgs/msg/WrenchStamped",
    "/cmffc/tool_pose": "geometry_msgs/msg/PoseStamped",
    "/cmffc/command_pose": "geometry_msgs/msg/PoseStamped",
    "/cmffc/status": "diagnostic_msgs/msg/DiagnosticStatus",
}


def _writer() -> Any:
    try:
        from mcap_ros2.writer import Writer
    except ImportError as e:
        raise ConfigError(
            "--mcap needs the mcap and mcap-ros2-support packages: pip install 'cmffc[mcap]'"
        ) from e
    return Writer


def _header(t: float) -> dict[str, Any]:
    sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": "base"}


def _pose(t: float, position: np.ndarray, rotation: np.ndarray) -> dict[str, Any]:
    x, y, z, w = pin.Quaternion(rotation).coeffs().tolist()
    return {
        "header": _header(t),
        "pose": {
            "position": dict(zip("xyz", map(float, position), strict=True)),
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        },
    }


def write_mcap(
    result: SimulationResult,
    robot: Robot,
    path: str | Path,
    normal_at: Callable[[np.ndarray], np.ndarray],
) -> Path:
    """Write a simulation's ``result`` as an MCAP file of ROS 2 messages; returns it.

    Args:
        result: the run's log.
        robot: the arm it ran (its joint names and its tool frame).
        path: the file to write (``.mcap``); written to a temporary name, then renamed.
        normal_at: the object's outward normal at a tool point (the surface's
            ``surface_normal``), for the contact wrench's direction.

    Raises:
        ConfigError: the libraries are missing, or the file cannot be written.
    """
    return write_trace_mcap(
        Trace.of(result), robot, path, normal_at, result.command_position, result.status
    )


def write_trace_mcap(
    trace: Trace,
    robot: Robot,
    path: str | Path,
    normal_at: Callable[[np.ndarray], np.ndarray],
    command: np.ndarray | None = None,
    status: np.ndarray | None = None,
) -> Path:
    """Write a trace (a simulation's or a robot session's) as MCAP; as `write_mcap`.

    Args:
        trace: what happened, sample by sample.
        robot: the arm.
        path: the file to write.
        normal_at: the object's outward normal at a tool point.
        command: the commanded tool point per sample [m], (samples, 3), or None.
        status: what the guard did per sample, or None.
    """
    writer_class = _writer()
    out = Path(path)
    if not out.parent.is_dir():
        raise ConfigError(f"--mcap {str(out)!r}: the folder {str(out.parent)!r} does not exist")
    tmp = out.with_name(f".{out.name}.tmp")
    names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    model, data = robot.model, robot.model.createData()
    with tmp.open("wb") as fh:
        writer = writer_class(fh)
        schemas = {
            t: writer.register_msgdef(t, DEFINITIONS[t]) for t in sorted(set(TOPICS.values()))
        }

        def put(topic: str, message: dict[str, Any], stamp: int) -> None:
            writer.write_message(
                topic, schemas[TOPICS[topic]], message, log_time=stamp, publish_time=stamp
            )

        for k in range(len(trace.t)):
            t = float(trace.t[k])
            stamp = round(t * 1e9)
            q = trace.q[k]
            pin.forwardKinematics(model, data, q)
            tool = pin.updateFramePlacement(model, data, robot.tool_frame_id)
            rotation = tool.rotation
            head = _header(t)
            joints = [float(v) for v in q]
            put(
                "/joint_states",
                {"header": head, "name": names, "position": joints, "velocity": [], "effort": []},
                stamp,
            )
            force = float(trace.contact_force[k])
            if math.isfinite(force):
                f = force * np.asarray(normal_at(trace.position[k]), dtype=float)
            else:
                f = np.zeros(3)
            wrench = {
                "force": dict(zip("xyz", map(float, f), strict=True)),
                "torque": {"x": 0.0, "y": 0.0, "z": 0.0},
            }
            put("/cmffc/contact_wrench", {"header": head, "wrench": wrench}, stamp)
            put("/cmffc/tool_pose", _pose(t, tool.translation, rotation), stamp)
            if command is not None and np.all(np.isfinite(command[k])):
                put("/cmffc/command_pose", _pose(t, command[k], rotation), stamp)
            put("/cmffc/status", _status(trace, k, "" if status is None else str(status[k])), stamp)
        writer.finish()
    tmp.replace(out)
    return out


def _status(trace: Trace, k: int, guard: str) -> dict[str, Any]:
    values = [{"key": "guard", "value": guard}]
    if trace.desired_force is not None:
        values.append({"key": "desired_force", "value": repr(float(trace.desired_force[k]))})
    if trace.damping is not None:
        damping = " ".join(repr(float(v)) for v in trace.damping[k])
        values.append({"key": "damping", "value": damping})
    return {
        "level": 1 if guard else 0,
        "name": "cmffc",
        "message": "" if trace.mode is None else str(trace.mode[k]),
        "hardware_id": trace.name,
        "values": values,
    }

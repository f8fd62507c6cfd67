"""The ``cmffc`` command.

User errors (a :class:`~cmffc.exceptions.CmffcError`) print one line on stderr and exit
with status 2; a traceback means a bug in cmffc.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from cmffc import __version__
from cmffc.exceptions import CmffcError, ConfigError
from cmffc.robot import Robot

__all__ = ["main"]


def _load_robot(name: str, tool_frame: str | None, friction: bool) -> Robot:
    if name == "puma560":
        from cmffc.robots import puma560

        return puma560(friction=friction)
    if name.endswith(".urdf"):
        if tool_frame is None:
            raise ConfigError(f"--tool-frame is required with a URDF file ({name})")
        return Robot.from_urdf(name, tool_frame)
    raise ConfigError(f"unknown robot {name!r}; use 'puma560' or a path to a .urdf file")


def _parse_angles(text: str | None, robot: Robot) -> np.ndarray:
    if text is None:
        if robot.name == "PUMA560":
            from cmffc.robots.puma560 import QN

            return np.array(QN)
        middle: np.ndarray = 0.5 * (robot.lower_limits + robot.upper_limits)
        return middle
    try:
        degrees = [float(v) for v in text.split(",")]
    except ValueError as e:
        raise ConfigError(f"--q {text!r}: give {robot.n} comma-separated angles in degrees") from e
    if len(degrees) != robot.n or not np.all(np.isfinite(degrees)):
        raise ConfigError(f"--q {text!r}: give {robot.n} finite comma-separated angles in degrees")
    q: np.ndarray = np.radians(degrees)
    return q


def _cmd_model(args: argparse.Namespace) -> int:
    robot = _load_robot(args.robot, args.tool_frame, args.friction)
    q = _parse_angles(args.q, robot)
    np.set_printoptions(precision=4, suppress=True, linewidth=100)
    print(robot)
    print("joint limits [deg]:")
    for i, (lo, hi) in enumerate(zip(robot.lower_limits, robot.upper_limits, strict=True), 1):
        print(f"  joint {i}: {np.degrees(lo):8.2f} .. {np.degrees(hi):8.2f}")
    print(f"q [deg] = {np.degrees(q)}")
    state = robot.state(q, np.zeros(robot.n))
    print("tool pose in the base frame [m]:")
    print(state.pose)
    print("joint-space inertia M(q) (armature included):")
    print(state.inertia)
    print("gravity torques G(q) [N m]:", state.gravity)
    print("Cartesian inertia Mx = J^-T M J^-1 (linear block kg, angular kg m^2):")
    print(state.cartesian_inertia)
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cmffc",
        description="Compliance model following force control for position-controlled robots.",
    )
    parser.add_argument("--version", action="version", version=f"cmffc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    model = sub.add_parser("model", help="print a robot model and its Cartesian inertia at a pose")
    model.add_argument("robot", help="'puma560' or a path to a URDF file")
    model.add_argument("--tool-frame", help="tool frame of a URDF robot")
    model.add_argument("--q", help="joint angles in degrees, comma-separated (default: qn)")
    model.add_argument("--friction", action="store_true", help="include joint friction")
    model.set_defaults(func=_cmd_model)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``cmffc`` command with ``argv`` (default: ``sys.argv[1:]``); return the status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        status: int = args.func(args)
    except CmffcError as e:
        print(f"cmffc: error: {e}", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())

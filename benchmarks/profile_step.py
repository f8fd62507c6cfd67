"""Where the controller step's time goes: each part's own time per step [µs]; prints a table.

    python benchmarks/profile_step.py [--case cmffc-critical] [--steps 20000] [--kernels auto]

Replays the samples a case's controller saw in force mode (as ``benchmarks/run.py``
does) and times, per step, each part of the step on its own: the time inside a part
minus the time inside the parts it calls (an exclusive time, kept on a stack). Each
timed call costs the timer itself about 0.3 µs, counted apart as "the timers". The
parts are the step's layers: the guard, the controller's own arithmetic, the
supervisor, the damping policy (Eq. 18 and its Cartesian inertia, with M computed
there on first use), the robot's kinematic Pinocchio pass (`Robot.state`: the
placements, the Jacobians and the frames), the inverse of J, the compliance model's
discretisation (Eqs. 19-20) and the differences of Eqs. (9)-(10); with the compiled
kernels (``--kernels numba``, the default where numba is installed) the last two are one
compiled call, timed as such, and so are the inverse of J and the diagonal of Mx. Not a
test.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))
import cmffc.control.cmffc as cmffc_module
import cmffc.model.spatial as spatial_module
import cmffc.model.state as state_module
from cmffc.control.safety import Guard
from cmffc.model import kernels
from run import recorded_samples

_clock = time.perf_counter_ns
own: dict[str, float] = defaultdict(float)
calls: dict[str, int] = defaultdict(int)
_stack: list[list[Any]] = []  # [name, start, time in children]


def timed(name: str, function: Any) -> Any:
    """``function`` with its exclusive time added to ``own[name]``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        _stack.append([name, _clock(), 0])
        try:
            return function(*args, **kwargs)
        finally:
            frame = _stack.pop()
            spent = _clock() - frame[1]
            own[name] += spent - frame[2]
            calls[name] += 1
            if _stack:
                _stack[-1][2] += spent

    return wrapper


def patch(owner: Any, attribute: str, name: str) -> None:
    """Time ``owner.attribute`` (a function, a method or a property) as ``name``."""
    found = owner.__dict__.get(attribute) if isinstance(owner, type) else None
    if isinstance(found, property):
        setattr(owner, attribute, property(timed(name, found.fget)))
    else:
        setattr(owner, attribute, timed(name, getattr(owner, attribute)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="cmffc-critical")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--kernels", default="auto", choices=kernels.BACKENDS)
    args = parser.parse_args()
    backend = kernels.use(args.kernels)
    built, samples = recorded_samples(args.case)
    controller = built.controller
    inner = controller.controller if isinstance(controller, Guard) else controller
    # the parts, outermost first
    step = timed("guard (limits, rebasing)", controller.step)
    patch(inner, "step", "controller's own arithmetic")
    patch(inner.supervisor, "update", "supervisor")
    patch(inner, "_damping", "damping policy (Eq. 18)")
    patch(type(built.robot), "state", "Pinocchio pass (Robot.state)")
    patch(state_module.RobotState, "cartesian_inertia_diagonal", "Cartesian inertia Mx")
    patch(state_module, "checked_inverse", "inverse of J")
    patch(cmffc_module, "compliance_step", "compliance model (Eqs. 19-20)")
    patch(spatial_module.CommandDifferences, "__call__", "differences (Eqs. 9-10)")
    if backend == "numba":
        compiled = kernels._kernels()
        for name, label in (
            ("cartesian_command", "kernel: Eqs. 6, 9, 10 (compiled)"),
            ("jacobian_inverse", "kernel: inverse of J (compiled)"),
            ("inertia_diagonal", "kernel: Mx diagonal (compiled)"),
            ("inverse_and_diagonal", "kernel: J^-1 and diag Mx (compiled)"),
        ):
            compiled[name] = timed(label, compiled[name])
    for s in samples[:200]:
        step(s)
    own.clear()
    calls.clear()
    n = len(samples)
    start = _clock()
    for i in range(args.steps):
        step(samples[i % n])
    total = (_clock() - start) / 1000.0 / args.steps
    timers = sum(calls.values()) / args.steps
    print(f"{args.case}: {args.steps} steps over {n} recorded force-mode samples, {backend}")
    print(f"{'part':40s} {'µs/step':>8s} {'share':>7s}")
    for name, value in sorted(own.items(), key=lambda kv: -kv[1]):
        per = value / 1000.0 / args.steps
        print(f"{name:40s} {per:8.2f} {100 * per / total:6.1f}%")
    print(f"{'(timed calls per step)':40s} {timers:8.1f}")
    print(f"{'the step, as timed':40s} {total:8.2f}")


if __name__ == "__main__":
    main()

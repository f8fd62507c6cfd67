"""The compiled kernels against the numpy code, in the same run: prints a table.

    python benchmarks/kernels.py [--rounds 3] [--steps 20000] [--toolbox] [--against REV]
                                 [--against-kernels python|numba]

Each round measures both backends (``CMFFC_KERNELS=python``, the numpy code, and
``numba``) in fresh processes, in turns, so that both see the same machine; ``--against``
measures a git revision too (a temporary worktree, its ``src`` on ``PYTHONPATH``): the
version before, in the same run (on its numpy code, or with ``--against-kernels numba``
on its kernels). Each process replays the force-mode samples of
``cmffc-critical`` and of ``polish-sphere-ur5`` through the controller and its servo (as
``benchmarks/run.py`` does) and times whole runs: the 5-s ``cmffc-critical``, the
equal-work run (servo and integration at the 10-ms sample) and the 10-s sphere job.
``--toolbox`` also times the equal-work loop on roboticstoolbox-python once, for the
ratio. Prints medians over the rounds. Not a test; CI does not run it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

_MEASURE = """
import json, sys, time, warnings
warnings.simplefilter("ignore")
sys.path.insert(0, {here!r})
import numpy as np
import cmffc
from run import EQUAL_WORK, controller_step, _short
try:
    from cmffc.model import kernels
except ImportError:  # a revision from before the kernels
    out = {{"backend": "python"}}
else:
    out = {{"backend": kernels.backend()}}
    kernels.use(out["backend"])
    if out["backend"] == "numba":
        kernels._kernels()  # the compile or the cache load, outside the timings
for case in ("cmffc-critical", "polish-sphere-ur5"):
    t = controller_step(case, {steps})
    out[case] = [float(np.median(t)), float(np.percentile(t, 99))]
t0 = time.perf_counter()
cmffc.build(cmffc.case("cmffc-critical")).run()
out["critical_run_s"] = time.perf_counter() - t0
out["equal_work_s"] = _short(5.0, EQUAL_WORK)
t0 = time.perf_counter()
cmffc.build(cmffc.case("polish-sphere-ur5")).run()
out["sphere_run_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--toolbox", action="store_true", help="the equal-work ratio too")
    parser.add_argument("--against", metavar="REV", help="a git revision measured beside")
    parser.add_argument(
        "--against-kernels",
        choices=("python", "numba"),
        default="python",
        help="the revision's backend (numba: one that has the kernels)",
    )
    args = parser.parse_args()
    code = _MEASURE.format(here=str(HERE), steps=args.steps)
    root = HERE.parent
    # (label, the src directory, the backend asked for)
    variants = [("numpy", root / "src", "python"), ("numba", root / "src", "numba")]
    other = Path(tempfile.mkdtemp()) / "tree" if args.against else None
    if other is not None:
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(other),
                        args.against], check=True, capture_output=True)  # fmt: skip
        label = args.against[:9] + (" nb" if args.against_kernels == "numba" else "")
        variants.insert(0, (label, other / "src", args.against_kernels))
    seen: dict[str, list[dict[str, object]]] = {label: [] for label, _, _ in variants}
    try:
        for _ in range(args.rounds):
            for label, src, backend in variants:
                env = {**os.environ, "CMFFC_KERNELS": backend, "MPLBACKEND": "Agg",
                       "PYTHONPATH": str(src)}  # fmt: skip
                done = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                      capture_output=True, text=True)  # fmt: skip
                result = json.loads(done.stdout)
                if result["backend"] != backend:
                    sys.exit(f"asked for {backend}, got {result['backend']}: is numba installed?")
                seen[label].append(result)
    finally:
        if other is not None:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(other)],
                           check=False, capture_output=True)  # fmt: skip

    def median(label: str, key: str, index: int | None = None) -> float:
        values = [r[key] if index is None else r[key][index] for r in seen[label]]  # type: ignore[index]
        return float(np.median(values))

    labels = list(seen)
    header = "".join(f"{label:>11s}" for label in labels)
    print(f"{'':40s}{header}   ({args.rounds} turns each; ratio: numba / first)")
    rows = [
        ("cmffc-critical step, median [us]", "cmffc-critical", 0),
        ("cmffc-critical step, p99 [us]", "cmffc-critical", 1),
        ("polish-sphere-ur5 step, median [us]", "polish-sphere-ur5", 0),
        ("polish-sphere-ur5 step, p99 [us]", "polish-sphere-ur5", 1),
        ("cmffc-critical 5-s run [s]", "critical_run_s", None),
        ("equal-work 5-s run [s]", "equal_work_s", None),
        ("polish-sphere-ur5 10-s run [s]", "sphere_run_s", None),
    ]
    for label, key, index in rows:
        values = [median(name, key, index) for name in labels]
        cells = "".join(f"{v:11.3f}" for v in values)
        print(f"{label:40s}{cells} {values[-1] / values[0]:7.3f}")
    if args.toolbox:
        sys.path.insert(0, str(HERE))
        import rtb_loop

        t0 = time.perf_counter()
        rtb_loop.run(5.0, servo_steps=1, bandwidth=30.0)
        toolbox = time.perf_counter() - t0
        for label in seen:
            ours = median(label, "equal_work_s")
            print(f"equal work, toolbox {toolbox:.2f} s / cmffc ({label}) {ours:.3f} s: "
                  f"{toolbox / ours:.0f}x")  # fmt: skip


if __name__ == "__main__":
    main()

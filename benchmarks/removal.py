"""The cost of a job's removal map: seconds per job and µs per contact sample; prints a table.

    python benchmarks/removal.py

Runs the plane job with a flat pad (a grid of sites), the sphere job with a ball (a grid)
and the shipped CAD job (its vertices), then times the removal computed from each run's
log, three times each (the median is quoted). Not a test.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from cmffc.scenario import build, load
from cmffc.scenario.cases import scenario
from cmffc.scenario.removal import removal_of

EXAMPLE = Path(__file__).parents[1] / "examples" / "mesh" / "polish-freeform-ur5.toml"
FLAT = {"preston": 1e-12, "pad_radius": 0.008, "spindle_speed": 600.0}
BALL = {"preston": 1e-12, "pad": "ball", "ball_radius": 0.01, "pad_modulus": 5e6,
        "part_modulus": 7e10}  # fmt: skip


def jobs():
    yield "plane, flat pad (grid)", scenario("polish-plane-ur5").replace({"process": FLAT}), None
    yield "sphere, ball (grid)", scenario("polish-sphere-ur5").replace({"process": BALL}), None
    spec, folder = load(EXAMPLE)
    yield "CAD part, flat pad (vertices)", spec, folder


def main() -> None:
    print(
        f"{'job':34s} {'sites':>7s} {'contact samples':>16s} {'s per job':>10s} {'us/sample':>10s}"
    )
    for name, spec, folder in jobs():
        built = build(spec, folder)
        columns = built.run().columns()
        times = []
        for _ in range(3):
            start = time.perf_counter()
            result = removal_of(spec, built.plane, columns)
            times.append(time.perf_counter() - start)
        wall = float(np.median(times))
        samples = len(result.track)
        print(
            f"{name:34s} {len(result.sites.points):7d} {samples:16d} {wall:10.2f} "
            f"{1e6 * wall / samples:10.1f}"
        )


if __name__ == "__main__":
    main()

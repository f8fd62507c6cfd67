"""What a parameter study adds to each run: the study's cost beside the runs' own.

    python benchmarks/sweep_overhead.py [--runs 24] [--duration 2.0] [--workers 1 2]

Times, for ``--runs`` runs of ``cmffc-critical`` over ``--duration`` s of simulated time
(the object's stiffness varied), each part of a run in this process: validating the
scenario, building it (the robot, the checks of reach and first impact, the
controller), running it and summarising it. Then it runs the same study through
`cmffc.studies.sweep.run` on a spawned process pool of each ``--workers`` size and prints
the study's wall time beside the sum of the in-process runs: the difference, per run, is
what the study adds (the workers' start and imports, sending the scenarios and the rows,
the journal and the table). Not a test.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from cmffc.analysis.metrics import summarise
from cmffc.scenario import build
from cmffc.scenario.cases import scenario
from cmffc.scenario.schema import validate
from cmffc.studies import sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    stiffness = np.geomspace(1e3, 1e6, args.runs).tolist()
    base = scenario("cmffc-critical").replace({"simulation.duration": args.duration})
    parts: dict[str, list[float]] = {"validate": [], "build": [], "run": [], "summarise": []}
    for km in stiffness:
        resolved = base.replace({"object.stiffness": km}).model_dump(mode="json", exclude_none=True)
        t0 = time.perf_counter()
        checked = validate(resolved)
        t1 = time.perf_counter()
        built = build(checked, Path.cwd())
        t2 = time.perf_counter()
        result = built.run()
        t3 = time.perf_counter()
        summarise(result)
        t4 = time.perf_counter()
        for name, start, end in (
            ("validate", t0, t1),
            ("build", t1, t2),
            ("run", t2, t3),
            ("summarise", t3, t4),
        ):
            parts[name].append(end - start)
    alone = sum(sum(v) for v in parts.values())
    print(f"{args.runs} runs of cmffc-critical, {args.duration:g} s each, in this process:")
    for name, values in parts.items():
        print(
            f"  {name:10s} median {1e3 * statistics.median(values):8.2f} ms   "
            f"total {sum(values):7.3f} s"
        )
    print(f"  all parts  {alone:.3f} s")
    spec = {
        "scenario": "cmffc-critical",
        "grid": {"object.stiffness": stiffness, "simulation.duration": [args.duration]},
    }
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            table = sweep.run(spec, workers=workers, out=out)
            wall = time.perf_counter() - start
        ok = int((table["status"] == "ok").sum())
        ideal = alone / workers
        print(
            f"study on {workers} worker(s): {wall:.3f} s for {ok} runs ok; the runs' own "
            f"time / {workers}: {ideal:.3f} s; added {wall - ideal:.3f} s, "
            f"{1e3 * (wall - ideal) / args.runs:.1f} ms a run"
        )


if __name__ == "__main__":
    main()

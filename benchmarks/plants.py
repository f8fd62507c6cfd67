"""The same runs on both plants: cmffc's own (Pinocchio) and MuJoCo's. Prints tables.

    python benchmarks/plants.py              # the paper's four cases, the three polishing
                                             # jobs and the contact benchmark's cells
    python benchmarks/plants.py --quick      # its 4 quick cells instead of 60
    python benchmarks/plants.py --out DIR    # also DIR/plants.parquet, DIR/PLANTS.md

Each run is one ``build(...).run()`` on this machine (the contact cells on a process
pool); wall times are one run each (the machines are noisy: compare them as ratios, not
to the millisecond). Needs ``cmffc[mujoco]``. Asserts nothing: the acceptance checks are
in tests/test_mujoco.py.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.scenario import build, cases
from cmffc.studies import contact_benchmark

PLANTS = ("pinocchio", "mujoco")
PAPER = ("cmffc-constant", "cmffc-critical", "hcc-constant", "hcc-critical")
POLISHING = ("polish-plane-ur5", "polish-sphere-ur5", "polish-sphere-panda")


def one(name: str, plant: str, changes: dict[str, Any] | None = None) -> dict[str, Any]:
    """One run's numbers: final and peak force, losses, settling, force RMS, wall time."""
    built = build(cases.scenario(name).replace({"simulation.plant": plant, **(changes or {})}))
    start = time.perf_counter()
    result = built.run()
    wall = time.perf_counter() - start
    s = result.summary()
    f, fd = result.contact_force, result.desired_force
    row: dict[str, Any] = {
        "case": name,
        "plant": plant,
        "final_force": float(f[-1]),
        "peak_force": s.peak_force,
        "contact_losses": s.contact_losses,
        "settling_time": s.settling_time,
        "wall_s": wall,
    }
    if built.scenario.path is not None:  # the stroke's force RMS error and geometry
        p = built.path_summary(result)
        row.update(
            force_rms_percent=100 * p.force_rms_error / fd,
            stroke_contact_losses=p.contact_losses,
            path_error_mm=1e3 * p.path_error_rms,
            tool_angle_deg=p.tool_angle_error_max_deg,
        )
    else:  # the press: RMS error over the last second, once settled
        tail = f[-round(1.0 / result.dt) :]
        row["force_rms_percent"] = 100 * float(np.sqrt(np.mean((tail - fd) ** 2))) / fd
    return row


POLICIES = ("constant", "eq18", "tuned", "adaptive")


def _contact_run(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    label, plant, changes = job
    try:
        row = one("cmffc-critical", plant, changes)
    except Exception as e:  # a refused or failed cell is a row, not a crash
        row = {"plant": plant, "error": " ".join(str(e).split())[:160]}
    return {**row, "case": label}


def contact_cells(quick: bool, workers: int | None) -> list[dict[str, Any]]:
    """The contact benchmark's cells, its four damping policies, on both plants."""
    from cmffc.studies.sweep import process_pool

    jobs = []
    grid = contact_benchmark.cells(quick)
    with process_pool(workers) as pool:  # the tuner's speeds take a minute a cell
        speeds = list(pool.map(contact_benchmark._speed, grid))
    for cell, speed in zip(grid, speeds, strict=True):
        for policy, changes in contact_benchmark._tasks(cell, speed):
            if policy in POLICIES:
                label = (
                    f"Km {cell['km']:g}, Fd {cell['fd']:g}, {cell['dt'] * 1e3:g} ms, "
                    f"{cell['speed']} speed, {policy}"
                )
                jobs += [(label, plant, changes) for plant in PLANTS]
    with process_pool(workers) as pool:
        return list(pool.map(_contact_run, jobs))


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per case, both plants side by side."""
    keys = ("final_force", "peak_force", "contact_losses", "settling_time")
    head = ["case"] + [f"{k} ({p[:3]})" for k in keys for p in PLANTS]
    head += [f"force RMS % ({p[:3]})" for p in PLANTS] + [f"wall s ({p[:3]})" for p in PLANTS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_case: dict[str, dict[str, dict[str, Any]]] = {}
    for r in rows:
        by_case.setdefault(r["case"], {})[r["plant"]] = r

    def cell(r: dict[str, Any] | None, key: str) -> str:
        if r is None or key not in r:
            return "error" if r is not None and "error" in r else "-"
        v = r[key]
        if isinstance(v, float) and not math.isfinite(v):
            return "never"
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    for case, plants in by_case.items():
        values = [cell(plants.get(p), k) for k in keys for p in PLANTS]
        values += [cell(plants.get(p), "force_rms_percent") for p in PLANTS]
        values += [cell(plants.get(p), "wall_s") for p in PLANTS]
        lines.append("| " + " | ".join([case, *values]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the contact benchmark's 4 cells")
    parser.add_argument("--out", help="write plants.parquet and PLANTS.md here")
    parser.add_argument("--skip-contact", action="store_true", help="no contact cells")
    parser.add_argument("--workers", type=int, help="processes for the contact cells")
    args = parser.parse_args(argv)
    rows = [one(name, plant) for name in (*PAPER, *POLISHING) for plant in PLANTS]
    print(table(rows), flush=True)
    if not args.skip_contact:
        contact = contact_cells(args.quick, args.workers)
        print()
        print(table(contact), flush=True)
        rows += contact
    if args.out:
        import pandas as pd

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).to_parquet(out / "plants.parquet", index=False)
        (out / "PLANTS.md").write_text(table(rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

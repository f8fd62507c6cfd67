"""``cmffc removal LOG SCENARIO``, and the removal `cmffc simulate` writes beside its CSV."""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.exceptions import ConfigError
from cmffc.outputs import staging

__all__ = ["add_parser", "read_log", "say_removal", "write_even", "write_removal"]


def read_log(path: Path) -> dict[str, np.ndarray]:
    """The numeric columns of a force CSV or a robot session's log, by name.

    Raises:
        ConfigError: a file that is missing, empty or not a CSV with a header.
    """
    if not path.is_file():
        raise ConfigError(f"LOG {str(path)!r}: no such file")
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2 or not rows[0]:
        raise ConfigError(f"LOG {str(path)!r} has no header and samples: not a cmffc log")
    names, body = rows[0], rows[1:]
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(names):
        try:
            out[name] = np.array([float(r[i]) if r[i] != "" else math.nan for r in body])
        except (ValueError, IndexError):
            continue  # a text column (mode, status): removal does not read it
    return out


def write_removal(
    spec: Any,
    surface: Any,
    columns: Mapping[str, np.ndarray],
    out: Path,
    name: str,
    source: str,
    snapshots: int = 0,
) -> Any:
    """Compute the removal and write ``NAME_removal.npz`` and ``.png`` into ``out``.

    Returns the map (with ``snapshots`` of its history, for a recording), or None
    without ``[process]``; `say_removal` prints it.
    """
    from cmffc.analysis.plotting import save_figure
    from cmffc.scenario.removal import removal_of

    result = removal_of(spec, surface, columns, source, snapshots)
    if result is None:
        return None
    with staging(out) as tmp:
        result.to_npz(tmp / f"{name}_removal.npz")
        save_figure(result.plot(f"{name}: depth removed"), tmp / f"{name}_removal.png")
    return result


def say_removal(result: Any, out: Path, name: str) -> None:
    """Print a removal map's summary keys and the files written."""
    for key, value in result.summary().rows():
        if value is not None:
            print(f"{key:24s} {value:.6g}")
    print(f"wrote {out / (name + '_removal.npz')} and {out / (name + '_removal.png')}")


def write_even(
    spec: Any,
    folder: Path,
    planned: Any,
    out: Path,
    name: str,
    min_speed: float | None,
    max_speed: float | None,
) -> None:
    """``cmffc plan --even-removal``: solve the feeds, write them and the job that uses them.

    Writes ``NAME_feeds.csv`` (segment, waypoint, speed [m/s]) and ``NAME_even.toml``
    (the scenario with ``path.feeds`` set, its files found from ``out``), and prints the
    predicted evenness before and after.
    """
    import os

    import tomli_w

    from cmffc.analysis.feed import even_feed
    from cmffc.scenario.objects import job_of
    from cmffc.scenario.removal import mesh_sites, process_of
    from cmffc.scenario.schema import SafetySpec

    process = process_of(spec)
    if process is None:
        raise ConfigError(
            f"--even-removal needs a [process] section in {name}'s scenario (Preston's "
            "coefficient, the pad, its spindle or orbit)"
        )
    speed = float(spec.path.speed)
    low = min_speed if min_speed is not None else 0.5 * speed
    high = max_speed if max_speed is not None else 2.0 * speed
    guard = spec.safety or SafetySpec()
    if high > 0.9 * guard.max_speed:
        raise ConfigError(
            f"--max-speed {high:g} m/s: the guard's safety.max_speed = {guard.max_speed:g} m/s "
            f"would limit it; use at most {0.9 * guard.max_speed:g} m/s"
        )
    sites = mesh_sites(spec, planned.surface)
    job = job_of(spec, planned.surface, folder)
    if job is None:
        raise ConfigError("--even-removal needs a planned path (mesh-raster, mesh-boundary, cl)")
    schedule = even_feed(
        job,
        sites,
        process,
        spec.controller.desired_force,
        low,
        high,
        process.target_depth,
        dt=spec.simulation.dt,
        max_turn_rate=guard.max_rotation_speed,
    )
    data = spec.model_dump(exclude_none=True)
    data["name"] = f"{name}-even"
    data["description"] = f"{spec.description} (feeds from cmffc plan --even-removal)".strip()
    data["path"]["feeds"] = f"{name}_feeds.csv"

    def found(file: str) -> str:  # relative to out where that stays short, else absolute
        where = (folder / file).resolve()
        relative = os.path.relpath(where, out.resolve())
        return relative if not relative.startswith("..") else str(where)

    data["object"]["file"] = found(spec.object.file)
    if spec.robot.model.endswith(".urdf"):
        data["robot"]["model"] = found(spec.robot.model)
    with staging(out) as tmp:
        with (tmp / f"{name}_feeds.csv").open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["segment", "waypoint", "speed"])
            for k, feeds in enumerate(schedule.feeds):
                for j, v in enumerate(feeds):
                    writer.writerow([k, j, repr(float(v))])
        (tmp / f"{name}_even.toml").write_text(
            f"# {name} with a feed per waypoint that evens its removal: cmffc plan "
            "--even-removal wrote it\n" + tomli_w.dumps(data)
        )
    feeds = np.concatenate(schedule.feeds)
    print("even removal (predicted for the job as planned: its dwells, strokes and stops):")
    print(
        f"removal std/mean         {schedule.std_percent(schedule.before):.1f} % at "
        f"{speed:g} m/s -> {schedule.std_percent(schedule.after):.1f} %"
    )
    print(
        f"feeds                    {feeds.min():.4g} to {feeds.max():.4g} m/s "
        f"(allowed {low:g} to {high:g})"
    )
    print(f"strokes' time            {schedule.time_before:.1f} s -> {schedule.time_after:.1f} s")
    print(f"wrote {out / (name + '_feeds.csv')} and {out / (name + '_even.toml')}")


def _cmd_removal(args: argparse.Namespace) -> int:
    from cmffc.scenario import build, load

    spec, folder = load(args.scenario)
    if spec.process is None:
        raise ConfigError(
            f"{args.scenario}: no [process] section; removal needs Preston's coefficient and "
            "the pad (see the scenario reference's process keys)"
        )
    name = spec.name or Path(args.scenario).stem
    log = Path(args.log)
    columns = read_log(log)
    built = build(spec, folder)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"cmffc removal: {log} on {name}")
    result = write_removal(spec, built.plane, columns, out, name, f"LOG {str(log)!r}")
    say_removal(result, out, name)
    return 0


def add_parser(sub: Any) -> None:
    """Add ``cmffc removal`` to the command's subparsers."""
    p = sub.add_parser(
        "removal",
        help="what a logged run removed from the part (Preston's law), from its force log",
        description=(
            "Read a force CSV (cmffc simulate's) or a robot session's log (cmffc rsi, egm, "
            "ur with --out) and the scenario it ran, and write NAME_removal.npz and "
            "NAME_removal.png: the depth removed over the part, from the logged contact "
            "force, tool position and time."
        ),
    )
    p.add_argument("log", help="the log: a CSV with t, contact_force, actual_x, actual_y, actual_z")
    p.add_argument("scenario", help="the scenario file the log ran (with a [process] section)")
    p.add_argument("--out", default=".", help="the directory to write into (default: here)")
    p.set_defaults(func=_cmd_removal)

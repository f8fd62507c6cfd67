"""The contact benchmark: every damping policy on objects from 1e2 to 1e6 N/m.

``cmffc benchmark contact --out DIR [--quick] [--workers N]`` writes ``contact.parquet``
(one row per cell and policy), ``contact_search.parquet`` (every constant Bd of the
search, per cell), ``CONTACT.md`` and figures. A cell is the paper's press with
Km ∈ {1e2 … 1e6} N/m (Bm = Km/100 s), Fd ∈ {1, 10, 50} N and Δt ∈ {10, 4} ms (servo at
1 kHz), approached at the paper's 18.4 mm/s and, without ``--quick``, at the tuner's
speed. In each cell the rows are:

* ``constant`` — Bd = 20 N·s/m, the paper's;
* ``eq18`` — Eq. (18) with the true object; ``eq18-wrong`` — with an object 10× stiffer
  and more viscous than the true one;
* ``tuned`` — `cmffc.studies.tuning`'s design from the true object;
* ``adaptive`` — the online estimate (object unknown);
* ``best-constant`` — the best constant Bd of an exhaustive search over 13 log-spaced
  values from 5 to 5e4 N·s/m, knowing the object (the hand-tuning of today): one that
  reaches and holds Fd (settles, ±2 %) first, then the fewest contact losses, the
  shortest settling, the smallest peak. A Bd that never reaches Fd does not do the job,
  however gently it presses; it wins only where no Bd settles. Every run of the search
  is in ``contact_search.parquet``;
* ``admittance`` — `cmffc.control.admittance.Admittance` (M = 5 kg, D = 200 N·s/m).

The guard's force limit is 10 × Fd, or twice the cell's physical bound on the first impact
where that is higher (`guard_limit()`: a limit under the unavoidable impact trips at the
first contact in every row, and its back-off decides the contact losses); its
plausible-reading range is twice the limit + 100 N. The run lasts 3 s past contact. The
adaptive row's peak is held to 1.1 × the search's peak + 0.02 Fd, and to no less than
1.12 Fd: reaching Fd is not an overshoot, so a search's best that never reaches Fd does
not set a peak below it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.analysis.contact import physical_peak_bound
from cmffc.analysis.metrics import summarise
from cmffc.control.references import Approach414
from cmffc.exceptions import CmffcError
from cmffc.scenario import build
from cmffc.scenario import cases as paper
from cmffc.scenario.contact import loop_model
from cmffc.sim.loop import simulate

__all__ = [
    "BD_GRID",
    "CELL_KEYS",
    "LATENCY_DELAYS",
    "ROWS",
    "cells",
    "guard_limit",
    "latency_verdict",
    "report",
    "run",
    "verdict",
]

ROWS = ("constant", "eq18", "eq18-wrong", "tuned", "adaptive", "best-constant", "admittance")
BD_GRID = tuple(float(v) for v in np.geomspace(5.0, 5e4, 13))
PAPER_SPEED = 0.0184
#: What makes a cell: object stiffness, desired force, sample time, speed, command delay.
CELL_KEYS = ("km", "fd", "dt", "speed", "delay")


#: The latency grid (``--latency``): 4 ms, Fd 1 and 10 N, Km 1e2 to 1e6, the paper's
#: speed, a command delay of 0, 1, 2 and 4 samples.
LATENCY_DELAYS = (0, 1, 2, 4)


def cells(
    quick: bool, delays: tuple[int, ...] = (0,), latency: bool = False
) -> list[dict[str, Any]]:
    """The benchmark's cells (object stiffness, desired force, sample time, speed, delay).

    ``delays`` are command delays in samples; ``latency`` gives the latency grid instead
    (`LATENCY_DELAYS`).
    """
    kms: tuple[float, ...] = (1e3, 1e5) if quick else (1e2, 1e3, 1e4, 1e5, 1e6)
    fds: tuple[float, ...] = (1.0,) if quick else (1.0, 10.0, 50.0)
    dts: tuple[float, ...] = (0.01,) if quick else (0.01, 0.004)
    speeds: tuple[str, ...] = ("paper",) if quick else ("paper", "tuner")
    if latency:
        kms, fds, dts, speeds = (1e2, 1e3, 1e4, 1e5, 1e6), (1.0, 10.0), (0.004,), ("paper",)
        delays = LATENCY_DELAYS
    return [
        {"km": km, "fd": fd, "dt": dt, "speed": s, "delay": d}
        for km in kms
        for fd in fds
        for dt in dts
        for s in speeds
        for d in delays
    ]


@functools.cache
def _contact_mass() -> float:
    """The PUMA560's effective mass along the press's normal at the contact pose [kg]."""
    model, _, _ = loop_model(build(paper.scenario("cmffc-critical")), 0)
    return float(model.mass)


@functools.cache
def _physical_bound(km: float, dt: float, speed: float, delay: int = 0) -> float:
    """A cell's `physical_peak_bound()` (Bm = Km/100 s, ``delay`` samples of lag) [N]."""
    return physical_peak_bound(speed, dt, _contact_mass(), km, km / 100.0, delay * dt)


@functools.cache
def guard_limit(km: float, fd: float, dt: float, speed: float, delay: int = 0) -> float:
    """The guard's force limit in a cell [N]: 10 Fd, or twice the physical bound if higher.

    A limit below the first impact that the approach makes unavoidable (the physical
    bound, `cmffc.analysis.contact.physical_peak_bound()`) trips at the first contact sample in
    every row, and the guard's back-off (the command reverses from the approach speed to
    the back-off speed within one sample) then pulls the tool off the part: the contact
    losses would be the guard's, not the controller's.
    """
    return max(10.0 * fd, 2.0 * _physical_bound(km, dt, speed, delay))


def _base(cell: dict[str, Any], speed: float) -> dict[str, Any]:
    km, fd, dt, delay = cell["km"], cell["fd"], cell["dt"], cell.get("delay", 0)
    contact = Approach414(np.eye(4), [1.0, 0.0, 0.0], speed, 1.0).time_to_travel(0.02)
    limit = guard_limit(km, fd, dt, speed, delay)
    return {
        "object.stiffness": km,
        "object.damping": km / 100.0,
        "controller.desired_force": fd,
        "controller.contact_threshold": 0.05 * fd,
        "simulation.dt": dt,
        "simulation.servo_substeps": round(dt / 0.001),
        "approach.speed": speed,
        "simulation.duration": round(contact + 3.0, 2),
        "safety.force_limit": limit,
        "safety.max_force_reading": 2.0 * limit + 100.0,
        "simulation.command_delay": delay * dt,
    }


def _speed(cell: dict[str, Any]) -> float:
    if cell["speed"] == "paper":
        return PAPER_SPEED
    from cmffc.studies.tuning import tune

    spec = paper.scenario("cmffc-critical").replace(_base(cell, PAPER_SPEED))
    try:
        return tune(build(spec)).approach_speed
    except CmffcError:
        return PAPER_SPEED / 10.0  # no design: a tenth of the paper's speed, said in the row


def _tasks(cell: dict[str, Any], speed: float) -> list[tuple[str, dict[str, Any]]]:
    base = _base(cell, speed)
    km = cell["km"]
    wrong = {"stiffness": 10.0 * km, "damping": km / 10.0}
    rows = [
        ("constant", {**base, "controller.damping_policy": "constant"}),
        ("eq18", {**base, "controller.damping_policy": "critical"}),
        (
            "eq18-wrong",
            {**base, "controller.damping_policy": "critical", "controller.object_model": wrong},
        ),
        ("tuned", {**base, "controller.damping_policy": "tuned"}),
        ("adaptive", {**base, "controller.damping_policy": "adaptive"}),
        ("admittance", base),
    ]
    rows += [
        (
            f"constant Bd {bd:.4g}",
            {**base, "controller.damping_policy": "constant", "controller.damping": bd},
        )
        for bd in BD_GRID
    ]
    return rows


def _one(args: tuple[dict[str, Any], float, str, dict[str, Any]]) -> dict[str, Any]:
    cell, speed, row, changes = args
    damping = float(changes.get("controller.damping", math.nan))
    out: dict[str, Any] = {
        **cell,
        "approach_speed": speed,
        "row": row,
        "error": "",
        "constant_damping": damping,
        "plant": changes.get("simulation.plant", "pinocchio"),
    }
    try:
        built = build(paper.scenario("cmffc-critical").replace(changes))
        if row == "admittance":
            from cmffc.control.admittance import Admittance

            controller = Admittance(built.robot, built.supervisor, built.settings.dt)
            result = simulate(
                built.robot,
                built.plane,
                controller,
                built.q0,
                servo=built.servo,
                settings=built.settings,
            )
        else:
            result = built.run()
        s = summarise(result)
    except CmffcError as e:
        return {**out, "error": " ".join(str(e).split())[:200]}
    out.update(asdict(s))
    fd = result.desired_force
    first = np.flatnonzero(result.contact_force > 0)
    settled = math.isfinite(s.settling_time) and first.size
    if settled:
        after = result.t >= result.t[first[0]] + s.settling_time
        out["force_rms_after_settling"] = float(
            np.sqrt(np.mean((result.contact_force[after] - fd) ** 2))
        )
    else:
        out["force_rms_after_settling"] = math.nan
    accel = result.command_acceleration[:, :3] @ -result.normal
    out["peak_command_acceleration"] = float(np.nanmax(np.abs(accel)))
    out["physical_bound"] = _physical_bound(cell["km"], cell["dt"], speed, cell["delay"])
    return out


def _best(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The exhaustive search's winner among the constant-Bd rows of one cell."""

    def key(r: dict[str, Any]) -> tuple[float, ...]:
        if r["error"]:
            return (math.inf,) * 4
        settling = r["settling_time"]
        return (
            0.0 if math.isfinite(settling) else 1.0,
            r["contact_losses"],
            settling if math.isfinite(settling) else 0.0,
            r["peak_force"],
        )

    winner = min(rows, key=key)
    return {**winner, "row": "best-constant", "best_damping": winner["constant_damping"]}


def run(
    out: Path,
    quick: bool = False,
    workers: int | None = None,
    delays: tuple[int, ...] = (0,),
    latency: bool = False,
    plant: str = "pinocchio",
) -> Any:
    """Run the benchmark into ``out``; returns the table (pandas DataFrame).

    ``delays`` (command delays in samples) and ``latency`` choose the grid (`cells()`);
    ``plant`` the physics every run is simulated on (``simulation.plant``).
    """
    import pandas as pd

    from cmffc.studies.sweep import process_pool

    out.mkdir(parents=True, exist_ok=True)
    grid = cells(quick, delays, latency)
    with process_pool(workers) as pool:
        speeds = list(pool.map(_speed, grid))
        jobs = [
            (cell, speed, row, {**changes, "simulation.plant": plant})
            for cell, speed in zip(grid, speeds, strict=True)
            for row, changes in _tasks(cell, speed)
        ]
        results = list(pool.map(_one, jobs, chunksize=4))
    rows: list[dict[str, Any]] = []
    search = [r for r in results if r["row"].startswith("constant Bd")]
    for i in range(len(grid)):
        mine = [r for r in results if all(r[k] == grid[i][k] for k in grid[i])]
        rows += [r for r in mine if not r["row"].startswith("constant Bd")]
        rows.append(_best([r for r in mine if r["row"].startswith("constant Bd")]))
    frame = pd.DataFrame(rows)
    frame.to_parquet(out / "contact.parquet", index=False)
    pd.DataFrame(search).to_parquet(out / "contact_search.parquet", index=False)
    (out / "CONTACT.md").write_text(report(frame))
    _figures(frame, out)
    return frame


def _adaptive_checks(frame: Any) -> list[tuple[dict[str, Any], list[str]]]:
    """Per cell: the acceptance criteria the adaptive row fails (empty: all hold)."""
    checks = []
    keys = list(CELL_KEYS)
    for _, group in frame.groupby(keys, sort=False):
        rows = {r["row"]: r for r in group.to_dict("records")}
        a, b = rows.get("adaptive"), rows.get("best-constant")
        if a is None or b is None:
            continue
        fd, failed = a["fd"], []
        if a["error"] and all(r["error"] for r in rows.values()):
            failed.append("refused before any run")  # the cell itself is infeasible
        elif a["error"]:
            failed.append("error")
        else:
            if a["contact_losses"] > b["contact_losses"]:
                failed.append("more contact losses")
            if math.isfinite(b["settling_time"]) and not (
                a["settling_time"] <= 1.2 * b["settling_time"] + 1e-9
            ):
                failed.append("settles later than 1.2x")
            if a["peak_force"] > 1.1 * max(b["peak_force"], fd) + 0.02 * fd:
                never = "" if math.isfinite(b["settling_time"]) else ", which never settles"
                failed.append(
                    f"peak above 1.1x + 0.02 Fd ({a['peak_force']:.3g} N against "
                    f"{b['peak_force']:.3g} N{never})"
                )
            if abs(a["steady_state_error"]) > 0.02 * fd:
                failed.append("steady-state error above 2 %")
            if a["physical_bound"] <= 2 * fd and (
                a["contact_losses"] or not (a["settling_time"] <= 1.0)
            ):
                failed.append("bound <= 2 Fd but not 0 losses and settled in 1 s")
        checks.append(({k: a[k] for k in keys}, failed))
    return checks


def verdict(frame: Any) -> str:
    """The adaptive row against the exhaustive search: the count, and the cells that fail."""
    checks = _adaptive_checks(frame)
    refused = [c for c, f in checks if f == ["refused before any run"]]
    ran = [(c, f) for c, f in checks if f != ["refused before any run"]]
    passed = sum(1 for _, f in ran if not f)
    lines = [
        f"**Adaptive (object unknown) meets every acceptance point in {passed} of the "
        f"{len(ran)} cells that run.** {len(refused)} cells are refused before any run "
        "(every row fails its scenario's checks; the reason is in the cell's table).",
        "",
    ]
    for cell, failed in ran:
        if failed:
            lines.append(f"- {_cell_name(cell)}: {'; '.join(failed)}")
    return "\n".join(lines).strip()


def _cell_name(cell: dict[str, Any]) -> str:
    lag = f", {cell['delay']} samples of command delay" if cell["delay"] else ""
    return (
        f"Km {cell['km']:g}, Fd {cell['fd']:g} N, {cell['dt'] * 1e3:g} ms, "
        f"{cell['speed']} speed{lag}"
    )


def latency_verdict(frame: Any) -> str:
    """The adaptive row against the best constant Bd at each delay.

    Wherever the search's best settles, adaptive must settle too, lose contact no more
    often, and peak at no more than 1.1 times its peak.
    """
    lines, held, compared = [], 0, 0
    for _, group in frame.groupby(list(CELL_KEYS), sort=False):
        rows = {r["row"]: r for r in group.to_dict("records")}
        a, b = rows.get("adaptive"), rows.get("best-constant")
        if a is None or b is None or b["error"] or not math.isfinite(b["settling_time"]):
            continue
        compared += 1
        failed = []
        if a["error"] or not math.isfinite(a["settling_time"]):
            failed.append("does not settle" if not a["error"] else "error")
        else:
            if a["contact_losses"] > b["contact_losses"]:
                failed.append(f"{a['contact_losses']} contact losses against {b['contact_losses']}")
            if a["peak_force"] > 1.1 * b["peak_force"]:
                failed.append(f"peak {a['peak_force']:.3g} N against {b['peak_force']:.3g} N")
        held += not failed
        if failed:
            lines.append(f"- {_cell_name(a)}: {'; '.join(failed)}")
    head = (
        f"**With a command delay: adaptive holds in {held} of the {compared} cells where the "
        "best constant Bd settles** (settles too, no more contact losses, peak at most 1.1 "
        "times the search's)."
    )
    return "\n".join([head, "", *lines]).strip()


def report(frame: Any) -> str:
    """CONTACT.md: the tables per cell and the adaptive row against the exhaustive search."""
    cols = [
        "row",
        "peak_force",
        "overshoot_percent",
        "contact_losses",
        "settling_time",
        "steady_state_error",
        "force_rms_after_settling",
        "peak_command_acceleration",
    ]
    lines = [
        "# Contact benchmark",
        "",
        (__doc__ or "").split("\n\n", 1)[1].strip(),
        "",
        verdict(frame),
    ]
    if frame["delay"].max() > 0:
        lines += ["", latency_verdict(frame)]
    for key, group in frame.groupby(list(CELL_KEYS), sort=False):
        km, fd, dt, speed, delay = key
        first = group.iloc[0]
        best = group[group["row"] == "best-constant"]
        extra = f", best constant Bd {best['best_damping'].iloc[0]:.4g}" if len(best) else ""
        lag = f", {delay} samples of command delay" if delay else ""
        lines += [
            "",
            f"## Km {km:g} N/m, Fd {fd:g} N, {dt * 1e3:g} ms, {speed} speed "
            f"({first['approach_speed'] * 1e3:.3g} mm/s){lag}; physical bound "
            f"{first['physical_bound']:.3g} N{extra}",
            "",
            "| " + " | ".join(cols) + " |",
            "|" + "---|" * len(cols),
        ]
        for r in group.to_dict("records"):
            if r["error"]:
                lines.append(f"| {r['row']} | error: {r['error'][:80]} |" + " |" * (len(cols) - 2))
                continue
            cells_ = [r["row"]] + [
                f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols[1:]
            ]
            lines.append("| " + " | ".join(cells_) + " |")
    return "\n".join(lines) + "\n"


def _figures(frame: Any, out: Path) -> None:
    from cmffc.analysis.plotting import _pyplot, save_figure

    plt = _pyplot()
    subset = frame[
        (frame["fd"] == frame["fd"].min())
        & (frame["dt"] == frame["dt"].max())
        & (frame["speed"] == "paper")
        & (frame["delay"] == frame["delay"].min())
    ]
    for metric, name in (
        ("peak_force", "contact_peak.png"),
        ("settling_time", "contact_settling.png"),
    ):
        fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
        for row in ROWS:
            part = subset[subset["row"] == row].sort_values("km")
            if len(part):
                ax.plot(part["km"], part[metric], "o-", label=row)
        if metric == "peak_force":
            bound = subset[subset["row"] == "constant"].sort_values("km")
            ax.plot(bound["km"], bound["physical_bound"], "k--", label="physical bound")
            ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("object stiffness Km [N/m]")
        ax.set_ylabel(metric.replace("_", " ") + (" [N]" if metric == "peak_force" else " [s]"))
        ax.set_title(f"{metric} at the paper's speed, smallest Fd, largest dt", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        save_figure(fig, out / name)

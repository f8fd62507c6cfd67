"""The ``cmffc`` command.

User errors (a `CmffcError`) print one line on stderr and exit
with status 2; a traceback means a bug in cmffc.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cmffc import __version__
from cmffc.exceptions import CmffcError, ConfigError
from cmffc.model.robot import Robot
from cmffc.outputs import staging
from cmffc.stopping import exit_status, stop_on_signals

__all__ = ["main"]


def _load_robot(name: str, tool_frame: str | None, friction: bool) -> Robot:
    from cmffc.model.robots import load_robot

    try:
        return load_robot(name, tool_frame=tool_frame, friction=friction)
    except ConfigError as e:
        raise ConfigError(f"cmffc model {name}: {e} (--tool-frame, --friction)") from e


def _parse_angles(text: str | None, robot: Robot) -> np.ndarray:
    if text is None:
        from cmffc.model.robots.named import ARMS, start_pose

        if robot.name == "PUMA560":
            from cmffc.model.robots.puma560 import QN

            return np.array(QN)
        if robot.name in ARMS:
            return start_pose(robot.name)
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


def _plant_option(parser: argparse.ArgumentParser, default: str | None = "pinocchio") -> None:
    from cmffc.sim.loop import PLANTS

    parser.add_argument(
        "--plant",
        choices=PLANTS,
        default=default,
        help="the physics: cmffc's own (pinocchio) or MuJoCo's (cmffc[mujoco])"
        + ("" if default else "; default: the scenario's simulation.plant"),
    )


def _cmd_model(args: argparse.Namespace) -> int:
    robot = _load_robot(args.robot, args.tool_frame, args.friction)
    if args.mjcf:
        from cmffc.sim.mujoco import MujocoModel, pretty

        model = MujocoModel(robot)  # compiled: MuJoCo accepts what is written
        path = Path(args.mjcf)
        path.write_text(pretty(model.xml))
        print(f"wrote {path}: {model.model.nbody - 1} bodies, {model.model.njnt} joints")
        return 0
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


def _cmd_scenario(args: argparse.Namespace) -> int:
    from cmffc.scenario import cases as paper

    if args.name is None:
        print("\n".join(paper.cases()))
        return 0
    print(paper.scenario_text(args.name), end="")
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    import json

    from cmffc.scenario import json_schema
    from cmffc.scenario.reference import reference_markdown

    print(reference_markdown() if args.markdown else json.dumps(json_schema(), indent=2))
    return 0


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force and not (out / _MARKER).exists():
        raise ConfigError(
            f"--out {str(out)!r} is not empty and was not written by cmffc; "
            "choose another directory or pass --force"
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / _MARKER).write_text("written by cmffc; cmffc may overwrite files here\n")


def _stroke_span(built: Any) -> tuple[float, float]:
    """When the strokes start [s] and how long they take: a path's, or a job's segments."""
    from cmffc.control.supervisor import JobSupervisor

    sup = built.supervisor
    if isinstance(sup, JobSupervisor):
        if not sup.windows:
            return math.inf, 0.0
        return sup.windows[0][1], sup.windows[-1][2] - sup.windows[0][1]
    return sup.path_start, sup.path.duration if sup.path else 0.0


def _say_job(built: Any, result: Any) -> None:
    """A planned job's summary: a line per segment, and what did not run."""
    sup = built.supervisor
    ran = float(result.t[-1]) if len(result.t) else 0.0
    total = len(sup.job.segments)
    if not sup.windows:
        print(
            f"warning: the path was not reached: the run ended at t = {ran:g} s before the "
            "first segment's strokes started; lengthen simulation.duration to run it"
        )
        return
    bound = built.first_impact()
    print(
        "segment  contact_s  contact_peak_N  force_rms_N  force_max_err_N  losses  "
        "path_err_mm  tool_angle_deg"
    )
    for s in built.job_summary(result):
        p = s.path
        print(
            f"{s.segment:7d}  {s.contact_time:9.3f}  {s.contact_peak:14.3f}  "
            f"{p.force_rms_error:11.4f}  {p.force_max_error:15.4f}  {s.contact_losses:6d}  "
            f"{p.path_error_rms * 1e3:11.3f}  {p.tool_angle_error_max_deg:14.3f}"
        )
    for key, value in built.path_summary(result).as_dict().items():
        print(f"{key:24s} {value}")
    if bound is not None:
        peaks = [s.contact_peak for s in built.job_summary(result)]
        print(f"contact peaks: at most {max(peaks):.3g} N; the impact bound is {bound.bound:.3g} N")
    worked = len(sup.windows)
    _, _, end = sup.windows[-1]
    if worked < total or ran < end:
        print(
            f"warning: the path was cut short: the run ended at t = {ran:g} s with "
            f"{worked} of {total} segments started; the summary is of what ran"
        )


def _say_part_notes(surface: object) -> None:
    """Print what was fixed in a mesh part's file while reading it, one warning each."""
    from cmffc.world.mesh import MeshSurface

    if isinstance(surface, MeshSurface):
        for note in surface.notes:
            print(f"warning: {note}", flush=True)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from cmffc.analysis.metrics import summarise
    from cmffc.analysis.plotting import save_figure
    from cmffc.scenario import build, load
    from cmffc.scenario import cases as paper

    out = Path(args.out)
    _check_out(out, args.force)
    if args.file in paper.SHIPPED and not Path(args.file).is_file():  # not a folder of that name
        spec, folder = paper.scenario(args.file), Path.cwd()  # a shipped name works too
    else:
        spec, folder = load(args.file)
    name = spec.name or Path(args.file).stem
    if args.plant is not None:
        spec = spec.replace({"simulation.plant": args.plant}, "--plant")
    built = build(spec, folder)
    _say_part_notes(built.plane)
    impact = built.first_impact()
    if impact is not None and impact.warning():
        print(f"warning: {impact.warning()}", flush=True)
    print(
        f"cmffc simulate: {name}, {spec.simulation.duration:g} s at {spec.simulation.dt:g} s "
        "(Ctrl-C stops it and writes what ran)",
        flush=True,
    )
    result = built.run()
    stopped = result.meta.get("stopped")
    if stopped:  # Ctrl-C or SIGTERM: what ran is written, as a run that ended there
        ran = float(result.t[-1]) if len(result.t) else 0.0
        print(f"warning: the run was {stopped} at t = {ran:g} s; writing what ran", flush=True)
    with staging(out) as tmp:
        result.to_csv(tmp / f"{name}.csv")
        save_figure(result.plot(), tmp / f"{name}.png")
        if spec.path is not None:
            from cmffc.analysis.plotting import plot_path

            start, duration = _stroke_span(built)
            figure = plot_path(result, start, duration)
            save_figure(figure, tmp / f"{name}-path.png")
    removed = None
    if spec.process is not None:
        from cmffc.cli.removal import write_removal

        # from the CSV's own columns: `cmffc removal` on the CSV is this computation
        removed = write_removal(
            spec, built.plane, result.columns(), out, name, f"{name}.csv", 60 if args.rerun else 0
        )
    if args.mcap:
        from cmffc.analysis.mcap_log import write_mcap

        print(f"wrote {write_mcap(result, built.robot, args.mcap, built.plane.surface_normal)}")
    if args.rerun:
        from cmffc.analysis.recording import record
        from cmffc.control.supervisor import JobSupervisor

        sup = built.supervisor
        planned = [s.points for s in sup.job.segments] if isinstance(sup, JobSupervisor) else []
        written = record(
            result,
            built.robot,
            built.plane,
            args.rerun,
            name=name,
            planned=planned,
            removal=removed,
        )
        print(f"wrote {written}")
    summary = summarise(result)
    for key, value in summary.as_dict().items():
        print(f"{key:20s} {value}")
    from cmffc.control.supervisor import JobSupervisor

    if isinstance(built.supervisor, JobSupervisor):
        _say_job(built, result)
    elif spec.path is not None:
        sup = built.supervisor
        ran = float(result.t[-1]) if len(result.t) else 0.0
        if not np.any(result.t >= sup.path_start):
            print(
                f"warning: the path was not reached: the run ended at t = {ran:g} s, before "
                "the stroke started"
                + (
                    f" (at t = {sup.path_start:g} s)"
                    if np.isfinite(sup.path_start)
                    else " (the force mode had not settled)"
                )
                + "; lengthen simulation.duration to run it"
            )
        else:
            for key, value in built.path_summary(result).as_dict().items():
                print(f"{key:24s} {value}")
            end = sup.path_start + (sup.path.duration if sup.path else 0.0)
            if ran < end:
                print(
                    f"warning: the path was cut short: the run ended at t = {ran:g} s, "
                    f"{end - ran:.3g} s before the stroke's end; the summary is of what ran"
                )
    diagnostics = result.diagnostics
    for kind, count in diagnostics.safety_counts.items():
        if count:
            print(f"warning: safety guard: {kind} in {count} samples")
    if diagnostics.damping_floored:
        print(
            "warning: the critical damping was below its floor and raised in "
            f"{diagnostics.damping_floored} samples"
        )
    figures = f"{out / (name + '.png')}" + (f", {out / (name + '-path.png')}" if spec.path else "")
    print(f"wrote {out / (name + '.csv')} and {figures}")
    if removed is not None:
        from cmffc.cli.removal import say_removal

        say_removal(removed, out, name)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    import csv

    from cmffc.analysis.plotting import plot_plan, save_figure
    from cmffc.scenario import load
    from cmffc.scenario.planning import plan

    spec, folder = load(args.file)
    name = spec.name or Path(args.file).stem
    if args.out is None:  # the working directory: refuse to overwrite the plan's own files
        out = Path.cwd()
        written = [out / f"{name}_{x}" for x in ("path.csv", "plan.png")]
        if any(p.exists() for p in written) and not args.force:
            raise ConfigError(
                f"{written[0].name} or {written[1].name} exists here; pass --force to "
                "overwrite them, or --out DIR"
            )
    else:
        out = Path(args.out)
        _check_out(out, args.force)
    planned = plan(spec, folder)
    study, segments = planned.reach, planned.plan.segments
    surface = planned.surface
    with staging(out) as tmp:
        with (tmp / f"{name}_path.csv").open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["segment", "x", "y", "z", "nx", "ny", "nz"])
            for k, seg in enumerate(segments):
                for p, n in zip(seg.points, seg.normals, strict=True):
                    writer.writerow([k, *(f"{v:.9g}" for v in (*p, *n))])
        figure = plot_plan(
            surface.vertices,
            surface.faces,
            [s.points for s in segments],
            study.reached,
            title=(
                f"{name}: {len(segments)} segment{'' if len(segments) == 1 else 's'}, "
                f"reach {100 * study.share:.1f} %"
            ),
        )
        save_figure(figure, tmp / f"{name}_plan.png")
    rows = planned.plan.rows
    print(f"cmffc plan: {name}")
    print(f"rows                     {rows if rows else '-'}")
    print(f"segments                 {len(segments)}")
    print(f"waypoints                {planned.plan.waypoints}")
    print(f"path length              {planned.plan.length:.4f} m")
    print(f"estimated time           {planned.duration:.1f} s")
    print(f"reach                    {100 * study.share:.1f} % of the waypoints")
    print(f"smallest manipulability  {study.smallest(study.manipulability):.4g}")
    print(f"smallest joint margin    {study.smallest(study.limit_margin):.4g} rad")
    if study.flips:
        for flip in study.flips:
            print(
                f"warning: configuration flip at waypoint {flip.index} of segment "
                f"{flip.segment}: joint {flip.joint} turns {flip.jump:.3g} rad"
            )
    else:
        print("configuration flips      none")
    first = study.first_unreached
    if first is not None:
        segment, index, point = first
        print(
            f"warning: waypoint {index} of segment {segment} at {np.round(point, 4).tolist()} m "
            "is out of reach; cmffc simulate refuses the job"
        )
    if spec.simulation.duration < planned.duration:
        print(
            f"warning: simulation.duration = {spec.simulation.duration:g} s is shorter than the "
            f"job's estimated {planned.duration:.1f} s"
        )
    print(f"wrote {out / (name + '_path.csv')} and {out / (name + '_plan.png')}")
    if args.even_removal:
        from cmffc.cli.removal import write_even

        write_even(spec, folder, planned, out, name, args.min_speed, args.max_speed)
    elif args.min_speed is not None or args.max_speed is not None:
        raise ConfigError("--min-speed and --max-speed go with --even-removal")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from cmffc.studies.report import reproduce

    out = Path(args.out)
    _check_out(out, args.force)
    report = reproduce(out, study=not args.no_study)
    print(f"wrote {report} and the figures, CSV files and summary beside it")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from contextlib import nullcontext

    from cmffc.studies import sweep

    out = Path(args.out)
    if (out / sweep.RESULTS).exists() and not (args.resume or args.force):
        raise ConfigError(
            f"--out {str(out)!r} already holds {sweep.RESULTS}: pass --resume to continue that "
            "study or --force to start it again"
        )
    _check_out(out, args.force or args.resume)
    spec = sweep.load_spec(args.file)
    context = sweep.dask_executor(args.dask, args.workers) if args.dask else nullcontext(None)
    started = time.monotonic()
    with context as executor:
        frame = sweep.run(
            spec,
            workers=args.workers,
            executor=executor,
            out=out,
            resume=args.resume,
            traces=args.traces,
            progress=True,
        )
    ok = int((frame["status"] == "ok").sum())
    print(
        f"{len(frame)} runs: {ok} ok, {len(frame) - ok} errors ({frame.attrs['ran']} run now, "
        f"{frame.attrs['skipped']} already done), {time.monotonic() - started:.1f} s; "
        f"wrote {out / sweep.RESULTS}"
    )
    for _, row in frame[frame["status"] != "ok"].head(5).iterrows():
        print(f"  run {row['run']}: {row['error']}")
    if args.plot:
        from cmffc.analysis.plotting import plot_sweep, save_figure

        log_keys = [key for key, draw in spec.random.items() if draw.scale == "log"]
        for metric in args.plot:
            figure = plot_sweep(frame, metric, spec.keys, log_keys)
            print(f"wrote {save_figure(figure, out / f'{metric}.png')}")
    return 0


def _built_scenario(text: str) -> Any:
    from cmffc.scenario import build, load
    from cmffc.scenario import cases as paper

    if text in paper.SHIPPED:
        return build(paper.scenario(text), Path.cwd()), Path.cwd()
    spec, folder = load(text)
    return build(spec, folder), folder


def _cmd_analyse(args: argparse.Namespace) -> int:
    import json

    from cmffc.scenario.contact import analyse

    built, _ = _built_scenario(args.scenario)
    a = analyse(built, delay=args.delay)
    if args.json:
        print(json.dumps(a.as_dict(), indent=2))
        return 0
    m, p = a.model, a.predicted
    print(f"contact loop of {built.scenario.name} along the object's normal (force mode)")
    print(
        f"  effective mass {m.mass:.3g} kg (Mx on the force axis {m.cartesian_inertia:.3g} kg), "
        f"object Km {m.object_stiffness:g} N/m, Bm {m.object_damping:g} N s/m"
    )
    if built.resolved.controller.damping_policy == "adaptive":
        print(
            "  adaptive policy: analysed at its prior (the object it assumes before the "
            "first contact) with the damping of its design table there; the prediction "
            "runs the policy itself on [object]"
        )
    print(
        f"  Bd {m.damping:.4g} N s/m, Kd {m.stiffness:g} N/m, Kf {m.force_gain:g}, dt "
        f"{m.dt * 1e3:g} ms, servo {m.servo_bandwidth:g} rad/s x {m.servo_substeps}"
    )
    period = m.dt / m.servo_substeps
    print(
        f"  delays: sensor {m.total_sensor_delay * period * 1e3:g} ms, command "
        f"{m.command_delay * period * 1e3:g} ms ({m.lag / m.dt:.3g} samples in the loop)"
    )
    print(f"stable              {a.stable}")
    print(
        f"spectral_radius     {a.spectral_radius:.6g} per sample "
        f"(compliance mode {a.compliance_radius:.6g})"
    )
    print(f"damping_ratio       {a.damping_ratio:.4g} (dominant pole)")
    print("eigenvalues         " + ", ".join(f"{complex(v):.4g}" for v in a.eigenvalues))
    print(
        f"physical bound      {a.physical_bound:.4g} N on the first peak at "
        f"{built.approach.speed * 1e3:g} mm/s, {m.dt * 1e3:g} ms and {m.lag * 1e3:g} ms of lag"
    )
    impact = built.first_impact()
    if built.guard is not None and impact is not None and impact.warning():
        print(f"guard               {impact.warning()}")
    print(
        f"predicted           peak_force {p.peak_force:.4g} N, overshoot_percent "
        f"{p.overshoot_percent:.3g}, settling_time {p.settling_time:.3g} s, "
        f"contact_losses {p.contact_losses}"
    )
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    import json

    import tomli_w

    from cmffc.studies.tuning import tune

    built, folder = _built_scenario(args.scenario)
    result = tune(built, max_peak=args.max_peak, folder=folder)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        d, p = result.design, result.predicted
        axis = (
            "xyz"[built.scenario.controller.force_axes[0]]
            if built.scenario.controller.force_axes[0] < 3
            else str(built.scenario.controller.force_axes[0])
        )
        print(
            f"force axis {axis}: Bd {d.damping:.4g} N s/m, Kd {d.stiffness:g} N/m, "
            f"Kf {d.force_gain:g} (bandwidth {d.bandwidth:.3g} 1/s, spectral radius "
            f"{d.spectral_radius:.4g})"
        )
        print(
            f"approach speed {result.approach_speed * 1e3:.3g} mm/s, switch_transfer "
            f"{result.switch_transfer!r}: predicted peak {p.peak_force:.4g} N, overshoot "
            f"{p.overshoot_percent:.3g} %, settling {p.settling_time:.3g} s, contact losses "
            f"{p.contact_losses}"
        )
    if args.write:
        data = result.scenario.model_dump(mode="json", exclude_none=True)
        Path(args.write).write_text(tomli_w.dumps(data))
        print(f"wrote {args.write}")
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from cmffc.studies import contact_benchmark

    out = Path(args.out)
    _check_out(out, args.force)
    try:
        delays = tuple(int(v) for v in args.delays.split(","))
    except ValueError:
        delays = (-1,)
    if any(d < 0 for d in delays):
        raise ConfigError(
            f"--delays {args.delays!r}: give whole numbers of samples >= 0, e.g. 0,1,2"
        )
    frame = contact_benchmark.run(
        out,
        quick=args.quick,
        workers=args.workers,
        delays=delays,
        latency=args.latency,
        plant=args.plant,
    )
    print(f"{len(frame)} rows; wrote {out / 'contact.parquet'}, {out / 'CONTACT.md'} and figures")
    print(contact_benchmark.verdict(frame))
    if frame["delay"].max() > 0:
        print(contact_benchmark.latency_verdict(frame))
    return 0


def _cmd_identify_tool(args: argparse.Namespace) -> int:
    import json

    from cmffc.studies.identify import identify_tool, mass_convergence, read_static_log

    rotations, readings = read_static_log(args.log)
    if args.mount_abc_deg is not None:  # the log holds the tool's orientation
        from cmffc.model.spatial import abc_to_rotation

        rotations = rotations @ abc_to_rotation(*args.mount_abc_deg)
    fit = identify_tool(rotations, readings)
    if args.out:
        from cmffc.analysis.plotting import plot_tool_fit, save_figure

        out = Path(args.out)
        _check_out(out, args.force)
        with staging(out) as tmp:
            convergence = mass_convergence(rotations, readings)
            figure = plot_tool_fit(rotations, readings, fit, convergence)
            save_figure(figure, tmp / "identify-tool.png")
            (tmp / "identify-tool.json").write_text(json.dumps(fit.as_dict(), indent=2) + "\n")
    if args.json:
        print(json.dumps(fit.as_dict(), indent=2))
        return 0
    c, b = fit.tool.center_of_mass * 1e3, fit.bias
    cs = fit.center_of_mass_std * 1e3
    print(
        f"tool mass {fit.tool.mass:.4g} ± {fit.mass_std:.2g} kg, centre of mass [{c[0]:.3g}, "
        f"{c[1]:.3g}, {c[2]:.3g}] ± [{cs[0]:.2g}, {cs[1]:.2g}, {cs[2]:.2g}] mm (sensor "
        f"frame; 1σ), from {fit.poses} rows"
    )
    print(
        f"bias force [{b[0]:.3g}, {b[1]:.3g}, {b[2]:.3g}] N, moment [{b[3]:.3g}, {b[4]:.3g}, "
        f"{b[5]:.3g}] N m"
    )
    print(f"residual RMS {fit.force_residual:.3g} N, {fit.torque_residual:.3g} N m")
    print(
        f"[sensor] tool_mass = {fit.tool.mass:.6g}, tool_center_of_mass = "
        f"[{', '.join(f'{v:.6g}' for v in fit.tool.center_of_mass)}]"
    )
    if args.out:
        print(f"wrote {args.out}/identify-tool.png and identify-tool.json")
    return 0


_MARKER = ".cmffc-output"

#: The commands that a first Ctrl-C or SIGTERM stops in order (`cmffc.stopping`): the
#: loop ends as its own end does, the log and report are written, and the exit status is
#: 128 + the signal (130, 143). Every other command stops at once on Ctrl-C (status 130),
#: leaving no file half-written.
STOPPABLE = frozenset(
    {
        "simulate",
        "rsi",
        "egm",
        "ur",
        "identify-latency",
        "emulate-rsi",
        "emulate-egm",
        "emulate-ur",
    }
)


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
    model.add_argument(
        "--mjcf", metavar="FILE", help="write the arm's MuJoCo model to FILE (cmffc[mujoco])"
    )
    model.set_defaults(func=_cmd_model)

    scen = sub.add_parser("scenario", help="print a shipped scenario (to copy and edit)")
    scen.add_argument("name", nargs="?", help="case name; without it, list the cases")
    scen.set_defaults(func=_cmd_scenario)

    schema = sub.add_parser("schema", help="print the scenario files' JSON Schema (for editors)")
    schema.add_argument("--markdown", action="store_true", help="the key reference instead")
    schema.set_defaults(func=_cmd_schema)

    simu = sub.add_parser("simulate", help="run a scenario file")
    simu.add_argument("file", help="scenario TOML file, or a shipped case name")
    simu.add_argument("--out", required=True, help="output directory")
    simu.add_argument("--force", action="store_true", help="write into a non-empty directory")
    _plant_option(simu, default=None)
    simu.add_argument(
        "--rerun", metavar="FILE.rrd", help="also write a 3-D recording (cmffc[viz]; rerun FILE)"
    )
    simu.add_argument(
        "--mcap",
        metavar="FILE.mcap",
        help="also write the run as ROS 2 messages in MCAP (cmffc[mcap]; foxglove, rosbag2)",
    )
    simu.set_defaults(func=_cmd_simulate)

    plan = sub.add_parser(
        "plan", help="plan a path on a mesh part: waypoints, reach, time; no force loop"
    )
    plan.add_argument("file", help="scenario TOML file with a planned [path] on a mesh part")
    plan.add_argument("--out", default=None, help="output directory (default: here)")
    plan.add_argument("--force", action="store_true", help="write into a non-empty directory")
    plan.add_argument(
        "--even-removal",
        action="store_true",
        help="also solve a feed per waypoint that evens the removal ([process] needed) and "
        "write NAME_feeds.csv and the job with it, NAME_even.toml",
    )
    plan.add_argument(
        "--min-speed", type=float, help="the slowest feed [m/s] (default: half path.speed)"
    )
    plan.add_argument(
        "--max-speed", type=float, help="the fastest feed [m/s] (default: twice path.speed)"
    )
    plan.set_defaults(func=_cmd_plan)

    from cmffc.cli import removal

    removal.add_parser(sub)

    swp = sub.add_parser("sweep", help="run a parameter study (a sweep file) into a Parquet table")
    swp.add_argument("file", help="sweep TOML file")
    swp.add_argument("--out", required=True, help="output directory")
    swp.add_argument("--workers", type=int, help="worker processes (default: the cores)")
    swp.add_argument("--dask", help="'local' (a LocalCluster) or tcp://HOST:PORT of a scheduler")
    swp.add_argument("--resume", action="store_true", help="skip the runs already done")
    swp.add_argument("--traces", action="store_true", help="also write traces.parquet")
    swp.add_argument(
        "--plot",
        action="append",
        metavar="METRIC",
        help="draw METRIC over the varied keys (repeatable)",
    )
    swp.add_argument("--force", action="store_true", help="write into a non-empty directory")
    swp.set_defaults(func=_cmd_sweep)

    ana = sub.add_parser("analyse", help="the sampled contact loop: stability, damping, prediction")
    ana.add_argument("scenario", help="scenario file, or a shipped case name")
    ana.add_argument("--json", action="store_true", help="print JSON")
    ana.add_argument(
        "--delay",
        type=int,
        default=0,
        help="samples of sensor delay added to the scenario's own (what more lag does)",
    )
    ana.set_defaults(func=_cmd_analyse)

    tun = sub.add_parser("tune", help="well-damped CMFFC gains and the fastest safe approach")
    tun.add_argument("scenario", help="scenario file, or a shipped case name")
    tun.add_argument("--max-peak", type=float, help="largest first peak [N] (default 1.2 Fd)")
    tun.add_argument("--json", action="store_true", help="print JSON")
    tun.add_argument("--write", help="write the tuned scenario to this TOML file")
    tun.set_defaults(func=_cmd_tune)

    bench = sub.add_parser("benchmark", help="benchmarks: 'contact' runs every damping policy")
    bench.add_argument("which", choices=["contact"], help="the benchmark")
    bench.add_argument("--out", required=True, help="output directory")
    bench.add_argument("--quick", action="store_true", help="4 cells instead of 60")
    bench.add_argument(
        "--delays", default="0", help="command delays in samples, comma-separated (default 0)"
    )
    bench.add_argument(
        "--latency",
        action="store_true",
        help="the latency grid: 4 ms, Fd 1 and 10 N, Km 1e2..1e6, delays 0, 1, 2, 4 samples",
    )
    bench.add_argument("--workers", type=int, help="worker processes (default: the cores)")
    _plant_option(bench)
    bench.add_argument("--force", action="store_true", help="write into a non-empty directory")
    bench.set_defaults(func=_cmd_benchmark)

    ident = sub.add_parser(
        "identify-tool", help="tool mass, centre of mass and sensor bias from a static log"
    )
    ident.add_argument("log", help="CSV with columns A, B, C [deg] and fx, fy, fz, tx, ty, tz")
    ident.add_argument("--json", action="store_true", help="print the fit as JSON")
    ident.add_argument(
        "--mount-abc-deg",
        type=float,
        nargs=3,
        metavar=("A", "B", "C"),
        help="the log's A, B, C are the tool's orientation (as RSI reports "
        "it) and the sensor is mounted thus in the tool frame (the "
        "scenario's sensor.mount_abc_deg); default: they are the "
        "sensor's",
    )
    ident.add_argument(
        "--out",
        help="write identify-tool.png (the mass estimate as poses are "
        "added; measured against fitted) and identify-tool.json",
    )
    ident.add_argument("--force", action="store_true", help="write into a non-empty directory")
    ident.set_defaults(func=_cmd_identify_tool)

    repro = sub.add_parser("reproduce", help="reproduce the paper's figures 4-9 and REPORT.md")
    repro.add_argument("--out", required=True, help="output directory")
    repro.add_argument("--no-study", action="store_true", help="skip the sensitivity study")
    repro.add_argument("--force", action="store_true", help="write into a non-empty directory")
    repro.set_defaults(func=_cmd_reproduce)

    from cmffc.cli import egm, ros2, rsi, ur

    rsi.add_parsers(sub)
    egm.add_parsers(sub)
    ur.add_parsers(sub)
    ros2.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``cmffc`` command with ``argv`` (default: ``sys.argv[1:]``); return the status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        if args.command in STOPPABLE:
            with stop_on_signals() as stop:
                status: int = args.func(args)
                if stop.signum is not None:  # stopped in order: the log and report written
                    status = exit_status(stop.signum)
        else:
            status = args.func(args)
    except CmffcError as e:
        print(f"cmffc: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"cmffc: error: {e.strerror or e}: {e.filename or ''}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cmffc: interrupted; no output was left half-written", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())

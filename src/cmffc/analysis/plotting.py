"""Figures. The only module that imports matplotlib (lazily, with the Agg backend if none).

Labels name the real axis: the contact force is along the object's normal; damping is
along the base axis under force control (x, y, z, rx, ry, rz of the base frame).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cmffc.sim.results import AXES

if TYPE_CHECKING:
    from cmffc.sim.results import SimulationResult

__all__ = [
    "paper_figures",
    "plot_damping",
    "plot_force",
    "plot_path",
    "plot_plan",
    "plot_removal",
    "plot_result",
    "plot_stability_map",
    "plot_sweep",
    "plot_tool_fit",
    "save_figure",
]

#: Paper figure number → (case, what it shows).
FIGURES = {
    4: ("hcc-constant", "force"),
    5: ("hcc-critical", "force"),
    6: ("hcc-critical", "damping"),
    7: ("cmffc-constant", "force"),
    8: ("cmffc-critical", "force"),
    9: ("cmffc-critical", "damping"),
}

#: Smallest span of a damping axis, relative to its level: a 0.1 % change stays flat.
_MIN_RELATIVE_SPAN = 0.05


def _pyplot() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _normal_name(normal: np.ndarray) -> str:
    """'-x' for an axis-aligned normal, else the vector."""
    i = int(np.argmax(np.abs(normal)))
    if abs(abs(normal[i]) - 1.0) < 1e-9:
        return ("-" if normal[i] < 0 else "+") + AXES[i]
    return "(" + ", ".join(f"{v:.2f}" for v in normal) + ")"


def _transient(result: SimulationResult) -> tuple[float, float] | None:
    """The time window of the contact transient: first contact to settling (or +0.5 s)."""
    touching = np.flatnonzero(result.contact_force > 0.0)
    if touching.size == 0:
        return None
    start = float(result.t[touching[0]])
    fd = result.desired_force
    after = result.contact_force[touching[0] :]
    end = start + 0.5
    if math.isfinite(fd):
        outside = np.flatnonzero(np.abs(after - fd) > 0.02 * fd)
        if outside.size:
            end = max(end, float(result.t[touching[0] + outside[-1]]) + 0.1)
    end = min(end, float(result.t[-1]), start + 0.4 * float(result.t[-1] - result.t[0]))
    return (start - 0.05 * (end - start), end) if end > start else None


def plot_force(
    result: SimulationResult, ax: Any = None, desired_force: float | None = None, inset: bool = True
) -> Any:
    """Contact force along the object's normal [N] against time [s]; returns the axes.

    Args:
        result: the run.
        ax: axes to draw into (a new figure if None).
        desired_force: the line drawn as desired [N]; default the run's.
        inset: add a zoomed inset on the contact transient when it is a small part of the
            run.
    """
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    ax.plot(result.t, result.contact_force, label="contact force")
    fd = desired_force if desired_force is not None else result.desired_force
    if math.isfinite(fd):
        ax.axhline(fd, color="k", ls=":", lw=1, label=f"desired {fd:g} N")
    ax.set_xlabel("time [s]")
    name = _normal_name(result.normal)
    ax.set_ylabel(
        f"contact force along the normal {name} [N]"
        if len(name) <= 3
        else "contact force along the object's normal [N]"
    )
    if result.t.size > 1:  # a run stopped at its first sample has no time span
        ax.set_xlim(result.t[0], result.t[-1])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    window = _transient(result)
    if inset and window is not None and window[1] - window[0] < 0.3 * (result.t[-1] - result.t[0]):
        zoom = ax.inset_axes((0.55, 0.42, 0.42, 0.33))
        keep = (result.t >= window[0]) & (result.t <= window[1])
        zoom.plot(result.t[keep], result.contact_force[keep])
        if math.isfinite(fd):
            zoom.axhline(fd, color="k", ls=":", lw=1)
        zoom.set_xlim(*window)
        zoom.set_title("contact transient", fontsize=8)
        zoom.tick_params(labelsize=7)
        zoom.grid(alpha=0.3)
        ax.indicate_inset_zoom(zoom, edgecolor="0.5")
    return ax


def plot_damping(result: SimulationResult, ax: Any = None, axis: int | None = None) -> Any:
    """Desired damping in use [N·s/m] against time [s], contact modes only; returns the axes.

    Args:
        result: the run.
        ax: axes to draw into (a new figure if None).
        axis: the base axis (0..5); default the first axis under force control.
    """
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    i = result.force_axes[0] if axis is None else axis
    contact = result.mode != "approach"
    values = result.damping[:, i]
    frame = str(result.meta.get("frame", "base"))  # "task" when the model ran in a task frame
    ax.plot(result.t[contact], values[contact], label=f"desired damping along {frame} {AXES[i]}")
    shown = values[contact] if np.any(contact) else values
    if shown.size and np.all(np.isfinite(shown)):
        low, high = float(shown.min()), float(shown.max())
        middle, span = 0.5 * (low + high), high - low
        least = _MIN_RELATIVE_SPAN * max(abs(middle), 1e-12)
        if span < least:  # keep a tiny change from filling the axis
            ax.set_ylim(middle - least / 2.0, middle + least / 2.0)
    unit = "N s/m" if i < 3 else "N m s/rad"
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"damping along {frame} {AXES[i]} [{unit}]")
    if result.t.size > 1:  # a run stopped at its first sample has no time span
        ax.set_xlim(result.t[0], result.t[-1])
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return ax


def plot_result(result: SimulationResult, fig: Any = None) -> Any:
    """Force (with an inset on the contact transient) above damping, one shared time axis."""
    plt = _pyplot()
    if fig is None:
        fig = plt.figure(figsize=(7.0, 5.6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    plot_force(result, ax=top)
    top.set_xlabel("")
    plot_damping(result, ax=bottom)
    fig.suptitle(result.name)
    return fig


def _log_spaced(values: np.ndarray) -> bool:
    """Positive values spanning two decades or more: drawn on a log axis."""
    return bool(np.all(values > 0) and values.max() / values.min() >= 100.0)


def plot_path(result: SimulationResult, path_start: float, duration: float) -> Any:
    """A stroke along the surface, drawn twice; returns the figure.

    Left: the force against the distance travelled; right: the path in 3-D coloured by
    the force.

    Args:
        result: the run.
        path_start: when the stroke started [s].
        duration: how long it lasted [s].
    """
    plt = _pyplot()
    inside = (result.t >= path_start) & (result.t <= path_start + duration)
    if np.count_nonzero(inside) < 2:  # the run ended before the stroke: say so, drawn
        fig = plt.figure(figsize=(9.6, 3.8), layout="constrained")
        ran = float(result.t[-1]) if len(result.t) else 0.0
        when = f"at t = {path_start:g} s" if np.isfinite(path_start) else "after the dwell"
        fig.text(
            0.5,
            0.5,
            f"the path was not reached: the run ended at t = {ran:g} s,\n"
            f"before the stroke started ({when})",
            ha="center",
            va="center",
        )
        fig.suptitle(f"{result.name}: the stroke", fontsize=10)
        return fig
    points = result.position[inside]
    force = result.contact_force[inside]
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    travelled = np.concatenate(([0.0], np.cumsum(steps)))
    fig = plt.figure(figsize=(9.6, 3.8), layout="constrained")
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(travelled * 1e3, force, label="contact force")
    ax.axhline(
        result.desired_force, color="k", ls=":", lw=1, label=f"desired {result.desired_force:g} N"
    )
    ax.set_xlabel("distance along the path [mm]")
    ax.set_ylabel("contact force along the normal [N]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    drawn = ax3.scatter(*(points.T * 1e3), c=force, s=4, cmap="viridis")
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    middle = 0.5 * (points.max(axis=0) + points.min(axis=0)) * 1e3
    half = 0.5 * max(float(np.ptp(points, axis=0).max()) * 1e3, 1.0)
    for setter, m in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), middle, strict=True):
        setter(m - half, m + half)  # equal scales: the path's shape as it is
    fig.colorbar(drawn, ax=ax3, shrink=0.7, label="contact force [N]")
    fig.suptitle(f"{result.name}: the stroke", fontsize=10)
    return fig


def _label(value: Any) -> str:
    """A tick label: a number in its shortest form, anything else as it reads."""
    if isinstance(value, int | float | np.number) and not isinstance(value, bool):
        return f"{value:g}"
    return str(value)


def _positions(values: Any) -> tuple[np.ndarray, list[str] | None]:
    """Where a key's values go on an axis, and their labels if they are categories.

    Numbers are placed at their values; anything else (strings: a policy, a shape) at
    0, 1, 2 … in sorted order, labelled with the value.
    """
    array = np.asarray(values)
    if array.dtype.kind in "iuf":
        return array.astype(float), None
    names = sorted({str(v) for v in array})
    return np.array([names.index(str(v)) for v in array], dtype=float), names


def _scale(ax: Any, axis: str, key: str, values: np.ndarray, labels: list[str] | None,
           log_keys: Collection[str]) -> None:  # fmt: skip
    """Log where the key was drawn on a log scale or spans two decades; labels for categories."""
    if labels is not None:
        getattr(ax, f"set_{axis}ticks")(range(len(labels)), labels)
    elif key in log_keys or _log_spaced(values):
        getattr(ax, f"set_{axis}scale")("log")


def plot_sweep(frame: Any, metric: str, keys: Sequence[str], log_keys: Collection[str] = ()) -> Any:
    """A sweep's ``metric`` over its varied keys; returns the figure.

    One varied key: a line (the mean over repeated values). Two or more on a grid: a heat
    map over the first two (the mean over the others). Scattered values (a random sweep):
    the points, coloured by the metric. A key of strings (a policy, a shape) is drawn as
    categories. Log axes for ``log_keys`` (drawn on a log scale) and for a key that spans
    two decades or more.

    Raises:
        ConfigError: ``metric`` is not a column of the table, or nothing ran.
    """
    from cmffc.exceptions import ConfigError

    if metric not in frame.columns or metric in ("run", "hash", "status", "error"):
        metrics = ", ".join(c for c in frame.columns if c not in keys)
        raise ConfigError(f"--plot {metric!r}: not a metric of the sweep; use one of {metrics}")
    ok = frame[frame["status"] == "ok"]
    if ok.empty:
        raise ConfigError(f"--plot {metric}: no run of the sweep succeeded")
    varied = [k for k in keys if ok[k].nunique() > 1] or list(keys[:1])
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    x = varied[0]
    if len(varied) == 1:
        mean = ok.groupby(x)[metric].mean()
        where, labels = _positions(mean.index.to_numpy())
        order = np.argsort(where)
        ax.plot(where[order], mean.to_numpy(dtype=float)[order], "o-")
        ax.set_ylabel(metric)
        _scale(ax, "x", x, where, labels, log_keys)
    elif ok[x].nunique() * ok[varied[1]].nunique() <= len(ok):
        table = ok.pivot_table(index=varied[1], columns=x, values=metric, aggfunc="mean")
        image = ax.imshow(table.to_numpy(dtype=float), origin="lower", aspect="auto")
        ax.set_xticks(range(table.shape[1]), [_label(v) for v in table.columns])
        ax.set_yticks(range(table.shape[0]), [_label(v) for v in table.index])
        ax.set_ylabel(varied[1])
        fig.colorbar(image, ax=ax, label=metric)
    else:
        (px, xlabels), (py, ylabels) = _positions(ok[x]), _positions(ok[varied[1]])
        points = ax.scatter(px, py, c=ok[metric])
        _scale(ax, "x", x, px, xlabels, log_keys)
        _scale(ax, "y", varied[1], py, ylabels, log_keys)
        ax.set_ylabel(varied[1])
        fig.colorbar(points, ax=ax, label=metric)
    ax.set_xlabel(x)
    ax.set_title(f"{metric} over {', '.join(varied)} ({len(ok)} of {len(frame)} runs ok)")
    if len(varied) == 1 or not ax.images:
        ax.grid(alpha=0.3)
    return fig


def plot_stability_map(
    x: np.ndarray,
    y: np.ndarray,
    radius: np.ndarray,
    labels: tuple[str, str],
    verdicts: Sequence[tuple[float, float, bool]] = (),
    title: str = "",
) -> Any:
    """The loop's spectral radius over two parameters, with ρ = 1 and simulated verdicts.

    Args:
        x: values of the first parameter (log-spaced), (nx,).
        y: values of the second parameter (log-spaced), (ny,).
        radius: spectral radius per (y, x), (ny, nx).
        labels: axis labels.
        verdicts: (x, y, stable in simulation) points drawn over the map.
        title: the figure's title.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    shown = np.clip(np.log10(np.maximum(radius, 1e-3)), -1.0, 1.0)
    image = ax.pcolormesh(x, y, shown, shading="auto", cmap="RdYlGn_r", vmin=-1.0, vmax=1.0)
    ax.contour(x, y, radius, levels=[1.0], colors="k", linewidths=1.5)
    fig.colorbar(image, ax=ax, label="log10 spectral radius (0: stability limit)")
    for marker, stable, name in (
        ("o", True, "simulation settled by its end"),
        ("x", False, "simulation not settled"),
    ):
        points = [(a, b) for a, b, ok in verdicts if ok == stable]
        if points:
            px, py = zip(*points, strict=True)
            ax.scatter(px, py, marker=marker, c="k", s=30, label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    if verdicts:
        ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    return fig


def plot_tool_fit(
    rotations: np.ndarray,
    readings: np.ndarray,
    fit: Any,
    convergence: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> Any:
    """What ``cmffc identify-tool`` found, drawn; returns the figure.

    Left: the mass estimated from the first k poses, k = 3 … N, with its ±2σ band and
    the final value: whether the poses were enough. Right: each pose's measured force
    (sensor frame) against the fit's prediction, the residual read off the diagonal.

    Args:
        rotations: the sensor's rotations at the poses, (N, 3, 3).
        readings: the readings there [N; N·m], (N, 6).
        fit: the `ToolFit` of all poses.
        convergence: the pose counts, mass estimates [kg] and their standard errors [kg]
            of `cmffc.studies.identify.mass_convergence()`.
    """
    plt = _pyplot()
    counts, m, s = convergence
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot(counts, m, "o-", label="estimate from the first k poses")
    left.fill_between(counts, m - 2 * s, m + 2 * s, alpha=0.25, label="±2σ")
    left.axhline(
        fit.tool.mass,
        color="k",
        lw=0.8,
        ls=":",
        label=f"all {fit.poses}: {fit.tool.mass:.4g} ± {fit.mass_std:.2g} kg",
    )
    left.set_xlabel("poses used")
    left.set_ylabel("tool mass [kg]")
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    predicted = np.array([fit.tool.wrench(r)[:3] for r in rotations]) + fit.bias[:3]
    for axis, name in enumerate("xyz"):
        right.plot(predicted[:, axis], readings[:, axis], "o", label=f"f{name}")
    lo, hi = float(predicted[:, :3].min()), float(predicted[:, :3].max())
    right.plot([lo, hi], [lo, hi], "k:", lw=0.8)
    right.set_xlabel("fitted force [N] (tool weight + bias)")
    right.set_ylabel("measured force [N]")
    right.set_title(f"residual RMS {fit.force_residual:.3g} N", fontsize=9)
    right.legend(fontsize=8)
    right.grid(alpha=0.3)
    c = fit.tool.center_of_mass * 1e3
    fig.suptitle(
        f"identify-tool: {fit.tool.mass:.4g} kg, centre of mass [{c[0]:.3g}, "
        f"{c[1]:.3g}, {c[2]:.3g}] mm (sensor frame)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def save_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix) and close it."""
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    return path


def paper_figures(results: dict[str, SimulationResult], out: Path) -> list[Path]:
    """Write ``fig4.png`` … ``fig9.png`` into ``out``; returns the paths."""
    plt = _pyplot()
    written = []
    for number, (case, kind) in FIGURES.items():
        fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
        result = results[case]
        if kind == "force":
            plot_force(result, ax=ax)
            ax.set_title(f"Fig. {number}: contact force, {case}")
        else:
            plot_damping(result, ax=ax)
            ax.set_title(f"Fig. {number}: time-varying desired damping, {case}")
        path = out / f"fig{number}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


#: The most faces of a part a plan's figure draws (a finer part is drawn by a sample).
PLAN_FACES = 20_000


def plot_plan(
    vertices: np.ndarray,
    faces: np.ndarray,
    segments: Sequence[np.ndarray],
    reached: np.ndarray,
    title: str = "",
) -> Any:
    """The part with its planned path, each waypoint green where reached, red where not.

    Args:
        vertices: the part's vertices [m], base frame, (N, 3).
        faces: its faces (M, 3); at most `PLAN_FACES` of them are drawn.
        segments: each segment's waypoints [m], (n_k, 3).
        reached: whether each waypoint is reached, in the segments' order, (Σ n_k,).
        title: the figure's title.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # type: ignore[import-untyped]

    plt = _pyplot()
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    shown = faces
    if len(faces) > PLAN_FACES:
        shown = faces[np.linspace(0, len(faces) - 1, PLAN_FACES).astype(int)]
    mm = 1e3
    ax.add_collection3d(
        Poly3DCollection(
            vertices[shown] * mm, facecolor="0.85", edgecolor="0.7", linewidth=0.1, alpha=0.35
        )
    )
    points = np.concatenate(segments) if segments else np.zeros((0, 3))
    for k, seg in enumerate(segments):
        ax.plot(*(seg * mm).T, color="0.3", linewidth=0.8, label="segments" if k == 0 else None)
    for k in range(1, len(segments)):  # the air moves, as straight dashes
        gap = np.vstack([segments[k - 1][-1], segments[k][0]]) * mm
        ax.plot(
            *gap.T,
            color="tab:blue",
            linestyle=":",
            linewidth=0.8,
            label="air moves" if k == 1 else None,
        )
    ok = np.asarray(reached, dtype=bool)
    if points.size:
        ax.scatter(*(points[ok] * mm).T, s=3, color="tab:green", label="reached")
        if np.any(~ok):
            ax.scatter(*(points[~ok] * mm).T, s=9, color="tab:red", label="not reached")
    low, high = vertices.min(axis=0) * mm, vertices.max(axis=0) * mm
    centre, half = 0.5 * (low + high), 0.5 * float(np.max(high - low))
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - half, c + half)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def plot_removal(
    points: np.ndarray,
    depth: np.ndarray,
    region: np.ndarray,
    facing: np.ndarray,
    track: np.ndarray,
    faces: np.ndarray | None = None,
    title: str = "",
) -> Any:
    """The removal map seen along ``facing``: depth [µm] in colour, the contact's track.

    Args:
        points: the sites [m], base frame, (N, 3).
        depth: the depth removed at each [m], (N,).
        region: the worked region's sites (the others are drawn faded), (N,) bool.
        facing: the direction the part is seen from (towards the viewer), (3,).
        track: the contact points in order [m], (K, 3).
        faces: a mesh part's faces (M, 3) over the sites; None triangulates them.
        title: the figure's title.
    """
    import matplotlib.tri as mtri

    plt = _pyplot()
    w = np.asarray(facing, dtype=float) / np.linalg.norm(facing)
    # u: the base axis with the longest extent across the view, v = w × u
    axes = np.eye(3) - np.outer(np.eye(3) @ w, w)
    spans = [float(np.ptp(points @ a)) if np.linalg.norm(a) > 0.3 else 0.0 for a in axes]
    u = axes[int(np.argmax(spans))]
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    shown = np.ones(len(points), dtype=bool)
    if faces is not None:  # the faces seen from the approach (not the part's back or walls)
        a, b, c = (points[faces[:, k]] for k in range(3))
        faces = faces[np.cross(b - a, c - a) @ w > 0.0]
        shown = np.zeros(len(points), dtype=bool)
        shown[faces.ravel()] = True
    mm = 1e3
    pu, pv = points @ u * mm, points @ v * mm
    span_u, span_v = max(float(np.ptp(pu[shown])), 1e-9), max(float(np.ptp(pv[shown])), 1e-9)
    height = float(np.clip(7.0 * span_v / span_u + 1.0, 3.0, 9.0))
    fig, ax = plt.subplots(figsize=(9, height))
    # the colours span the region's depths to their 99th percentile: a dwell's spot
    # (many times the mean) is drawn at the top colour rather than washing out the rest
    judged = depth[np.asarray(region, dtype=bool)] if np.any(region) else depth
    top = float(np.percentile(judged, 99.0)) if len(judged) else 0.0
    scale, unit = (1e9, "nm") if top < 1e-6 else (1e6, "µm")
    triangulation = mtri.Triangulation(pu, pv, triangles=faces)
    image = ax.tripcolor(
        triangulation,
        depth * scale,
        shading="gouraud",
        cmap="viridis",
        vmin=0.0,
        vmax=max(top * scale, 1e-30),
    )
    outside = ~np.asarray(region, dtype=bool) & shown
    if np.any(outside):
        ax.scatter(pu[outside], pv[outside], s=1, color="white", alpha=0.3, linewidths=0)
    if len(track):
        ax.plot(track @ u * mm, track @ v * mm, color="black", linewidth=0.4, alpha=0.6)
    fig.colorbar(image, ax=ax, label=f"depth removed [{unit}]", shrink=0.8, extend="max")
    ax.set_aspect("equal")
    ax.set_xlabel("u [mm] (seen from the approach; faded: outside the worked region)")
    ax.set_ylabel("v [mm]")
    ax.set_title(title)
    fig.tight_layout()
    return fig

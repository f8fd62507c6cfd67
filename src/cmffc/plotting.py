"""Figures. The only module that imports matplotlib (lazily, with the Agg backend if none)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cmffc.results import SimulationResult

__all__ = ["paper_figures", "plot_damping", "plot_force"]

#: Paper figure number → (case, what it shows).
FIGURES = {
    4: ("hcc-constant", "force"),
    5: ("hcc-critical", "force"),
    6: ("hcc-critical", "damping"),
    7: ("cmffc-constant", "force"),
    8: ("cmffc-critical", "force"),
    9: ("cmffc-critical", "damping"),
}


def _pyplot() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_force(result: SimulationResult, ax: Any = None, desired_force: float | None = None) -> Any:
    """Contact force in x [N] against time [s], with the desired force; returns the axes."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(result.t, result.force_x, label="contact force $F_x$")
    fd = desired_force or result.meta.get("desired_force")
    if fd:
        ax.axhline(fd, color="k", ls=":", lw=1, label=f"desired $F_{{dx}}$ = {fd:g} N")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("contact force in x [N]")
    ax.set_xlim(result.t[0], result.t[-1])
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return ax


def plot_damping(result: SimulationResult, ax: Any = None) -> Any:
    """Desired damping in x in use [N·s/m] against time [s], contact modes only."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 3.6))
    contact = result.mode != "approach"
    ax.plot(result.t[contact], result.damping_x[contact], label=r"desired damping $\tilde B_{dx}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("damping in x [N s/m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return ax


def paper_figures(results: dict[str, SimulationResult], out: Path) -> list[Path]:
    """Write ``fig4.png`` … ``fig9.png`` into ``out``; returns the paths."""
    plt = _pyplot()
    written = []
    for number, (case, kind) in FIGURES.items():
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        result = results[case]
        if kind == "force":
            plot_force(result, ax=ax)
            ax.set_title(f"Fig. {number}: contact force in x, {case}")
        else:
            plot_damping(result, ax=ax)
            ax.set_title(f"Fig. {number}: time-varying desired damping in x, {case}")
        fig.tight_layout()
        path = out / f"fig{number}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written

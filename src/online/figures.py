"""Figures of online interceptions: the shrinking target sets, R_delta and the uncertainty, cycles.

matplotlib is optional (``pip install rgocp[plot]``), imported only when a function here is
called; without it :func:`save_online_figures` raises
:class:`~rgocp.errors.SolverNotAvailableError`. Positions in m, times in s.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SolverNotAvailableError
from .simulate import RunReport

__all__ = ["plot_cycle_times", "plot_shrinking_sets", "plot_uncertainty", "save_online_figures"]

_PLANES = ((0, 1), (0, 2), (1, 2))
_NAMES = ("x", "y", "z")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise SolverNotAvailableError(
            "matplotlib is needed for figures: pip install rgocp[plot]"
        ) from exc
    return plt


def _outline(points: np.ndarray, plane: tuple[int, int]) -> np.ndarray:
    """Closed convex outline of the projection of ``points`` (K, 3) on ``plane``."""
    from scipy.spatial import ConvexHull, QhullError

    flat = points[:, list(plane)]
    try:
        order = ConvexHull(flat).vertices
    except QhullError:
        order = np.arange(len(flat))
    return flat[np.append(order, order[0])]


def plot_shrinking_sets(report: RunReport, axes: Sequence[Any] | None = None) -> Sequence[Any]:
    """The target set at ``T_f`` after each measurement and the chaser's path, on three planes.

    The sets are drawn through their outer-polytope vertices (a padded set's outline is a
    polytope around it), coloured from early (light) to late (dark); the true grasp point at
    ``T_f`` is a red cross.
    """
    plt = _pyplot()
    if axes is None:
        _, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    run = report.run
    sets = [run.initial.target] + [step.target for step in run.steps]
    colours = plt.cm.Blues(np.linspace(0.3, 1.0, len(sets)))
    truth = report.truth.grasp(len(run.states) - 1)
    path = run.states[:, :3]
    for ax, plane in zip(axes, _PLANES, strict=True):
        for target, colour in zip(sets, colours, strict=True):
            outline = _outline(np.asarray(target.outer_vertices), plane)
            ax.plot(outline[:, 0], outline[:, 1], color=colour, lw=0.8)
        ax.plot(path[:, plane[0]], path[:, plane[1]], "k.-", ms=3, lw=0.8, label="chaser")
        ax.plot(truth[plane[0]], truth[plane[1]], "rx", ms=8, label="true grasp point")
        # Zoom on the sets (the chaser's path comes in from outside the frame).
        corners = np.asarray(sets[0].outer_vertices)[:, list(plane)]
        low, high = corners.min(axis=0), corners.max(axis=0)
        margin = 0.25 * (high - low).max()
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_xlabel(f"{_NAMES[plane[0]]} (m)")
        ax.set_ylabel(f"{_NAMES[plane[1]]} (m)")
        ax.set_aspect("equal", adjustable="box")
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title("target sets at T_f, initial (light) to last (dark)", fontsize=9)
    return axes


def plot_uncertainty(reports: Sequence[RunReport], axes: Sequence[Any] | None = None):
    """``R_delta`` of the plan in force and the target set's diameter over time (every run)."""
    plt = _pyplot()
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for report in reports:
        t = [0.0] + [s.t for s in report.run.steps]
        R = [report.run.initial.R] + [s.R_delta for s in report.run.steps]
        diameter = [report.run.initial.target.diameter] + [s.diameter for s in report.run.steps]
        axes[0].plot(t, R, color="tab:blue", alpha=0.3, lw=0.8)
        axes[1].semilogy(t, diameter, color="tab:red", alpha=0.3, lw=0.8)
    axes[0].set_xlabel("t (s)")
    axes[0].set_ylabel("R_delta of the plan in force (N)")
    axes[1].set_xlabel("t (s)")
    axes[1].set_ylabel("target set diameter at T_f (m)")
    return axes


def plot_cycle_times(reports: Sequence[RunReport], ax: Any = None):
    """Histogram of the cycle times (tube update + re-plan), ms, over every step of every run."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.8))
    cycles = np.array([s.cycle_ms for r in reports for s in r.run.steps])
    if cycles.size:
        ax.hist(cycles, bins=40, color="tab:gray")
        for q, style in ((50, "-"), (99, "--")):
            ax.axvline(np.percentile(cycles, q), color="k", ls=style, label=f"p{q}")
        ax.legend()
    ax.set_xlabel("cycle time (ms)")
    ax.set_ylabel("steps")
    return ax


def save_online_figures(directory: str | Path, reports: Sequence[RunReport]) -> list[Path]:
    """Write ``online_sets.png`` (first run), ``online_uncertainty.png``, ``online_cycles.png``."""
    plt = _pyplot()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name, draw in (
        ("online_sets.png", lambda: plot_shrinking_sets(reports[0])),
        ("online_uncertainty.png", lambda: plot_uncertainty(reports)),
        ("online_cycles.png", lambda: plot_cycle_times(reports)),
    ):
        drawn = draw()
        first = drawn[0] if isinstance(drawn, (list, tuple, np.ndarray)) else drawn
        figure = first.figure
        figure.tight_layout()
        path = directory / name
        figure.savefig(path, dpi=120)
        plt.close(figure)
        written.append(path)
    return written

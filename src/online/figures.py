"""Figures of online interceptions: the shrinking target sets, R_delta and the uncertainty, cycles.

matplotlib is optional (``pip install rgocp[plot]``), imported only when a function here is
called; without it :func:`save_online_figures` raises
:class:`~rgocp.errors.SolverNotAvailableError`. Every figure is a
:class:`matplotlib.figure.Figure` of its own (pyplot and its backend untouched), each set of
runs one line collection. Positions in m, times in s.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..figure import new_figure, save_figure
from .simulate import RunReport

__all__ = ["plot_cycle_times", "plot_shrinking_sets", "plot_uncertainty", "save_online_figures"]

_PLANES = ((0, 1), (0, 2), (1, 2))
_NAMES = ("x", "y", "z")


def _outline(points: np.ndarray, plane: tuple[int, int]) -> np.ndarray:
    """Closed convex outline of the projection of ``points`` (K, 3) on ``plane``."""
    from scipy.spatial import ConvexHull, QhullError

    flat = points[:, list(plane)]
    try:
        order = ConvexHull(flat).vertices
    except QhullError:
        order = np.arange(len(flat))
    return flat[np.append(order, order[0])]


def _collection(lines: Sequence[np.ndarray], **style: Any) -> Any:
    """Polylines of any lengths as one artist."""
    from matplotlib.collections import LineCollection

    return LineCollection(list(lines), **style)


def plot_shrinking_sets(report: RunReport, axes: Sequence[Any] | None = None) -> Sequence[Any]:
    """The target set at ``T_f`` after each measurement and the chaser's path, on three planes.

    The sets are drawn through their outer-polytope vertices (a padded set's outline is a
    polytope around it), coloured from early (light) to late (dark), all of a panel as one
    :class:`~matplotlib.collections.LineCollection`; the true grasp point at ``T_f`` is a red
    cross.
    """
    from matplotlib import colormaps

    if axes is None:
        fig = new_figure((10.0, 3.9))
        axes = fig.subplots(1, 3)
    run = report.run
    sets = [run.initial.target] + [step.target for step in run.steps]
    colours = colormaps["Blues"](np.linspace(0.3, 1.0, len(sets)))
    truth = report.truth.grasp(len(run.states) - 1)
    path = run.states[:, :3]
    for ax, plane in zip(axes, _PLANES, strict=True):
        outlines = [_outline(np.asarray(target.outer_vertices), plane) for target in sets]
        ax.add_collection(
            _collection(outlines, colors=colours, linewidths=0.8, label="target set at $T_f$")
        )
        ax.plot(path[:, plane[0]], path[:, plane[1]], "k.-", ms=3, lw=0.8, label="chaser")
        ax.plot(truth[plane[0]], truth[plane[1]], "rx", ms=8, label="true grasp point at $T_f$")
        # Zoom on the sets (the chaser's path comes in from outside the frame).
        corners = np.asarray(sets[0].outer_vertices)[:, list(plane)]
        low, high = corners.min(axis=0), corners.max(axis=0)
        margin = 0.25 * (high - low).max()
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_xlabel(f"{_NAMES[plane[0]]} [m]")
        ax.set_ylabel(f"{_NAMES[plane[1]]} [m]")
        ax.set_title(f"{_NAMES[plane[0]]}{_NAMES[plane[1]]} plane", fontsize=9)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, linewidth=0.3)
    fig = axes[0].figure
    fig.suptitle(
        f"Online interception, run 1: the target set at $T_f$ after each of {len(run.steps)} "
        "measurements, initial (light) to last (dark)",
        fontsize=10,
    )
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=3, fontsize=8
    )
    return axes


def plot_uncertainty(reports: Sequence[RunReport], axes: Sequence[Any] | None = None):
    """``R_delta`` of the plan in force and the target set's diameter over time (every run).

    Each panel draws every run as one :class:`~matplotlib.collections.LineCollection` and the
    median over the runs at each measurement time on top of it.
    """
    if axes is None:
        fig = new_figure((9.0, 3.8))
        axes = fig.subplots(1, 2, sharex=True)
    radius, diameter = [], []
    for report in reports:
        t = np.array([0.0] + [s.t for s in report.run.steps])
        R = [report.run.initial.R] + [s.R_delta for s in report.run.steps]
        size = [report.run.initial.target.diameter] + [s.diameter for s in report.run.steps]
        radius.append(np.column_stack([t, R]))
        diameter.append(np.column_stack([t, size]))
    for ax, lines, colour in ((axes[0], radius, "tab:blue"), (axes[1], diameter, "tab:red")):
        ax.add_collection(
            _collection(lines, colors=colour, alpha=0.3, linewidths=0.8, label="one run")
        )
        times, median = _median_over_runs(lines)
        ax.plot(times, median, color="black", lw=1.4, label="median over the runs")
        ax.autoscale_view()
        ax.grid(True, linewidth=0.3)
        ax.set_xlabel("time of the measurement, t [s]")
    axes[1].set_yscale("log")
    axes[0].set_ylabel("$R_\\delta$ of the plan in force [N]")
    axes[0].set_title("certified control radius $R_\\delta$", fontsize=9)
    axes[1].set_ylabel("target set diameter at $T_f$ [m]")
    axes[1].set_title("uncertainty of the target at $T_f$", fontsize=9)
    fig = axes[0].figure
    fig.suptitle(
        f"Online re-planning over {len(reports)} run(s): the plan's radius and the target's "
        "uncertainty after each measurement",
        fontsize=10,
    )
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=8
    )
    return axes


def _median_over_runs(lines: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Median of the runs' values at each measurement time that some run reached."""
    times = np.unique(np.concatenate([line[:, 0] for line in lines]))
    values = [np.concatenate([line[line[:, 0] == t, 1] for line in lines]) for t in times]
    return times, np.array([np.median(v) for v in values])


def plot_cycle_times(reports: Sequence[RunReport], ax: Any = None):
    """Histogram of the cycle times (tube update + re-plan), ms, over every step of every run."""
    if ax is None:
        ax = new_figure((6.0, 3.8)).add_subplot()
    cycles = np.array([s.cycle_ms for r in reports for s in r.run.steps + r.run.kept])
    if cycles.size:
        ax.hist(cycles, bins=40, color="tab:gray", label="measurement cycles")
        for q, style in ((50, "-"), (99, "--")):
            value = np.percentile(cycles, q)
            ax.axvline(value, color="k", ls=style, label=f"p{q}: {value:.1f} ms")
        ax.figure.legend(loc="outside right upper", fontsize=8)
    ax.set_xlabel("cycle time (tube update + re-plan) [ms]")
    ax.set_ylabel("cycles [count]")
    ax.set_title(f"Online cycle times: {cycles.size} cycles of {len(reports)} run(s)", fontsize=10)
    ax.grid(True, linewidth=0.3)
    return ax


def save_online_figures(directory: str | Path, reports: Sequence[RunReport]) -> list[Path]:
    """Write ``online_sets.png`` (first run), ``online_uncertainty.png``, ``online_cycles.png``."""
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
        written.append(save_figure(first.figure, directory / name))
    return written

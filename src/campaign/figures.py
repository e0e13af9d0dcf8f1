"""Figures of a campaign table (PNG; matplotlib is optional: ``pip install rgocp[plot]``).

- :func:`feasibility_map`: over two swept parameters, the certified radius ``R_delta`` of the
  solved cases as colour, the unsolved cells grey and marked with their status;
- :func:`earliest_curve`: the earliest guaranteed interception time against the uncertainty
  radius (one marker series per value of any other swept parameter), cases with no feasible
  time up to the searched limit marked at the top.

Every figure is a :class:`matplotlib.figure.Figure` of its own (pyplot and its backend untouched),
its axes labelled with units (:data:`LABELS`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError
from ..figure import new_figure

__all__ = ["LABELS", "RADIUS", "earliest_curve", "feasibility_map", "label", "save_figures"]

#: The uncertainty radius the earliest-T_f curve is drawn against.
RADIUS = "target.orientation_radius"


#: Axis labels, with units, of the parameters a campaign sweeps (others: the key itself,
#: with the unit written beside it in ``rgocp scenario``).
LABELS = {
    "target.orientation_radius": "attitude uncertainty radius [rad]",
    "target.omega_radius": "angular-rate uncertainty radius [rad/s]",
    "target.center_radius": "centre uncertainty radius [m]",
    "target.samples": "attitude samples [count]",
    "chaser.u_max": "control limit $u_{max}$ [N]",
    "chaser.v_max": "velocity limit $v_{max}$ [m/s]",
    "chaser.delta_nom": "nominal endpoint tolerance [m]",
    "chaser.dt": "control interval dt [s]",
    "chaser.N": "control intervals N [count]",
    "chaser.mass": "chaser mass [kg]",
    "chaser.directions": "control directions [count]",
    "chaser.mean_motion": "orbit rate [rad/s]",
    "T_f": "final time $T_f$ [s]",
}


def label(key: str) -> str:
    """Axis label with units of a swept parameter ``key`` (a scenario key such as
    ``chaser.u_max``); the key itself, with the unit that ``rgocp scenario`` writes, else."""
    if key in LABELS:
        return LABELS[key]
    from ..scenario import _NOTES

    note = _NOTES.get(key, "")
    unit = note.rsplit(",", 1)[-1].strip() if "," in note else ""
    return f"{key} [{unit}]" if unit and len(unit) < 12 else key


def _save(fig: Any, path: str | Path) -> Path:
    from ..figure import save_figure

    return save_figure(fig, path)


def _values(rows: Sequence[Mapping[str, Any]], key: str) -> list[Any]:
    if not rows or key not in rows[0]:
        raise InvalidInputError(f"Expected the table to have the column `{key}`.")
    return sorted({r[key] for r in rows})


def feasibility_map(rows: Sequence[Mapping[str, Any]], x: str, y: str, path: str | Path) -> Path:
    """Heat map of ``R_delta`` (N) over the swept ``x`` and ``y``; unsolved cells grey.

    Each (x, y) cell must hold one case (sweep exactly these two parameters).
    """
    xs, ys = _values(rows, x), _values(rows, y)
    grid = np.full((len(ys), len(xs)), np.nan)
    status = np.full((len(ys), len(xs)), "", dtype=object)
    for r in rows:
        i, j = ys.index(r[y]), xs.index(r[x])
        if status[i, j]:
            raise InvalidInputError(
                f"Expected one case per ({x}, {y}) cell, got several: sweep only these two."
            )
        status[i, j] = r["status"]
        if r["status"] == "solved":
            grid[i, j] = r["R_delta"]
    fig = new_figure((max(5.5, 2.6 + 0.55 * len(xs)), max(3.4, 1.8 + 0.45 * len(ys))))
    ax = fig.add_subplot()
    ax.imshow(np.ones_like(grid), cmap="Greys", vmin=0, vmax=4, origin="lower", aspect="auto")
    image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap="viridis")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if status[i, j] != "solved":
                ax.text(
                    j,
                    i,
                    "x" if status[i, j] == "infeasible" else "!",
                    ha="center",
                    va="center",
                    color="0.3",
                    fontsize=8,
                )
    ax.set_xticks(
        range(len(xs)),
        [f"{v:.3g}" if isinstance(v, float) else str(v) for v in xs],
        rotation=60 if len(xs) > 8 else 0,
        fontsize=7,
    )
    ax.set_yticks(
        range(len(ys)), [f"{v:.3g}" if isinstance(v, float) else str(v) for v in ys], fontsize=7
    )
    ax.set_xlabel(label(x))
    ax.set_ylabel(label(y))
    when = " at the earliest $T_f$" if rows and "earliest_T_f" in rows[0] else ""
    ax.set_title(
        f"Certified control radius $R_\\delta${when} over {len(rows)} cases\n"
        "grey x: infeasible, grey !: other status",
        fontsize=9,
    )
    if np.isfinite(grid).any():
        fig.colorbar(image, ax=ax, label="$R_\\delta$ [N]")
    return _save(fig, path)


def earliest_curve(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    radius: str = RADIUS,
    others: Sequence[str] = (),
    grid: bool = True,
) -> Path:
    """Earliest guaranteed ``T_f`` (s) against ``radius``: one curve per value of ``others``
    (other swept columns), one marker per case: ``grid`` says whether the radii are swept
    grid values or Monte Carlo draws (the title says which).

    No line joins the markers: the earliest time is searched on the time grid at each radius,
    and nothing is known between two radii but that it lies between their two times.
    """
    if not rows or "earliest_T_f" not in rows[0]:
        raise InvalidInputError("Expected a table of a campaign run with --earliest.")
    _values(rows, radius)
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in others), []).append(r)
    fig = new_figure((7.0, 4.2))
    ax = fig.add_subplot()
    top = max((r["T_f"] for r in rows if np.isfinite(r["T_f"])), default=1.0)
    for name, members in sorted(groups.items()):
        members = sorted(members, key=lambda r: r[radius])
        rad = np.array([r[radius] for r in members], dtype=float)
        t = np.array([r["earliest_T_f"] for r in members], dtype=float)
        text = (
            ", ".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in zip(others, name, strict=True)
            )
            or "earliest $T_f$"
        )
        (line,) = ax.plot(rad, t, "o", ms=4, label=text)
        missing = ~np.isfinite(t)
        if missing.any():
            ax.plot(rad[missing], np.full(missing.sum(), top), "x", color=line.get_color())
    ax.set_xlabel(label(radius))
    ax.set_ylabel("earliest guaranteed $T_f$ [s]")
    missing = sum(not np.isfinite(r["earliest_T_f"]) for r in rows)
    note = f"; x: {missing} with none feasible up to {top:g} s" if missing else ""
    kind = "grid cases" if grid else "Monte Carlo draws"
    ax.set_title(
        f"Earliest guaranteed interception time, {len(rows)} {kind}{note}\n"
        "(times on the search grid; no interpolation between the radii)",
        fontsize=9,
    )
    times = np.array([r["earliest_T_f"] for r in rows], dtype=float)
    if np.all(np.mod(times[np.isfinite(times)], 1.0) == 0):  # whole seconds: no 0.2 s ticks
        from matplotlib.ticker import MaxNLocator

        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    if others:  # one series needs no legend: the axis label says what it is
        fig.legend(loc="outside right upper", fontsize=7)
    return _save(fig, path)


def save_figures(
    directory: str | Path, rows: Sequence[Mapping[str, Any]], swept: Sequence[str]
) -> list[Path]:
    """The figures that apply to a campaign: the map for two swept parameters, the curve for
    an ``--earliest`` campaign sweeping the orientation radius."""
    directory = Path(directory)
    written = []
    if len(swept) == 2:
        written.append(feasibility_map(rows, swept[0], swept[1], directory / "feasibility.png"))
    if rows and "earliest_T_f" in rows[0] and RADIUS in rows[0]:
        others = [k for k in swept if k != RADIUS]
        path = directory / "earliest.png"
        written.append(earliest_curve(rows, path, RADIUS, others, grid=RADIUS in swept))
    return written

"""Figures of a campaign table (PNG; matplotlib is optional: ``pip install rgocp[plot]``).

- :func:`feasibility_map`: over two swept parameters, the certified radius ``R_delta`` of the
  solved cases as colour, the unsolved cells grey and marked with their status;
- :func:`earliest_curve`: the earliest guaranteed interception time against the uncertainty
  radius (one curve per value of any other swept parameter), cases with no feasible time up to
  the searched limit marked at the top.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError, SolverNotAvailableError

__all__ = ["RADIUS", "earliest_curve", "feasibility_map", "save_figures"]

#: The uncertainty radius the earliest-T_f curve is drawn against.
RADIUS = "target.orientation_radius"


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise SolverNotAvailableError(
            "Campaign figures need matplotlib: pip install rgocp[plot]."
        ) from exc
    return plt


def _values(rows: Sequence[Mapping[str, Any]], key: str) -> list[Any]:
    if not rows or key not in rows[0]:
        raise InvalidInputError(f"Expected the table to have the column `{key}`.")
    return sorted({r[key] for r in rows})


def feasibility_map(rows: Sequence[Mapping[str, Any]], x: str, y: str, path: str | Path) -> Path:
    """Heat map of ``R_delta`` (N) over the swept ``x`` and ``y``; unsolved cells grey.

    Each (x, y) cell must hold one case (sweep exactly these two parameters).
    """
    plt = _pyplot()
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
    fig, ax = plt.subplots(
        figsize=(max(4.8, 1.6 + 0.55 * len(xs)), max(3.0, 1.2 + 0.45 * len(ys))), dpi=120
    )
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
        rotation=60,
        fontsize=7,
    )
    ax.set_yticks(
        range(len(ys)), [f"{v:.3g}" if isinstance(v, float) else str(v) for v in ys], fontsize=7
    )
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    when = " at the earliest T_f" if rows and "earliest_T_f" in rows[0] else ""
    ax.set_title(f"certified R_delta (N){when}; x: infeasible, !: other status", fontsize=9)
    if np.isfinite(grid).any():
        fig.colorbar(image, ax=ax, label="R_delta (N)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def earliest_curve(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    radius: str = RADIUS,
    others: Sequence[str] = (),
    connect: bool = True,
) -> Path:
    """Earliest guaranteed ``T_f`` (s) against ``radius``: one curve per value of ``others``
    (other swept columns), points only with ``connect=False`` (Monte Carlo draws)."""
    plt = _pyplot()
    if not rows or "earliest_T_f" not in rows[0]:
        raise InvalidInputError("Expected a table of a campaign run with --earliest.")
    _values(rows, radius)
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in others), []).append(r)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    top = max((r["T_f"] for r in rows if np.isfinite(r["T_f"])), default=1.0)
    for label, members in sorted(groups.items()):
        members = sorted(members, key=lambda r: r[radius])
        rad = np.array([r[radius] for r in members], dtype=float)
        t = np.array([r["earliest_T_f"] for r in members], dtype=float)
        name = (
            ", ".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                for k, v in zip(others, label, strict=True)
            )
            or "earliest T_f"
        )
        (line,) = ax.plot(rad, t, "o-" if connect else "o", ms=3, label=name)
        missing = ~np.isfinite(t)
        if missing.any():
            ax.plot(rad[missing], np.full(missing.sum(), top), "x", color=line.get_color())
    ax.set_xlabel(f"{radius} (rad)")
    ax.set_ylabel("earliest guaranteed T_f (s)")
    missing = sum(not np.isfinite(r["earliest_T_f"]) for r in rows)
    note = f"; x: {missing} with none feasible up to {top:g} s" if missing else ""
    ax.set_title(f"earliest guaranteed interception{note}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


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
        written.append(earliest_curve(rows, path, RADIUS, others, connect=RADIUS in swept))
    return written

"""Benchmark of the RG-OCP solvers on the paper's problem (section VII) against an IPOPT NLP.

The problem is built once from the built-in scenario ``paper`` (its target tube is timed on its
own, outside the table). In one process, after one warm-up run each, K runs of:

- ``convex``: :class:`~rgocp.ocp.convex.ConvexRGOCP` built and solved (cvxpy compiles the
  program on its first solve, which is part of "solve");
- ``convex re-solve``: one program built beforehand, re-solved with the target vertices moved by
  a small random shift (DPP: no rebuild, no recompilation);
- ``scp``: :class:`~rgocp.ocp.scp.SCPRGOCP` built and solved (the solve includes its start,
  the convex program);
- ``ipopt nlp``: the paper's NLP of :func:`~rgocp.ocp.nlp.solve_nlp` (velocity limits on the
  samples), and the same NLP with rgocp's exact whole-set velocity limits.

The IPOPT rows need CasADi (``pip install rgocp[nlp]``); without it they are left out and the
other rows still run.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..checks import as_positive_int
from ..errors import SolverNotAvailableError
from ..ocp import RGOCP, SCPRGOCP, ConvexRGOCP
from ..ocp.nlp import solve_nlp
from .reach import _blas_limit

__all__ = [
    "BASELINE",
    "COLUMNS",
    "NOTES",
    "OCPRow",
    "format_table",
    "notes",
    "paper_problem",
    "run",
]

#: Method name of the baseline row, whose total time the ratios divide.
BASELINE = "ipopt nlp (paper)"

COLUMNS = (
    "method",
    "backend",
    "build ms",
    "solve ms",
    "total median ms",
    "total min ms",
    "total max ms",
    "iterations",
    "status",
    "cost",
    "R_delta",
    "ratio vs ipopt",
)

#: Shift of each target vertex coordinate in the re-solve runs, uniform in +-SHIFT, m.
SHIFT = 0.005

#: Targets to print beside the table.
NOTES = (
    "targets: convex first solve < 25 ms, convex re-solve < 8 ms, scp < 100 ms; "
    "the paper reports 2658 ms for its NLP (i5-4300U).",
    "ratio = ipopt nlp (paper) median total / row median total.",
    "ipopt nlp (paper) limits the velocity on the 32 samples only (the paper's relaxation), "
    "looser than rgocp's limit for every control of the set, hence a slightly lower cost; "
    "ipopt nlp (whole set) uses rgocp's exact limit and reaches the convex optimum.",
    "convex re-solve: timed on targets moved by up to "
    f"{1e3 * SHIFT:g} mm per coordinate; its cost is the re-solve on the paper's target.",
)


@dataclass(frozen=True)
class OCPRow:
    """One line of the table.

    Attributes
    ----------
    method, backend : str
    build_ms, solve_ms : ndarray, shape (K,)
        Build and solve wall times of each timed run, ms.
    iterations : int
        Convex solves (SCP) or IPOPT iterations, of the last run.
    cost : float
        Optimal cost on the paper's target.
    R_delta : float
        Radius of the control ball, N.
    status : str
    """

    method: str
    backend: str
    build_ms: np.ndarray
    solve_ms: np.ndarray
    iterations: int
    cost: float
    R_delta: float
    status: str

    @property
    def total_ms(self) -> np.ndarray:
        """Build plus solve of each run, ms, shape (K,)."""
        return self.build_ms + self.solve_ms


def paper_problem() -> tuple[RGOCP, float]:
    """The paper's RG-OCP from the built-in scenario, and the time to build it (tube), ms."""
    from .. import scenario

    start = time.perf_counter()
    _, problem = scenario.build(scenario.load("paper_prism"))  # the paper's own chain
    return problem, 1e3 * (time.perf_counter() - start)


class _Timed(NamedTuple):
    """One timed run: wall times, s, and what it found."""

    build_s: float
    solve_s: float
    status: str
    cost: float
    R_delta: float
    iterations: int


def _measure(method: str, backend: str, once: Callable[[], _Timed], repeat: int) -> OCPRow:
    """Warm up, then time ``repeat`` runs; the status lists every status met, if not all solved."""
    once()  # warm-up: imports, caches, first-call allocations
    runs = [once() for _ in range(repeat)]
    statuses = sorted({r.status for r in runs})
    last = runs[-1]
    return OCPRow(
        method,
        backend,
        1e3 * np.array([r.build_s for r in runs]),
        1e3 * np.array([r.solve_s for r in runs]),
        last.iterations,
        last.cost,
        last.R_delta,
        ",".join(statuses),
    )


def _built(factory: Callable[[], ConvexRGOCP | SCPRGOCP]) -> Callable[[], _Timed]:
    """A run that builds the solver object (timed as build) and calls its ``solve``."""

    def once() -> _Timed:
        start = time.perf_counter()
        solver = factory()
        middle = time.perf_counter()
        result = solver.solve()
        end = time.perf_counter()
        return _Timed(
            middle - start,
            end - middle,
            result.status,
            result.cost,
            result.R_delta,
            result.iterations,
        )

    return once


def _resolve_row(problem: RGOCP, repeat: int, rng: np.random.Generator) -> OCPRow:
    program = ConvexRGOCP(problem)
    program.solve()
    vertices = problem.target_vertices

    def once() -> _Timed:
        moved = vertices + rng.uniform(-SHIFT, SHIFT, vertices.shape)
        start = time.perf_counter()
        result = program.solve(target_vertices=moved)
        return _Timed(
            0.0, time.perf_counter() - start, result.status, result.cost, result.R_delta, 1
        )

    row = _measure("convex re-solve", "clarabel", once, repeat)
    back = program.solve(target_vertices=vertices)  # untimed: the cost on the paper's target
    return dataclasses.replace(row, cost=back.cost, R_delta=back.R_delta)


def _nlp_run(problem: RGOCP, whole_set: bool) -> Callable[[], _Timed]:
    def once() -> _Timed:
        out = solve_nlp(problem, whole_set=whole_set)
        return _Timed(
            out["build_s"],
            out["solve_s"],
            out["status"],
            out["cost"],
            out["R_delta"],
            out["iterations"],
        )

    return once


def run(repeat: int = 5, problem: RGOCP | None = None, seed: int = 0) -> list[OCPRow]:
    """Time every method on one problem, in one process.

    Parameters
    ----------
    repeat : int, optional
        Timed runs of each method, after one warm-up run.
    problem : RGOCP, optional
        The problem (default :func:`paper_problem`).
    seed : int, optional
        Seed of the re-solve shifts.

    Returns
    -------
    list of OCPRow
        convex, convex re-solve, scp, then the two IPOPT rows when CasADi is installed.
    """
    repeat = as_positive_int(repeat, "repeat")
    if problem is None:
        problem, _ = paper_problem()
    rng = np.random.default_rng(seed)
    context, _ = _blas_limit()
    with context:
        rows = [
            _measure("convex", "clarabel", _built(lambda: ConvexRGOCP(problem)), repeat),
            _resolve_row(problem, repeat, rng),
            _measure("scp", "clarabel", _built(lambda: SCPRGOCP(problem)), repeat),
        ]
        try:
            rows.append(_measure(BASELINE, "ipopt", _nlp_run(problem, False), repeat))
        except SolverNotAvailableError:
            return rows
        rows.append(_measure("ipopt nlp (whole set)", "ipopt", _nlp_run(problem, True), repeat))
    return rows


def notes(rows: Sequence[OCPRow]) -> list[str]:
    """The notes to print under the table, with the reason when the IPOPT rows are missing."""
    if any(row.method == BASELINE for row in rows):
        return list(NOTES)
    return [
        "ipopt rows skipped: CasADi is not installed (pip install rgocp[nlp]).",
        NOTES[0],
        NOTES[-1],
    ]


def format_table(rows: Sequence[OCPRow]) -> str:
    """A markdown table; times are medians except the min and max columns.

    The ratio is the baseline's median total over the row's, "-" without the baseline row.
    """
    baseline = next((row for row in rows if row.method == BASELINE), None)
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "|".join("---" if i < 2 else "---:" for i in range(len(COLUMNS))) + "|",
    ]
    for row in rows:
        total = float(np.median(row.total_ms))
        ratio = "-" if baseline is None else f"{np.median(baseline.total_ms) / total:.1f}"
        cells = (
            row.method,
            row.backend,
            f"{np.median(row.build_ms):.2f}",
            f"{np.median(row.solve_ms):.2f}",
            f"{total:.2f}",
            f"{row.total_ms.min():.2f}",
            f"{row.total_ms.max():.2f}",
            str(row.iterations),
            row.status,
            f"{row.cost:.10f}",
            f"{row.R_delta:.8f}",
            ratio,
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

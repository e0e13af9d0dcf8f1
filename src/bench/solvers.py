"""Solver comparison on the convex RG-OCP: every installed backend, checked, at several sizes.

For each size ``N:M`` the paper scenario's problem is rebuilt with ``N`` intervals of
``dt = T_f / N`` over its fixed horizon ``T_f`` (30 s) and ``M`` control directions from
``sphere_cover(M)``. The target polytope at ``T_f`` does not depend on ``N``, so the scenario's
tube is built once. Each backend of :mod:`rgocp.ocp.registry` is then timed end to end, one
warm-up and K runs of: build the program, solve it, assemble the result. ``solver ms`` is the
solver's own setup and solve inside that (qpsolvers' or cvxpy's report).

No answer is trusted: :func:`~rgocp.ocp.residuals.residuals` recomputes every constraint's
violation from the returned ``(u, R, mu)``, and :func:`rgocp.bench.verdict.judge` compares each
answer with the consensus answer of its own program (the certified families tighten every row
by their declared margin, the IPOPT baseline by nothing) and with the other program's, at a
cost window widened by the margin's price. ``verified`` is ``yes`` only for a solved status, a
residual within ``1e-6`` and a cost and controls within those windows; a solver that reports
success otherwise is marked ``WRONG``. ``reference`` names the answer a row was judged against;
``margin-free diff`` is the cost against the margin-free (IPOPT) answer: the price of the
certificate.

``--forms`` runs each containment form (``sampled``, ``facets``, ``exact``) as its own block;
IPOPT takes part in the sampled form only, the one it poses. After the table, a summary per
form and backend gives the success rate (verified rows over attempted ones) and shifted
geometric means of the runtime and of the residual, as qpbenchmark defines them
(:func:`summarize`).

Each (backend, size) cell runs in a forked child process with a time limit, so that a solver
that hangs or crashes costs one cell, not the run; a backend that times out is skipped at the
larger sizes.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np

from ..checks import as_positive_int
from ..errors import InvalidInputError
from ..ocp import RGOCP
from ..ocp.registry import available_backends, get_backend, missing_backends
from ..ocp.residuals import residuals
from ..ocp.resolve import Answer
from ..ocp.solve import make_solver
from ..progress import bar_shown, progress_bar
from .metrics import normalized, shifted_geometric_mean, success_rate
from .verdict import (
    TOL_COST,
    TOL_RESIDUAL,
    TOL_U,
    Candidate,
    declared_margin,
    judge,
    solved_form,
)

__all__ = [
    "COLUMNS",
    "FORMS",
    "RUNTIME_SHIFT_S",
    "SIZES",
    "SUMMARY_COLUMNS",
    "TOL_COST",
    "TOL_RESIDUAL",
    "TOL_U",
    "SolverRow",
    "format_summary",
    "format_table",
    "main",
    "plot_scaling",
    "problem_of_size",
    "run",
    "shifted_geometric_mean",
    "summarize",
]

#: Default sizes (N intervals, M directions).
SIZES = ((30, 32), (100, 64), (300, 128))
#: Translation of the target in the re-solve runs, each coordinate uniform in +-SHIFT, m.
SHIFT = 0.005
#: The containment forms ``--forms`` takes.
FORMS = ("sampled", "facets", "exact")
#: Shift of the runtime's shifted geometric mean, s: qpbenchmark's ``sh = 10`` on runtimes in
#: seconds, with a failed cell counted at the time limit.
RUNTIME_SHIFT_S = 10.0
#: Shift of the residual's shifted geometric mean (qpbenchmark's 10 on its primal residuals),
#: with a failed cell counted at :data:`TOL_RESIDUAL`.
RESIDUAL_SHIFT = 10.0

COLUMNS = (
    "N:M",
    "form",
    "method",
    "backend",
    "build ms",
    "solve ms",
    "total ms",
    "total min ms",
    "total max ms",
    "solver ms",
    "x fastest",
    "x ipopt",
    "re-solve ms",
    "iterations",
    "status",
    "cost",
    "R_delta",
    "margin",
    "reference",
    "cost diff",
    "cost window",
    "margin-free diff",
    "u diff",
    "max residual",
    "certified",
    "verified",
    "runs",
    "note",
)


@dataclass(frozen=True)
class SolverRow:
    """One backend at one size.

    Attributes
    ----------
    N, M : int
        Intervals and control directions.
    form : str
        The containment form the problem asked for (``problem.containment``).
    backend : str
        Registry name (``"qp:piqp"``, ``"cvxpy:clarabel"``, ...).
    status : str
        The result's status, or ``"timeout"`` / ``"error"`` / ``"skipped"``.
    build_ms, solve_ms, total_ms, solver_ms : ndarray, shape (K,)
        Per timed run, ms.
    resolve_ms : ndarray, shape (K,)
        End-to-end re-solves of the last built program with the target translated by up
        to :data:`SHIFT` in each coordinate (only vectors change), ms.
    iterations : int or None
        Solver iterations, when reported.
    cost, R_delta : float
        Cost recomputed from ``(u, R)``, and the radius.
    margin : float
        The backend's declared relative margin (:func:`~rgocp.bench.verdict.declared_margin`).
    reference : str
        The backend whose answer the row was judged against.
    cost_diff, u_diff : float
        Relative cost difference and largest control difference against ``reference``.
    cost_window : tuple of float
        The allowed range of ``cost_diff`` (:mod:`rgocp.bench.verdict`).
    margin_free_diff : float
        Relative cost difference against the cheapest margin-free answer, NaN without one.
    certified : bool or None
        The result's exact re-check (None without a result).
    residual : float
        Largest constraint violation; ``worst`` names its family.
    worst : str
    verified : str
        ``"yes"``, ``"no"`` (not solved) or ``"WRONG"`` (solved, but the check fails).
    note : str
        Why a row is not verified, or what else to know.
    fastest_solver_ms : float
        The smallest median ``solver ms`` of any verified backend at this size.
    """

    N: int
    M: int
    form: str
    backend: str
    status: str
    build_ms: np.ndarray
    solve_ms: np.ndarray
    total_ms: np.ndarray
    solver_ms: np.ndarray
    resolve_ms: np.ndarray = dataclasses.field(default_factory=lambda: np.array([]))
    iterations: int | None = None
    cost: float = float("nan")
    R_delta: float = float("nan")
    margin: float = float("nan")
    reference: str = ""
    cost_diff: float = float("nan")
    cost_window: tuple[float, float] = (float("nan"), float("nan"))
    margin_free_diff: float = float("nan")
    certified: bool | None = None
    u_diff: float = float("nan")
    residual: float = float("nan")
    worst: str = ""
    verified: str = "no"
    note: str = ""
    fastest_solver_ms: float = float("nan")
    ipopt_ms: float = float("nan")
    answer: Answer | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def method(self) -> str:
        """``"nlp"`` for the IPOPT baseline, else ``"convex"`` (the exact program)."""
        return "nlp" if self.backend.startswith("nlp:") else "convex"

    @property
    def size(self) -> int:
        """``N * M``."""
        return self.N * self.M

    @property
    def median_ms(self) -> float:
        """Median end-to-end time, ms (NaN without a run)."""
        return float(np.median(self.total_ms)) if self.total_ms.size else float("nan")

    def as_dict(self) -> dict[str, Any]:
        """The table's columns as plain values."""

        def median(values: np.ndarray) -> float:
            return float(np.median(values)) if values.size else float("nan")

        total = median(self.total_ms)
        return {
            "N:M": f"{self.N}:{self.M}",
            "form": self.form,
            "method": self.method,
            "backend": self.backend,
            "build ms": median(self.build_ms),
            "solve ms": median(self.solve_ms),
            "total ms": total,
            "total min ms": float(np.min(self.total_ms)) if self.total_ms.size else math.nan,
            "total max ms": float(np.max(self.total_ms)) if self.total_ms.size else math.nan,
            "solver ms": median(self.solver_ms),
            "x fastest": total / self.fastest_solver_ms,
            "x ipopt": self.ipopt_ms / total,
            "re-solve ms": median(self.resolve_ms),
            "iterations": self.iterations,
            "status": self.status,
            "cost": self.cost,
            "R_delta": self.R_delta,
            "margin": self.margin,
            "reference": self.reference,
            "cost diff": self.cost_diff,
            "cost window": _window(self.cost_window),
            "margin-free diff": self.margin_free_diff,
            "u diff": self.u_diff,
            "max residual": self.residual,
            "certified": self.certified,
            "verified": self.verified,
            "runs": int(self.total_ms.size),
            "note": self.note,
        }


def _window(window: tuple[float, float]) -> str:
    low, high = window
    return "" if math.isnan(low) else f"{low:.1e} to {high:.1e}"


def problem_of_size(base: RGOCP, N: int, M: int) -> RGOCP:
    """``base`` over its horizon ``T_f = N_base dt_base`` with ``N`` intervals, ``M`` directions.

    The target vertices and endpoint at ``T_f`` are kept: they do not depend on ``N``.
    """
    N = as_positive_int(N, "N")
    M = as_positive_int(M, "M", 4)
    horizon = base.N * base.dt
    return dataclasses.replace(base, N=N, dt=horizon / N, directions=M)


def _cell(problem: RGOCP, backend: str, repeat: int, budget_s: float) -> dict[str, Any]:
    """Warm-up, then ``repeat`` timed runs (1 if the warm-up exceeded ``budget_s``)."""
    start = perf_counter()
    make_solver(problem, backend).solve()
    runs = repeat if perf_counter() - start <= budget_s else 1
    times: dict[str, list[float]] = {"build": [], "solve": [], "total": [], "solver": []}
    for _ in range(runs):
        solver = make_solver(problem, backend)
        result = solver.solve()
        for key in times:
            times[key].append(result.timings_ms[key])
    answer = solver.answer
    resolve = []
    rng = np.random.default_rng(0)
    for _ in range(runs):
        # A translation: the hull keeps its vertices, so a program built for them takes it.
        moved = problem.target_vertices + rng.uniform(-SHIFT, SHIFT, 3)
        resolve.append(solver.solve(target_vertices=moved).timings_ms["total"])
    times["resolve"] = resolve
    return {
        "times": {k: np.array(v) for k, v in times.items()},
        "status": result.status,
        "reason": result.reason,
        "certified": bool(result.certified),
        "iterations": solver.solver_iterations,
        "answer": None if answer is None else tuple(answer),
    }


def _child(conn: Any, problem: RGOCP, backend: str, repeat: int, budget_s: float) -> None:
    # Solvers' C code may print (HiGHS prints a banner): the table must not carry it. The
    # results travel through the pipe, so the child's standard output can go.
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    try:
        conn.send(("ok", _cell(problem, backend, repeat, budget_s)))
    except Exception as exc:  # reported as the cell's status, not raised
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _isolated(
    problem: RGOCP, backend: str, repeat: int, budget_s: float, timeout_s: float | None
) -> tuple[str, Any]:
    """Run a cell in a forked child (or in process without a timeout or without fork)."""
    if timeout_s is None or "fork" not in multiprocessing.get_all_start_methods():
        try:
            return "ok", _cell(problem, backend, repeat, budget_s)
        except Exception as exc:
            return "error", f"{type(exc).__name__}: {exc}"
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_child, args=(send, problem, backend, repeat, budget_s))
    child.start()
    send.close()
    outcome: tuple[str, Any] = ("timeout", f"no answer within {timeout_s:g} s")
    if receive.poll(timeout_s):
        try:
            outcome = receive.recv()
        except EOFError:
            outcome = ("error", "the solver process died (crash)")
    child.join(1.0)
    if child.is_alive():
        child.kill()
        child.join()
    return outcome


def run(
    scenario: str = "paper_prism",
    sizes: Sequence[tuple[int, int]] = SIZES,
    repeat: int = 5,
    backends: Sequence[str] | None = None,
    *,
    forms: Sequence[str] | None = None,
    timeout_s: float | None = 300.0,
    budget_s: float = 10.0,
    progress: Callable[[str], None] | None = None,
    show_bar: bool = False,
) -> list[SolverRow]:
    """Time and check every backend at every size.

    Parameters
    ----------
    scenario : str
        A scenario for :func:`rgocp.scenario.load` (a built-in name or a TOML file).
    sizes : sequence of (N, M)
    repeat : int
        Timed runs per cell, after one warm-up.
    backends : sequence of str, optional
        Registry names; all installed ones by default. Those that cannot take the problem
        (QP backends on a ball control set or with obstacles, IPOPT on a form other than the
        sampled one) are listed as skipped.
    forms : sequence of {"sampled", "facets", "exact"}, optional
        Containment forms, each run as its own block; the scenario's own by default.
    timeout_s : float or None
        Time limit of one cell (warm-up and runs), s; None runs in process without a limit.
    budget_s : float
        A cell whose warm-up takes longer than this gets one timed run instead of ``repeat``.
    progress : callable, optional
        Called with a line of text after each cell.
    show_bar : bool
        A progress bar over the cells on stderr (tqdm, the extra ``progress``; nothing
        without it).

    Returns
    -------
    list of SolverRow
    """
    from .. import scenario as scenarios

    repeat = as_positive_int(repeat, "repeat")
    sizes = [_size(item) for item in sizes]
    names = available_backends() if backends is None else [get_backend(b).name for b in backends]
    _, base = scenarios.build(scenarios.load(scenario))
    forms = [base.containment] if forms is None else [_form(f) for f in forms]
    rows: list[SolverRow] = []
    dropped: dict[tuple[str, str], str] = {}
    empty = np.array([])
    total = len(forms) * len(sizes) * len(names)
    with progress_bar(total, "rgocp bench", enabled=show_bar) as bar:
        for form in forms:
            for N, M in sizes:
                problem = problem_of_size(base, N, M).replace(containment=form)
                cells: list[SolverRow] = []
                for name in names:
                    bar.set_postfix_str(f"{form} {N}:{M} {name}")
                    note = dropped.get((form, name)) or _unsupported(problem, name)
                    if note is not None:
                        cells.append(
                            SolverRow(
                                N, M, form, name, "skipped", empty, empty, empty, empty, note=note
                            )
                        )
                    else:
                        kind, payload = _isolated(problem, name, repeat, budget_s, timeout_s)
                        if kind == "timeout":
                            dropped[(form, name)] = f"{_DROPPED} at {N}:{M}"
                        if kind != "ok":
                            cells.append(
                                SolverRow(
                                    N, M, form, name, kind, empty, empty, empty, empty, note=payload
                                )
                            )
                        else:
                            cells.append(_row(problem, N, M, name, payload))
                        if progress is not None:
                            last = cells[-1]
                            progress(
                                f"{form} {N}:{M} {name}: {last.status}, {last.median_ms:.1f} ms"
                            )
                    bar.update()
                rows += _checked(problem, cells)
    return rows


def _form(form: object) -> str:
    if form not in FORMS:
        raise InvalidInputError(
            f"Expected each of `forms` to be one of {', '.join(FORMS)}, got {form!r}."
        )
    return str(form)


def _unsupported(problem: RGOCP, name: str) -> str | None:
    """Why ``name`` cannot take ``problem`` (its family's check, or another form), else None."""
    form = solved_form(name, problem)
    if form != problem.containment:
        return f"skipped: {name} poses the {form} form only"
    return get_backend(name).formulation.supports(problem)


def _size(item: object) -> tuple[int, int]:
    try:
        N, M = item  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"Expected each of `sizes` to be a pair (N, M), got {item!r}."
        ) from exc
    return as_positive_int(N, "N"), as_positive_int(M, "M", 4)


def _row(problem: RGOCP, N: int, M: int, name: str, payload: dict[str, Any]) -> SolverRow:
    t = payload["times"]
    answer = None if payload["answer"] is None else Answer(*payload["answer"])
    fields: dict[str, Any] = {}
    if answer is not None:
        check = residuals(problem, answer.u, answer.R, answer.mu, answer.x)
        fields = {
            "R_delta": answer.R,
            "residual": check.max,
            "worst": check.worst,
            "cost": problem.cost(answer.u, answer.R),
        }
    note = "" if payload["status"] == "solved" else payload["reason"]
    return SolverRow(
        N,
        M,
        problem.containment,
        name,
        payload["status"],
        t["build"],
        t["solve"],
        t["total"],
        t["solver"],
        resolve_ms=t["resolve"],
        iterations=payload["iterations"],
        note=note,
        answer=answer,
        margin=declared_margin(name),
        certified=payload.get("certified"),
        **fields,
    )


def _checked(problem: RGOCP, cells: list[SolverRow]) -> list[SolverRow]:
    """Judge each answer (:func:`rgocp.bench.verdict.judge`) and decide ``verified``."""
    answered = [r for r in cells if r.answer is not None]
    verdicts = judge(
        problem,
        [Candidate(r.backend, r.status, r.answer, r.residual, r.worst, r.margin) for r in answered],
    )
    judged = {id(r): v for r, v in zip(answered, verdicts, strict=True)}
    out = []
    for r in cells:
        v = judged.get(id(r))
        if v is None:
            out.append(r)
            continue
        note = "; ".join(v.failures) if v.failures else r.note
        if r.status != "solved" and r.note:
            note = f"{r.note}; {note}" if v.failures else r.note
        out.append(
            dataclasses.replace(
                r,
                reference=v.reference,
                cost_diff=v.cost_diff,
                cost_window=v.cost_window,
                margin_free_diff=v.margin_free_diff,
                u_diff=v.u_diff,
                verified=v.verified,
                note=note,
            )
        )
    solver_times = [float(np.median(r.solver_ms)) for r in out if r.verified == "yes"]
    fastest = min((t for t in solver_times if np.isfinite(t)), default=float("nan"))
    ipopt = [r.median_ms for r in out if r.backend == "nlp:ipopt" and r.verified == "yes"]
    baseline = ipopt[0] if ipopt else float("nan")
    return [dataclasses.replace(r, fastest_solver_ms=fastest, ipopt_ms=baseline) for r in out]


#: The note of a cell skipped because its backend timed out at a smaller size.
_DROPPED = "skipped: timed out"

#: Columns of :func:`summarize`.
SUMMARY_COLUMNS = (
    "form",
    "backend",
    "cells",
    "success %",
    "runtime shm ms (sh 10 s)",
    "runtime x best (sh 10 s)",
    "runtime shm ms (sh 1 ms)",
    "runtime x best (sh 1 ms)",
    "residual x best (sh 10)",
)


def summarize(rows: Sequence[SolverRow], time_limit_s: float = 300.0) -> list[dict[str, Any]]:
    """Success rate and shifted geometric means per form and backend, as qpbenchmark's.

    Parameters
    ----------
    rows : sequence of SolverRow
        A run's rows; skipped cells are left out (not attempted), except those of a backend
        dropped after a timeout, which count as failed.
    time_limit_s : float
        The runtime a failed (not verified) cell counts at, s: the run's time limit.

    Returns
    -------
    list of dict
        One record per (form, backend) with an attempted cell, keyed by
        :data:`SUMMARY_COLUMNS`: ``success %`` is the verified cells over the attempted ones;
        a runtime is a cell's median end-to-end time; the means are
        :func:`~rgocp.bench.metrics.shifted_geometric_mean` with qpbenchmark's shift (10 s,
        failures at the time limit) and with 1 ms, and of the residual with shift 10 (failures
        at :data:`TOL_RESIDUAL`); ``x best`` divides by the best backend's of the same form.
    """
    groups: dict[tuple[str, str], list[SolverRow]] = {}
    for r in rows:
        # A backend dropped after a timeout failed those sizes too; other skips were not tried.
        if r.status != "skipped" or r.note.startswith(_DROPPED):
            groups.setdefault((r.form, r.backend), []).append(r)
    records = []
    for (form, backend), own in groups.items():
        ok = [r.verified == "yes" for r in own]
        seconds = [
            r.median_ms / 1e3 if good else time_limit_s for r, good in zip(own, ok, strict=True)
        ]
        residual = [r.residual if good else TOL_RESIDUAL for r, good in zip(own, ok, strict=True)]
        records.append(
            {
                "form": form,
                "backend": backend,
                "cells": len(own),
                "success %": success_rate(ok),
                "runtime shm ms (sh 10 s)": 1e3 * shifted_geometric_mean(seconds, RUNTIME_SHIFT_S),
                "runtime shm ms (sh 1 ms)": 1e3 * shifted_geometric_mean(seconds, 1e-3),
                "residual": shifted_geometric_mean(residual, RESIDUAL_SHIFT),
            }
        )
    for form in dict.fromkeys(rec["form"] for rec in records):
        mine = [rec for rec in records if rec["form"] == form]
        for column, ratio in (
            ("runtime shm ms (sh 10 s)", "runtime x best (sh 10 s)"),
            ("runtime shm ms (sh 1 ms)", "runtime x best (sh 1 ms)"),
            ("residual", "residual x best (sh 10)"),
        ):
            scaled = normalized({rec["backend"]: rec[column] for rec in mine})
            for rec in mine:
                rec[ratio] = scaled[rec["backend"]]
    return [{c: rec[c] for c in SUMMARY_COLUMNS} for rec in records]


def format_summary(records: Sequence[dict[str, Any]]) -> str:
    """:func:`summarize`'s records as a markdown table."""
    lines = ["| " + " | ".join(SUMMARY_COLUMNS) + " |", "|" + "---|" * len(SUMMARY_COLUMNS)]
    for rec in records:
        cells = []
        for c in SUMMARY_COLUMNS:
            v = rec[c]
            if isinstance(v, float):
                v = f"{v:.0f}" if c == "success %" else (f"{v:.3g}" if "x best" in c else _ms(v))
            cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ms(value: float) -> str:
    return f"{value:.3g}" if value < 10 else f"{value:.0f}"


def _text(value: object, column: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if column.endswith("ms"):
            return f"{value:.3g}" if value < 10 else f"{value:.0f}"
        if column in ("x fastest", "x ipopt"):
            return f"{value:.2f}"
        if column in ("cost", "R_delta"):
            return f"{value:.7g}"
        return f"{value:.1e}"
    return str(value)


def format_table(rows: Sequence[SolverRow], fmt: str = "md") -> str:
    """The rows as a markdown table (``"md"``), CSV (``"csv"``) or JSON (``"json"``).

    Times are medians over the runs, except ``total min ms`` and ``total max ms``; ``x fastest``
    is the row's median total over the smallest median ``solver ms`` of a verified backend at
    the same size (the end-to-end cost of rgocp's path against the fastest bare solver);
    ``x ipopt`` is the IPOPT baseline's median total over the row's (the speed-up against the
    paper's approach, measured in the same run).
    """
    if fmt not in ("md", "csv", "json"):
        raise InvalidInputError(f"Expected `fmt` to be one of md, csv, json, got {fmt!r}.")
    records = [r.as_dict() for r in rows]
    if fmt == "json":
        clean = [
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in rec.items()
            }
            for rec in records
        ]
        return json.dumps(clean, indent=2)
    if fmt == "csv":
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        for rec in records:
            writer.writerow({k: ("" if v is None else v) for k, v in rec.items()})
        return buffer.getvalue()
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for rec in records:
        cells = [_text(rec[c], c).replace("|", "/") for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_scaling(rows: Sequence[SolverRow], path: str | Path) -> Path:
    """Log-log plot of the median end-to-end time against ``N M``, one line per backend (and
    form, when the rows hold several).

    A dotted line of slope 1 through the fastest first point shows linear growth. Needs
    matplotlib (``pip install rgocp[plot]``).
    """
    from ..figure import new_figure, save_figure

    fig = new_figure((7.5, 4.5))
    ax = fig.add_subplot()
    series = list(dict.fromkeys((r.form, r.backend) for r in rows))
    several_forms = len({form for form, _ in series}) > 1
    for form, name in series:
        own = sorted(
            (r for r in rows if (r.form, r.backend) == (form, name) and r.total_ms.size),
            key=lambda r: r.size,
        )
        if not own:
            continue
        x = [r.size for r in own]
        y = [r.median_ms for r in own]
        wrong = [r.verified != "yes" for r in own]
        label = f"{name} ({form})" if several_forms else name
        (line,) = ax.loglog(x, y, marker="o", label=label)
        bad = [(xi, yi) for xi, yi, w in zip(x, y, wrong, strict=False) if w]
        if bad:
            ax.loglog(*zip(*bad, strict=False), "x", color=line.get_color(), markersize=10)
    timed = [r for r in rows if r.total_ms.size]
    if timed:
        first = min(timed, key=lambda r: (r.size, r.median_ms))
        sizes = np.array(sorted({r.size for r in timed}), dtype=float)
        ax.loglog(sizes, first.median_ms * sizes / sizes[0], "k:", label="slope 1 (linear)")
    ax.set_xlabel("problem size N M (intervals x directions) [count]")
    ax.set_ylabel("median end-to-end time [ms]")
    ax.set_title("Convex RG-OCP: time against size (x: not verified)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(loc="outside right upper", fontsize=8, title="backend", title_fontsize=8)
    return save_figure(fig, path)


def _sizes(text: str) -> list[tuple[int, int]]:
    try:
        pairs = [tuple(int(v) for v in item.split(":")) for item in text.split(",") if item.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected N:M,N:M,..., got {text!r}") from exc
    if not pairs or any(len(p) != 2 or p[0] < 1 or p[1] < 4 for p in pairs):
        raise argparse.ArgumentTypeError(f"expected N:M pairs with N >= 1, M >= 4, got {text!r}")
    return [(p[0], p[1]) for p in pairs]


class _Formatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and each option's default (but None)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def main(argv: Sequence[str] | None = None, prog: str = "python -m rgocp.bench.solvers") -> int:
    """``rgocp bench [--scenario S] [--sizes N:M,...] [--repeat K] [--format F] [--plot FILE]``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=_Formatter)
    parser.add_argument("--scenario", default="paper_prism", help="built-in name or TOML file")
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=",".join(f"{N}:{M}" for N, M in SIZES),
        help="N:M pairs: N intervals over the scenario's horizon, M control directions",
    )
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per cell")
    parser.add_argument(
        "--format", choices=("md", "csv", "json"), default="md", help="table format on stdout"
    )
    parser.add_argument("--plot", default=None, help="write the log-log scaling plot (PNG) here")
    parser.add_argument(
        "--backends",
        default=None,
        help="comma-separated backend names, as `rgocp solve --solver` takes them (qp:piqp, "
        "cvxpy:clarabel, nlp:ipopt, ...; default: every installed one)",
    )
    parser.add_argument(
        "--forms",
        default=None,
        help="comma-separated containment forms (sampled, facets, exact), each its own block "
        "(default: the scenario's)",
    )
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per cell")
    args = parser.parse_args(argv)
    backends = None if args.backends is None else args.backends.split(",")
    # A bar on a terminal (tqdm installed), otherwise one line per cell, so a log shows progress.
    bar = bar_shown()
    rows = run(
        args.scenario,
        args.sizes,
        args.repeat,
        backends,
        forms=None if args.forms is None else args.forms.split(","),
        timeout_s=args.timeout,
        progress=None if bar else (lambda line: print(line, file=sys.stderr)),
        show_bar=bar,
    )
    print(format_table(rows, args.format))
    if args.format == "md":
        print("\n" + format_summary(summarize(rows, args.timeout)))
    missing = missing_backends()
    if missing and args.format == "md":
        print("\nnot installed: " + ", ".join(f"{k} ({v})" for k, v in missing.items()))
    if args.plot:
        print(f"\nplot: {plot_scaling(rows, args.plot)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The front door of the RG-OCP: pick the method and the backend, build, run, return a result.

:func:`solve` picks the method and the backend; :func:`make_solver` builds the program of one
backend of :mod:`~rgocp.ocp.registry` once (its family's :class:`~rgocp.ocp.resolve.Program`,
:data:`PROGRAMS`: what each family takes is :data:`~rgocp.ocp.registry.FAMILIES`), which
re-solves with new values. Every family returns a raw answer that the certification gate
(:mod:`~rgocp.ocp.assemble`) alone turns into a result.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import logging
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import TYPE_CHECKING, Any, Literal

from ..checks import checked_replace
from ..dynamics import LinearDynamics
from ..errors import InvalidInputError
from ..progress import log_level, verbose_logging
from ..sequential import SCPSettings
from .problem import RGOCP
from .registry import BACKENDS, DEFAULT_BACKEND, Backend, as_options, check_options, get_backend
from .result import RGOCPResult

if TYPE_CHECKING:
    from .resolve import Program

__all__ = ["AUTO_ORDER", "METHODS", "make_solver", "pick_backend", "solve", "with_exact_form"]

logger = logging.getLogger("rgocp.ocp")

#: Methods of :func:`solve`.
METHODS = ("auto", "convex", "scp")

#: The backends ``method="auto"`` tries, fastest first; the first installed one whose
#: formulation takes the problem wins (every one listed solves its convex RG-OCP exactly: the
#: conic path takes the exact containment, the QP family the facet and sampled forms, both with
#: box controls and no obstacles; cvxpy takes every case). Measured on the paper problem
#: (medians, build and solve, 2 shared cores): exact form with the lifted target (270 points),
#: conic:clarabel 20 ms against cvxpy:clarabel 55 ms (21 solves each); the paper's prism in the
#: sampled form, ``rgocp bench --sizes 30:32,100:64 --repeat 5``: qp:piqp 3.1 and 15 ms,
#: qp:clarabel 16 and 43 ms, qp:highs 24 and 103 ms, cvxpy:clarabel 53 and 90 ms.
AUTO_ORDER = (
    "conic:clarabel",
    "qp:piqp",
    "qp:clarabel",
    "qp:highs",
    "cvxpy:clarabel",
    "cvxpy:ecos",
    "cvxpy:scs",
)


def pick_backend(problem: RGOCP) -> Backend:
    """The backend ``method="auto"`` uses for a convex ``problem``: see :data:`AUTO_ORDER`."""
    for name in AUTO_ORDER:
        backend = BACKENDS[name]
        if backend.installed and backend.formulation.supports(problem) is None:
            return backend
    return get_backend("cvxpy:clarabel")  # raises with the install hint


def solve(
    problem: RGOCP,
    method: Literal["auto", "convex", "scp"] = "auto",
    solver: str | None = None,
    *,
    options: Mapping[str, Any] | None = None,
    scp: SCPSettings | Mapping[str, Any] | None = None,
    formulation: str = "auto",
    verbose: bool = False,
    callback: Callable[..., Any] | None = None,
) -> RGOCPResult:
    """Solve an RG-OCP.

    Parameters
    ----------
    problem : RGOCP
        With ``containment="auto"`` (its default) either method may return the exact form's
        answer in place of an uncertified facet one (:mod:`~rgocp.ocp.resolve`,
        :meth:`~rgocp.ocp.scp.SCPRGOCP.solve`).
    method : {"auto", "convex", "scp"}, optional
        ``"convex"``: the exact convex program (linear dynamics; obstacles with the crude RTC
        bound). ``"scp"``: sequential convex programming (any dynamics; the tighter RTC bound).
        ``"auto"``: convex for linear dynamics without obstacles; SCP otherwise (with obstacles,
        for its tighter RTC rows: both are certified, per-step or constant offsets, and both
        pose the containment the problem asks; on ``paper_obstacle`` the SCP's cost is 1.7 %
        lower, in about 3 times the CPU time: BENCHMARKS.md, "the linear SCP's containment").
    solver : str, optional
        A backend of :data:`~rgocp.ocp.registry.BACKENDS` (``"qp:piqp"``, ``"cvxpy:clarabel"``,
        ``"nlp:ipopt"``, ...), or a bare cvxpy name (``"clarabel"``, ``"SCS"``) for its
        ``cvxpy:`` entry. By default the convex method takes the first installed backend of
        :data:`AUTO_ORDER` that takes the problem; the SCP's subproblems take a ``cvxpy:``
        backend or ``conic:clarabel``, ``cvxpy:clarabel`` by default.
    options : mapping, optional
        Solver options, over the backend's defaults; every name is checked against what the
        solver takes (an unknown one raises :class:`~rgocp.errors.InvalidInputError` naming the
        valid ones). For the SCP they apply to every subproblem.
    scp : SCPSettings or mapping, optional
        Settings of the SCP loop (``max_iter``, ``trust_radius``, ...): an
        :class:`~rgocp.sequential.SCPSettings`, or a mapping of its fields over the RG-OCP's
        defaults (:data:`rgocp.ocp.scp.DEFAULT_SETTINGS`). ``method="scp"`` only.
    formulation : {"auto", "linear", "certified", "sampled"}, optional
        The SCP's formulation (:class:`~rgocp.ocp.scp.SCPRGOCP`); ``method="scp"`` only.
    verbose : bool, optional
        One log line per iteration on the ``rgocp`` loggers at INFO (DEBUG otherwise), shown on
        stderr unless the application configured :mod:`logging`. The solver's own log is not
        printed (pass its option, e.g. ``options={"verbose": True}`` for Clarabel).
    callback : callable, optional
        Refused: rgocp's SCP does not yet call one per iteration (the message says what to use).

    Returns
    -------
    RGOCPResult
        Never raises for an infeasible or unconverged problem: see ``status`` and ``reason``.
        Every answer passes the certification gate (:mod:`~rgocp.ocp.assemble`).

    Raises
    ------
    InvalidInputError
        For a bad argument: an unknown method, solver or option, a backend that cannot take the
        problem (the message says which can), SCP settings without ``method="scp"``.
    SolverNotAvailableError
        For a known backend that is not installed (with the command that installs it).
    """
    if not isinstance(problem, RGOCP):
        raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {type(problem).__name__}.")
    if method not in METHODS:
        close = difflib.get_close_matches(str(method), METHODS, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise InvalidInputError(f"Expected `method` to be one of {METHODS}, got {method!r}.{hint}")
    if callback is not None:
        raise InvalidInputError(
            "`callback` is not supported by rgocp.ocp.solve yet: a convex solve has no "
            "iterations to report, and the SCP path does not pass one on. Use verbose=True for "
            "one log line per SCP iteration, or rgocp.sequential.SCPSolver.solve(callback=...)."
        )
    if not isinstance(verbose, bool):
        raise InvalidInputError(f"Expected `verbose` to be a bool, got {verbose!r}.")
    backend = None if solver is None else get_backend(solver)
    linear = isinstance(problem.dynamics, LinearDynamics)
    if method == "auto":
        method = "convex" if linear and not problem.obstacles else "scp"
    if method != "scp" and (scp is not None or formulation != "auto"):
        raise InvalidInputError(
            f"Expected `scp` settings and `formulation` with method='scp' only, got {method!r}."
        )
    with verbose_logging(verbose):
        if method == "convex":
            chosen = pick_backend(problem) if backend is None else backend
            result = make_solver(problem, chosen.name, **as_options(chosen, options)).solve()
        else:
            result = _scp(problem, backend, options, scp, formulation, verbose)
        logger.log(
            log_level(verbose),
            "%s %s: %s (%s), cost %.6g, R_delta %.6g, %.1f ms",
            result.method,
            result.backend,
            result.status.name,
            result.reason,
            result.cost,
            result.R_delta,
            result.timings_ms.get("total", float("nan")),
        )
    return result


def _scp(
    problem: RGOCP,
    backend: Backend | None,
    options: Mapping[str, Any] | None,
    scp: SCPSettings | Mapping[str, Any] | None,
    formulation: str,
    verbose: bool,
) -> RGOCPResult:
    from . import scp as scp_module

    backend = get_backend("cvxpy:clarabel") if backend is None else backend
    if backend.family != "cvxpy" and backend.name != "conic:clarabel":
        raise InvalidInputError(
            f"Expected a cvxpy backend, or 'conic:clarabel', for method='scp' (the linear "
            "formulation's subproblems are cvxpy programs, the nonlinear ones are assembled for "
            f"Clarabel directly), got {backend.name!r}; e.g. solver='cvxpy:clarabel'."
        )
    settings = scp_module.DEFAULT_SETTINGS if scp is None else scp
    if isinstance(settings, Mapping):
        note = " (solver options go in `options`)"
        settings = checked_replace(scp_module.DEFAULT_SETTINGS, settings, "SCP setting", (), note)
    elif not isinstance(settings, SCPSettings):
        raise InvalidInputError(
            f"Expected `scp` to be an SCPSettings or a mapping of its fields, got {scp!r}."
        )
    settings = dataclasses.replace(
        settings,
        solver=backend.solver.upper(),
        solver_settings={**settings.solver_settings, **check_options(backend, options)},
        verbose=verbose or settings.verbose,
    )
    return scp_module.SCPRGOCP(problem, settings.solver, settings, formulation=formulation).solve()


#: Each family's program (module, class), imported on use: cvxpy loads with the cvxpy family
#: only, CasADi with the baseline's solve.
PROGRAMS = {
    "cvxpy": (".convex", "ConvexRGOCP"),
    "qp": (".qp", "QPRGOCP"),
    "conic": (".conic", "ConicRGOCP"),
    "nlp": (".nlp", "NLPRGOCP"),
}


def make_solver(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> Program:
    """The convex RG-OCP built once for ``backend`` (a name of
    :data:`~rgocp.ocp.registry.BACKENDS`, or a bare cvxpy alias) with the solver options
    ``settings``: its family's :class:`~rgocp.ocp.resolve.Program`, which checks them and the
    problem (raising :class:`~rgocp.errors.InvalidInputError` with the reason) and re-solves.
    A backend that is not installed raises :class:`~rgocp.errors.SolverNotAvailableError`.
    For ``containment="auto"`` the program switches to the exact form where that can certify
    (:func:`with_exact_form`).
    """
    chosen = get_backend(backend)
    module, name = PROGRAMS[chosen.family]
    program = getattr(import_module(module, __package__), name)(problem, chosen.name, **settings)
    return with_exact_form(program, settings)


def with_exact_form(program: Program, options: Mapping[str, Any] | None = None) -> Program:
    """``program``, given for ``containment="auto"`` what builds its problem's exact form
    (:attr:`~rgocp.ocp.resolve.Program.exact_form`): its own backend with ``options`` if its
    family takes it, else the first installed of :data:`AUTO_ORDER` that does, with defaults
    (``conic:clarabel`` for the QP family); the result's ``backend`` and reason say which."""
    if program.problem.auto_containment:
        program.exact_form = functools.partial(_exact_program, program.backend, dict(options or {}))
    return program


def _exact_program(own: Backend, options: dict[str, Any], exact: RGOCP) -> Program:
    if own.formulation.supports(exact) is None:
        return make_solver(exact, own.name, **options)
    return make_solver(exact, pick_backend(exact).name)

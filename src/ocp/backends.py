r"""The backends of the convex RG-OCP, built: one solver object whatever the family.

:class:`BackendSolver` (and :func:`make_solver`, :func:`solve_with`) takes a registry name of
:mod:`~rgocp.ocp.registry`, checks the problem against the family's capabilities and the options
against the solver's, builds the family's program once and re-solves it with new values:

- ``cvxpy:*``, the conic program :class:`~rgocp.ocp.ConvexRGOCP` through cvxpy (Clarabel by
  default, ECOS, SCS): every convex RG-OCP (ball controls, obstacles).
- ``qp:*``, the sparse QP :class:`~rgocp.ocp.qp.QPRGOCP` through qpsolvers (PIQP, OSQP, ProxQP,
  HiGHS, DAQP, Clarabel): box controls without obstacles only.
- ``conic:clarabel``, the exact (second-order cone) containment written straight in
  Clarabel's form (:class:`~rgocp.ocp.conic.ConicRGOCP`): box controls without obstacles.
- ``nlp:ipopt``, the baseline: the paper's problem as one NLP in CasADi, solved by IPOPT
  (:func:`~rgocp.ocp.nlp.solve_nlp`), with rgocp's whole-set velocity limits so that its optimum
  is the convex one and its answer can be checked like the others.

Every family returns a raw answer that the certification gate (:mod:`~rgocp.ocp.assemble`)
alone turns into a result. This module sits above the formulations and the registry; nothing
below imports it. :func:`~rgocp.ocp.residuals.residuals` recomputes an answer's constraint
violations; :func:`compare` measures an answer against the best one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np

from ..errors import InvalidInputError
from .problem import RGOCP
from .registry import (
    BACKENDS,
    DEFAULT_BACKEND,
    FAMILIES,
    Backend,
    Family,
    available_backends,
    check_options,
    get_backend,
    missing_backends,
)
from .residuals import Residuals, residuals
from .resolve import Resolvable
from .result import RGOCPResult

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "FAMILIES",
    "Answer",
    "Backend",
    "BackendSolver",
    "Family",
    "Residuals",
    "available_backends",
    "check_options",
    "compare",
    "get_backend",
    "make_solver",
    "missing_backends",
    "residuals",
    "solve_with",
    "with_values",
]


def _build_cvxpy(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .convex import ConvexRGOCP

    return ConvexRGOCP(problem, backend.name, **options)


def _build_qp(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .qp import QPRGOCP

    return QPRGOCP(problem, backend.name, **options)


def _build_conic(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .conic import ConicRGOCP

    return ConicRGOCP(problem, **options)


def _build_nlp(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    return _NLP(problem, **options)


#: How each family's solver object is built: ``build(problem, backend, options)``, an object
#: with ``solve(target, nominal_endpoint, x0) -> RGOCPResult`` and, after a solve,
#: ``solver_ms``, ``solver_iterations`` and (when it keeps one) ``answer``, the raw point.
_BUILDERS: dict[str, Callable[[RGOCP, Backend, Mapping[str, Any]], Any]] = {
    "cvxpy": _build_cvxpy,
    "qp": _build_qp,
    "conic": _build_conic,
    "nlp": _build_nlp,
}


def with_values(problem: RGOCP, target: Any, nominal_endpoint: Any, x0: Any) -> RGOCP:
    """``problem`` with the checked values of a re-solve (None keeps the problem's own).

    A solver object built once keeps its problem; the result of a re-solve is built and
    re-checked against this one, the problem that was actually solved.
    """
    changes = {"target": target, "nominal_endpoint": nominal_endpoint, "x0": x0}
    changes = {k: v for k, v in changes.items() if v is not None}
    return problem.replace(**changes) if changes else problem


class Answer(NamedTuple):
    """The raw point a backend returned (before any clipping or normalisation).

    ``mu`` is the sampled containment's ``R Lambda``; None for the exact and facet forms.
    """

    u: np.ndarray
    x: np.ndarray
    R: float
    mu: np.ndarray | None


class BackendSolver(Resolvable):
    """A convex RG-OCP built once for one backend; :meth:`solve` may move the target.

    Parameters
    ----------
    problem : RGOCP
    backend : str
        A name of :data:`BACKENDS` (or a bare cvxpy alias).
    **settings
        Solver options over the backend's defaults, checked by :func:`check_options`.

    Attributes
    ----------
    answer, solver_ms, solver_iterations
        See :class:`~rgocp.ocp.resolve.Resolvable`.
    build_ms : float
        Time to build the program, ms.
    """

    def __init__(self, problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> None:
        self.backend = get_backend(backend)
        self.problem = problem
        if not isinstance(problem, RGOCP):
            raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {problem!r}.")
        why = self.backend.formulation.supports(problem)
        if why is not None:
            raise InvalidInputError(why)
        options = check_options(self.backend, settings)
        start = perf_counter()
        self._impl = _BUILDERS[self.backend.family](problem, self.backend, options)
        self.build_ms = 1e3 * (perf_counter() - start)
        self.answer: Answer | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:
        """See :meth:`Resolvable.solve`. ``backend`` is the registry name; ``timings_ms``
        holds ``build`` (first solve only), ``solve``, ``total`` and ``solver``, as the solver
        object measured them."""
        result = self._impl.solve(target, nominal_endpoint, x0)
        # Read after every solve, whatever its outcome, so nothing of an earlier solve survives.
        # (The conic path keeps no raw point: its answer is re-checked exactly inside.)
        raw = getattr(self._impl, "answer", None)
        self.answer = None if raw is None else Answer(*raw)
        self.solver_ms = self._impl.solver_ms
        self.solver_iterations = self._impl.solver_iterations
        return result


class _NLP:
    """The IPOPT baseline behind the interface of :class:`BackendSolver` (built at each solve).

    CasADi builds its graph inside :func:`~rgocp.ocp.nlp.solve_nlp`, so the baseline's build
    time is in its ``solve`` time, and ``solver_ms`` is IPOPT's own time.
    """

    def __init__(self, problem: RGOCP, **options: Any) -> None:
        self.problem = problem
        self.options = options
        self.answer: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None

    def solve(self, target_vertices: object, nominal_endpoint: object, x0: object) -> RGOCPResult:
        from .assemble import Certifier, RawAnswer, assemble
        from .nlp import solve_nlp
        from .result import normalise_rows, timings

        # Values persist to the next solve, as in the programs built once.
        self.problem = problem = with_values(
            self.problem, *self.problem.checked_update(target_vertices, nominal_endpoint, x0)
        )
        start = perf_counter()
        out = solve_nlp(problem, whole_set=True, **self.options)
        elapsed = perf_counter() - start
        self.solver_ms = 1e3 * out["solve_s"]
        self.solver_iterations = out["iterations"]
        answer = None
        if out["u"] is not None:
            R = float(out["R_delta"])
            answer = (np.asarray(out["u"]), np.asarray(out["x_nominal"]), R, R * out["Lambda"])
        self.answer = answer if out["status"].value in ("solved", "inaccurate") else None
        reason = f"IPOPT: {out['return_status']}"
        if out["status"].value == "infeasible":
            from .diagnosis import diagnose

            reason = f"{diagnose(problem)} ({reason})"
        raw = RawAnswer(
            status=out["status"],
            message=reason,
            u=None if answer is None else answer[0],
            R=float("nan") if answer is None else answer[2],
            Lambda=None if answer is None else normalise_rows(out["Lambda"]),
            method="nlp",
            backend="nlp:ipopt",
            iterations=max(int(out["iterations"]), 0),
            timings_ms=timings(0.0, elapsed, out["solve_s"]),
        )
        return assemble(raw, Certifier(problem))


def make_solver(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> BackendSolver:
    """Build the convex RG-OCP for ``backend`` once (see :class:`BackendSolver`)."""
    return BackendSolver(problem, backend, **settings)


def solve_with(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> RGOCPResult:
    """Build and solve the convex RG-OCP with ``backend``; an :class:`RGOCPResult`."""
    return BackendSolver(problem, backend, **settings).solve()


def compare(problem: RGOCP, answer: Answer, best: Answer | None) -> tuple[float, float, float]:
    """Relative cost difference and largest control difference of ``answer`` against ``best``.

    Returns
    -------
    (cost, cost_diff, u_diff)
        The answer's cost ``sum (w_u u.u + w_R R^2) / 2`` recomputed from ``(u, R)``, its
        relative difference ``(cost - best) / max(|best|, 1e-12)`` (negative: lower than the
        best, which only an infeasible answer can be), and ``max |u - u_best|`` in control
        units (the optimum's ``u`` is unique: the cost is strictly convex in it). NaN without
        a best answer.
    """
    p = problem
    cost = p.cost(answer.u, answer.R)
    if best is None:
        return cost, float("nan"), float("nan")
    best_cost = p.cost(best.u, best.R)
    diff = (cost - best_cost) / max(abs(best_cost), 1e-12)
    return cost, float(diff), float(np.max(np.abs(answer.u - best.u)))

r"""The backends of the convex RG-OCP, built: one solver object whatever the family.

:func:`make_solver` (and :func:`solve_with`) takes a registry name of :mod:`~rgocp.ocp.registry`
and builds the family's program once (a :class:`~rgocp.ocp.resolve.Program`, which checks the
problem against the family's capabilities and the options against the solver's); it re-solves
with new values:

- ``cvxpy:*``, the conic program :class:`~rgocp.ocp.ConvexRGOCP` through cvxpy (Clarabel by
  default, ECOS, SCS): every convex RG-OCP (ball controls, obstacles).
- ``qp:*``, the sparse QP :class:`~rgocp.ocp.qp.QPRGOCP` through qpsolvers (PIQP, OSQP, ProxQP,
  HiGHS, DAQP, Clarabel): box controls without obstacles only.
- ``conic:clarabel``, the exact (second-order cone) containment written straight in
  Clarabel's form (:class:`~rgocp.ocp.conic.ConicRGOCP`): box controls without obstacles.
- ``nlp:ipopt``, the baseline: the paper's problem as one NLP in CasADi, solved by IPOPT
  (:class:`~rgocp.ocp.nlp.NLPRGOCP`), with rgocp's whole-set velocity limits so that its optimum
  is the convex one and its answer can be checked like the others.

Every family returns a raw answer that the certification gate (:mod:`~rgocp.ocp.assemble`)
alone turns into a result. This module sits above the formulations and the registry; nothing
below imports it. :func:`~rgocp.ocp.residuals.residuals` recomputes an answer's constraint
violations; :func:`compare` measures an answer against the best one.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

import numpy as np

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
from .resolve import Answer, Program
from .result import RGOCPResult

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "FAMILIES",
    "Answer",
    "Backend",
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
]

#: Each family's program (module, class), imported on use: cvxpy loads with the cvxpy family
#: only, CasADi with the baseline's solve.
PROGRAMS = {
    "cvxpy": (".convex", "ConvexRGOCP"),
    "qp": (".qp", "QPRGOCP"),
    "conic": (".conic", "ConicRGOCP"),
    "nlp": (".nlp", "NLPRGOCP"),
}


def make_solver(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> Program:
    """The convex RG-OCP built once for ``backend``: its family's :class:`Program`.

    Parameters
    ----------
    problem : RGOCP
    backend : str
        A name of :data:`BACKENDS` (or a bare cvxpy alias).
    **settings
        Solver options over the backend's defaults, checked by :func:`check_options`.

    Raises
    ------
    InvalidInputError
        For an unknown backend or option, or a problem the family cannot take (why).
    SolverNotAvailableError
        For a backend that is not installed.
    """
    chosen = get_backend(backend)
    module, name = PROGRAMS[chosen.family]
    return getattr(import_module(module, __package__), name)(problem, chosen.name, **settings)


def solve_with(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> RGOCPResult:
    """Build and solve the convex RG-OCP with ``backend``; an :class:`RGOCPResult`."""
    return make_solver(problem, backend, **settings).solve()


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

"""One entry point for the RG-OCP: pick the method, run it, return an :class:`RGOCPResult`."""

from __future__ import annotations

from typing import Any, Literal

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError
from .conic import ConicRGOCP
from .convex import ConvexRGOCP
from .problem import RGOCP
from .qp import QPRGOCP
from .result import RGOCPResult
from .scp import SCPRGOCP

__all__ = ["METHODS", "solve"]

#: Methods of :func:`solve`.
METHODS = ("auto", "convex", "scp")


def solve(
    problem: RGOCP,
    method: Literal["auto", "convex", "scp"] = "auto",
    solver: str = "clarabel",
    **options: Any,
) -> RGOCPResult:
    """Solve an RG-OCP.

    Parameters
    ----------
    problem : RGOCP
    method : {"auto", "convex", "scp"}, optional
        ``"convex"``: the exact convex program (linear dynamics; obstacles with the crude RTC
        bound); with the default solver, box controls and no obstacles it is posed without
        cvxpy: the facet containment as a sparse QP (:class:`~rgocp.ocp.QPRGOCP`, PIQP when
        installed), the exact one to Clarabel directly (:class:`~rgocp.ocp.ConicRGOCP`);
        otherwise through cvxpy. ``"scp"``: sequential convex programming
        (any dynamics; the tighter RTC bound).
        ``"auto"``: convex for linear dynamics without obstacles, SCP otherwise.
    solver : str, optional
        Any installed cvxpy solver; Clarabel by default.
    **options
        For ``"scp"``: :class:`~rgocp.sequential.SCPSettings` fields (e.g. ``max_iter``) or solver
        settings; for ``"convex"``: solver settings.

    Returns
    -------
    RGOCPResult
        Never raises for an infeasible or unconverged problem: see ``status`` and ``reason``.
    """
    if not isinstance(problem, RGOCP):
        raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {type(problem).__name__}.")
    if method not in METHODS:
        raise InvalidInputError(f"Expected `method` to be one of {METHODS}, got {method!r}.")
    linear = isinstance(problem.dynamics, LinearDynamics)
    if method == "auto":
        method = "convex" if linear and not problem.obstacles else "scp"
    if method == "convex":
        if solver.lower() == "clarabel" and _qp_fits(problem):
            if problem.containment == "exact":
                return ConicRGOCP(problem, **options).solve()
            if problem.containment == "facets":
                return QPRGOCP(problem, _fastest_qp_solver(), **options).solve()
        return ConvexRGOCP(problem, solver, **options).solve()
    return SCPRGOCP(problem, solver, **options).solve()


def _qp_fits(problem: RGOCP) -> bool:
    """Whether ``problem`` is posed without cvxpy: a QP (facets) or Clarabel's cones (exact)."""
    return (
        isinstance(problem.dynamics, LinearDynamics)
        and problem.control_set == "box"
        and not problem.obstacles
    )


def _fastest_qp_solver() -> str:
    """PIQP when installed (``pip install rgocp[solvers]``: about 5 ms on the paper's facet QP),
    else Clarabel through qpsolvers (a core dependency: about 8 ms)."""
    import qpsolvers

    return "piqp" if "piqp" in qpsolvers.available_solvers else "clarabel"

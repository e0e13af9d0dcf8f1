r"""A family of facet-form RG-OCP quadratic programs with known certified optima.

Each problem is the convex RG-OCP of the built-in ``paper`` scenario (the lifted target set,
the facet containment) with one point of a grid of overrides, built as the sparse QP of
:class:`~rgocp.ocp.qp.RGOCPQP` in qpsolvers' convention

.. math:: \min_z \tfrac12 z^T P z + q^T z \quad \text{s.t.} \quad G z \le h,\ A z = b,

with the variable bounds (``R >= 0``, the nominal endpoint box) appended to ``G`` as rows, so
that every solver is given the same matrices. The grid (:data:`GRID`) crosses

- the dynamics: the double integrator, and HCW at ``n = 0.0011`` rad/s (a 95-minute orbit);
- the target's orientation radius, rad (the size of the set to reach);
- the velocity limit ``v_max``, m/s (how many limit rows are active);
- the horizon's intervals ``N`` over the fixed ``T_f = 30`` s (``dt = T_f / N``);
- the control directions ``M`` whose endpoints' hull gives the facets.

Every problem's optimum is *known and certified*: it is solved once by rgocp's certified path
(``qp:piqp``), whose answer passes the exact re-check of :func:`rgocp.ocp.certificate.recheck`
(every limit at its worst case over the control set, the containment re-evaluated from a fresh
rollout), and is kept with its objective value ``1/2 z^T P z`` and point ``z``. A grid point
whose program is infeasible or whose answer does not certify is left out, and said so.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = [
    "GRID",
    "HCW_MEAN_MOTION",
    "FacetQP",
    "case_name",
    "case_problem",
    "facet_qp",
    "facet_qps",
    "grid_cases",
]

#: Mean motion of the HCW problems, rad/s.
HCW_MEAN_MOTION = 0.0011

#: The grid: each key a scenario key of :mod:`rgocp.scenario` (or ``N``, ``M``), its values.
GRID: dict[str, tuple[Any, ...]] = {
    "chaser.model": ("double_integrator", "hcw"),
    "target.orientation_radius": (0.1, 0.3),
    "chaser.v_max": (0.25, 0.5),
    "N": (30, 100, 300),
    "M": (32, 256),
}

_SHORT = {"double_integrator": "di", "hcw": "hcw"}


@dataclass(frozen=True)
class FacetQP:
    """One problem of the family, with its certified optimum.

    Attributes
    ----------
    name : str
        ``"rgocp_<dynamics>_r<radius>_v<v_max>_N<N>_M<M>"``.
    case : dict
        The grid point.
    P : csc_matrix, shape (n, n)
    q : ndarray, shape (n,)
    G : csc_matrix, shape (n_in, n)
    h : ndarray, shape (n_in,)
    A : csc_matrix, shape (n_eq, n)
    b : ndarray, shape (n_eq,)
    optimum : float
        ``1/2 z*^T P z* + q^T z*`` at the certified answer: the RG-OCP's cost
        ``sum (w_u u.u + w_R R^2) / 2``.
    z : ndarray, shape (n,)
        The certified answer.
    """

    name: str
    case: dict[str, Any]
    P: sp.csc_matrix
    q: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    optimum: float
    z: np.ndarray

    def as_qpsolvers(self) -> Any:
        """The problem as a :class:`qpsolvers.Problem`."""
        import qpsolvers

        return qpsolvers.Problem(self.P, self.q, self.G, self.h, self.A, self.b)


def case_name(case: dict[str, Any]) -> str:
    """The problem's name for a grid point."""
    return (
        f"rgocp_{_SHORT[case['chaser.model']]}_r{case['target.orientation_radius']:.2f}"
        f"_v{case['chaser.v_max']:.2f}_N{case['N']:03d}_M{case['M']:03d}"
    )


def grid_cases(grid: dict[str, Sequence[Any]] | None = None) -> Iterator[dict[str, Any]]:
    """Every point of ``grid`` (:data:`GRID` by default), the first key outermost."""
    grid = GRID if grid is None else grid
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        yield dict(zip(keys, values, strict=True))


def case_problem(case: dict[str, Any]) -> Any:
    """The :class:`~rgocp.ocp.RGOCP` of one grid point, in the facet form.

    Parameters
    ----------
    case : dict
        A value for every key of :data:`GRID`.
    """
    from .. import scenario
    from ..campaign.grid import apply_overrides
    from .solvers import problem_of_size

    overrides = [(k, v) for k, v in case.items() if k not in ("N", "M")]
    if case["chaser.model"] == "hcw":
        overrides.append(("chaser.mean_motion", HCW_MEAN_MOTION))
    data = apply_overrides(scenario.load("paper"), overrides)
    _, base = scenario.build(data)
    return problem_of_size(base, case["N"], case["M"]).replace(containment="facets")


def facet_qp(case: dict[str, Any]) -> FacetQP | None:
    """The facet QP of one grid point with its certified optimum, or None if it has none.

    Parameters
    ----------
    case : dict
        A value for every key of :data:`GRID`.
    """
    from ..ocp.qp import RGOCPQP
    from ..ocp.solve import make_solver

    problem = case_problem(case)
    solver = make_solver(problem, "qp:piqp")
    result = solver.solve()
    if result.status != "solved" or not result.certified:
        return None
    qp = RGOCPQP(problem)
    G, h = qp.bounds_as_rows()
    u, x, R, _ = solver.answer
    z = np.zeros(qp.layout.size)
    z[qp.layout.u] = u.ravel()
    z[qp.layout.x] = x.ravel()
    z[qp.layout.R] = R
    optimum = float(0.5 * z @ (qp.P @ z) + qp.q @ z)
    return FacetQP(
        case_name(case), dict(case), qp.P, qp.q.copy(), G, h.copy(), qp.A, qp.b.copy(), optimum, z
    )


def facet_qps(grid: dict[str, Sequence[Any]] | None = None) -> Iterator[FacetQP]:
    """Every problem of ``grid`` (:data:`GRID` by default) that has a certified optimum."""
    for case in grid_cases(grid):
        built = facet_qp(case)
        if built is not None:
            yield built

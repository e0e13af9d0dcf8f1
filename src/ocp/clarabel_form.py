r"""Programs written straight in a solver's standard form, built once and updated in place.

Clarabel solves ``min z'Pz/2 + q'z`` subject to ``Az + s = b``, ``s`` in a product of cones.
The paths that skip cvxpy (:mod:`rgocp.ocp.conic`, the nonlinear SCP subproblems of
:mod:`rgocp.ocp.scp_direct`) assemble ``A`` once from blocks of COO entries with a fixed
sparsity pattern (:class:`Pattern`), then change only its numbers and ``q``, ``b`` between
solves; :class:`PersistentClarabel` keeps one solver with its symbolic factorisation for all of
them (Clarabel allows data updates with presolve off). The sparse QP of :mod:`rgocp.ocp.qp`
gathers its matrices the same way (:meth:`Pattern.csc`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..status import Status, map_status
from .assemble import WITH_POINT
from .registry import BACKENDS, check_options

__all__ = [
    "CLARABEL_STATUS",
    "ClarabelOutcome",
    "Pattern",
    "PersistentClarabel",
    "canonical",
    "clarabel_settings",
    "clarabel_status",
    "cost_matrix",
]


#: Clarabel's ``SolverStatus`` names -> status: the one table of every Clarabel path
#: (``conic:clarabel``, the nonlinear SCP subproblems, ``qp:clarabel`` through qpsolvers).
CLARABEL_STATUS: dict[str, Status] = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.OPTIMAL_INACCURATE,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.SOLVER_ERROR,  # not a proof (issue 19)
    "DualInfeasible": Status.SOLVER_ERROR,  # unbounded: the cost is bounded below
    "AlmostDualInfeasible": Status.SOLVER_ERROR,
    "MaxIterations": Status.USER_LIMIT,
    "MaxTime": Status.USER_LIMIT,
    "CallbackTerminated": Status.USER_LIMIT,
    "NumericalError": Status.SOLVER_ERROR,
    "InsufficientProgress": Status.SOLVER_ERROR,
    "Unsolved": Status.SOLVER_ERROR,
}


def clarabel_status(code: Any) -> Status:
    """The status of a Clarabel ``SolverStatus``; an unmapped code is a SolverError."""
    return map_status(CLARABEL_STATUS, str(code), "Clarabel")


def clarabel_settings(**settings: Any) -> Any:
    """Clarabel's settings, quiet, with presolve off and zeros kept (so data can be updated).

    Raises
    ------
    InvalidInputError
        For a name Clarabel does not know (:func:`~rgocp.ocp.registry.check_options`).
    """
    import clarabel

    out = clarabel.DefaultSettings()
    out.verbose = False
    out.presolve_enable = False
    out.input_sparse_dropzeros = False  # explicit zeros hold the pattern that updates rely on
    for name, value in check_options(BACKENDS["conic:clarabel"], settings).items():
        setattr(out, name, value)
    return out


class Pattern:
    """The entries of a sparse matrix, appended block by block, and the CSC matrix they make.

    :meth:`add` returns the positions of a block's entries in :attr:`values`; after
    :meth:`build`, writing new numbers there and calling :meth:`refresh` updates the matrix
    with one gather (its sparsity pattern, explicit zeros included, never changes).
    """

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._values: list[np.ndarray] = []
        self._count = 0
        self.values = np.zeros(0)
        self.matrix: sp.csc_matrix | None = None

    def add(self, rows: Any, cols: Any, values: Any = 0.0) -> slice:
        """Entries at ``(rows, cols)`` (broadcast together, with ``values``)."""
        r, c, v = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(values, float))
        self._rows.append(r.ravel().copy())
        self._cols.append(c.ravel().copy())
        self._values.append(v.ravel().copy())
        start, self._count = self._count, self._count + r.size
        return slice(start, self._count)

    def two_sided(self, row: int, cols: np.ndarray) -> int:
        """``+z_c`` then ``-z_c`` for every column ``c`` of ``cols``, from ``row``; the next row."""
        count = np.size(cols)
        self.add(
            row + np.arange(2 * count), np.tile(np.ravel(cols), 2), np.repeat([1.0, -1.0], count)
        )
        return row + 2 * count

    def box_rows(self, row: int, u_cols: np.ndarray, R_col: int) -> int:
        """``+-u_k,i + R`` (box controls, ``<= u_max``) from ``row``; the next row."""
        self.add(row + np.arange(2 * np.size(u_cols)), R_col, 1.0)
        return self.two_sided(row, u_cols)

    def build(self, shape: tuple[int, int]) -> sp.csc_matrix:
        """The CSC matrix of the entries so far; every (row, column) must be distinct."""
        rows, cols = np.concatenate(self._rows), np.concatenate(self._cols)
        self.values = np.concatenate(self._values)
        order = sp.csc_matrix((np.arange(1.0, len(rows) + 1), (rows, cols)), shape=shape)
        if order.nnz != len(rows):
            raise AssertionError("duplicate entries in a Clarabel pattern")
        self._order = order.data.astype(int) - 1
        self.matrix = order
        self.refresh()
        return order

    def refresh(self) -> None:
        """Write :attr:`values` into the matrix."""
        assert self.matrix is not None
        self.matrix.data = self.values[self._order]

    def csc(self, shape: tuple[int, int]) -> sp.csc_matrix:
        """The matrix in canonical CSC form, for one that is never updated (the QP's): entries
        that are exactly zero are left out, repeated ones summed."""
        v = np.concatenate(self._values)
        keep = v != 0.0
        r, c, v = np.concatenate(self._rows)[keep], np.concatenate(self._cols)[keep], v[keep]
        order = np.lexsort((r, c))
        r, c, v = r[order], c[order], v[order]
        if np.any((np.diff(c) == 0) & (np.diff(r) == 0)):  # a repeated entry: let scipy sum it
            return canonical(sp.coo_matrix((v, (r, c)), shape=shape))
        indptr = np.searchsorted(c, np.arange(shape[1] + 1))
        matrix = sp.csc_matrix((v, r, indptr), shape=shape)
        matrix.has_sorted_indices = True
        return matrix


def cost_matrix(problem: Any, size: int, u_cols: np.ndarray, R_col: int) -> sp.csc_matrix:
    """The RG-OCP's ``P`` (diagonal): ``w_u`` on the controls' columns, ``N w_R`` on ``R``'s."""
    diagonal = np.zeros(size)
    diagonal[np.ravel(u_cols)] = problem.control_weight
    diagonal[R_col] = problem.radius_weight * problem.N
    nonzero = diagonal != 0  # as CSC at once: scipy's diags takes three times as long
    indptr = np.concatenate([[0], np.cumsum(nonzero)])
    return sp.csc_matrix((diagonal[nonzero], np.flatnonzero(nonzero), indptr), shape=(size, size))


def canonical(matrix: sp.spmatrix) -> sp.csc_matrix:
    """CSC with sorted indices, duplicates summed and explicit zeros dropped."""
    out = sp.csc_matrix(matrix)
    out.sum_duplicates()
    out.eliminate_zeros()
    out.sort_indices()
    return out


@dataclass(frozen=True)
class ClarabelOutcome:
    """One solve: rgocp's status, Clarabel's code, cvxpy's status word, the point, and
    Clarabel's own time (s) and iterations (both solves' for a repeated one)."""

    status: Status
    code: str
    words: str
    x: np.ndarray
    seconds: float = float("nan")
    iterations: int = 0

    @property
    def accepted(self) -> bool:
        """Solved, or solved at reduced accuracy."""
        return self.status in WITH_POINT


class PersistentClarabel:
    """One Clarabel solver kept across solves whose ``q``, ``A`` numbers or ``b`` change.

    Parameters
    ----------
    P : scipy.sparse matrix
        The quadratic cost (its upper triangle is used).
    cones : list
        Clarabel cone objects, in row order.
    retry_with_refinement : bool, optional
        Iterative refinement of the KKT solves off (unless ``settings`` turn it on): a solve that
        is not accepted is repeated with refinement, in a second solver kept for that.
    data : mapping, optional
        ``q``, ``A`` and ``b`` to build the solver with at once (else on the first solve).
    **settings
        Clarabel settings (:func:`clarabel_settings`).
    """

    def __init__(
        self,
        P: Any,
        cones: list,
        *,
        retry_with_refinement: bool = False,
        data: dict[str, Any] | None = None,
        **settings: Any,
    ) -> None:
        self.P = sp.triu(P, format="csc")
        self.cones = cones
        if retry_with_refinement:
            settings = {"iterative_refinement_enable": False, **settings}
        self.settings = clarabel_settings(**settings)
        self._given = settings
        self._retry = retry_with_refinement and not self.settings.iterative_refinement_enable
        self._solvers: dict[bool, Any] = {}
        self._data: dict[str, Any] = dict(data or {})
        if data is not None:
            self._build(False)

    def solve(
        self,
        q: np.ndarray | None = None,
        A: sp.csc_matrix | None = None,
        b: np.ndarray | None = None,
    ) -> ClarabelOutcome:
        """Solve with these data, None keeping the last (the first call gives all three and
        builds the solver; later ones update it with what they give)."""
        given = {k: v for k, v in (("q", q), ("A", A), ("b", b)) if v is not None}
        self._data.update(given)
        outcome = self._solve(False, given)
        if not outcome.accepted and self._retry:
            again = self._solve(True, self._data)  # the data in force, all of it
            seconds, iterations = (
                outcome.seconds + again.seconds,
                outcome.iterations + again.iterations,
            )
            outcome = dataclasses.replace(again, seconds=seconds, iterations=iterations)
        return outcome

    def _build(self, refine: bool) -> Any:
        """A solver of the data in force (with iterative refinement for ``refine``)."""
        import clarabel

        settings = self.settings
        if refine:
            settings = clarabel_settings(**{**self._given, "iterative_refinement_enable": True})
        q, A, b = (self._data[k] for k in "qAb")
        self._solvers[refine] = clarabel.DefaultSolver(self.P, q, A, b, self.cones, settings)
        return self._solvers[refine]

    def _solve(self, refine: bool, given: dict[str, Any]) -> ClarabelOutcome:
        solver = self._solvers.get(refine)
        if solver is None:
            solver = self._build(refine)
        else:
            solver.update(**given)
        solution = solver.solve()
        status = clarabel_status(solution.status)
        words = {Status.OPTIMAL: "optimal", Status.OPTIMAL_INACCURATE: "optimal_inaccurate"}
        words = words.get(status, status.value)
        x, seconds = np.asarray(solution.x), float(solution.solve_time)
        return ClarabelOutcome(status, str(solution.status), words, x, seconds, solution.iterations)

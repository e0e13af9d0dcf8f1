"""The QP solvers' answers as qpsolvers Solutions, read as rgocp statuses.

One table per solver (:data:`QP_STATUS`): how to read its own code and what that code means. An
unmapped code is a :class:`~rgocp.errors.SolverError` (:func:`~rgocp.status.map_status`).

PIQP is kept across re-solves of one built QP (:class:`KeptPIQP`): qpsolvers builds a new PIQP
solver at every call (its setup copies and scales the matrices and orders the KKT system), but
the matrices of :class:`~rgocp.ocp.qp.RGOCPQP` never change between re-solves, only ``b``,
``h``, ``lb`` and ``ub`` do, so the solver is set up on the first solve and handed the new
vectors afterwards (PIQP's ``update`` keeps the symbolic factorisation). PIQP takes no initial
point, so there is nothing to warm-start; its answer comes back as a :class:`DirectAnswer`, the
fields of a qpsolvers ``Solution`` that rgocp reads, without importing qpsolvers: its package
import loads every solver interface it knows (OSQP's, HiGHS', SCS', ...: 0.15 to 0.5 s of the
default solve path, measured with ``python -X importtime`` on the shared machine).

HiGHS and DAQP are called directly too (:func:`solve_directly`): qpsolvers keeps nothing of
their answers' codes but whether they found an optimum, so an iteration cap or a time limit
would read as a failure (``solver_error``) instead of ``user_limit``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..status import Status, map_status
from .clarabel_form import CLARABEL_STATUS

__all__ = [
    "QP_STATUS",
    "DirectAnswer",
    "KeptPIQP",
    "farkas_proof",
    "qp_iterations",
    "qp_solver_seconds",
    "qp_status",
    "solve_directly",
]


def _name(code: Any) -> str:
    return getattr(code, "name", str(code))


#: Per solver: how to read its own code from a qpsolvers Solution (or a :class:`DirectAnswer`),
#: and that code's status. qpsolvers passes DAQP's and HiGHS' codes on to nothing but
#: ``found``, so those two are called directly (:func:`solve_directly`) and keep their codes.
QP_STATUS: dict[str, tuple[Any, dict[Any, Status]]] = {
    "piqp": (
        lambda sol: _name(sol.extras["info"].status),
        {
            "PIQP_SOLVED": Status.OPTIMAL,
            "PIQP_MAX_ITER_REACHED": Status.USER_LIMIT,
            "PIQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE,
            "PIQP_DUAL_INFEASIBLE": Status.SOLVER_ERROR,
            "PIQP_NUMERICS": Status.SOLVER_ERROR,
            "PIQP_UNSOLVED": Status.SOLVER_ERROR,
            "PIQP_INVALID_SETTINGS": Status.SOLVER_ERROR,
        },
    ),
    "osqp": (
        lambda sol: str(sol.extras["info"].status),
        {
            "solved": Status.OPTIMAL,
            "solved inaccurate": Status.OPTIMAL_INACCURATE,
            "maximum iterations reached": Status.USER_LIMIT,
            "run time limit reached": Status.USER_LIMIT,
            "primal infeasible": Status.INFEASIBLE,
            "primal infeasible inaccurate": Status.SOLVER_ERROR,  # not a proof
            "dual infeasible": Status.SOLVER_ERROR,
            "dual infeasible inaccurate": Status.SOLVER_ERROR,
            "problem non convex": Status.SOLVER_ERROR,
            "interrupted": Status.SOLVER_ERROR,
            "unsolved": Status.SOLVER_ERROR,
        },
    ),
    "proxqp": (
        lambda sol: _name(sol.extras["info"].status),
        {
            "PROXQP_SOLVED": Status.OPTIMAL,
            "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": Status.OPTIMAL_INACCURATE,
            "PROXQP_MAX_ITER_REACHED": Status.USER_LIMIT,
            "PROXQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE,
            "PROXQP_DUAL_INFEASIBLE": Status.SOLVER_ERROR,
            "PROXQP_NOT_RUN": Status.SOLVER_ERROR,
        },
    ),
    "clarabel": (lambda sol: str(sol.extras["status"]), CLARABEL_STATUS),
    # HiGHS' HighsModelStatus members (highspy 1.16). The cost is bounded below (zero), so
    # "unbounded or infeasible" is infeasible (then checked by its duals, as every claim is).
    "highs": (
        lambda sol: _name(sol.extras["status"]),
        {
            "kOptimal": Status.OPTIMAL,
            "kInfeasible": Status.INFEASIBLE,
            "kUnboundedOrInfeasible": Status.INFEASIBLE,
            "kIterationLimit": Status.USER_LIMIT,
            "kTimeLimit": Status.USER_LIMIT,
            "kSolutionLimit": Status.USER_LIMIT,
            "kObjectiveBound": Status.USER_LIMIT,
            "kObjectiveTarget": Status.USER_LIMIT,
            "kInterrupt": Status.USER_LIMIT,
            "kHighsInterrupt": Status.USER_LIMIT,
            "kUnbounded": Status.SOLVER_ERROR,
            "kMemoryLimit": Status.SOLVER_ERROR,
            "kNotset": Status.SOLVER_ERROR,
            "kLoadError": Status.SOLVER_ERROR,
            "kModelError": Status.SOLVER_ERROR,
            "kPresolveError": Status.SOLVER_ERROR,
            "kSolveError": Status.SOLVER_ERROR,
            "kPostsolveError": Status.SOLVER_ERROR,
            "kModelEmpty": Status.SOLVER_ERROR,
            "kUnknown": Status.SOLVER_ERROR,
        },
    ),
    # DAQP's exit flags (include/constants.h of its source; 1, -1, -4 and -7 as daqp 0.11
    # returns them, tests/test_front_door.py). No soft constraint is posed, so 2 (optimal with
    # soft constraints relaxed) is optimal.
    "daqp": (
        lambda sol: int(sol.extras["status"]),
        {
            1: Status.OPTIMAL,
            2: Status.OPTIMAL,
            -1: Status.INFEASIBLE,
            -2: Status.SOLVER_ERROR,  # cycling
            -3: Status.SOLVER_ERROR,  # unbounded
            -4: Status.USER_LIMIT,  # iteration limit
            -5: Status.SOLVER_ERROR,  # non-convex
            -6: Status.SOLVER_ERROR,  # overdetermined initial active set
            -7: Status.USER_LIMIT,  # time limit
            -8: Status.SOLVER_ERROR,  # unsupported problem
        },
    ),
}


def qp_status(
    solver: str,
    solution: Any,
    error: str | None,
    infeasibility_proof: Callable[[Any], tuple[bool, str]],
) -> tuple[Status, str, np.ndarray | None]:
    """The status of a qpsolvers Solution through ``solver``'s table, the solver's words, and
    the point (OPTIMAL and OPTIMAL_INACCURATE only, and only a finite one; else None).

    A solver's "infeasible" stands only when ``infeasibility_proof(solution)`` proves it from
    the solution's duals (:func:`farkas_proof`); otherwise the status is SOLVER_ERROR with the
    solver's word and why it is not established (ProxQP's test, for one, fires on feasible
    HCW programs: it reads one Newton step of its scaled problem, at a fixed 1e-4).
    """
    if solution is None:
        return Status.SOLVER_ERROR, f"{solver} raised {error}", None
    read, table = QP_STATUS[solver]
    code = read(solution)
    status = map_status(table, code, f"qpsolvers' {solver}")
    z = solution.x
    has_point = z is not None and np.size(z) > 0 and bool(np.all(np.isfinite(z)))
    words = f"{solver}: {code}"
    if status is Status.INFEASIBLE:
        proven, why = infeasibility_proof(solution)
        if not proven:
            return Status.SOLVER_ERROR, f"{words}, not established: {why}", None
        return status, f"{words}; {why}", None
    if status not in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE):
        return status, words, None
    if not has_point:
        return Status.SOLVER_ERROR, f"{words}, but no finite point came back", None
    return status, words, np.asarray(z, dtype=float)


def farkas_proof(
    A: Any,
    b: np.ndarray,
    G: Any,
    h: np.ndarray,
    lb: np.ndarray | None,
    ub: np.ndarray | None,
    bounds: np.ndarray,
    solution: Any,
    cancel: tuple[slice, slice],
) -> tuple[bool, str]:
    """Whether the duals of ``solution`` prove ``{Az = b, Gz <= h, lb <= z <= ub}`` empty.

    1. For any ``y``, ``lam >= 0`` and box multipliers ``w_u, w_l >= 0`` (zero where the bound
       is infinite), every feasible ``z`` has ``y.(Az - b) = 0``, ``lam.(Gz - h) <= 0``,
       ``w_u.(z - ub) <= 0``, ``w_l.(lb - z) <= 0``; summed, ``r.z <= c`` with
       ``r = A^T y + G^T lam + w_u - w_l`` and ``c = b.y + h.lam + ub.w_u - lb.w_l``.
    2. Every feasible ``z`` has ``|z_i| <= bounds_i`` (the caller's a-priori bounds), so
       ``r.z >= -|r|.bounds``: if ``c + |r|.bounds < 0`` no ``z`` is feasible (Farkas, with
       the residual a solver leaves in ``r`` paid for).
    3. Any ``y`` will do, so the part ``y[rows]`` of ``cancel = (rows, cols)`` is recomputed
       to make ``r[cols] = 0`` (``A[rows, cols]`` square and invertible: the dynamics rows and
       the states), leaving the residual on variables with small bounds (the controls).
    4. The sums are evaluated in floating point; ``1e-10`` of the sum of their terms' sizes
       is added to the left side, far above their rounding.

    The candidates are the solution's ``(y, z, z_box)`` (and OSQP's ``prim_inf_cert``), each
    with the sign the solver gives and its opposite (a certificate is a direction; no check of
    either can prove a feasible problem empty). Returns whether one proves it, and the margin
    in words; a solution without duals proves nothing.
    """
    import scipy.sparse.linalg as spla

    n, m, meq = A.shape[1], G.shape[0], A.shape[0]
    candidates = []
    duals = [getattr(solution, name, None) for name in ("y", "z", "z_box")]
    if duals[0] is not None or duals[1] is not None:
        candidates.append(duals)
    # OSQP keeps its certificate apart, over qpsolvers' stacking [G; A; I] of its rows.
    cert = (getattr(solution, "extras", None) or {}).get("prim_inf_cert")
    if cert is not None and np.size(cert) == m + meq + n:
        cert = np.asarray(cert, dtype=float)
        candidates.append([cert[m : m + meq], cert[:m], cert[m + meq :]])
    if not candidates:
        return False, "the solver returned no certificate (no duals)"
    lb = np.full(n, -np.inf) if lb is None else lb
    ub = np.full(n, np.inf) if ub is None else ub
    A, (rows, cols) = A.tocsr(), cancel
    best = np.inf
    for (y, z, w), sign in itertools.product(candidates, (1.0, -1.0)):
        y = np.zeros(meq) if y is None or np.size(y) == 0 else np.asarray(y, dtype=float)
        z = np.zeros(m) if z is None or np.size(z) == 0 else np.asarray(z, dtype=float)
        w = np.zeros(n) if w is None or np.size(w) == 0 else np.asarray(w, dtype=float)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(z)) and np.all(np.isfinite(w))):
            continue
        lam = np.maximum(sign * z, 0.0)
        w_u = np.where(np.isfinite(ub), np.maximum(sign * w, 0.0), 0.0)
        w_l = np.where(np.isfinite(lb), np.maximum(-sign * w, 0.0), 0.0)
        up, low = np.where(w_u > 0, ub, 0.0), np.where(w_l > 0, lb, 0.0)
        yy = sign * y
        rest = yy.copy()
        rest[rows] = 0.0
        g = (A.T @ rest + G.T @ lam + w_u - w_l)[cols]
        yy[rows] = spla.spsolve(A[rows][:, cols].T.tocsc(), -g)
        r = A.T @ yy + G.T @ lam + w_u - w_l
        terms = (b * yy, h * lam, up * w_u, -low * w_l)
        c = float(sum(t.sum() for t in terms))
        slack = float(np.abs(r) @ bounds)
        size = float(sum(np.abs(t).sum() for t in terms)) + slack
        scale = float(np.abs(yy).sum() + lam.sum() + w_u.sum() + w_l.sum())
        if scale == 0.0 or not np.isfinite(c + slack):
            continue
        best = min(best, (c + slack + 1e-10 * size) / scale)
    if best < 0:
        return True, f"its duals prove it (Farkas, margin {best:.3g} per unit of the certificate)"
    return False, (
        f"its duals prove nothing (Farkas margin {best:.3g} per unit of the certificate, not < 0)"
    )


def qp_iterations(solution: Any) -> int | None:
    """Iterations the solver reports (None when it reports none)."""
    extras = getattr(solution, "extras", None) or {}
    info = extras.get("info")
    for source in (info, extras):
        for key in ("iter", "iterations", "simplex_iteration_count", "qp_iteration_count"):
            value = source.get(key) if isinstance(source, dict) else getattr(source, key, None)
            if isinstance(value, (int, np.integer)) and value > 0:
                return int(value)
    return None


def qp_solver_seconds(solution: Any) -> float:
    """The solver's own time (qpsolvers' setup and solve), s; NaN when unknown."""
    parts = [getattr(solution, name, None) for name in ("build_time", "solve_time")]
    known = [t for t in parts if isinstance(t, float)]
    return float(sum(known)) if known else float("nan")


@dataclass
class DirectAnswer:
    """A solver's answer, called without qpsolvers, with the fields of a qpsolvers ``Solution``
    that :func:`qp_status`, :func:`qp_iterations` and :func:`qp_solver_seconds` read: the
    primal point ``x``, ``extras`` (the solver's ``info``, and its ``status`` where qpsolvers
    would drop it), the setup (or update) and solve times, s, and the duals."""

    x: np.ndarray
    extras: dict[str, Any]
    build_time: float
    solve_time: float
    y: np.ndarray | None = None
    z: np.ndarray | None = None
    z_box: np.ndarray | None = None


class KeptPIQP:
    """One PIQP sparse solver for one QP structure.

    Parameters
    ----------
    settings : dict
        PIQP settings (names of ``piqp.SparseSolver().settings``), checked by the caller.
    """

    def __init__(self, settings: dict[str, Any]) -> None:
        self.settings = dict(settings)
        self._solver: Any = None

    def solve(self, qp: Any) -> DirectAnswer:
        """Solve ``qp`` (an :class:`~rgocp.ocp.qp.RGOCPQP`) with its vectors in force; ``x`` is
        copied out of the solver (the next solve reuses its memory)."""
        import piqp

        start = perf_counter()
        if self._solver is None:
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            for name, value in self.settings.items():
                if name == "kkt_solver" and isinstance(value, str):  # an enum member's name
                    value = getattr(piqp.KKTSolver, value)
                setattr(solver.settings, name, value)
            solver.setup(qp.P, qp.q, qp.A, qp.b, qp.G, None, qp.h, qp.lb, qp.ub)
            self._solver = solver
        else:
            self._solver.update(b=qp.b, h_u=qp.h, x_l=qp.lb, x_u=qp.ub)
        solve_start = perf_counter()
        self._solver.solve()
        solve_s = perf_counter() - solve_start
        result = self._solver.result
        return DirectAnswer(
            np.array(result.x, dtype=float),
            {"info": result.info},
            solve_start - start,
            solve_s,
            y=np.array(result.y, dtype=float),
            z=np.array(result.z_u, dtype=float),
            z_box=np.array(result.z_bu, dtype=float) - np.array(result.z_bl, dtype=float),
        )


def solve_directly(
    solver: str, P: Any, q: np.ndarray, G: Any, h: np.ndarray, A: Any, b: np.ndarray,
    lb: np.ndarray, ub: np.ndarray, settings: dict[str, Any],
) -> DirectAnswer:  # fmt: skip
    """Solve ``min z.P.z / 2 + q.z`` s.t. ``G z <= h``, ``A z = b``, ``lb <= z <= ub`` (sparse
    ``P``, ``G``, ``A``) with HiGHS or DAQP (``solver``), keeping the solver's own status.

    The same rows as qpsolvers poses them, with the duals' signs of its Solution (``z``, ``y``,
    ``z_box``; :func:`farkas_proof` tries both signs anyway); ``settings`` are the solver's
    options, checked by the registry.
    """
    start = perf_counter()
    if solver == "highs":
        import highspy

        inf = highspy.kHighsInf
        model = highspy.HighsModel()
        lower = sp.tril(P, format="csc")  # HiGHS takes the Hessian's lower triangle
        hessian = model.hessian_
        hessian.dim_, hessian.start_ = lower.shape[0], lower.indptr
        hessian.index_, hessian.value_ = lower.indices, lower.data
        lp, rows = model.lp_, sp.vstack([G, A], format="csc")
        lp.num_col_, lp.num_row_, lp.col_cost_ = len(q), rows.shape[0], q
        lp.col_lower_, lp.col_upper_ = np.maximum(lb, -inf), np.minimum(ub, inf)
        lp.row_lower_ = np.concatenate([np.full(G.shape[0], -inf), b])
        lp.row_upper_ = np.concatenate([h, b])
        matrix = lp.a_matrix_
        matrix.format_, matrix.num_row_, matrix.num_col_ = (
            highspy.MatrixFormat.kColwise,
            *rows.shape,
        )
        matrix.start_, matrix.index_, matrix.value_ = rows.indptr, rows.indices, rows.data
        highs = highspy.Highs()
        for name, value in settings.items():
            highs.setOptionValue(name, value)
        highs.passModel(model)
        solve_start = perf_counter()
        highs.run()
        solve_s = perf_counter() - solve_start
        found = highs.getSolution()
        extras = {"status": highs.getModelStatus(), "info": highs.getInfo()}
        x, duals = np.array(found.col_value), -np.array(found.row_dual)
        z_box = -np.array(found.col_dual)
    else:
        import daqp

        big = 1e30  # DAQP's infinite bound
        rows = sp.vstack([G, A]).toarray()
        upper = np.concatenate([np.minimum(ub, big), h, b])
        lower = np.concatenate([np.maximum(lb, -big), np.full(G.shape[0], -big), b])
        sense = np.zeros(upper.size, dtype=np.int32)
        sense[len(q) + G.shape[0] :] = 5  # DAQP's equality rows
        solve_start = perf_counter()
        x, _, flag, info = daqp.solve(P.toarray(), q, rows, upper, lower, sense, **settings)
        solve_s = perf_counter() - solve_start
        extras = {"status": flag, "info": info}
        lam = np.asarray(info["lam"], dtype=float)
        x, duals, z_box = np.asarray(x, dtype=float), lam[len(q) :], lam[: len(q)]
    m = G.shape[0]
    return DirectAnswer(x, extras, solve_start - start, solve_s, duals[m:], duals[:m], z_box)

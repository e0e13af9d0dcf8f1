r"""The online re-plans' QP with the states eliminated, solved by DAQP's kept active-set model.

The re-plans of the online loop solve :class:`~rgocp.ocp.qp.RGOCPQP` (box controls, the facet
containment) many times with new vectors only. Its states are determined by the controls: the
equalities ``A z = b`` are ``x_0 = x0`` and ``x_{k+1} = A_d x_k + B_d u_k (+ c_k)``, so with
``z = (f, x)``, ``f = (u, R)`` the free variables,

1. ``A_x x + A_f f = b`` with ``A_x`` square and invertible (block lower triangular with
   identity blocks on its diagonal), so ``x = X_f f + A_x^{-1} b``, ``X_f = -A_x^{-1} A_f``;
2. every row of ``G z <= h`` becomes ``(G_f + G_x X_f) f <= h - G_x A_x^{-1} b`` and every
   finite bound of a state (the nominal endpoint box) a two-sided row of ``X_f``;
3. the cost ``z^T P z / 2`` has no state term (``P`` is diagonal on ``u`` and ``R``), so the
   condensed program ``min f^T P_ff f / 2`` over those rows is the same program in ``f``: the
   same feasible controls and radius, the same optimum (strictly convex: ``P_ff`` is positive
   definite), only fewer variables (91 instead of 232 at 25 steps) and dense rows.

Only the right-hand sides move between solves (``b``: the initial state; ``h``: the target's
support values; the endpoint box), each one solve with ``A_x``'s factors and a product per
solve, while the matrix of step 2 is built once per program. DAQP (a dual active-set method)
keeps its model and its last working set between solves (a warm start: the re-plans of one
program differ a little), where PIQP takes no initial point: on the bench's programs about 5
of 814 rows are active at the optimum, which an active-set method finds in tens of
iterations.

The answer is ``u`` and ``R`` (the states follow from step 1), and it goes through the same
gate as every QP answer: :meth:`~rgocp.ocp.resolve.Program._finish`, whose exact re-check
(:func:`~rgocp.ocp.certificate.recheck`) certifies the plan or refuses it, whatever the solver
reported. So the guarantee does not rest on DAQP's tolerance; a refused answer is a failed
re-plan, as with PIQP. DAQP's primal tolerance is tightened to :data:`PRIMAL_TOL` (its default
1e-6 left rows violated by 5e-7 on the bench's programs; PIQP's answers agree to 1e-9 then).
"""

from __future__ import annotations

from time import perf_counter

import numpy as np
import scipy.linalg as sla

from ..errors import InvalidInputError
from ..ocp import QPRGOCP
from ..ocp.qp_status import QP_STATUS
from ..ocp.resolve import Answer
from ..ocp.result import RGOCPResult, timings
from ..status import Status, map_status

__all__ = ["PRIMAL_TOL", "CondensedQP"]

#: DAQP's primal feasibility tolerance for the condensed re-plans (its default is 1e-6).
PRIMAL_TOL = 1e-10

#: DAQP's infinite bound.
_INF = 1e30

#: DAQP's exit flags as rgocp statuses: the qp:daqp backend's table.
_STATUS = QP_STATUS["daqp"][1]


class CondensedQP(QPRGOCP):
    """:class:`~rgocp.ocp.QPRGOCP` solved condensed by a kept DAQP model (module docstring).

    The constructor is QPRGOCP's with ``solver="qp:daqp"``; the facet containment only (the
    sampled one's ``mu`` would stay free variables: not needed online), else
    :class:`~rgocp.errors.InvalidInputError`.

    Attributes
    ----------
    constraints : ndarray, shape (n_rows, n_free)
        The rows of step 2 (the inequality rows, then the finite state bounds' rows).
    """

    def _build(self, model: tuple | None) -> None:
        super()._build(model)
        qp = self.qp
        if qp.vertex_count:
            raise InvalidInputError(
                "Expected the facet containment for the condensed QP (containment='facets'), "
                f"got {self.problem.containment!r} with {qp.vertex_count} vertices."
            )
        lay = qp.layout
        states = np.arange(lay.x.start, lay.x.stop)
        free = np.concatenate([np.arange(lay.u.start, lay.u.stop), [lay.R]])
        A, G = qp.A.tocsc(), qp.G.tocsc()
        self._lu = sla.lu_factor(A[:, states].toarray())  # step 1
        X_f = -sla.lu_solve(self._lu, A[:, free].toarray())
        # LAPACK's solve with these factors, which lu_solve calls (the same x_b to the bit)
        # without its wrapper's checks: a fifth of the cost per solve.
        self._getrs = sla.get_lapack_funcs("getrs", (self._lu[0],))
        self._G_x = G[:, states].tocsr()
        bounded = np.flatnonzero(np.isfinite(qp.lb[states]) | np.isfinite(qp.ub[states]))
        self._states, self._free, self._bounded, self._X_f = states, free, bounded, X_f
        self._bounded_states = states[bounded]  # their indices in z
        self.constraints = np.vstack([G[:, free].toarray() + self._G_x @ X_f, X_f[bounded]])
        self._H = np.ascontiguousarray(qp.P.toarray()[np.ix_(free, free)])
        self._daqp = None

    def _bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """DAQP's upper and lower bounds (the free variables' own, then the rows) for the
        vectors in force, and the states' part ``A_x^{-1} b`` of step 1."""
        qp = self.qp
        # qp.b is finite (the program's own vector, its x0 checked by the callers of _solve).
        x_b, info = self._getrs(*self._lu, qp.b)
        if info != 0:  # pragma: no cover - A_x has identity diagonal blocks (step 1)
            raise InvalidInputError(f"Expected invertible state rows, LAPACK getrs said {info}.")
        rows = qp.h - self._G_x @ x_b
        lb_x, ub_x = qp.lb[self._bounded_states], qp.ub[self._bounded_states]
        near = x_b[self._bounded]
        upper = np.concatenate(
            [np.minimum(qp.ub[self._free], _INF), rows, np.minimum(ub_x - near, _INF)]
        )
        lower = np.concatenate(
            [np.maximum(qp.lb[self._free], -_INF), np.full(rows.size, -_INF), lb_x - near]
        )
        return upper, np.maximum(lower, -_INF), x_b

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:
        """See :meth:`~rgocp.ocp.resolve.Program.solve`: only vectors change. The result has
        ``backend="qp:daqp"``; ``timings_ms`` adds ``solver``: DAQP's own setup and solve."""
        import daqp

        qp = self.qp
        qp._write(target, nominal_endpoint, x0)  # checked by the caller
        self.target, self.endpoint, self.x0 = qp.target, qp.endpoint, qp.x0
        start = perf_counter()
        upper, lower, x_b = self._bounds()
        solver_start = perf_counter()
        try:
            if self._daqp is None:
                self._daqp = daqp.Model()
                sense = np.zeros(upper.size, dtype=np.int32)
                self._daqp.setup(self._H, np.zeros(len(self._free)), self.constraints, upper,
                                 lower, sense)  # fmt: skip
                self._daqp.settings = {"primal_tol": PRIMAL_TOL, **self.settings}
            else:
                self._daqp.update(bupper=upper, blower=lower)
            f, _, flag, info = self._daqp.solve()
            error = None
        except Exception as exc:  # a backend's own exception becomes a status
            f, flag, info, error = None, None, {}, f"{type(exc).__name__}: {exc}"
        bare = perf_counter() - solver_start
        build = self._build_time()
        status = Status.SOLVER_ERROR if error else map_status(_STATUS, flag, "DAQP")
        words = f"daqp raised {error}" if error else f"daqp: exit flag {flag}"
        self.solver_iterations = info.get("iterations")
        self.solver_ms = 1e3 * bare
        finite = f is not None and bool(np.all(np.isfinite(f)))
        if status is Status.OPTIMAL and not finite:
            status, words = Status.SOLVER_ERROR, f"{words}, but no finite point came back"
        if status is Status.OPTIMAL:
            p = self.problem
            x = (self._X_f @ f + x_b).reshape(p.N + 1, p.dynamics.n_state)
            u = f[:-1].reshape(p.N, p.dynamics.n_control)
            self.answer = Answer(u, x, float(f[-1]), None)
        else:
            self.answer = None
        elapsed = perf_counter() - start
        return self._finish(status, words, timings(build, elapsed, bare))

r"""The exact containment posed straight to Clarabel: the RG-OCP as a conic program, built once.

cvxpy canonicalises the exact (second-order cone) containment in tens of milliseconds before
Clarabel's few milliseconds of work, which is most of a first solve and all of the online loop's
budget. This module writes the same program in Clarabel's standard form directly,

.. math:: \min_z \tfrac12 z^T P z \quad \text{s.t.} \quad A z + s = b,\ s \in K,

on the matrices of :class:`~rgocp.ocp.qp.RGOCPQP` (``z = [vec(u), vec(x), R]``): its equalities
in the zero cone, its inequalities and finite bounds in the non-negative cone, and one
second-order cone ``(t, w) : |w| <= t`` of dimension ``m + 1`` per target point ``p_i``,

.. math:: t = (1 - \tau) R - \varepsilon |G^+|_2, \qquad w = G^+ (p_i - P x_N),

which is :class:`~rgocp.ocp.containment.ExactContainment`'s row. Only ``b`` carries the data that
moves between solves (target points, pad, initial state, nominal endpoint), updated in place in
the persistent solver (presolve off, so Clarabel allows it). Every answer is re-checked exactly
(:func:`~rgocp.ocp.certificate.recheck`) before it is certified, as on the other paths.
"""

from __future__ import annotations

import dataclasses
from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..checks import as_positive_int
from ..errors import InvalidInputError
from ..status import Status
from .assemble import RawAnswer, assemble
from .clarabel_form import clarabel_settings, clarabel_status
from .containment import CERTIFICATE_MARGIN
from .problem import RGOCP
from .qp import RGOCPQP
from .resolve import Resolvable
from .result import RGOCPResult

__all__ = ["ConicRGOCP"]


class ConicRGOCP(Resolvable):
    """The RG-OCP with the exact containment (box controls, no obstacles), for Clarabel directly.

    Parameters
    ----------
    problem : RGOCP
        Linear dynamics, ``control_set="box"``, no obstacles, ``containment="exact"``.
    spare : int, optional
        Cones built beyond the target's hull vertices (they repeat a point, and cost solver time),
        so that re-solves with a few more points do not rebuild: for loops whose targets vary.
    **settings
        Clarabel settings (``tol_feas=1e-9``, ``max_iter=100``, ...); unknown ones are an error.

    Attributes
    ----------
    solver_ms, solver_iterations
        Clarabel's, as in :class:`~rgocp.ocp.resolve.Resolvable`.
    """

    def __init__(self, problem: RGOCP, *, spare: int = 0, **settings: Any) -> None:
        if not isinstance(problem, RGOCP) or problem.containment != "exact":
            raise InvalidInputError(
                "Expected `problem` to be an RGOCP with containment='exact' for the conic path, "
                f"got {getattr(problem, 'containment', type(problem).__name__)!r}."
            )
        start = perf_counter()
        self.qp = RGOCPQP(problem, conic=True)
        self.problem = problem
        self._settings = clarabel_settings(**settings)
        self._spare = as_positive_int(spare, "spare", 0)
        self._assemble(len(problem.target.vertices) + self._spare)
        self._build_time = perf_counter() - start
        self._solves = 0
        self.solver_ms = float("nan")
        self.solver_iterations = 0

    def _assemble(self, capacity: int) -> None:
        """Stack the cones and create the persistent solver, with room for ``capacity`` points."""
        import clarabel

        qp, p = self.qp, self.problem
        lay = qp.layout
        size = lay.size
        G_rows, _ = qp.bounds_as_rows()
        m = p.dynamics.n_control
        pinv = qp.containment.pinv  # (m, d)
        final = lay.x.start + p.N * p.dynamics.n_state + np.asarray(p.position_indices)
        # Per point: row 0 is t = (1 - tau) R - pad |G^+|, rows 1..m are w = G^+ (p - x_N).
        base = (m + 1) * np.arange(capacity)[:, None, None]  # (V, 1, 1)
        d = len(final)
        rows = np.concatenate(
            [
                base.ravel(),
                np.broadcast_to(base + 1 + np.arange(m)[:, None], (capacity, m, d)).ravel(),
            ]
        )
        cols = np.concatenate(
            [np.full(capacity, lay.R), np.broadcast_to(final, (capacity, m, d)).ravel()]
        )
        vals = np.concatenate(
            [np.full(capacity, -(1.0 - CERTIFICATE_MARGIN)), np.tile(pinv.ravel(), capacity)]
        )
        cone_rows = sp.csc_matrix((vals, (rows, cols)), shape=(capacity * (m + 1), size))
        self._A = sp.vstack([qp.A, G_rows, cone_rows], format="csc")
        self._n_eq, self._n_in = qp.A.shape[0], G_rows.shape[0]
        self._capacity = capacity
        self._cones = [
            clarabel.ZeroConeT(self._n_eq),
            clarabel.NonnegativeConeT(self._n_in),
            *[clarabel.SecondOrderConeT(m + 1)] * capacity,
        ]
        P = sp.triu(qp.P, format="csc")
        self._b = self._vector()
        self._solver = clarabel.DefaultSolver(
            P, qp.q, self._A, self._b, self._cones, self._settings
        )

    def _vector(self) -> np.ndarray:
        """``b`` for the current target, pad, initial state and nominal endpoint."""
        qp, m = self.qp, self.problem.dynamics.n_control
        _, h = qp.bounds_as_rows()
        cone = np.zeros((self._capacity, m + 1))
        points = qp.target.vertices
        cone[:, 0] = -qp.target.pad * qp.containment.pinv_norm
        cone[: len(points), 1:] = points @ qp.containment.pinv.T
        cone[len(points) :, 1:] = cone[0, 1:]  # spare cones repeat the first point
        return np.concatenate([qp.b, h, cone.ravel()])

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:
        """See :meth:`Resolvable.solve`: only ``b`` changes; a target with more hull vertices
        than the built cones rebuilds the solver (with ``spare`` more)."""
        build = self._build_time if self._solves == 0 else 0.0
        start = perf_counter()
        self.qp.update(target, nominal_endpoint, x0)
        if len(self.qp.target.vertices) > self._capacity:
            self._assemble(len(self.qp.target.vertices) + max(self._spare, 4))
            build += perf_counter() - start
        else:
            self._b = self._vector()
            self._solver.update(b=self._b)
        solve_start = perf_counter()
        solution = self._solver.solve()
        self._solves += 1
        self.solver_ms = 1e3 * float(solution.solve_time)
        self.solver_iterations = int(solution.iterations)
        status, reason = clarabel_status(solution.status)
        result = self._result(status, reason, np.asarray(solution.x))
        elapsed = perf_counter() - solve_start
        timings = {
            "build": 1e3 * build,
            "solve": 1e3 * elapsed,
            "total": 1e3 * (build + elapsed),
            "solver": self.solver_ms,
        }
        return dataclasses.replace(result, timings_ms=timings)

    def _result(self, status: str, reason: str, z: np.ndarray) -> RGOCPResult:
        p, qp = self.problem, self.qp
        raw = RawAnswer(status, reason, None, backend="conic:clarabel")
        if status in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE):
            u, _, R, _ = qp.unpack(z)
            raw = dataclasses.replace(raw, u=u, R=R)
        elif status is Status.INFEASIBLE and self.diagnose:
            from .diagnosis import diagnose  # cvxpy, for the infeasible case only

            raw = dataclasses.replace(raw, message=diagnose(p, "CLARABEL", qp.target))
        return assemble(raw, qp.certifier, target=qp.target, endpoint=qp.endpoint, x0=qp.x0)

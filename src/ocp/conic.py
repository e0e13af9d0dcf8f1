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
the persistent solver (presolve off, so Clarabel allows it).
"""

from __future__ import annotations

from time import perf_counter

import numpy as np
import scipy.sparse as sp

from ..checks import as_positive_int
from ..status import Status
from .clarabel_form import PersistentClarabel
from .containment import CERTIFICATE_MARGIN
from .qp import RGOCPQP
from .resolve import Program
from .result import RGOCPResult

__all__ = ["ConicRGOCP"]


class ConicRGOCP(Program):
    """The RG-OCP with the exact containment (box controls, no obstacles), for Clarabel directly.

    The constructor is :class:`~rgocp.ocp.resolve.Program`'s (the backend is
    ``conic:clarabel``; ``settings`` are Clarabel's, ``tol_feas=1e-9``, ``max_iter=100``, ...),
    with one option of its own:

    spare : int, optional
        Cones built beyond the target's hull vertices (they repeat a point, and cost solver time),
        so that re-solves with a few more points do not rebuild: for loops whose targets vary.
    """

    family = "conic"
    default = "conic:clarabel"
    own_options = ("spare",)

    def _build(self, model: tuple | None, spare: int = 0) -> None:
        self.qp = qp = RGOCPQP(self.problem, conic=True, model=model)
        self.model, self.certifier = qp.model, qp.certifier
        self._spare = as_positive_int(spare, "spare", 0)
        self._assemble(len(self.problem.target.vertices) + self._spare)
        self.solver_iterations = 0

    def _assemble(self, capacity: int) -> None:
        """Stack the cones and create the persistent solver, with room for ``capacity`` points.

        Iterative refinement of the KKT solves is off (a third of the solve time of HCW's
        re-solves, CPU 34 ms against 20 ms at ``n = 0.02``, the same iterates to 1e-9 in the
        cost); a solve that is not accepted without it is repeated with it.
        """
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
        cones = [
            clarabel.ZeroConeT(self._n_eq),
            clarabel.NonnegativeConeT(self._n_in),
            *[clarabel.SecondOrderConeT(m + 1)] * capacity,
        ]
        data = {"q": qp.q, "A": self._A, "b": self._vector()}
        self._solver = PersistentClarabel(
            qp.P, cones, retry_with_refinement=True, data=data, **self.settings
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
        """See :meth:`~rgocp.ocp.resolve.Program.solve`: only ``b`` changes; a target with
        more hull vertices than the built cones rebuilds the solver (with ``spare`` more)."""
        build = self._build_time()
        start = perf_counter()
        qp = self.qp
        qp._write(target, nominal_endpoint, x0)  # checked by the caller
        self.target, self.endpoint, self.x0 = qp.target, qp.endpoint, qp.x0
        if len(qp.target.vertices) > self._capacity:
            self._assemble(len(qp.target.vertices) + max(self._spare, 4))
            build += perf_counter() - start
        self._b = self._vector()  # read by rgocp.bench.cbf
        solve_start = perf_counter()
        try:
            outcome = self._solver.solve(b=self._b)
        except MemoryError as exc:  # a status with its reason, not a crash
            self.answer = None
            words = f"Clarabel ran out of memory: {exc}"
            return self._finish(Status.SOLVER_ERROR, words, clock=(build, solve_start, None))
        self.solver_ms = 1e3 * outcome.seconds
        self.solver_iterations = outcome.iterations
        self.answer = qp.unpack(outcome.x) if outcome.accepted else None
        words = f"Clarabel: {outcome.code}"
        return self._finish(outcome.status, words, clock=(build, solve_start, outcome.seconds))

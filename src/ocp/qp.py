r"""The convex RG-OCP as a sparse quadratic program, built once, for the QP solvers of qpsolvers.

With box controls and no obstacles the lossless convex program of :mod:`rgocp.ocp.convex` has a
quadratic cost and linear constraints only. In qpsolvers' convention

.. math:: \min_z \tfrac12 z^T P z + q^T z \quad \text{s.t.} \quad
          G z \le h,\ A z = b,\ lb \le z \le ub,

with ``z = [vec(u), vec(x), R, vec(mu)]`` (the variables of :class:`~rgocp.ocp.ConvexRGOCP`,
row-major: ``u[k, i]`` at ``k m + i``, ``x[k, i]`` after the controls, then ``R_delta``, then
``mu[i, j]`` at ``i M + j``):

- ``A z = b``: ``x_0 = x0``; ``x_{k+1} = A_d x_k + B_d u_k``; for the sampled containment
  ``sum_j mu_ij - (1 - tau) R = 0`` and ``P x_N + sum_j mu_ij (P G_N s_j) = y_i``.
- ``G z <= h``: ``+-u_ki + R <= (1 - tau) u_max``; every velocity and finite state limit for
  the whole set, at the samples and between them (:func:`~rgocp.ocp.limits.limit_rows`), rows
  whose number does not grow with ``M``; for the facet containment
  ``-a_f.P x_N - (1 - tau) R b_f <= -h_Y(a_f)`` per facet.
- bounds: ``R >= 0``, ``mu >= 0``, ``|x_N,pos - y_nom| <= (1 - tau) delta_nom``.

``tau`` is :data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`; answers are re-checked exactly
(:func:`~rgocp.ocp.certificate.recheck`). The exact (second-order cone) containment is not a QP.

Only vectors carry the data that moves between solves: the target's vertices or support values
sit in ``b`` or ``h``, the initial state in ``b``, the nominal endpoint in ``lb`` and ``ub``. The
matrices ``P``, ``G``, ``A`` depend on the structure alone (horizon, dynamics, directions,
limits), so an update rewrites a few vector entries in place and never touches a sparsity
pattern. The form is sparse: the states stay variables (banded dynamics rows) instead of being
condensed into dense lower-triangular blocks.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from time import perf_counter

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidInputError
from .assemble import Certifier
from .clarabel_form import Pattern, canonical, cost_matrix
from .containment import CERTIFICATE_MARGIN, FacetContainment
from .limits import limit_rows
from .problem import RGOCP
from .qp_status import (
    KeptPIQP,
    farkas_proof,
    qp_iterations,
    qp_solver_seconds,
    qp_status,
    solve_directly,
)
from .registry import FAMILIES
from .resolve import Answer, Program
from .result import RGOCPResult

__all__ = ["QPRGOCP", "RGOCPQP"]


@dataclass(frozen=True)
class _Layout:
    """Where each variable sits in ``z``."""

    u: slice
    x: slice
    R: int
    mu: slice
    size: int


class RGOCPQP:
    """The matrices of the convex RG-OCP (box controls, no obstacles) in qpsolvers' convention.

    Built once per problem structure; :meth:`update` moves the target, the nominal endpoint or
    the initial state by rewriting vector entries only.

    Parameters
    ----------
    problem : RGOCP
        Linear dynamics, ``control_set="box"``, no obstacles, a facet or sampled containment
        (the exact one with ``conic``): else :class:`~rgocp.errors.InvalidInputError` naming
        what is not, and the cvxpy path, which takes every convex case.
    conic : bool
        Leave the exact containment's cone rows to :class:`~rgocp.ocp.conic.ConicRGOCP` (no
        containment rows here for ``containment="exact"``).
    model : (A, B, c), optional
        A discrete affine model to pose the program on, as :class:`~rgocp.ocp.resolve.Program`'s.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n_z, n_z)
        Diagonal: ``w_u`` on the controls, ``N w_R`` on ``R``.
    q : ndarray, shape (n_z,)
        Zero.
    G, h : csc_matrix, shape (n_in, n_z) and ndarray, shape (n_in,)
        Control and dual-norm state rows.
    A, b : csc_matrix, shape (n_eq, n_z) and ndarray, shape (n_eq,)
        Initial state, dynamics, ``sum mu = R`` and containment rows.
    lb, ub : ndarray, shape (n_z,)
        ``R >= 0``, ``mu >= 0``, the nominal endpoint box; infinite elsewhere.
    """

    def __init__(self, problem: RGOCP, conic: bool = False, model: tuple | None = None) -> None:
        FAMILIES["conic" if conic else "qp"].require(problem, affine_model=model is not None)
        self.problem = p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        pos = np.asarray(p.position_indices)
        S = p.directions
        # The certifier checks the model and builds its response and containment rows; the
        # program's rows are posed on them.
        self.certifier = c = Certifier(p, model)
        self.model, self.response, self.containment = c.model, c.response, c.target_rows
        A_k, B_k, c_k = self.model
        G_off = self.response.constant  # (N+1, n, m)
        facets = isinstance(self.containment, FacetContainment)
        V = len(p.target_vertices) if p.containment == "sampled" else 0
        M, d = len(S), len(pos)
        self.vertex_count = V
        tight = 1.0 - CERTIFICATE_MARGIN
        nu, nx, nmu = N * m, (N + 1) * n, V * M
        lay = _Layout(
            u=slice(0, nu),
            x=slice(nu, nu + nx),
            R=nu + nx,
            mu=slice(nu + nx + 1, nu + nx + 1 + nmu),
            size=nu + nx + 1 + nmu,
        )
        self.layout = lay
        ox, oR, omu = lay.x.start, lay.R, lay.mu.start
        k = np.arange(N)[:, None, None]  # broadcast over the steps

        # Equalities, in row blocks: x_0 = x0; dynamics; sum mu = R; containment (sampled).
        eq = Pattern()
        eq.add(np.arange(n), ox + np.arange(n), 1.0)
        rows = n + k * n + np.arange(n)[None, :, None]  # (N, n, 1): row of x_{k+1, i}
        eq.add(rows, ox + (k + 1) * n + np.arange(n)[None, :, None], 1.0)
        eq.add(rows, ox + k * n + np.arange(n)[None, None, :], -A_k)
        eq.add(rows, k * m + np.arange(m)[None, None, :], -B_k)
        r_sum = n + N * n
        i, j = np.arange(V)[:, None], np.arange(M)[None, :]
        eq.add(r_sum + i, omu + i * M + j, 1.0)
        eq.add(r_sum + np.arange(V), oR, -tight)
        r_in = r_sum + V
        reach = S @ G_off[N][pos].T  # (M, d): endpoint offset per unit direction
        a = np.arange(d)
        eq.add(r_in + i * d + a[None, :], ox + N * n + pos[None, :], 1.0)
        eq.add(
            r_in + i[:, :, None] * d + a[None, None, :],
            omu + i[:, :, None] * M + j[:, :, None],
            reach[None, :, :],
        )
        self.A = eq.csc((r_in + V * d, lay.size))
        self._b_x0 = slice(0, n)
        self._b_vertices = slice(r_in, r_in + V * d)
        self.b = np.zeros(self.A.shape[0])
        if c_k is not None:
            self.b[n : n + N * n] = c_k.ravel()

        # Inequalities: +-u + R <= u_max, the worst-case rows of every state limit, facets.
        ineq = Pattern()
        row = ineq.box_rows(0, np.arange(nu), oR)
        h = [np.full(2 * nu, tight * p.u_max)]
        table = limit_rows(p, self.response)  # every state limit, between samples too
        X, U, L = table.X.tocoo(), table.U.tocoo(), table.bound.size
        ineq.add(row + X.row, ox + X.col, X.data)
        ineq.add(row + U.row, U.col, U.data)
        ineq.add(row + np.arange(L), oR, table.radius)
        h.append(table.bound)
        row += L
        if facets:
            normals, offsets = self.containment.normals, self.containment.offsets
            F = len(normals)
            f = np.arange(F)[:, None]
            ineq.add(row + f, ox + N * n + pos[None, :], -normals)
            ineq.add(row + np.arange(F), oR, -tight * offsets)
            self._h_support = slice(sum(len(part) for part in h), sum(len(part) for part in h) + F)
            h.append(np.zeros(F))
            row += F
        self.G = ineq.csc((row, lay.size))
        self.h = np.concatenate(h)

        self.P = cost_matrix(p, lay.size, np.arange(nu), lay.R)
        self.q = np.zeros(lay.size)
        self.lb = np.full(lay.size, -np.inf)
        self.ub = np.full(lay.size, np.inf)
        self.lb[lay.R] = 0.0
        self.lb[lay.mu] = 0.0
        self._endpoint = lay.x.start + N * n + pos
        self._rows_form: tuple[sp.csc_matrix, np.ndarray] | None = None
        self.target, self.endpoint, self.x0 = p.target, p.nominal_endpoint, p.x0
        self.update(p.target, p.nominal_endpoint, p.x0)

    def update(
        self,
        target: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
    ) -> None:
        """Rewrite the vector entries that hold the target, the endpoint and the initial state.

        The arguments are those of :meth:`~rgocp.ocp.resolve.Program.solve`. For the sampled
        containment the target's outer polytope must have as many vertices as the built program
        (else :class:`~rgocp.errors.InvalidInputError`; build a new one).
        """
        self._write(*self.problem.checked_update(target, nominal_endpoint, x0))

    def _write(
        self,
        new_target: object | None,
        endpoint: np.ndarray | None,
        start_state: np.ndarray | None,
    ) -> None:
        """:meth:`update` of values checked already (``checked_update``'s; None where
        unchanged): the families' ``_solve``, whose callers check them (``Program.solve``, the
        online loop with its own), write through here rather than check them a second time."""
        p = self.problem
        if new_target is not None:
            if isinstance(self.containment, FacetContainment):
                self.h[self._h_support] = -self.containment.support_of(new_target)
            elif self.vertex_count:
                vertices = new_target.outer_vertices
                if len(vertices) != self.vertex_count:
                    raise InvalidInputError(
                        f"Expected `target` with {self.vertex_count} (outer) vertices for this "
                        f"built QP, got {len(vertices)}: build a new one, or use "
                        "containment='facets', whose size does not depend on the target."
                    )
                self.b[self._b_vertices] = vertices.reshape(-1)
            self.target = new_target
        if endpoint is not None:
            self.lb[self._endpoint] = endpoint - (1.0 - CERTIFICATE_MARGIN) * p.delta_nom
            self.ub[self._endpoint] = endpoint + (1.0 - CERTIFICATE_MARGIN) * p.delta_nom
            self.endpoint = endpoint
        if start_state is not None:
            self.b[self._b_x0] = start_state
            self.x0 = start_state

    def bounds_as_rows(self) -> tuple[sp.csc_matrix, np.ndarray]:
        """``G`` and ``h`` with the finite bounds appended as rows, for solvers without bounds.

        The stacked matrix is built on the first call and reused; ``h`` is rebuilt from the
        current bounds on every call.
        """
        finite_lb = np.flatnonzero(np.isfinite(self.lb))
        finite_ub = np.flatnonzero(np.isfinite(self.ub))
        if self._rows_form is None:
            size = self.layout.size
            lower, upper = (  # one entry per row, straight in CSR
                sp.csr_matrix((np.full(c.size, sign), c, np.arange(c.size + 1)), (c.size, size))
                for sign, c in ((-1.0, finite_lb), (1.0, finite_ub))
            )
            G = canonical(sp.vstack([self.G, lower, upper], format="csc"))
            self._rows_form = (G, np.empty(G.shape[0]))
        G, h = self._rows_form
        h[: len(self.h)] = self.h
        h[len(self.h) : len(self.h) + finite_lb.size] = -self.lb[finite_lb]
        h[len(self.h) + finite_lb.size :] = self.ub[finite_ub]
        return G, h

    def feasible_bounds(self) -> np.ndarray:
        """Bounds on ``|z_i|`` over every feasible ``z``, shape (size,), for
        :func:`~rgocp.ocp.qp_status.farkas_proof`.

        1. The rows ``+-u_ki + R <= (1 - tau) u_max`` with ``R >= 0`` give ``|u_ki| <= u_max``
           and ``R <= u_max``; ``mu >= 0`` with ``sum_j mu_ij = (1 - tau) R`` gives
           ``mu_ij <= u_max``.
        2. The dynamics rows from ``x_0 = x0``: ``|x_{k+1}| <= |A_k| |x_k| + |B_k| u_max +
           |c_k|`` componentwise, by the triangle inequality (infinite if it overflows: then
           nothing rests on it).
        """
        p, lay = self.problem, self.layout
        A_k, B_k, c_k = self.model
        bounds = np.full(lay.size, float(p.u_max))
        state = np.abs(np.asarray(self.x0, dtype=float))
        states = [state]
        for k in range(p.N):
            state = np.abs(A_k[k]) @ state + np.abs(B_k[k]).sum(axis=1) * p.u_max
            states.append(state if c_k is None else state + np.abs(c_k[k]))
            state = states[-1]
        bounds[lay.x] = np.concatenate(states)
        return bounds

    def farkas(self, G: sp.csc_matrix, h: np.ndarray, lb, ub, answer: object) -> tuple[bool, str]:
        """:func:`~rgocp.ocp.qp_status.farkas_proof` of this QP (with the rows ``G``, ``h``
        and bounds ``lb``, ``ub`` the solver was given), the states' multipliers recomputed
        from the initial-state and dynamics rows (the first ``(N + 1) n`` of ``A``)."""
        rows = slice(0, self.layout.x.stop - self.layout.x.start)
        bounds = self.feasible_bounds()
        return farkas_proof(self.A, self.b, G, h, lb, ub, bounds, answer, (rows, self.layout.x))

    def unpack(self, z: np.ndarray) -> Answer:
        """Split a solution vector into ``u (N, m)``, ``x (N+1, n)``, ``R`` and ``mu (V, M)``
        (None but for the sampled containment)."""
        p, lay = self.problem, self.layout
        u = z[lay.u].reshape(p.N, p.dynamics.n_control)
        x = z[lay.x].reshape(p.N + 1, p.dynamics.n_state)
        mu = z[lay.mu].reshape(self.vertex_count, len(p.directions)) if self.vertex_count else None
        return Answer(u, x, float(z[lay.R]), mu)


#: Solvers of qpsolvers that take box bounds natively; the others get them as rows of ``G``.
_NATIVE_BOUNDS = frozenset({"osqp", "piqp", "proxqp", "highs", "daqp"})


class QPRGOCP(Program):
    """Solve the convex RG-OCP (box controls, no obstacles) with a QP solver of qpsolvers.

    The constructor is :class:`~rgocp.ocp.resolve.Program`'s, with a ``qp:`` backend
    (``"qp:piqp"``, the default, ``"qp:osqp"``, ...) or its bare qpsolvers name (``"piqp"``);
    ``model`` poses the program on an affine model (:class:`RGOCPQP`).

    Attributes
    ----------
    qp : RGOCPQP
        The matrices, built once.
    """

    family = "qp"
    default = "qp:piqp"

    def _build(self, model: tuple | None) -> None:
        self.qp = qp = RGOCPQP(self.problem, model=model)
        self.model, self.certifier, self.solver = qp.model, qp.certifier, self.backend.solver
        self._kept: KeptPIQP | None = None

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:
        """See :meth:`~rgocp.ocp.resolve.Program.solve`: only vectors change. The result has
        ``backend="qp:<solver>"``; ``timings_ms`` adds ``solver``: its own setup and solve."""
        qp = self.qp
        qp._write(target, nominal_endpoint, x0)  # checked by the caller (Program._solve)
        self.target, self.endpoint, self.x0 = qp.target, qp.endpoint, qp.x0
        start = perf_counter()
        if self.solver in _NATIVE_BOUNDS:
            G, h, lb, ub = qp.G, qp.h, qp.lb, qp.ub
        else:
            (G, h), lb, ub = qp.bounds_as_rows(), None, None
        try:
            with warnings.catch_warnings():
                # qpsolvers warns on every unconverged exit; the status carries it instead.
                warnings.simplefilter("ignore")
                if self.solver == "piqp":  # set up once, then only its vectors updated
                    if self._kept is None:
                        self._kept = KeptPIQP(self.settings)
                    solution = self._kept.solve(qp)
                elif self.solver in ("highs", "daqp"):  # their own codes: not via qpsolvers
                    data = (qp.P, qp.q, G, h, qp.A, qp.b, lb, ub)
                    solution = solve_directly(self.solver, *data, self.settings)
                else:
                    import qpsolvers  # here: its import loads every solver interface it has

                    problem = qpsolvers.Problem(qp.P, qp.q, G, h, qp.A, qp.b, lb, ub)
                    solution = qpsolvers.solve_problem(problem, solver=self.solver, **self.settings)
            error = None
        except Exception as exc:  # a backend's own exception becomes a status
            solution, error = None, f"{type(exc).__name__}: {exc}"
        build = self._build_time()
        proof = functools.partial(qp.farkas, G, h, lb, ub)
        status, words, z = qp_status(self.solver, solution, error, proof)
        self.solver_iterations = qp_iterations(solution)
        bare = qp_solver_seconds(solution)
        self.solver_ms = 1e3 * bare
        self.answer = None if z is None else qp.unpack(z)
        return self._finish(status, words, clock=(build, start, bare))

r"""The linear SCP formulation: exact dynamics and limits, the containment, RTC obstacle rows.

For linear dynamics everything but the obstacle rows is convex: the states are tied by the
exact discrete dynamics, the limits are the exact dual-norm rows of :mod:`~rgocp.ocp.rows`, and
the containment is the form the problem asks (:mod:`~rgocp.ocp.containment`), posed as the
convex program poses it:

- ``"facets"`` (a linear row per facet) and ``"exact"`` (a cone row per hull vertex), the rows
  of :mod:`~rgocp.ocp.containment`: affine (or a norm of an affine map) in ``(x_N, R)``, and
  ``x_N`` is affine in ``u`` through the exact dynamics rows, so they are convex in the SCP's
  variables and enter every subproblem unchanged: nothing of them is linearised, each is the
  condition the certificate proves (tightened by ``tau``), and the certificate re-checks these
  very rows, without ``tau`` (:meth:`~rgocp.ocp.containment.Containment.check`);
- ``"sampled"``: linear in ``mu = R Lambda`` (the paper's ``y_i = sum_j lambda_ij x_j(T)`` on
  the outer vertices, :func:`~rgocp.ocp.containment.combination_rows`); ``lifted=False`` keeps the
  paper's bilinear ``Y = Lambda X_delta(T_f)`` and linearises it (sampled form only).

The obstacle rows on the RTC ellipsoids are linear plus concave in the states, so their
linearisation is a conservative restriction and every iterate is safe
(:meth:`LinearFormulation._linear_obstacles`). The start is the convex program of
:mod:`~rgocp.ocp.convex` in the same containment form; without obstacles the SCP stops at once
there.
"""

from __future__ import annotations

import dataclasses

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..errors import InvalidInputError
from ..sequential import NonconvexConstraint, SCPProblem, SCPResult, SCPSettings, SCPSolver
from ..sequential.linearization import SPARSE_ENTRY_LIMIT
from .assemble import Certifier
from .containment import CERTIFICATE_MARGIN, Containment, combination_rows
from .convex import ConvexRGOCP
from .problem import RGOCP
from .result import RGOCPResult, normalise_rows
from .rows import trajectory_rows
from .scp_direct import check_capacity, start_coefficients, start_point

__all__ = ["LinearFormulation"]


class LinearFormulation:
    """Linear dynamics: exact dynamics and limits; the problem's containment; RTC rows.

    Parameters
    ----------
    problem : RGOCP
        Its ``containment`` is the form posed ("facets", "exact" or "sampled").
    lifted : bool
        For the sampled form: containment in ``mu = R Lambda`` (linear, exact) or the paper's
        bilinear form (the problem must then ask for "sampled").
    """

    name = "linear"

    def __init__(self, problem: RGOCP, lifted: bool = True) -> None:
        self.problem = p = problem
        if not lifted and p.containment != "sampled":
            raise InvalidInputError(
                "Expected containment 'sampled' for the bilinear form (`lifted` False "
                f"linearises the paper's sampled rows), got {p.containment!r}."
            )
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.lifted = lifted
        self.u = cp.Variable((N, m), name="u")
        self.radius = cp.Variable(nonneg=True, name="R_delta")
        self._x0 = cp.Parameter(n, name="x0", value=p.x0)
        self._endpoint = cp.Parameter(
            len(p.position_indices), name="nominal_endpoint", value=p.nominal_endpoint
        )
        # The gate's re-check is of this model, response and (facets, exact) containment rows.
        self._certifier = Certifier(p)
        model, self._response = self._certifier.model, self._certifier.response
        self._G = self._response.constant  # G_k (N+1, n, m); the SCP offsets from step 0
        self.x = cp.Variable((N + 1, n), name="x")
        self.constraints = trajectory_rows(
            p, self.x, self.u, self.radius, model, self._response, self._x0, self._endpoint
        )
        self.variables = [self.u, self.x, self.radius]
        self.nonconvex: list[NonconvexConstraint] = []
        #: The containment rows, and the certificate's check of them (facets and exact forms).
        self.containment: Containment | None = None
        #: The sampled form's coefficients (``mu`` or ``lam``, (V, M)), None for the others.
        self.coefficients: cp.Variable | None = None
        if p.containment == "sampled":
            self._pose_sampled(lifted)
        else:
            self.containment = self._certifier.target_rows
            self._capacity = self.containment.capacity_needed(p.target)
            final = self.x[N, p.position_indices]
            self.constraints += self.containment.cvxpy_rows(final, self.radius, self._capacity)
            self.containment.update(p.target)
        if p.obstacles:
            self.nonconvex.append(self._linear_obstacles())

    def engine(self, settings: SCPSettings) -> SCPSolver:
        """The SCvx loop on the cvxpy problem of the SCP's cost, rows and trust variables."""
        p = self.problem
        cost = 0.5 * p.control_weight * cp.sum_squares(self.u)
        cost += 0.5 * p.radius_weight * p.N * cp.square(self.radius)
        trust = [v for v in (self.u, self.radius, self.coefficients) if v is not None]
        self.backend = f"cvxpy:{settings.solver.lower()}"
        problem = SCPProblem(
            self.variables, cost, self.constraints, self.nonconvex, trust_region_variables=trust
        )
        return SCPSolver(problem, settings)

    def certifier(self) -> Certifier:
        """The exact re-check, of the very model and containment rows posed."""
        return self._certifier

    def why_infeasible(self, first: RGOCPResult, solver: str) -> tuple[str, str]:
        """The convex start's own diagnosis: infeasible without obstacles already, since they
        only remove controls."""
        return first.reason, first.backend

    def _pose_sampled(self, lifted: bool) -> None:
        """The sampled rows: ``mu = R Lambda`` (linear) or the bilinear ``Lambda`` (linearised)."""
        p = self.problem
        V, M = len(p.target_vertices), len(p.directions)
        self.coefficients = cp.Variable((V, M), nonneg=True, name="mu" if lifted else "lam")
        self.variables.append(self.coefficients)
        self.vertices = np.array(p.target_vertices)
        self._vertex_parameter = cp.Parameter(self.vertices.shape, name="target_vertices")
        self._vertex_parameter.value = self.vertices
        if lifted:
            pos = p.position_indices
            # sum_j mu_ij = R, without the margin SampledContainment poses them with
            reach = p.directions @ self._G[p.N][pos].T  # (M, d)
            self.constraints += combination_rows(
                self.x[p.N, pos], self.radius, self.coefficients, reach, self._vertex_parameter
            )
            return
        entries = V * len(p.position_indices) * (M + 2)  # its Jacobian: x, R and Lambda
        if entries > SPARSE_ENTRY_LIMIT:
            raise InvalidInputError(
                f"Expected `lifted` True for a target of {V} vertices and {M} directions: "
                f"the bilinear containment's Jacobian has {entries} nonzeros, beyond the "
                f"{SPARSE_ENTRY_LIMIT} the SCP can compile (rgocp.sequential.linearization)"
                ". The lifted form has the same optimum; or use fewer `directions` or "
                "target vertices."
            )
        self.constraints.append(cp.sum(self.coefficients, axis=1) == 1)
        self.nonconvex.append(self._linear_containment())

    def set_values(self, problem: RGOCP) -> None:
        if self.containment is None:
            needed = len(problem.target_vertices)
            check_capacity(len(self.vertices), needed, "(outer) vertices", exact=True)
            self.vertices = np.array(problem.target_vertices)
            self._vertex_parameter.value = self.vertices
        else:
            needed = self.containment.capacity_needed(problem.target)
            check_capacity(self._capacity, needed, f"{self.containment.point_word}s")
            self.containment.update(problem.target)
        self.problem = problem
        self._endpoint.value = problem.nominal_endpoint
        self._x0.value = problem.x0

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """The convex program in the same containment form (its optimum is the SCP's without
        obstacles)."""
        p = problem
        first = ConvexRGOCP(p, solver).solve()
        if not first.success and p.obstacles:  # the crude bound may be too strict
            first = ConvexRGOCP(dataclasses.replace(p, obstacles=()), solver).solve()
        guess = start_point(p, first, states=True)
        if self.coefficients is not None:
            shape = self.coefficients.shape
            guess[self.coefficients.name()] = start_coefficients(first, shape, self.lifted)
        return guess, first

    def coefficients_of(self, scp: SCPResult) -> np.ndarray | None:
        """``Lambda`` (V, M): ``mu / R`` or ``lam``, rows normalised; None for the facets and
        exact forms (their witnesses are the certificate's least-norm offsets)."""
        if self.coefficients is None:
            return None
        return normalise_rows(scp.values[self.coefficients.name()])

    def _linear_containment(self) -> NonconvexConstraint:
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        pos = p.position_indices
        V, d, M = len(p.target_vertices), len(pos), len(p.directions)
        C = p.directions @ self._G[N][pos].T  # (M, d)
        x_columns = N * n + pos  # columns of x[N, pos] in the flattened x
        rows = np.arange(V * d)
        offset_lam = (N + 1) * n + 1
        cols_x = np.tile(x_columns, V)
        cols_R = np.full(V * d, (N + 1) * n)
        cols_lam = offset_lam + (np.repeat(np.arange(V), d * M) * M + np.tile(np.arange(M), V * d))
        rows_lam = np.repeat(rows, M)
        pattern_rows = np.concatenate([rows, rows, rows_lam])
        pattern_cols = np.concatenate([cols_x, cols_R, cols_lam])
        shape = (V * d, (N + 1) * n + 1 + V * M)

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            final = values["x"][N, pos]
            return (
                self.vertices
                - final[None]
                - values["R_delta"] * values[self.coefficients.name()] @ C
            ).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            R, lam = float(values["R_delta"]), values[self.coefficients.name()]
            entries = np.concatenate(
                [
                    -np.ones(V * d),
                    -(lam @ C).ravel(),
                    -R * np.tile(C.T.ravel(), V),  # row (i, a), column (i, j): -R C[j, a]
                ]
            )
            return sp.csr_matrix((entries, (pattern_rows, pattern_cols)), shape=shape)

        pattern = sp.csr_matrix((np.ones(len(pattern_rows)), (pattern_rows, pattern_cols)), shape)
        return NonconvexConstraint(
            fun,
            [self.x, self.radius, self.coefficients],
            jac,
            kind="eq",
            name="containment",
            sparsity=pattern,
        )

    def _linear_obstacles(self) -> NonconvexConstraint:
        r"""RTC obstacle rows over the whole control set, one per obstacle and interval.

        The worst support of interval ``i``'s ellipsoid over the set in the unit normal ``p``
        (derived in :func:`~rgocp.ocp.certificate.limit_excess`, which re-checks it) as a row,

        .. math:: p.c_{nom} + R \rho_i + \sqrt{a^2 - t^2} + h + \epsilon \le 0, \quad
                  t = \max(0, |d_{nom,\perp}| - R \sigma_i),

        with no sampling padding (``epsilon`` the certificate margin of the convex program's
        rows, so that a converged answer, violations within ``feas_tol``, meets the row without
        it). The square root is a concave non-increasing function of the convex ``t``, hence
        concave: its tangent is an upper bound, and the linearised row a safe restriction. It is
        never looser than the crude bound of :func:`~rgocp.ocp.rows.obstacle_rows` (``sqrt <=
        a``), so the convex solution is a feasible start.
        """
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        pos = p.position_indices
        d = len(pos)
        a = 0.5 * p.speed_bound() * p.dt
        normals = np.array([o.normal for o in p.obstacles])  # (O, d)
        offsets = np.array([o.offset for o in p.obstacles])
        normal_part = np.eye(d)[None] - normals[:, :, None] * normals[:, None, :]  # (O, d, d)
        reach = np.stack([self._response.interval_spread(q, pos) for q in normals])  # (O, N)
        sigma = np.stack([self._response.interval_chord_spread(q, pos) for q in normals])
        margin = CERTIFICATE_MARGIN * max(1.0, a)
        n_obstacles = len(normals)
        o_idx, i_idx = (
            g.ravel() for g in np.meshgrid(np.arange(n_obstacles), np.arange(N), indexing="ij")
        )
        rows = np.arange(n_obstacles * N)
        rows_d = np.repeat(rows, d)
        cols_lo = (i_idx[:, None] * n + pos[None]).ravel()
        cols_hi = ((i_idx[:, None] + 1) * n + pos[None]).ravel()
        pattern_rows = np.concatenate([rows_d, rows_d, rows])
        pattern_cols = np.concatenate([cols_lo, cols_hi, np.full(len(rows), (N + 1) * n)])
        shape = (len(rows), (N + 1) * n + 1)

        def parts(values: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
            X = values["x"][:, pos]
            R = float(values["R_delta"])
            centre = 0.5 * (X[:-1] + X[1:])  # (N, d)
            perp = np.einsum("oed,kd->oke", normal_part, 0.5 * (X[1:] - X[:-1]))  # (O, N, d)
            length = np.linalg.norm(perp, axis=-1)
            t = np.clip(length - R * sigma, 0.0, a)
            root = np.sqrt(a**2 - t**2)
            return centre, perp, length, t, root, R

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            centre, _, _, _, root, R = parts(values)
            support = centre @ normals.T  # (N, O)
            return (support.T + R * reach + root + offsets[:, None] + margin).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            _, perp, length, t, root, _ = parts(values)
            slope = np.where(t > 0, -t / np.maximum(root, 1e-12 * a), 0.0)  # d root / d t
            unit = perp / np.where(length > 0, length, 1.0)[..., None]
            d_t_hi = 0.5 * unit  # d t / d x_{i+1} (positions); the negative for x_i
            p_rows = normals[o_idx]
            grad = (slope[..., None] * d_t_hi).reshape(-1, d)
            d_lo = 0.5 * p_rows - grad
            d_hi = 0.5 * p_rows + grad
            d_R = reach.ravel() - slope.ravel() * sigma.ravel()
            entries = np.concatenate([d_lo.ravel(), d_hi.ravel(), d_R])
            return sp.csr_matrix((entries, (pattern_rows, pattern_cols)), shape=shape)

        pattern = sp.csr_matrix((np.ones(len(pattern_rows)), (pattern_rows, pattern_cols)), shape)
        return NonconvexConstraint(
            fun, [self.x, self.radius], jac, kind="ineq", name="obstacles", sparsity=pattern
        )

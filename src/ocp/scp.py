r"""The RG-OCP by sequential convex programming (the design card's method).

Each SCvx iteration (:mod:`rgocp.sequential`) linearises what is nonconvex around the current
iterate, solves the convex subproblem (built once, DPP) with a trust region on the nominal
control, the radius and the coefficients, and accepts or rejects the step on the ratio of actual
to predicted improvement.

- **Linear dynamics.** States are variables tied by the exact discrete dynamics, the limits are
  the exact dual-norm rows of :func:`~rgocp.ocp.convex.set_limits`, and the containment is linear
  in ``mu = R Lambda`` (``lifted=False`` keeps the paper's bilinear ``Y = Lambda X_delta(T_f)``
  and linearises it). What remains nonconvex are the obstacle rows on the RTC: for every
  obstacle and interval, a bound of the ellipsoids' support over the whole control set (see
  :meth:`SCPRGOCP._linear_obstacles`), linear plus concave in the states. The concave part's
  tangent lies above it, so the linearised rows are a conservative restriction (convex-concave
  procedure) and every iterate is safe for the true RTC. The start is the convex program of
  :mod:`rgocp.ocp.convex`, whose cruder obstacle rows imply these: from zero controls the SCP
  starts feasible, and without obstacles it stops at once at the convex optimum.
- **Nonlinear dynamics.** Multiple shooting: the states of the nominal and of every sample
  ``u* + R s_j`` are variables, tied by the one-step maps linearised at each iteration
  (:meth:`~rgocp.dynamics.Dynamics.step`); the paper's bilinear containment is linearised; the
  velocity and state limits hold on every sample, tightened by the per-component padding
  ``eps = R kappa`` of :func:`~rgocp.reach.rollouts.rollouts` (certified only with Lipschitz
  bounds). The start solves the convex program of the dynamics linearised about the nominal,
  re-linearised a few times.
"""

from __future__ import annotations

import dataclasses
from time import perf_counter
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics, offset_response
from ..errors import InvalidInputError
from ..reach.rollouts import rollouts as sampled_rollouts
from ..sequential import NonconvexConstraint, SCPProblem, SCPResult, SCPSettings, SCPSolver
from .control_set import OffsetResponse
from .convex import (
    ConvexRGOCP,
    diagnose,
    dynamics_constraints,
    lifted_containment,
    set_limits,
)
from .problem import RGOCP
from .result import RGOCPResult, normalise_rows

__all__ = ["SCPRGOCP"]

_STATUS = {
    "converged": "solved",
    "converged_infeasible": "converged_infeasible",
    "iteration_limit": "iteration_limit",
    "solver_failure": "solver_failure",
    "stopped_by_callback": "iteration_limit",
}

#: Defaults of the SCvx loop for the RG-OCP; one trust radius bounds the steps of the nominal
#: control (N), of R_delta (N) and of the coefficients (no unit).
DEFAULT_SETTINGS = SCPSettings(
    trust_region="inf",
    trust_radius=0.1,
    penalty=1e4,
    max_iter=100,
    step_tol=1e-7,
    cost_tol=1e-8,
    feas_tol=1e-7,
)


class SCPRGOCP:
    """The RG-OCP posed for :class:`~rgocp.sequential.SCPSolver`, built once.

    Parameters
    ----------
    problem : RGOCP
    solver : str, optional
        cvxpy solver of the subproblems.
    settings : SCPSettings, optional
        Settings of the SCvx loop (:data:`DEFAULT_SETTINGS` by default).
    lifted : bool, optional
        For linear dynamics, write the containment with ``mu = R Lambda`` (linear and exact, so
        only the obstacle rows are linearised); False keeps the paper's bilinear
        ``Y = Lambda X_delta(T_f)`` and linearises it, which converges more slowly.
    **options
        Overrides of ``settings`` fields, or solver settings.
    """

    def __init__(
        self,
        problem: RGOCP,
        solver: str = "CLARABEL",
        settings: SCPSettings | None = None,
        *,
        lifted: bool = True,
        **options: Any,
    ) -> None:
        if not isinstance(problem, RGOCP):
            raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {problem!r}.")
        start = perf_counter()
        if problem.offset_start:
            raise InvalidInputError(
                "Expected `offset_start` = 0 on the SCP path (its rollouts carry the offset from "
                f"the first step), got {problem.offset_start}; use the convex method."
            )
        # The SCP writes the paper's convex combinations of sampled endpoints.
        self.problem = p = dataclasses.replace(problem, containment="sampled")
        settings = (settings or DEFAULT_SETTINGS).replace(solver=solver, **options)
        self.linear = isinstance(p.dynamics, LinearDynamics)
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        V, M = len(p.target_vertices), len(p.directions)
        self.u = cp.Variable((N, m), name="u")
        self.radius = cp.Variable(nonneg=True, name="R_delta")
        # With lifted=True (linear dynamics) the coefficients are mu = R Lambda, else Lambda.
        self.lifted = lifted and self.linear
        name = "mu" if self.lifted else "lam"
        self.coefficients = cp.Variable((V, M), nonneg=True, name=name)
        self.vertices = np.array(p.target_vertices)
        cost = 0.5 * p.control_weight * cp.sum_squares(self.u) + 0.5 * p.radius_weight * N * (
            cp.square(self.radius)
        )
        if self.linear:
            Ad, Bd = p.dynamics.discretize(p.dt)
            A, B = np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m))
            self._G = offset_response(A, B)
            self.x = cp.Variable((N + 1, n), name="x")
            constraints = [self.x[0] == p.x0, *dynamics_constraints(self.x, self.u, A, B, None)]
            spread = OffsetResponse(A, B, p.offsets, p.offset_start).spread()
            constraints += set_limits(p, self.x, self.u, self.radius, spread, p.nominal_endpoint)
            variables = [self.u, self.x, self.radius, self.coefficients]
            if self.lifted:
                constraints += lifted_containment(
                    p, self.x, self.radius, self.coefficients, self._G, cp.Constant(self.vertices)
                )
                nonconvex = []
            else:
                constraints.append(cp.sum(self.coefficients, axis=1) == 1)
                nonconvex = [self._linear_containment()]
            if p.obstacles:
                nonconvex.append(self._linear_obstacles())
        else:
            if p.obstacles:
                raise InvalidInputError(
                    "Obstacles with nonlinear dynamics are not supported yet: the RTC needs a "
                    "speed bound between samples that rgocp cannot derive for a general model; "
                    "use linear dynamics or no obstacles."
                )
            # Multiple shooting: every sample's states are variables, tied by the linearised
            # one-step maps, so every Jacobian is sparse and the limits are convex.
            # Column j n + a of row k is state a of sample j (0 the nominal) at step k.
            self.x = cp.Variable((N + 1, (M + 1) * n), name="x_samples")
            self._theta = _covering_angle(p)
            # Padding per unit radius of the sampled limits, taken once at zero controls.
            self._kappa = sampled_rollouts(
                p.dynamics,
                p.x0,
                np.zeros((N, m)),
                1.0,
                p.directions,
                p.dt,
                covering_angle=self._theta,
                lipschitz=p.lipschitz,
            ).component_pad  # (N+1, n) per unit radius; an estimate without Lipschitz bounds
            constraints = [
                cp.sum(self.coefficients, axis=1) == 1,
                self.x[0] == np.tile(p.x0, M + 1),
                *_control_limits(p, self.u, self.radius),
                *self._sample_limits(),
            ]
            variables = [self.u, self.x, self.radius, self.coefficients]
            defects, self._refresh = self._shooting_defects()
            nonconvex = [defects, self._sampled_containment()]
        self.scp_problem = SCPProblem(
            variables,
            cost,
            constraints,
            nonconvex,
            trust_region_variables=[self.u, self.radius, self.coefficients],
            update=None if self.linear else self._refresh,
        )
        self.engine = SCPSolver(self.scp_problem, settings)
        self._start: RGOCPResult | None = None
        self._build_time = perf_counter() - start

    # -- linear dynamics ----------------------------------------------------------------------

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

        For the offset ``s`` the ellipsoid of interval ``i`` has centre ``c(s) = c_nom + R Gc s``
        and half chord ``d(s) = d_nom + R Gd s`` (``Gc``, ``Gd`` the mean and half difference of
        ``P G`` at the interval's ends). Its support in the unit direction ``p`` is
        ``p.c(s) + sqrt(a^2 - |d(s)_perp|^2)`` and ``|d(s)_perp| >= |d_nom,perp| - R sigma`` with
        ``sigma = ||(I - p p^T) Gd||_2``, so for every ``|s| <= 1``

        .. math:: p.c_{nom} + R |G_c^T p| + \sqrt{a^2 - t^2} + h \le 0, \quad
                  t = \max(0, |d_{nom,\perp}| - R \sigma)

        keeps every trajectory of the set on the free side between samples, with no sampling
        padding. The square root is a concave non-increasing function of the convex ``t``, hence
        concave: its tangent is an upper bound, and the linearised row a safe restriction. It is
        never looser than the crude bound of :mod:`rgocp.ocp.convex` (``sqrt <= a``), so the
        convex solution is a feasible start.
        """
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        pos = p.position_indices
        d = len(pos)
        GP = self._G[:, pos, :]  # (N+1, d, m)
        mean_G = 0.5 * (GP[:-1] + GP[1:])  # (N, d, m)
        half_G = 0.5 * (GP[1:] - GP[:-1])
        a = 0.5 * p.speed_bound() * p.dt
        normals = np.array([o.normal for o in p.obstacles])  # (O, d)
        offsets = np.array([o.offset for o in p.obstacles])
        normal_part = np.eye(d)[None] - normals[:, :, None] * normals[:, None, :]  # (O, d, d)
        reach = np.linalg.norm(np.einsum("kdm,od->okm", mean_G, normals), axis=-1)  # (O, N)
        sigma = np.linalg.norm(np.einsum("oed,kdm->okem", normal_part, half_G), ord=2, axis=(2, 3))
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
            return (support.T + R * reach + root + offsets[:, None]).ravel()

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

    # -- nonlinear dynamics -------------------------------------------------------------------

    def _sample_states(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """States of the nominal and the samples, shape (M+1, N+1, n), from ``x_samples``."""
        p = self.problem
        X = values["x_samples"].reshape(p.N + 1, len(p.directions) + 1, -1)
        return np.swapaxes(X, 0, 1)

    def _sample_limits(self) -> list[cp.Constraint]:
        """Velocity, state and endpoint limits on every sample, tightened by ``eps = R kappa``."""
        p = self.problem
        n = p.dynamics.n_state
        rows = []
        bounds = []
        if p.v_max is not None:
            for a in p.dynamics.velocity_indices:
                bounds.append((a, p.v_max, -p.v_max))
        upper = p.state_upper if p.state_upper is not None else np.full(n, np.inf)
        lower = p.state_lower if p.state_lower is not None else np.full(n, -np.inf)
        for a in range(n):
            if np.isfinite(upper[a]) or np.isfinite(lower[a]):
                bounds.append((a, upper[a], lower[a]))
        for a, high, low in bounds:
            column = self.x[:, a::n]  # state a of every sample, (N+1, M+1)
            eps = self._kappa[:, a : a + 1]  # per unit R, (N+1, 1)
            if np.isfinite(high):
                rows.append(column + self.radius * eps <= high)
            if np.isfinite(low):
                rows.append(column - self.radius * eps >= low)
        final = self.x[p.N, p.position_indices]  # sample 0 is the nominal trajectory
        rows.append(cp.abs(final - p.nominal_endpoint) <= p.delta_nom)
        return rows

    def _shooting_defects(self) -> tuple[NonconvexConstraint, Any]:
        """``x_{j,k+1} - F(x_{j,k}, u_k + R s_j) = 0`` for the nominal (``s_0 = 0``) and samples.

        Modelled by ``x_{j,k+1} - A x_{j,k} - B w_{j,k} - c`` with the one-step Jacobians ``A``,
        ``B`` at the reference held elementwise in (N, M+1) Parameters: a dense Jacobian
        Parameter would make cvxpy's compilation quadratic in its size.
        """
        p = self.problem
        N, n, m, M = p.N, p.dynamics.n_state, p.dynamics.n_control, len(p.directions)
        J = M + 1
        S = np.vstack([np.zeros(m), p.directions])  # (J, m)
        A = [[cp.Parameter((N, J), name=f"A_{a}{b}") for b in range(n)] for a in range(n)]
        B = [[cp.Parameter((N, J), name=f"B_{a}{c}") for c in range(m)] for a in range(n)]
        c = [cp.Parameter((N, J), name=f"c_{a}") for a in range(n)]
        ones = np.ones((1, J))
        controls = [
            self.u[:, q : q + 1] @ ones + self.radius * np.ones((N, 1)) @ S[None, :, q]
            for q in range(m)
        ]
        model = cp.vstack(
            [
                self.x[1:, a::n]
                - c[a]
                - sum(cp.multiply(A[a][b], self.x[:-1, b::n]) for b in range(n))
                - sum(cp.multiply(B[a][q], controls[q]) for q in range(m))
                for a in range(n)
            ]
        )

        def linearise(values: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
            X = self._sample_states(values)  # (J, N+1, n)
            here = X[:, :-1].reshape(-1, n)
            w = (values["u"][None] + float(values["R_delta"]) * S[:, None, :]).reshape(-1, m)
            after, Ak, Bk = p.dynamics.step(here, w, p.dt)
            return X, here, w, after, Ak, Bk

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            X, _, _, after, _, _ = linearise(values)
            defect = X[:, 1:] - after.reshape(J, N, n)  # (J, N, n)
            return np.transpose(defect, (2, 1, 0)).ravel()  # rows (a, k), columns j

        def refresh(values: dict[str, np.ndarray]) -> None:
            _, here, w, after, Ak, Bk = linearise(values)
            offset = after - np.einsum("rab,rb->ra", Ak, here) - np.einsum("rab,rb->ra", Bk, w)
            grid = (J, N)
            for a in range(n):
                c[a].value = offset[:, a].reshape(grid).T
                for b in range(n):
                    A[a][b].value = Ak[:, a, b].reshape(grid).T
                for q in range(m):
                    B[a][q].value = Bk[:, a, q].reshape(grid).T

        constraint = NonconvexConstraint(fun, model=model, kind="eq", name="dynamics")
        return constraint, refresh

    def _sampled_containment(self) -> NonconvexConstraint:
        """The paper's bilinear ``Y = Lambda X_delta(T_f)`` on the sampled endpoints."""
        p = self.problem
        N, n, M = p.N, p.dynamics.n_state, len(p.directions)
        pos = p.position_indices
        V, d = len(p.target_vertices), len(pos)
        size_x = (N + 1) * (M + 1) * n
        i, a, jj = (
            g.ravel() for g in np.meshgrid(np.arange(V), np.arange(d), np.arange(M), indexing="ij")
        )
        row = i * d + a
        col_x = N * (M + 1) * n + (jj + 1) * n + pos[a]  # x_{j,N} of sample j (0 is nominal)
        col_lam = size_x + i * M + jj
        pattern_rows = np.concatenate([row, row])
        pattern_cols = np.concatenate([col_x, col_lam])
        shape = (V * d, size_x + V * M)

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            ends = self._sample_states(values)[1:, N][:, pos]  # (M, d)
            return (self.vertices - values[self.coefficients.name()] @ ends).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            ends = self._sample_states(values)[1:, N][:, pos]
            lam = values[self.coefficients.name()]
            entries = np.concatenate([-lam[i, jj], -ends[jj, a]])
            return sp.csr_matrix((entries, (pattern_rows, pattern_cols)), shape=shape)

        pattern = sp.csr_matrix((np.ones(len(pattern_rows)), (pattern_rows, pattern_cols)), shape)
        return NonconvexConstraint(
            fun,
            [self.x, self.coefficients],
            jac,
            kind="eq",
            name="containment",
            sparsity=pattern,
        )

    # -- solving ------------------------------------------------------------------------------

    def initial_guess(self) -> dict[str, np.ndarray]:
        """A start from zero controls, from the convex program of an affine model.

        For linear dynamics the convex program itself (its optimum is the SCP's, without
        obstacles); for nonlinear ones, the convex program of the dynamics linearised about the
        nominal trajectory, re-linearised about each new nominal a few times.
        """
        p = self.problem
        u0 = np.zeros((p.N, p.dynamics.n_control))
        solver = self.engine.settings.solver
        if self.linear:
            first = ConvexRGOCP(p, solver).solve()
            if not first.success and p.obstacles:  # the crude bound may be too strict
                first = ConvexRGOCP(dataclasses.replace(p, obstacles=()), solver).solve()
            self._start = first
        else:
            # Successive linearisation about the nominal: the convex program of the affine model
            # is exact up to second order in the radius, so a few passes land near the optimum.
            u, first = u0, None
            for _ in range(8):
                attempt = ConvexRGOCP(p, solver, model=_linearize_dynamics(p, u)).solve()
                if not attempt.success:
                    break
                first, step = attempt, float(np.max(np.abs(attempt.u_nominal - u)))
                u = attempt.u_nominal
                if step <= 1e-6 * p.u_max:
                    break
            if first is None:
                first = attempt
        if first.success:
            coefficients = first.Lambda * (first.R_delta if self.lifted else 1.0)
            guess = {"u": first.u_nominal, "R_delta": np.array(first.R_delta)}
        else:
            V, M = len(p.target_vertices), len(p.directions)
            coefficients = np.full((V, M), 0.0 if self.lifted else 1.0 / M)
            guess = {"u": u0, "R_delta": np.array(0.0)}
        guess[self.coefficients.name()] = coefficients
        S = np.vstack([np.zeros(p.dynamics.n_control), p.directions])
        controls = guess["u"][None] + float(guess["R_delta"]) * S[:, None, :]
        X = p.dynamics.rollout(np.broadcast_to(p.x0, (len(S), len(p.x0))), controls, p.dt)
        if self.linear:
            guess["x"] = X[0]
        else:
            guess["x_samples"] = np.swapaxes(X, 0, 1).reshape(p.N + 1, -1)
        return guess

    def solve(self, initial: dict[str, np.ndarray] | SCPResult | None = None) -> RGOCPResult:
        """Run the SCP from ``initial`` (default :meth:`initial_guess`)."""
        start = perf_counter()
        if initial is None:
            self._start = None
            initial = self.initial_guess()
            if self._start is not None and self._start.status == "infeasible":
                # Without obstacles already infeasible: obstacles only remove controls.
                return dataclasses.replace(self._start, method="scp")
        result = self.engine.solve(initial)
        elapsed = perf_counter() - start
        return self._result(result, elapsed)

    def _reason(self, scp: SCPResult, status: str) -> str:
        if status == "solved" and not self.linear:
            return (
                "converged to a feasible stationary point of the sampled problem; not "
                "certified for nonlinear dynamics (check it with rgocp.verify)"
            )
        if status == "solved":
            return "converged to a feasible stationary point"
        if status == "converged_infeasible":
            return scp.reason + _diagnosis_suffix(self.problem, self.engine.settings.solver)
        return scp.reason

    def _result(self, scp: SCPResult, elapsed: float) -> RGOCPResult:
        p = self.problem
        values = scp.values
        u, R, lam = values["u"], float(values["R_delta"]), values[self.coefficients.name()]
        S = p.directions
        controls = u[None] + R * S[:, None, :]
        X = p.dynamics.rollout(np.broadcast_to(p.x0, (len(S), len(p.x0))), controls, p.dt)
        status = _STATUS[scp.status.value]
        return RGOCPResult(
            status=status,
            reason=self._reason(scp, status),
            u_nominal=u,
            x_nominal=p.dynamics.rollout(p.x0, u, p.dt),
            R_delta=R,
            Lambda=normalise_rows(lam),
            directions=S,
            rollouts=X,
            cost=scp.cost,
            method="scp",
            # The ellipsoid-support obstacle rows bound constant offsets only.
            certified=self.linear and (p.offsets == "constant" or not p.obstacles),
            witnesses=normalise_rows(lam) @ S,
            containment="sampled",
            offsets=p.offsets,
            backend=self.engine.settings.solver.lower(),
            iterations=scp.iterations,
            history=list(scp.history),
            timings_ms={
                "build": 1e3 * self._build_time,
                "solve": 1e3 * elapsed,
                "total": 1e3 * (self._build_time + elapsed),
            },
        )


def _diagnosis_suffix(problem: RGOCP, solver: str) -> str:
    """The convex diagnosis of which limit blocks the target, for linear dynamics."""
    if not isinstance(problem.dynamics, LinearDynamics):
        return ""
    return "; convex diagnosis: " + diagnose(problem, solver)


def _control_limits(p: RGOCP, u: cp.Variable, R: cp.Variable) -> list[cp.Constraint]:
    if p.control_set == "box":
        return [cp.abs(u) + R <= p.u_max]
    return [cp.norm(u, 2, axis=1) + R <= p.u_max]


def _covering_angle(p: RGOCP) -> float:
    from ..geometry.covers import covering_angle

    if p.dynamics.n_control != 3:
        raise InvalidInputError("The SCP's padding needs 3-D controls to certify its directions.")
    return covering_angle(p.directions)


def _linearize_dynamics(p: RGOCP, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete affine model ``x_{k+1} ~ A_k x_k + B_k u_k + c_k`` about the rollout of ``u``."""
    X = p.dynamics.rollout(p.x0, u, p.dt)
    after, A, B = p.dynamics.step(X[:-1], u, p.dt)
    c = after - np.einsum("kab,kb->ka", A, X[:-1]) - np.einsum("kab,kb->ka", B, u)
    return A, B, c

r"""The RG-OCP by sequential convex programming (the design card's method).

Each SCvx iteration (:mod:`rgocp.sequential`) linearises what is nonconvex around the current
iterate, solves the convex subproblem (built once, DPP) with a trust region, and accepts or
rejects the step on the ratio of actual to predicted improvement. What the subproblem holds is
a *formulation*, one class per kind behind one small interface (:class:`Formulation`:
``variables``, ``constraints``, ``nonconvex``, ``trust`` variables, ``update`` hook, ``start``,
``unpack``):

- :class:`LinearFormulation` (linear dynamics). States tied by the exact discrete dynamics,
  exact dual-norm limits (:func:`~rgocp.ocp.convex.set_limits`), containment linear in
  ``mu = R Lambda`` (``lifted=False`` keeps the paper's bilinear ``Y = Lambda X_delta(T_f)`` and
  linearises it). Only the obstacle rows on the RTC are nonconvex (see
  :meth:`LinearFormulation._linear_obstacles`): linear plus concave in the states, so the
  linearised rows are a conservative restriction and every iterate is safe. The start is the
  convex program of :mod:`rgocp.ocp.convex`; without obstacles the SCP stops at once there.
- :class:`CertifiedFormulation` (nonlinear dynamics with known second-derivative bounds, e.g.
  :class:`~rgocp.dynamics.QuadraticDrag`): the Brouwer certificate of DESIGN.md. Nominal states
  tied by the one-step maps (linearised per iteration); with ``G`` the offset Jacobian of the
  end positions at ``u*`` and ``K`` from :mod:`rgocp.reach.nonlinear_bounds`, every target
  point ``y`` meets ``|G^+ (y - E(0))| + |G^+|_2 (K R^2 / 2 + pad) <= R``, and every limit
  ``c.x_t <= b`` holds for the whole set through ``c.x_t(u*) + R |G_t^T c| + |c| K_t R^2 / 2
  <= b``. Per iteration ``G`` is frozen at the reference (the rows are convex in
  ``(x, R)`` then); the final answer is certified only after both are re-checked with the exact
  ``E(0)``, ``G`` at the final ``u*``. The guarantee is for offsets ``s`` held constant over the
  horizon.
- :class:`~rgocp.ocp.scp_sampled.SampledFormulation` (nonlinear dynamics without such bounds):
  the paper's sampled problem, every rollout's limits tightened by the estimated padding
  ``eps = R kappa`` of :func:`~rgocp.reach.rollouts.rollouts`, never certified. Its subproblem is
  not built in cvxpy but assembled directly for Clarabel
  (:class:`~rgocp.ocp.scp_sampled.SampledSubproblem`, run by
  :class:`~rgocp.sequential.DirectSCPSolver`): on ``drag`` the cvxpy multiple-shooting form took
  5 s to compile and its Clarabel solve then failed; the direct one builds in 0.05 s.

The start of both nonlinear formulations solves the convex program of the dynamics linearised
about the nominal, re-linearised a few times. If that affine model admits no control set at
all, a phase-1 slack solve names the limit that blocks and the result is ``infeasible`` at once
(for nonlinear dynamics a local verdict: the reason says so).
"""

from __future__ import annotations

import dataclasses
from time import perf_counter
from typing import Any, Protocol

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics, offset_response
from ..dynamics.drag import QuadraticDrag
from ..errors import InvalidInputError
from ..reach.nonlinear_bounds import SecondOrderBound, drag_second_order_bound, general_bound
from ..sequential import NonconvexConstraint, SCPProblem, SCPResult, SCPSettings, SCPSolver
from ..sequential.direct import DirectSCPSolver
from .containment import _filled
from .control_set import OffsetResponse
from .convex import (
    ConvexRGOCP,
    affine_start,
    diagnose,
    dynamics_constraints,
    lifted_containment,
    set_limits,
)
from .problem import RGOCP
from .result import RGOCPResult, normalise_rows
from .scp_sampled import SampledFormulation

__all__ = [
    "FORMULATIONS",
    "SCPRGOCP",
    "CertifiedFormulation",
    "Formulation",
    "LinearFormulation",
    "SampledFormulation",
]

#: Formulations of :class:`SCPRGOCP`; "auto" picks linear, certified when bounds are known,
#: else sampled.
FORMULATIONS = ("auto", "linear", "certified", "sampled")

_STATUS = {
    "converged": "solved",
    "converged_infeasible": "converged_infeasible",
    "infeasible": "infeasible",
    "iteration_limit": "iteration_limit",
    "solver_failure": "solver_failure",
    "stopped_by_callback": "iteration_limit",
}

#: Defaults of the SCvx loop for the RG-OCP; one trust radius bounds the steps of the nominal
#: control (N), of R_delta (N) and of the coefficients (no unit). ``cost_tol`` is relative and
#: well above Clarabel's accuracy, so the predicted-decrease test ends the run at a stationary
#: point instead of rejecting steps on solver noise.
DEFAULT_SETTINGS = SCPSettings(
    trust_region="inf",
    trust_radius=0.1,
    penalty=1e4,
    max_iter=100,
    step_tol=1e-7,
    cost_tol=1e-7,
    feas_tol=1e-7,
    infeasible_patience=4,
)

#: Safety margin of the certified rows (relative to u_max for the containment, to the bound
#: for the limits), larger than ``feas_tol`` so that a converged answer meets them exactly.
_MARGIN = 1e-6


def target_points(problem: RGOCP) -> tuple[np.ndarray, float]:
    """The target's points (V, d) and pad, m: ``hull(points) (+) B(pad)``."""
    return np.asarray(problem.target.vertices, dtype=float), problem.target.pad


class Formulation(Protocol):
    """What :class:`SCPRGOCP` needs of a formulation (all built once, in cvxpy)."""

    name: str
    certified: bool
    u: cp.Variable
    radius: cp.Variable
    variables: list[cp.Variable]
    constraints: list[cp.Constraint]
    nonconvex: list[NonconvexConstraint]
    trust: list[cp.Variable]
    update: Any

    def set_values(self, problem: RGOCP) -> None:
        """Move the target, nominal endpoint and initial state to ``problem``'s (Parameters)."""

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """An initial point, and the convex solve it came from."""

    def unpack(self, problem: RGOCP, scp: SCPResult) -> dict[str, Any]:
        """``Lambda``, ``certified`` and a reason suffix for the result at ``scp.values``."""


def _control_limits(p: RGOCP, u: cp.Variable, R: cp.Variable) -> list[cp.Constraint]:
    if p.control_set == "box":
        return [cp.abs(u) + R <= p.u_max]
    return [cp.norm(u, 2, axis=1) + R <= p.u_max]


def _control_norm(p: RGOCP) -> float:
    """A bound of ``|u|_2`` over the control set, N."""
    return p.u_max * (np.sqrt(p.dynamics.n_control) if p.control_set == "box" else 1.0)


class LinearFormulation:
    """Linear dynamics: exact dynamics and limits; containment lifted or bilinear; RTC rows.

    Parameters
    ----------
    problem : RGOCP
    lifted : bool
        Containment in ``mu = R Lambda`` (linear, exact) or the paper's bilinear form.
    """

    name = "linear"
    certified = True

    def __init__(self, problem: RGOCP, lifted: bool = True) -> None:
        self.problem = p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        V, M = len(p.target_vertices), len(p.directions)
        self.lifted = lifted
        self.u = cp.Variable((N, m), name="u")
        self.radius = cp.Variable(nonneg=True, name="R_delta")
        self.coefficients = cp.Variable((V, M), nonneg=True, name="mu" if lifted else "lam")
        self.vertices = np.array(p.target_vertices)
        self._x0 = cp.Parameter(n, name="x0", value=p.x0)
        self._endpoint = cp.Parameter(
            len(p.position_indices), name="nominal_endpoint", value=p.nominal_endpoint
        )
        self._vertex_parameter = cp.Parameter(self.vertices.shape, name="target_vertices")
        self._vertex_parameter.value = self.vertices
        Ad, Bd = p.dynamics.discretize(p.dt)
        A, B = np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m))
        self._G = offset_response(A, B)
        self.x = cp.Variable((N + 1, n), name="x")
        self.constraints = [
            self.x[0] == self._x0,
            *dynamics_constraints(self.x, self.u, A, B, None),
        ]
        spread = OffsetResponse(A, B, p.offsets, p.offset_start).spread()
        self.constraints += set_limits(p, self.x, self.u, self.radius, spread, self._endpoint)
        self.variables = [self.u, self.x, self.radius, self.coefficients]
        if lifted:
            self.constraints += lifted_containment(
                p, self.x, self.radius, self.coefficients, self._G, self._vertex_parameter
            )
            self.nonconvex: list[NonconvexConstraint] = []
        else:
            self.constraints.append(cp.sum(self.coefficients, axis=1) == 1)
            self.nonconvex = [self._linear_containment()]
        if p.obstacles:
            self.nonconvex.append(self._linear_obstacles())
        self.trust = [self.u, self.radius, self.coefficients]
        self.update = None

    def set_values(self, problem: RGOCP) -> None:
        _check_vertex_count(problem, len(self.vertices))
        self.problem = problem
        self.vertices = np.array(problem.target_vertices)
        self._vertex_parameter.value = self.vertices
        self._endpoint.value = problem.nominal_endpoint
        self._x0.value = problem.x0

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """The convex program (its optimum is the SCP's without obstacles)."""
        p = problem
        first = ConvexRGOCP(p, solver).solve()
        if not first.success and p.obstacles:  # the crude bound may be too strict
            first = ConvexRGOCP(dataclasses.replace(p, obstacles=()), solver).solve()
        u0 = np.zeros((p.N, p.dynamics.n_control))
        if first.success:
            coefficients = first.Lambda * (first.R_delta if self.lifted else 1.0)
            guess = {"u": first.u_nominal, "R_delta": np.array(first.R_delta)}
        else:
            V, M = len(p.target_vertices), len(p.directions)
            coefficients = np.full((V, M), 0.0 if self.lifted else 1.0 / M)
            guess = {"u": u0, "R_delta": np.array(0.0)}
        guess[self.coefficients.name()] = coefficients
        guess["x"] = p.dynamics.rollout(p.x0, guess["u"], p.dt)
        return guess, first

    def unpack(self, problem: RGOCP, scp: SCPResult) -> dict[str, Any]:
        lam = normalise_rows(scp.values[self.coefficients.name()])
        return {"Lambda": lam, "certified": True, "reason": ""}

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


def offset_jacobians(
    dynamics: Any, x0: np.ndarray, controls: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """States and constant-offset Jacobians of a batch of rollouts, one vectorised pass.

    ``G_{k+1} = A_k G_k + B_k`` from the one-step Jacobians (exact for the discrete model when
    the model's Jacobian is).

    Parameters
    ----------
    dynamics : Dynamics
    x0 : ndarray, shape (n,)
    controls : ndarray, shape (B, N, m)
    dt : float

    Returns
    -------
    X : ndarray, shape (B, N+1, n)
    G : ndarray, shape (B, N+1, n, m)
        ``d x_k / d w`` for an offset ``w`` added to every control.
    """
    batch, N, m = controls.shape
    n = dynamics.n_state
    X = np.empty((batch, N + 1, n))
    G = np.zeros((batch, N + 1, n, m))
    X[:, 0] = x0
    for k in range(N):
        X[:, k + 1], A, B = dynamics.step(X[:, k], controls[:, k], dt)
        G[:, k + 1] = A @ G[:, k] + B
    return X, G


class CertifiedFormulation:
    """Nonlinear dynamics with a second-order bound: the Brouwer certificate (module docstring).

    Parameters
    ----------
    problem : RGOCP
    bound : SecondOrderBound
        ``K_k`` for the position and velocity rows (:mod:`rgocp.reach.nonlinear_bounds`),
        and for every state when it is a full-state bound; its validity region, if any, is
        imposed for the whole set like a state limit (and re-checked by :meth:`certificate`).

    Raises
    ------
    InvalidInputError
        When ``x0`` lies outside the bound's validity region, or a state limit sits on a
        state that the bound does not cover.
    """

    name = "certified"
    certified = True

    def __init__(self, problem: RGOCP, bound: SecondOrderBound) -> None:
        self.problem = p = problem
        self.bound = bound
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        pos = p.position_indices
        d = len(pos)
        if len(bound.position) != N + 1 or len(bound.velocity) != N + 1:
            raise InvalidInputError(
                f"Expected `bound` to hold N+1 = {N + 1} constants per row kind, got "
                f"{len(bound.position)}."
            )
        if p.obstacles:
            raise InvalidInputError(
                "Obstacles with nonlinear dynamics are not supported yet: use linear dynamics "
                "or no obstacles."
            )
        self._check_region(bound, p.x0)
        self.u = cp.Variable((N, m), name="u")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self._x0 = cp.Parameter(n, name="x0", value=p.x0)
        self._endpoint = cp.Parameter(d, name="nominal_endpoint", value=p.nominal_endpoint)
        self.points, self.pad = target_points(p)
        V = self._capacity = len(self.points)
        self._Pt = cp.Parameter((d, m), name="G_pinv_T")
        self._Yc = cp.Parameter((V, m), name="target_in_offsets")
        self._gain = cp.Parameter(nonneg=True, name="G_pinv_norm")
        self._margin_c = _MARGIN * p.u_max
        self._kc = 0.5 * float(bound.position[N])
        self.constraints = [
            x[0] == self._x0,
            *_control_limits(p, self.u, R),
            cp.abs(x[N, pos] - self._endpoint) <= p.delta_nom,
        ]
        self._limits = self._limit_rows()
        comps, signs, bounds, khalf = self._limits
        self._spread = cp.Parameter((N + 1, len(comps)), nonneg=True, name="spread")
        final = cp.reshape(x[N, pos] @ self._Pt, (1, m), order="C")
        containment = (
            cp.norm(self._Yc - np.ones((V, 1)) @ final, 2, axis=1)
            + self._gain * (self._kc * cp.square(R) + self.pad)
            - R
            + self._margin_c
        )
        self.nonconvex = [
            self._dynamics_defects(),
            NonconvexConstraint(
                self._containment_values, model=containment, kind="ineq", name="containment"
            ),
        ]
        if len(comps):
            limits = (
                x[:, comps] @ np.diag(signs)
                + R * self._spread
                + cp.square(R) * khalf
                - (bounds - _MARGIN * np.maximum(np.abs(bounds), 1e-3))[None, :]
            )
            self.nonconvex.append(
                NonconvexConstraint(self._limit_values, model=limits, kind="ineq", name="limits")
            )
        self.variables = [self.u, x, R]
        self.trust = [self.u, R]
        self._cache: dict[bytes, tuple] = {}

    @staticmethod
    def _check_region(bound: SecondOrderBound, x0: np.ndarray) -> None:
        """The initial state must lie in the bound's validity region (the induction's base)."""
        if bound.region is None:
            return
        lower, upper = (np.asarray(side, dtype=float) for side in bound.region)
        if lower.shape != x0.shape or upper.shape != x0.shape:
            raise InvalidInputError(
                f"Expected `bound.region` to be two arrays of shape {x0.shape} (the state's), got "
                f"{lower.shape} and {upper.shape}."
            )
        outside = np.flatnonzero((x0 < lower) | (x0 > upper))
        if outside.size:
            a = int(outside[0])
            raise InvalidInputError(
                f"Expected `x0` inside the validity region of the second-order bound (its box "
                f"shrunk by dt F, where the RK4 stage points stay in the box), got x0[{a}] = "
                f"{x0[a]:.6g} outside [{lower[a]:.6g}, {upper[a]:.6g}]: enlarge the box of the "
                "derivative bounds or shorten `dt`."
            )

    # The true constraint values, with G at the point itself.

    def _limit_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Limited state components, signs, bounds and ``K_k / 2`` per row (N+1, C).

        The rows are the problem's state limits and the bound's validity region (the box that
        the sample-time states of the whole set must stay in for ``K`` to hold), the tighter
        of the two per side. Positions and velocities take the bound's position and velocity
        ``K``; other states need a full-state ``K`` (:attr:`SecondOrderBound.full_state`).
        """
        p, b = self.problem, self.bound
        n = p.dynamics.n_state
        kind = np.full(n, 2)  # index into K below: position, velocity, full state
        kind[p.position_indices] = 0
        if p.dynamics.velocity_indices is not None:
            kind[p.dynamics.velocity_indices] = 1
        rows = []
        upper = np.full(n, np.inf) if p.state_upper is None else p.state_upper.copy()
        lower = np.full(n, -np.inf) if p.state_lower is None else p.state_lower.copy()
        if p.v_max is not None:
            vel = p.dynamics.velocity_indices
            upper[vel] = np.minimum(upper[vel], p.v_max)
            lower[vel] = np.maximum(lower[vel], -p.v_max)
        if b.region is not None:
            lower = np.maximum(lower, b.region[0])
            upper = np.minimum(upper, b.region[1])
        for a in range(n):
            for value, sign in ((upper[a], 1.0), (lower[a], -1.0)):
                if np.isfinite(value):
                    if kind[a] == 2 and b.full_state is None:
                        raise InvalidInputError(
                            f"Expected state limits only on positions and velocities for the "
                            f"certified formulation with a bound for those rows only "
                            f"({b.description}), got one on state {a}: give a full-state "
                            f"bound (general_bound)."
                        )
                    rows.append((a, sign, sign * value, kind[a]))
        if not rows:
            return np.zeros(0, int), np.zeros(0), np.zeros(0), np.zeros((p.N + 1, 0))
        comps = np.array([r[0] for r in rows])
        signs = np.array([r[1] for r in rows])
        bounds = np.array([r[2] for r in rows])
        full = b.full_state if b.full_state is not None else np.full(p.N + 1, np.nan)
        K = np.stack([b.position, b.velocity, full])  # (3, N+1)
        khalf = 0.5 * K[[r[3] for r in rows]].T  # (N+1, C)
        return comps, signs, bounds, khalf

    def _linearised(self, values: dict[str, np.ndarray]) -> tuple:
        """One-step maps, offset Jacobians and the containment data at ``values`` (cached)."""
        u, x = values["u"], values["x"]
        key = u.tobytes() + x.tobytes()
        if key in self._cache:
            return self._cache[key]
        p = self.problem
        after, A, B = p.dynamics.step(x[:-1], u, p.dt)
        G = np.zeros((p.N + 1, p.dynamics.n_state, p.dynamics.n_control))
        for k in range(p.N):
            G[k + 1] = A[k] @ G[k] + B[k]
        P = np.linalg.pinv(G[p.N][p.position_indices])  # (m, d)
        comps = self._limits[0]
        spread = np.linalg.norm(G[:, comps, :], axis=2)  # (N+1, C)
        if len(self._cache) > 8:
            self._cache.clear()
        self._cache[key] = entry = (after, A, B, G, P, float(np.linalg.norm(P, 2)), spread)
        return entry

    def _containment_values(self, values: dict[str, np.ndarray]) -> np.ndarray:
        _, _, _, _, P, gain, _ = self._linearised(values)
        R = float(values["R_delta"])
        offsets = (self.points - values["x"][self.problem.N, self.problem.position_indices]) @ P.T
        return (
            np.linalg.norm(offsets, axis=1)
            + gain * (self._kc * R**2 + self.pad)
            - R
            + self._margin_c
        )

    def _limit_values(self, values: dict[str, np.ndarray]) -> np.ndarray:
        comps, signs, bounds, khalf = self._limits
        spread = self._linearised(values)[6]
        R = float(values["R_delta"])
        margin = _MARGIN * np.maximum(np.abs(bounds), 1e-3)
        return values["x"][:, comps] * signs + R * spread + R**2 * khalf - (bounds - margin)

    def update(self, values: dict[str, np.ndarray]) -> None:
        """Freeze ``G`` at the reference: ``G^+``, ``|G^+|_2`` and the spreads."""
        _, _, _, _, P, gain, spread = self._linearised(values)
        self._Pt.value = P.T
        self._Yc.value = _filled(self.points, self._capacity) @ P.T
        self._gain.value = gain
        self._spread.value = spread

    def _dynamics_defects(self) -> NonconvexConstraint:
        """``x_{k+1} - F(x_k, u_k) = 0`` with its sparse Jacobian over ``(x, u)``."""
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        k, a = (g.ravel() for g in np.meshgrid(np.arange(N), np.arange(n), indexing="ij"))
        row = k * n + a
        rows_next = row
        cols_next = (k + 1) * n + a
        kb, ab, bb = (
            g.ravel() for g in np.meshgrid(np.arange(N), np.arange(n), np.arange(n), indexing="ij")
        )
        rows_A, cols_A = kb * n + ab, kb * n + bb
        ku, au, qu = (
            g.ravel() for g in np.meshgrid(np.arange(N), np.arange(n), np.arange(m), indexing="ij")
        )
        rows_B, cols_B = ku * n + au, (N + 1) * n + ku * m + qu
        rows_all = np.concatenate([rows_next, rows_A, rows_B])
        cols_all = np.concatenate([cols_next, cols_A, cols_B])
        shape = (N * n, (N + 1) * n + N * m)
        # Duplicates (x_{k+1} in the identity and in A) do not arise: A acts on x_k only.
        pattern = sp.csr_matrix((np.ones(len(rows_all)), (rows_all, cols_all)), shape)

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            after = self._linearised(values)[0]
            return (values["x"][1:] - after).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            _, A, B, *_ = self._linearised(values)
            entries = np.concatenate([np.ones(N * n), -A.ravel(), -B.ravel()])
            return sp.csr_matrix((entries, (rows_all, cols_all)), shape)

        return NonconvexConstraint(
            fun, [self.x, self.u], jac, kind="eq", name="dynamics", sparsity=pattern
        )

    def set_values(self, problem: RGOCP) -> None:
        points, pad = target_points(problem)
        if len(points) > self._capacity:
            raise InvalidInputError(
                f"Expected `target` with at most {self._capacity} hull vertices for this built "
                f"certified SCP, got {len(points)}: build a new SCPRGOCP for it."
            )
        self._check_region(self.bound, problem.x0)
        self.problem = problem
        self.points, self.pad = points, pad
        self._endpoint.value = problem.nominal_endpoint
        self._x0.value = problem.x0

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        p = problem
        first, model = affine_start(p, solver)
        self._model = model
        if first.success:
            guess = {"u": first.u_nominal, "R_delta": np.array(first.R_delta)}
        else:
            guess = {"u": np.zeros((p.N, p.dynamics.n_control)), "R_delta": np.array(0.0)}
        guess["x"] = p.dynamics.rollout(p.x0, guess["u"], p.dt)
        return guess, first

    def certificate(self, problem: RGOCP, u: np.ndarray, R: float) -> dict[str, Any]:
        """Re-check the certificate with the exact ``E(0)``, ``G`` of the rollout of ``u``.

        Returns the worst containment and limit values (certified when both are <= 0 and
        ``G`` has full row rank; the limit rows include the bound's validity region, so
        certified means the whole set stays in it), ``G``'s smallest singular value, and the
        first-order and Newton witnesses of every target point (offsets ``s`` with
        ``E(s) = y``).
        """
        p = problem
        pos = p.position_indices
        X, G = offset_jacobians(p.dynamics, p.x0, u[None], p.dt)
        X, G = X[0], G[0]
        GN = G[p.N][pos]
        sigma = np.linalg.svd(GN, compute_uv=False)
        P = np.linalg.pinv(GN)
        gain = float(np.linalg.norm(P, 2))
        offsets = (self.points - X[p.N, pos]) @ P.T
        containment = np.linalg.norm(offsets, axis=1) + gain * (self._kc * R**2 + self.pad) - R
        comps, signs, bounds, khalf = self._limits
        spread = np.linalg.norm(G[:, comps, :], axis=2)
        limits = X[:, comps] * signs + R * spread + R**2 * khalf - bounds
        witnesses = newton_witnesses(p, u, R, self.points, offsets / max(R, 1e-300))
        rank_ok = len(sigma) == len(pos) and sigma[-1] > 1e-9 * max(sigma[0], 1e-300)
        return {
            "containment": float(np.max(containment)),
            "limits": float(np.max(limits, initial=-np.inf)),
            "sigma_min": float(sigma[-1]),
            "certified": bool(rank_ok and np.max(containment) <= 0 and np.all(limits <= 0)),
            "witnesses": witnesses,
        }

    def unpack(self, problem: RGOCP, scp: SCPResult) -> dict[str, Any]:
        u, R = scp.values["u"], float(scp.values["R_delta"])
        check = self.certificate(problem, u, R)
        s, residual = check["witnesses"]
        lam = convex_weights(problem.directions, s)
        K = float(self.bound.position[problem.N])
        if check["certified"]:
            reason = (
                f"; certified (Brouwer, re-checked at the final u* with the exact E(0), G): "
                f"K = {K:.4g} m/N^2 at T_f from {self.bound.description}; guarantee for "
                f"offsets s held constant over the horizon; Newton witnesses |s| <= "
                f"{np.max(np.linalg.norm(s, axis=1)):.4f}, endpoint residual {residual:.1e} m"
            )
        else:
            reason = (
                f"; NOT certified: the re-check at the final u* fails (containment "
                f"{check['containment']:.3g}, limits {check['limits']:.3g}, sigma_min(G) "
                f"{check['sigma_min']:.3g})"
            )
        return {"Lambda": lam, "certified": check["certified"], "reason": reason, "witnesses": s}


def newton_witnesses(
    p: RGOCP, u: np.ndarray, R: float, points: np.ndarray, s0: np.ndarray, iterations: int = 8
) -> tuple[np.ndarray, float]:
    """Offsets ``s_i`` with ``E(s_i) = y_i`` on the model's endpoint map, from ``s0``.

    Chord steps (the Jacobian of ``E`` at the current linearisation point, rollouts only for
    the residual), with the Jacobian taken again whenever a step fails to cut the residual
    tenfold: the Jacobians cost most of a step, and near the solution the remainder ``K R^2``
    makes the chord contract fast. Stops at a residual of 1e-12 m or after ``iterations``
    steps. Returns the offsets (V, m) and the largest endpoint residual, m.
    """
    pos = p.position_indices
    s = np.array(s0, dtype=float)
    x0 = np.broadcast_to(p.x0, (len(s), len(p.x0)))

    def miss_at(offsets: np.ndarray) -> np.ndarray:
        return p.dynamics.rollout(x0, u[None] + R * offsets[:, None, :], p.dt)[:, p.N, pos] - points

    miss = miss_at(s)
    residual = float(np.max(np.linalg.norm(miss, axis=1)))
    inverse = None
    for _ in range(iterations):
        if residual <= 1e-12 or R <= 0:
            break
        if inverse is None:
            _, G = offset_jacobians(p.dynamics, p.x0, u[None] + R * s[:, None, :], p.dt)
            inverse = np.linalg.pinv(R * G[:, p.N][:, pos])  # (V, m, d)
        s = s - np.einsum("vmd,vd->vm", inverse, miss)
        miss = miss_at(s)
        previous, residual = residual, float(np.max(np.linalg.norm(miss, axis=1)))
        if residual > 0.1 * previous:
            inverse = None  # slow contraction: a Newton step next
    return s, residual


def convex_weights(directions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Weights ``Lambda >= 0`` with rows summing to 1 and ``Lambda @ directions ~ offsets``.

    Exact when an offset lies in the hull of the directions (``|s| <= cos theta`` suffices);
    otherwise the nearest point of the hull (non-negative least squares).
    """
    from scipy.optimize import nnls

    M = len(directions)
    weight = 1e3  # enforces the sum to one far more strongly than the fit
    A = np.vstack([directions.T, weight * np.ones((1, M))])
    rows = []
    for s in offsets:
        lam, _ = nnls(A, np.concatenate([s, [weight]]))
        rows.append(lam)
    return normalise_rows(np.array(rows))


def known_bound(problem: RGOCP) -> SecondOrderBound | None:
    """The second-order bound of the problem's model, or None if none is known.

    Known for :class:`~rgocp.dynamics.QuadraticDrag` with a velocity limit (which bounds the
    stage speeds, :func:`~rgocp.reach.nonlinear_bounds.stage_speed_bound`), and for any model
    whose :attr:`~rgocp.dynamics.Dynamics.derivative_bounds` are given
    (:func:`~rgocp.reach.nonlinear_bounds.general_bound`; an empty validity region raises
    then, since the user asked for these bounds).
    """
    p = problem
    if not isinstance(p.dynamics, QuadraticDrag):
        given = getattr(p.dynamics, "derivative_bounds", None)
        if given is None:
            return None
        return general_bound(given, p.dt, p.N, p.dynamics.substeps)
    if p.v_max is None:
        return None
    d = len(p.position_indices)
    speed = max(np.sqrt(d) * p.v_max, float(np.linalg.norm(p.x0[p.dynamics.velocity_indices])))
    try:
        return drag_second_order_bound(p.dynamics, p.N, p.dt, speed, _control_norm(p))
    except InvalidInputError:
        return None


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
    formulation : {"auto", "linear", "certified", "sampled"}, optional
        "auto": linear for linear dynamics; certified when a second-order bound is known (given
        as ``bound`` or from the model, :func:`known_bound`); sampled otherwise.
    bound : SecondOrderBound, optional
        Second-order constants for the certified formulation, for models whose bound rgocp
        does not know; the certificate is only as good as this bound.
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
        formulation: str = "auto",
        bound: SecondOrderBound | None = None,
        **options: Any,
    ) -> None:
        if not isinstance(problem, RGOCP):
            raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {problem!r}.")
        if formulation not in FORMULATIONS:
            raise InvalidInputError(
                f"Expected `formulation` to be one of {FORMULATIONS}, got {formulation!r}."
            )
        if bound is not None and not isinstance(bound, SecondOrderBound):
            raise InvalidInputError(f"Expected `bound` to be a SecondOrderBound, got {bound!r}.")
        if problem.offset_start:
            raise InvalidInputError(
                "Expected `offset_start` = 0 on the SCP path (its rollouts carry the offset from "
                f"the first step), got {problem.offset_start}; use the convex method."
            )
        start = perf_counter()
        # The convex programs that start the SCP pose the paper's sampled containment, whose
        # coefficients the linear and sampled formulations continue from.
        self.problem = p = dataclasses.replace(problem, containment="sampled")
        settings = (settings or DEFAULT_SETTINGS).replace(solver=solver, **options)
        self.linear = isinstance(p.dynamics, LinearDynamics)
        self.formulation = f = _pick(p, formulation, lifted, bound, settings)
        if isinstance(f, SampledFormulation):  # assembled for Clarabel directly
            self.scp_problem = None
            self.engine: SCPSolver | DirectSCPSolver = DirectSCPSolver(f.subproblem, settings)
        else:
            cost = 0.5 * p.control_weight * cp.sum_squares(f.u)
            cost += 0.5 * p.radius_weight * p.N * cp.square(f.radius)
            self.scp_problem = SCPProblem(
                f.variables,
                cost,
                f.constraints,
                f.nonconvex,
                trust_region_variables=f.trust,
                update=f.update,
            )
            self.engine = SCPSolver(self.scp_problem, settings)
        self._build_time = perf_counter() - start
        self._solves = 0

    @property
    def lifted(self) -> bool:
        """Whether the containment is linear in ``mu = R Lambda`` (linear formulation only)."""
        return bool(getattr(self.formulation, "lifted", False))

    @property
    def coefficients(self) -> cp.Variable | None:
        """The containment coefficients (``mu`` or ``lam``), None for the certified form."""
        return getattr(self.formulation, "coefficients", None)

    def initial_guess(self) -> dict[str, np.ndarray]:
        """The formulation's start from zero controls (a convex program of an affine model)."""
        return self.formulation.start(self.problem, self.engine.settings.solver)[0]

    def solve(
        self,
        target: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
        *,
        initial: dict[str, np.ndarray] | SCPResult | None = None,
        target_vertices: object = None,
    ) -> RGOCPResult:
        """Run the SCP, optionally with a moved target or another initial state (no rebuild).

        Parameters
        ----------
        target : TargetSet or array_like, shape (V, d), optional
            ``target_vertices=`` is an alias.
        nominal_endpoint : array_like, shape (d,), optional
        x0 : array_like, shape (n,), optional
        initial : mapping or SCPResult, optional
            Initial point of the SCvx loop (default: the formulation's start).
        """
        new_target, endpoint, state = self.problem.checked_update(
            target if target is not None else target_vertices, nominal_endpoint, x0
        )
        changes = {
            k: v
            for k, v in (
                ("target", new_target),
                ("nominal_endpoint", endpoint),
                ("x0", state),
            )
            if v is not None
        }
        if changes:
            self.problem = dataclasses.replace(self.problem, **changes)
            self.formulation.set_values(self.problem)
        p, solver = self.problem, self.engine.settings.solver
        build = self._build_time if self._solves == 0 else 0.0
        self._solves += 1
        start = perf_counter()
        if initial is None:
            initial, first = self.formulation.start(p, solver)
            if first.status == "infeasible":
                elapsed = perf_counter() - start
                timings = _timings(build, elapsed)
                if self.linear:  # without obstacles already infeasible: they only remove controls
                    return dataclasses.replace(first, method="scp", timings_ms=timings)
                model = getattr(self.formulation, "_model", None)
                why = (
                    diagnose(p, solver, model=model)
                    if model is not None
                    else "no control set meets every limit and contains the target"
                )
                return RGOCPResult.unsolved(
                    p,
                    "infeasible",
                    f"for the dynamics linearised about the nominal, {why} (for nonlinear "
                    "dynamics a local verdict, from the linearisation at zero controls)",
                    "scp",
                    solver.lower(),
                    timings_ms=timings,
                )
        scp = self.engine.solve(initial)
        result = self._result(scp)
        # The result's own work (rollouts, the certificate's re-check) counts in the solve.
        elapsed = perf_counter() - start - scp.setup
        return dataclasses.replace(result, timings_ms=_timings(build + scp.setup, elapsed))

    def _reason(self, scp: SCPResult, status: str, suffix: str) -> str:
        if status == "solved":
            return "converged to a feasible stationary point" + suffix
        if status == "converged_infeasible":
            return scp.reason + _diagnosis_suffix(self.problem, self.engine.settings.solver)
        return scp.reason

    def _result(self, scp: SCPResult) -> RGOCPResult:
        p = self.problem
        f = self.formulation
        values = scp.values
        u, R = values["u"], float(values["R_delta"])
        status = _STATUS[scp.status.value]
        parts = f.unpack(p, scp) if status == "solved" else {}
        S = p.directions
        controls = u[None] + R * S[:, None, :]
        X = p.dynamics.rollout(np.broadcast_to(p.x0, (len(S), len(p.x0))), controls, p.dt)
        lam = parts.get("Lambda")
        if lam is None:
            lam = np.full((len(p.target_vertices), len(S)), np.nan)
        brouwer = f.name == "certified"
        certified = bool(parts.get("certified", False))
        if self.linear and p.obstacles and p.offsets == "per_step":
            certified = False  # the ellipsoid-support obstacle rows bound constant offsets only
        return RGOCPResult(
            status=status,
            reason=self._reason(scp, status, parts.get("reason", "")),
            u_nominal=u,
            x_nominal=p.dynamics.rollout(p.x0, u, p.dt),
            R_delta=R,
            Lambda=lam,
            directions=S,
            rollouts=X,
            cost=scp.cost,
            method="scp",
            certified=certified,
            witnesses=parts.get("witnesses", lam @ S),
            containment="exact" if brouwer else "sampled",
            offsets=p.offsets if self.linear else "constant",
            backend=self.engine.settings.solver.lower(),
            iterations=scp.iterations,
            history=list(scp.history),
        )


def _check_vertex_count(problem: RGOCP, built: int) -> None:
    """The convex-combination coefficients are sized by the target's vertices when built."""
    if len(problem.target_vertices) != built:
        raise InvalidInputError(
            f"Expected `target` with {built} (outer) vertices for this built SCP, got "
            f"{len(problem.target_vertices)}: build a new SCPRGOCP for it."
        )


def _timings(build: float, elapsed: float) -> dict[str, float]:
    return {"build": 1e3 * build, "solve": 1e3 * elapsed, "total": 1e3 * (build + elapsed)}


def _pick(
    p: RGOCP,
    formulation: str,
    lifted: bool,
    bound: SecondOrderBound | None,
    settings: SCPSettings,
) -> LinearFormulation | CertifiedFormulation | SampledFormulation:
    linear = isinstance(p.dynamics, LinearDynamics)
    if formulation == "auto":
        formulation = "linear" if linear else "certified"
        if not linear and bound is None and known_bound(p) is None:
            formulation = "sampled"
    if formulation == "linear":
        if not linear:
            raise InvalidInputError(
                f"Expected linear dynamics for formulation='linear', got "
                f"{type(p.dynamics).__name__}."
            )
        return LinearFormulation(p, lifted)
    if formulation == "certified":
        chosen = bound if bound is not None else known_bound(p)
        if chosen is None:
            raise InvalidInputError(
                "Expected a second-order bound for formulation='certified': none is known for "
                f"{type(p.dynamics).__name__} dynamics (QuadraticDrag with `v_max` has one, and "
                "any Dynamics given `derivative_bounds=`); pass `bound=` or use "
                "formulation='sampled'."
            )
        return CertifiedFormulation(p, chosen)
    if settings.solver != "CLARABEL":
        raise InvalidInputError(
            "Expected solver 'CLARABEL' for formulation='sampled' (its subproblem is assembled "
            f"for Clarabel directly), got {settings.solver!r}."
        )
    return SampledFormulation(p, **settings.solver_settings)


def _diagnosis_suffix(problem: RGOCP, solver: str) -> str:
    """The convex diagnosis of which limit blocks the target, for linear dynamics."""
    if not isinstance(problem.dynamics, LinearDynamics):
        return ""
    return "; convex diagnosis: " + diagnose(problem, solver)

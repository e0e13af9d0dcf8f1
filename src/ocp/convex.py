r"""The lossless convex program of the RG-OCP for linear dynamics.

For linear dynamics every rollout is ``x_j(t_k) = x_nom(t_k) + R G_k s_j`` (``G_k`` the response
to an offset held over the horizon), so with ``mu_ij = R lambda_ij`` the paper's bilinear
containment ``Y = Lambda X_delta(T_f)`` becomes linear:

.. math:: y_i = P x_{nom}(T_f) + P G_N \sum_j \mu_{ij} s_j, \qquad \mu \ge 0,
          \ \sum_j \mu_{ij} = R.

Limits hold for the whole control set, not only the samples, through the dual norm:
``max_{|s| <= 1} c.(x_nom + R G s) = c.x_nom + R |G^T c|_2`` (one row per limit). Obstacles use
the crude RTC bound: a trajectory of the set between two samples stays within ``a = L dt / 2`` of
the midpoint of its samples (its ellipsoid lies in that ball), so
``p.c_nom,i + R |g_i^T p| + a + h <= 0`` keeps every trajectory of the set on the free side,
exactly over the whole set; :mod:`rgocp.ocp.scp` uses the tighter ellipsoid support instead.

The program is built once with Parameters for the initial state, the target vertices and the
nominal endpoint, so a moved target is re-solved without rebuilding (DPP).
"""

from __future__ import annotations

from time import perf_counter

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics, offset_response
from ..errors import InvalidInputError
from ..sequential import check_solver
from .problem import RGOCP
from .result import RGOCPResult, normalise_rows

__all__ = [
    "ConvexRGOCP",
    "dynamics_constraints",
    "lifted_containment",
    "set_limits",
]

_STATUS = {
    cp.OPTIMAL: "solved",
    cp.OPTIMAL_INACCURATE: "inaccurate",
    cp.INFEASIBLE: "infeasible",
    cp.INFEASIBLE_INACCURATE: "infeasible",
}


class ConvexRGOCP:
    """The RG-OCP of a linear system as one convex program, built once.

    Parameters
    ----------
    problem : RGOCP
        With :class:`~rgocp.dynamics.LinearDynamics`, unless ``model`` is given.
    solver : str, optional
        An installed cvxpy solver (Clarabel by default).
    model : (A, B, c), optional
        A discrete affine model ``x_{k+1} = A_k x_k + B_k u_k + c_k`` with shapes (N, n, n),
        (N, n, m), (N, n) (``c`` may be None) used instead of the exact discretisation: the
        linearisation of nonlinear dynamics about a reference, which is how the SCP finds its
        starting point.

    **settings
        Passed on to the solver.
    """

    def __init__(
        self,
        problem: RGOCP,
        solver: str = "CLARABEL",
        *,
        model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
        **settings: object,
    ) -> None:
        if not isinstance(problem, RGOCP):
            raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {problem!r}.")
        if model is None and not isinstance(problem.dynamics, LinearDynamics):
            raise InvalidInputError(
                "Expected linear dynamics for the convex method, got "
                f"{type(problem.dynamics).__name__}: use method='scp'."
            )
        start = perf_counter()
        self.problem = problem
        self.solver = check_solver(solver)
        self.settings = settings
        p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        pos = p.position_indices
        if model is None:
            Ad, Bd = p.dynamics.discretize(p.dt)
            model = (np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m)), None)
        A, B, c = _check_model(model, N, n, m)
        self._G = G = offset_response(A, B)  # (N+1, n, m)
        S = p.directions
        V, M, d = len(p.target_vertices), len(S), len(pos)

        self.u = u = cp.Variable((N, m), name="u")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        self.mu = mu = cp.Variable((V, M), nonneg=True, name="mu")
        self.x0 = cp.Parameter(n, name="x0", value=p.x0)
        self.vertices = cp.Parameter((V, d), name="target_vertices", value=p.target_vertices)
        self.endpoint = cp.Parameter(d, name="nominal_endpoint", value=p.nominal_endpoint)

        constraints = [x[0] == self.x0, *dynamics_constraints(x, u, A, B, c)]
        constraints += set_limits(p, x, u, R, G, self.endpoint)
        constraints += lifted_containment(p, x, R, mu, G, self.vertices)
        constraints += obstacle_rows(p, x, R, G)
        cost = 0.5 * p.control_weight * cp.sum_squares(u) + 0.5 * p.radius_weight * N * cp.square(R)
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self.cvxpy_problem.is_dpp():
            raise AssertionError("the convex RG-OCP must be DPP")  # a bug, not a user error
        self._build_time = perf_counter() - start
        self._solves = 0

    def solve(
        self,
        target_vertices: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
    ) -> RGOCPResult:
        """Solve, optionally with a moved target or another initial state (no rebuild).

        Parameters
        ----------
        target_vertices : array_like, shape (V, d), optional
        nominal_endpoint : array_like, shape (d,), optional
        x0 : array_like, shape (n,), optional
        """
        vertices, endpoint, start_state = self.problem.checked_update(
            target_vertices, nominal_endpoint, x0
        )
        if vertices is not None:
            self.vertices.value = vertices
        if endpoint is not None:
            self.endpoint.value = endpoint
        if start_state is not None:
            self.x0.value = start_state
        start = perf_counter()
        build = self._build_time if self._solves == 0 else 0.0
        try:
            self.cvxpy_problem.solve(solver=self.solver, **self.settings)
            status = _STATUS.get(self.cvxpy_problem.status, "solver_failure")
            message = self.cvxpy_problem.status
        except cp.error.SolverError as exc:
            status, message = "solver_failure", str(exc)
        self._solves += 1
        elapsed = perf_counter() - start
        return self._result(status, message, build, elapsed)

    def _result(self, status: str, message: str, build: float, elapsed: float) -> RGOCPResult:
        p = self.problem
        S = p.directions
        timings = {"build": 1e3 * build, "solve": 1e3 * elapsed, "total": 1e3 * (build + elapsed)}
        if status not in ("solved", "inaccurate"):
            reason = (
                diagnose(p, self.solver)
                if status == "infeasible"
                else f"the solver failed: {message}"
            )
            return RGOCPResult.unsolved(
                p, status, reason, "convex", self.solver.lower(), timings_ms=timings
            )
        x = np.asarray(self.x.value)
        R = max(float(self.radius.value), 0.0)
        reason = (
            "optimal"
            if status == "solved"
            else f"the solver stopped at reduced accuracy ({message})"
        )
        return RGOCPResult(
            status=status,
            reason=reason,
            u_nominal=np.asarray(self.u.value),
            x_nominal=x,
            R_delta=R,
            Lambda=normalise_rows(np.asarray(self.mu.value)),
            directions=S,
            rollouts=x[None] + R * np.einsum("kam,jm->jka", self._G, S),
            cost=float(self.cvxpy_problem.value),
            method="convex",
            backend=self.solver.lower(),
            iterations=1,
            timings_ms=timings,
        )


def dynamics_constraints(
    x: cp.Variable, u: cp.Variable, A: np.ndarray, B: np.ndarray, c: np.ndarray | None
) -> list[cp.Constraint]:
    """``x_{k+1} = A_k x_k + B_k u_k + c_k`` as one vectorised constraint (sparse if varying)."""
    if c is None and np.all(A == A[0]) and np.all(B == B[0]):
        return [x[1:] == x[:-1] @ A[0].T + u @ B[0].T]
    N = len(A)
    lhs = cp.vec(x[1:], order="C")
    rhs = sp.block_diag(list(A), format="csr") @ cp.vec(x[:-1], order="C") + sp.block_diag(
        list(B), format="csr"
    ) @ cp.vec(u, order="C")
    if c is not None:
        rhs = rhs + c.reshape(N * A.shape[1])
    return [lhs == rhs]


def set_limits(
    p: RGOCP,
    x: cp.Expression,
    u: cp.Expression,
    R: cp.Expression,
    G: np.ndarray,
    endpoint: cp.Expression,
    slack: dict[str, cp.Expression] | None = None,
) -> list[cp.Constraint]:
    """Control, velocity, state and nominal-endpoint limits for every control of the set.

    The state component ``c`` of every trajectory of the set at step ``k`` lies within
    ``R |G_k^T e_c|_2`` of the nominal one (the dual norm), so one row per limit suffices.
    ``slack`` (used by the infeasibility diagnosis) loosens the limits named by its keys,
    ``"u_max"``, ``"v_max"``, ``"state"`` and ``"delta_nom"``, by the given amounts.
    """
    slack = slack or {}

    def loose(name: str) -> cp.Expression | float:
        return slack.get(name, 0.0)

    if p.control_set == "box":
        rows = [cp.abs(u) + R <= p.u_max + loose("u_max")]
    else:
        rows = [cp.norm(u, 2, axis=1) + R <= p.u_max + loose("u_max")]
    spread = np.linalg.norm(G, axis=2)  # (N+1, n)
    if p.v_max is not None:
        vel = p.dynamics.velocity_indices
        rows.append(cp.abs(x[:, vel]) + R * spread[:, vel] <= p.v_max + loose("v_max"))
    for bound, sign in ((p.state_upper, 1.0), (p.state_lower, -1.0)):
        if bound is None:
            continue
        finite = np.flatnonzero(np.isfinite(bound))
        if finite.size:
            rows.append(
                sign * x[:, finite] + R * spread[:, finite] <= sign * bound[finite] + loose("state")
            )
    final = x[p.N, p.position_indices]
    rows.append(cp.abs(final - endpoint) <= p.delta_nom + loose("delta_nom"))
    return rows


def obstacle_rows(
    p: RGOCP, x: cp.Expression, R: cp.Expression, G: np.ndarray, slack: cp.Expression | float = 0.0
) -> list[cp.Constraint]:
    """The crude RTC rows: ``p.c_nom,i + R |g_i^T p| + a + h <= slack`` per obstacle."""
    if not p.obstacles:
        return []
    pos = p.position_indices
    semi_major = 0.5 * p.speed_bound() * p.dt
    mid = 0.5 * (G[:-1] + G[1:])[:, pos, :]  # (N, d, m)
    rows = []
    for obstacle in p.obstacles:
        normal = obstacle.normal
        centre = 0.5 * (x[:-1, pos] + x[1:, pos]) @ normal
        worst = np.linalg.norm(np.einsum("kdm,d->km", mid, normal), axis=1)
        rows.append(centre + R * worst + semi_major + obstacle.offset <= slack)
    return rows


def lifted_containment(
    p: RGOCP,
    x: cp.Expression,
    R: cp.Expression,
    mu: cp.Variable,
    G: np.ndarray,
    vertices: cp.Expression,
) -> list[cp.Constraint]:
    """``y_i = P x_N + P G_N sum_j mu_ij s_j`` with ``sum_j mu_ij = R`` (``mu = R Lambda``)."""
    pos = p.position_indices
    V, d = vertices.shape
    final = x[p.N, pos]
    reach = p.directions @ G[p.N][pos].T  # (M, d): endpoint offset per unit direction
    return [
        cp.sum(mu, axis=1) == R,
        vertices == np.ones((V, 1)) @ cp.reshape(final, (1, d), order="C") + mu @ reach,
    ]


def _check_model(
    model: object, N: int, n: int, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    from ..checks import as_finite_array

    try:
        A, B, c = model  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("Expected `model` to be a tuple (A, B, c).") from exc
    A = as_finite_array(A, "model A", (N, n, n))
    B = as_finite_array(B, "model B", (N, n, m))
    if c is not None:
        c = as_finite_array(c, "model c", (N, n))
    return A, B, c


def diagnose(problem: RGOCP, solver: str = "CLARABEL") -> str:
    """Say which limits make an infeasible RG-OCP so, and by how much, from a slack solve.

    Every limit group gets a non-negative slack, weighted by the inverse of its size, and the
    containment stays exact; the smallest loosening that makes the target reachable is reported.
    """
    p = problem
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    if isinstance(p.dynamics, LinearDynamics):
        Ad, Bd = p.dynamics.discretize(p.dt)
        A, B = np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m))
    else:
        return "no control set meets every limit and contains the target"
    G = offset_response(A, B)
    u, x = cp.Variable((N, m)), cp.Variable((N + 1, n))
    R = cp.Variable(nonneg=True)
    mu = cp.Variable((len(p.target_vertices), len(p.directions)), nonneg=True)
    scales = {"u_max": p.u_max, "delta_nom": max(p.delta_nom, 1e-3)}
    if p.v_max is not None:
        scales["v_max"] = p.v_max
    if p.state_lower is not None or p.state_upper is not None:
        scales["state"] = 1.0
    if p.obstacles:
        scales["obstacles"] = 1.0
    slack = {name: cp.Variable(nonneg=True, name=name) for name in scales}
    constraints = [x[0] == p.x0, *dynamics_constraints(x, u, A, B, None)]
    constraints += set_limits(p, x, u, R, G, p.nominal_endpoint, slack)
    constraints += lifted_containment(p, x, R, mu, G, cp.Constant(p.target_vertices))
    constraints += obstacle_rows(p, x, R, G, slack.get("obstacles", 0.0))
    penalty = sum(slack[name] / scale for name, scale in scales.items())
    diagnosis = cp.Problem(cp.Minimize(penalty + 1e-6 * cp.sum_squares(u)), constraints)
    try:
        diagnosis.solve(solver=solver)
    except cp.error.SolverError:
        return "no control set meets every limit and contains the target"
    if diagnosis.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return "no control set meets every limit and contains the target"
    units = {"u_max": "N", "v_max": "m/s", "delta_nom": "m", "state": "", "obstacles": "m"}
    limits = {"u_max": p.u_max, "v_max": p.v_max, "delta_nom": p.delta_nom}
    needed = []
    for name, variable in slack.items():
        amount = float(variable.value)
        if amount > 1e-7 * max(scales[name], 1.0):
            if name in limits:
                needed.append(
                    f"`{name}` rises by {amount:.4g} {units[name]} (to {limits[name] + amount:.4g})"
                )
            elif name == "state":
                needed.append(f"the state box widens by {amount:.4g}")
            else:
                needed.append(f"the obstacles move back by {amount:.4g} m")
    if not needed:
        return "no control set meets every limit and contains the target (solver inaccuracy?)"
    return (
        "no control set meets every limit and contains the target; it becomes reachable if "
        + " and ".join(needed)
    )

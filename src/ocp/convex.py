r"""The lossless convex program of the RG-OCP for linear dynamics.

For linear dynamics every trajectory of the control set is the nominal plus a linear response to
the offsets (:mod:`rgocp.ocp.control_set`), so

- every limit holds for the whole set through one row each: ``c.x_nom,k + R w_k(c) <= b`` with
  ``w_k(c)`` the exact worst case (the sum of the step responses' dual norms for per-step offsets,
  the dual norm of the constant-offset response otherwise);
- the target's containment is one of the forms of :mod:`rgocp.ocp.containment`: the exact
  ellipsoid (second-order cone rows, the default), the facets of the paper's sampled endpoints
  (linear rows), or the paper's convex combinations with ``mu = R Lambda`` (linear as well);
- obstacles use the crude RTC bound: a trajectory of the set between two samples stays within
  ``a = L dt / 2`` of the midpoint of its samples (its ellipsoid lies in that ball), so
  ``p.c_nom,i + R w_i(p) + a + h <= 0`` keeps every trajectory of the set on the free side over
  the whole set; :mod:`rgocp.ocp.scp` uses the tighter ellipsoid support instead.

Every certified row is tightened by :data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`, and the
answer is re-checked exactly (:func:`~rgocp.ocp.certificate.recheck`) before it is certified.
The program is built once with Parameters for the initial state, the target and the nominal
endpoint, so a moved target is re-solved without rebuilding (DPP); a target with more hull
vertices than the program has rows for rebuilds it once, larger.
"""

from __future__ import annotations

from collections.abc import Callable
from time import perf_counter

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError
from ..status import Status, map_status
from .assemble import Certifier, RawAnswer, assemble
from .between_samples import IntervalGrid, interior_rows, interval_grid
from .containment import CERTIFICATE_MARGIN, SampledContainment, make_containment
from .control_set import OffsetResponse, discrete_model
from .problem import RGOCP
from .registry import check_options, get_backend
from .resolve import Resolvable
from .result import RGOCPResult, normalise_rows, timings

__all__ = [
    "ConvexRGOCP",
    "affine_start",
    "dynamics_constraints",
    "set_limits",
]

#: cvxpy's statuses (one set for every cvxpy solver) mapped onto rgocp's. The RG-OCP's cost is
#: bounded below (zero), so a report of unboundedness is a solver failure.
_STATUS = {
    cp.OPTIMAL: Status.OPTIMAL,
    cp.OPTIMAL_INACCURATE: Status.OPTIMAL_INACCURATE,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE,
    cp.USER_LIMIT: Status.USER_LIMIT,
    cp.UNBOUNDED: Status.SOLVER_ERROR,
    cp.UNBOUNDED_INACCURATE: Status.SOLVER_ERROR,
    cp.settings.INFEASIBLE_OR_UNBOUNDED: Status.INFEASIBLE,
    cp.SOLVER_ERROR: Status.SOLVER_ERROR,
}

#: Statuses that come with a point.
_WITH_POINT = (Status.OPTIMAL, Status.OPTIMAL_INACCURATE)


class ConvexRGOCP(Resolvable):
    """The RG-OCP of a linear system as one convex program, built once.

    Parameters
    ----------
    problem : RGOCP
        With :class:`~rgocp.dynamics.LinearDynamics`, unless ``model`` is given.
    solver : str, optional
        A ``cvxpy:`` backend of :data:`~rgocp.ocp.backends.BACKENDS` (or its bare cvxpy name);
        Clarabel by default.
    model : (A, B, c), optional
        A discrete affine model ``x_{k+1} = A_k x_k + B_k u_k + c_k`` with shapes (N, n, n),
        (N, n, m), (N, n) (``c`` may be None) used instead of the exact discretisation: the
        linearisation of nonlinear dynamics about a reference, which is how the SCP finds its
        starting point.

    **settings
        Solver options over the backend's defaults; an unknown name raises
        :class:`~rgocp.errors.InvalidInputError` naming the valid ones.

    Attributes
    ----------
    answer : tuple or None
        ``(u, x, R, mu)`` as the solver returned them in the last solve (``mu`` None but for
        the sampled containment); None after a solve that found no point (never a point of
        an earlier solve).
    solver_ms : float
        The solver's own setup and solve time in the last solve, ms; NaN when unknown.
    solver_iterations : int or None
        The solver's iterations in the last solve, when it reports them.
    """

    def __init__(
        self,
        problem: RGOCP,
        solver: str = "cvxpy:clarabel",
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
        self.backend = get_backend(solver)
        if self.backend.family != "cvxpy":
            raise InvalidInputError(
                f"Expected `solver` to be a cvxpy backend for ConvexRGOCP, got {solver!r}: use "
                "rgocp.ocp.make_solver (or solve) for the other families."
            )
        self.solver = self.backend.solver
        self.settings = check_options(self.backend, settings)
        self.answer: tuple[np.ndarray, np.ndarray, float, np.ndarray | None] | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None
        p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.model = discrete_model(p) if model is None else _check_model(model, N, n, m)
        self.response = OffsetResponse(*self.model[:2], p.offsets, p.offset_start)
        self.containment = make_containment(p, self.response.endpoint(p.position_indices))
        self.certifier = Certifier(p, self.model, self.response, self.containment)
        self.target, self.endpoint_value, self.x0_value = p.target, p.nominal_endpoint, p.x0
        self._build(self.containment.capacity_needed(p.target))
        self._build_time = perf_counter() - start
        self._solves = 0

    def _build(self, capacity: int) -> None:
        """Pose the program with room for ``capacity`` containment rows."""
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.u = u = cp.Variable((N, m), name="u")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        self.x0 = cp.Parameter(n, name="x0", value=self.x0_value)
        self.endpoint = cp.Parameter(
            len(p.position_indices), name="nominal_endpoint", value=self.endpoint_value
        )
        self._capacity = capacity
        constraints = [x[0] == self.x0, *dynamics_constraints(x, u, *self.model)]
        constraints += set_limits(
            p, x, u, R, self.response.spread(), self.endpoint,
            grid=interval_grid(p, self.response),
        )  # fmt: skip
        constraints += self.containment.cvxpy_rows(x[N, p.position_indices], R, capacity)
        constraints += obstacle_rows(p, x, R, self.response)
        self.containment.update(self.target)
        cost = 0.5 * p.control_weight * cp.sum_squares(u) + 0.5 * p.radius_weight * N * cp.square(R)
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self.cvxpy_problem.is_dpp():
            raise AssertionError("the convex RG-OCP must be DPP")  # a bug, not a user error

    def _solve(
        self, new_target: object, endpoint: np.ndarray | None, start_state: np.ndarray | None
    ) -> RGOCPResult:
        build = self._build_time if self._solves == 0 else 0.0
        rebuild_start = perf_counter()
        if endpoint is not None:
            self.endpoint_value = self.endpoint.value = endpoint
        if start_state is not None:
            self.x0_value = self.x0.value = start_state
        if new_target is not None:
            self.target = new_target
            if self.containment.capacity_needed(new_target) > self._capacity:
                self._build(self.containment.capacity_needed(new_target))
                build += perf_counter() - rebuild_start
            else:
                self.containment.update(new_target)
        start = perf_counter()
        problem = self.cvxpy_problem
        try:
            problem.solve(solver=self.solver, **self.settings)
        except cp.error.SolverError as exc:
            # cvxpy raises for a solver's failure, before or without updating solver_stats:
            # nothing of this solve is known, and nothing of an earlier one may be reported.
            status, message, stats = Status.SOLVER_ERROR, str(exc), None
        else:
            status = map_status(_STATUS, problem.status, f"cvxpy ({self.solver})")
            message, stats = problem.status, problem.solver_stats
        self._solves += 1
        elapsed = perf_counter() - start
        known = [] if stats is None else [stats.setup_time, stats.solve_time]
        known = [t for t in known if t is not None]
        self.solver_ms = 1e3 * sum(known) if known else float("nan")
        self.solver_iterations = None if stats is None else stats.num_iters
        self.answer = self._answer() if status in _WITH_POINT else None
        if self.answer is None and status in _WITH_POINT:
            status, message = Status.SOLVER_ERROR, f"{message}, but the solver returned no point"
        return self._result(status, message, timings(build, elapsed, 1e-3 * self.solver_ms))

    def _answer(self) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None] | None:
        mu = getattr(self.containment, "mu", None)  # the sampled form's coefficients only
        values = (self.u.value, self.x.value, self.radius.value)
        if any(v is None for v in values) or (mu is not None and mu.value is None):
            return None
        u, x, R = values
        return np.asarray(u), np.asarray(x), float(R), None if mu is None else np.asarray(mu.value)

    def _result(self, status: Status, message: str, times: object) -> RGOCPResult:
        p = self.problem
        if status is Status.INFEASIBLE and self.diagnose:
            message = diagnose(p, self.solver, self.target)
        elif status is Status.USER_LIMIT:
            message = f"the solver stopped at its iteration or time limit ({message})"
        elif status is Status.OPTIMAL:
            message = "optimal"
        elif status is Status.OPTIMAL_INACCURATE:
            message = f"the solver stopped at reduced accuracy ({message})"
        else:
            message = f"the solver failed: {message}"
        point = status in _WITH_POINT
        Lambda = None
        if point and isinstance(self.containment, SampledContainment):
            points = len(self.containment.points(self.target))
            Lambda = normalise_rows(np.asarray(self.containment.mu.value))[:points]
        raw = RawAnswer(
            status=status,
            message=message,
            u=np.asarray(self.u.value) if point else None,
            R=float(self.radius.value) if point else float("nan"),
            Lambda=Lambda,
            backend=self.backend.name,
            timings_ms=times,
        )
        return assemble(
            raw, self.certifier, target=self.target, endpoint=self.endpoint_value,
            x0=self.x0_value,
        )  # fmt: skip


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
    spread: np.ndarray,
    endpoint: cp.Expression,
    slack: dict[str, cp.Expression] | None = None,
    grid: IntervalGrid | None = None,
) -> list[cp.Constraint]:
    """Control, velocity, state and nominal-endpoint limits for every control of the set.

    The state component ``c`` of every trajectory of the set at step ``k`` lies within
    ``R spread[k, c]`` of the nominal one (:meth:`OffsetResponse.spread`, exact), so one row
    per limit suffices. Each row is tightened by the relative :data:`CERTIFICATE_MARGIN`.
    ``slack`` (used by the infeasibility diagnosis) loosens the limits named by its keys,
    ``"u_max"``, ``"v_max"``, ``"state"`` and ``"delta_nom"``, by the given amounts.

    Parameters
    ----------
    spread : ndarray, shape (N+1, n)
        Worst deviation of each state component per unit ``R``. A constant-offset response
        ``G`` (N+1, n, m) is accepted too, and then means ``|G_k^T e_c|`` (constant offsets).
    grid : IntervalGrid, optional
        The components that bend between samples (:func:`~rgocp.ocp.between_samples.
        interval_grid`): their limits are imposed at its interior points too.
    """
    slack = slack or {}
    tight = 1.0 - CERTIFICATE_MARGIN
    if spread.ndim == 3:
        spread = np.linalg.norm(spread, axis=2)

    def loose(name: str) -> cp.Expression | float:
        return slack.get(name, 0.0)

    if p.control_set == "box":
        rows = [cp.abs(u) + R <= tight * p.u_max + loose("u_max")]
    else:
        rows = [cp.norm(u, 2, axis=1) + R <= tight * p.u_max + loose("u_max")]
    if p.v_max is not None:
        vel = p.dynamics.velocity_indices
        rows.append(cp.abs(x[:, vel]) + R * spread[:, vel] <= tight * p.v_max + loose("v_max"))
    for bound, sign in ((p.state_upper, 1.0), (p.state_lower, -1.0)):
        if bound is None:
            continue
        finite = np.flatnonzero(np.isfinite(bound))
        if finite.size:
            limit = sign * bound[finite] - CERTIFICATE_MARGIN * np.maximum(
                1.0, np.abs(bound[finite])
            )
            rows.append(sign * x[:, finite] + R * spread[:, finite] <= limit + loose("state"))
    if grid is not None:
        rows += interior_limits(p, x, u, R, grid, loose)
    final = x[p.N, p.position_indices]
    rows.append(cp.abs(final - endpoint) <= tight * p.delta_nom + loose("delta_nom"))
    return rows


def interior_limits(
    p: RGOCP,
    x: cp.Expression,
    u: cp.Expression,
    R: cp.Expression,
    grid: IntervalGrid,
    loose: Callable[[str], cp.Expression | float],
) -> list[cp.Constraint]:
    """The rows between samples of :func:`~rgocp.ocp.between_samples.interior_rows`."""
    rows = []
    comps = grid.components
    families = interior_rows(p, grid)
    for q in range(len(grid.phi)):
        first = 1 if q == 0 else 0  # t_0: the given initial state
        value = x[first:-1] @ grid.phi[q][comps].T + u[first:] @ grid.gamma[q][comps].T
        for family in families:
            c = family.columns
            spread = grid.spread[first:, q, c] + family.radius_allowance[None, :]
            rows.append(
                family.sign * value[:, c] + R * spread
                <= family.limit[None, :] + loose(family.family)
            )
    for family in families:
        c = family.columns
        rows.append(
            family.sign * x[p.N, comps[c]] + R * (grid.end_spread[c] + family.radius_allowance)
            <= family.limit + loose(family.family)
        )
    return rows


def obstacle_rows(
    p: RGOCP,
    x: cp.Expression,
    R: cp.Expression,
    response: OffsetResponse,
    slack: cp.Expression | float = 0.0,
) -> list[cp.Constraint]:
    """The crude RTC rows: ``p.c_nom,i + R w_i(p) + a + h <= slack`` per obstacle (tightened)."""
    if not p.obstacles:
        return []
    pos = p.position_indices
    semi_major = 0.5 * p.speed_bound() * p.dt
    margin = CERTIFICATE_MARGIN * max(1.0, semi_major)
    rows = []
    for obstacle in p.obstacles:
        centre = 0.5 * (x[:-1, pos] + x[1:, pos]) @ obstacle.normal
        worst = response.interval_spread(obstacle.normal, pos)
        rows.append(centre + R * worst + semi_major + obstacle.offset + margin <= slack)
    return rows


def lifted_containment(
    p: RGOCP,
    x: cp.Expression,
    R: cp.Expression,
    mu: cp.Variable,
    G: np.ndarray,
    vertices: cp.Expression,
) -> list[cp.Constraint]:
    """The paper's ``y_i = P x_N + P G_N sum_j mu_ij s_j``, ``sum_j mu_ij = R`` (``mu = R Lambda``).

    For the SCP's linear path; :class:`~rgocp.ocp.containment.SampledContainment` is the same
    rows with a margin and Parameters.
    """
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


def diagnose(
    problem: RGOCP,
    solver: str = "CLARABEL",
    target: object = None,
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
) -> str:
    """Say which limits make an infeasible RG-OCP so, and by how much, from a slack solve.

    Every limit group gets a non-negative slack, weighted by the inverse of its size, and the
    containment (in the problem's form, for ``target`` or the problem's own) stays exact; the
    smallest loosening that makes the target reachable is reported. ``model`` (A, B, c) poses it
    on an affine model instead of the exact discretisation: the SCP's phase 1, on the dynamics
    linearised about a reference.
    """
    p = problem
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    if model is None and not isinstance(p.dynamics, LinearDynamics):
        return "no control set meets every limit and contains the target"
    model = discrete_model(p) if model is None else _check_model(model, N, n, m)
    response = OffsetResponse(*model[:2], p.offsets, p.offset_start)
    containment = make_containment(p, response.endpoint(p.position_indices))
    target = p.target if target is None else target
    u, x = cp.Variable((N, m)), cp.Variable((N + 1, n))
    R = cp.Variable(nonneg=True)
    scales = {"u_max": p.u_max, "delta_nom": max(p.delta_nom, 1e-3)}
    if p.v_max is not None:
        scales["v_max"] = p.v_max
    if p.state_lower is not None or p.state_upper is not None:
        scales["state"] = 1.0
    if p.obstacles:
        scales["obstacles"] = 1.0
    slack = {name: cp.Variable(nonneg=True, name=name) for name in scales}
    constraints = [x[0] == p.x0, *dynamics_constraints(x, u, *model)]
    constraints += set_limits(
        p, x, u, R, response.spread(), p.nominal_endpoint, slack, interval_grid(p, response)
    )
    constraints += containment.cvxpy_rows(
        x[N, p.position_indices], R, containment.capacity_needed(target)
    )
    containment.update(target)
    constraints += obstacle_rows(p, x, R, response, slack.get("obstacles", 0.0))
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


def linearize_dynamics(p: RGOCP, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete affine model ``x_{k+1} ~ A_k x_k + B_k u_k + c_k`` about the rollout of ``u``."""
    X = p.dynamics.rollout(p.x0, u, p.dt)
    after, A, B = p.dynamics.step(X[:-1], u, p.dt)
    c = after - np.einsum("kab,kb->ka", A, X[:-1]) - np.einsum("kab,kb->ka", B, u)
    return A, B, c


def affine_start(p: RGOCP, solver: str, passes: int = 2) -> tuple[RGOCPResult, tuple | None]:
    """Successive convex programs of nonlinear dynamics linearised about the nominal.

    The start of the SCP's nonlinear formulations: each pass solves :class:`ConvexRGOCP` with
    the affine model about the rollout of the previous pass's nominal control (zero controls
    first). The model is exact up to second order in the radius, so a few passes land near the
    optimum. Each pass builds a cvxpy program (tens of ms); how many pay off depends on how
    fast the formulation's own iterations are. Returns the last successful solve (or the failed
    first one) and its model.
    """
    u = np.zeros((p.N, p.dynamics.n_control))
    first, model, attempt = None, None, None
    for _ in range(passes):
        trial = linearize_dynamics(p, u)
        attempt = ConvexRGOCP(p, solver, model=trial).solve()
        if not attempt.success:
            if first is None:
                model = trial
            break
        first, model = attempt, trial
        step = float(np.max(np.abs(attempt.u_nominal - u)))
        u = attempt.u_nominal
        if step <= 1e-6 * p.u_max:
            break
    return (first if first is not None else attempt), model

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

from time import perf_counter

import cvxpy as cp
import numpy as np

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError
from ..status import Status, map_status
from .assemble import Certifier, RawAnswer, assemble
from .between_samples import interval_grid
from .containment import SampledContainment, make_containment
from .control_set import OffsetResponse, check_model, discrete_model
from .diagnosis import diagnose
from .problem import RGOCP
from .registry import check_options, get_backend
from .resolve import Resolvable
from .result import RGOCPResult, normalise_rows, timings
from .rows import dynamics_constraints, obstacle_rows, set_limits

__all__ = ["ConvexRGOCP"]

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
    answer, solver_ms, solver_iterations
        See :class:`~rgocp.ocp.resolve.Resolvable`.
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
        self.model = discrete_model(p) if model is None else check_model(model, N, n, m)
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

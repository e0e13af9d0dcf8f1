r"""The lossless convex program of the RG-OCP for linear dynamics, in cvxpy.

For linear dynamics every trajectory of the control set is the nominal plus a linear response to
the offsets (:mod:`rgocp.ocp.control_set`), so every limit holds for the whole set through the
rows of :mod:`~rgocp.ocp.rows` (between samples too), the containment takes one of the forms of
:mod:`rgocp.ocp.containment`, and obstacles the crude RTC bound
(:func:`~rgocp.ocp.rows.obstacle_rows`; :mod:`rgocp.ocp.scp` uses the tighter ellipsoid support).
The program is built once with Parameters for the initial state, the target and the nominal
endpoint, so a moved target is re-solved without rebuilding (DPP); a target with more hull
vertices than the program has rows for rebuilds it once, larger.
"""

from __future__ import annotations

from time import perf_counter

import cvxpy as cp
import numpy as np

from ..status import Status, map_status
from .assemble import WITH_POINT, Certifier
from .containment import memory_refusal
from .control_set import check_model
from .resolve import Answer, Program
from .result import RGOCPResult, timings
from .rows import obstacle_rows, trajectory_rows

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


class ConvexRGOCP(Program):
    """The RG-OCP of a linear system as one convex program in cvxpy, built once.

    Every convex RG-OCP (ball controls, obstacles); the constructor is :class:`Program`'s, with
    a ``cvxpy:`` backend (or its bare cvxpy name), Clarabel by default.
    """

    family = "cvxpy"
    default = "cvxpy:clarabel"

    def _build(self, model: tuple | None) -> None:
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.solver = self.diagnosis_solver = self.backend.solver
        # The certifier builds the model's response and containment; the rows are posed on them.
        self.certifier = c = Certifier(p, None if model is None else check_model(model, N, n, m))
        self.model, self.response, self.containment = c.model, c.response, c.target_rows
        self._pose(self.containment.capacity_needed(p.target))

    def _pose(self, capacity: int) -> None:
        """Pose the program with room for ``capacity`` containment rows, unless its compile
        would outgrow the memory budget (then :attr:`refusal` says why, and solves say so)."""
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.u = u = cp.Variable((N, m), name="u")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        self._x0 = cp.Parameter(n, name="x0", value=self.x0)
        self._endpoint = cp.Parameter(
            len(p.position_indices), name="nominal_endpoint", value=self.endpoint
        )
        points = len(self.containment.points(self.target))
        self.refusal = memory_refusal(p, self.containment.name, capacity, points)
        self._capacity = 0 if self.refusal else capacity  # refused: posed at the next target
        if self.refusal:
            return
        constraints = trajectory_rows(
            p, x, u, R, self.model, self.response, self._x0, self._endpoint
        )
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
        build = self._build_time()
        rebuild_start = perf_counter()
        if endpoint is not None:
            self.endpoint = self._endpoint.value = endpoint
        if start_state is not None:
            self.x0 = self._x0.value = start_state
        if new_target is not None:
            self.target = new_target
            if self.containment.capacity_needed(new_target) > self._capacity:
                self._pose(self.containment.capacity_needed(new_target))
                build += perf_counter() - rebuild_start
            else:
                self.containment.update(new_target)
        start = perf_counter()
        if self.refusal:
            self.answer = None
            return self._finish(Status.SOLVER_ERROR, self.refusal, timings(build, 0.0, None))
        problem = self.cvxpy_problem
        try:
            problem.solve(solver=self.solver, **self.settings)
        except cp.error.SolverError as exc:
            # cvxpy raises for a solver's failure, before or without updating solver_stats:
            # nothing of this solve is known, and nothing of an earlier one may be reported.
            status, words, stats = Status.SOLVER_ERROR, str(exc), None
        except MemoryError as exc:  # beyond the estimate of the budget: a status, not a crash
            status, stats = Status.SOLVER_ERROR, None
            words = f"cvxpy ran out of memory compiling or solving the program: {exc}"
        else:
            status = map_status(_STATUS, problem.status, f"cvxpy ({self.solver})")
            words = "" if status is Status.OPTIMAL else problem.status
            stats = problem.solver_stats
        elapsed = perf_counter() - start
        known = [] if stats is None else [stats.setup_time, stats.solve_time]
        known = [t for t in known if t is not None]
        self.solver_ms = 1e3 * sum(known) if known else float("nan")
        self.solver_iterations = None if stats is None else stats.num_iters
        self.answer = self._answer() if status in WITH_POINT else None
        if self.answer is None and status in WITH_POINT:
            status, words = Status.SOLVER_ERROR, f"{words}, but the solver returned no point"
        return self._finish(status, words, timings(build, elapsed, 1e-3 * self.solver_ms))

    def _answer(self) -> Answer | None:
        mu = getattr(self.containment, "mu", None)  # the sampled form's coefficients only
        values = (self.u.value, self.x.value, self.radius.value)
        if any(v is None for v in values) or (mu is not None and mu.value is None):
            return None
        u, x, R = values
        return Answer(np.asarray(u), np.asarray(x), float(R), None if mu is None else mu.value)

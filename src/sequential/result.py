"""Outcome of a sequential convex programming run: status, iteration history, timings."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

__all__ = ["SCPIteration", "SCPResult", "SCPStatus", "SCPTimings"]


class SCPStatus(str, Enum):
    """Why a run ended. Only :attr:`CONVERGED` is a success."""

    #: Steps or improvements fell below tolerance at a point feasible for the true problem.
    CONVERGED = "converged"
    #: The iteration stalled at a point that violates the true constraints: not a solution.
    CONVERGED_INFEASIBLE = "converged_infeasible"
    #: The virtual controls stayed positive while the trust radius shrank: no point near the
    #: iterates meets the true constraints (local evidence, see the reason).
    INFEASIBLE = "infeasible"
    #: ``max_iter`` subproblems were solved without convergence.
    ITERATION_LIMIT = "iteration_limit"
    #: A convex subproblem could not be solved; the reason carries the solver's status.
    SOLVER_FAILURE = "solver_failure"
    #: The callback asked to stop.
    STOPPED_BY_CALLBACK = "stopped_by_callback"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class SCPTimings:
    """Wall-clock time, in seconds, split by activity.

    Attributes
    ----------
    formulate : float
        Linearising (user ``jac`` and ``update``) and setting Parameter values.
    compile : float
        cvxpy's compilation (``Problem.compilation_time``); only the first solve canonicalises, the
        later ones only map Parameter values into the solver's data.
    solve : float
        The solver's own time as reported by cvxpy (``solver_stats.solve_time``).
    other : float
        Everything else: cvxpy's solver interface, evaluating ``fun`` and the costs, bookkeeping.
    """

    formulate: float = 0.0
    compile: float = 0.0
    solve: float = 0.0
    other: float = 0.0

    @property
    def total(self) -> float:
        """Sum of the parts."""
        return self.formulate + self.compile + self.solve + self.other

    def __add__(self, other: SCPTimings) -> SCPTimings:
        return SCPTimings(
            self.formulate + other.formulate,
            self.compile + other.compile,
            self.solve + other.solve,
            self.other + other.other,
        )


@dataclass(frozen=True)
class SCPIteration:
    """Record of one SCvx iteration (one convex subproblem), about its candidate point.

    Attributes
    ----------
    iteration : int
        1-based index.
    cost : float
        True cost at the candidate.
    penalized_cost : float
        ``J = cost + w * ||violation||_1`` at the candidate, with the true constraints.
    model_cost : float
        ``L``, the same with the linearised constraints (the subproblem's objective without the
        soft trust-region term).
    predicted_improvement, actual_improvement : float
        ``J(z_ref) - L(z_new)`` and ``J(z_ref) - J(z_new)``.
    ratio : float
        Their ratio; NaN when not used (predicted improvement within tolerance, or a restoration
        step from a reference that violates the convex constraints).
    accepted : bool
        Whether the candidate became the new reference.
    step_norm : float
        Infinity norm of the step over all variables.
    trust_step : float
        Norm of the step of the trust-region variables, in the trust region's norm (2-norm for
        the soft trust region).
    trust_radius : float
        Radius the subproblem was solved with.
    virtual_control_norm : float
        ``||nu||_1`` over all nonconvex constraints.
    max_violation : float
        Largest violation of the true constraints (nonconvex and convex) at the candidate.
    solver_status : str
        cvxpy's status of the subproblem.
    timings : SCPTimings
        Time spent in this iteration.
    """

    iteration: int
    cost: float
    penalized_cost: float
    model_cost: float
    predicted_improvement: float
    actual_improvement: float
    ratio: float
    accepted: bool
    step_norm: float
    trust_step: float
    trust_radius: float
    virtual_control_norm: float
    max_violation: float
    solver_status: str
    timings: SCPTimings


@dataclass(frozen=True)
class SCPResult:
    """Result of :meth:`SCPSolver.solve <rgocp.sequential.SCPSolver.solve>`.

    Attributes
    ----------
    success : bool
        True only for status ``converged`` (stalled at a point feasible for the true problem).
    status : SCPStatus
        Why the run ended.
    reason : str
        What happened, in words a user can act on.
    values : dict of str to numpy.ndarray
        Final point (the last accepted one), each variable's value by name, shaped like it.
    cost : float
        True cost at ``values`` when the run converged, or stopped at a feasible point it
        reached (iteration limit, callback); NaN otherwise, so a failed run never reports the
        cost of its initial guess.
    penalized_cost : float
        Penalised cost ``J`` at ``values``.
    max_violation : float
        Largest violation of the true constraints at ``values``.
    iterations : int
        Number of subproblems solved, a failed last one included.
    history : list of SCPIteration
        One record per subproblem that returned a solution.
    timings : SCPTimings
        Totals over the run (the one-off build of the cvxpy problem is ``setup``).
    trust_radius : float
        Trust radius at the end.
    setup : float
        Seconds spent building the subproblem in this call, cvxpy's one-off compilation
        (canonicalisation of the parametrised program) included; 0 when it was built before.
    """

    success: bool
    status: SCPStatus
    reason: str
    values: dict[str, np.ndarray]
    cost: float
    penalized_cost: float
    max_violation: float
    iterations: int
    history: list[SCPIteration] = field(default_factory=list)
    timings: SCPTimings = field(default_factory=SCPTimings)
    trust_radius: float = float("nan")
    setup: float = 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        """Value of the variable called ``name``."""
        return self.values[name]

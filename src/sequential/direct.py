"""SCvx on a subproblem assembled directly for the solver, without cvxpy.

cvxpy's canonicalisation of a large parametrised subproblem (thousands of rows whose
coefficients change every iteration) costs seconds once and tens of milliseconds per solve,
which is more than the solver's own work. A problem whose structure is known can instead
assemble its convex subproblem in the solver's standard form once, with a fixed sparsity
pattern, and update the numbers in place at each linearisation. :class:`DirectSCPSolver` runs
the same SCvx iteration as :class:`~rgocp.sequential.SCPSolver`
(:class:`~rgocp.sequential.loop.SCvxLoop`: restoration, convergence from the predicted
decrease, ratio test, early infeasibility) on any object that follows :class:`Subproblem`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from time import perf_counter
from typing import Any, Protocol

import numpy as np

from ..checks import as_finite_array
from ..errors import InvalidInputError
from .loop import Callback, Point, RunState, SCvxLoop, Values, initial_mapping
from .result import SCPResult, SCPStatus, SCPTimings
from .settings import SCPSettings

__all__ = ["DirectSCPSolver", "Evaluation", "Solution", "Subproblem"]


@dataclass(frozen=True)
class Evaluation:
    """The true problem at a point.

    Attributes
    ----------
    cost : float
        The objective.
    g : list of ndarray
        Each nonconvex constraint group's values, ``g <= 0`` or ``g = 0`` by its kind.
    convex_violation : float
        Largest violation of the convex constraints (0 when they hold).
    """

    cost: float
    g: list[np.ndarray]
    convex_violation: float


@dataclass(frozen=True)
class Solution:
    """One solve of the convexified subproblem.

    Attributes
    ----------
    values : dict or None
        The candidate (every variable by name), None when the solver failed.
    model_violation : float
        ``sum_i omega_i |nu_i|_1``: the weighted virtual controls, i.e. the linearised
        constraints' l1 violation at the candidate.
    virtual_norm : float
        ``sum_i |nu_i|_1``, unweighted.
    status : str
        The solver's status, in cvxpy's words (``"optimal"``, ``"optimal_inaccurate"``,
        ``"infeasible"``, ...).
    message : str
        Why it failed, for the run's reason ("" on success).
    formulate, solve : float
        Seconds spent updating the subproblem's data and in the solver.
    """

    values: dict[str, np.ndarray] | None
    model_violation: float
    virtual_norm: float
    status: str
    message: str = ""
    formulate: float = 0.0
    solve: float = 0.0


class Subproblem(Protocol):
    """What :class:`DirectSCPSolver` needs of a directly assembled problem.

    ``shapes`` names every variable and its shape; ``names``/``kinds``/``weights`` describe the
    nonconvex constraint groups (``"ineq"`` for ``g <= 0``, ``"eq"`` for ``g = 0``);
    ``trust_variables`` are the variables the (infinity-norm) trust region bounds.
    """

    shapes: Mapping[str, tuple[int, ...]]
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    weights: tuple[float, ...]
    trust_variables: tuple[str, ...]

    def evaluate(self, values: Values) -> Evaluation:
        """The true cost, nonconvex values and convex violation at ``values``."""

    def linearize(self, values: Values) -> None:
        """Move the linearisation to the reference ``values``."""

    def solve(self, reference: Values, radius: float, penalty: float) -> Solution:
        """Solve the convexified subproblem with the trust region ``|z - z_ref|_inf <= radius``
        on the trust variables and the l1 penalty weight ``penalty`` on the virtual controls."""


class DirectSCPSolver(SCvxLoop):
    """Sequential convex programming on a :class:`Subproblem` that holds its own solver data.

    Parameters
    ----------
    subproblem : Subproblem
    settings : SCPSettings, optional
        ``trust_region`` must be ``"inf"`` (the subproblem bounds each trust variable); the
        ``solver`` is the subproblem's own, and ``solver_settings`` are not read here.
    **options
        Overrides of ``settings`` fields.
    """

    def __init__(
        self, subproblem: Subproblem, settings: SCPSettings | None = None, **options: Any
    ) -> None:
        settings = settings or SCPSettings()
        self.settings = settings.replace(**options) if options else settings
        self._check_trust_region(self.settings)
        self.subproblem = subproblem
        self.nonconvex_names = tuple(subproblem.names)

    @staticmethod
    def _check_trust_region(settings: SCPSettings) -> None:
        if settings.trust_region != "inf":
            raise InvalidInputError(
                "Expected trust_region='inf' for a directly assembled subproblem (it bounds each "
                f"trust variable), got {settings.trust_region!r}."
            )

    def solve(
        self,
        initial: Mapping[str, Any] | SCPResult,
        *,
        callback: Callback | None = None,
        **options: Any,
    ) -> SCPResult:
        """Run SCvx from ``initial`` (values by variable name, or an earlier result).

        Never raises on an infeasible or unconverged run: the status says what happened.
        """
        settings = self.settings.replace(**options) if options else self.settings
        self._check_trust_region(settings)
        if callback is not None and not callable(callback):
            raise InvalidInputError(f"Expected `callback` to be callable, got {callback!r}.")
        initial = initial_mapping(initial)
        shapes = self.subproblem.shapes
        unknown = [key for key in initial if key not in shapes]
        missing = [key for key in shapes if key not in initial]
        if unknown or missing:
            raise InvalidInputError(
                f"Expected `initial` to give exactly the variables {', '.join(shapes)}, got "
                f"unknown {unknown} and missing {missing}."
            )
        reference = {
            name: as_finite_array(initial[name], f"initial[{name!r}]", shape).copy()
            for name, shape in shapes.items()
        }
        return self._run(settings, reference, callback, 0.0)

    # -- the hooks of SCvxLoop ------------------------------------------------------------------

    def _evaluate(self, values: Values, weight: float) -> Point:
        sub = self.subproblem
        true = sub.evaluate(values)
        violations = [
            np.maximum(g, 0.0) if kind == "ineq" else np.abs(g)
            for g, kind in zip(true.g, sub.kinds, strict=True)
        ]
        if not math.isfinite(true.cost):
            raise InvalidInputError(f"Expected a finite cost, got {true.cost}.")
        l1 = sum(w * float(np.sum(v)) for w, v in zip(sub.weights, violations, strict=True))
        return Point(
            values=values,
            g=true.g,
            cost=true.cost,
            penalized_cost=true.cost + weight * l1,
            nonconvex_violation=[float(np.max(v, initial=0.0)) for v in violations],
            convex_violation=true.convex_violation,
        )

    def _start(self, state: RunState, values: Values) -> tuple[Point, float]:
        return self._evaluate(values, state.settings.penalty), 0.0

    def _trust_step(self, new: Values, old: Values) -> float:
        steps = [
            np.max(np.abs(new[k] - old[k]), initial=0.0) for k in self.subproblem.trust_variables
        ]
        return float(max(steps, default=0.0))

    def _solve_subproblem(self, state: RunState) -> Point | None:
        s = state.settings
        start = perf_counter()
        if state.stale:
            self.subproblem.linearize(state.reference.values)
            state.stale = False
        linearised = perf_counter() - start
        solution = self.subproblem.solve(state.reference.values, state.radius, s.penalty)
        formulate = linearised + solution.formulate
        state.timing = (start, formulate, 0.0, solution.solve)
        state.solver_status = solution.status
        if solution.values is None:
            state.status = SCPStatus.SOLVER_FAILURE
            state.why = (
                f"The convex subproblem of iteration {state.iteration} failed: {solution.message}."
            )
            state.totals = state.totals + SCPTimings(formulate, 0.0, solution.solve, 0.0)
            return None
        candidate = self._evaluate(solution.values, s.penalty)
        state.model_cost = candidate.cost + s.penalty * solution.model_violation
        state.virtual_norm = solution.virtual_norm
        return candidate

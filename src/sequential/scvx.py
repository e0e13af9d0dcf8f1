"""The SCvx loop: successive convexification with trust region and exact l1 penalty.

One iteration linearises the nonconvex constraints at the reference ``z_ref``, solves the convex
subproblem (built once in cvxpy, only its Parameters change), and compares the actual improvement
of the penalised cost

.. math:: J(z) = f(z) + w \\sum_i \\omega_i \\|\\mathrm{viol}_i(g_i(z))\\|_1

with the improvement ``J(z_ref) - L(z_new)`` predicted by its linearised counterpart ``L``. The
ratio decides acceptance and the next trust radius (:func:`~rgocp.sequential.update_radius`).

The run ends when an accepted step is shorter than ``step_tol``, when the predicted and actual
improvements both fall within ``cost_tol``, or when a step is rejected at the minimum radius; the
final point is then checked against the TRUE constraints, and only a feasible one is ``converged``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import cvxpy as cp
import numpy as np

from ..checks import as_finite_array
from ..errors import InvalidInputError, SolverError
from .linearization import Linearization
from .problem import SCPProblem
from .result import SCPIteration, SCPResult, SCPStatus, SCPTimings
from .settings import SCPSettings
from .trust_region import TrustRegion, update_radius

__all__ = ["SCPSolver", "solve_scp"]

logger = logging.getLogger("rgocp.sequential")

Values = dict[str, np.ndarray]
Callback = Callable[[SCPIteration], Any]

_SOLVED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
_HINTS = {
    cp.INFEASIBLE: (
        "the convex constraints cannot be met inside the trust region around the reference "
        "(the linearised constraints always can, through their virtual controls): start from a "
        "point that satisfies the convex constraints, or enlarge `trust_radius`"
    ),
    cp.INFEASIBLE_INACCURATE: (
        "the convex constraints seem unreachable inside the trust region: start from a point "
        "that satisfies them, or enlarge `trust_radius`"
    ),
    cp.UNBOUNDED: (
        "some variable is bounded neither by the objective, the constraints nor the trust "
        "region: add bounds, or list it in `trust_region_variables`"
    ),
    cp.UNBOUNDED_INACCURATE: (
        "some variable seems unbounded: add bounds, or list it in `trust_region_variables`"
    ),
}


def _qp_only(solver: str) -> bool:
    """Whether cvxpy knows ``solver`` only as a QP solver (so the subproblem must be a QP)."""
    try:
        from cvxpy.reductions.solvers.defines import CONIC_SOLVERS, QP_SOLVERS
    except ImportError:  # pragma: no cover - layout of an older or newer cvxpy
        return False
    return solver in QP_SOLVERS and solver not in CONIC_SOLVERS


@dataclass(frozen=True)
class _Point:
    """A point with its true cost, penalised cost and violations."""

    values: Values
    g: list[np.ndarray]
    cost: float
    penalized_cost: float
    nonconvex_violation: list[float]
    convex_violation: float

    @property
    def max_violation(self) -> float:
        return max([self.convex_violation, *self.nonconvex_violation])


class SCPSolver:
    """Sequential convex programming on an :class:`SCPProblem`, with the subproblem built once.

    The cvxpy subproblem is built on the first :meth:`solve` (the sizes of the nonconvex
    constraints come from evaluating them at the initial point) and reused by every later solve:
    change the user's own Parameters, or any numeric setting, and solve again without a rebuild.

    Parameters
    ----------
    problem : SCPProblem
        The problem.
    settings : SCPSettings, optional
        Settings; defaults to ``SCPSettings()``.
    **options
        Overrides of ``settings`` fields; any other keyword is a solver setting passed to
        ``cvxpy.Problem.solve``.
    """

    def __init__(
        self, problem: SCPProblem, settings: SCPSettings | None = None, **options: Any
    ) -> None:
        if not isinstance(problem, SCPProblem):
            raise InvalidInputError(f"Expected `problem` to be an SCPProblem, got {problem!r}.")
        if settings is None:
            settings = SCPSettings()
        elif not isinstance(settings, SCPSettings):
            raise InvalidInputError(f"Expected `settings` to be SCPSettings, got {settings!r}.")
        self.problem = problem
        self.settings = settings.replace(**options) if options else settings
        self._cvx: cp.Problem | None = None
        self._kind: str | None = None
        self._linearizations: list[Linearization] = []
        self._trust: TrustRegion | None = None
        self._penalty: cp.Parameter | None = None

    @property
    def cvxpy_problem(self) -> cp.Problem | None:
        """The convex subproblem, once built (``None`` before the first solve)."""
        return self._cvx

    def solve(
        self,
        initial: Mapping[Any, Any] | SCPResult,
        *,
        callback: Callback | None = None,
        **options: Any,
    ) -> SCPResult:
        """Run SCvx from ``initial``.

        Parameters
        ----------
        initial : mapping or SCPResult
            Initial point: each variable's value, keyed by name or by the Variable itself, or an
            earlier result (warm start).
        callback : callable, optional
            ``callback(record)`` after every iteration with its :class:`SCPIteration`; returning
            True stops the run (status ``stopped_by_callback``).
        **options
            Overrides of the settings for this call only (``trust_region`` cannot change once
            the subproblem is built); other keywords are solver settings.

        Returns
        -------
        SCPResult
            Never raises on an infeasible or unconverged run: the status says what happened.
        """
        settings = self.settings.replace(**options) if options else self.settings
        if callback is not None and not callable(callback):
            raise InvalidInputError(f"Expected `callback` to be callable, got {callback!r}.")
        if self._cvx is not None and settings.trust_region != self._kind:
            raise InvalidInputError(
                f"Expected `trust_region` to stay {self._kind!r}, the kind this solver's "
                f"subproblem was built with, got {settings.trust_region!r}: build a new SCPSolver."
            )
        reference = self._initial_values(initial)
        setup = 0.0
        if self._cvx is None:
            start = perf_counter()
            self._build(settings, reference)
            setup = perf_counter() - start
        elif _qp_only(settings.solver) and not self._cvx.is_qp():
            self._refuse_solver(settings)
        return self._run(settings, reference, callback, setup)

    # -- construction -----------------------------------------------------------------------

    def _initial_values(self, initial: object) -> Values:
        if isinstance(initial, SCPResult):
            initial = initial.values
        if not isinstance(initial, Mapping):
            raise InvalidInputError(
                "Expected `initial` to be a mapping from variable names to values, or an "
                f"SCPResult, got {type(initial).__name__}."
            )
        by_name = {v.name(): v for v in self.problem.variables}
        given: dict[str, object] = {}
        for key, value in initial.items():
            name = key.name() if isinstance(key, cp.Variable) else key
            if name not in by_name:
                raise InvalidInputError(
                    f"Expected the keys of `initial` to name variables of the problem "
                    f"({', '.join(by_name)}), got {name!r}."
                )
            given[name] = value
        missing = [name for name in by_name if name not in given]
        if missing:
            raise InvalidInputError(
                f"Expected `initial` to give every variable, got none for {', '.join(missing)}."
            )
        return {
            name: as_finite_array(given[name], f"initial[{name!r}]", v.shape).copy()
            for name, v in by_name.items()
        }

    def _build(self, settings: SCPSettings, reference: Values) -> None:
        problem = self.problem
        sizes = [np.asarray(g.fun(reference), dtype=float).size for g in problem.nonconvex]
        linearizations = [
            Linearization(g, name, size)
            for g, name, size in zip(problem.nonconvex, problem.nonconvex_names, sizes, strict=True)
        ]
        trust = TrustRegion(problem.trust_region_variables, settings.trust_region)
        penalty = cp.Parameter(nonneg=True, name="penalty")
        objective = problem.objective + trust.penalty
        if linearizations:
            objective = objective + penalty * cp.sum([lin.penalty for lin in linearizations])
        constraints = list(problem.constraints) + trust.constraints
        for lin in linearizations:
            constraints += lin.constraints
        built = cp.Problem(cp.Minimize(objective), constraints)
        if not built.is_dpp():
            raise InvalidInputError(
                "Expected the convex subproblem to be DPP (cvxpy's disciplined parametrized "
                "programming) so that it compiles once; it is not: check the objective, the "
                "constraints and the `model` expressions for products of Parameters."
            )
        self._cvx = built
        self._kind = settings.trust_region
        self._linearizations = linearizations
        self._trust = trust
        self._penalty = penalty
        if _qp_only(settings.solver) and not built.is_qp():
            self._refuse_solver(settings)
        logger.debug(
            "Built the SCP subproblem: %d variables, %d constraints, %d parameters.",
            sum(v.size for v in built.variables()),
            len(built.constraints),
            len(built.parameters()),
        )

    def _refuse_solver(self, settings: SCPSettings) -> None:
        raise InvalidInputError(
            f"Expected `solver` to handle the subproblem, got {settings.solver!r}, which solves "
            "only QPs, while this subproblem is not one (a 2-norm trust region, or second-order "
            "cone constraints or costs of the user): use trust_region='inf' or 'soft' with QP "
            "parts, or a conic solver such as 'CLARABEL'."
        )

    # -- evaluation ---------------------------------------------------------------------------

    def _assign(self, values: Values) -> None:
        for v in self.problem.variables:
            try:
                v.value = values[v.name()]
            except ValueError as exc:
                raise InvalidInputError(
                    f"Expected the value of variable {v.name()!r} to satisfy its attributes "
                    f"(nonneg, bounds, symmetry...), got one that does not: {exc}"
                ) from exc

    def _evaluate(self, values: Values, weight: float) -> _Point:
        """True cost and violations at ``values``; the variables must hold ``values``."""
        problem = self.problem
        g = [lin.evaluate(values) for lin in self._linearizations]
        violations = [lin.violation(gi) for lin, gi in zip(self._linearizations, g, strict=True)]
        if problem.cost is not None:
            cost = float(problem.cost(values))
            if not math.isfinite(cost):
                raise InvalidInputError(f"Expected `cost` to return a finite number, got {cost}.")
        else:
            cost = float(problem.objective.value)
        l1 = sum(
            lin.constraint.weight * float(np.sum(viol))
            for lin, viol in zip(self._linearizations, violations, strict=True)
        )
        convex = 0.0
        for c in problem.constraints:
            residual = np.asarray(c.violation(), dtype=float)
            convex = max(convex, float(np.max(residual, initial=0.0)))
        return _Point(
            values=values,
            g=g,
            cost=cost,
            penalized_cost=cost + weight * l1,
            nonconvex_violation=[float(np.max(viol, initial=0.0)) for viol in violations],
            convex_violation=convex,
        )

    def _model_cost(self, weight: float) -> float:
        """``L`` at the subproblem's solution (its objective without the soft trust term)."""
        l1 = sum(
            lin.constraint.weight * float(np.sum(lin.model_violation()))
            for lin in self._linearizations
        )
        return float(self.problem.objective.value) + weight * l1

    def _linearize(self, reference: _Point) -> None:
        if self.problem.update is not None:
            self.problem.update(reference.values)
        for lin, g in zip(self._linearizations, reference.g, strict=True):
            lin.set(reference.values, g)

    # -- the loop -----------------------------------------------------------------------------

    def _run(
        self, s: SCPSettings, values: Values, callback: Callback | None, setup: float
    ) -> SCPResult:
        cvx, trust = self._cvx, self._trust
        assert cvx is not None and trust is not None and self._penalty is not None
        level = logging.INFO if s.verbose else logging.DEBUG
        w = s.penalty
        self._penalty.value = w
        radius = s.trust_radius
        history: list[SCPIteration] = []
        totals = SCPTimings()

        clock = perf_counter()
        self._assign(values)
        reference = self._evaluate(values, w)
        stale, solved_reference = True, False
        logger.log(
            level,
            "SCP start: J = %.6e, max violation %.3e, solver %s, trust region %s r = %.3g",
            reference.penalized_cost,
            reference.max_violation,
            s.solver,
            s.trust_region,
            radius,
        )
        status: SCPStatus | None = None
        why = ""
        iteration = 0
        for iteration in range(1, s.max_iter + 1):
            start = perf_counter()
            if stale:
                self._linearize(reference)
                stale = False
            trust.set(reference.values, radius, s.trust_weight)
            formulate = perf_counter() - start

            wall = perf_counter()
            try:
                cvx.solve(solver=s.solver, enforce_dpp=True, **s.solver_settings)
            except cp.error.SolverError as exc:
                status = SCPStatus.SOLVER_FAILURE
                why = (
                    f"The convex subproblem of iteration {iteration} failed in {s.solver}: {exc}. "
                    "Try another `solver` or loosen its settings."
                )
                break
            except (TypeError, ValueError, cp.error.ParameterError) as exc:
                raise InvalidInputError(
                    f"Expected the subproblem and `solver_settings` to be accepted by cvxpy and "
                    f"{s.solver} (every user Parameter set, every setting known), got: {exc}"
                ) from exc
            except Exception as exc:  # a backend's own exception type
                raise SolverError(
                    f"The solver {s.solver} raised {type(exc).__name__} at iteration "
                    f"{iteration}: {exc}"
                ) from exc
            wall = perf_counter() - wall
            compile_time = min(max(cvx.compilation_time or 0.0, 0.0), wall)
            reported = cvx.solver_stats.solve_time
            solve_time = wall - compile_time if reported is None else float(reported)
            solve_time = min(max(solve_time, 0.0), wall - compile_time)
            if cvx.status not in _SOLVED:
                status = SCPStatus.SOLVER_FAILURE
                hint = _HINTS.get(cvx.status, "try another `solver` or loosen its settings")
                why = (
                    f"The convex subproblem of iteration {iteration} ended with status "
                    f"{cvx.status!r} in {s.solver}: {hint}."
                )
                totals = totals + SCPTimings(formulate, compile_time, solve_time, 0.0)
                break

            candidate = {
                v.name(): np.asarray(v.value, dtype=float).reshape(v.shape).copy()
                for v in self.problem.variables
            }
            new = self._evaluate(candidate, w)
            model_cost = self._model_cost(w)
            predicted = reference.penalized_cost - model_cost
            actual = reference.penalized_cost - new.penalized_cost
            cost_tol = s.cost_tol * max(1.0, abs(reference.penalized_cost))
            # Only the user's initial point can miss the convex constraints (every candidate meets
            # them to the solver's accuracy); from it the ratio means nothing and the step, which
            # restores them, is taken as it is.
            restoration = not solved_reference and reference.convex_violation > s.feas_tol
            stationary = False
            ratio = math.nan
            if restoration:
                accepted, next_radius = True, radius
            elif predicted > cost_tol:
                ratio = actual / predicted
                decision = update_radius(ratio, radius, s)
                accepted, next_radius = decision.accepted, decision.radius
            else:
                accepted = actual >= 0.0
                stationary = abs(actual) <= cost_tol
                if stationary:
                    next_radius = radius
                elif accepted:
                    next_radius = min(radius * s.grow, s.max_trust_radius)
                else:
                    next_radius = max(radius / s.shrink, s.min_trust_radius)
            step = max(
                (
                    float(np.max(np.abs(candidate[k] - reference.values[k]), initial=0.0))
                    for k in candidate
                ),
                default=0.0,
            )
            trust_step = trust.step_norm(candidate, reference.values)
            virtual = sum(lin.virtual_norm() for lin in self._linearizations)
            elapsed = perf_counter() - start
            timings = SCPTimings(
                formulate,
                compile_time,
                solve_time,
                max(elapsed - formulate - compile_time - solve_time, 0.0),
            )
            if iteration == 1:
                # Evaluating the initial point belongs to the first iteration's bookkeeping.
                timings = SCPTimings(
                    formulate, compile_time, solve_time, timings.other + (start - clock)
                )
            totals = totals + timings
            record = SCPIteration(
                iteration=iteration,
                cost=new.cost,
                penalized_cost=new.penalized_cost,
                model_cost=model_cost,
                predicted_improvement=predicted,
                actual_improvement=actual,
                ratio=ratio,
                accepted=accepted,
                step_norm=step,
                trust_step=trust_step,
                trust_radius=radius,
                virtual_control_norm=virtual,
                max_violation=new.max_violation,
                solver_status=str(cvx.status),
                timings=timings,
            )
            history.append(record)
            logger.log(
                level,
                "SCP %3d: J %.6e  pred %+.3e  act %+.3e  ratio %6.3f  %s  step %.2e  r %.2e  "
                "vc %.2e  viol %.2e",
                iteration,
                new.penalized_cost,
                predicted,
                actual,
                ratio,
                "acc" if accepted else "rej",
                step,
                radius,
                virtual,
                new.max_violation,
            )
            if accepted:
                reference, solved_reference = new, True
                stale = True

            if stationary:
                why = (
                    f"the predicted and actual improvements fell within cost_tol at iteration "
                    f"{iteration}"
                )
            elif accepted and not restoration and step <= s.step_tol:
                why = f"the step fell below step_tol = {s.step_tol:.3g} at iteration {iteration}"
            elif not accepted and radius <= s.min_trust_radius:
                why = (
                    f"a step was rejected at the minimum trust radius {s.min_trust_radius:.3g} "
                    f"at iteration {iteration}"
                )
            radius = next_radius
            if callback is not None and callback(record) is True:
                status = SCPStatus.STOPPED_BY_CALLBACK
                why = f"The callback asked to stop at iteration {iteration}."
                break
            if why:
                status, why = self._verdict(reference, why, s)
                break

        if status is None:
            status = SCPStatus.ITERATION_LIMIT
            why = (
                f"Reached max_iter = {s.max_iter} subproblems without convergence (last trust "
                f"radius {radius:.3g}, max violation {reference.max_violation:.3g}): raise "
                "`max_iter`, or loosen `step_tol` / `cost_tol`."
            )
        self._assign(reference.values)
        logger.log(level, "SCP end: %s. %s", status.value, why)
        return SCPResult(
            success=status is SCPStatus.CONVERGED,
            status=status,
            reason=why,
            values={k: v.copy() for k, v in reference.values.items()},
            cost=reference.cost,
            penalized_cost=reference.penalized_cost,
            max_violation=reference.max_violation,
            iterations=iteration,
            history=history,
            timings=totals,
            trust_radius=radius,
            setup=setup,
        )

    def _verdict(self, point: _Point, why: str, s: SCPSettings) -> tuple[SCPStatus, str]:
        """Converged or converged-infeasible, by the true constraints at ``point``."""
        worst = point.max_violation
        if worst <= s.feas_tol:
            return SCPStatus.CONVERGED, (
                f"Converged: {why}; the true constraints hold within feas_tol = {s.feas_tol:.3g} "
                f"(max violation {worst:.3g})."
            )
        names = ["the convex constraints", *self.problem.nonconvex_names]
        amounts = [point.convex_violation, *point.nonconvex_violation]
        culprit = names[int(np.argmax(amounts))]
        return SCPStatus.CONVERGED_INFEASIBLE, (
            f"Stalled without a feasible point: {why}, but the true constraints are violated by "
            f"{worst:.3g} (> feas_tol = {s.feas_tol:.3g}), worst in {culprit}. The problem may be "
            f"infeasible, or the penalty weight {s.penalty:.3g} too small for the l1 penalty to "
            "be exact: raise `penalty`, or start from another initial guess."
        )


def solve_scp(
    problem: SCPProblem,
    initial: Mapping[Any, Any] | SCPResult,
    settings: SCPSettings | None = None,
    *,
    callback: Callback | None = None,
    **options: Any,
) -> SCPResult:
    """Solve ``problem`` by sequential convex programming from ``initial``.

    A one-shot wrapper of :class:`SCPSolver`; keep an ``SCPSolver`` to re-solve without
    rebuilding the subproblem.

    Parameters
    ----------
    problem : SCPProblem
        The problem.
    initial : mapping or SCPResult
        Initial point by variable name (or Variable), or an earlier result.
    settings : SCPSettings, optional
        Settings; keyword ``options`` override its fields (``solver="OSQP"``,
        ``trust_region="2"``, ``trust_radius=...``, ``penalty=...``, ``max_iter=...``, ...) and
        any other keyword is passed to the solver.
    callback : callable, optional
        Called with each :class:`SCPIteration`; returning True stops the run.

    Returns
    -------
    SCPResult
    """
    return SCPSolver(problem, settings, **options).solve(initial, callback=callback)

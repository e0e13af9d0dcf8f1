"""The SCvx loop: successive convexification with trust region and exact l1 penalty.

One iteration linearises the nonconvex constraints at the reference ``z_ref``, solves the convex
subproblem (built once in cvxpy, only its Parameters change), and compares the actual improvement
of the penalised cost

.. math:: J(z) = f(z) + w \\sum_i \\omega_i \\|\\mathrm{viol}_i(g_i(z))\\|_1

with the improvement ``J(z_ref) - L(z_new)`` predicted by its linearised counterpart ``L``. The
ratio decides acceptance and the next trust radius (:func:`~rgocp.sequential.update_radius`).

Rules, in the order the loop applies them (:meth:`SCPSolver._decide`):

1. **First-step restoration.** If the initial point violates the *convex* constraints (a
   guess that is not dynamically consistent, say), the first candidate, which meets them, is
   accepted as it is, without a ratio test: from such a reference the ratio means nothing.
2. **Convergence from the predicted decrease.** If the convexified problem predicts an
   improvement of at most ``cost_tol * max(1, |J|)`` while the trust region does not limit the
   step, the reference is stationary for it and the run ends there, before any ratio test, so
   solver noise in the actual improvement cannot cause rejections. A start that is already
   optimal therefore stops at iteration 1. (If the trust region does limit the step, the radius
   grows instead.)
3. **Ratio test.** Otherwise the ratio of actual to predicted improvement decides acceptance
   and the next radius.

The run also ends when an accepted step is shorter than ``step_tol``, when a step is rejected
at the minimum radius, or early as ``infeasible`` when the virtual controls stay positive while
the trust radius does not grow (``infeasible_patience``). The final point is checked against
the TRUE constraints, and only a feasible one is ``converged``. ``SCPResult.setup`` includes
cvxpy's one-off compilation; a failed run reports ``cost = nan``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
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
        self._compiled = False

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
            Linearization(g, name, size, reference)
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

    def _compile(self, settings: SCPSettings) -> None:
        """Canonicalise the subproblem once (cvxpy caches the parametrised program)."""
        assert self._cvx is not None
        try:
            self._cvx.get_problem_data(
                settings.solver, enforce_dpp=True, solver_opts=dict(settings.solver_settings)
            )
        except cp.error.SolverError:
            pass  # the first solve reports it, with the iteration's context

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
    #
    # One iteration is four named steps: _solve_subproblem (linearise, set the trust region,
    # call the solver), _decide (convergence from the predicted decrease first, then the
    # ratio test), _record (history and log) and _terminate (stop or go on).

    def _run(
        self, s: SCPSettings, values: Values, callback: Callback | None, setup: float
    ) -> SCPResult:
        assert self._cvx is not None and self._trust is not None and self._penalty is not None
        state = _RunState(
            settings=s,
            level=logging.INFO if s.verbose else logging.DEBUG,
            radius=s.trust_radius,
            clock=perf_counter(),
        )
        self._penalty.value = s.penalty
        self._assign(values)
        state.reference = self._evaluate(values, s.penalty)
        if not self._compiled:
            # cvxpy canonicalises the parametrised program on its first solve: do it here, so
            # that this one-off cost is counted in `setup`, not in the first iteration.
            start = perf_counter()
            self._linearize(state.reference)
            state.stale = False
            self._trust.set(state.reference.values, state.radius, s.trust_weight)
            self._compile(s)
            self._compiled = True
            setup += perf_counter() - start
            state.clock = perf_counter()
        logger.log(
            state.level,
            "SCP start: J = %.6e, max violation %.3e, solver %s, trust region %s r = %.3g",
            state.reference.penalized_cost,
            state.reference.max_violation,
            s.solver,
            s.trust_region,
            state.radius,
        )
        for iteration in range(1, s.max_iter + 1):
            state.iteration = iteration
            candidate = self._solve_subproblem(state)
            if candidate is None:
                break
            step = self._decide(state, candidate)
            record = self._record(state, candidate, step)
            if self._terminate(state, step, record, callback):
                break
        if state.status is None:
            state.status = SCPStatus.ITERATION_LIMIT
            state.why = (
                f"Reached max_iter = {s.max_iter} subproblems without convergence (last trust "
                f"radius {state.radius:.3g}, max violation {state.reference.max_violation:.3g}): "
                "raise `max_iter`, or loosen `step_tol` / `cost_tol`."
            )
        return self._finish(state, setup)

    def _solve_subproblem(self, state: _RunState) -> _Point | None:
        """Linearise at the reference if it moved, solve; the candidate, or None on failure."""
        s, cvx, trust = state.settings, self._cvx, self._trust
        assert cvx is not None and trust is not None
        start = perf_counter()
        if state.stale:
            self._linearize(state.reference)
            state.stale = False
        trust.set(state.reference.values, state.radius, s.trust_weight)
        formulate = perf_counter() - start
        wall = perf_counter()
        try:
            cvx.solve(solver=s.solver, enforce_dpp=True, **s.solver_settings)
        except cp.error.SolverError as exc:
            state.status = SCPStatus.SOLVER_FAILURE
            state.why = (
                f"The convex subproblem of iteration {state.iteration} failed in {s.solver}: "
                f"{exc}. Try another `solver` or loosen its settings."
            )
            return None
        except (TypeError, ValueError, cp.error.ParameterError) as exc:
            raise InvalidInputError(
                f"Expected the subproblem and `solver_settings` to be accepted by cvxpy and "
                f"{s.solver} (every user Parameter set, every setting known), got: {exc}"
            ) from exc
        except Exception as exc:  # a backend's own exception type
            raise SolverError(
                f"The solver {s.solver} raised {type(exc).__name__} at iteration "
                f"{state.iteration}: {exc}"
            ) from exc
        wall = perf_counter() - wall
        compile_time = min(max(cvx.compilation_time or 0.0, 0.0), wall)
        reported = cvx.solver_stats.solve_time
        solve_time = wall - compile_time if reported is None else float(reported)
        solve_time = min(max(solve_time, 0.0), wall - compile_time)
        state.timing = (start, formulate, compile_time, solve_time)
        if cvx.status not in _SOLVED:
            state.status = SCPStatus.SOLVER_FAILURE
            hint = _HINTS.get(cvx.status, "try another `solver` or loosen its settings")
            state.why = (
                f"The convex subproblem of iteration {state.iteration} ended with status "
                f"{cvx.status!r} in {s.solver}: {hint}."
            )
            state.totals = state.totals + SCPTimings(formulate, compile_time, solve_time, 0.0)
            return None
        values = {
            v.name(): np.asarray(v.value, dtype=float).reshape(v.shape).copy()
            for v in self.problem.variables
        }
        return self._evaluate(values, s.penalty)

    def _decide(self, state: _RunState, candidate: _Point) -> _Step:
        """Accept or reject ``candidate``, and say whether the run has converged.

        The predicted decrease is read first: when the convexified problem predicts no
        improvement beyond ``cost_tol`` while the trust region is not what limits the step, the
        reference is stationary for it and the run ends there (the candidate is taken instead
        when it is at least as good), whatever the ratio says: the actual decrease is then at
        the level of the solver's accuracy, and its sign is noise. Only a predicted decrease
        above the tolerance goes to the ratio test.
        """
        s, trust = state.settings, self._trust
        assert trust is not None
        reference = state.reference
        model_cost = self._model_cost(s.penalty)
        predicted = reference.penalized_cost - model_cost
        actual = reference.penalized_cost - candidate.penalized_cost
        tol = s.cost_tol * max(1.0, abs(reference.penalized_cost))
        trust_step = trust.step_norm(candidate.values, reference.values)
        # Only the user's initial point can miss the convex constraints (every candidate meets
        # them to the solver's accuracy): from it the ratio means nothing and the step, which
        # restores them, is taken as it is (the first-step restoration rule).
        restoration = not state.solved_reference and reference.convex_violation > s.feas_tol
        limited = s.trust_region != "soft" and trust_step >= (1.0 - 1e-3) * state.radius
        ratio = math.nan
        converged = False
        if restoration:
            accepted, radius = True, state.radius
        elif predicted <= tol and not limited:
            converged = True
            accepted = actual >= 0.0 and candidate.max_violation <= max(
                reference.max_violation, s.feas_tol
            )
            radius = state.radius
        elif predicted <= tol:  # the trust region, not the model, stops the step: widen it
            accepted = actual >= -tol
            radius = min(state.radius * s.grow, s.max_trust_radius)
        else:
            ratio = actual / predicted
            decision = update_radius(ratio, state.radius, s)
            accepted, radius = decision.accepted, decision.radius
        step = max(
            (
                float(np.max(np.abs(candidate.values[k] - reference.values[k]), initial=0.0))
                for k in candidate.values
            ),
            default=0.0,
        )
        return _Step(
            model_cost=model_cost,
            predicted=predicted,
            actual=actual,
            ratio=ratio,
            accepted=accepted,
            converged=converged,
            restoration=restoration,
            step=step,
            trust_step=trust_step,
            next_radius=radius,
        )

    def _record(self, state: _RunState, candidate: _Point, step: _Step) -> SCPIteration:
        """The iteration's history record, its timings and its log line."""
        start, formulate, compile_time, solve_time = state.timing
        elapsed = perf_counter() - start
        other = max(elapsed - formulate - compile_time - solve_time, 0.0)
        if state.iteration == 1:  # evaluating the initial point belongs to the first iteration
            other += start - state.clock
        timings = SCPTimings(formulate, compile_time, solve_time, other)
        state.totals = state.totals + timings
        assert self._cvx is not None
        record = SCPIteration(
            iteration=state.iteration,
            cost=candidate.cost,
            penalized_cost=candidate.penalized_cost,
            model_cost=step.model_cost,
            predicted_improvement=step.predicted,
            actual_improvement=step.actual,
            ratio=step.ratio,
            accepted=step.accepted,
            step_norm=step.step,
            trust_step=step.trust_step,
            trust_radius=state.radius,
            virtual_control_norm=sum(lin.virtual_norm() for lin in self._linearizations),
            max_violation=candidate.max_violation,
            solver_status=str(self._cvx.status),
            timings=timings,
        )
        state.history.append(record)
        logger.log(
            state.level,
            "SCP %3d: J %.6e  pred %+.3e  act %+.3e  ratio %6.3f  %s  step %.2e  r %.2e  "
            "vc %.2e  viol %.2e",
            state.iteration,
            candidate.penalized_cost,
            step.predicted,
            step.actual,
            step.ratio,
            "acc" if step.accepted else "rej",
            step.step,
            state.radius,
            record.virtual_control_norm,
            candidate.max_violation,
        )
        if step.accepted:
            state.reference, state.solved_reference, state.stale = candidate, True, True
            state.accepted += 1
        return record

    def _terminate(
        self, state: _RunState, step: _Step, record: SCPIteration, callback: Callback | None
    ) -> bool:
        """Whether the run ends after this iteration; sets the status and reason if so."""
        s = state.settings
        why = ""
        if step.converged:
            why = (
                f"the predicted improvement {step.predicted:.3g} fell within cost_tol at "
                f"iteration {state.iteration}"
            )
        elif step.accepted and not step.restoration and step.step <= s.step_tol:
            why = f"the step fell below step_tol = {s.step_tol:.3g} at iteration {state.iteration}"
        elif not step.accepted and state.radius <= s.min_trust_radius:
            why = (
                f"a step was rejected at the minimum trust radius {s.min_trust_radius:.3g} "
                f"at iteration {state.iteration}"
            )
        blocked = self._infeasibility(state, record)
        state.radius = step.next_radius
        if callback is not None and callback(record) is True:
            state.status = SCPStatus.STOPPED_BY_CALLBACK
            state.why = f"The callback asked to stop at iteration {state.iteration}."
            return True
        if why:
            state.status, state.why = self._verdict(state.reference, why, s)
            return True
        if blocked:
            state.status, state.why = SCPStatus.INFEASIBLE, blocked
            return True
        return False

    def _infeasibility(self, state: _RunState, record: SCPIteration) -> str:
        """Early evidence of infeasibility, or "": the virtual controls stay while r shrinks.

        After ``infeasible_patience`` iterations from the first one in which the reference
        violates the true constraints, if the virtual-control norm of the latest subproblem is
        still at least half of what it was then while the trust radius has not grown, the
        convexified problem cannot be made feasible near the iterates: no step of the
        linearisation removes the violation, so the penalty, not the trust region, is what
        stops it.
        """
        s = state.settings
        window = s.infeasible_patience
        if window == 0 or len(state.history) <= window:
            return ""
        if state.reference.max_violation <= s.feas_tol:
            return ""
        recent = state.history[-window - 1 :]
        first, last = recent[0], recent[-1]
        persistent = last.virtual_control_norm >= 0.5 * first.virtual_control_norm > 0
        shrinking = last.trust_radius <= first.trust_radius
        active = all(h.virtual_control_norm > s.feas_tol for h in recent)
        if not (persistent and shrinking and active):
            return ""
        names = ["the convex constraints", *self.problem.nonconvex_names]
        amounts = [state.reference.convex_violation, *state.reference.nonconvex_violation]
        culprit = names[int(np.argmax(amounts))]
        return (
            f"Infeasible (locally): over {window} iterations up to {state.iteration} the virtual "
            f"controls stayed at {last.virtual_control_norm:.3g} (from "
            f"{first.virtual_control_norm:.3g}) while the trust radius did not grow; the true "
            f"constraints stay violated by {state.reference.max_violation:.3g}, worst in "
            f"{culprit}. No nearby point meets them: loosen that limit or move the target."
        )

    def _finish(self, state: _RunState, setup: float) -> SCPResult:
        """The result; ``cost`` is NaN unless the final point was reached and is feasible."""
        s, status, reference = state.settings, state.status, state.reference
        assert status is not None
        self._assign(reference.values)
        logger.log(state.level, "SCP end: %s. %s", status.value, state.why)
        # A failed run whose point is the untouched guess, or infeasible, has no cost to report.
        meaningful = status is SCPStatus.CONVERGED or (
            status in (SCPStatus.ITERATION_LIMIT, SCPStatus.STOPPED_BY_CALLBACK)
            and state.accepted > 0
            and reference.max_violation <= s.feas_tol
        )
        return SCPResult(
            success=status is SCPStatus.CONVERGED,
            status=status,
            reason=state.why,
            values={k: v.copy() for k, v in reference.values.items()},
            cost=reference.cost if meaningful else math.nan,
            penalized_cost=reference.penalized_cost,
            max_violation=reference.max_violation,
            iterations=state.iteration,
            history=state.history,
            timings=state.totals,
            trust_radius=state.radius,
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


@dataclass
class _RunState:
    """What one run carries from iteration to iteration."""

    settings: SCPSettings
    level: int
    radius: float
    clock: float
    reference: _Point = None  # type: ignore[assignment]  # set before the first iteration
    iteration: int = 0
    stale: bool = True
    solved_reference: bool = False
    accepted: int = 0
    status: SCPStatus | None = None
    why: str = ""
    history: list[SCPIteration] = field(default_factory=list)
    totals: SCPTimings = field(default_factory=SCPTimings)
    timing: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class _Step:
    """The acceptance decision about one candidate."""

    model_cost: float
    predicted: float
    actual: float
    ratio: float
    accepted: bool
    converged: bool
    restoration: bool
    step: float
    trust_step: float
    next_radius: float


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

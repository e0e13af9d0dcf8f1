"""The SCvx loop: successive convexification with trust region and exact l1 penalty.

One iteration linearises the nonconvex constraints at the reference ``z_ref``, solves the convex
subproblem, and compares the actual improvement
of the penalised cost

.. math:: J(z) = f(z) + w \\sum_i \\omega_i \\|\\mathrm{viol}_i(g_i(z))\\|_1

with the improvement ``J(z_ref) - L(z_new)`` predicted by its linearised counterpart ``L``. The
ratio decides acceptance and the next trust radius (:func:`~rgocp.sequential.update_radius`).

Rules, in the order the loop applies them (:meth:`SCPSolver._decide`):

1. **First-step restoration.** If the initial point violates the *convex* constraints (a
   guess that is not dynamically consistent, say), the first candidate, which meets them, is
   accepted as it is, without a ratio test: from such a reference the ratio means nothing.
2. **Convergence from the predicted decrease.** If the convexified problem predicts an
   improvement of at most ``cost_tol * max(1, |J|)`` (plus, when the reference and the
   candidate both meet the true constraints within ``feas_tol``, the reference's penalty term:
   residue at the solver's accuracy) while the trust region does not limit the step,
   the reference is stationary for it and the run ends there, before any ratio test, so
   solver noise in the actual improvement cannot cause rejections. A start that is already
   optimal therefore stops at iteration 1. (If the trust region does limit the step, the radius
   grows instead.)
3. **Ratio test.** Otherwise the ratio of actual to predicted improvement decides acceptance
   and the next radius.

The run also ends when an accepted step is shorter than ``step_tol``, when a step is rejected
at the minimum radius, or early as ``infeasible`` when the virtual controls stay positive while
the trust radius does not grow (``infeasible_patience``). The final point is checked against
the TRUE constraints, and only a feasible one is ``converged``. ``SCPResult.setup`` includes
the one-off build and compilation; a failed run reports ``cost = nan``.

The loop is :class:`SCvxLoop`; how the subproblem is held and solved is its subclasses' part:
:class:`~rgocp.sequential.SCPSolver` builds it once in cvxpy (DPP),
:class:`~rgocp.sequential.DirectSCPSolver` takes one assembled directly for a solver.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import InvalidInputError
from .result import SCPIteration, SCPResult, SCPStatus, SCPTimings
from .settings import SCPSettings
from .trust_region import update_radius

__all__ = ["Point", "RunState", "SCvxLoop", "Step", "initial_mapping"]

logger = logging.getLogger("rgocp.sequential")

Values = dict[str, np.ndarray]
Callback = Callable[[SCPIteration], Any]


def initial_mapping(initial: object) -> Mapping[Any, Any]:
    """``initial`` as a mapping of variable values: itself, or an earlier result's values."""
    if isinstance(initial, SCPResult):
        initial = initial.values
    if not isinstance(initial, Mapping):
        raise InvalidInputError(
            "Expected `initial` to be a mapping from variable names to values, or an "
            f"SCPResult, got {type(initial).__name__}."
        )
    return initial


@dataclass(frozen=True)
class Point:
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


def _penalty_residue(reference: Point, candidate: Point, s: SCPSettings) -> float:
    """The reference's penalty term when both points are feasible: residue, not improvement.

    When the reference and the candidate meet the true constraints within ``feas_tol``, the
    reference's penalty term (``w`` times its violations at the solver's accuracy, summed over
    every row) is part of the predicted decrease that no real improvement stands behind; with
    thousands of rows and a large ``w`` it exceeds ``cost_tol``. Discounting it leaves the
    decrease of the cost itself, and the removal of violations beyond that residue, to decide.
    """
    if max(reference.max_violation, candidate.max_violation) > s.feas_tol:
        return 0.0
    return max(reference.penalized_cost - reference.cost, 0.0)


@dataclass
class RunState:
    """What one run carries from iteration to iteration (and from the subproblem to the loop)."""

    settings: SCPSettings
    level: int
    radius: float
    clock: float
    reference: Point = None  # type: ignore[assignment]  # set before the first iteration
    iteration: int = 0
    stale: bool = True
    solved_reference: bool = False
    accepted: int = 0
    status: SCPStatus | None = None
    why: str = ""
    history: list[SCPIteration] = field(default_factory=list)
    totals: SCPTimings = field(default_factory=SCPTimings)
    timing: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    model_cost: float = math.nan
    virtual_norm: float = 0.0
    solver_status: str = ""


@dataclass(frozen=True)
class Step:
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


class SCvxLoop:
    """The SCvx iteration over a convex subproblem that subclasses hold and solve.

    Subclasses give the nonconvex constraints' names (:attr:`nonconvex_names`) and implement the
    hooks :meth:`_start` (evaluate the initial point, one-off setup), :meth:`_solve_subproblem`
    (linearise at the reference when it moved, solve within the trust radius, evaluate the
    candidate, and store the model's numbers in the run state) and :meth:`_trust_step`.
    """

    nonconvex_names: tuple[str, ...] = ()

    def _start(self, state: RunState, values: Values) -> tuple[Point, float]:
        """The initial point evaluated, and the seconds of one-off setup spent here."""
        raise NotImplementedError

    def _solve_subproblem(self, state: RunState) -> Point | None:
        """The candidate of this iteration, or None (status and reason set) on failure.

        Sets ``state.timing`` (start, formulate, compile, solve seconds), ``state.model_cost``
        (the linearised penalised cost ``L`` at the candidate), ``state.virtual_norm`` and
        ``state.solver_status``.
        """
        raise NotImplementedError

    def _trust_step(self, new: Values, old: Values) -> float:
        """The step of the trust-region variables, in the trust region's norm."""
        raise NotImplementedError

    def _assign(self, values: Values) -> None:
        """Leave ``values`` in the subproblem's variables at the end of a run (if it has any)."""

    # One iteration is four named steps: _solve_subproblem (linearise, set the trust region,
    # call the solver), _decide (convergence from the predicted decrease first, then the
    # ratio test), _record (history and log) and _terminate (stop or go on).

    def _run(
        self, s: SCPSettings, values: Values, callback: Callback | None, setup: float
    ) -> SCPResult:
        state = RunState(
            settings=s,
            level=logging.INFO if s.verbose else logging.DEBUG,
            radius=s.trust_radius,
            clock=perf_counter(),
        )
        state.reference, extra = self._start(state, values)
        setup += extra
        if extra:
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

    def _decide(self, state: RunState, candidate: Point) -> Step:
        """Accept or reject ``candidate``, and say whether the run has converged.

        The predicted decrease is read first: when the convexified problem predicts no
        improvement beyond ``cost_tol`` while the trust region is not what limits the step, the
        reference is stationary for it and the run ends there (the candidate is taken instead
        when it is at least as good), whatever the ratio says: the actual decrease is then at
        the level of the solver's accuracy, and its sign is noise. Only a predicted decrease
        above the tolerance goes to the ratio test.
        """
        s = state.settings
        reference = state.reference
        model_cost = state.model_cost
        predicted = reference.penalized_cost - model_cost
        actual = reference.penalized_cost - candidate.penalized_cost
        tol = s.cost_tol * max(1.0, abs(reference.penalized_cost))
        tol += _penalty_residue(reference, candidate, s)
        trust_step = self._trust_step(candidate.values, reference.values)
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
        return Step(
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

    def _record(self, state: RunState, candidate: Point, step: Step) -> SCPIteration:
        """The iteration's history record, its timings and its log line."""
        start, formulate, compile_time, solve_time = state.timing
        elapsed = perf_counter() - start
        other = max(elapsed - formulate - compile_time - solve_time, 0.0)
        if state.iteration == 1:  # evaluating the initial point belongs to the first iteration
            other += start - state.clock
        timings = SCPTimings(formulate, compile_time, solve_time, other)
        state.totals = state.totals + timings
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
            virtual_control_norm=state.virtual_norm,
            max_violation=candidate.max_violation,
            solver_status=state.solver_status,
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
        self, state: RunState, step: Step, record: SCPIteration, callback: Callback | None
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

    def _infeasibility(self, state: RunState, record: SCPIteration) -> str:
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
        names = ["the convex constraints", *self.nonconvex_names]
        amounts = [state.reference.convex_violation, *state.reference.nonconvex_violation]
        culprit = names[int(np.argmax(amounts))]
        return (
            f"Infeasible (locally): over {window} iterations up to {state.iteration} the virtual "
            f"controls stayed at {last.virtual_control_norm:.3g} (from "
            f"{first.virtual_control_norm:.3g}) while the trust radius did not grow; the true "
            f"constraints stay violated by {state.reference.max_violation:.3g}, worst in "
            f"{culprit}. No nearby point meets them: loosen that limit or move the target."
        )

    def _finish(self, state: RunState, setup: float) -> SCPResult:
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

    def _verdict(self, point: Point, why: str, s: SCPSettings) -> tuple[SCPStatus, str]:
        """Converged or converged-infeasible, by the true constraints at ``point``."""
        worst = point.max_violation
        if worst <= s.feas_tol:
            return SCPStatus.CONVERGED, (
                f"Converged: {why}; the true constraints hold within feas_tol = {s.feas_tol:.3g} "
                f"(max violation {worst:.3g})."
            )
        names = ["the convex constraints", *self.nonconvex_names]
        amounts = [point.convex_violation, *point.nonconvex_violation]
        culprit = names[int(np.argmax(amounts))]
        return SCPStatus.CONVERGED_INFEASIBLE, (
            f"Stalled without a feasible point: {why}, but the true constraints are violated by "
            f"{worst:.3g} (> feas_tol = {s.feas_tol:.3g}), worst in {culprit}. The problem may be "
            f"infeasible, or the penalty weight {s.penalty:.3g} too small for the l1 penalty to "
            "be exact: raise `penalty`, or start from another initial guess."
        )

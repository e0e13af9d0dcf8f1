"""SCvx on a subproblem built once in cvxpy (DPP): :class:`SCPSolver` and :func:`solve_scp`.

The convex part is the user's cvxpy problem; each nonconvex constraint is held as a
:class:`~rgocp.sequential.Linearization` with a virtual control, the trust region as
:class:`~rgocp.sequential.TrustRegion`, both in Parameters, so that every iteration only changes
Parameter values and cvxpy compiles once. The iteration itself (restoration, convergence from
the predicted decrease, ratio test, early infeasibility) is
:class:`~rgocp.sequential.loop.SCvxLoop`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from time import perf_counter
from typing import Any

import cvxpy as cp
import numpy as np

from ..checks import as_finite_array
from ..errors import InvalidInputError, SolverError
from .linearization import Linearization
from .loop import Callback, Point, RunState, SCvxLoop, Values, initial_mapping
from .problem import SCPProblem
from .result import SCPResult, SCPStatus, SCPTimings
from .settings import SCPSettings
from .trust_region import TrustRegion

__all__ = ["SCPSolver", "solve_scp"]

logger = logging.getLogger("rgocp.sequential")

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


class SCPSolver(SCvxLoop):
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
        # ``fun`` at the initial point, evaluated for the sizes when building: the first run's
        # evaluation of that point takes it instead of calling ``fun`` again.
        self._at_build: tuple[Values, list[object]] | None = None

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
        initial = initial_mapping(initial)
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
        computed = [g.fun(reference) for g in problem.nonconvex]
        sizes = [np.asarray(g, dtype=float).size for g in computed]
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
        self._at_build = (reference, computed)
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

    def _evaluate(
        self, values: Values, weight: float, computed: list[object] | None = None
    ) -> Point:
        """True cost and violations at ``values``; the variables must hold ``values``.

        ``computed`` holds each ``fun``'s value at ``values`` when it is already known.
        """
        problem = self.problem
        computed = computed or [None] * len(self._linearizations)
        g = [
            lin.evaluate(values, known)
            for lin, known in zip(self._linearizations, computed, strict=True)
        ]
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
        return Point(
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

    def _linearize(self, reference: Point) -> None:
        if self.problem.update is not None:
            self.problem.update(reference.values)
        for lin, g in zip(self._linearizations, reference.g, strict=True):
            lin.set(reference.values, g)

    # -- the loop -----------------------------------------------------------------------------
    #
    # One iteration is four named steps: _solve_subproblem (linearise, set the trust region,
    # call the solver), _decide (convergence from the predicted decrease first, then the
    # ratio test), _record (history and log) and _terminate (stop or go on).

    @property
    def nonconvex_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(self.problem.nonconvex_names)

    def _start(self, state: RunState, values: Values) -> tuple[Point, float]:
        assert self._trust is not None and self._penalty is not None
        s = state.settings
        self._penalty.value = s.penalty
        self._assign(values)
        at_build, self._at_build = self._at_build, None
        known = at_build[1] if at_build is not None and at_build[0] is values else None
        reference = self._evaluate(values, s.penalty, known)
        if self._compiled:
            return reference, 0.0
        # cvxpy canonicalises the parametrised program on its first solve: do it here, so
        # that this one-off cost is counted in `setup`, not in the first iteration.
        start = perf_counter()
        self._linearize(reference)
        state.stale = False
        self._trust.set(reference.values, state.radius, s.trust_weight)
        self._compile(s)
        self._compiled = True
        return reference, perf_counter() - start

    def _trust_step(self, new: Values, old: Values) -> float:
        assert self._trust is not None
        return self._trust.step_norm(new, old)

    def _solve_subproblem(self, state: RunState) -> Point | None:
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
        state.model_cost = self._model_cost(s.penalty)
        state.virtual_norm = sum(lin.virtual_norm() for lin in self._linearizations)
        state.solver_status = str(cvx.status)
        return self._evaluate(values, s.penalty)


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

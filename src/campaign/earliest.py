"""The earliest guaranteed interception time on a scenario's time grid.

With the step ``dt`` of the scenario fixed, the final time is ``T_f = N dt`` and the question is
the smallest ``N`` whose RG-OCP is feasible (status ``"solved"``: a certified control set for
linear dynamics). Feasibility need not be monotone in ``N``: the tumbling target can move the
grasp point away again, and a longer horizon also lets the target's uncertainty spread. So:

1. **Coarse scan.** Every ``stride``-th horizon ``N = stride, 2 stride, ...`` up to ``N_max``
   (``N_max`` itself included), all of them, so that a feasible horizon followed by an
   infeasible one is seen: the search then reports ``monotone = False``.
2. **Refinement.** Between the last infeasible coarse horizon ``lo`` before the first feasible
   one ``hi`` (``lo = 0`` when there is none), bisection keeps ``lo`` infeasible and ``hi``
   feasible until ``hi = lo + 1``. The answer ``hi`` is feasible and ``hi - 1`` was solved and is
   infeasible (or is 0): its reason says which limit blocks just below the answer.
3. **What is guaranteed.** The answer is a feasible grid time whose predecessor is infeasible,
   and no coarse horizon before it is feasible. If feasibility is monotone in ``N`` it is the
   earliest feasible grid time. If not, a window of feasible horizons shorter than ``stride``
   lying before ``lo`` would be missed, and inside ``(lo, hi]`` bisection finds a transition,
   not necessarily the first one: every horizon that was solved is in ``evaluations`` and the
   flag ``monotone`` says whether they contradict monotonicity. ``stride = 1`` scans every grid
   time and removes both caveats.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

from ..checks import as_positive_float, as_positive_int
from ..errors import InvalidInputError

__all__ = ["COARSE", "EarliestResult", "Evaluation", "find_earliest", "solve_horizon"]

#: Coarse scan points by default (the stride is ``ceil(N_max / COARSE)``).
COARSE = 10


@dataclass(frozen=True)
class Evaluation:
    """One solved horizon: ``N`` steps, final time ``T_f`` s, its status, reason and times (ms):
    ``reach_ms`` to build the tube and the problem, ``ocp_ms`` the wall time of the solve."""

    N: int
    T_f: float
    status: str
    reason: str
    reach_ms: float
    ocp_ms: float

    @property
    def feasible(self) -> bool:
        return self.status == "solved"


@dataclass(frozen=True)
class EarliestResult:
    """The answer of :func:`find_earliest`.

    Attributes
    ----------
    found : bool
        Whether some horizon up to ``N_max`` is feasible.
    N, T_f : int, float
        The answer (steps, s); when nothing is feasible, ``N_max`` and its time.
    dt : float
        The grid step, s.
    N_max : int
        The last horizon searched.
    stride : int
        The coarse scan's step, in grid steps.
    scenario : dict
        The resolved scenario at ``N`` (what ``result.json`` records).
    tube, problem, result
        Target tube, RG-OCP and its result at ``N``.
    reach_ms : float
        Time to build the tube and the problem at ``N``, ms.
    reason_below : str
        Why ``N - 1`` is infeasible (its reason), or why there is nothing below.
    monotone : bool
        False when a solved horizon is infeasible after a feasible one.
    evaluations : tuple of Evaluation
        Every horizon solved, sorted by ``N``.
    """

    found: bool
    N: int
    T_f: float
    dt: float
    N_max: int
    stride: int
    scenario: dict[str, Any]
    tube: Any
    problem: Any
    result: Any
    reach_ms: float
    reason_below: str
    monotone: bool
    evaluations: tuple[Evaluation, ...] = field(default_factory=tuple)

    def pattern(self) -> str:
        """The solved horizons as ``N:+`` (feasible) or ``N:-``, in order."""
        return " ".join(f"{e.N}:{'+' if e.feasible else '-'}" for e in self.evaluations)


def solve_horizon(scenario: Mapping[str, Any], N: int) -> tuple[Evaluation, Any, Any, Any]:
    """Build and solve the scenario with horizon ``N``; return its evaluation and objects.

    A horizon whose scenario the library rejects (``InvalidInputError``) is an evaluation with
    status ``"invalid_input"`` and the message as reason, not an exception.
    """
    from ..ocp import solve
    from ..scenario import build

    s = copy.deepcopy(dict(scenario))
    s["chaser"] = dict(s["chaser"], N=int(N))
    T_f = N * float(s["chaser"]["dt"])
    start = perf_counter()
    try:
        tube, problem = build(s)
    except InvalidInputError as exc:
        return Evaluation(N, T_f, "invalid_input", str(exc), 0.0, 0.0), None, None, None
    reach_ms = 1e3 * (perf_counter() - start)
    start = perf_counter()
    name = s["solver"]["solver"]
    result = solve(problem, s["solver"]["method"], None if name == "auto" else name)
    ocp_ms = 1e3 * (perf_counter() - start)  # the whole call: an infeasible one's diagnosis too
    evaluation = Evaluation(N, T_f, result.status, result.reason, reach_ms, ocp_ms)
    return evaluation, tube, problem, result


def find_earliest(
    scenario: Mapping[str, Any],
    *,
    t_max: float | None = None,
    stride: int | None = None,
    on_evaluation: Callable[[Evaluation], None] | None = None,
) -> EarliestResult:
    """The earliest feasible final time on the scenario's ``dt`` grid (module docstring).

    Parameters
    ----------
    scenario : dict
        A resolved scenario (:func:`rgocp.scenario.load`); its ``chaser.N`` is ignored.
    t_max : float, optional
        The last final time searched, s (default: twice the scenario's ``N dt``). Rounded down
        to the grid.
    stride : int, optional
        Coarse scan step in grid steps (default ``ceil(N_max / COARSE)``; 1 scans every time).
    on_evaluation : callable, optional
        Called with each :class:`Evaluation` as it is solved (progress).

    Returns
    -------
    EarliestResult
    """
    dt = as_positive_float(scenario["chaser"]["dt"], "chaser.dt")
    if t_max is None:
        t_max = 2 * as_positive_int(scenario["chaser"]["N"], "chaser.N") * dt
    t_max = as_positive_float(t_max, "t_max")
    N_max = math.floor(t_max / dt + 1e-9)
    if N_max < 1:
        raise InvalidInputError(
            f"Expected `t_max` to be at least one step `chaser.dt` = {dt:g} s, got {t_max:g} s."
        )
    if stride is None:
        stride = max(1, math.ceil(N_max / COARSE))
    stride = as_positive_int(stride, "stride")

    solved: dict[int, Evaluation] = {}
    best: dict[int, tuple[Any, Any, Any]] = {}

    def run(N: int) -> bool:
        evaluation, tube, problem, result = solve_horizon(scenario, N)
        solved[N] = evaluation
        if evaluation.feasible or N == N_max:
            best[N] = (tube, problem, result)
        if on_evaluation is not None:
            on_evaluation(evaluation)
        return evaluation.feasible

    coarse = sorted(set(range(stride, N_max + 1, stride)) | {N_max})
    for N in coarse:
        run(N)
    feasible = [N for N in coarse if solved[N].feasible]
    if feasible:
        hi = feasible[0]
        lo = max((N for N in coarse if N < hi), default=0)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if run(mid):
                hi = mid
            else:
                lo = mid
        answer = hi
    else:
        answer = N_max
    found = bool(feasible)
    tube, problem, result = best[answer]
    order = sorted(solved)
    seen_feasible = False
    monotone = True
    for N in order:
        if solved[N].feasible:
            seen_feasible = True
        elif seen_feasible:
            monotone = False
    if not found:
        below = f"no horizon up to T_f = {N_max * dt:g} s is feasible"
    elif answer == 1:
        below = "T_f = dt is the first time of the grid"
    else:
        below = solved[answer - 1].reason
    final = copy.deepcopy(dict(scenario))
    final["chaser"] = dict(final["chaser"], N=answer)
    return EarliestResult(
        found=found,
        N=answer,
        T_f=answer * dt,
        dt=dt,
        N_max=N_max,
        stride=stride,
        scenario=final,
        tube=tube,
        problem=problem,
        result=result,
        reach_ms=solved[answer].reach_ms,
        reason_below=below,
        monotone=monotone,
        evaluations=tuple(solved[N] for N in order),
    )

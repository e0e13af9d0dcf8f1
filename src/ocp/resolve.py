"""The convex programs built once: one re-solve call, one constructor, one way to a result.

A solver object (the cvxpy program, the sparse QP, the conic program, the IPOPT baseline) is
built for a problem's structure and re-solved with new values: the target set, the target's
nominal endpoint, the initial state. :class:`Program`, the base of every family of
:mod:`~rgocp.ocp.registry`, checks the problem, the backend and its options once, validates the
values of each solve (:meth:`~rgocp.ocp.RGOCP.checked_update`; they persist to the next one)
and hands each answer to the certification gate (:func:`~rgocp.ocp.assemble.assemble`).

``containment="auto"`` (the default) is posed as facets; a solve whose facet program was
infeasible without a proof for the RG-OCP (:attr:`Program.restricted`) is solved again in the
exact form (:attr:`Program.exact_form`, which :func:`~rgocp.ocp.solve.make_solver` sets), whose
answer is returned only if certified (:func:`exact_instead`; the SCP's twin is
:meth:`~rgocp.ocp.scp.SCPRGOCP.solve`). Why only then:

1. The facet rows are inner to the reach (:mod:`~rgocp.ocp.containment`), the exact rows the
   reach's own: nothing else differs, so only a restricted program's answer can gain.
2. A proved infeasibility (the RG-OCP's necessary conditions, which hold for every containment
   form) is never re-solved, nor is a feasible solve: a re-plan pays nothing for ``"auto"``.
3. The exact answer passes the same gate; uncertified, the facet answer stands, its reason
   saying what the exact form gave. The times count both attempts.
4. An explicit ``containment="facets"`` never switches: it is what was asked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from time import perf_counter
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..errors import InvalidInputError, SolverNotAvailableError
from ..status import Status
from .assemble import WITH_POINT, RawAnswer, assemble
from .problem import RGOCP
from .registry import BACKENDS, check_options, get_backend
from .result import RGOCPResult, normalise_rows, timings

__all__ = ["PROVED", "Answer", "Program", "Relaxed", "exact_instead", "relax", "with_values"]


class Answer(NamedTuple):
    """The raw point a backend returned (before any clipping or normalisation).

    ``mu`` is the sampled containment's ``R Lambda``; None for the exact and facet forms.
    """

    u: np.ndarray
    x: np.ndarray
    R: float
    mu: np.ndarray | None


def with_values(problem: RGOCP, target: Any, nominal_endpoint: Any, x0: Any) -> RGOCP:
    """``problem`` with the checked values of a re-solve (None keeps the problem's own)."""
    changes = {"target": target, "nominal_endpoint": nominal_endpoint, "x0": x0}
    changes = {k: v for k, v in changes.items() if v is not None}
    return problem.replace(**changes) if changes else problem


#: How rgocp tells each status of a solve, before the solver's own words in parentheses.
_TOLD = {
    Status.OPTIMAL: "optimal",
    Status.OPTIMAL_INACCURATE: "the solver stopped at reduced accuracy",
    Status.INFEASIBLE: "the solver reports the problem infeasible",
    Status.USER_LIMIT: "the solver stopped at its iteration or time limit",
    Status.SOLVER_ERROR: "the solver failed",
}


class Program:
    """A convex RG-OCP built once for one backend of one family of the registry.

    Parameters
    ----------
    problem : RGOCP
        One that the family takes (:meth:`~rgocp.ocp.registry.Family.supports`; its dynamics
        are not asked about when ``model`` is given).
    solver : str, optional
        A backend of the family (``"qp:piqp"``), its bare solver name (``"piqp"``), or a bare
        cvxpy name (``"CLARABEL"``); the family's default (:attr:`default`) otherwise.
    model : (A, B, c), optional
        A discrete affine model ``x_{k+1} = A_k x_k + B_k u_k + c_k`` with shapes (N, n, n),
        (N, n, m), (N, n) (``c`` may be None) to pose the program on instead of the exact
        discretisation of linear dynamics: the nonlinear SCP's start, the dynamics linearised
        about a nominal.
    **settings
        Solver options over the backend's defaults, checked once by
        :func:`~rgocp.ocp.registry.check_options`, and the family's own (:attr:`own_options`).

    Attributes
    ----------
    backend : Backend
    settings : dict
        The solver's options in force.
    target, endpoint, x0
        The target set, nominal endpoint (m) and initial state in force (the problem's until a
        solve is given others).
    build_ms : float
        Time to build the program, ms.
    diagnose : bool
        Explain an infeasible answer by the limits that would make it feasible (a cvxpy solve
        per limit, about 100 ms); a caller with a deadline sets it False on its instance and
        gets the solver's own words.
    answer : Answer or None
        The raw point of the last solve as the solver returned it, for
        :func:`~rgocp.ocp.residuals.residuals`; None after a solve that found no point (never
        a point of an earlier solve); after a switch of ``containment="auto"``, the exact
        program's.
    solver_ms : float
        The solver's own setup and solve time in the last solve, ms; NaN when unknown.
    solver_iterations : int or None
        The solver's iterations in the last solve, when it reports them.
    restricted : bool
        Whether the last solve's program was infeasible and the RG-OCP's necessary conditions
        were not proved so (:meth:`_finish`, steps 3 and 4): its restrictions, the facet or
        sampled containment among them, may be what keeps it from a certificate.
    exact_form : callable or None
        For ``containment="auto"``: what builds the program of a problem in the exact form, solved
        where :attr:`restricted` left the answer uncertified (module docstring); set by
        :func:`~rgocp.ocp.solve.with_exact_form`. None (a class built directly): no switch.
    """

    #: The family's name in the registry, and the backend taken when none is named.
    family: ClassVar[str]
    default: ClassVar[str]
    #: ``method`` of the results.
    method: ClassVar[str] = "convex"
    #: Names of the family's own options (not the solver's), passed to ``_build``.
    own_options: ClassVar[tuple[str, ...]] = ()
    #: The cvxpy solver of the infeasibility diagnosis (:func:`~rgocp.ocp.rows.diagnose`).
    diagnosis_solver = "CLARABEL"
    diagnose: bool = True
    restricted: bool = False
    exact_form: Callable[[RGOCP], Program] | None = None
    #: Whether a result carries its ``rollouts`` (M, N+1, n); False leaves them empty (0, N+1,
    #: n): the online loop's re-plans, which never read them (a fresh array of 256 x 31 x 6
    #: per solve costs half a millisecond of page faults). The certificate does not use them.
    keep_rollouts: bool = True

    def __init__(
        self,
        problem: RGOCP,
        solver: str | None = None,
        *,
        model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
        **settings: Any,
    ) -> None:
        start = perf_counter()
        solver = solver or self.default
        if not isinstance(solver, str):
            raise InvalidInputError(f"Expected `solver` to be a solver name (str), got {solver!r}.")
        own_name = f"{self.family}:{solver.strip().lower()}"  # a bare name of this family's
        self.backend = get_backend(own_name if own_name in BACKENDS else solver)
        if self.backend.family != self.family:
            raise InvalidInputError(
                f"Expected `solver` to be a {self.family} backend for {type(self).__name__}, got "
                f"{solver!r}: use rgocp.ocp.make_solver (or solve) for the other families."
            )
        self.backend.formulation.require(
            problem, affine_model=model is not None, backend=self.backend.name
        )
        own = {k: settings.pop(k) for k in self.own_options if k in settings}
        self.problem = problem
        self.target, self.endpoint, self.x0 = problem.target, problem.nominal_endpoint, problem.x0
        self.settings = check_options(self.backend, settings)
        self.answer: Answer | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None
        self._solves = 0
        self._build(model, **own)
        self._build_s = perf_counter() - start
        self.build_ms = 1e3 * self._build_s

    def solve(
        self,
        target: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
        *,
        target_vertices: object = None,
    ) -> RGOCPResult:
        """Solve, optionally with a moved target or another initial state, without a rebuild.

        ``target`` (or its alias ``target_vertices``), ``nominal_endpoint`` and ``x0`` are as
        :class:`~rgocp.ocp.RGOCP`'s (None: the values in force). Never raises for an infeasible
        or failed solve: see the result's ``status`` and ``reason``.
        """
        new_target, endpoint, state = self.problem.checked_update(
            target if target is not None else target_vertices, nominal_endpoint, x0
        )
        return self._solve(new_target, endpoint, state)

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:  # pragma: no cover - every family implements it
        """The family's solve, with validated values (None where unchanged)."""
        raise NotImplementedError

    def _build(self, model: tuple | None, **own: Any) -> None:  # pragma: no cover
        """Pose the program; sets ``model`` and ``certifier``."""
        raise NotImplementedError

    def _build_time(self) -> float:
        """The build time to report with this solve, s: the program's on its first solve."""
        self._solves += 1
        return self._build_s if self._solves == 1 else 0.0

    def _finish(
        self,
        status: Status,
        words: str,
        timings_ms: Any = None,
        *,
        clock: tuple[float, float, float | None] | None = None,
        iterations: int = 1,
    ) -> RGOCPResult:
        """The result of this solve through the gate: the solver's ``words`` (if any) told in
        rgocp's, an infeasible problem diagnosed (:attr:`diagnose`), :attr:`answer` re-checked.

        Every convex backend (cvxpy, the sparse QPs, Clarabel direct, the online loop's
        condensed QP) ends here, so here alone a report of infeasibility becomes the claim
        ``Status.INFEASIBLE``, "no control set meets every limit". Why that claim is true:

        1. The solver's proof (a Farkas certificate) is of *its* program, and that program is a
           restriction of the RG-OCP wherever a row is stricter than the RG-OCP's conditions
           (:mod:`~rgocp.ocp.necessary` lists them: the certificate margin on every row, the
           facet or sampled containment inner to the reach, constant-offset containment for
           per-step offsets, the crude obstacle rows between samples, the prior allowance of
           the state rows between samples). Its infeasibility alone proves nothing.
        2. So the relaxation is posed (:meth:`_relax`):
           :class:`~rgocp.ocp.necessary.NecessaryProgram`, the RG-OCP's necessary conditions
           only (controls, nominal endpoint, state limits and obstacles at fixed times with the
           set's exact spread, every hull vertex an endpoint of the offsets that really reach
           it, the pad's support; no margin, no allowance). Every answer of the RG-OCP meets
           them, so if the relaxation is proved infeasible by the solver's own "infeasible"
           (an inaccurate one is never a proof), the RG-OCP is infeasible, and only then is
           ``INFEASIBLE`` given, with the diagnosis of which limit and by how much.
        3. The relaxation solved: its answer goes through the exact re-check like any other,
           certified if it passes; if not, ``inaccurate`` with the re-check's worst row, the
           reason saying which of the program's rows were infeasible and what to try.
        4. The relaxation neither solved nor infeasible (or no linear model to pose it on, as
           for the IPOPT baseline's drag chaser): ``solver_error``, with a reason that says the
           program's rows are infeasible and the RG-OCP's are not proven so.

        A solver's inaccurate report of infeasibility never reaches here as ``INFEASIBLE``:
        every backend's table maps it to ``solver_error`` with the solver's word.
        """
        message = _TOLD[status] + (f" ({words})" if words else "")
        relaxed = ""  # what the relaxation's answer says of the program's rows, when it is one
        self.restricted = status is Status.INFEASIBLE
        if self.restricted:
            status, message, relaxed = self._relax(message)
            self.restricted = status is not Status.INFEASIBLE
        if status is Status.INFEASIBLE and self.diagnose:
            from .rows import diagnose  # cvxpy, for the infeasible case only

            solved = with_values(self.problem, self.target, self.endpoint, self.x0)
            why = diagnose(solved, self.diagnosis_solver, model=self.model)
            message = f"{why} ({message})"
        point = self.answer
        Lambda = None
        if point is not None and point.mu is not None:
            Lambda = normalise_rows(point.mu[: len(self.target.outer_vertices)])
        raw = RawAnswer(
            status,
            message,
            None if point is None else point.u,
            float("nan") if point is None else point.R,
            Lambda,
            method=self.method,
            backend=self.backend.name,
            iterations=iterations,
            timings_ms={} if timings_ms is None else timings_ms,
            clock=clock,
        )
        in_force = {"target": self.target, "endpoint": self.endpoint, "x0": self.x0}
        result = assemble(raw, self.certifier, **in_force, with_rollouts=self.keep_rollouts)
        if relaxed and not result.certified and result.status is not Status.OPTIMAL:
            result = dataclasses.replace(result, reason=f"{relaxed}; {result.reason}")
        if self.restricted and self.problem.auto_containment and self.exact_form is not None:
            if not result.certified:  # module docstring, steps 1 to 4
                result = exact_instead(result, self._solve_exact)
        return result

    def _solve_exact(self) -> RGOCPResult:
        """The exact form's solve with the values in force, the diagnosis and rollouts as this
        program's; built anew each time (a restricted solve already paid the relaxation)."""
        solved = with_values(self.problem, self.target, self.endpoint, self.x0)
        exact = self.exact_form(solved.replace(containment="exact"))
        exact.diagnose, exact.keep_rollouts = self.diagnose, self.keep_rollouts
        result = exact.solve()
        self.answer = exact.answer
        return result

    def _relax(self, message: str) -> tuple[Status, str, str]:
        """Steps 1 to 4 of :meth:`_finish` for a solver's report of infeasibility ``message``:
        the status to give, its message, and, when :attr:`answer` is now the relaxation's, the
        words that say so (else "").

        The relaxation is a :class:`~rgocp.ocp.necessary.NecessaryProgram` on this program's
        model: a bare cvxpy program with no finish of its own, so never relaxed again.
        """
        from .control_set import OffsetResponse

        solved = with_values(self.problem, self.target, self.endpoint, self.x0)
        response = getattr(self.certifier, "response", None)
        if response is None and self.model is not None:
            response = OffsetResponse(*self.model[:2], solved.offsets, solved.offset_start)
        restricted = f"{_restrictions(solved, response)} ({message})"
        if response is None:  # no linear model (the IPOPT baseline's drag chaser)
            why = "no linear model to pose the RG-OCP's necessary conditions on"
            return Status.SOLVER_ERROR, f"{restricted}, not proven for the RG-OCP: {why}", ""
        relaxed = relax(solved, self.model, response, self.diagnosis_solver)
        status, words, point = relaxed.status, relaxed.words, relaxed.point
        hint = _hint(solved, response)
        if relaxed.program_rows:  # the program's rows less the allowance: a certifiable answer?
            self.answer = Answer(*point)
            why = (
                f"{restricted}; the RG-OCP's necessary conditions are not, nor the "
                "program's rows without the allowance: this answer solves those"
            )
            return status, why, why
        if status is Status.INFEASIBLE:
            return Status.INFEASIBLE, f"{message}; {PROVED}", ""
        if point is not None:
            self.answer = Answer(*point)
            why = f"{restricted}; the RG-OCP's necessary conditions are not{hint}"
            return status, f"{why}; this answer solves them", why
        why = (
            f"{restricted}, which does not prove the RG-OCP infeasible, and its necessary "
            f"conditions did not solve (cvxpy: {words or status.value}){hint}"
        )
        return Status.SOLVER_ERROR, why, ""


def exact_instead(first: RGOCPResult, attempt: Callable[[], RGOCPResult]) -> RGOCPResult:
    """For ``containment="auto"``: the exact form's answer ``attempt()`` if the gate certified
    it, else the facet form's ``first`` (module docstring, step 3), the reason saying which and
    why; ``total`` is the first's plus the wall time of ``attempt``, ``build`` both builds. An
    exact form that cannot be posed (no installed backend takes it) is said so."""
    start, second = perf_counter(), None
    try:
        second = attempt()
    except (InvalidInputError, SolverNotAvailableError) as exc:
        tried = f"containment='auto' could not pose the exact form: {exc}"
    ran = [first] if second is None else [first, second]
    built = sum(r.timings_ms.get("build", 0.0) for r in ran)
    total = first.timings_ms.get("total", 0.0) + 1e3 * (perf_counter() - start)
    spent_ms = timings(1e-3 * built, 1e-3 * (total - built))
    if second is not None and second.certified:
        via = "" if second.backend == first.backend else f" with {second.backend}"
        why = f"the facet form's answer was {first.status}, not certified: {first.reason}"
        reason = f"{second.reason}; containment='auto' switched to 'exact'{via} ({why})"
        return dataclasses.replace(second, reason=reason, timings_ms=spent_ms)
    if second is not None:
        tried = f"containment='auto' tried the exact form too: {second.status}, {second.reason}"
    return dataclasses.replace(first, reason=f"{first.reason}; {tried}", timings_ms=spent_ms)


#: What the proof behind ``Status.INFEASIBLE`` says (:func:`relax` found the relaxation infeasible).
PROVED = (
    "the RG-OCP's necessary conditions (no certificate margin, the containment of the offsets' "
    "true reach, limits and obstacles at fixed times) are not met: its relaxation without the "
    "prior allowance between samples is infeasible too"
)


class Relaxed(NamedTuple):
    """What :func:`relax` found.

    ``status`` is ``INFEASIBLE`` only when cvxpy's solver proved a stage of the RG-OCP's
    necessary conditions infeasible (the proof of the claim); ``point`` ``(u, x, R, mu)`` is
    the answer of the stage that solved (None without one), ``words`` the solver's words of
    the stage that decided, and ``program_rows`` whether ``point`` solves the program's own rows
    less the allowance (stage b), not only the necessary conditions.
    """

    status: Status
    words: str
    point: tuple | None
    program_rows: bool


def relax(
    problem: RGOCP, model: Any, response: Any, solver: str, program_rows: bool = True
) -> Relaxed:
    """The RG-OCP's necessary conditions on the linear ``model`` (A, B, c) and ``response``,
    stages a to c of :mod:`~rgocp.ocp.necessary` (b only with ``program_rows``): the one proof
    behind ``Status.INFEASIBLE``, for every convex program (:meth:`Program._finish`) and for the
    linear SCP's stall (:meth:`~rgocp.ocp.scp.SCPRGOCP.solve`).

    ``problem`` carries the values in force; ``solver`` is a cvxpy solver name. Stage c (every
    hull vertex with per-step offsets of its own) is posed only when stage a solves and stage b
    (when asked) does not.
    """
    from .necessary import NecessaryProgram  # cvxpy, for the infeasible case only

    relaxation = NecessaryProgram(problem, model, response)
    status, words, _ = relaxation.run(solver, {})
    point = relaxation.point() if status in WITH_POINT else None
    if point is None:
        return Relaxed(status, words, None, False)
    if program_rows:
        relaxation.with_program_rows()
        stricter, stricter_words, _ = relaxation.run(solver, {})
        better = relaxation.point() if stricter in WITH_POINT else None
        if better is not None:
            return Relaxed(stricter, stricter_words, better, True)
    if relaxation.with_vertex_offsets():  # the per-step vertices' own offsets decide
        decided, decided_words, _ = relaxation.run(solver, {})
        if decided is Status.INFEASIBLE or decided in WITH_POINT:
            point = relaxation.point() if decided in WITH_POINT else None
            return Relaxed(decided, decided_words, point, False)
    return Relaxed(status, words, point, False)


def _restrictions(problem: RGOCP, response: Any) -> str:
    """Which rows of the program restrict ``problem``'s RG-OCP, in words, "... are infeasible"."""
    from .limits import carries_allowance

    rows = []
    if response is not None and carries_allowance(problem, response):
        rows.append(_TIGHTENED)
    if problem.containment != "exact":
        form = {"facets": "facet"}.get(problem.containment, problem.containment)
        rows.append(f"its {form} containment (inner to the reach)")
    if problem.offsets == "per_step":
        rows.append("its constant-offset containment (per-step offsets may reach more)")
    if problem.obstacles:
        rows.append("its obstacle rows between samples")
    rows.append("every row tightened by the certificate margin")
    first = rows[0] if rows[0] == _TIGHTENED else f"the program's rows ({rows[0]}"
    rest = rows[1:]
    if rows[0] == _TIGHTENED:
        return first + (f" (with {', '.join(rest)})" if rest else "") + ", are infeasible"
    return first + "".join(f", {r}" for r in rest) + ") are infeasible"


def _hint(problem: RGOCP, response: Any) -> str:
    """What might let the program itself solve, in words."""
    from .limits import carries_allowance

    tries = []
    if problem.containment != "exact":
        tries.append("containment='exact'")
    if problem.obstacles:
        tries.append("method='scp' (the paper's RTC ellipsoids)")
    if carries_allowance(problem, response):
        tries.append("a smaller `u_max` or a `state_bound` (to shrink the prior allowance)")
    if not tries:  # per-step offsets, or only the margin: nothing in the program's options
        return " (the certified rows hold constant offsets: a smaller target, a longer horizon)"
    return ": try " + ", or ".join(tries)


#: How a result from the relaxation of :meth:`Program._finish` says where it comes from.
_TIGHTENED = "the program's rows between samples, tightened by the prior allowance"

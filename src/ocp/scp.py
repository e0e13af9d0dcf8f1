r"""The RG-OCP by sequential convex programming (the design card's method).

Each SCvx iteration (:mod:`rgocp.sequential`) linearises what is nonconvex around the current
iterate, solves the convex subproblem with a trust region, and accepts or rejects the step on
the ratio of actual to predicted improvement. What the subproblem holds is a *formulation*
(:class:`Formulation`; each module's docstring says what it poses): the linear one in cvxpy
(:mod:`~rgocp.ocp.scp_linear`), the certified (Brouwer, :mod:`~rgocp.ocp.scp_certified`) and
the sampled (:mod:`~rgocp.ocp.scp_sampled`, never certified) ones assembled directly for
Clarabel (:mod:`~rgocp.ocp.scp_direct`: their subproblems change in every coefficient per
iteration, which is where cvxpy's compilation costs most). Every answer
passes the gate of :mod:`~rgocp.ocp.assemble`.

``infeasible`` ("no control set meets every limit", :class:`~rgocp.status.Status`) is a claim,
made only when proved, as for the convex backends (:meth:`~rgocp.ocp.resolve.Program._finish`):

1. Linear dynamics, an infeasible start: the start is the convex program
   (:mod:`~rgocp.ocp.scp_linear`), whose ``infeasible`` its own gate gave only with the RG-OCP's
   necessary conditions proved infeasible (without obstacles if the crude rows blocked: fewer
   limits, so the proof holds with them). The claim stands, at once.
2. Linear dynamics, a stall (SCvx's ``converged_infeasible``, or its early "infeasible
   (locally)": both say only that this run found no feasible point near its iterates): the same
   necessary conditions are posed (:func:`~rgocp.ocp.resolve.relax`, the code the convex
   programs use). Proved infeasible: ``infeasible``, with the slack diagnosis of
   :func:`~rgocp.ocp.rows.diagnose`. Not proved: ``converged_infeasible``, the reason saying it
   is a local verdict.
3. Nonlinear dynamics: the start's program is posed on the dynamics linearised about zero
   controls, so its infeasibility proves nothing of the true dynamics (quadratic drag brakes
   harder than its tangent, so a target too near for the linearisation can be reachable). The
   SCvx loop runs from zero controls instead; a run that finds no feasible point ends
   ``converged_infeasible`` (or as the loop ended), its reason saying it is a local verdict,
   with the linearisation's diagnosis. No claim is made: rgocp poses no relaxation that every
   true rollout meets for nonlinear dynamics. (One from the second-order bound of
   :func:`known_bound`, ``|D^2 x_N[h, h]| <= K_N`` for unit offsets, would widen the
   linearisation's endpoint by Taylor's remainder ``K_N |u - u_ref|^2 / 2`` over the whole
   control box: for the ``drag`` scenario ``K_N = 50.7 m/N^2`` and the box's radius
   ``sqrt(3) u_max = 0.87 N`` give 19 m, far beyond any target, so it would prove nothing.)
"""

from __future__ import annotations

import dataclasses
from time import perf_counter
from typing import Any, Protocol

import numpy as np

from ..dynamics import LinearDynamics
from ..dynamics.drag import QuadraticDrag
from ..errors import InvalidInputError, SolverError
from ..reach.nonlinear_bounds import SecondOrderBound, drag_second_order_bound, general_bound
from ..sequential.result import SCPResult
from ..sequential.settings import SCPSettings
from ..status import Status
from .assemble import CertifierLike, RawAnswer, assemble
from .problem import RGOCP
from .resolve import exact_instead, with_values
from .result import RGOCPResult
from .scp_certified import CertifiedFormulation
from .scp_sampled import SampledFormulation

__all__ = [
    "FORMULATIONS",
    "SCPRGOCP",
    "CertifiedFormulation",
    "Formulation",
    "SampledFormulation",
]

#: Formulations of :class:`SCPRGOCP`; "auto" picks linear, certified when bounds are known,
#: else sampled.
FORMULATIONS = ("auto", "linear", "certified", "sampled")

#: The SCvx loop's statuses (:class:`~rgocp.sequential.result.SCPStatus` values) as rgocp's.
#: Its "infeasible" (the virtual controls stay while the trust region shrinks) is evidence near
#: the iterates only, a stall like "converged_infeasible": neither is the claim ``INFEASIBLE``
#: until proved (``_stalled``).
_STATUS = {
    "converged": Status.OPTIMAL,
    "converged_infeasible": Status.CONVERGED_INFEASIBLE,
    "infeasible": Status.CONVERGED_INFEASIBLE,
    "iteration_limit": Status.USER_LIMIT,
    "solver_failure": Status.SOLVER_ERROR,
    "stopped_by_callback": Status.USER_LIMIT,
}

#: Defaults of the SCvx loop for the RG-OCP; one trust radius bounds the steps of the nominal
#: control (N), of R_delta (N) and of the coefficients (no unit). ``cost_tol`` is relative and
#: well above Clarabel's accuracy, so the predicted-decrease test ends the run at a stationary
#: point instead of rejecting steps on solver noise.
DEFAULT_SETTINGS = SCPSettings(
    trust_region="inf",
    trust_radius=0.1,
    penalty=1e4,
    max_iter=100,
    step_tol=1e-7,
    cost_tol=1e-7,
    feas_tol=1e-7,
    infeasible_patience=4,
)


class Formulation(Protocol):
    """What :class:`SCPRGOCP` needs of every formulation (the linear one in cvxpy,
    :class:`~rgocp.ocp.scp_linear.LinearFormulation`, the nonlinear ones those of
    :class:`~rgocp.ocp.scp_direct.DirectFormulation`)."""

    name: str
    #: The registry's name of what solves the subproblems (known once ``engine`` is built).
    backend: str

    def engine(self, settings: SCPSettings) -> Any:
        """The SCvx loop of the formulation's subproblems (its ``solve(initial)``)."""

    def certifier(self) -> CertifierLike:
        """The gate's re-check of the formulation's answers."""

    def set_values(self, problem: RGOCP) -> None:
        """Move the target, nominal endpoint and initial state to ``problem``'s."""

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """An initial point, and the convex solve it came from."""

    def why_infeasible(self, first: RGOCPResult, solver: str) -> tuple[str, str]:
        """Why an infeasible start is so, and the backend to report: for linear dynamics the
        reason of the claim (the start's gate proved it), for nonlinear ones words added to the
        reason of an SCvx run from zero controls that found no feasible point."""

    def coefficients_of(self, scp: SCPResult) -> np.ndarray | None:
        """The convex weights ``Lambda`` (V, M) at ``scp.values``, None where the certificate
        finds its own (:func:`~rgocp.ocp.assemble.assemble` decides ``certified``)."""


def known_bound(problem: RGOCP) -> SecondOrderBound | None:
    """The second-order bound of the problem's model, or None if none is known.

    Known for :class:`~rgocp.dynamics.QuadraticDrag` with a velocity limit (which bounds the
    stage speeds, :func:`~rgocp.reach.nonlinear_bounds.stage_speed_bound`), and for any model
    whose :attr:`~rgocp.dynamics.Dynamics.derivative_bounds` are given
    (:func:`~rgocp.reach.nonlinear_bounds.general_bound`; an empty validity region raises
    then, since the user asked for these bounds).
    """
    p = problem
    if not isinstance(p.dynamics, QuadraticDrag):
        given = getattr(p.dynamics, "derivative_bounds", None)
        if given is None:
            return None
        return general_bound(given, p.dt, p.N, p.dynamics.substeps)
    if p.v_max is None:
        return None
    d = len(p.position_indices)
    speed = max(np.sqrt(d) * p.v_max, float(np.linalg.norm(p.x0[p.dynamics.velocity_indices])))
    control = p.u_max * (np.sqrt(p.dynamics.n_control) if p.control_set == "box" else 1.0)
    try:  # ``control`` bounds |u|_2 over the control set
        return drag_second_order_bound(p.dynamics, p.N, p.dt, speed, control)
    except InvalidInputError:
        return None


class SCPRGOCP:
    """The RG-OCP posed for :class:`~rgocp.sequential.SCPSolver`, built once.

    Parameters
    ----------
    problem : RGOCP
    solver : str, optional
        cvxpy solver of the subproblems.
    settings : SCPSettings, optional
        Settings of the SCvx loop (:data:`DEFAULT_SETTINGS` by default).
    lifted : bool, optional
        For linear dynamics, pose the problem's containment form as the convex program does
        (:mod:`~rgocp.ocp.scp_linear`: only the obstacle rows are linearised); False poses the
        paper's bilinear ``Y = Lambda X_delta(T_f)`` whatever the problem asks and linearises
        it, which converges more slowly.
    formulation : {"auto", "linear", "certified", "sampled"}, optional
        "auto": linear for linear dynamics; certified when a second-order bound is known (given
        as ``bound`` or from the model, :func:`known_bound`); sampled otherwise.
    bound : SecondOrderBound, optional
        Second-order constants for the certified formulation, for models whose bound rgocp
        does not know; the certificate is only as good as this bound.
    **options
        Overrides of ``settings`` fields, or solver settings.
    """

    def __init__(
        self,
        problem: RGOCP,
        solver: str = "CLARABEL",
        settings: SCPSettings | None = None,
        *,
        lifted: bool = True,
        formulation: str = "auto",
        bound: SecondOrderBound | None = None,
        **options: Any,
    ) -> None:
        if not isinstance(problem, RGOCP):
            raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {problem!r}.")
        if formulation not in FORMULATIONS:
            raise InvalidInputError(
                f"Expected `formulation` to be one of {FORMULATIONS}, got {formulation!r}."
            )
        if bound is not None and not isinstance(bound, SecondOrderBound):
            raise InvalidInputError(f"Expected `bound` to be a SecondOrderBound, got {bound!r}.")
        if problem.offset_start:
            raise InvalidInputError(
                "Expected `offset_start` = 0 on the SCP path (its rollouts carry the offset from "
                f"the first step), got {problem.offset_start}; use the convex method."
            )
        start = perf_counter()
        self.linear = isinstance(problem.dynamics, LinearDynamics)
        asked = "auto" if problem.auto_containment else problem.containment
        # The linear formulation poses the containment the problem asks, as its convex start
        # does (every form is convex for linear dynamics); the bilinear form and the nonlinear
        # formulations pose the paper's sampled one, whose coefficients they continue from.
        self._asked: str | None = None
        self._asked_offsets = problem.offsets
        if not (self.linear and lifted and formulation in ("auto", "linear")):
            problem = dataclasses.replace(problem, containment="sampled")
            self._asked = asked
        self.problem = p = problem
        settings = (settings or DEFAULT_SETTINGS).replace(solver=solver, **options)
        self.formulation = f = _pick(p, formulation, lifted, bound, settings)
        self.engine = f.engine(settings)
        # Every answer passes the certification gate, as every convex backend's does.
        self._certifier = f.certifier()
        self._build_time = perf_counter() - start
        self._solves = 0

    @property
    def lifted(self) -> bool:
        """Whether the containment is posed convex, not bilinear (linear formulation only)."""
        return bool(getattr(self.formulation, "lifted", False))

    @property
    def coefficients(self) -> Any:
        """The sampled containment's coefficients (``mu`` or ``lam``, a cvxpy Variable), None
        for the certified formulation and the facets and exact forms."""
        return getattr(self.formulation, "coefficients", None)

    def initial_guess(self) -> dict[str, np.ndarray]:
        """The formulation's start from zero controls (a convex program of an affine model)."""
        return self.formulation.start(self.problem, self.engine.settings.solver)[0]

    def solve(
        self,
        target: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
        *,
        initial: dict[str, np.ndarray] | SCPResult | None = None,
        target_vertices: object = None,
    ) -> RGOCPResult:
        """Run the SCP, optionally with a moved target or another initial state (no rebuild).

        The values are :meth:`~rgocp.ocp.resolve.Program.solve`'s; ``initial`` (a mapping or an
        SCPResult) is the SCvx loop's initial point (default: the formulation's start).

        ``containment="auto"`` (linear formulation): a facet run that ends with no certified
        answer and no proof (``INFEASIBLE``) is followed by an exact run from its own start
        (built anew), returned only if certified (:func:`~rgocp.ocp.resolve.exact_instead`);
        the SCP has no ``restricted``, and any uncertified end may be the facets' doing. The
        other formulations pose their own form: a reason says so where it is not the one asked.
        """
        values = self.problem.checked_update(
            target if target is not None else target_vertices, nominal_endpoint, x0
        )
        if any(v is not None for v in values):
            self.problem = with_values(self.problem, *values)
            self.formulation.set_values(self.problem)
        result = self._run(initial)
        if self.problem.auto_containment and not result.certified:
            if result.status is not Status.INFEASIBLE:
                result = exact_instead(result, self._solve_exact)
        return result

    def _solve_exact(self) -> RGOCPResult:
        exact, settings = self.problem.replace(containment="exact"), self.engine.settings
        return SCPRGOCP(exact, settings.solver, settings, formulation="linear").solve()

    def _run(self, initial: dict[str, np.ndarray] | SCPResult | None) -> RGOCPResult:
        """One SCP run (:meth:`solve`) in the form the formulation poses."""
        p, solver = self.problem, self.engine.settings.solver
        build = self._build_time if self._solves == 0 else 0.0
        self._solves += 1
        start = perf_counter()
        local = None  # the start's infeasible linearisation, for nonlinear dynamics
        if initial is None:
            initial, first = self.formulation.start(p, solver)
            if first.status is Status.INFEASIBLE:
                if self.linear:  # proved by the convex program's gate: the claim stands
                    why, backend = self.formulation.why_infeasible(first, solver)
                    raw = RawAnswer(Status.INFEASIBLE, why, None, backend=backend)
                    return self._gate(raw, build, start)
                local = first  # proves nothing of the true dynamics: SCvx from zero controls
        try:
            scp = self.engine.solve(initial)
        except (MemoryError, SolverError) as exc:
            if not isinstance(exc, MemoryError) and not isinstance(exc.__cause__, MemoryError):
                raise
            why = f"the SCP's subproblem ran out of memory: {exc.__cause__ or exc}"
            return self._gate(RawAnswer(Status.SOLVER_ERROR, why, None), build, start)
        raw = self._answer(scp)
        if local is not None and raw.status != Status.OPTIMAL:  # (a str of _STATUS)
            why, _ = self.formulation.why_infeasible(local, solver)
            raw = dataclasses.replace(raw, message=f"{raw.message}; {why}")
        # The result's own work (rollouts, the certificate's re-check) counts in the solve.
        return self._gate(raw, build + scp.setup, start + scp.setup)

    def _gate(self, raw: RawAnswer, build: float, start: float) -> RGOCPResult:
        """The certification gate's result of the run's ``raw`` answer (method "scp", the
        formulation's backend unless ``raw`` names one), timed from ``start``."""
        backend = raw.backend or self.formulation.backend
        raw = dataclasses.replace(raw, method="scp", backend=backend, clock=(build, start, None))
        result = assemble(raw, self._certifier, problem=self.problem)
        if self._asked not in (None, result.containment):  # never a silent change of form
            note = f"containment {self._asked!r} asked: the {self.formulation.name} formulation "
            note += f"poses its own, {result.containment!r}"
            result = dataclasses.replace(result, reason=f"{result.reason}; {note}")
        if result.offsets != self._asked_offsets:  # a guarantee for fewer offsets than asked
            note = f"offsets {self._asked_offsets!r} asked: the {self.formulation.name} "
            note += f"formulation proves {result.offsets!r} offsets only"
            result = dataclasses.replace(result, reason=f"{result.reason}; {note}")
        return result

    def _stalled(self, scp: SCPResult) -> tuple[Status, str]:
        """The verdict on a stall (SCvx converged where the true rows are violated) and its
        words. A stall is a local verdict: it says no more than that this run found no
        feasible point. For linear dynamics the RG-OCP's necessary conditions are posed
        (:func:`~rgocp.ocp.resolve.relax`, the convex programs' proof): proved infeasible, the
        claim ``INFEASIBLE`` with the slack diagnosis of :func:`~rgocp.ocp.rows.diagnose`;
        otherwise, and always for nonlinear dynamics (no linear model to pose them on),
        ``converged_infeasible`` with the loop's words (what to try) and that it is no proof."""
        if not self.linear:
            return Status.CONVERGED_INFEASIBLE, (
                f"{scp.reason} A local verdict: for nonlinear dynamics rgocp has no proof "
                "that no control set meets every limit."
            )
        from .resolve import PROVED, relax
        from .rows import diagnose  # cvxpy, for an infeasible case only

        solver, c = self.engine.settings.solver, self._certifier
        proof = relax(self.problem, c.model, c.response, solver, program_rows=False)
        if proof.status is Status.INFEASIBLE:
            why = diagnose(self.problem, solver)
            return Status.INFEASIBLE, f"{why}; {PROVED} (the SCvx run: {scp.reason})"
        return Status.CONVERGED_INFEASIBLE, (
            f"{scp.reason} A local verdict: the RG-OCP's necessary conditions are not proven "
            f"infeasible (cvxpy: {proof.words or proof.status.value})."
        )

    def _answer(self, scp: SCPResult) -> RawAnswer:
        """The SCvx run's answer: its point, and its verdict in the result's words."""
        values = scp.values
        status = _STATUS[scp.status.value]
        message = "converged to a feasible stationary point" if status == "solved" else scp.reason
        unsolved = _unsolved_subproblem(scp)
        if unsolved and status in ("solved", "converged_infeasible"):
            # The loop's verdict rests on its subproblems' optima: one not solved to its
            # tolerance proves neither a stationary point nor a stall without a feasible one.
            status = Status.OPTIMAL_INACCURATE if status == "solved" else Status.SOLVER_ERROR
            message = f"{unsolved}; the SCP's convergence is not established ({message})"
        elif status == "converged_infeasible":
            status, message = self._stalled(scp)
        if status is Status.INFEASIBLE:  # proved: no point is offered
            history = tuple(scp.history)
            return RawAnswer(status, message, None, iterations=scp.iterations, history=history)
        return RawAnswer(
            status=status,
            message=message,
            u=values["u"],
            R=float(values["R_delta"]),
            Lambda=self.formulation.coefficients_of(scp) if status == "solved" else None,
            iterations=scp.iterations,
            history=tuple(scp.history),
        )


def _unsolved_subproblem(scp: SCPResult) -> str:
    """Why the subproblem that decides the run's verdict was not solved, in words; empty when
    it was. The verdict (no predicted improvement left, the true constraints met or not) is
    the last iteration's subproblem's answer: cvxpy's ``optimal`` for it, or the claim rests
    on nothing (SCS stopped at its iteration cap says ``optimal_inaccurate``). An earlier
    subproblem solved to reduced accuracy only changed the path (Clarabel's ``AlmostSolved``
    at a first iteration), which the final answer's re-check does not depend on."""
    if not scp.history:
        return ""
    last = scp.history[-1]
    if last.solver_status in ("optimal", ""):
        return ""
    return (
        f"the convex subproblem of iteration {last.iteration}, whose answer decides the run's "
        f"verdict, was not solved: its solver ended {last.solver_status!r}"
    )


def _pick(
    p: RGOCP,
    formulation: str,
    lifted: bool,
    bound: SecondOrderBound | None,
    settings: SCPSettings,
) -> Formulation:
    linear = isinstance(p.dynamics, LinearDynamics)
    if bound is None and not linear and formulation in ("auto", "certified"):
        bound = known_bound(p)
    if formulation == "auto":
        formulation = "linear" if linear else "certified" if bound is not None else "sampled"
    if formulation == "linear":
        if not linear:
            raise InvalidInputError(
                f"Expected linear dynamics for formulation='linear', got "
                f"{type(p.dynamics).__name__}."
            )
        from .scp_linear import LinearFormulation  # cvxpy, on use

        return LinearFormulation(p, lifted)
    if formulation in ("certified", "sampled") and settings.solver != "CLARABEL":
        raise InvalidInputError(
            f"Expected solver 'CLARABEL' for formulation={formulation!r} (its subproblem is "
            f"assembled for Clarabel directly), got {settings.solver!r}."
        )
    if formulation == "certified":
        if bound is None:
            raise InvalidInputError(
                "Expected a second-order bound for formulation='certified': none is known for "
                f"{type(p.dynamics).__name__} dynamics (QuadraticDrag with `v_max` has one, and "
                "any Dynamics given `derivative_bounds=`); pass `bound=` or use "
                "formulation='sampled'."
            )
        return CertifiedFormulation(p, bound, **settings.solver_settings)
    return SampledFormulation(p, **settings.solver_settings)

r"""What the SCP formulations of nonlinear chasers share: their start and their subproblem's frame.

The sampled (:mod:`~rgocp.ocp.scp_sampled`) and the certified (:mod:`~rgocp.ocp.scp_certified`)
formulations assemble their SCvx subproblems in Clarabel's standard form
(:mod:`~rgocp.ocp.clarabel_form`) for :class:`~rgocp.sequential.DirectSCPSolver`, and start from
:func:`affine_start`: convex programs of the dynamics linearised about the nominal.
:class:`DirectFormulation` holds what they pose alike: the variables' columns, the control,
endpoint and trust-region rows, the cost, the start point and the solve of one subproblem.
"""

from __future__ import annotations

from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InvalidInputError
from ..sequential.direct import DirectSCPSolver, Solution
from .clarabel_form import Pattern, PersistentClarabel, cost_matrix
from .problem import RGOCP
from .qp import QPRGOCP
from .registry import FAMILIES
from .result import RGOCPResult, normalise_rows

if TYPE_CHECKING:
    from ..sequential.settings import SCPSettings
    from .convex import ConvexRGOCP

__all__ = ["DirectFormulation", "affine_start"]


class DirectFormulation:
    """The frame of a nonlinear chaser's formulation in :class:`~rgocp.ocp.scp.SCPRGOCP`.

    A subclass is its own :class:`~rgocp.sequential.direct.Subproblem`. It names ``shapes`` (its
    variables, laid out first by :meth:`_columns` under the same names), ``trust_variables``
    and ``virtual``, the first of its virtual controls (every column from there on is one,
    weighted 1 in the penalty), and implements ``_inequality_rhs(reference, radius)`` (``b`` of
    the non-negative cone), ``_guess(problem, first, guess)`` (the start's other variables) and
    ``certifier()``.

    Parameters
    ----------
    problem : RGOCP
        No obstacles: the RTC needs a speed bound between samples that rgocp cannot derive for
        a general model.
    """

    virtual: str
    shapes: dict[str, tuple[int, ...]]
    trust_variables: tuple[str, ...]
    #: Convex programs of :func:`affine_start`.
    passes = 2
    #: Relative tightening of the control and endpoint rows (the certified rows carry one).
    margin = 0.0
    #: The registry's name of what solves the subproblems.
    backend = "conic:clarabel"

    def __init__(self, problem: RGOCP) -> None:
        if problem.obstacles:
            name = type(self).__name__.removesuffix("Formulation").lower()
            raise InvalidInputError(
                f"Obstacles are not supported by the {name!r} formulation yet: its RTC would "
                "need a speed bound between samples that rgocp cannot derive for a general "
                "model; for linear dynamics use formulation='linear' (or 'auto'), otherwise "
                "no obstacles."
            )
        self.problem = problem
        self._box = problem.control_set == "box"
        self._cache: dict[bytes, tuple] = {}
        #: The start's affine model ``(A, B, c)``, for the diagnosis of an infeasible start.
        self._model: tuple | None = None

    def engine(self, settings: SCPSettings) -> DirectSCPSolver:
        """The SCvx loop on this subproblem."""
        return DirectSCPSolver(self, settings)

    def set_values(self, problem: RGOCP) -> None:
        """Take ``problem``'s target, nominal endpoint and initial state; sizes stay as built."""
        self.problem = problem
        self._cache.clear()

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """The :func:`affine_start` in ``passes`` programs and the point it gives."""
        first, self._model = affine_start(problem, solver, passes=self.passes)
        guess = start_point(problem, first, states="x" in self.shapes)
        if "lam" in self.shapes:
            # (Refitting them to the true endpoints by non-negative least squares was tried: on
            # ``drag`` it cost one SCvx iteration more, not less.)
            guess["lam"] = start_coefficients(first, self.shapes["lam"], lifted=False)
        return guess, first

    def why_infeasible(self, first: RGOCPResult, solver: str) -> tuple[str, str]:
        """Why the start is infeasible, for the reason of an SCvx run that then found no
        feasible point, and the backend to report. The start's proof is of the dynamics
        linearised about zero controls (:func:`affine_start`), not of the true ones: the
        words say so, and the SCP makes no claim from it."""
        from .rows import diagnose  # cvxpy, for an infeasible case only

        why = diagnose(self.problem, solver, model=self._model)
        why = (
            f"the convex start was infeasible: for the dynamics linearised about zero controls "
            f"(not the true dynamics), {why}; for nonlinear dynamics a local verdict, no proof, "
            "so the SCvx loop ran from zero controls"
        )
        return why, self.backend

    def _remember(self, key: bytes, entry: tuple, keep: int) -> tuple:
        """``entry``, cached under ``key`` (the cache emptied once it holds over ``keep``)."""
        if len(self._cache) > keep:
            self._cache.clear()
        self._cache[key] = entry
        return entry

    def _columns(self, sizes: dict[str, int]) -> None:
        """Lay the variables out in ``sizes``' order: ``_at[name]``, their first column."""
        starts = np.cumsum([0, *sizes.values()])
        self._at = {k: int(s) for k, s in zip(sizes, starts[:-1], strict=True)}
        self.size = int(starts[-1])

    def _cols(self, name: str, *shape: int) -> Any:
        """The columns of variable ``name``, shaped as it is (``shapes[name]`` by default)."""
        shape = shape or self.shapes[name]
        return self._at[name] + np.arange(int(np.prod(shape))).reshape(shape)

    def _unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Clarabel's point to the variables by name, ``R_delta`` and ``lam`` at least zero."""
        out = {k: z[self._cols(k)] for k in self.shapes}
        out["R_delta"] = np.array(max(float(out["R_delta"]), 0.0))
        if "lam" in out:
            out["lam"] = np.maximum(out["lam"], 0.0)
        return out

    def _trust_rows(self, pattern: Pattern, row: int) -> int:
        """The trust region ``+-z`` over ``trust_variables`` from ``row``; the next row."""
        cols = np.concatenate([np.ravel(self._cols(k)) for k in self.trust_variables])
        return pattern.two_sided(row, cols)

    def _trust_rhs(self, reference: dict[str, np.ndarray], radius: float) -> list[np.ndarray]:
        """``b`` of the trust rows: ``radius`` about the reference."""
        centre = np.concatenate([np.ravel(reference[k]) for k in self.trust_variables])
        return [centre + radius, radius - centre]

    def _endpoint_rhs(self, reserve: float = 0.0) -> list[np.ndarray]:
        """``b`` of the nominal endpoint's two-sided rows, within ``(1 - margin) delta_nom``
        less ``reserve`` (m, the certified formulation's flow distance), not below 0."""
        p = self.problem
        delta = max((1.0 - self.margin) * p.delta_nom - reserve, 0.0)
        delta = np.broadcast_to(delta, len(p.position_indices))
        return [delta + p.nominal_endpoint, delta - p.nominal_endpoint]

    def _control_rhs(self) -> list[np.ndarray]:
        """``b`` of the box controls' rows, ``(1 - margin) u_max``; none for ball controls."""
        p, size = self.problem, 2 * self.problem.N * self.problem.dynamics.n_control
        return [np.full(size, (1.0 - self.margin) * p.u_max)] if self._box else []

    def _finish(
        self, pattern: Pattern, row: int, n_eq: int, n_in: int, cones: list, **settings: Any
    ) -> None:
        """Close the subproblem (``n_eq`` zero-cone rows, ``n_in`` non-negative ones, ``cones``)
        at ``row``: for ball controls ``(u_max (1 - margin) - R, u_k)`` in a second-order cone
        per step, last; then ``A``, ``b``, the cost and the Clarabel solver (``settings``)."""
        import clarabel

        p = self.problem
        N, m = p.N, p.dynamics.n_control
        cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(n_in), *cones]
        ball = row
        if not self._box:
            base = row + (m + 1) * np.arange(N)
            pattern.add(base, self._at["R_delta"], 1.0)
            pattern.add(base[:, None] + 1 + np.arange(m), self._cols("u"), -1.0)
            row += (m + 1) * N
            cones += [clarabel.SecondOrderConeT(m + 1)] * N
        self._A = pattern.build((row, self.size))
        self._n_eq, self._n_in = n_eq, n_in
        self._b = np.zeros(row)
        if not self._box:
            self._b[ball :: m + 1] = (1.0 - self.margin) * p.u_max
        self._q = np.zeros(self.size)  # the penalty of the virtual controls, set per solve
        P = cost_matrix(p, self.size, self._cols("u"), self._at["R_delta"])
        self._solver = PersistentClarabel(P, cones, **settings)

    def _convex_violation(self, u: np.ndarray, R: float, *others: float) -> float:
        """The worst miss of the control rows (``|u_k| + R <= u_max`` in the control set's norm,
        per component for the box), of ``R >= 0`` and ``others``; zero for none."""
        norm = np.abs(u) if self._box else np.linalg.norm(u, axis=1)
        excess = norm + R - self.problem.u_max
        return max(float(np.max(excess, initial=0.0)), -R, *others, 0.0)

    def coefficients_of(self, scp: Any) -> np.ndarray | None:
        """The convex weights ``Lambda`` (V, M), rows normalised, of a formulation that poses
        them (``lam``); None where the certificate finds its own."""
        return normalise_rows(scp.values["lam"]) if "lam" in self.shapes else None

    def solve(self, reference: dict[str, np.ndarray], radius: float, penalty: float) -> Solution:
        """One Clarabel solve of the subproblem linearised at the last ``linearize``."""
        started = perf_counter()
        self._b[self._n_eq : self._n_eq + self._n_in] = self._inequality_rhs(reference, radius)
        virtual = self._at[self.virtual]
        self._q[virtual:] = penalty
        formulate = perf_counter() - started
        outcome = self._solver.solve(self._q, self._A, self._b)
        solve = perf_counter() - started - formulate
        if not outcome.accepted:
            message = f"Clarabel: {outcome.code}"
            return Solution(None, np.nan, np.nan, outcome.words, message, formulate, solve)
        total = float(np.sum(np.abs(outcome.x[virtual:])))
        return Solution(self._unpack(outcome.x), total, total, outcome.words, "", formulate, solve)


def start_point(p: RGOCP, first: RGOCPResult, states: bool = False) -> dict[str, np.ndarray]:
    """The SCP's start from a convex solve: its ``u`` and ``R_delta``, or zeros if it failed;
    with ``states`` also ``x`` (N+1, n), the rollout of that ``u``."""
    if first.success:
        guess = {"u": first.u_nominal, "R_delta": np.array(first.R_delta)}
    else:
        guess = {"u": np.zeros((p.N, p.dynamics.n_control)), "R_delta": np.array(0.0)}
    if states:
        guess["x"] = p.dynamics.rollout(p.x0, guess["u"], p.dt)
    return guess


def start_coefficients(first: RGOCPResult, shape: tuple[int, int], lifted: bool) -> np.ndarray:
    """The start's coefficients (V, M): the convex solve's ``Lambda`` (times its ``R_delta``
    for the ``lifted`` ``mu = R Lambda``); if it failed, zero ``mu`` or uniform ``Lambda``."""
    if first.success:
        return first.Lambda * first.R_delta if lifted else first.Lambda
    return np.full(shape, 0.0 if lifted else 1.0 / shape[1])


def affine_offset(after: np.ndarray, A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray):
    """``c_k = F(x_k, u_k) - A_k x_k - B_k u_k`` (N, n): the maps exact at the reference."""
    return after - np.einsum("kab,kb->ka", A, x) - np.einsum("kab,kb->ka", B, u)


def check_capacity(capacity: int, needed: int, what: str, exact: bool = False) -> None:
    """A built SCP's containment rows have room for ``capacity`` of the target's ``what``
    (``exact``: exactly that many, as the convex-combination coefficients sized when built)."""
    if needed > capacity or (exact and needed != capacity):
        raise InvalidInputError(
            f"Expected `target` with {'' if exact else 'at most '}{capacity} {what} for this "
            f"built SCP, got {needed}: build a new SCPRGOCP for it."
        )


def linearize_dynamics(p: RGOCP, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete affine model ``x_{k+1} ~ A_k x_k + B_k u_k + c_k`` about the rollout of ``u``."""
    X = p.dynamics.rollout(p.x0, u, p.dt)
    after, A, B = p.dynamics.step(X[:-1], u, p.dt)
    return A, B, affine_offset(after, A, B, X[:-1], u)


def affine_start(p: RGOCP, solver: str, passes: int = 2) -> tuple[RGOCPResult, tuple | None]:
    """Successive convex programs of nonlinear dynamics linearised about the nominal.

    The start of the SCP's nonlinear formulations: each pass solves the convex program with the
    affine model about the rollout of the previous pass's nominal control (zero controls
    first). The model is exact up to second order in the radius, so a few passes land near the
    optimum. Each pass builds a program; how many pay off depends on how fast the
    formulation's own iterations are. Returns the last successful solve (or the failed first
    one) and its model.

    The program is the sparse QP (:class:`~rgocp.ocp.qp.QPRGOCP`, with Clarabel when
    ``solver`` is "CLARABEL", else PIQP) where the problem is one (box controls, no obstacles,
    a sampled or facet containment): a few ms to build, and no cvxpy import (0.5 s or more) on
    the nonlinear path; :class:`~rgocp.ocp.convex.ConvexRGOCP` in ``solver`` otherwise.
    """
    u = np.zeros((p.N, p.dynamics.n_control))
    first, model, attempt = None, None, None
    for _ in range(passes):
        trial = linearize_dynamics(p, u)
        program = _program(p, solver, trial)
        program.diagnose = False  # the SCP diagnoses an infeasible start itself, on this model
        attempt = program.solve()
        if not attempt.success:
            if first is None:
                model = trial
            break
        first, model = attempt, trial
        step = float(np.max(np.abs(attempt.u_nominal - u)))
        u = attempt.u_nominal
        if step <= 1e-6 * p.u_max:
            break
    return (first if first is not None else attempt), model


def _program(p: RGOCP, solver: str, model: tuple) -> QPRGOCP | ConvexRGOCP:
    """The convex program of ``p`` on the affine ``model``: the QP where it is one."""
    if FAMILIES["qp"].supports(p, affine_model=True) is None:
        return QPRGOCP(p, "qp:clarabel" if solver == "CLARABEL" else "qp:piqp", model=model)
    from .convex import ConvexRGOCP  # cvxpy, on use

    return ConvexRGOCP(p, solver, model=model)

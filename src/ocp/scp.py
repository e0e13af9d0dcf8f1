r"""The RG-OCP by sequential convex programming (the design card's method).

Each SCvx iteration (:mod:`rgocp.sequential`) linearises what is nonconvex around the current
iterate, solves the convex subproblem with a trust region, and accepts or rejects the step on
the ratio of actual to predicted improvement. What the subproblem holds is a *formulation*,
one class per kind, each with ``set_values``, ``start`` and ``unpack`` (:class:`Formulation`);
the linear one is built once in cvxpy (DPP), the nonlinear ones are assembled directly for
Clarabel and run by :class:`~rgocp.sequential.DirectSCPSolver` (their subproblems change in
every coefficient per iteration, which is where cvxpy's compilation costs most):

- :class:`LinearFormulation` (linear dynamics). States tied by the exact discrete dynamics,
  exact dual-norm limits (:func:`~rgocp.ocp.rows.set_limits`), containment linear in
  ``mu = R Lambda`` (``lifted=False`` keeps the paper's bilinear ``Y = Lambda X_delta(T_f)`` and
  linearises it). Only the obstacle rows on the RTC are nonconvex (see
  :meth:`LinearFormulation._linear_obstacles`): linear plus concave in the states, so the
  linearised rows are a conservative restriction and every iterate is safe. The start is the
  convex program of :mod:`rgocp.ocp.convex`; without obstacles the SCP stops at once there.
- :class:`~rgocp.ocp.scp_certified.CertifiedFormulation` (nonlinear dynamics with known
  second-derivative bounds: :class:`~rgocp.dynamics.QuadraticDrag`, or ``derivative_bounds``):
  DESIGN.md's Brouwer certificate, for offsets held constant over the horizon, re-checked with
  the exact ``E(0)``, ``G`` at the final ``u*`` before the answer is certified.
- :class:`~rgocp.ocp.scp_sampled.SampledFormulation` (nonlinear dynamics without such bounds):
  the paper's sampled problem, every rollout's limits tightened by the estimated padding
  ``eps = R kappa`` of :func:`~rgocp.reach.rollouts.rollouts`, never certified. (On ``drag`` the
  cvxpy multiple-shooting form it replaced took 5 s to compile and its Clarabel solve then
  failed; the direct one builds in 0.05 s.)

The start of both nonlinear formulations solves the convex program of the dynamics linearised
about the nominal, re-linearised a few times. If that affine model admits no control set at
all, a phase-1 slack solve names the limit that blocks and the result is ``infeasible`` at once
(for nonlinear dynamics a local verdict: the reason says so).
"""

from __future__ import annotations

import dataclasses
from time import perf_counter
from typing import Any, Protocol

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics, offset_response
from ..dynamics.drag import QuadraticDrag
from ..errors import InvalidInputError
from ..reach.nonlinear_bounds import SecondOrderBound, drag_second_order_bound, general_bound
from ..sequential import NonconvexConstraint, SCPProblem, SCPResult, SCPSettings, SCPSolver
from ..sequential.direct import DirectSCPSolver
from .assemble import Certifier, RawAnswer, assemble
from .between_samples import interval_grid
from .containment import CERTIFICATE_MARGIN
from .control_set import OffsetResponse
from .convex import ConvexRGOCP
from .diagnosis import diagnose
from .problem import RGOCP
from .result import RGOCPResult, normalise_rows
from .rows import dynamics_constraints, lifted_containment, set_limits
from .scp_certified import CertifiedFormulation
from .scp_sampled import SampledFormulation

__all__ = [
    "FORMULATIONS",
    "SCPRGOCP",
    "CertifiedFormulation",
    "Formulation",
    "LinearFormulation",
    "SampledFormulation",
]

#: Formulations of :class:`SCPRGOCP`; "auto" picks linear, certified when bounds are known,
#: else sampled.
FORMULATIONS = ("auto", "linear", "certified", "sampled")

_STATUS = {
    "converged": "solved",
    "converged_infeasible": "converged_infeasible",
    "infeasible": "infeasible",
    "iteration_limit": "iteration_limit",
    "solver_failure": "solver_failure",
    "stopped_by_callback": "iteration_limit",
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
    """What :class:`SCPRGOCP` needs of every formulation.

    A cvxpy formulation (:class:`LinearFormulation`) also gives ``u``, ``radius``,
    ``variables``, ``constraints``, ``nonconvex``, ``trust`` and ``update`` for an
    :class:`~rgocp.sequential.SCPProblem`; a direct one gives ``subproblem``, a
    :class:`~rgocp.sequential.direct.Subproblem`.
    """

    name: str
    certified: bool

    def set_values(self, problem: RGOCP) -> None:
        """Move the target, nominal endpoint and initial state to ``problem``'s (Parameters)."""

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """An initial point, and the convex solve it came from."""

    def unpack(self, problem: RGOCP, scp: SCPResult) -> dict[str, Any]:
        """``Lambda``, ``certified`` and a reason suffix for the result at ``scp.values``."""


def _control_limits(p: RGOCP, u: cp.Variable, R: cp.Variable) -> list[cp.Constraint]:
    if p.control_set == "box":
        return [cp.abs(u) + R <= p.u_max]
    return [cp.norm(u, 2, axis=1) + R <= p.u_max]


def _control_norm(p: RGOCP) -> float:
    """A bound of ``|u|_2`` over the control set, N."""
    return p.u_max * (np.sqrt(p.dynamics.n_control) if p.control_set == "box" else 1.0)


class LinearFormulation:
    """Linear dynamics: exact dynamics and limits; containment lifted or bilinear; RTC rows.

    Parameters
    ----------
    problem : RGOCP
    lifted : bool
        Containment in ``mu = R Lambda`` (linear, exact) or the paper's bilinear form.
    """

    name = "linear"
    certified = True

    def __init__(self, problem: RGOCP, lifted: bool = True) -> None:
        self.problem = p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        V, M = len(p.target_vertices), len(p.directions)
        self.lifted = lifted
        self.u = cp.Variable((N, m), name="u")
        self.radius = cp.Variable(nonneg=True, name="R_delta")
        self.coefficients = cp.Variable((V, M), nonneg=True, name="mu" if lifted else "lam")
        self.vertices = np.array(p.target_vertices)
        self._x0 = cp.Parameter(n, name="x0", value=p.x0)
        self._endpoint = cp.Parameter(
            len(p.position_indices), name="nominal_endpoint", value=p.nominal_endpoint
        )
        self._vertex_parameter = cp.Parameter(self.vertices.shape, name="target_vertices")
        self._vertex_parameter.value = self.vertices
        Ad, Bd = p.dynamics.discretize(p.dt)
        A, B = np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m))
        self._G = offset_response(A, B)
        self.x = cp.Variable((N + 1, n), name="x")
        self.constraints = [
            self.x[0] == self._x0,
            *dynamics_constraints(self.x, self.u, A, B, None),
        ]
        self._response = OffsetResponse(A, B, p.offsets, p.offset_start)
        spread = self._response.spread()
        self.constraints += set_limits(
            p, self.x, self.u, self.radius, spread, self._endpoint,
            grid=interval_grid(p, self._response),
        )  # fmt: skip
        self.variables = [self.u, self.x, self.radius, self.coefficients]
        if lifted:
            self.constraints += lifted_containment(
                p, self.x, self.radius, self.coefficients, self._G, self._vertex_parameter
            )
            self.nonconvex: list[NonconvexConstraint] = []
        else:
            self.constraints.append(cp.sum(self.coefficients, axis=1) == 1)
            self.nonconvex = [self._linear_containment()]
        if p.obstacles:
            self.nonconvex.append(self._linear_obstacles())
        self.trust = [self.u, self.radius, self.coefficients]
        self.update = None

    def set_values(self, problem: RGOCP) -> None:
        _check_vertex_count(problem, len(self.vertices))
        self.problem = problem
        self.vertices = np.array(problem.target_vertices)
        self._vertex_parameter.value = self.vertices
        self._endpoint.value = problem.nominal_endpoint
        self._x0.value = problem.x0

    def start(self, problem: RGOCP, solver: str) -> tuple[dict[str, np.ndarray], RGOCPResult]:
        """The convex program (its optimum is the SCP's without obstacles)."""
        p = problem
        first = ConvexRGOCP(p, solver).solve()
        if not first.success and p.obstacles:  # the crude bound may be too strict
            first = ConvexRGOCP(dataclasses.replace(p, obstacles=()), solver).solve()
        u0 = np.zeros((p.N, p.dynamics.n_control))
        if first.success:
            coefficients = first.Lambda * (first.R_delta if self.lifted else 1.0)
            guess = {"u": first.u_nominal, "R_delta": np.array(first.R_delta)}
        else:
            V, M = len(p.target_vertices), len(p.directions)
            coefficients = np.full((V, M), 0.0 if self.lifted else 1.0 / M)
            guess = {"u": u0, "R_delta": np.array(0.0)}
        guess[self.coefficients.name()] = coefficients
        guess["x"] = p.dynamics.rollout(p.x0, guess["u"], p.dt)
        return guess, first

    def unpack(self, problem: RGOCP, scp: SCPResult) -> dict[str, Any]:
        lam = normalise_rows(scp.values[self.coefficients.name()])
        return {"Lambda": lam, "reason": ""}  # certified by the gate (assemble)

    def _linear_containment(self) -> NonconvexConstraint:
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        pos = p.position_indices
        V, d, M = len(p.target_vertices), len(pos), len(p.directions)
        C = p.directions @ self._G[N][pos].T  # (M, d)
        x_columns = N * n + pos  # columns of x[N, pos] in the flattened x
        rows = np.arange(V * d)
        offset_lam = (N + 1) * n + 1
        cols_x = np.tile(x_columns, V)
        cols_R = np.full(V * d, (N + 1) * n)
        cols_lam = offset_lam + (np.repeat(np.arange(V), d * M) * M + np.tile(np.arange(M), V * d))
        rows_lam = np.repeat(rows, M)
        pattern_rows = np.concatenate([rows, rows, rows_lam])
        pattern_cols = np.concatenate([cols_x, cols_R, cols_lam])
        shape = (V * d, (N + 1) * n + 1 + V * M)

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            final = values["x"][N, pos]
            return (
                self.vertices
                - final[None]
                - values["R_delta"] * values[self.coefficients.name()] @ C
            ).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            R, lam = float(values["R_delta"]), values[self.coefficients.name()]
            entries = np.concatenate(
                [
                    -np.ones(V * d),
                    -(lam @ C).ravel(),
                    -R * np.tile(C.T.ravel(), V),  # row (i, a), column (i, j): -R C[j, a]
                ]
            )
            return sp.csr_matrix((entries, (pattern_rows, pattern_cols)), shape=shape)

        pattern = sp.csr_matrix((np.ones(len(pattern_rows)), (pattern_rows, pattern_cols)), shape)
        return NonconvexConstraint(
            fun,
            [self.x, self.radius, self.coefficients],
            jac,
            kind="eq",
            name="containment",
            sparsity=pattern,
        )

    def _linear_obstacles(self) -> NonconvexConstraint:
        r"""RTC obstacle rows over the whole control set, one per obstacle and interval.

        For offsets ``s_j`` (one per step, or one held constant) the ellipsoid of interval
        ``i`` has centre ``c(s) = c_nom + R sum_j C_{ij} s_j`` and half chord
        ``d(s) = d_nom + R sum_j D_{ij} s_j`` (``C``, ``D`` the mean and half difference of the
        position rows of the step responses at the interval's ends; for constant offsets one
        ``j``, the constant-offset response). Its support in the unit direction ``p`` is
        ``p.c(s) + sqrt(a^2 - |d(s)_perp|^2)``. Over ``|s_j| <= 1``, ``p.c(s) <= p.c_nom + R
        rho_i`` with ``rho_i = sum_j |C_{ij}^T p|`` and ``|d(s)_perp| >= |d_nom,perp| - R
        sigma_i`` with ``sigma_i = sum_j ||(I - p p^T) D_{ij}||_2``
        (:meth:`~rgocp.ocp.control_set.OffsetResponse.interval_spread`,
        :meth:`~rgocp.ocp.control_set.OffsetResponse.interval_chord_spread`), so

        .. math:: p.c_{nom} + R \rho_i + \sqrt{a^2 - t^2} + h + \epsilon \le 0, \quad
                  t = \max(0, |d_{nom,\perp}| - R \sigma_i)

        keeps every trajectory of the set on the free side between samples, with no sampling
        padding (``epsilon`` the certificate margin of the convex program's rows, so that a
        converged answer, violations within ``feas_tol``, meets the row without it). The
        square root is a concave non-increasing function of the convex ``t``, hence concave:
        its tangent is an upper bound, and the linearised row a safe restriction. It is never
        looser than the crude bound of :mod:`rgocp.ocp.convex` (``sqrt <= a``), so the convex
        solution is a feasible start.
        """
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        pos = p.position_indices
        d = len(pos)
        a = 0.5 * p.speed_bound() * p.dt
        normals = np.array([o.normal for o in p.obstacles])  # (O, d)
        offsets = np.array([o.offset for o in p.obstacles])
        normal_part = np.eye(d)[None] - normals[:, :, None] * normals[:, None, :]  # (O, d, d)
        reach = np.stack([self._response.interval_spread(q, pos) for q in normals])  # (O, N)
        sigma = np.stack([self._response.interval_chord_spread(q, pos) for q in normals])
        margin = CERTIFICATE_MARGIN * max(1.0, a)
        n_obstacles = len(normals)
        o_idx, i_idx = (
            g.ravel() for g in np.meshgrid(np.arange(n_obstacles), np.arange(N), indexing="ij")
        )
        rows = np.arange(n_obstacles * N)
        rows_d = np.repeat(rows, d)
        cols_lo = (i_idx[:, None] * n + pos[None]).ravel()
        cols_hi = ((i_idx[:, None] + 1) * n + pos[None]).ravel()
        pattern_rows = np.concatenate([rows_d, rows_d, rows])
        pattern_cols = np.concatenate([cols_lo, cols_hi, np.full(len(rows), (N + 1) * n)])
        shape = (len(rows), (N + 1) * n + 1)

        def parts(values: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
            X = values["x"][:, pos]
            R = float(values["R_delta"])
            centre = 0.5 * (X[:-1] + X[1:])  # (N, d)
            perp = np.einsum("oed,kd->oke", normal_part, 0.5 * (X[1:] - X[:-1]))  # (O, N, d)
            length = np.linalg.norm(perp, axis=-1)
            t = np.clip(length - R * sigma, 0.0, a)
            root = np.sqrt(a**2 - t**2)
            return centre, perp, length, t, root, R

        def fun(values: dict[str, np.ndarray]) -> np.ndarray:
            centre, _, _, _, root, R = parts(values)
            support = centre @ normals.T  # (N, O)
            return (support.T + R * reach + root + offsets[:, None] + margin).ravel()

        def jac(values: dict[str, np.ndarray]) -> sp.csr_matrix:
            _, perp, length, t, root, _ = parts(values)
            slope = np.where(t > 0, -t / np.maximum(root, 1e-12 * a), 0.0)  # d root / d t
            unit = perp / np.where(length > 0, length, 1.0)[..., None]
            d_t_hi = 0.5 * unit  # d t / d x_{i+1} (positions); the negative for x_i
            p_rows = normals[o_idx]
            grad = (slope[..., None] * d_t_hi).reshape(-1, d)
            d_lo = 0.5 * p_rows - grad
            d_hi = 0.5 * p_rows + grad
            d_R = reach.ravel() - slope.ravel() * sigma.ravel()
            entries = np.concatenate([d_lo.ravel(), d_hi.ravel(), d_R])
            return sp.csr_matrix((entries, (pattern_rows, pattern_cols)), shape=shape)

        pattern = sp.csr_matrix((np.ones(len(pattern_rows)), (pattern_rows, pattern_cols)), shape)
        return NonconvexConstraint(
            fun, [self.x, self.radius], jac, kind="ineq", name="obstacles", sparsity=pattern
        )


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
    try:
        return drag_second_order_bound(p.dynamics, p.N, p.dt, speed, _control_norm(p))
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
        For linear dynamics, write the containment with ``mu = R Lambda`` (linear and exact, so
        only the obstacle rows are linearised); False keeps the paper's bilinear
        ``Y = Lambda X_delta(T_f)`` and linearises it, which converges more slowly.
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
        # The convex programs that start the SCP pose the paper's sampled containment, whose
        # coefficients the linear and sampled formulations continue from.
        self.problem = p = dataclasses.replace(problem, containment="sampled")
        settings = (settings or DEFAULT_SETTINGS).replace(solver=solver, **options)
        self.linear = isinstance(p.dynamics, LinearDynamics)
        self.formulation = f = _pick(p, formulation, lifted, bound, settings)
        if isinstance(f, (SampledFormulation, CertifiedFormulation)):  # assembled for Clarabel
            self.scp_problem = None
            self.engine: SCPSolver | DirectSCPSolver = DirectSCPSolver(f.subproblem, settings)
        else:
            cost = 0.5 * p.control_weight * cp.sum_squares(f.u)
            cost += 0.5 * p.radius_weight * p.N * cp.square(f.radius)
            self.scp_problem = SCPProblem(
                f.variables,
                cost,
                f.constraints,
                f.nonconvex,
                trust_region_variables=f.trust,
                update=f.update,
            )
            self.engine = SCPSolver(self.scp_problem, settings)
        # Linear answers pass the certification gate like every convex backend's.
        self._certifier = Certifier(p) if self.linear else None
        self._build_time = perf_counter() - start
        self._solves = 0

    @property
    def lifted(self) -> bool:
        """Whether the containment is linear in ``mu = R Lambda`` (linear formulation only)."""
        return bool(getattr(self.formulation, "lifted", False))

    @property
    def coefficients(self) -> cp.Variable | None:
        """The containment coefficients (``mu`` or ``lam``), None for the certified form."""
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

        Parameters
        ----------
        target : TargetSet or array_like, shape (V, d), optional
            ``target_vertices=`` is an alias.
        nominal_endpoint : array_like, shape (d,), optional
        x0 : array_like, shape (n,), optional
        initial : mapping or SCPResult, optional
            Initial point of the SCvx loop (default: the formulation's start).
        """
        new_target, endpoint, state = self.problem.checked_update(
            target if target is not None else target_vertices, nominal_endpoint, x0
        )
        changes = {
            k: v
            for k, v in (
                ("target", new_target),
                ("nominal_endpoint", endpoint),
                ("x0", state),
            )
            if v is not None
        }
        if changes:
            self.problem = dataclasses.replace(self.problem, **changes)
            self.formulation.set_values(self.problem)
        p, solver = self.problem, self.engine.settings.solver
        build = self._build_time if self._solves == 0 else 0.0
        self._solves += 1
        start = perf_counter()
        if initial is None:
            initial, first = self.formulation.start(p, solver)
            if first.status == "infeasible":
                elapsed = perf_counter() - start
                timings = _timings(build, elapsed)
                if self.linear:  # without obstacles already infeasible: they only remove controls
                    return dataclasses.replace(first, method="scp", timings_ms=timings)
                model = getattr(self.formulation, "_model", None)
                why = (
                    diagnose(p, solver, model=model)
                    if model is not None
                    else "no control set meets every limit and contains the target"
                )
                return RGOCPResult.unsolved(
                    p,
                    "infeasible",
                    f"for the dynamics linearised about the nominal, {why} (for nonlinear "
                    "dynamics a local verdict, from the linearisation at zero controls)",
                    "scp",
                    self._backend(),
                    timings_ms=timings,
                )
        scp = self.engine.solve(initial)
        result = self._result(scp)
        # The result's own work (rollouts, the certificate's re-check) counts in the solve.
        elapsed = perf_counter() - start - scp.setup
        return dataclasses.replace(result, timings_ms=_timings(build + scp.setup, elapsed))

    def _backend(self) -> str:
        """The registry's name: the nonlinear formulations hand their subproblems to Clarabel
        directly, the linear one through cvxpy."""
        if self.scp_problem is None:
            return "conic:clarabel"
        return f"cvxpy:{self.engine.settings.solver.lower()}"

    def _reason(self, scp: SCPResult, status: str, suffix: str) -> str:
        if status == "solved":
            return "converged to a feasible stationary point" + suffix
        if status == "converged_infeasible":
            return scp.reason + _diagnosis_suffix(self.problem, self.engine.settings.solver)
        return scp.reason

    def _result(self, scp: SCPResult) -> RGOCPResult:
        p = self.problem
        f = self.formulation
        values = scp.values
        u, R = values["u"], float(values["R_delta"])
        status = _STATUS[scp.status.value]
        parts = f.unpack(p, scp) if status == "solved" else {}
        reason = self._reason(scp, status, parts.get("reason", ""))
        if self.linear:
            raw = RawAnswer(
                status=status,
                message=reason,
                u=u,
                R=R,
                Lambda=parts.get("Lambda"),
                method="scp",
                backend=self._backend(),
                iterations=scp.iterations,
                history=tuple(scp.history),
            )
            return assemble(raw, self._certifier, problem=p)
        S = p.directions
        controls = u[None] + R * S[:, None, :]
        X = p.dynamics.rollout(np.broadcast_to(p.x0, (len(S), len(p.x0))), controls, p.dt)
        lam = parts.get("Lambda")
        if lam is None:
            lam = np.full((len(p.target_vertices), len(S)), np.nan)
        brouwer = f.name == "certified"
        return RGOCPResult(
            status=status,
            reason=reason,
            u_nominal=u,
            x_nominal=p.dynamics.rollout(p.x0, u, p.dt),
            R_delta=R,
            Lambda=lam,
            directions=S,
            rollouts=X,
            cost=scp.cost,
            method="scp",
            # Claimed by the formulation's own exact re-check at the final u* (Brouwer).
            certified=bool(parts.get("certified", False)),
            witnesses=parts.get("witnesses", lam @ S),
            containment="exact" if brouwer else "sampled",
            offsets="constant",
            backend=self._backend(),
            iterations=scp.iterations,
            history=list(scp.history),
        )


def _check_vertex_count(problem: RGOCP, built: int) -> None:
    """The convex-combination coefficients are sized by the target's vertices when built."""
    if len(problem.target_vertices) != built:
        raise InvalidInputError(
            f"Expected `target` with {built} (outer) vertices for this built SCP, got "
            f"{len(problem.target_vertices)}: build a new SCPRGOCP for it."
        )


def _timings(build: float, elapsed: float) -> dict[str, float]:
    return {"build": 1e3 * build, "solve": 1e3 * elapsed, "total": 1e3 * (build + elapsed)}


def _pick(
    p: RGOCP,
    formulation: str,
    lifted: bool,
    bound: SecondOrderBound | None,
    settings: SCPSettings,
) -> LinearFormulation | CertifiedFormulation | SampledFormulation:
    linear = isinstance(p.dynamics, LinearDynamics)
    if formulation == "auto":
        formulation = "linear" if linear else "certified"
        if not linear and bound is None and known_bound(p) is None:
            formulation = "sampled"
    if formulation == "linear":
        if not linear:
            raise InvalidInputError(
                f"Expected linear dynamics for formulation='linear', got "
                f"{type(p.dynamics).__name__}."
            )
        return LinearFormulation(p, lifted)
    if formulation in ("certified", "sampled") and settings.solver != "CLARABEL":
        raise InvalidInputError(
            f"Expected solver 'CLARABEL' for formulation={formulation!r} (its subproblem is "
            f"assembled for Clarabel directly), got {settings.solver!r}."
        )
    if formulation == "certified":
        chosen = bound if bound is not None else known_bound(p)
        if chosen is None:
            raise InvalidInputError(
                "Expected a second-order bound for formulation='certified': none is known for "
                f"{type(p.dynamics).__name__} dynamics (QuadraticDrag with `v_max` has one, and "
                "any Dynamics given `derivative_bounds=`); pass `bound=` or use "
                "formulation='sampled'."
            )
        return CertifiedFormulation(p, chosen, **settings.solver_settings)
    return SampledFormulation(p, **settings.solver_settings)


def _diagnosis_suffix(problem: RGOCP, solver: str) -> str:
    """The convex diagnosis of which limit blocks the target, for linear dynamics."""
    if not isinstance(problem.dynamics, LinearDynamics):
        return ""
    return "; convex diagnosis: " + diagnose(problem, solver)

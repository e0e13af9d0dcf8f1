r"""Receding-horizon guaranteed interception with a fixed interception time ``T_f``.

Every ``period`` (a multiple of ``dt`` dividing the horizon) the target is measured
(:mod:`rgocp.online.measurement`), its target set at ``T_f`` is rebuilt from the measured ball
(the certified lifted set by default, or the cap enclosures of the padded ball; the loop uses
only ``tube.target_set(-1)``), and the RG-OCP is re-solved from the chaser's current state over
the remaining horizon. One program is built per (remaining steps, committed steps) and re-solved
with the new target set, nominal endpoint and initial state.

What the plans are (the commit-then-offset argument of DESIGN.md, "Online re-planning"):

1. A plan made at step ``k`` with ``p`` steps to the next measurement has
   ``offset_start = p``: its first ``p`` controls are the nominal alone (committed), its offset
   ball acts from the next measurement on. Its reach at ``T_f`` is
   ``E = {x_nom(T_f) + R G s : |s| <= 1}`` with ``G`` the position response to one constant
   offset from step ``p`` (a constant offset is one of the per-step choices); it is certified to
   contain the target set ``Y_k``, which contains the truth.
2. Executing the committed nominal steps spends nothing of ``E``: at the next measurement the
   plan's tail, with its offsets acting from *now*, still reaches ``E``, which still contains the
   truth. So whatever happens next, the plan in force reaches the truth at every measurement.
3. The next re-plan replaces the plan only when it is certified. If it is not: (a) retry with
   the offset acting from now (``offset_start = 0``, a final plan, more reach); (b) failing that,
   keep the previous plan; if its tail with the offset deferred by another period still contains
   the new target set (checked exactly, least-norm witnesses), keep committing (mode ``kept``),
   otherwise make it final (``kept_final``). The step reports it.
4. A final plan (the last measurement, or the first at which the remaining horizon cannot take
   another commit) applies one constant offset ``s``: the point of ``E`` nearest to the best
   estimate ``y_e`` of the grasp point (the measured nominal motion's grasp point at ``T_f``),
   found by the trust-region problem ``min |R G s - (y_e - x_nom)|, |s| <= 1`` (:func:`reach_point`;
   ``s`` is the least-norm witness when ``y_e`` is in ``E``).

Final miss. The chaser ends exactly at ``z = proj_E(y_e)`` (linear dynamics). The truth ``y`` is
in ``E`` (convex), and the projection onto a convex set is non-expansive towards its points, so
``|z - y| <= |y_e - y|``. The truth's orientation and the estimate's start within ``eps_R`` and
``eps_omega`` of each other at the last measurement time ``t_L``; by the drift bound of
:func:`~rgocp.reach.drift_gains` (the tube's own padding argument) they end within
``d = L_theta(h) eps_R + L_omega(h) eps_omega`` rad, ``h = T_f - t_L``, so the grasp points are
within ``2 |g| sin(d / 2) <= |g| d`` plus the position uncertainty of the body origin:
:func:`final_tolerance`. It holds whenever the model holds (no model violation reported).

What is *not* claimed: recursive feasibility of the re-plans (the plan with one more committed
period reaches less, so the new plan is feasible only if the set shrank enough; step 3 keeps
the guarantee when it is not), and anything after a model violation (the loop stops updating,
finishes the plan in force towards the last consistent estimate and reports the violation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from time import perf_counter, process_time
from typing import Any, Protocol

import numpy as np

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..dynamics import LinearDynamics, RigidBody
from ..errors import InvalidInputError
from ..geometry import GeodesicBall, TargetSet
from ..ocp import QPRGOCP, RGOCP, ConicRGOCP, ConvexRGOCP, RGOCPResult
from ..ocp.control_set import least_norm_map
from ..ocp.registry import get_backend
from ..reach import drift_gains
from .measurement import (
    ENCLOSURES,
    Measurement,
    MeasurementModel,
    check_consistency,
    drift_ball,
    drift_radius,
    measured_tube,
    momentum_ball,
    nominal_motion,
)

__all__ = [
    "OnlineInterception",
    "OnlineRun",
    "OnlineStep",
    "Plan",
    "final_tolerance",
    "reach_point",
]

#: Facet directions of the QP path (within 2 % of the exact ellipsoid on the paper's problem).
QP_DIRECTIONS = 256


class Plant(Protocol):
    """The chaser as the loop sees it: its state and one control interval."""

    state: np.ndarray

    def apply(self, u: np.ndarray) -> None: ...


@dataclass(frozen=True)
class Plan:
    """A certified control set in force, from global step ``start``.

    Attributes
    ----------
    start : int
        Global step index of ``u[0]``.
    x0 : ndarray, shape (n,)
        Chaser state at ``start``.
    u : ndarray, shape (N - start, m)
        Nominal controls to ``T_f``.
    R : float
        Offset radius.
    offset_start : int
        First index of ``u`` whose control carries the offset.
    target : TargetSet
        The target set it was certified for, at ``T_f``.
    """

    start: int
    x0: np.ndarray
    u: np.ndarray
    R: float
    offset_start: int
    target: TargetSet


@dataclass
class OnlineStep:
    """One measurement cycle.

    Attributes
    ----------
    t : float
        Time, s.
    k : int
        Global step index.
    mode : str
        ``replan`` (a certified plan with a commit), ``final`` (a certified plan with the
        offset acting now), ``kept`` / ``kept_final`` (the previous plan, see the module
        docstring, 3b), ``model_violation``.
    status, reason : str
        Of the re-plan (of the last one tried).
    radius : float
        Bound of the orientation uncertainty at ``T_f`` after the measurement, rad (the drift
        bound of ``eps_R``, ``eps_omega``; :func:`~rgocp.online.measurement.drift_radius`).
    diameter : float
        Diameter of the new target set, m.
    R_delta : float
        Offset radius of the plan in force, N.
    cycle_ms, tube_ms, solve_ms, build_ms : float
        Wall times: the whole cycle, the tube update, the re-plan solves, program builds.
    cycle_cpu_ms : float
        CPU time of the process over the cycle (what the cycle costs on an unshared core).
    plan : Plan
        The plan in force after the cycle (offsets free from its ``offset_start``).
    target : TargetSet
        The new target set at ``T_f`` (the measured one; the previous one after a violation).
    estimate : ndarray, shape (3,)
        Best estimate of the grasp point at ``T_f``, m.
    omega_norm : float
        Norm of the measured rate, rad/s.
    """

    t: float
    k: int
    mode: str
    status: str
    reason: str
    radius: float
    diameter: float
    R_delta: float
    cycle_ms: float
    tube_ms: float
    solve_ms: float
    build_ms: float
    plan: Plan
    target: TargetSet
    estimate: np.ndarray
    omega_norm: float
    tube: Any = None
    cycle_cpu_ms: float = float("nan")


@dataclass
class OnlineRun:
    """The record of one interception.

    Attributes
    ----------
    steps : list of OnlineStep
    states : ndarray, shape (N+1, n)
        Chaser states at the sample times (from the plant).
    controls : ndarray, shape (N, m)
        Controls applied.
    final_step : int or None
        Index in ``steps`` of the cycle that made the plan final (None: the initial plan).
    offset : ndarray, shape (m,)
        The constant offset of the final plan.
    tolerance_m : float
        :func:`final_tolerance` for this run's last measurement (inf after a violation).
    model_violation : str or None
    """

    initial: Plan
    steps: list[OnlineStep] = field(default_factory=list)
    states: np.ndarray | None = None
    controls: np.ndarray | None = None
    final_step: int | None = None
    offset: np.ndarray | None = None
    tolerance_m: float = float("inf")
    model_violation: str | None = None

    @property
    def effort(self) -> float:
        """``sum_k |u_k|^2`` of the applied controls, N^2."""
        return float(np.sum(self.controls**2))


def reach_point(G: np.ndarray, R: float, e: np.ndarray) -> np.ndarray:
    """The offset ``s`` (|s| <= 1) of ``min |R G s - e|``: the nearest point of the reach.

    The least-norm witness ``G^+ e / R`` when its norm is at most 1 (``e`` is reached);
    otherwise the trust-region solution ``s(l) = (R^2 G^T G + l I)^{-1} R G^T e`` with
    ``|s(l)| = 1``, ``l > 0`` found by bisection (``|s(l)|`` decreases in ``l``).

    Parameters
    ----------
    G : ndarray, shape (d, m)
    R : float
    e : ndarray, shape (d,)
        Wanted endpoint minus the nominal endpoint, m.
    """
    m = G.shape[1]
    if R <= 0:
        return np.zeros(m)
    pinv, _ = least_norm_map(G)
    s = pinv @ e / R
    if np.linalg.norm(s) <= 1.0:
        return s
    H, g = R * R * G.T @ G, R * G.T @ e
    low, high = 0.0, float(np.linalg.norm(g)) + 1e-300  # |s(high)| <= |g| / high = 1
    for _ in range(200):
        mid = 0.5 * (low + high)
        if np.linalg.norm(np.linalg.solve(H + mid * np.eye(m), g)) > 1.0:
            low = mid
        else:
            high = mid
        if high - low <= 1e-15 * high:
            break
    s = np.linalg.solve(H + high * np.eye(m), g)
    return s / max(1.0, float(np.linalg.norm(s)))


def final_tolerance(
    body: RigidBody,
    model: MeasurementModel,
    h: float,
    omega_norm: float,
    grasp_point: np.ndarray,
    center_radius: float = 0.0,
) -> float:
    """Bound of the final miss after a final plan made at ``T_f - h`` (module docstring).

    ``2 |g| sin(d / 2) + center_radius`` with ``d = L_theta(h) eps_R + L_omega(h) eps_omega``
    (+ the tube's integration allowance), ``L`` from :func:`~rgocp.reach.drift_gains` with the
    initial speed bound ``omega_norm + eps_omega``; m.
    """
    L_theta, L_omega = drift_gains(
        body.principal_moments,
        float(omega_norm) + model.eps_omega,
        np.array([float(h)]),
        body.omega_frame,
    )
    d = float(L_theta[0] * model.eps_R + L_omega[0] * model.eps_omega) + 1e-8
    chord = 2.0 * np.sin(min(d, np.pi) / 2.0)
    return float(np.linalg.norm(grasp_point) * chord + center_radius)


class OnlineInterception:
    """The receding-horizon loop for one scenario; programs cached per remaining horizon.

    Parameters
    ----------
    problem : RGOCP
        The open-loop problem (linear dynamics); its ``target`` is the prior set at ``T_f`` and
        its ``nominal_endpoint`` the prior estimate.
    body : RigidBody
        The target's dynamics with its nominal rate and rate radius (as the prior was built).
    initial : GeodesicBall
        The initial orientation ball.
    period : float
        Time between measurements, s: a multiple of ``dt`` that divides ``T_f``.
    model : MeasurementModel
        Must be tighter than the initial orientation uncertainty.
    grasp_point : array_like, shape (3,)
        Body frame, m.
    center : array_like, shape (3,) or (N+1, 3)
        Body-origin position on the grid ``dt * arange(N + 1)``, m.
    center_radius : float
        Position uncertainty of the body origin, m (not measured).
    samples : int
        Orientation samples of the measured tubes.
    solver : str
        A registry name (:func:`rgocp.ocp.available_backends`): ``qp:*`` builds
        :class:`~rgocp.ocp.QPRGOCP` with the facet containment (:data:`QP_DIRECTIONS`
        directions); ``conic:clarabel`` builds :class:`~rgocp.ocp.ConicRGOCP`, the exact
        containment straight to Clarabel; ``cvxpy:*`` builds :class:`~rgocp.ocp.ConvexRGOCP`
        with the problem's containment. The IPOPT baseline builds nothing once and is refused.
    enclosure : {"lifted", "prism", "polytope"}
        Of the measured tubes (:func:`~rgocp.online.measurement.measured_tube`).
    tube_options : dict
        Passed on to the tube function of the measured tubes.
    """

    def __init__(
        self,
        problem: RGOCP,
        body: RigidBody,
        initial: GeodesicBall,
        period: float,
        model: MeasurementModel,
        *,
        grasp_point: object,
        center: object = (0.0, 0.0, 0.0),
        center_radius: float = 0.0,
        samples: int = 50,
        solver: str = "qp:piqp",
        enclosure: str = "lifted",
        tube_options: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(problem, RGOCP) or not isinstance(problem.dynamics, LinearDynamics):
            raise InvalidInputError(
                "Expected `problem` to be an RGOCP with linear dynamics for the online loop."
            )
        if not isinstance(model, MeasurementModel):
            raise InvalidInputError(f"Expected `model` to be a MeasurementModel, got {model!r}.")
        if not isinstance(initial, GeodesicBall):
            raise InvalidInputError(f"Expected `initial` to be a GeodesicBall, got {initial!r}.")
        if enclosure not in ENCLOSURES:
            raise InvalidInputError(f"Expected `enclosure` in {ENCLOSURES}, got {enclosure!r}.")
        period = as_positive_float(period, "period")
        steps = period / problem.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise InvalidInputError(
                f"Expected `period` to be a multiple of dt = {problem.dt:g} s, got {period:g} s."
            )
        self.P = round(steps)
        if problem.N % self.P:
            raise InvalidInputError(
                f"Expected `period` to divide the horizon T_f = {problem.N * problem.dt:g} s, "
                f"got {period:g} s ({problem.N} steps are not a multiple of {self.P})."
            )
        if model.eps_R >= initial.radius:
            raise InvalidInputError(
                f"Expected `eps_R` smaller than the initial orientation uncertainty "
                f"{initial.radius:g} rad (a measurement must tell more than the prior), got "
                f"{model.eps_R:g} rad."
            )
        center = as_finite_array(center, "center")
        if center.shape == (3,):
            center = np.broadcast_to(center, (problem.N + 1, 3)).copy()
        if center.shape != (problem.N + 1, 3):
            raise InvalidInputError(
                f"Expected `center` to have shape (3,) or ({problem.N + 1}, 3), got {center.shape}."
            )
        self.problem, self.body, self.model, self.initial = problem, body, model, initial
        self.grasp_point = as_finite_array(grasp_point, "grasp_point", (3,))
        self.center = center
        self.center_radius = as_positive_float(center_radius, "center_radius", allow_zero=True)
        self.period, self.samples = period, as_positive_int(samples, "samples", 4)
        self.backend = get_backend(solver, argument="solver")
        if self.backend.family == "nlp":
            raise InvalidInputError(
                f"Expected `solver` to be a backend whose program is built once (qp:, conic: or "
                f"cvxpy:), got {self.backend.name!r}: the IPOPT baseline rebuilds at every solve."
            )
        self.solver, self.enclosure = self.backend.name, enclosure
        self.tube_options = dict(tube_options or {})
        self.programs: dict[tuple[int, int], Any] = {}
        self.Ad, self.Bd = problem.dynamics.discretize(problem.dt)
        self.pos = problem.position_indices
        self.momentum = momentum_ball(body, initial, body.omega, body.omega_radius)
        self.measurement_steps = list(range(self.P, problem.N, self.P))
        # The prior's certified orientation ball at the first measurement (drift bound).
        first = self.measurement_steps[0] if self.measurement_steps else problem.N
        t1 = first * problem.dt
        R = nominal_motion(body, initial.center, body.omega, [0.0, t1])
        radius = drift_radius(
            body, initial.radius, float(np.linalg.norm(body.omega)), body.omega_radius, [t1]
        )[0]
        self.prior_ball = drift_ball(R[-1], radius)
        start = self.P if self.measurement_steps else 0
        self.initial_result = self._solve(
            problem.N, start, problem.x0, problem.target, problem.nominal_endpoint
        )[0]
        r = self.initial_result
        self.initial_plan = (
            Plan(0, problem.x0, r.u_nominal, r.R_delta, start, problem.target)
            if r.certified
            else None
        )

    def open_loop(self) -> Any:
        """The open-loop plan: the whole horizon, offsets from step 0, the prior target."""
        p = self.problem
        return self._solve(p.N, 0, p.x0, p.target, p.nominal_endpoint)[0]

    # -- programs ----------------------------------------------------------------------------
    def _program(self, n: int, p: int, x: np.ndarray, target: TargetSet, endpoint: np.ndarray):
        key = (n, p)
        if key not in self.programs:
            base = dataclasses.replace(
                self.problem, N=n, x0=x, target=target, nominal_endpoint=endpoint, offset_start=p
            )
            family = self.backend.family
            if family == "qp":
                base = dataclasses.replace(base, containment="facets", directions=QP_DIRECTIONS)
                self.programs[key] = QPRGOCP(base, solver=self.solver)
            elif family == "conic":
                # Measured sets vary a little in their hull vertices: room for a few more.
                self.programs[key] = ConicRGOCP(
                    dataclasses.replace(base, containment="exact"), spare=16
                )
            else:
                self.programs[key] = ConvexRGOCP(base, solver=self.solver)
        return self.programs[key]

    def _solve(self, n: int, p: int, x, target, endpoint):
        """Solve the remaining-horizon problem; returns (result, solve ms, build ms)."""
        cached = (n, p) in self.programs
        start = perf_counter()
        try:
            program = self._program(n, p, x, target, endpoint)
        except InvalidInputError as exc:  # e.g. an offset window too short to move the end
            reason = f"not posed: {exc}"
            result = RGOCPResult.unsolved(self.problem, "infeasible", reason, "convex", "-")
            return result, 0.0, 1e3 * (perf_counter() - start)
        built = 0.0 if cached else 1e3 * (perf_counter() - start)
        result = program.solve(target=target, nominal_endpoint=endpoint, x0=x)
        return result, 1e3 * (perf_counter() - start) - built, built

    # -- plan geometry -------------------------------------------------------------------------
    def endpoint_map(self, plan: Plan, k: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Nominal final position (d,), constant-offset map ``G`` (d, m) and offset start (rel).

        For ``plan``'s tail from global step ``k`` (the planning model, exact discretisation).
        """
        u = plan.u[k - plan.start :]
        rel = max(plan.offset_start - (k - plan.start), 0)
        x = self._state_at(plan, k)
        for uk in u:
            x = self.Ad @ x + self.Bd @ uk
        return x[self.pos], self._G(len(u), rel), rel

    def _G(self, n: int, start: int) -> np.ndarray:
        G = np.zeros((self.Ad.shape[0], self.Bd.shape[1]))
        for _ in range(start, n):  # sum_{j >= start} A^{n-1-j} B
            G = self.Ad @ G + self.Bd
        return G[self.pos]

    def _state_at(self, plan: Plan, k: int) -> np.ndarray:
        x = plan.x0
        for uk in plan.u[: k - plan.start]:
            x = self.Ad @ x + self.Bd @ uk
        return x

    def _deferred_holds(self, plan: Plan, k: int, target: TargetSet) -> bool:
        """Whether ``plan``'s tail with the offset from ``k + P`` contains ``target`` (exact)."""
        n = self.problem.N - k
        if self.P >= n or plan.R <= 0:
            return False
        final, _, _ = self.endpoint_map(plan, k)
        try:
            pinv, pinv_norm = least_norm_map(self._G(n, self.P))
        except InvalidInputError:
            return False
        need = np.linalg.norm((target.vertices - final) @ pinv.T, axis=1) + target.pad * pinv_norm
        return bool(need.max() <= plan.R)

    # -- the loop ------------------------------------------------------------------------------
    def run(self, sensor: Any, plant: Plant) -> OnlineRun:
        """Intercept: measure with ``sensor(t) -> Measurement``, act on ``plant``.

        Raises
        ------
        InvalidInputError
            When the initial plan is not certified (:attr:`initial_result` says why).
        """
        p0 = self.problem
        N = p0.N
        if self.initial_plan is None:
            raise InvalidInputError(
                f"The initial plan is not certified ({self.initial_result.status}: "
                f"{self.initial_result.reason}); nothing to run."
            )
        run = OnlineRun(initial=self.initial_plan)
        plan, prior = self.initial_plan, self.prior_ball
        momenta = [self.momentum]
        estimate = np.asarray(p0.nominal_endpoint, dtype=float)
        offset: np.ndarray | None = None
        states, controls = [np.array(plant.state, dtype=float)], []
        if not self.measurement_steps:  # one plan for the whole horizon: final at once
            offset = self._final_offset(plan, 0, estimate)
        for k in range(N):
            if offset is None and k in self.measurement_steps:
                step, next_prior = self._cycle(k, sensor, plant, plan, prior, momenta, estimate)
                run.steps.append(step)
                plan = step.plan
                if step.mode != "model_violation":
                    prior, estimate = next_prior, step.estimate
                else:
                    run.model_violation = step.reason
                if step.mode in ("final", "kept_final", "model_violation"):
                    offset = self._final_offset(plan, k, estimate)
                    run.final_step = len(run.steps) - 1
                    if step.mode != "model_violation":
                        run.tolerance_m = final_tolerance(
                            self.body,
                            self.model,
                            (N - k) * p0.dt,
                            step.omega_norm,
                            self.grasp_point,
                            self.center_radius,
                        )
            j = k - plan.start
            u = plan.u[j].copy()
            if offset is not None and j >= plan.offset_start:
                u = u + plan.R * offset
            plant.apply(u)
            controls.append(u)
            states.append(np.array(plant.state, dtype=float))
        if not self.measurement_steps:
            run.tolerance_m = float(
                np.linalg.norm(plan.target.vertices - estimate, axis=1).max() + plan.target.pad
            )
        run.offset = offset
        run.states, run.controls = np.array(states), np.array(controls)
        return run

    def _final_offset(self, plan: Plan, k: int, estimate: np.ndarray) -> np.ndarray:
        final, G, _ = self.endpoint_map(plan, k)
        return reach_point(G, plan.R, estimate - final)

    def _cycle(self, k, sensor, plant, plan, prior, momenta, estimate):
        """One measurement: update the set, re-plan; returns the step and the next prior ball."""
        p0, P, N = self.problem, self.P, self.problem.N
        measurement: Measurement = sensor(k * p0.dt)
        start, start_cpu = perf_counter(), process_time()
        consistency, own = check_consistency(measurement, self.model, prior, momenta, self.body)
        omega_norm = float(np.linalg.norm(measurement.omega))
        n = N - k
        p = P if k + P < N else 0
        if not consistency.consistent:
            cycle = 1e3 * (perf_counter() - start)
            step = OnlineStep(
                measurement.t, k, "model_violation", "model_violation", consistency.reason,
                float("nan"), float("nan"), plan.R, cycle, cycle, 0.0, 0.0, plan, plan.target,
                estimate, omega_norm,
            )  # fmt: skip
            step.cycle_cpu_ms = 1e3 * (process_time() - start_cpu)
            return step, prior
        tube = measured_tube(
            self.body, measurement, self.model, [0.0, n * p0.dt], self.grasp_point,
            center=self.center[[k, N]], center_radius=self.center_radius, samples=self.samples,
            enclosure=self.enclosure, **self.tube_options,
        )  # fmt: skip
        target = tube.target_set(-1)
        # The measured nominal motion: the estimate at T_f and the certified ball at the next
        # measurement (the prior of the next consistency test).
        times = [0.0, p * p0.dt, n * p0.dt] if p else [0.0, n * p0.dt]
        nominal = nominal_motion(self.body, measurement.orientation, measurement.omega, times)
        radii = drift_radius(self.body, self.model.eps_R, omega_norm, self.model.eps_omega, times)
        new_estimate = self.center[N] + nominal[-1] @ self.grasp_point
        next_prior = drift_ball(nominal[1], radii[1]) if p else None
        tube_ms = 1e3 * (perf_counter() - start)
        x = np.array(plant.state, dtype=float)
        solve_ms = build_ms = 0.0
        mode, result = None, None
        for q in [p, 0] if p else [0]:
            result, solved_ms, built_ms = self._solve(n, q, x, target, new_estimate)
            solve_ms += solved_ms
            build_ms += built_ms
            if result.certified:
                mode = "replan" if q else "final"
                new_plan = Plan(k, x, result.u_nominal, result.R_delta, q, target)
                break
        if mode is None:
            if p and self._deferred_holds(plan, k, target):
                mode = "kept"
                new_plan = dataclasses.replace(plan, offset_start=k - plan.start + p)
            else:
                mode = "kept_final"
                new_plan = plan
        cycle = 1e3 * (perf_counter() - start)
        step = OnlineStep(
            measurement.t, k, mode, result.status, result.reason, float(radii[-1]),
            target.diameter, new_plan.R, cycle, tube_ms, solve_ms, build_ms, new_plan, target,
            new_estimate, omega_norm, tube,
        )  # fmt: skip
        step.cycle_cpu_ms = 1e3 * (process_time() - start_cpu)
        momenta.append(own)
        return step, next_prior

"""Independent verification of a solve: the certificate checked by simulation and Monte Carlo.

Nothing here reuses the optimisation's formulas. The chaser is simulated with scipy's
``solve_ivp`` on its continuous-time vector field, ``points`` outputs per control interval, and the
target's uncertainty is sampled and propagated with ``solve_ivp`` too:

- **witnesses**: for every target point of the containment (the hull vertices of the target set,
  or its outer polytope's vertices for the sampled form) the control ``u* + R s_i`` of its
  witness offset (``|s_i| <= 1``) must drive the chaser there; for linear dynamics, every point of
  the padded set must have a least-norm offset of norm <= 1 on the *simulated* endpoint map;
- **the control set**: random offsets (one per step for ``offsets="per_step"``, else one for the
  horizon; half on the unit sphere) give controls that must respect the control limit, the
  velocity limit at every sample time, the state box, the RTC speed bound between samples, and
  every obstacle at every fine time. For linear dynamics the step responses are simulated one
  unit offset at a time, every limit (each obstacle too) is evaluated at its exact worst case
  over the whole set from them (on a grid, its largest refined in continuous time on the
  simulation's dense output), and the worst-case controls themselves are simulated;
- **the target**: random initial orientations (uniform in the ball and on its boundary) and rates
  propagated to ``T_f`` must put the grasp point inside the target set and be reached: by a
  least-norm offset ``|s| <= 1`` on the simulated endpoint map (linear dynamics), or as convex
  combinations of freshly simulated endpoints of the sampled controls (an LP, otherwise).

For :class:`~rgocp.dynamics.LinearDynamics` the step responses and the nominal come from the
matrix exponential (:class:`ExactResponses`), not an integrator: their worst cases, the control
limit and the nominal endpoint are held to rounding only (:func:`rounding_tolerance`, relative to
each limit's scale), so a limit edited 1e-7 inside the answer's worst case is refused by verify
itself; the ``solve_ivp`` simulations keep ``tolerance`` (1e-6 by default). A result document
is checked against what it claims, then verified here, by :mod:`rgocp.verify_document`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import linprog

from .checks import as_positive_int
from .dynamics import Dynamics, LinearDynamics, RigidBody
from .errors import SolverError
from .geometry import GeodesicBall, so3
from .ocp import RGOCP, RGOCPResult
from .ocp.certificate import ENDPOINT_ALLOWANCE
from .reach import TargetTube

__all__ = ["Check", "Verification", "simulate", "verify"]

#: Simulated outputs per interval of the step responses, for the exact worst cases over the
#: control set between samples (HCW's velocity peaks inside an interval).
BETWEEN = 16


@dataclass(frozen=True)
class Check:
    """One verified property: ``value`` compared with ``limit``.

    ``checked`` False marks a claim verify cannot check (``ok`` is then False too): it is
    listed as unchecked, never counted as verified.
    """

    name: str
    value: float
    limit: float
    ok: bool
    detail: str = ""
    checked: bool = True


def unchecked(name: str, why: str) -> Check:
    """A claim verify cannot check, and why."""
    return Check(name, float("nan"), float("nan"), False, why, checked=False)


@dataclass(frozen=True)
class Verification:
    """The checks of :func:`verify`; ``verified`` only when every checked one holds.

    ``slacks`` are verify's own worst relative slacks per limit family (linear dynamics only;
    the measures of :func:`~rgocp.ocp.certificate.limit_excess`), for the document's
    ``certificate.recheck_slack``.
    """

    checks: tuple[Check, ...]
    slacks: tuple[tuple[str, float], ...] = ()

    @property
    def verified(self) -> bool:
        return all(c.ok for c in self.checks if c.checked)

    def format(self) -> str:
        """A plain-text table, one check a line."""
        width = max(len(c.name) for c in self.checks)
        lines = []
        for c in self.checks:
            if not c.checked:
                lines.append(f"{'--':4}  {c.name:<{width}}  unchecked: {c.detail}")
                continue
            lines.append(
                f"{'ok' if c.ok else 'FAIL':4}  {c.name:<{width}}  {c.value:.3e}  "
                f"(limit {c.limit:.3e})" + (f"  {c.detail}" if c.detail else "")
            )
        skipped = sum(not c.checked for c in self.checks)
        if skipped:
            lines.append(f"unchecked: {skipped} claim(s), marked --, neither verified nor failed")
        lines.append(f"verified: {'yes' if self.verified else 'NO'}")
        return "\n".join(lines)


def simulate(
    dynamics: Dynamics,
    x0: np.ndarray,
    controls: np.ndarray,
    dt: float,
    points: int = 100,
    rtol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories under piecewise-constant controls by ``solve_ivp`` on the vector field.

    Parameters
    ----------
    dynamics : Dynamics
    x0 : ndarray, shape (n,)
    controls : ndarray, shape (K, N, m)
    dt : float
        Control interval, s.
    points : int
        Output points per interval.
    rtol : float
        Relative tolerance of the integrator (absolute: ``1e-3 rtol``).

    Returns
    -------
    times : ndarray, shape (N points + 1,)
    states : ndarray, shape (K, N points + 1, n)
    """
    K, N, _ = controls.shape
    n = dynamics.n_state
    x = np.broadcast_to(x0, (K, n)).reshape(-1).copy()
    fine = np.linspace(0.0, dt, points + 1)
    times = np.empty(N * points + 1)
    # Filled in place in solve_ivp's layout (state, time): each interval is one contiguous copy,
    # not a transposition, and no copy of the whole follows. Returned as a (K, T, n) view.
    states = np.empty((K, n, N * points + 1))
    times[0], states[:, :, 0] = 0.0, x.reshape(K, n)
    for k in range(N):
        sol = solve_ivp(
            dynamics.held_field(controls[:, k]), (0.0, dt), x, method="DOP853", t_eval=fine,
            rtol=rtol, atol=1e-3 * rtol,
        )  # fmt: skip
        _integrated(sol, k)
        span = slice(k * points + 1, (k + 1) * points + 1)
        times[span] = k * dt + fine[1:]
        states[:, :, span] = sol.y.reshape(K, n, points + 1)[:, :, 1:]
        x = sol.y[:, -1].copy()
    return times, np.moveaxis(states, 2, 1)


def _integrated(sol: Any, k: int) -> None:
    """Raise :class:`~rgocp.errors.SolverError` unless ``solve_ivp`` reached the end of interval
    ``k`` (it stops short when the states overflow or the step size underflows)."""
    if sol.status != 0:
        raise SolverError(
            f"Expected the verification's simulation to integrate control interval {k}, "
            f"but solve_ivp stopped: {sol.message}"
        )


def verify(
    tube: TargetTube,
    body: RigidBody,
    orientation: GeodesicBall,
    problem: RGOCP,
    result: RGOCPResult,
    *,
    samples: int = 10_000,
    controls: int = 1000,
    lp_samples: int = 100,
    points: int = 100,
    seed: int = 0,
    tolerance: float = 1e-6,
) -> Verification:
    """Check a solved RG-OCP independently (see the module docstring).

    Parameters
    ----------
    tube, body, orientation : the target: its tube, dynamics and initial orientation ball.
    problem, result : the RG-OCP and its solution.
    samples : int
        Target realisations for the Monte Carlo (a quarter on the ball's boundary).
    controls : int
        Random controls from the control set (half with offsets on the unit sphere).
    lp_samples : int
        Target realisations written as convex combinations of simulated endpoints (nonlinear
        dynamics only).
    points : int
        Simulation outputs per control interval.
    seed : int
        Seed of every random draw (the same input gives the same report).
    tolerance : float
        Slack on equalities and limits of the ``solve_ivp`` simulations, in their units (m,
        m/s, N); the exact (expm) checks of linear dynamics take :func:`rounding_tolerance`.
    """
    samples = as_positive_int(samples, "samples")
    controls = as_positive_int(controls, "controls")
    lp_samples = as_positive_int(lp_samples, "lp_samples")
    points = as_positive_int(points, "points")
    rng = np.random.default_rng(seed)
    p = problem
    pos = p.position_indices
    checks: list[Check] = []
    u, R, S = result.u_nominal, result.R_delta, result.directions
    m = u.shape[1]
    active = np.arange(p.N) >= p.offset_start  # steps whose control carries the offset
    linear = bool(getattr(p.dynamics, "is_linear", False))
    # LinearDynamics: responses by the matrix exponential, so the worst cases are exact up to
    # rounding and are held to rounding_tolerance(p), relative to each limit's scale; else
    # (simulated by solve_ivp) to `tolerance`.
    exact = isinstance(p.dynamics, LinearDynamics)
    rel = rounding_tolerance(p) if exact else 0.0

    def allowed(scale: float) -> float:
        """The slack a worst case may show over a limit of size ``scale``."""
        return rel * max(abs(scale), 1.0) if exact else tolerance

    _, nominal = simulate(p.dynamics, p.x0, u[None], p.dt, 1)
    nominal = nominal[0]

    # Witness controls of the containment's target points.
    targets = p.target_vertices if result.containment == "sampled" else p.target.vertices
    offsets = result.witnesses if result.witnesses is not None else result.Lambda @ S
    norm = float(np.linalg.norm(offsets, axis=1).max())
    checks.append(Check("largest witness offset |s|", norm, 1.0, norm <= 1.0 + tolerance))
    witness = u[None] + R * offsets[:, None, :] * active[None, :, None]
    at_witness = len(checks)  # their endpoint error, from the one simulation of every control

    if linear:
        responses = ExactResponses(p, u) if exact else StepResponses(p, u)  # at any time
        at_samples, steps = responses.at(p.dt * np.arange(p.N + 1))  # steps (N+1, N, n, m)
        if exact:
            nominal = at_samples
        G_end = steps[-1, active][:, pos].sum(axis=0)  # (d, m): constant-offset endpoint map
        pinv = np.linalg.pinv(G_end)
        final = nominal[-1, pos]
        pad = p.target.pad
        padded_need = None
        if pad > 0 and R > 0:
            need = largest_offset_on_balls((p.target.vertices - final) @ pinv.T / R, pinv / R, pad)
            padded_need = need
            checks.append(
                Check(
                    "largest offset reaching the padded target",
                    need,
                    1.0,
                    need <= 1.0 + tolerance,
                    "the least-norm offset's maximum over each pad ball (an upper bound, "
                    "exact to rounding)",
                )
            )

    # Random controls of the set, simulated finely (plus, for linear dynamics, the worst cases).
    # Constant offsets reach the set's extremes (the sampled directions among them); per-step
    # ones, for a per-step set, explore what a constant offset cannot.
    s = rng.normal(size=(controls, p.N, m))
    # The control set the result guarantees (a nonlinear certificate covers constant offsets).
    constant = np.arange(controls) < (controls if result.offsets == "constant" else controls // 2)
    s[constant] = s[constant][:, :1]
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    s[1::2] *= rng.random((len(s[1::2]), p.N, 1)) ** (1 / m)  # every other one inside the ball
    s[1::2][constant[1::2]] = s[1::2][constant[1::2]][:, :1]
    s = np.concatenate([s, np.broadcast_to(S[:, None, :], (len(S), p.N, m))])
    U = [u[None] + R * s * active[None, :, None], witness]
    if linear:
        worst_controls, worst_values = _worst_cases(p, u, R, result.offsets, responses)
        U.append(worst_controls)
        how = (
            f"{'expm' if exact else 'simulated'} step responses, {BETWEEN} points per "
            "interval, refined"
        )
    U = np.concatenate(U)
    if p.control_set == "box":
        largest = float(np.abs(u).max() + R)
    else:
        largest = float(np.linalg.norm(u, axis=1).max() + R)
    # An exact formula of (u*, R): rounding only, whatever the dynamics.
    control_allowed = rounding_tolerance(p) * max(p.u_max, 1.0)
    checks.append(
        Check(
            "largest control over the set (N)",
            largest,
            p.u_max,
            largest <= p.u_max + control_allowed,
            f"allowed {control_allowed:.1e} N (rounding)",
        )
    )
    own = {"control": (largest - p.u_max) / p.u_max}
    times, X = simulate(p.dynamics, p.x0, U, p.dt, points)
    ends = X[len(s) : len(s) + len(witness), -1][:, pos]
    error = float(np.linalg.norm(ends - targets, axis=1).max())
    checks.insert(
        at_witness, Check("witness endpoint error (m)", error, tolerance, error <= tolerance)
    )
    if p.v_max is not None:
        vel = p.dynamics.velocity_indices
        # In blocks of trajectories, as _largest_speed: the same maximum, no 56 MB copy.
        v = float(np.max([np.abs(X[k : k + 32][:, :, vel]).max() for k in range(0, len(X), 32)]))
        checks.append(
            Check(
                "largest velocity of the simulated controls (m/s)",
                v,
                p.v_max,
                v <= p.v_max + tolerance,
                f"{points} points per interval, the worst-case controls among them",
            )
        )
        if linear:
            v = worst_values["v_max"]
            checks.append(
                Check(
                    "worst velocity over the whole set (m/s)",
                    v,
                    p.v_max,
                    v <= p.v_max + allowed(p.v_max),
                    f"{how}, allowed {allowed(p.v_max):.1e}",
                )
            )
            own["velocity"] = (v - p.v_max) / p.v_max
    speed_limit = p.speed_bound()
    if speed_limit is not None:
        speed = _largest_speed(X, times, pos)
        checks.append(
            Check(
                "largest speed between samples (m/s)",
                speed,
                speed_limit,
                speed <= speed_limit + tolerance,
                "the RTC's bound L",
            )
        )
    # Linear answers hold their state bounds at every time; the nonlinear formulations impose
    # them at the samples only.
    states, when = (X, "at every fine time") if linear else (X[:, ::points], "at samples")
    for bound, sign, name in ((p.state_upper, 1.0, "upper"), (p.state_lower, -1.0, "lower")):
        if bound is not None:
            excess = float(np.nanmax(sign * (states - bound)))
            checks.append(
                Check(f"state {name} bound excess {when}", excess, 0.0, excess <= tolerance)
            )
            if linear and f"state_{name}" in worst_values:
                excess = worst_values[f"state_{name}"]
                scale = float(np.abs(bound[np.isfinite(bound)]).max())
                checks.append(
                    Check(
                        f"worst state {name} bound excess over the whole set (m or m/s)",
                        excess,
                        0.0,
                        excess <= allowed(scale),
                        f"{how}, allowed {allowed(scale):.1e}",
                    )
                )
                relative = worst_values[f"state_{name} relative"]
                own["state"] = max(own.get("state", -np.inf), relative)
    for k, obstacle in enumerate(p.obstacles):
        clearance = float(-(X[:, :, pos] @ obstacle.normal + obstacle.offset).max())
        checks.append(
            Check(
                f"obstacle {k} clearance at every fine time (m)",
                clearance,
                0.0,
                clearance >= -tolerance,
            )
        )
        if linear:
            clearance = -worst_values[f"obstacle {k}"]
            scale = abs(obstacle.offset)
            checks.append(
                Check(
                    f"worst obstacle {k} clearance over the whole set (m)",
                    clearance,
                    0.0,
                    clearance >= -allowed(scale),
                    f"{how}, allowed {allowed(scale):.1e}",
                )
            )
            semi_major = 0.5 * p.speed_bound() * p.dt  # the re-check's scale of this row
            relative = -clearance / max(1.0, semi_major)
            own["obstacles"] = max(own.get("obstacles", -np.inf), relative)
    endpoint = float(np.abs(nominal[-1, pos] - p.nominal_endpoint).max())
    # The re-check's own allowance for this row (delta_nom may be 0), plus rounding.
    gap_allowed = ENDPOINT_ALLOWANCE + allowed(p.delta_nom) if exact else tolerance
    checks.append(
        Check(
            "nominal endpoint gap (m)",
            endpoint,
            p.delta_nom,
            endpoint <= p.delta_nom + gap_allowed,
            f"allowed {gap_allowed:.1e}" + (" (expm)" if exact else ""),
        )
    )
    own["endpoint"] = (endpoint - p.delta_nom - ENDPOINT_ALLOWANCE) / max(p.delta_nom, 1e-3)

    # The target's uncertainty, propagated independently.
    grasp = _target_grasp_points(tube, body, orientation, samples, rng)
    inside = float(np.mean(p.target.contains(grasp)))
    checks.append(
        Check(
            "target realisations inside the target set",
            inside,
            1.0,
            inside == 1.0,
            f"{samples} realisations",
        )
    )
    checks.extend(_pad_check(p.target, grasp))
    if linear:
        need = float(np.linalg.norm((grasp - final) @ pinv.T, axis=1).max() / max(R, 1e-300))
        checks.append(
            Check(
                "largest offset reaching a realisation",
                need,
                1.0,
                need <= 1.0 + tolerance,
                f"least norm on the simulated endpoint map, {samples} realisations",
            )
        )
    elif result.containment == "sampled":
        _, ends = simulate(p.dynamics, p.x0, u[None] + R * S[:, None, :], p.dt, 1)
        ends = ends[:, -1][:, pos]
        count = min(lp_samples, samples)
        reached = sum(_in_hull(point, ends) for point in grasp[:count])
        checks.append(
            Check(
                "realisations in the hull of simulated endpoints",
                reached / count,
                1.0,
                reached == count,
                f"LP on {count} realisations",
            )
        )
    else:
        count = min(lp_samples, samples)
        s_found, residual = _newton_offsets(p, u, R, grasp[:count], active)
        need = float(np.linalg.norm(s_found, axis=1).max())
        checks.append(
            Check(
                "largest offset reaching a realisation",
                need,
                1.0,
                need <= 1.0 + tolerance and residual <= tolerance,
                f"Newton on the simulated endpoint map, {count} realisations, "
                f"residual {residual:.1e} m",
            )
        )
    # Own slacks only where the measure is the re-check's: linear dynamics, and the containment
    # only in the exact form (the least-norm offset of the padded target, sampled).
    if not linear:
        own = {}
    elif result.containment == "exact" and padded_need is not None:
        own["containment"] = padded_need - 1.0
    return Verification(tuple(checks), tuple(sorted(own.items())))


def largest_offset_on_balls(c: np.ndarray, Q: np.ndarray, radius: float) -> float:
    r"""An upper bound, tight to rounding, of ``max_k max_{|d| <= radius} |c_k + Q d|``.

    The least-norm constant offset that moves the nominal endpoint to a vertex ``v_k`` moved
    by ``d`` is ``c_k + Q d`` (``c_k = G^+ (v_k - x_end) / R``, ``Q = G^+ / R``), so this is
    the largest offset any point of the padded target needs. Sampling the pad spheres gives
    a lower estimate only (1000 points read 0.994 where the exact value is 1.005, rt-gate33),
    so verify bounds it from above.

    1. With ``Q^T Q = V diag(lambda) V^T`` and ``b = V^T Q^T c``, ``|c + Q d|^2 = |c|^2 + 2 b.y
       + sum_i lambda_i y_i^2`` for ``y = V^T d``, ``|y| = |d|``.
    2. For every ``mu >= lambda_max`` and ``|y| <= radius`` (Lagrangian duality of the trust
       region problem): ``2 b.y + sum lambda_i y_i^2 <= 2 b.y + sum lambda_i y_i^2 + mu
       (radius^2 - |y|^2) <= mu radius^2 + sum_i b_i^2 / (mu - lambda_i)``, the maximum over
       ``y`` of a concave quadratic (a term with ``b_i = 0`` is 0, also at ``mu = lambda_i``).
       So ``g(mu) = mu radius^2 + sum b_i^2 / (mu - lambda_i)`` bounds the maximum at every
       such ``mu``: no step below needs to be exact for the bound to hold.
    3. ``g`` is convex with ``g'(mu) = radius^2 - sum b_i^2 / (mu - lambda_i)^2`` increasing;
       its minimiser lies in ``[lambda_max, lambda_max + |b| / radius]`` (``g' >= 0`` at the
       right end). Bisection keeps the right end ``mu_hi`` where ``g' >= 0``; ``g(mu_hi)``
       exceeds ``min g`` by at most ``g'``'s integral over the last interval. At the
       minimiser ``min g`` is the maximum itself (strong duality of the trust region
       problem, the hard case ``b_max = 0`` included, where the minimiser is
       ``lambda_max``).
    4. Fails where ``eigh`` puts ``lambda_max`` below its true value: by rounding only, far
       below verify's tolerance.

    Parameters
    ----------
    c : ndarray, shape (K, m)
        The least-norm offsets of the vertices.
    Q : ndarray, shape (m, d)
        Their change per unit move of a vertex, 1 / m.
    radius : float
        The pad, m.
    """
    lam, V = np.linalg.eigh(Q.T @ Q)
    b = c @ Q @ V  # (K, d)
    top = float(lam[-1])
    lo = np.full(len(c), top)
    hi = top + np.maximum(np.linalg.norm(b, axis=1) / radius, 1e-300 + 1e-15 * max(top, 1.0))

    def slope(mu: np.ndarray) -> np.ndarray:
        return radius**2 - np.sum(b**2 / (mu[:, None] - lam[None]) ** 2, axis=1)

    with np.errstate(divide="ignore", invalid="ignore"):  # mid at lambda_max: not a right end
        for _ in range(60):  # halves [lo, hi]: 60 halvings reach rounding of lambda_max
            mid = 0.5 * (lo + hi)
            right = slope(mid) >= 0
            hi, lo = np.where(right, mid, hi), np.where(right, lo, mid)
    g = hi * radius**2 + np.sum(b**2 / (hi[:, None] - lam[None]), axis=1)  # hi > lambda_max
    return float(np.sqrt(np.max(np.sum(c**2, axis=1) + g)))


def rounding_tolerance(p: RGOCP) -> float:
    """The relative slack of verify's exact (expm) worst cases over a limit: rounding only.

    1. scipy's ``expm`` (scaling and squaring with a Pade approximant) of ``[[A, B], [0, 0]]
       tau`` is accurate to a few ``eps`` (2.2e-16) relative for the small ``|A tau|`` of a
       control interval; a sample state or step response is a chain of at most ``N + 1``
       products of ``n x n`` matrices, each adding at most ``n eps`` relative to the product
       of its factors' magnitudes ``|Phi| |x|`` (not to its result: cancellation is not
       covered).
    2. Assumption: every such magnitude is at most the limit's scale (the larger of the limit
       and 1, in its unit: N, m/s, m). A worst case is a sum of at most ``N m + 1`` terms (the
       nominal and the dual norms of the responses), so its rounding is at most ``(N m + 1)
       (N + 1) n eps`` times that scale. The tolerance is 16 times this bound: about 6e-11 for
       the paper's N = 30.
    3. Where the assumption fails (positions of kilometres feeding a velocity row through
       ``Phi_vx``, a long horizon of an unstable model) the computed worst case can be off by
       more than the tolerance in either direction: a correct answer can be refused, and an
       excess smaller than that rounding can pass. Rounding is two-sided; nothing here is
       fail-closed by itself.
    4. Not covered at all: where in time verify looks. Its worst cases between samples are
       values at grid points refined by a bounded search (:func:`_refine`), attained by
       controls of the set, so lower estimates of the continuous-time worst case; an excess
       narrower than the grid can be missed. The upper bound between samples is the gate's
       re-check (:mod:`~rgocp.ocp.between_samples`), which verify compares with
       ``certificate.recheck_slack``; verify's own points only ever refuse.
    """
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    return 16.0 * (N * m + 1) * (N + 1) * n * np.finfo(float).eps


class ExactResponses:
    """:class:`StepResponses` for :class:`~rgocp.dynamics.LinearDynamics`, by ``expm``.

    Within interval ``k``, ``x(t_k + tau) = Phi(tau) x_k + Gam(tau) u_k`` with ``[Phi, Gam]``
    the top rows of ``expm([[A, B], [0, 0]] tau)``; a unit offset at step ``j < k`` moves
    ``x_k`` by ``H_k[j] = Phi(dt)^(k-1-j) Gam(dt)`` and the state by ``Phi(tau) H_k[j]``, one
    at step ``k`` by ``Gam(tau)``. No integration error: only rounding
    (:func:`rounding_tolerance`).

    Parameters
    ----------
    p : RGOCP
    u : ndarray, shape (N, m)
    """

    def __init__(self, p: RGOCP, u: np.ndarray) -> None:
        from scipy.linalg import expm

        N, m = u.shape
        n = p.dynamics.n_state
        self.N, self.m, self.n, self.dt, self.u = N, m, n, p.dt, u
        self._block = np.zeros((n + m, n + m))
        self._block[:n, :n], self._block[:n, n:] = p.dynamics.A, p.dynamics.B
        self._expm = expm
        Phi, Gam = self._flow(p.dt)
        x = np.empty((N + 1, n))
        H = np.zeros((N + 1, N, n, m))  # H[k, j]: the sample state k's response to step j
        x[0] = p.x0
        for k in range(N):
            x[k + 1] = Phi @ x[k] + Gam @ u[k]
            H[k + 1, :k] = np.einsum("ab,jbm->jam", Phi, H[k, :k])
            H[k + 1, k] = Gam
        self._x, self._H = x, H

    def _flow(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        E = self._expm(self._block * tau)
        return E[: self.n, : self.n], E[: self.n, self.n :]

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`StepResponses.at`: the nominal (T, n) and ``H[t, j]`` (T, N, n, m)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        piece = np.clip((times // self.dt).astype(int), 0, self.N - 1)
        nominal = np.empty((len(times), self.n))
        H = np.zeros((len(times), self.N, self.n, self.m))
        for i, (k, t) in enumerate(zip(piece, times, strict=True)):
            Phi, Gam = self._flow(t - k * self.dt)
            nominal[i] = Phi @ self._x[k] + Gam @ self.u[k]
            H[i, :k] = np.einsum("ab,jbm->jam", Phi, self._H[k, :k])
            H[i, k] = Gam
        return nominal, H


def _largest_speed(X: np.ndarray, times: np.ndarray, pos: Any, block: int = 32) -> float:
    """The largest speed of the simulated trajectories X (K, T, n), m/s, by finite differences.

    ``np.gradient`` along time (second-order central differences, one-sided at the ends), in
    blocks of ``block`` trajectories: each trajectory's differences are its own, so the maximum
    is the same number as on the whole array, at half the time (a block fits the cache; the
    whole position array of the demo's 782 trajectories is 56 MB).
    """
    blocks = [
        np.linalg.norm(np.gradient(X[start : start + block, :, pos], times, axis=1), axis=2).max()
        for start in range(0, len(X), block)
    ]
    return float(np.max(blocks))  # NaN, if any, carries through (the check then fails)


def _newton_offsets(
    p: RGOCP,
    u: np.ndarray,
    R: float,
    points: np.ndarray,
    active: np.ndarray,
    iterations: int = 8,
    step: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """Constant offsets ``s`` with ``E(s) = y`` for each point, by Newton on the simulated map.

    ``E(s)`` is the simulated end position of ``u + R s`` (the offset on the active steps); its
    Jacobian comes from forward differences of simulations. Returns the offsets (K, m) and the
    largest endpoint residual, m.
    """
    pos = p.position_indices
    K, m = len(points), u.shape[1]
    s = np.zeros((K, m))
    eye = np.vstack([np.zeros(m), step * np.eye(m)])  # (m+1, m)

    def ends(offsets: np.ndarray) -> np.ndarray:
        controls = u[None] + R * offsets[:, None, :] * active[None, :, None]
        return simulate(p.dynamics, p.x0, controls, p.dt, 1)[1][:, -1][:, pos]

    residual = np.inf
    for _ in range(iterations):
        probe = ends((s[:, None, :] + eye[None]).reshape(-1, m)).reshape(K, m + 1, -1)
        error = probe[:, 0] - points
        residual = float(np.linalg.norm(error, axis=1).max())
        if residual <= 1e-10:
            break
        jacobian = np.swapaxes(probe[:, 1:] - probe[:, :1], 1, 2) / step  # (K, d, m)
        s = s - np.einsum("kmd,kd->km", np.linalg.pinv(jacobian), error)
    residual = float(np.linalg.norm(ends(s) - points, axis=1).max())
    return s, residual


class StepResponses:
    """The nominal and the response to a unit offset at each step, simulated, at any time.

    Linear dynamics only (the response is the same for every amplitude). One ``solve_ivp``
    run per interval (DOP853 with its dense output, ``rtol`` 1e-10) for the nominal and for
    the nominal plus each unit impulse; :meth:`at` evaluates them at any times, so a worst
    case found on a grid is refined in continuous time (:func:`_refine`).

    Parameters
    ----------
    p : RGOCP
    u : ndarray, shape (N, m)
    """

    def __init__(self, p: RGOCP, u: np.ndarray, rtol: float = 1e-10) -> None:
        N, m = u.shape
        impulses = np.repeat(u[None], N * m + 1, axis=0)
        for j in range(N):
            impulses[j * m : (j + 1) * m, j] += np.eye(m)
        self.N, self.m, self.n, self.dt = N, m, p.dynamics.n_state, p.dt
        K = len(impulses)
        x = np.broadcast_to(p.x0, (K, self.n)).reshape(-1).copy()
        self._pieces = []
        for k in range(N):
            sol = solve_ivp(
                p.dynamics.held_field(impulses[:, k]), (0.0, p.dt), x, method="DOP853",
                dense_output=True, rtol=rtol, atol=1e-3 * rtol,
            )  # fmt: skip
            _integrated(sol, k)
            self._pieces.append(sol.sol)
            x = sol.y[:, -1].copy()

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal (T, n) and ``H[t, j]`` (T, N, n, m), the states' response at time ``t``
        to a unit offset at step ``j`` (zero before ``t_j``), at ``times`` (T,), s."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        piece = np.clip((times // self.dt).astype(int), 0, self.N - 1)
        X = np.empty((len(times), self.N * self.m + 1, self.n))
        for k in np.unique(piece):
            rows = piece == k
            values = self._pieces[k](times[rows] - k * self.dt)  # (K n, T_k)
            X[rows] = values.T.reshape(-1, self.N * self.m + 1, self.n)
        nominal = X[:, -1]
        H = (X[:, :-1] - nominal[:, None]).reshape(len(times), self.N, self.m, self.n)
        return nominal, np.swapaxes(H, 2, 3)


def _refine(value_at: Any, t: float, half_width: float, horizon: float) -> tuple[float, float]:
    """The largest ``value_at(t')`` near a grid maximum ``t``, by bounded Brent search on
    ``[t - h, t + h]`` clipped to the horizon; never below the value at ``t`` itself."""
    from scipy.optimize import minimize_scalar

    lo, hi = max(0.0, t - half_width), min(horizon, t + half_width)
    found = minimize_scalar(
        lambda x: -value_at(x), bounds=(lo, hi), method="bounded",
        options={"xatol": 1e-9 * max(horizon, 1.0)},
    )  # fmt: skip
    best, where = value_at(t), t
    if -found.fun > best:
        best, where = -found.fun, float(found.x)
    return best, where


def _worst_cases(
    p: RGOCP,
    u: np.ndarray,
    R: float,
    offsets: str,
    responses: StepResponses,
) -> tuple[np.ndarray, dict[str, float]]:
    """The limits' exact worst cases over the control set, and the controls attaining them.

    For a row ``c`` at time ``t``, ``max c.(x(t) - x_nom(t)) = R sum_j |H[t, j]^T c|`` over
    per-step offsets (``R |sum_j H[t, j]^T c|`` for a constant one), attained by
    ``s_j = H[t, j]^T c / |H[t, j]^T c|`` (resp. the normalised sum). Rows: the velocity
    components, the state bounds and each obstacle's ``normal . position + offset``, found on
    :data:`BETWEEN` points per interval and the five largest (velocities) or three largest
    (each bound, each obstacle) refined in continuous time near their grid point
    (:func:`_refine`: a 16-point grid misses up to 4e-4 m/s of a fast gyroscopic chaser's
    peak), their attaining controls simulated.
    """
    active = np.arange(p.N) >= p.offset_start
    values: dict[str, float] = {}
    controls = []
    horizon, h = p.N * p.dt, p.dt / BETWEEN
    times = np.linspace(0.0, horizon, p.N * BETWEEN + 1)
    fine_nominal, fine = responses.at(times)
    fine = fine * active[None, :, None, None]

    def deviation(rows: np.ndarray) -> np.ndarray:
        """Worst deviation per unit R of rows ``H[t, j]^T e_c`` (..., N, m)."""
        if offsets == "per_step":
            return np.linalg.norm(rows, axis=-1).sum(axis=-1)
        return np.linalg.norm(rows.sum(axis=-2), axis=-1)

    def attaining(rows: np.ndarray, sign: float) -> np.ndarray:
        """The control of the set that attains ``sign * x_c`` at the worst, from its rows
        (N, m)."""
        if offsets == "per_step":
            s = rows / np.maximum(np.linalg.norm(rows, axis=1, keepdims=True), 1e-300)
        else:
            g = rows.sum(axis=0)
            s = np.broadcast_to(g / max(np.linalg.norm(g), 1e-300), u.shape)
        return u + sign * R * s * active[:, None]

    def rows_at(t: float, row: np.ndarray) -> tuple[float, np.ndarray]:
        """``row . x_nom(t)`` and ``H[t, j]^T row`` (N, m) for a state-space row (n,)."""
        nominal_t, H_t = responses.at(np.array([t]))
        return float(nominal_t[0] @ row), (row @ H_t[0]) * active[:, None]

    def refined(grid: np.ndarray, rows: np.ndarray, value: Any, sign: Any, count: int) -> float:
        """The largest of ``grid`` (C, T), its ``count`` largest refined in continuous time,
        where ``rows`` (C, n) are the state-space rows of the grid's lines, ``value(x_a, H_a,
        a)`` is line ``a``'s worst case and ``sign(x_a)`` the side it is attained on; appends
        the attaining controls."""
        best = float(grid.max())
        for a, k in zip(
            *np.unravel_index(np.argsort(grid, axis=None)[-count:], grid.shape), strict=True
        ):
            top, t = _refine(lambda x, a=a: value(*rows_at(x, rows[a]), a), times[k], h, horizon)
            best = max(best, top)
            x_a, H_a = rows_at(t, rows[a])
            controls.append(attaining(H_a, sign(x_a)))
        return best

    unit = np.eye(p.dynamics.n_state)

    if p.v_max is not None:
        vel = np.asarray(p.dynamics.velocity_indices)
        grid = np.abs(fine_nominal[:, vel]).T + R * deviation(np.moveaxis(fine[:, :, vel], 2, 0))
        values["v_max"] = refined(
            grid,
            unit[vel],
            lambda x_a, rows, a: abs(x_a) + R * float(deviation(rows)),
            lambda x_a: np.sign(x_a) or 1.0,
            5,
        )
    for bound, side, name in (
        (p.state_upper, 1.0, "state_upper"),
        (p.state_lower, -1.0, "state_lower"),
    ):
        comps = np.array([], int) if bound is None else np.flatnonzero(np.isfinite(bound))
        if comps.size:
            grid = side * (fine_nominal[:, comps].T - bound[comps, None]) + R * deviation(
                np.moveaxis(fine[:, :, comps], 2, 0)
            )
            values[name] = refined(
                grid,
                unit[comps],
                lambda x_a, rows, a, b=bound[comps], e=side: (
                    e * (x_a - b[a]) + R * float(deviation(rows))
                ),
                lambda x_a, e=side: e,
                3,
            )
            # Relative to max(1, |b|) per component, the re-check's measure of this family.
            scale = np.maximum(1.0, np.abs(bound[comps]))
            values[f"{name} relative"] = refined(
                grid / scale[:, None],
                unit[comps],
                lambda x_a, rows, a, b=bound[comps], e=side, c=scale: (
                    (e * (x_a - b[a]) + R * float(deviation(rows))) / c[a]
                ),
                lambda x_a, e=side: e,
                3,
            )
    pos = np.asarray(p.position_indices)
    for k, obstacle in enumerate(p.obstacles):
        row = np.zeros(p.dynamics.n_state)
        row[pos] = obstacle.normal
        grid = (fine_nominal @ row + obstacle.offset)[None] + R * deviation(
            np.einsum("tjnm,n->tjm", fine, row)[None]
        )
        values[f"obstacle {k}"] = refined(
            grid,
            row[None],
            lambda x_a, rows, a, b=obstacle.offset: x_a + b + R * float(deviation(rows)),
            lambda x_a: 1.0,
            3,
        )
    if not controls:
        return np.empty((0, *u.shape)), values
    return np.stack(controls), values


def _target_grasp_points(
    tube: TargetTube, body: RigidBody, ball: GeodesicBall, count: int, rng: np.random.Generator
) -> np.ndarray:
    """Grasp points at T_f of random target realisations, propagated by solve_ivp."""
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radius = ball.radius * rng.random(count) ** (1 / 3)
    radius[: count // 4] = ball.radius
    R0 = ball.center @ so3.exp(directions * radius[:, None])
    offsets = rng.normal(size=(count, 3))
    offsets *= (
        body.omega_radius
        * rng.random((count, 1)) ** (1 / 3)
        / np.linalg.norm(offsets, axis=1, keepdims=True)
    )
    w0 = body.initial_body_rates(R0, offsets)
    J = body.inertia
    J_inv = np.linalg.inv(J)

    def rhs(_: float, y: np.ndarray) -> np.ndarray:
        Rk = y[: 9 * count].reshape(count, 3, 3)
        w = y[9 * count :].reshape(count, 3)
        dR = Rk @ so3.hat(w)
        dw = -np.cross(w, w @ J.T) @ J_inv.T
        return np.concatenate([dR.ravel(), dw.ravel()])

    y0 = np.concatenate([R0.ravel(), w0.ravel()])
    T = float(tube.times[-1])
    sol = solve_ivp(rhs, (0.0, T), y0, method="DOP853", t_eval=[T], rtol=1e-11, atol=1e-12)
    R_final = sol.y[: 9 * count, -1].reshape(count, 3, 3)
    # The position uncertainty: uniform in the ball of the tube's translation radius.
    shift = rng.normal(size=(count, 3))
    shift *= (
        tube.translation_radius
        * rng.random((count, 1)) ** (1 / 3)
        / np.linalg.norm(shift, axis=1, keepdims=True)
    )
    return tube.translation[-1] + shift + R_final @ tube.grasp_point


def _pad_check(target: object, grasp: np.ndarray) -> list[Check]:
    """The certified pad against the bare sample hull's measured miss (the pad's price).

    The miss is ``max_a (max_truth a.y - max_k a.p_k)`` over 2000 directions of a sphere cover
    and the hull's facet normals: a lower estimate of the true miss from the spot check, so
    ``pad / miss`` is an upper estimate of the conservatism.
    """
    pads = getattr(target, "direction_pads", None)
    if pads is not None:
        return [_direction_pad_check(target, grasp)]
    pad = float(getattr(target, "pad", 0.0))
    if pad <= 0 or len(target.vertices) < 4:
        return []
    from scipy.spatial import ConvexHull, QhullError

    from .geometry.covers import sphere_cover

    vertices = target.vertices
    try:
        normals = ConvexHull(vertices).equations[:, :3]
    except QhullError:
        normals = np.zeros((0, 3))
    a = np.concatenate([sphere_cover(2000)[0], normals])
    miss = float(np.max((grasp @ a.T).max(axis=0) - (vertices @ a.T).max(axis=0)))
    ratio = f"{pad / miss:.1f}x the miss" if miss > 0 else "the samples' hull misses nothing"
    return [
        Check(
            "bare sample hull's miss within the certified pad (m)",
            miss,
            pad,
            miss <= pad,
            f"pad {1e3 * pad:.2f} mm, {ratio}",
        )
    ]


def _direction_pad_check(target: object, grasp: np.ndarray) -> Check:
    """Each certified per-direction pad ``m(a)`` (:mod:`~rgocp.reach.facet_pad`) against the
    realisations' miss ``max_truth a.y - h(a)`` in its own direction (the pads' price: the
    largest pad over the largest miss, an upper estimate of the conservatism)."""
    miss = (grasp @ target.directions.T).max(axis=0) - target.hull_support
    excess = float(np.max(miss - target.direction_pads))
    worst = float(miss.max())
    largest = float(target.direction_pads.max())
    ratio = f"{largest / worst:.1f}x the largest miss" if worst > 0 else "no miss"
    return Check(
        "realisations' miss in each direction within its certified pad (m)",
        excess,
        0.0,
        excess <= 0.0,
        f"{len(miss)} directions, largest pad {1e3 * largest:.2f} mm, {ratio}",
    )


def _in_hull(point: np.ndarray, vertices: np.ndarray) -> bool:
    """Whether ``point`` is a convex combination of ``vertices`` (an LP feasibility problem)."""
    M = len(vertices)
    A_eq = np.vstack([vertices.T, np.ones((1, M))])
    b_eq = np.concatenate([point, [1.0]])
    solution = linprog(np.zeros(M), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    return bool(solution.status == 0)

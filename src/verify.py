"""Independent verification of a solve: the certificate checked by simulation and Monte Carlo.

Nothing here reuses the optimisation's formulas. The chaser is simulated with scipy's
``solve_ivp`` on its continuous-time vector field, ``points`` outputs per control interval, and the
target's uncertainty is sampled and propagated with ``solve_ivp`` too:

- **witnesses**: for every target vertex ``y_i`` the control ``u_i = sum_j Lambda_ij (u* + R s_j)``
  (a convex combination of controls of the set, so itself in the set) must drive the chaser to
  ``y_i``;
- **the control set**: random offsets ``s`` in the unit ball (and on its sphere) give controls that
  must respect the control limit, the velocity limit at every sample time, the state box, the RTC
  speed bound between samples, and every obstacle at every fine time;
- **the target**: random initial orientations (uniform in the ball and on its boundary) and rates
  propagated to ``T_f`` must put the grasp point inside the target polytope, and a subset of them
  must be convex combinations of freshly simulated endpoints of the sampled controls (an LP).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import linprog

from .checks import as_positive_int
from .dynamics import Dynamics, RigidBody
from .geometry import GeodesicBall, so3
from .ocp import RGOCP, RGOCPResult
from .reach import TargetTube

__all__ = ["Check", "Verification", "simulate", "verify"]


@dataclass(frozen=True)
class Check:
    """One verified property: ``value`` compared with ``limit``."""

    name: str
    value: float
    limit: float
    ok: bool
    detail: str = ""


@dataclass(frozen=True)
class Verification:
    """The checks of :func:`verify`; ``verified`` only when every one holds."""

    checks: tuple[Check, ...]

    @property
    def verified(self) -> bool:
        return all(c.ok for c in self.checks)

    def format(self) -> str:
        """A plain-text table, one check a line."""
        width = max(len(c.name) for c in self.checks)
        lines = [
            f"{'ok' if c.ok else 'FAIL':4}  {c.name:<{width}}  {c.value:.3e}  (limit {c.limit:.3e})"
            + (f"  {c.detail}" if c.detail else "")
            for c in self.checks
        ]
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
    times, states = [np.zeros(1)], [x.reshape(K, 1, n)]
    for k in range(N):
        u = controls[:, k]

        def rhs(_: float, y: np.ndarray, u: np.ndarray = u) -> np.ndarray:
            return dynamics.field(y.reshape(K, n), u).reshape(-1)

        sol = solve_ivp(
            rhs, (0.0, dt), x, method="DOP853", t_eval=fine, rtol=rtol, atol=1e-3 * rtol
        )
        block = sol.y.T.reshape(points + 1, K, n).transpose(1, 0, 2)
        times.append(k * dt + fine[1:])
        states.append(block[:, 1:])
        x = block[:, -1].reshape(-1).copy()
    return np.concatenate(times), np.concatenate(states, axis=1)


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
        Target realisations written as convex combinations of simulated endpoints.
    points : int
        Simulation outputs per control interval.
    seed : int
        Seed of every random draw (the same input gives the same report).
    tolerance : float
        Slack on equalities and limits, in their units (m, m/s, N).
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

    # Witness controls of the target vertices.
    offsets = result.Lambda @ S  # (V, m): sum_j Lambda_ij s_j
    witness = u[None] + R * offsets[:, None, :]
    _, X = simulate(p.dynamics, p.x0, witness, p.dt, points)
    error = np.linalg.norm(X[:, -1][:, pos] - p.target_vertices, axis=1).max()
    checks.append(Check("witness endpoint error (m)", error, tolerance, error <= tolerance))

    # Random controls of the set, simulated finely.
    s = rng.normal(size=(controls, S.shape[1]))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    s[controls // 2 :] *= rng.random(controls - controls // 2)[:, None] ** (1 / S.shape[1])
    U = u[None] + R * s[:, None, :]
    if p.control_set == "box":
        largest = float(np.abs(U).max())
    else:
        largest = float(np.linalg.norm(U, axis=2).max())
    checks.append(Check("largest control (N)", largest, p.u_max, largest <= p.u_max + tolerance))
    times, X = simulate(p.dynamics, p.x0, np.concatenate([U, witness]), p.dt, points)
    at_samples = X[:, ::points]
    if p.v_max is not None:
        vel = p.dynamics.velocity_indices
        v = float(np.abs(at_samples[:, :, vel]).max())
        checks.append(
            Check("largest velocity at samples (m/s)", v, p.v_max, v <= p.v_max + tolerance)
        )
    speed_limit = p.speed_bound()
    if speed_limit is not None:
        velocity = np.gradient(X[:, :, pos], times, axis=1)
        speed = float(np.linalg.norm(velocity, axis=2).max())
        checks.append(
            Check(
                "largest speed between samples (m/s)",
                speed,
                speed_limit,
                speed <= speed_limit + tolerance,
                "the RTC's bound L",
            )
        )
    for bound, sign, name in ((p.state_upper, 1.0, "upper"), (p.state_lower, -1.0, "lower")):
        if bound is not None:  # imposed at the sample times, like the velocity limit
            excess = float(np.nanmax(sign * (at_samples - bound)))
            checks.append(
                Check(f"state {name} bound excess at samples", excess, 0.0, excess <= tolerance)
            )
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
    endpoint = float(np.abs(result.x_nominal[-1, pos] - p.nominal_endpoint).max())
    checks.append(
        Check(
            "nominal endpoint gap (m)", endpoint, p.delta_nom, endpoint <= p.delta_nom + tolerance
        )
    )

    # The target's uncertainty, propagated independently.
    grasp = _target_grasp_points(tube, body, orientation, samples, rng)
    polytope = tube.polytope(len(tube.times) - 1)
    inside = float(np.mean(polytope.contains(grasp)))
    checks.append(
        Check(
            "target realisations inside the polytope",
            inside,
            1.0,
            inside == 1.0,
            f"{samples} realisations",
        )
    )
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
    return Verification(tuple(checks))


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


def _in_hull(point: np.ndarray, vertices: np.ndarray) -> bool:
    """Whether ``point`` is a convex combination of ``vertices`` (an LP feasibility problem)."""
    M = len(vertices)
    A_eq = np.vstack([vertices.T, np.ones((1, M))])
    b_eq = np.concatenate([point, [1.0]])
    solution = linprog(np.zeros(M), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    return bool(solution.status == 0)


def verify_document(document: Mapping[str, Any], **options: Any) -> Verification:
    """Verify a ``result.json`` document: rebuild its scenario and check its solution."""
    from .results import load_solution
    from .scenario import target_body

    scenario, tube, problem, result = load_solution(document)
    body, orientation = target_body(scenario)
    return verify(tube, body, orientation, problem, result, **options)

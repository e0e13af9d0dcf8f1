"""Problems called ``INFEASIBLE`` whose RG-OCP has a feasible point written down here (rv34).

:meth:`rgocp.ocp.resolve.Program._finish` gives ``Status.INFEASIBLE`` ("no control set meets
every limit") on a solver's proof for its program, and its step 2 holds that every row other
than the allowance's (containment, obstacles, controls) is met by every answer of the RG-OCP.
Each case below is a program row that is stricter than the RG-OCP, with a point of the RG-OCP
checked in the test by its own arithmetic (no library internals): the facet containment is
inner to the reached ellipsoid; the obstacle rows keep a ball of radius ``L dt / 2`` about the
midpoint free, where the paper's RTC is the ellipsoid with the samples as foci inside it; the
containment is written for constant offsets, where ``offsets="per_step"`` reaches more (HCW).

They failed on main (the false claim, ``xfail(strict=True)`` there) and pass since the claim
needs the RG-OCP's necessary conditions proved infeasible (:mod:`rgocp.ocp.necessary`);
``test_necessary`` shows each fails again with the program's rows posed in their place.
"""

from __future__ import annotations

import numpy as np
from test_between_samples import _flow, _hcw

from rgocp.dynamics import HCW, DoubleIntegrator
from rgocp.geometry import TargetSet
from rgocp.ocp import RGOCP, solve
from rgocp.ocp.problem import Halfspace
from rgocp.status import Status


def _ball_target_problem(fraction: float, containment: str) -> tuple[RGOCP, float]:
    """A point mass from rest (5 steps of 1 s, ``|u|_2 <= 1`` N, 1 kg) and a ball target of
    radius ``fraction`` times what ``u_max`` reaches, ``g u_max``, ``g = T^2 / 2``."""
    N, dt, u_max = 5, 1.0, 1.0
    g = 0.5 * (N * dt) ** 2
    problem = RGOCP(
        dynamics=DoubleIntegrator(1.0),
        x0=np.zeros(6),
        N=N,
        dt=dt,
        u_max=u_max,
        target=TargetSet(np.zeros((1, 3)), fraction * u_max * g),
        nominal_endpoint=np.zeros(3),
        delta_nom=0.1,
        control_set="ball",
        containment=containment,
    )
    return problem, g


def test_the_ball_target_has_a_point_and_the_exact_form_finds_one():
    """The RG-OCP's point ``u* = 0``, ``R = 0.995``: a constant offset ``s = y / (R g)``,
    ``|s| <= 0.99 / 0.995 < 1``, reaches each point ``y`` of the target ball (radius ``0.99 g``);
    ``|u* + R s| <= R < u_max``. The exact containment certifies it (the control)."""
    problem, g = _ball_target_problem(0.99, "exact")
    R = 0.995
    y = np.random.default_rng(0).normal(size=(500, 3))
    y *= 0.99 * g / np.linalg.norm(y, axis=1, keepdims=True)
    s = y / (R * g)
    assert np.linalg.norm(s, axis=1).max() < 1.0 and R < problem.u_max
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.status == Status.OPTIMAL and result.certified, result.reason


def test_the_default_facet_containment_does_not_call_it_infeasible():
    """The same problem with the default ``containment="facets"``: main says INFEASIBLE ("u_max
    rises by 0.003187 N"), though the point above meets every row of the RG-OCP."""
    problem, _ = _ball_target_problem(0.99, "facets")
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.status != Status.INFEASIBLE, result.reason


def _corridor(half_width: float) -> RGOCP:
    """A straight run along x at 0.9 m/s between walls ``|y| <= half_width``, v_max = 1 m/s."""
    N, dt = 4, 1.0
    end = np.array([0.9 * N * dt, 0.0, 0.0])
    walls = (Halfspace([0, 1, 0], -half_width), Halfspace([0, -1, 0], -half_width))
    return RGOCP(
        dynamics=DoubleIntegrator(1.0),
        x0=np.array([0, 0, 0, 0.9, 0, 0.0]),
        N=N,
        dt=dt,
        u_max=1.0,
        target=TargetSet(end[None], 1e-3),
        nominal_endpoint=end,
        delta_nom=0.05,
        v_max=1.0,
        obstacles=walls,
    )


def test_the_corridor_has_a_point():
    """The paper's RTC of the straight run (u* = 0) between ``|y| <= 0.8``: each interval's
    ellipsoid, foci the samples ``f = +-(0.45, 0, 0)`` about the midpoint, semi-major ``a =
    sqrt(3) v_max dt / 2``, reaches ``|y| <= sqrt(a^2 - |f|^2) = 0.740`` m; the set's offsets
    (``R = 1.26e-4``: its endpoint ball, radius ``R T^2 / 2 = 1.008e-3`` m, holds the 1 mm
    target) move each focus by at most ``R T^2 / 2``, the support by twice that. (Main's SCP
    method certifies an answer of this problem, R = 1.30e-4; not re-run here, for time.)"""
    problem = _corridor(0.8)
    a = np.sqrt(3) * 1.0 * problem.dt / 2
    f = 0.45 * problem.dt
    R, g = 1.26e-4, (problem.N * problem.dt) ** 2 / 2
    assert R * g >= 1e-3 and 0.9 + R * problem.N * problem.dt <= problem.v_max
    reach = np.sqrt(a**2 - f**2) + 2 * R * g
    assert reach < 0.8  # the RTC fits: the RG-OCP has the point (u* = 0, R)


def test_a_corridor_the_rtc_fits_is_not_called_infeasible():
    """The corridor above through the convex method: main says INFEASIBLE ("the obstacles
    move back by 0.06682 m"), its rows keeping a ball of radius ``a = 0.866`` m about each
    midpoint inside ``|y| <= 0.8``, which no trajectory can."""
    result = solve(_corridor(0.8), solver="cvxpy:clarabel", method="convex")
    assert result.status != Status.INFEASIBLE, result.reason


def _per_step_point() -> tuple[RGOCP, np.ndarray, list[np.ndarray]]:
    """HCW (n = 0.05 rad/s, 10 steps of 3 s, 1 kg, ``|u|_2 <= 1`` N) from rest at the origin,
    and a one-point target ``p = R sum_k Gamma_k s_k``, ``R = 0.999``, ``s_k`` the unit
    offsets that push the endpoint furthest along ``d`` step by step (own ``expm``)."""
    n, dt, N = 0.05, 3.0, 10
    Ad, Bd = _flow(*_hcw(n, 1.0), dt)
    gammas = [(np.linalg.matrix_power(Ad, N - 1 - k) @ Bd)[:3] for k in range(N)]
    d = np.array([0.17441561, 0.98459683, 0.01217689])
    offsets = [g.T @ d / np.linalg.norm(g.T @ d) for g in gammas]
    p = 0.999 * sum(g @ s for g, s in zip(gammas, offsets, strict=True))
    problem = RGOCP(
        dynamics=HCW(n),
        x0=np.zeros(6),
        N=N,
        dt=dt,
        u_max=1.0,
        target=TargetSet(p[None], 0.0),
        nominal_endpoint=np.zeros(3),
        delta_nom=0.1,
        control_set="ball",
        containment="exact",
        offsets="per_step",
    )
    return problem, p, offsets


def test_the_per_step_target_point_is_reached_and_constant_offsets_cannot():
    """The RG-OCP's point ``u* = 0``, ``R = 0.999``: the controls ``R s_k`` (``|s_k| = 1``, one
    per step) roll out (own ``expm``) onto ``p``; a constant offset would need
    ``|G^-1 p| / R = 1.12 > 1`` (``G = sum_k Gamma_k``), past ``u_max``."""
    problem, p, offsets = _per_step_point()
    Ad, Bd = _flow(*_hcw(0.05, 1.0), problem.dt)
    x = problem.x0.copy()
    for s in offsets:
        x = Ad @ x + Bd @ (0.999 * s)
    assert np.linalg.norm(x[:3] - p) < 1e-9 * np.linalg.norm(p)
    assert all(abs(np.linalg.norm(s) - 1.0) < 1e-12 for s in offsets) and 0.999 < problem.u_max
    G = sum(np.linalg.matrix_power(Ad, problem.N - 1 - k) @ Bd for k in range(problem.N))[:3]
    assert np.linalg.norm(np.linalg.solve(G, p)) / 0.999 > 1.1


def test_a_per_step_reachable_point_is_not_called_infeasible():
    """Main says INFEASIBLE ("`u_max` rises by 0.1193 N"), the constant-offset containment
    (:mod:`rgocp.ocp.containment`) standing for the per-step set's reach."""
    result = solve(_per_step_point()[0], solver="cvxpy:clarabel")
    assert result.status != Status.INFEASIBLE, result.reason

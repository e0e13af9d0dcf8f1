"""``infeasible`` from the SCP only where it is proved (issue 19, claim35).

The SCP made two claims that nothing proved: a stall of the linear SCvx loop on a floor
(``paper_obstacle`` with the floor raised) was reported with the words "no control set meets
every limit and contains the target", and the drag chaser's start, the convex program of the
dynamics linearised about zero controls, made the result ``infeasible`` although quadratic drag
brakes harder than its tangent. Each is shown false here by a witness checked with the test's
own arithmetic (the point mass's closed form; ``solve_ivp`` for drag), and a case the RG-OCP's
own necessary conditions exclude, by the test's own program, is still ``infeasible``.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from ocp_reference import double_integrator_along, double_integrator_states, nonlinear_states
from test_certified_scp import field, newton_witness

import rgocp.scenario as scenarios
from rgocp.dynamics import QuadraticDrag
from rgocp.geometry import TargetSet
from rgocp.ocp import RGOCP, SCPRGOCP, resolve, solve
from rgocp.ocp.problem import Halfspace
from rgocp.ocp.scp_direct import affine_start
from rgocp.status import Status

CLAIM = "no control set meets every limit"


def _floor(z: float, offsets: str = "constant") -> RGOCP:
    """``paper_obstacle`` with its floor at ``z`` m (constant offsets by default, whose stall
    costs a second; the per-step set's worst sample is the constant offset's anyway, below)."""
    paper = scenarios.build(scenarios.load("paper_obstacle"))[1]
    floor = Halfspace(np.array([0.0, 0.0, -1.0]), z)  # -p_z + z <= 0: p_z >= z
    return paper.replace(obstacles=(floor,), offsets=offsets)


def _point_mass_rows(p: RGOCP, floor: float, sufficient: bool):
    """The test's own rows for the point mass ``p`` (from rest, box controls, force offsets
    ``R s_k``, ``|s_k| <= 1``), as a cvxpy problem in ``u`` (N, 3), ``R``.

    For a constant offset ``p_k = p_nom,k + R g_k s`` with ``g_k = (k dt)^2 / (2 m)``, ``v_k =
    v_nom,k + R (k dt / m) s``; per-step offsets move ``p_k`` by ``R dt^2 sum_{j<k} (k - j -
    1/2) s_j / m``, whose worst case along an axis is the same ``R g_k`` (every weight is
    positive, so the constant offset attains it). Worst cases over the set, exact at the
    samples: ``|u_kc| + R``, ``|v_nom,kc| + R k dt / m``, ``z_nom,k - R g_k``. Between samples a
    member's velocity is affine (its extremes at the samples) and ``z`` dips at most
    ``u_max dt^2 / (8 m)`` below the chord. ``sufficient``: these rows with that dip added to the
    floor, and every hull vertex ``v`` inside the reached ball ``|v - p_N| + pad <= R g_N``:
    every member then keeps every limit at every time and the target is reached. Otherwise
    necessary ones: the floor at the samples only, and the target's support within the reached
    ball's along ``+-e_i`` (``h_Y(a) <= a.p_N + R g_N``). The constant offsets are members of
    the per-step set, so the sufficient rows serve both kinds.
    """
    m, N, dt = p.dynamics.mass, p.N, p.dt
    u, R = cp.Variable((N, 3)), cp.Variable(nonneg=True)
    pos, vel = cp.Variable((N + 1, 3)), cp.Variable((N + 1, 3))
    k = np.arange(N + 1)
    g = (k * dt) ** 2 / (2 * m)
    rows = [
        pos[0] == p.x0[:3],
        vel[0] == p.x0[3:],
        pos[1:] == pos[:-1] + vel[:-1] * dt + u * dt**2 / (2 * m),
        vel[1:] == vel[:-1] + u * dt / m,
        cp.abs(u) + R <= p.u_max,
        cp.abs(pos[N] - p.nominal_endpoint) <= p.delta_nom,
        cp.abs(vel) + R * np.outer(k * dt / m, np.ones(3)) <= p.v_max,
    ]
    dip = p.u_max * dt**2 / (8 * m) if sufficient else 0.0
    rows.append(pos[:, 2] - R * g >= floor + dip)
    V, pad = p.target.vertices, p.target.pad
    if sufficient:
        moved = V - np.ones((len(V), 1)) @ cp.reshape(pos[N], (1, 3), order="C")
        rows.append(cp.norm(moved, 2, axis=1) + pad <= R * g[N])
    else:
        for a in np.vstack([np.eye(3), -np.eye(3)]):
            rows.append(p.target.support(a[None])[0] <= a @ pos[N] + R * g[N])
    cost = cp.sum_squares(u) / 2 + N * cp.square(R) / 2
    return cp.Problem(cp.Minimize(cost), rows), u, R


def _check_point_mass_witness(p: RGOCP, floor: float, u: np.ndarray, R: float) -> None:
    """The witness ``(u, R)`` by simulation: members at 200 random offsets of the ball (one per
    step for per-step offsets) and the six constant axis ends, 20 points per interval; every
    hull vertex reached by a constant offset whose ball of the pad fits the set (the closed
    form's endpoint)."""
    m, dt = p.dynamics.mass, p.dt
    rng = np.random.default_rng(35)
    steps = p.N if p.offsets == "per_step" else 1
    s = rng.normal(size=(200, steps, 3))
    s /= np.linalg.norm(s, axis=2, keepdims=True)
    s *= rng.uniform(0, 1, (200, steps, 1)) ** (1 / 3)
    s = np.vstack(
        [
            np.broadcast_to(s, (200, p.N, 3)),
            np.repeat(np.vstack([np.eye(3), -np.eye(3)])[:, None], p.N, axis=1),
        ]
    )
    controls = u[None] + R * s
    assert np.abs(controls).max() <= p.u_max + 1e-9
    z = double_integrator_along(p.x0, controls, dt, m, np.array([0.0, 0.0, 1.0]), 20)
    assert z.min() >= floor - 1e-9, z.min() - floor
    states = double_integrator_states(p.x0, controls, dt, m)
    assert np.abs(states[:, :, 3:]).max() <= p.v_max + 1e-9  # affine between samples
    end = double_integrator_states(p.x0, u[None], dt, m)[0, -1, :3]
    assert np.abs(end - p.nominal_endpoint).max() <= p.delta_nom + 1e-9
    gain = (p.N * dt) ** 2 / (2 * m)
    offsets = (p.target.vertices - end) / (R * gain)
    assert np.linalg.norm(offsets, axis=1).max() + p.target.pad / (R * gain) <= 1 + 1e-9
    reached = double_integrator_states(p.x0, u[None] + R * offsets[:, None, :], dt, m)
    np.testing.assert_allclose(reached[:, -1, :3], p.target.vertices, atol=1e-9)


def test_a_stall_above_a_floor_a_witness_clears_claims_nothing():
    """Floor at -1.05 m: a control set clears it at every time and reaches the target (the
    witness, simulated); the SCvx loop stalls there (main added "no control set meets every
    limit ..., the obstacles move back by 0.054 m"). Now a local verdict, no claim, for the
    facets asked; with "auto" (the default) the exact run follows and certifies, checked by
    the same closed form."""
    p, floor = _floor(-1.05), -1.05
    witness, u, R = _point_mass_rows(p, floor, sufficient=True)
    witness.solve(solver="CLARABEL")
    assert witness.status == cp.OPTIMAL and R.value > 0.01
    _check_point_mass_witness(p, floor, u.value, float(R.value))
    result = solve(p.replace(containment="facets"), method="scp")
    assert result.status != Status.INFEASIBLE and not result.certified
    assert CLAIM not in result.reason and "local verdict" in result.reason, result.reason
    if result.status == Status.OPTIMAL:  # a better run would be welcome, and checked
        _check_point_mass_witness(p, floor, result.u_nominal, result.R_delta)
    assert p.auto_containment
    auto = solve(p, method="scp")
    assert auto.certified and auto.containment == "exact", auto.reason
    assert "containment='auto' switched to 'exact'" in auto.reason
    _check_point_mass_witness(p, floor, auto.u_nominal, auto.R_delta)


@pytest.mark.slow
def test_the_per_step_stall_claims_nothing_either():
    """The same floor with the scenario's per-step offsets (the witness is one for them too):
    the stall's proof poses every vertex's own offsets, 29k variables, some seconds."""
    p, floor = _floor(-1.05, "per_step"), -1.05
    witness, u, R = _point_mass_rows(p, floor, sufficient=True)
    witness.solve(solver="CLARABEL")
    assert witness.status == cp.OPTIMAL
    _check_point_mass_witness(p, floor, u.value, float(R.value))
    result = solve(p, method="scp")
    assert result.status != Status.INFEASIBLE and CLAIM not in result.reason, result.reason


@pytest.fixture(scope="module")
def low_floor():
    """Floor at -0.95 m, which the test's own necessary rows exclude (the target's lowest
    point is at -0.94 m, and the set spreads below it before it ends there)."""
    p, floor = _floor(-0.95), -0.95
    necessary = _point_mass_rows(p, floor, sufficient=False)[0]
    necessary.solve(solver="CLARABEL")
    assert necessary.status == cp.INFEASIBLE
    return p


def test_a_floor_no_control_set_clears_is_still_infeasible(low_floor, monkeypatch):
    """The stall is proved infeasible by the convex programs' relaxation (its code, called)."""
    calls = []
    relax = resolve.relax
    monkeypatch.setattr(resolve, "relax", lambda *a, **k: calls.append(a) or relax(*a, **k))
    result = solve(low_floor, method="scp")
    assert result.status == Status.INFEASIBLE and not result.certified, result.reason
    assert calls and CLAIM in result.reason and "necessary conditions" in result.reason


def test_without_the_proof_the_stall_claims_nothing(low_floor, monkeypatch):
    """The claim rests on the relaxation alone: one that solves leaves a local verdict."""
    unproved = resolve.Relaxed(Status.OPTIMAL, "solved", None, False)
    monkeypatch.setattr(resolve, "relax", lambda *a, **k: unproved)
    result = solve(low_floor, method="scp")
    assert result.status == Status.CONVERGED_INFEASIBLE and CLAIM not in result.reason


MASS, DRAG, SPEED = 32.0, 0.05, 0.35  # test_certified_scp's field: m = 32 kg, c = 0.05 1/m


def _braking(distance: float) -> RGOCP:
    """The drag chaser coasting at 0.35 m/s along x with a 6 cm cube to stop on ``distance``
    m ahead: coasting ends at 8.44 m, full braking (0.5 N) at 2.54 m."""
    cube = 0.03 * np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    centre = np.array([distance, 0.0, 0.0])
    return RGOCP(
        dynamics=QuadraticDrag(MASS, DRAG),
        x0=np.array([0.0, 0.0, 0.0, SPEED, 0.0, 0.0]),
        N=30,
        dt=1.0,
        u_max=0.5,
        target=TargetSet(centre + cube),
        nominal_endpoint=centre,
        delta_nom=0.05,
        v_max=0.4,
        offsets="constant",
        containment="exact",
    )


def test_a_target_the_linearisation_cannot_stop_on_is_reached():
    """3 m ahead: the tangent drag about coasting is weaker than the true drag when braking
    (``c v^2`` lies above its tangent), so the start's program on the linearisation is
    infeasible (main returned that as ``infeasible``); the true chaser stops there. The
    SCP's certified answer is checked by solve_ivp: the controls of the set within ``u_max``,
    the velocities within ``v_max`` at 10 points per interval, and every point of the cube
    reached by an offset of the ball (Newton on the simulated endpoint map)."""
    p = _braking(3.0)
    assert affine_start(p, "CLARABEL")[0].status == Status.INFEASIBLE
    result = SCPRGOCP(p).solve()
    assert result.status == Status.OPTIMAL and result.certified, result.reason
    u, R = result.u_nominal, result.R_delta
    rng = np.random.default_rng(19)
    s = rng.normal(size=(64, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    controls = u[None] + R * np.vstack([np.zeros((1, 3)), s])[:, None, :]
    assert np.abs(controls).max() <= p.u_max + 1e-9
    fine = nonlinear_states(field, p.x0, np.repeat(controls, 10, axis=1), p.dt / 10)
    assert np.abs(fine[:, :, 3:]).max() <= p.v_max + 1e-9
    assert np.abs(fine[0, -1, :3] - p.nominal_endpoint).max() <= p.delta_nom + 1e-9
    corners = p.target.vertices
    inside = corners.mean(0) + rng.uniform(-0.03, 0.03, (16, 3))
    offsets, miss = newton_witness(p, u, R, np.vstack([corners, inside]))
    assert miss.max() <= 1e-8 and np.linalg.norm(offsets, axis=1).max() <= 1.0


def test_a_target_beyond_full_braking_is_no_claim_for_drag():
    """2 m ahead, short of full braking's 2.54 m: no control set stops there, but rgocp has
    no proof of that for nonlinear dynamics, so the result says a local verdict."""
    result = SCPRGOCP(_braking(2.0)).solve()
    assert result.status not in (Status.INFEASIBLE, Status.OPTIMAL) and not result.certified
    assert "local verdict" in result.reason and "linearised about zero" in result.reason

"""The classic SCP examples: converged, within budget, and safe between samples (dense check).

Each problem is solved by :mod:`rgocp.sequential` and by the example's hand-written cvxpy SCP;
the constraints are verified by a dense ``solve_ivp`` simulation of the returned controls. The
same problem with its rows at the samples only is shown to cross them, so the dense check is
one that can fail.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _load(name: str):
    path = EXAMPLES / name
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def quadrotor():
    return _load("07_quadrotor_obstacles.py")


@pytest.fixture(scope="module")
def rendezvous():
    return _load("08_rendezvous_approach_cone.py")


@pytest.fixture(scope="module")
def descent():
    return _load("09_powered_descent.py")


def test_quadrotor_converges_within_budget_and_clears_obstacles(quadrotor):
    lay = quadrotor.Layout()
    assert lay.N == 30
    result, _ = quadrotor.solve_rgocp(lay)
    assert result.success, result.reason
    assert result.iterations <= quadrotor.ITERATION_BUDGET
    crossings, clearance = quadrotor.dense_crossings(result["a"], lay)
    assert crossings == 0 and clearance >= 0.0
    # The convex limits hold at the samples (and so everywhere: v is affine on an interval).

    a = result["a"]
    assert np.linalg.norm(a, axis=1).max() <= quadrotor.A_MAX + 1e-6
    assert np.linalg.norm(a, axis=1).min() >= quadrotor.A_MIN - 1e-6
    assert np.linalg.norm(result["v"], axis=1).max() <= quadrotor.V_MAX + 1e-6


def test_quadrotor_hand_written_scp_agrees(quadrotor):

    lay = quadrotor.Layout()
    result, _ = quadrotor.solve_rgocp(lay)
    hand, iterations, history, _ = quadrotor.solve_handwritten(lay)
    cost = lay.dt * float(np.sum(hand["a"] ** 2))
    assert cost == pytest.approx(result.cost, rel=1e-4)
    assert history[-1][1] <= 1e-6 and iterations < 50
    assert quadrotor.dense_crossings(hand["a"], lay)[0] == 0


def test_quadrotor_rows_at_the_samples_only_cross_the_obstacles(quadrotor):
    lay = quadrotor.Layout(n_sub=1)
    result, _ = quadrotor.solve_rgocp(lay)
    assert result.success
    crossings, clearance = quadrotor.dense_crossings(result["a"], lay)
    assert crossings > 0 and clearance < 0.0


@pytest.mark.slow
def test_rendezvous_keeps_out_then_stays_in_the_cone(rendezvous):

    lay = rendezvous.Layout()
    result, _ = rendezvous.solve_rgocp(lay)
    assert result.success, result.reason
    assert result.iterations <= 15
    crossings, clearance = rendezvous.dense_crossings(result["u"], lay)
    assert crossings == 0 and clearance >= 0.0
    assert np.linalg.norm(result["u"], axis=1).max() <= rendezvous.U_MAX + 1e-7
    hand, iterations, history, _ = rendezvous.solve_handwritten(lay)
    assert iterations < 50
    fuel = lay.dt * float(np.sum(np.linalg.norm(hand["u"], axis=1)))
    assert fuel == pytest.approx(result.cost, rel=1e-4) and history[-1][1] <= 1e-6


def test_rendezvous_dense_check_sees_the_sphere(rendezvous):
    """Without its keep-out rows the fuel optimum cuts through the sphere, and the dense check
    says so: the sphere is active, and the check is one that can fail."""
    import cvxpy as cp

    lay = rendezvous.Layout(N=20)
    (_, u, _, _), cost, convex = rendezvous.convex_part(lay)
    cp.Problem(cp.Minimize(cost), convex).solve(solver=cp.CLARABEL)
    crossings, clearance = rendezvous.dense_crossings(u.value, lay)
    assert crossings > 0 and clearance < -1.0


def test_rendezvous_speed_margin_is_sound(rendezvous):
    """Between sub-samples a path moves at most sigma delta / 2 from the nearest one: checked
    on the HCW flow from a fast state at full thrust, against the bound's a_sup."""

    lay = rendezvous.Layout()
    Phi, Gamma = rendezvous.discretize(lay.delta)
    x = np.array([300.0, -200.0, 50.0, 1.0, -0.8, 0.5])
    u = rendezvous.U_MAX * np.array([1.0, 0.0, 0.0])
    end = Phi @ x + Gamma @ u
    sigma = max(np.linalg.norm(x[3:]), np.linalg.norm(end[3:]))
    sigma += rendezvous.acceleration_bound() * lay.delta / 2
    for t in np.linspace(0.0, lay.delta, 41):
        P, G = rendezvous.discretize(t)
        r = (P @ x + G @ u)[:3]
        nearest = min(np.linalg.norm(r - x[:3]), np.linalg.norm(r - end[:3]))
        assert nearest <= sigma * lay.delta / 2


def test_powered_descent_lands_inside_the_glide_slope(descent):
    result, _ = descent.solve_rgocp()
    assert result.success, result.reason
    crossings, clearance, miss = descent.dense_crossings(result.values)
    assert crossings == 0 and clearance >= 0.0
    assert miss <= 1e-3  # the nonlinear simulation lands where the discrete dynamics do
    T, gamma = result["T"], result["gamma"]
    assert np.all(gamma >= descent.RHO_1 - 1e-6) and np.all(gamma <= descent.RHO_2 + 1e-6)
    # Lossless: the relaxed thrust bound is met with equality (to 1e-7 of rho_2).
    assert np.max(gamma - np.linalg.norm(T, axis=1)) <= 1e-7 * descent.RHO_2
    assert result["m"][-1] >= descent.M_DRY - 1e-6
    # The dense check is not vacuous: the same path leaves a narrower cone.
    assert descent.dense_crossings(result.values, beta=np.radians(30.0))[0] > 0


def test_powered_descent_jacobian_matches_differences(descent):
    x = descent.initial_guess(6)
    dt = descent.T_F / 6
    blocks = descent.dynamics_jacobian(x, dt)
    names = ["r", "v", "m", "T", "gamma"]
    rng = np.random.default_rng(0)
    for name, block in zip(names, blocks, strict=True):
        step = rng.standard_normal(x[name].shape) * (1e-3 * (1 + np.abs(x[name]).max()))
        moved = dict(x) | {name: x[name] + step}
        back = dict(x) | {name: x[name] - step}
        fd = (descent.dynamics_rows(moved, dt) - descent.dynamics_rows(back, dt)) / 2
        assert np.allclose(block @ step.ravel(), fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max()), name

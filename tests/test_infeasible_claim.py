"""``infeasible`` only where the proof covers the RG-OCP (issue 19, rt-gate33's false claim).

A looser ``u_max`` made the convex backends call a feasible HCW problem infeasible: the
a-priori control bound ``W = u_max`` of the rows' prior allowance between samples swallowed
``v_max``, so the program was a restriction of the RG-OCP and its infeasibility proof was of
the restriction. Checked here: the claim needs the relaxation without the allowance to be
infeasible too (:meth:`rgocp.ocp.resolve.Program._finish`), and the allowance takes its
control bound from the velocities (:func:`rgocp.ocp.between_samples.prior_bounds`). The
velocities are judged by ``test_between_samples.worst_velocity`` (its own ``expm``).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_between_samples import _flow, _hcw, _problem, worst_velocity

from rgocp.ocp import between_samples as between
from rgocp.ocp import make_solver, rows, solve
from rgocp.ocp.assemble import Certifier
from rgocp.status import Status

LOOSE = 1e6  # N: a u_max that no answer needs


def _velocity_holds(problem, result):
    A, B = _hcw(problem.dynamics.mean_motion)
    worst, where = worst_velocity(
        A, B, problem.x0, result.u_nominal, result.R_delta, problem.dt, problem.offsets
    )
    assert worst <= problem.v_max + 1e-9, f"{worst - problem.v_max:.3g} m/s over at {where}"


def test_a_looser_u_max_keeps_a_feasible_problem_feasible():
    """The red team's case: main calls it infeasible (``v_max`` "rises by 4.151 m/s")."""
    problem = _problem(0.05, 3.0, 10)
    assert solve(problem, solver="cvxpy:clarabel").certified  # the same with u_max = 0.5 N
    loose = problem.replace(u_max=LOOSE)
    result = solve(loose, solver="cvxpy:clarabel")
    assert result.status == Status.OPTIMAL and result.certified, result.reason
    _velocity_holds(loose, result)


def test_the_prior_control_bound_is_the_velocities_and_is_attained():
    """``W_v = |G^-1| X_v + |G^-1 Phi_v| X`` bounds ``u_k = G^-1 (v_{k+1} - Phi_v x_k)`` over
    the box of step 2 of its derivation (random points), attained at the box's worst corner
    per component; so 0.99 W_v would be caught."""
    problem = _problem(0.05, 3.0, 10).replace(u_max=LOOSE)
    X, W = between.prior_bounds(problem)
    assert np.all(W < 20.0), W  # from the velocities, not u_max = 1e6
    A, B = _hcw(0.05)
    Phi, Gamma = _flow(A, B, problem.dt)
    inverse = np.linalg.inv(Gamma[3:])
    gain = inverse @ Phi[3:]
    rng = np.random.default_rng(3)
    v = rng.uniform(-1, 1, (2000, 3)) * problem.v_max
    x = rng.uniform(-1, 1, (2000, 6)) * X
    u = v @ inverse.T - x @ gain.T
    assert np.all(np.abs(u) <= W)
    for c in range(3):
        corner_v = np.sign(inverse[c]) * problem.v_max
        corner_x = -np.sign(gain[c]) * X
        attained = inverse[c] @ corner_v - gain[c] @ corner_x
        assert attained == pytest.approx(W[c], rel=1e-9)
        assert attained > 0.99 * W[c]


@pytest.mark.parametrize(
    ("n", "dt", "N", "certified"),
    [(0.02, 1.0, 30, True), (0.05, 3.0, 10, False)],
)
def test_with_the_old_bound_the_relaxation_decides(monkeypatch, n, dt, N, certified):
    """With ``W = u_max`` again (main's bound), the program stays infeasible; the claim is not
    made, the relaxation's answer goes to the exact re-check: certified at ``n = 0.02`` (and
    the set within ``v_max`` by the oracle), refuted at ``n = 0.05`` with the re-check's
    velocity row as the reason."""
    monkeypatch.setattr(between, "_control_bound", lambda p, X: np.full(3, np.inf))
    loose = _problem(n, dt, N).replace(u_max=LOOSE)
    result = solve(loose, solver="cvxpy:clarabel")
    assert result.status != Status.INFEASIBLE, result.reason
    assert result.reason.startswith("the program's rows between samples, tightened"), result.reason
    assert result.certified is certified, result.reason
    if certified:
        _velocity_holds(loose, result)
    else:
        assert result.status == Status.OPTIMAL_INACCURATE and "v_max" in result.reason


def test_a_truly_infeasible_problem_is_still_called_infeasible():
    """``v_max = 0.02`` m/s cannot carry the chaser to the target in time: every position of
    every trajectory stays within ``sqrt(3) v_max T`` of the start (a component-wise speed
    limit), short of the endpoint box by the margin checked here; the relaxation proves it."""
    problem = _problem(0.05, 3.0, 10, v_max=0.02).replace(u_max=LOOSE)
    reach = np.sqrt(3) * problem.v_max * problem.N * problem.dt
    gap = np.linalg.norm(problem.nominal_endpoint - problem.x0[:3]) - np.sqrt(3) * problem.delta_nom
    assert gap > reach  # the independent proof that nothing reaches
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.status == Status.INFEASIBLE and not result.certified
    assert "relaxation without the prior allowance between samples is infeasible" in result.reason


def _spy_on_programs(monkeypatch):
    """The ``allowance`` of every cvxpy program posed from now on, in order."""
    posed = []
    init = rows.CvxpyProgram.__init__

    def spy(self, *args, allowance=True, **kwargs):
        posed.append(allowance)
        init(self, *args, allowance=allowance, **kwargs)

    monkeypatch.setattr(rows.CvxpyProgram, "__init__", spy)
    return posed


def test_the_relaxation_is_posed_without_the_allowance(monkeypatch):
    """With ``W = u_max`` the cvxpy program with the allowance is infeasible and the one
    without is not (the flag reaches the rows); the QP of qp:clarabel is infeasible, and the gate
    poses the relaxation once, without the allowance, and certifies its answer. Posed with the
    allowance, the relaxation would be infeasible too, and the claim ``infeasible`` false."""
    monkeypatch.setattr(between, "_control_bound", lambda p, X: np.full(3, np.inf))
    loose = _problem(0.02, 1.0, 30).replace(u_max=LOOSE)
    certifier = Certifier(loose)
    statuses = [
        rows.CvxpyProgram(loose, certifier.model, certifier.response, allowance=allowance).run(
            "CLARABEL", {}
        )[0]
        for allowance in (True, False)
    ]
    assert statuses == [Status.INFEASIBLE, Status.OPTIMAL]
    posed = _spy_on_programs(monkeypatch)
    result = solve(loose, solver="qp:clarabel")
    assert posed == [False]
    assert result.status == Status.OPTIMAL and result.certified, result.reason
    _velocity_holds(loose, result)


def test_an_infeasible_relaxation_is_not_relaxed_again(monkeypatch):
    """The truly infeasible problem: the cvxpy backend's own program (with the allowance), then
    one relaxation, whose infeasibility is the claim; nothing relaxes the relaxation."""
    problem = _problem(0.05, 3.0, 10, v_max=0.02).replace(u_max=LOOSE)
    posed = _spy_on_programs(monkeypatch)
    program = make_solver(problem, "cvxpy:clarabel")
    program.diagnose = False
    result = program.solve()
    assert posed == [True, False]
    assert result.status == Status.INFEASIBLE and not result.certified
    assert result.reason.endswith("is infeasible too"), result.reason

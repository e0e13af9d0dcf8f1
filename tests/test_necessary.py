"""The proof behind ``INFEASIBLE``: the RG-OCP's necessary conditions (issue 19).

:class:`rgocp.ocp.necessary.NecessaryProgram` must hold every answer of the RG-OCP: its
worst cases at fixed times and its endpoint responses are checked against own ``expm``
roll-outs (attained, so neither a smaller nor a larger spread passes); its infeasibility must
still catch true infeasibilities (each proved here by hand), and the restriction posed in its
place is caught by rv34's feasible points (:mod:`test_false_infeasible`). An inaccurate
infeasibility is never the claim.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import test_false_infeasible as rv34
from test_between_samples import _flow, _hcw

from rgocp.ocp import ConvexRGOCP, make_solver, rows, solve
from rgocp.ocp import necessary as nec
from rgocp.ocp.assemble import Certifier
from rgocp.ocp.clarabel_form import CLARABEL_STATUS
from rgocp.ocp.problem import Halfspace
from rgocp.ocp.qp_status import QP_STATUS
from rgocp.status import Status, map_status


def _own_responses(n, dt, N):
    """``H[k, j] = Ad^(k-1-j) Bd`` for ``j < k`` from own ``expm``, shape (N+1, N, 6, 3)."""
    Ad, Bd = _flow(*_hcw(n, 1.0), dt)
    H = np.zeros((N + 1, N, 6, 3))
    for k in range(N + 1):
        for j in range(k):
            H[k, j] = np.linalg.matrix_power(Ad, k - 1 - j) @ Bd
    return H, Ad, Bd


def test_the_sample_spread_and_the_endpoint_responses_are_the_reach():
    """HCW per step (n = 0.05, 10 steps of 3 s): ``w_k(n)`` of step 4 is the worst of
    ``n.(p_k - p_nom,k)`` over the set, attained by own roll-outs of ``s_j = H^T n / |H^T n|``
    (to 1e-9: a spread 1 % too large, a restriction, or too small fails) and above 2000 random
    per-step offsets; the endpoint responses of step 5 are own ``H[N, k]``."""
    problem = rv34._per_step_point()[0]
    N, pos = problem.N, np.arange(3)
    H, Ad, Bd = _own_responses(0.05, problem.dt, N)
    response = Certifier(problem).response
    normal = np.array([0.3, -0.8, 0.52])
    normal /= np.linalg.norm(normal)
    spread = nec._sample_spread(response, pos, normal)
    gammas = nec._endpoint_responses(response, pos, N)
    assert np.allclose(gammas, H[N, :, :3], rtol=1e-10, atol=1e-12)
    rng = np.random.default_rng(1)
    s = rng.normal(size=(2000, N, 3))
    s /= np.maximum(1.0, np.linalg.norm(s, axis=2, keepdims=True))
    for k in (3, 7, N):
        best = np.array([H[k, j, :3].T @ normal for j in range(N)])
        best /= np.maximum(np.linalg.norm(best, axis=1, keepdims=True), 1e-300)
        x, xs = np.zeros(6), np.zeros((2000, 6))
        for j in range(k):  # own roll-outs of the attaining and of the random offsets
            x, xs = Ad @ x + Bd @ best[j], xs @ Ad.T + s[:, j] @ Bd.T
        assert abs(x[:3] @ normal - spread[k]) <= 1e-9 * spread[k]
        assert np.max(xs[:, :3] @ normal) <= spread[k] * (1 + 1e-12)


def test_a_target_beyond_the_reach_is_infeasible_with_its_diagnosis():
    """Every endpoint of the set is ``x_N + R g s`` (``|s| <= 1``, ``|u*| + R <= u_max``), so it
    lies within ``g u_max`` of the start: a ball target of radius ``1.01 g u_max`` about it
    does not fit any (by hand). INFEASIBLE with the diagnosis of the limit; at exactly
    ``g u_max`` (``u* = 0``, ``R = u_max`` reach it: the program's margin alone is short)
    it is not."""
    problem, _ = rv34._ball_target_problem(1.01, "facets")
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.status == Status.INFEASIBLE and not result.certified, result.reason
    assert "it becomes reachable if `u_max`" in result.reason, result.reason
    assert "necessary conditions" in result.reason, result.reason
    at_the_limit, _ = rv34._ball_target_problem(1.0, "exact")
    result = solve(at_the_limit, solver="cvxpy:clarabel")
    assert result.status != Status.INFEASIBLE, result.reason


def test_a_per_step_point_beyond_the_reach_is_infeasible():
    """rv34's per-step point pushed to ``1.001`` times the furthest any control ``|w_k| <= 1``
    reaches along ``d`` (``d.p = 1.001 sum_k |Gamma_k^T d|``, by Cauchy-Schwarz no control
    ends there): INFEASIBLE, decided by the vertex rows with their own per-step offsets (the
    support rows' directions miss ``d``); rv34's point at ``0.999`` is not."""
    problem, p, _ = rv34._per_step_point()
    beyond = problem.replace(target=type(problem.target)((p * 1.001 / 0.999)[None], 0.0))
    posed = []
    vertex_rows = nec.NecessaryProgram.with_vertex_offsets

    def spy(self):
        posed.append(True)
        return vertex_rows(self)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(nec.NecessaryProgram, "with_vertex_offsets", spy)
        result = solve(beyond, solver="cvxpy:clarabel")
    assert result.status == Status.INFEASIBLE and posed == [True], result.reason


@pytest.mark.parametrize(("fraction", "infeasible"), [(0.999, False), (1.005, True)])
def test_a_point_at_the_constant_offsets_reach(fraction, infeasible):
    """Constant offsets, rv34's point mass, a point target ``fraction g`` from the start along
    ``d``: every endpoint is ``sum_k Gamma_k (u*_k + R s)``, ``|u*_k + R s| <= u_max = 1``, so
    ``|x(T)| <= g`` (by hand, ``Gamma_k = (T - (k + 1/2) dt) dt I``): ``1.005 g`` is out of reach
    (INFEASIBLE, with the diagnosis). ``0.999 g`` is reached by ``u* = 0``, ``R = 0.9995``, the
    offset ``s = 0.999 d / R``; the facet rows are short of it, the vertex cone is not (1 %
    stricter, it would be)."""
    d = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
    problem, g = rv34._ball_target_problem(0.5, "facets")
    target = type(problem.target)((fraction * g * d)[None], 0.0)
    result = solve(problem.replace(offsets="constant", target=target), solver="cvxpy:clarabel")
    assert (result.status == Status.INFEASIBLE) is infeasible, result.reason
    if infeasible:
        assert "it becomes reachable if `u_max`" in result.reason, result.reason
    else:
        assert "facet containment" in result.reason, result.reason


def test_a_wall_at_the_reach_is_kept_at_the_samples_only():
    """rv34's point mass, a ball target of radius ``g / 2`` and a wall ``y <= g / (2 0.995)``:
    ``u* = 0``, ``R = (1 + 1 / 0.995) / 4`` is a point of the RG-OCP (by hand: the endpoints fill
    the ball of radius ``R g`` about the start, which holds the target; every position of the
    set stays within ``R t^2 / 2 <= R g`` of it, short of the wall; ``|v| <= R T < v_max``).
    The program's obstacle rows between samples are infeasible; the proof's rows at the samples
    are not (a spread 1 % too large would be: ``1.01 g / 2 > g / (2 0.995)``)."""
    problem, g = rv34._ball_target_problem(0.5, "exact")
    wall = Halfspace([0, 1, 0], -0.5 * g / 0.995)
    problem = problem.replace(v_max=10.0, obstacles=(wall,))
    R = (1 + 1 / 0.995) / 4
    assert 0.5 * g <= R * g < 0.5 * g / 0.995 and R * problem.N * problem.dt < problem.v_max
    result = solve(problem, solver="cvxpy:clarabel", method="convex")
    assert result.status != Status.INFEASIBLE, result.reason
    assert "its obstacle rows between samples" in result.reason, result.reason


@pytest.mark.parametrize(
    "case",
    [
        lambda: (rv34._ball_target_problem(0.99, "facets")[0], {}),
        lambda: (rv34._corridor(0.8), {"method": "convex"}),
        lambda: (rv34._per_step_point()[0], {}),
    ],
    ids=["facets", "corridor", "per_step"],
)
def test_the_restriction_in_place_of_the_relaxation_is_caught(monkeypatch, case):
    """Posed as the program's own rows (less the allowance, main's relaxation), the proof
    would call each of rv34's feasible problems INFEASIBLE: what its tests catch."""
    monkeypatch.setattr(nec.NecessaryProgram, "pose", rows.CvxpyProgram.pose)
    monkeypatch.setattr(nec.NecessaryProgram, "with_vertex_offsets", lambda self: False)
    problem, options = case()
    result = solve(problem, solver="cvxpy:clarabel", **options)
    assert result.status == Status.INFEASIBLE, result.reason


def test_an_inaccurate_infeasibility_is_not_the_claim(monkeypatch):
    """cvxpy's ``infeasible_inaccurate``, OSQP's ``primal infeasible inaccurate`` and
    Clarabel's ``AlmostPrimalInfeasible`` are no proof: ``solver_error`` with the solver's
    word, for a problem truly infeasible too (the v_max case of ``test_infeasible_claim``)."""
    assert map_status(rows.CVXPY_STATUS, cp.INFEASIBLE_INACCURATE, "cvxpy") is Status.SOLVER_ERROR
    osqp = QP_STATUS["osqp"][1]
    assert map_status(osqp, "primal infeasible inaccurate", "osqp") is Status.SOLVER_ERROR
    assert CLARABEL_STATUS["AlmostPrimalInfeasible"] is Status.SOLVER_ERROR
    problem, _ = rv34._ball_target_problem(1.01, "facets")

    def inaccurate(self, solver, settings):
        status = map_status(rows.CVXPY_STATUS, cp.INFEASIBLE_INACCURATE, "cvxpy")
        return status, cp.INFEASIBLE_INACCURATE, None

    monkeypatch.setattr(rows.CvxpyProgram, "run", inaccurate)
    program = make_solver(problem, "cvxpy:clarabel")
    assert isinstance(program, ConvexRGOCP)
    result = program.solve()
    assert result.status == Status.SOLVER_ERROR, result.reason
    assert "infeasible_inaccurate" in result.reason, result.reason

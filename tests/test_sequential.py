"""Tests of the generic SCvx engine on a teaching problem and on problems with known answers.

The teaching problem: a 2-D double integrator (dt fixed) from (0, 0) to (10, 0) at rest around a
circular keep-out zone centred (5, 0.2) of radius 2, minimising sum |u|^2. The cost of its local
optimum passing below the zone is computed here without rgocp (:func:`reference_optimum`): cvxpy
solves the convex QP in which the zone is replaced by tangent half-planes (a feasible path below
it), and scipy's SLSQP solves the nonconvex NLP from there.
"""

from __future__ import annotations

import logging
import re

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import minimize

from rgocp.errors import InvalidInputError, SolverNotAvailableError
from rgocp.sequential import (
    NonconvexConstraint,
    SCPIteration,
    SCPProblem,
    SCPResult,
    SCPSettings,
    SCPSolver,
    SCPStatus,
    solve_scp,
    update_radius,
)

N, DT = 25, 0.2
CENTER, RADIUS = np.array([5.0, 0.2]), 2.0
GOAL = np.array([10.0, 0.0])


def double_integrator(goal=GOAL):
    """Variables and convex constraints; ``goal`` may be a cvxpy Parameter."""
    p = cp.Variable((N + 1, 2), name="p")
    v = cp.Variable((N + 1, 2), name="v")
    u = cp.Variable((N, 2), name="u")
    constraints = [
        p[1:] == p[:-1] + DT * v[:-1] + 0.5 * DT**2 * u,
        v[1:] == v[:-1] + DT * u,
        p[0] == 0,
        v[0] == 0,
        p[N] == goal,
        v[N] == 0,
    ]
    return p, v, u, constraints


def keep_out(p, center=CENTER, radius=RADIUS, mode="dense"):
    """``r^2 - |p_k - c|^2 <= 0`` for every sample, with a Jacobian (dense or sparse pattern)."""
    rows = np.arange(N + 1)

    def fun(z):
        return radius**2 - np.sum((z["p"] - center) ** 2, axis=1)

    def jac(z):
        d = -2.0 * (z["p"] - center)
        J = np.zeros((N + 1, 2 * (N + 1)))
        J[rows, 2 * rows], J[rows, 2 * rows + 1] = d[:, 0], d[:, 1]
        return J

    pattern = None
    if mode == "sparse":
        pattern = np.zeros((N + 1, 2 * (N + 1)))
        pattern[rows, 2 * rows] = pattern[rows, 2 * rows + 1] = 1.0
    return NonconvexConstraint(fun, [p], jac, name="keep_out", sparsity=pattern)


def teaching_problem(mode="dense", center=CENTER, radius=RADIUS):
    p, v, u, constraints = double_integrator()
    if mode == "model":
        # The user's own linearisation with the user's Parameters, refreshed by `update`.
        a = cp.Parameter((N + 1, 2), name="a")
        b = cp.Parameter(N + 1, name="b")
        model = b - cp.sum(cp.multiply(a, p), axis=1)

        def update(ref):
            d = ref["p"] - center
            a.value = 2.0 * d
            b.value = radius**2 - np.sum(d**2, axis=1) + np.sum(2.0 * d * ref["p"], axis=1)

        def fun(z):
            return radius**2 - np.sum((z["p"] - center) ** 2, axis=1)

        g = NonconvexConstraint(fun, model=model, name="keep_out")
        return SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], [u], update=update)
    g = keep_out(p, center, radius, mode)
    return SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], trust_region_variables=[u])


def straight_line():
    """Straight-line positions at rest: crosses the keep-out zone and violates the dynamics."""
    s = np.linspace(0.0, 1.0, N + 1)[:, None]
    return {"p": s * GOAL, "v": np.zeros((N + 1, 2)), "u": np.zeros((N, 2))}


def rollout(u):
    """Independent simulation of the discrete double integrator from rest at the origin."""
    p, v = np.zeros((N + 1, 2)), np.zeros((N + 1, 2))
    for k in range(N):
        p[k + 1] = p[k] + DT * v[k] + 0.5 * DT**2 * u[k]
        v[k + 1] = v[k] + DT * u[k]
    return p, v


def _linear_maps():
    """P, V with p = P u and v = V u per axis (positions and velocities linear in the controls)."""
    P = np.array([rollout(np.outer(np.eye(N)[j], [1.0, 0.0]))[0][:, 0] for j in range(N)]).T
    V = np.array([rollout(np.outer(np.eye(N)[j], [1.0, 0.0]))[1][:, 0] for j in range(N)]).T
    return P, V


def _solve_nlp(start):
    """The teaching problem as an NLP in the controls, by SLSQP from ``start`` (N, 2)."""
    P, V = _linear_maps()

    def positions(x):
        return P @ x.reshape(N, 2)

    constraints = [
        {"type": "eq", "fun": lambda x: np.r_[positions(x)[-1] - GOAL, V[-1] @ x.reshape(N, 2)]},
        {"type": "ineq", "fun": lambda x: np.sum((positions(x) - CENTER) ** 2, 1) - RADIUS**2},
    ]
    return minimize(
        lambda x: x @ x,
        np.ravel(start),
        jac=lambda x: 2 * x,
        constraints=constraints,
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )


@pytest.fixture(scope="module")
def reference_optimum():
    """Cost and controls of the local optimum below the zone, computed without rgocp.

    A feasible start: cvxpy's optimum of the convex QP in which each sample keeps to the tangent
    half-plane of the zone facing the straight line's point below the centre (every such
    half-plane lies outside the disk). SLSQP on the nonconvex NLP from it gives the reference.
    """
    p, _, u, constraints = double_integrator()
    line = straight_line()["p"]
    outward = line - CENTER
    outward[:, 1] = np.minimum(outward[:, 1], -RADIUS)  # points below the zone, never above
    outward /= np.linalg.norm(outward, axis=1, keepdims=True)
    tangent = [outward[k] @ (p[k] - CENTER) >= RADIUS for k in range(N + 1)]
    cp.Problem(cp.Minimize(cp.sum_squares(u)), constraints + tangent).solve(solver=cp.CLARABEL)
    assert u.value is not None
    nlp = _solve_nlp(u.value)
    assert nlp.success, nlp.message
    positions = _linear_maps()[0] @ nlp.x.reshape(N, 2)
    assert np.all(positions[:, 1] <= CENTER[1])  # the optimum below the zone, as intended
    return float(nlp.fun), nlp.x.reshape(N, 2)


def assert_monotone(result: SCPResult):
    """Accepted steps after the first never increase the penalised cost."""
    accepted = [h for h in result.history if h.accepted]
    costs = [h.penalized_cost for h in accepted]
    assert np.all(np.diff(costs) <= 0), costs
    assert all(h.actual_improvement >= 0 for h in accepted[1:])


# -- the teaching problem -----------------------------------------------------------------------


@pytest.mark.parametrize(("trust_region", "radius"), [("inf", 3.0), ("2", 15.0), ("soft", 3.0)])
def test_teaching_problem_converges(trust_region, radius, reference_optimum):
    result = solve_scp(
        teaching_problem(), straight_line(), trust_region=trust_region, trust_radius=radius
    )
    assert result.status is SCPStatus.CONVERGED and result.success, result.reason
    p, u = result["p"], result["u"]
    clearance = np.sum((p - CENTER) ** 2, axis=1) - RADIUS**2
    assert np.all(clearance >= -1e-6)
    p_sim, v_sim = rollout(u)
    np.testing.assert_allclose(p, p_sim, atol=1e-6)
    np.testing.assert_allclose(p[-1], GOAL, atol=1e-6)
    np.testing.assert_allclose(v_sim[-1], 0.0, atol=1e-6)
    assert result.cost == pytest.approx(np.sum(u**2), rel=1e-12)
    assert result.cost == pytest.approx(reference_optimum[0], rel=1e-6)
    assert result.max_violation <= 1e-6
    assert_monotone(result)
    if trust_region != "soft":
        for h in result.history:
            assert h.trust_step <= h.trust_radius * (1 + 1e-6) + 1e-8


@pytest.mark.parametrize("mode", ["sparse", "model"])
def test_linearisation_forms_agree(mode, reference_optimum):
    result = solve_scp(teaching_problem(mode), straight_line(), trust_radius=3.0)
    assert result.success, result.reason
    assert result.cost == pytest.approx(reference_optimum[0], rel=1e-6)
    np.testing.assert_allclose(result["u"], reference_optimum[1], atol=1e-3)
    assert np.all(np.sum((result["p"] - CENTER) ** 2, axis=1) - RADIUS**2 >= -1e-6)


def _keep_out_returning(form):
    """The keep-out constraint whose ``jac`` returns the sparse Jacobian in ``form``, counted."""
    dense = keep_out(cp.Variable((N + 1, 2), name="p"))
    calls = {"fun": 0, "jac": 0}

    def fun(z):
        calls["fun"] += 1
        return dense.fun(z)

    def jac(z):
        calls["jac"] += 1
        J = sp.csr_matrix(dense.jac(z))  # two entries per row, columns sorted: canonical
        if form == "unsorted":  # the same entries, each row's two columns swapped in storage
            indices, data = J.indices.copy(), J.data.copy()
            indices[0::2], indices[1::2] = J.indices[1::2], J.indices[0::2]
            data[0::2], data[1::2] = J.data[1::2], J.data[0::2]
            J = sp.csr_matrix((data, indices, J.indptr), shape=J.shape)
        elif form == "explicit_zero":  # one more stored entry, a zero outside the pattern
            coo = J.tocoo()
            entries = (np.r_[coo.data, 0.0], (np.r_[coo.row, 0], np.r_[coo.col, 2 * N + 1]))
            J = sp.csr_matrix(entries, shape=J.shape)
        return J

    return fun, jac, calls


@pytest.mark.parametrize("form", ["unsorted", "explicit_zero"])
def test_sparse_jacobian_storage_does_not_change_the_run(form):
    # The canonical CSR Jacobian, stored like the pattern, takes the direct path (its data are
    # the entries); any other storage of the same matrix takes the general one. Both must
    # linearise identically: the same run, iteration by iteration.
    pattern = keep_out(cp.Variable((N + 1, 2), name="p"), mode="sparse").sparsity

    def run(which):
        p, v, u, constraints = double_integrator()
        fun, jac, _ = _keep_out_returning(which)
        g = NonconvexConstraint(fun, [p], jac, name="keep_out", sparsity=pattern)
        problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], [u])
        return solve_scp(problem, straight_line(), trust_radius=3.0)

    canonical, other = run("canonical"), run(form)
    assert canonical.success and other.success
    assert canonical.iterations == other.iterations
    np.testing.assert_allclose(
        [h.penalized_cost for h in other.history],
        [h.penalized_cost for h in canonical.history],
        rtol=1e-9,
    )
    np.testing.assert_allclose(other["u"], canonical["u"], atol=1e-9)


def test_a_sparse_jacobian_too_large_to_compile_is_refused_with_its_size():
    # cvxpy's parametrised compile of the sparse form needs memory growing with the square of
    # the structural nonzeros (SPARSE_ENTRY_LIMIT's measurements): one entry more than the
    # limit is a clear error at build time, naming the constraint and the count; the limit
    # itself builds.
    from rgocp.sequential.linearization import SPARSE_ENTRY_LIMIT, Linearization

    for count, refused in ((SPARSE_ENTRY_LIMIT, False), (SPARSE_ENTRY_LIMIT + 1, True)):
        z = cp.Variable(count, name="z")
        pattern = sp.identity(count, format="csr")
        g = NonconvexConstraint(
            lambda values: values["z"] ** 2 - 1.0,
            [z],
            lambda values: sp.diags(2.0 * values["z"], format="csr"),
            name="squares",
            sparsity=pattern,
        )
        if refused:
            with pytest.raises(InvalidInputError, match=rf"'squares'.*got {count}"):
                Linearization(g, "squares", count)
        else:
            assert Linearization(g, "squares", count).mode == "sparse"


def test_initial_point_evaluated_once():
    # Building the subproblem evaluates `fun` (for the sizes) and `jac` (to detect the sparsity)
    # at the initial point; the run's evaluation and first linearisation there reuse them.
    p, v, u, constraints = double_integrator()
    fun, jac, calls = _keep_out_returning("canonical")
    g = NonconvexConstraint(fun, [p], jac, name="keep_out")
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], [u])
    solver = SCPSolver(problem, trust_radius=3.0)
    result = solver.solve(straight_line())
    assert result.success, result.reason
    # one `fun` per point evaluated: the initial one and each candidate
    assert calls["fun"] == 1 + result.iterations
    # one `jac` per linearisation: at the initial point, then after each accepted step that
    # another iteration followed
    assert calls["jac"] == 1 + sum(h.accepted for h in result.history[:-1])
    calls.update(fun=0, jac=0)
    again = solver.solve(straight_line())  # built already: nothing evaluated in advance
    assert calls["fun"] == 1 + again.iterations
    assert calls["jac"] == 1 + sum(h.accepted for h in again.history[:-1])


def test_teaching_optimum_is_a_local_optimum_of_the_nlp():
    result = solve_scp(teaching_problem(), straight_line(), trust_radius=3.0)
    rng = np.random.default_rng(0)
    nlp = _solve_nlp(result["u"].ravel() + 0.05 * rng.standard_normal(2 * N))
    assert nlp.success
    assert result.cost <= nlp.fun * (1 + 1e-6)
    np.testing.assert_allclose(result["u"].ravel(), nlp.x, atol=1e-3)


def test_nonconvex_equality_constraint():
    p, v, u, constraints = double_integrator()
    m, c = N // 2, np.array([5.0, 0.2])

    def fun(z):
        return np.atleast_1d(np.sum((z["p"][m] - c) ** 2) - 2.5**2)

    def jac(z):
        block = np.zeros((1, 2 * (N + 1)))
        block[0, 2 * m : 2 * m + 2] = 2 * (z["p"][m] - c)
        return [block]

    g = NonconvexConstraint(fun, [p], jac, kind="eq", name="on_circle")
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], [u])
    result = solve_scp(problem, straight_line(), trust_radius=3.0)
    assert result.success, result.reason
    assert abs(np.linalg.norm(result["p"][m] - c) - 2.5) <= 1e-6
    assert_monotone(result)


def test_rejected_steps_shrink_the_trust_region():
    # Strict thresholds on a curved equality: steps get rejected, the radius halves, the reference
    # stays; the penalised cost still never increases.
    p, v, u, constraints = double_integrator()
    m, c = N // 2, np.array([5.0, 0.2])

    def fun(z):
        return np.atleast_1d(np.sum((z["p"][m] - c) ** 2) - 2.5**2)

    def jac(z):
        block = np.zeros((1, 2 * (N + 1)))
        block[0, 2 * m : 2 * m + 2] = 2 * (z["p"][m] - c)
        return block

    g = NonconvexConstraint(fun, [p], jac, kind="eq", name="on_circle")
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [g], [u])
    s = SCPSettings(trust_radius=3.0, rho0=0.3, rho1=0.5, rho2=0.9, max_iter=30)
    result = solve_scp(problem, straight_line(), s)
    history = result.history
    rejected = [i for i, h in enumerate(history[:-1]) if not h.accepted]
    assert len(rejected) >= 3
    for i in rejected:
        h = history[i]
        assert h.actual_improvement < s.rho0 * h.predicted_improvement
        assert history[i + 1].trust_radius == pytest.approx(h.trust_radius / s.shrink)
    assert_monotone(result)


@pytest.mark.parametrize(
    ("ratio", "accepted", "factor"),
    [(-1.0, False, 0.5), (0.1, True, 0.5), (0.5, True, 1.0), (0.9, True, 2.0), (5.0, True, 2.0)],
)
def test_update_radius_regimes(ratio, accepted, factor):
    s = SCPSettings(rho0=0.0, rho1=0.25, rho2=0.7, shrink=2.0, grow=2.0)
    decision = update_radius(ratio, 1.0, s)
    assert decision.accepted is accepted and decision.radius == factor
    clipped = update_radius(ratio, s.max_trust_radius if factor > 1 else s.min_trust_radius, s)
    assert s.min_trust_radius <= clipped.radius <= s.max_trust_radius


# -- a "nonconvex" constraint that is linear: SCP must reproduce the convex optimum ----------------


def linear_problem():
    p, v, u, constraints = double_integrator()
    lifted = np.arange(8, 18)  # these samples at y >= 0.5 ...
    k = N // 2  # ... and the middle one at x = 4

    def fun(z):
        return np.r_[0.5 - z["p"][lifted, 1], z["p"][k, 0] - 4.0]

    def jac(z):
        J = np.zeros((lifted.size + 1, 2 * (N + 1)))
        J[np.arange(lifted.size), 2 * lifted + 1] = -1.0
        J[-1, 2 * k] = 1.0
        return J

    ineq = NonconvexConstraint(lambda z: fun(z)[:-1], [p], lambda z: jac(z)[:-1], name="below")
    eq = NonconvexConstraint(
        lambda z: fun(z)[-1:], [p], lambda z: jac(z)[-1:], kind="eq", name="middle"
    )
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [ineq, eq], [u])
    direct = cp.Problem(
        cp.Minimize(cp.sum_squares(u)), [*constraints, p[lifted, 1] >= 0.5, p[k, 0] == 4.0]
    )
    direct.solve(solver="CLARABEL")
    # Copies: the SCP run shares the variables and leaves its own answer in them.
    return problem, direct.value, u.value.copy()


@pytest.mark.parametrize(
    ("solver", "settings"),
    [
        ("CLARABEL", {}),
        ("OSQP", {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000}),
    ],
)
def test_linear_constraints_reproduce_convex_optimum(solver, settings):
    problem, optimum, u_opt = linear_problem()
    result = solve_scp(problem, straight_line(), solver=solver, trust_radius=100.0, **settings)
    assert result.success, result.reason
    assert sum(h.accepted for h in result.history) <= 2
    assert result.iterations <= 3
    assert result.cost == pytest.approx(optimum, rel=1e-6)
    np.testing.assert_allclose(result["u"], u_opt, atol=1e-4)
    assert np.max(result["p"][8:18, 1]) >= 0.5  # the constraint binds: the test is not vacuous
    assert np.min(result["p"][8:18, 1]) >= 0.5 - 1e-6


# -- failures reported as statuses ----------------------------------------------------------------


def test_infeasible_problem_is_reported_not_raised():
    problem = teaching_problem(center=GOAL, radius=1.0)
    result = solve_scp(problem, straight_line(), trust_radius=3.0, max_iter=30)
    assert result.status in (SCPStatus.CONVERGED_INFEASIBLE, SCPStatus.ITERATION_LIMIT)
    assert not result.success
    assert result.max_violation > 1e-3
    assert result.reason
    if result.status is SCPStatus.CONVERGED_INFEASIBLE:
        assert "keep_out" in result.reason


def test_subproblem_infeasible_in_trust_region_is_a_solver_failure():
    # From the straight line the dynamics need |u| ~ 1.6: a unit box around u = 0 cannot hold it.
    result = solve_scp(teaching_problem(), straight_line(), trust_radius=1.0)
    assert result.status is SCPStatus.SOLVER_FAILURE and not result.success
    assert "infeasible" in result.reason and "trust_radius" in result.reason
    np.testing.assert_array_equal(result["p"], straight_line()["p"])


def test_too_small_penalty_ends_infeasible():
    result = solve_scp(teaching_problem(), straight_line(), trust_radius=3.0, penalty=1e-3)
    assert result.status is SCPStatus.CONVERGED_INFEASIBLE and not result.success
    assert "penalty" in result.reason


# -- built once, history, callback, warm start ----------------------------------------------------


def test_subproblem_built_once_and_reused(monkeypatch):
    built = []
    original = cp.Problem

    class CountingProblem(original):
        def __init__(self, *args, **kwargs):
            built.append(self)
            super().__init__(*args, **kwargs)

        def _construct_chain(self, *args, **kwargs):
            chains.append(self)  # cvxpy compiles (canonicalises) when it builds a chain
            return super()._construct_chain(*args, **kwargs)

    chains = []
    monkeypatch.setattr(cp, "Problem", CountingProblem)
    goal = cp.Parameter(2, name="goal", value=GOAL)
    p, v, u, constraints = double_integrator(goal)
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [keep_out(p)], [u])
    solver = SCPSolver(problem, trust_radius=3.0)
    assert solver.cvxpy_problem is None
    first = solver.solve(straight_line())
    assert first.success and first.iterations > 2
    assert len(built) == 1 and solver.cvxpy_problem is built[0]
    assert solver.cvxpy_problem.is_dpp()
    assert first.setup > 0
    program = solver.cvxpy_problem._cache.param_prog
    assert program is not None

    goal.value = np.array([10.0, 0.5])
    second = solver.solve(first)
    assert len(built) == 1 and solver.cvxpy_problem is built[0] and second.setup == 0.0
    assert second.success, second.reason
    np.testing.assert_allclose(second["p"][-1], [10.0, 0.5], atol=1e-6)
    # cvxpy compiled once, in `setup`: every iteration of both solves, the first included, only
    # mapped Parameters into the one parametric program (no second chain, no second program).
    assert chains == [solver.cvxpy_problem]
    assert solver.cvxpy_problem._cache.param_prog is program


def test_history_and_timings():
    result = solve_scp(teaching_problem(), straight_line(), trust_radius=3.0)
    assert len(result.history) == result.iterations
    assert [h.iteration for h in result.history] == list(range(1, result.iterations + 1))
    total = 0.0
    for h in result.history:
        assert isinstance(h, SCPIteration)
        for value in (h.cost, h.penalized_cost, h.model_cost, h.predicted_improvement):
            assert np.isfinite(value)
        assert h.step_norm >= 0 and h.trust_step >= 0 and h.virtual_control_norm >= 0
        assert h.trust_radius > 0 and h.max_violation >= 0
        assert h.solver_status == "optimal"
        t = h.timings
        assert min(t.formulate, t.compile, t.solve, t.other) >= 0
        total += t.total
    assert result.timings.total == pytest.approx(total)
    assert result.timings.solve > 0 and result.timings.formulate > 0
    # The straight line violates the keep-out: virtual controls are active on the first step only.
    assert result.history[0].virtual_control_norm > 0.1
    assert result.history[-1].virtual_control_norm < 1e-6
    assert np.isnan(result.history[0].ratio)  # restoration of the dynamics
    assert any(np.isfinite(h.ratio) for h in result.history)


def test_callback_stops_early():
    seen = []

    def callback(record):
        seen.append(record)
        return record.iteration == 2

    result = solve_scp(teaching_problem(), straight_line(), trust_radius=3.0, callback=callback)
    assert result.status is SCPStatus.STOPPED_BY_CALLBACK and not result.success
    assert result.iterations == 2 and len(seen) == 2 and seen == result.history


def test_warm_start_from_converged_result():
    solver = SCPSolver(teaching_problem(), trust_radius=3.0)
    first = solver.solve(straight_line())
    assert first.success
    again = solver.solve(first)
    assert again.success and again.iterations <= 2
    assert again.cost == pytest.approx(first.cost, rel=1e-8)
    keyed = solver.solve({v: first[v.name()] for v in solver.problem.variables})
    assert keyed.success and keyed.iterations <= 2


def test_logging(caplog):
    with caplog.at_level(logging.DEBUG, logger="rgocp.sequential"):
        result = solve_scp(teaching_problem(), straight_line(), trust_radius=3.0, max_iter=3)
    lines = [r for r in caplog.records if r.name == "rgocp.sequential"]
    assert sum(bool(re.match(r"SCP +\d+:", r.getMessage())) for r in lines) == result.iterations
    assert result.status is SCPStatus.ITERATION_LIMIT and "max_iter" in result.reason


# -- bad input raises, naming the argument --------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "word"),
    [
        ({"trust_radius": -1.0}, "trust_radius"),
        ({"trust_region": "fro"}, "trust_region"),
        ({"penalty": 0.0}, "penalty"),
        ({"max_iter": 0}, "max_iter"),
        ({"rho1": 0.9}, "rho"),
        ({"shrink": 1.0}, "shrink"),
        ({"trust_radius": 1e9}, "trust_radius"),
    ],
)
def test_bad_settings_raise(changes, word):
    with pytest.raises(InvalidInputError, match=word):
        SCPSettings(**changes)
    with pytest.raises(InvalidInputError, match=word):
        solve_scp(teaching_problem(), straight_line(), **changes)


def test_unknown_solver_raises():
    with pytest.raises(SolverNotAvailableError, match="solver"):
        SCPSettings(solver="NO_SUCH_SOLVER")
    with pytest.raises(SolverNotAvailableError, match="solver"):
        solve_scp(teaching_problem(), straight_line(), solver="NO_SUCH_SOLVER")


def test_qp_solver_refuses_cone_trust_region():
    with pytest.raises(InvalidInputError, match="solver"):
        solve_scp(teaching_problem(), straight_line(), solver="OSQP", trust_region="2")


def test_unknown_solver_setting_raises():
    with pytest.raises(InvalidInputError, match="bogus_setting"):
        solve_scp(teaching_problem(), straight_line(), trust_radius=3.0, bogus_setting=1)


def test_bad_problems_raise():
    p, v, u, constraints = double_integrator()
    a, b = cp.Parameter(nonneg=True, value=1.0), cp.Parameter(nonneg=True, value=2.0)
    with pytest.raises(InvalidInputError, match="DPP"):
        SCPProblem([p, v, u], cp.sum_squares(u), [*constraints, a * b * p[:, 0] <= 20])
    with pytest.raises(InvalidInputError, match="convex"):
        SCPProblem([p, v, u], -cp.sum_squares(u), constraints)
    with pytest.raises(InvalidInputError, match="variables"):
        SCPProblem([p, v], cp.sum_squares(u), constraints)
    with pytest.raises(InvalidInputError, match="jac"):
        NonconvexConstraint(lambda z: 0.0, [p])
    with pytest.raises(InvalidInputError, match="kind"):
        NonconvexConstraint(lambda z: 0.0, [p], lambda z: 0.0, kind="le")
    with pytest.raises(InvalidInputError, match="distinct names"):
        SCPProblem([p, cp.Variable(2, name="p")], cp.sum_squares(p))


def test_bad_initial_and_jacobian_raise():
    problem = teaching_problem()
    guess = straight_line()
    with pytest.raises(InvalidInputError, match="u"):
        solve_scp(problem, {"p": guess["p"], "v": guess["v"]})
    with pytest.raises(InvalidInputError, match=r"initial\['p'\]"):
        solve_scp(problem, {**guess, "p": np.zeros((N, 2))})
    with pytest.raises(InvalidInputError, match="q"):
        solve_scp(problem, {**guess, "q": 1.0})

    p, v, u, constraints = double_integrator()
    dense = keep_out(p)
    pattern = np.zeros((N + 1, 2 * (N + 1)))
    pattern[:, ::2] = 1.0  # misses the y columns, where the Jacobian is nonzero
    wrong = NonconvexConstraint(dense.fun, [p], dense.jac, name="keep_out", sparsity=pattern)
    problem = SCPProblem([p, v, u], cp.sum_squares(u), constraints, [wrong], [u])
    with pytest.raises(InvalidInputError, match="outside `sparsity`"):
        solve_scp(problem, guess, trust_radius=3.0)

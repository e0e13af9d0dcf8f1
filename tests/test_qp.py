"""The QP form of the convex RG-OCP, the backend registry and the residual checker."""

import dataclasses

import numpy as np
import pytest

from rgocp import scenario
from rgocp.dynamics import LinearDynamics
from rgocp.errors import InvalidInputError, SolverNotAvailableError
from rgocp.ocp import RGOCP, ConvexRGOCP, Halfspace
from rgocp.ocp import registry as bk
from rgocp.ocp.qp import QPRGOCP, RGOCPQP
from rgocp.ocp.residuals import residuals
from rgocp.ocp.solve import make_solver
from rgocp.status import Status

QP_BACKENDS = [name for name, b in bk.BACKENDS.items() if b.family == "qp"]


#: Backends whose solve of the paper QP (lifted target) takes over 5 s on 2 cores.
SLOW_QP = {"qp:proxqp"}


def _param(name):
    backend = bk.BACKENDS[name]
    marks = [
        pytest.mark.skipif(
            not backend.installed, reason=f"{name} not installed: {backend.install_hint}"
        )
    ]
    if name in SLOW_QP:
        marks.append(pytest.mark.slow)
    return pytest.param(name, marks=marks)


@pytest.fixture(scope="module")
def paper():
    # The paper's chain (8-vertex prism, sampled containment): every QP backend solves it.
    return scenario.build(scenario.load("paper_prism"))[1]


def _random_problem(seed=3):
    """A 2-D double-integrator-like LTI system with damping, random target near a rollout."""
    rng = np.random.default_rng(seed)
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, 2:] = -0.05 * np.eye(2)
    B = np.vstack([np.zeros((2, 2)), np.diag([0.5, 0.3])])
    dyn = LinearDynamics(A, B, position_indices=[0, 1], velocity_indices=[2, 3])
    N, dt = 12, 0.5
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    u_ref = rng.uniform(-0.3, 0.3, (N, 2))
    x0 = np.array([0.0, 0.0, 0.1, -0.1])
    x_ref = dyn.rollout(x0, u_ref[None], dt)[0]
    end = x_ref[-1, :2]
    vertices = end + rng.uniform(-0.02, 0.02, (5, 2))
    return RGOCP(
        dynamics=dyn,
        x0=x0,
        N=N,
        dt=dt,
        u_max=1.0,
        target_vertices=vertices,
        nominal_endpoint=end,
        delta_nom=0.01,
        directions=directions,
        v_max=1.0,
        state_upper=np.array([np.inf, 5.0, np.inf, np.inf]),
        state_lower=np.array([-5.0, -np.inf, -np.inf, -np.inf]),
        control_weight=1.3,
        radius_weight=0.7,
        containment="sampled",
    )


@pytest.fixture(scope="module")
def small():
    return _random_problem()


@pytest.fixture(scope="module")
def references(paper, small):
    out = {}
    for key, problem in (("paper", paper), ("small", small)):
        solver = ConvexRGOCP(problem, "CLARABEL")
        result = solver.solve()
        assert result.status == "solved"
        out[key] = (result, solver.answer)
    return out


#: Relative cost agreement asked of a backend that says "solved". The backends stop at absolute
#: tolerances of 1e-7 to 1e-9 (registry defaults) on problems whose cost is about 1e-2, so
#: their costs may differ from the reference by up to about 1e-5 relative; what makes an answer
#: correct is the residual check below, which every "solved" answer must pass at 1e-6.
COST_RTOL = 1e-5

#: Backends whose optimum these tests demand: the library's defaults for the facet QP.
MUST_SOLVE = {"qp:piqp", "qp:clarabel"}


@pytest.mark.parametrize("name", [_param(n) for n in QP_BACKENDS])
@pytest.mark.parametrize("which", ["paper", "small"])
def test_qp_answer_is_the_optimum_or_an_honest_failure(name, which, paper, small, references):
    """A backend that says solved has the reference's optimum and passes the exact re-check; one
    that does not solve says so and is not certified. Which solver fails is a release's detail
    (HiGHS 1.16.0 failed on ``small``, 1.16.1 solves it), so it is not pinned here."""
    problem = {"paper": paper, "small": small}[which]
    ref, _ = references[which]
    solver = make_solver(problem, name)
    result = solver.solve()
    assert result.backend == name and result.method == "convex"
    if result.status != "solved":
        assert name not in MUST_SOLVE, result.reason
        assert not result.success and not result.certified
        assert result.reason, "a failed solve must say why"
        return
    assert result.certified
    assert abs(result.cost - ref.cost) <= COST_RTOL * abs(ref.cost)
    assert np.max(np.abs(result.u_nominal - ref.u_nominal)) <= 1e-4
    assert abs(result.R_delta - ref.R_delta) <= COST_RTOL * problem.u_max
    check = residuals(problem, solver.answer.u, solver.answer.R, solver.answer.mu)
    assert check.max <= 1e-6, check.items


def test_reference_answer_has_tiny_residuals(paper, small, references):
    for key, problem in (("paper", paper), ("small", small)):
        answer = references[key][1]
        check = residuals(problem, answer[0], answer[2], answer[3], answer[1])
        assert check.max <= 1e-7, check.items
        # the optimum is on its limits: the checker is not vacuous
        assert check.items.keys() >= {"control", "velocity", "containment", "sum", "sign"}


def test_whole_control_set_respects_limits_by_sampling(paper):
    """Every control of the set, not only the cover, keeps |v| and |u| within their limits."""
    solver = make_solver(paper, "qp:piqp")
    result = solver.solve()
    rng = np.random.default_rng(0)
    s = rng.normal(size=(4000, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    s *= rng.random((4000, 1)) ** (1 / 3)
    s[:2000] /= np.linalg.norm(s[:2000], axis=1, keepdims=True)  # half on the boundary
    G = paper.dynamics.input_to_state(paper.N, paper.dt)
    v = result.x_nominal[None, :, 3:] + result.R_delta * np.einsum("kam,jm->jka", G[:, 3:], s)
    assert np.max(np.abs(v)) <= paper.v_max + 1e-7
    assert np.max(np.abs(v)) >= paper.v_max - 1e-3  # active: the bound is tight
    u = np.abs(result.u_nominal)[None] + result.R_delta * np.abs(s)[:, None, :]
    assert np.max(u) <= paper.u_max + 1e-7


def test_checker_flags_perturbed_answers(paper):
    solver = make_solver(paper, "qp:piqp")
    solver.solve()
    u, x, R, mu = solver.answer
    assert residuals(paper, u, R, mu, x).max <= 1e-6
    bad_mu = mu.copy()
    bad_mu[0, np.argmax(mu[0])] += 1e-3
    check = residuals(paper, u, R, bad_mu, x)
    assert check.max >= 1e-4 and check.worst in ("containment", "sum")
    bad_u = u.copy()
    bad_u[5] *= 1.001
    check = residuals(paper, bad_u, R, mu, x)
    assert check.items["containment"] > 1e-6  # the rollout moved the endpoint
    assert check.items["trajectory"] > 1e-6  # and the returned states no longer match
    check = residuals(paper, u, R + 1e-4, mu, x)
    assert check.items["control"] > 0 and check.items["sum"] > 0


def test_update_reuses_the_pattern_and_matches_a_fresh_build(paper):
    solver = QPRGOCP(paper, "piqp")
    qp = solver.qp
    first = solver.solve()
    P, G, A = qp.P, qp.G, qp.A
    indptr, indices, data = A.indptr, A.indices, A.data.copy()
    rng = np.random.default_rng(1)
    moved = paper.target_vertices + rng.uniform(-0.01, 0.01, paper.target_vertices.shape)
    endpoint = paper.nominal_endpoint + np.array([0.01, -0.01, 0.0])
    x0 = np.array([0.05, 0.0, -0.02, 0.0, 0.0, 0.0])
    again = solver.solve(target_vertices=moved, nominal_endpoint=endpoint, x0=x0)
    assert qp.P is P and qp.G is G and qp.A is A
    assert A.indptr is indptr and A.indices is indices and np.array_equal(A.data, data)
    assert again.timings_ms["build"] == 0.0 and first.timings_ms["build"] > 0.0
    fresh_problem = dataclasses.replace(
        paper, target_vertices=moved, nominal_endpoint=endpoint, x0=x0
    )
    fresh = QPRGOCP(fresh_problem, "piqp").solve()
    assert fresh.status == again.status == "solved"
    assert abs(again.cost - fresh.cost) <= 1e-9 * fresh.cost
    assert np.max(np.abs(again.u_nominal - fresh.u_nominal)) <= 1e-6
    assert abs(again.cost - first.cost) > 1e-4  # the update did change the problem
    rebuilt = RGOCPQP(fresh_problem)
    for name in ("b", "h", "lb", "ub", "q"):
        assert np.array_equal(getattr(rebuilt, name), getattr(qp, name)), name
    cvx = ConvexRGOCP(fresh_problem).solve()
    assert abs(again.cost - cvx.cost) <= 1e-6 * cvx.cost


def test_the_kept_piqp_solver_recovers_after_an_infeasible_re_solve(paper):
    """PIQP is set up once and only updated (ocp.qp_status.KeptPIQP): an infeasible re-solve in
    between leaves nothing behind, and every answer equals a fresh qpsolvers call's."""
    import qpsolvers

    problem = dataclasses.replace(paper, containment="facets", directions=64)
    solver = QPRGOCP(problem, "piqp")
    first = solver.solve()
    far = problem.x0 + np.array([50.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    lost = solver.solve(x0=far)
    assert first.certified and lost.status == "infeasible" and not lost.certified
    moved = problem.nominal_endpoint + np.array([0.01, 0.0, -0.01])
    again = solver.solve(x0=problem.x0, nominal_endpoint=moved)
    qp = solver.qp
    fresh = qpsolvers.solve_problem(
        qpsolvers.Problem(qp.P, qp.q, qp.G, qp.h, qp.A, qp.b, qp.lb, qp.ub), solver="piqp"
    )
    assert again.certified and abs(again.cost - first.cost) > 1e-6
    assert np.max(np.abs(again.u_nominal - qp.unpack(fresh.x)[0])) <= 1e-7


def test_update_validates_input(paper):
    solver = QPRGOCP(paper, "piqp")
    with pytest.raises(InvalidInputError, match="target"):
        solver.solve(target_vertices=np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="x0"):
        solver.solve(x0=np.zeros(5))


def test_not_a_qp_raises_naming_the_argument(paper):
    obstacle = dataclasses.replace(paper, obstacles=(Halfspace(np.array([0, 0, -1.0]), -1.4),))
    with pytest.raises(InvalidInputError, match=r"problem\.obstacles.*cvxpy"):
        RGOCPQP(obstacle)
    ball = dataclasses.replace(paper, control_set="ball")
    with pytest.raises(InvalidInputError, match=r"problem\.control_set.*cvxpy"):
        make_solver(ball, "qp:piqp")
    with pytest.raises(InvalidInputError, match="problem"):
        RGOCPQP("not a problem")
    # the cvxpy path takes the ball control set
    result = make_solver(ball, "cvxpy:clarabel").solve()
    assert result.backend == "cvxpy:clarabel" and result.status == "solved"


def test_registry_names_and_missing_solvers(monkeypatch):
    assert bk.DEFAULT_BACKEND in bk.available_backends()
    assert set(bk.available_backends("qp")) <= set(QP_BACKENDS)
    with pytest.raises(InvalidInputError, match="Did you mean 'qp:osqp'"):
        bk.get_backend("qp:nonsense")
    fake = bk.Backend("qp:fake", "qp", "fake", "rgocp_no_such_module", "fake-solver")
    monkeypatch.setitem(bk.BACKENDS, "qp:fake", fake)
    assert bk.missing_backends()["qp:fake"] == "pip install fake-solver"
    assert "qp:fake" not in bk.available_backends()
    with pytest.raises(SolverNotAvailableError, match="pip install fake-solver"):
        make_solver(None, "qp:fake")
    with pytest.raises(InvalidInputError, match="no_such_qp_solver"):
        QPRGOCP(_random_problem(), "no_such_qp_solver")


def test_failures_become_statuses(paper):
    # an endpoint far from every vertex: the containment cannot hold
    far = dataclasses.replace(paper, nominal_endpoint=paper.nominal_endpoint + 3.0)
    result = make_solver(far, "qp:piqp").solve()
    assert result.status in (Status.INFEASIBLE, Status.SOLVER_ERROR)
    assert not result.success and np.isnan(result.cost) and result.reason


def test_structure_is_collapsed(paper):
    """One row per limit and sample time whatever M is: only mu's columns grow with M."""
    small, large = RGOCPQP(paper), RGOCPQP(dataclasses.replace(paper, directions=128))
    assert small.G.shape[0] == large.G.shape[0]
    assert large.A.shape[0] == small.A.shape[0]
    V = len(paper.target_vertices)
    assert large.layout.size - small.layout.size == V * (128 - 32)
    assert large.G.nnz == small.G.nnz


def _hcw_qp_problem(mean_motion, v_max):
    base = scenario.load("paper")
    base["chaser"].update(model="hcw", mean_motion=mean_motion, v_max=v_max)
    return scenario.build(base)[1]


def test_proxqp_infeasible_on_a_feasible_hcw_problem_is_not_reported_infeasible():
    """HCW, mean_motion 0.01, dt 1 s: PIQP certifies an answer, ProxQP answered
    PROXQP_PRIMAL_INFEASIBLE (its test reads one Newton step of its scaled problem against a
    fixed 1e-4). Its duals prove nothing, so the status is a failed solve with its word."""
    problem = _hcw_qp_problem(0.01, 0.3)
    assert make_solver(problem, "qp:piqp").solve().certified
    result = make_solver(problem, "qp:proxqp").solve()
    assert result.status == "solver_error" and not result.certified
    assert "PROXQP_PRIMAL_INFEASIBLE, not established" in result.reason, result.reason


def test_infeasible_is_said_only_with_a_checked_farkas_certificate():
    """v_max = 0.05 is infeasible: PIQP's and OSQP's certificates pass the check. The same
    certificate checked against the feasible v_max = 0.3 (same matrices, other bounds) fails:
    the check can say no."""
    import qpsolvers

    infeasible = _hcw_qp_problem(0.01, 0.05)
    for backend in ("qp:piqp", "qp:osqp"):
        result = make_solver(infeasible, backend).solve()
        assert result.status == "infeasible" and not result.certified, result.reason
        assert "duals prove it" in result.reason, result.reason
    qp = make_solver(infeasible, "qp:piqp").qp
    feasible = make_solver(_hcw_qp_problem(0.01, 0.3), "qp:piqp").qp
    assert (qp.G != feasible.G).nnz == 0 and not np.array_equal(qp.h, feasible.h)
    answer = qpsolvers.solve_problem(
        qpsolvers.Problem(qp.P, qp.q, qp.G, qp.h, qp.A, qp.b, qp.lb, qp.ub), solver="osqp"
    )
    assert qp.farkas(qp.G, qp.h, qp.lb, qp.ub, answer)[0]
    proven, why = feasible.farkas(feasible.G, feasible.h, feasible.lb, feasible.ub, answer)
    assert not proven and "prove nothing" in why

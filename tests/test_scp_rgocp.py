"""The SCP formulation of the RG-OCP: nonlinear dynamics and the paper's bilinear containment.

Solutions are checked by independent simulation (solve_ivp at rtol 1e-10, closed-form double
integrator) from ``ocp_reference``.
"""

import numpy as np
import pytest
from ocp_reference import double_integrator_states, nonlinear_states

import rgocp.scenario as scenarios
from rgocp.dynamics import Dynamics
from rgocp.errors import InvalidInputError
from rgocp.ocp import RGOCP, SCPRGOCP, solve

MASS, DRAG, DT, N = 32.0, 0.05, 1.0, 30
U_MAX, V_MAX, DELTA_NOM = 0.5, 0.4, 0.05
X0 = np.zeros(6)


def drag_field(x, u):
    """``p' = v``, ``v' = u / m - c |v| v``: a double integrator with quadratic drag."""
    v = x[:, 3:]
    return np.hstack([v, u / MASS - DRAG * np.linalg.norm(v, axis=1, keepdims=True) * v])


@pytest.fixture(scope="module")
def paper():
    return scenarios.build(scenarios.load("paper_prism"))[1]  # the sampled form, bilinear too


@pytest.fixture(scope="module")
def drag_problem(paper):
    dynamics = Dynamics(
        drag_field, 6, 3, vectorized=True, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5]
    )
    # v_max = 0.4: with the paper's 0.25 the first-order sampling padding leaves no room.
    return RGOCP(
        dynamics=dynamics,
        x0=X0,
        N=N,
        dt=DT,
        u_max=U_MAX,
        target_vertices=paper.target_vertices,
        nominal_endpoint=paper.nominal_endpoint,
        delta_nom=DELTA_NOM,
        directions=32,
        v_max=V_MAX,
    )


@pytest.fixture(scope="module")
def drag_result(drag_problem):
    return solve(drag_problem)  # auto: SCP for nonlinear dynamics


@pytest.fixture(scope="module")
def drag_states(drag_result):
    """solve_ivp states of the 32 sampled controls, shape (32, N+1, 6)."""
    r = drag_result
    controls = r.u_nominal[None] + r.R_delta * r.directions[:, None, :]
    return nonlinear_states(drag_field, X0, controls, DT, rtol=1e-10)


def test_nonlinear_scp_solves(drag_result):
    assert drag_result.method == "scp"
    assert drag_result.status == "solved" and drag_result.success
    assert drag_result.R_delta > 0.01
    assert drag_result.iterations >= 1 and len(drag_result.history) == drag_result.iterations


def test_nonlinear_endpoints_contain_the_vertices(drag_problem, drag_result, drag_states):
    lam = drag_result.Lambda
    assert np.all(lam >= 0) and np.allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    ends = drag_states[:, -1, :3]
    assert np.max(np.abs(lam @ ends - drag_problem.target_vertices)) <= 1e-4
    # Not vacuous: the drag matters, so the linear model's endpoints would miss by far.
    controls = drag_result.u_nominal[None] + drag_result.R_delta * drag_result.directions[:, None]
    linear_ends = double_integrator_states(X0, controls, DT, MASS)[:, -1, :3]
    assert np.max(np.abs(lam @ linear_ends - drag_problem.target_vertices)) > 0.1


def test_nonlinear_solution_respects_the_limits(drag_problem, drag_result, drag_states):
    r = drag_result
    assert np.max(np.abs(r.u_nominal) + r.R_delta) <= U_MAX + 1e-9
    assert np.max(np.abs(drag_states[:, :, 3:])) <= V_MAX + 1e-7
    nominal = nonlinear_states(drag_field, X0, r.u_nominal[None], DT, rtol=1e-10)[0]
    assert np.max(np.abs(nominal[-1, :3] - drag_problem.nominal_endpoint)) <= DELTA_NOM + 1e-6
    # The library's RK4 rollouts agree with solve_ivp.
    assert np.max(np.abs(r.rollouts - drag_states)) <= 1e-6


def test_the_bilinear_form_of_a_large_target_is_refused_before_it_exhausts_the_memory():
    # The built-in paper scenario: 64 outer vertices x 256 directions; the paper's bilinear
    # containment would ask cvxpy for an 18 GiB index array. The error names `lifted`.
    problem = scenarios.build(scenarios.load("paper"))[1]
    with pytest.raises(InvalidInputError, match=r"`lifted` True.*64 vertices and 256"):
        SCPRGOCP(problem, lifted=False)


@pytest.mark.parametrize("start", ["default", "perturbed"])
def test_bilinear_containment_reaches_the_convex_optimum(paper, start):
    convex = solve(paper, "convex")
    program = SCPRGOCP(paper, lifted=False)
    assert not program.lifted and program.coefficients.name() == "lam"
    initial = None
    if start == "perturbed":
        # Away from the optimum, with uniform coefficients: the SCP must do the work.
        guess = program.initial_guess()
        u = 0.8 * guess["u"]
        initial = {
            "u": u,
            "R_delta": np.array(1.3 * float(guess["R_delta"])),
            "lam": np.full_like(guess["lam"], 1.0 / guess["lam"].shape[1]),
            "x": double_integrator_states(X0, u[None], DT, MASS)[0],
        }
    result = program.solve(initial=initial)
    assert result.status == "solved"
    assert result.cost == pytest.approx(convex.cost, rel=1e-6)
    assert np.max(np.abs(result.u_nominal - convex.u_nominal)) <= 1e-5
    if start == "perturbed":
        assert result.iterations > 2


def test_an_scp_whose_subproblems_were_not_solved_does_not_say_converged():
    """SCS capped at one iteration answers every subproblem 'optimal_inaccurate': the loop
    stalled on those answers, so the SCP converged to nothing, and must not say it did."""
    scenario = scenarios.load("paper")
    scenario["chaser"].update(N=10, dt=3.0)
    problem = scenarios.build(scenario)[1]
    result = solve(problem, "scp", solver="cvxpy:scs", options={"max_iters": 1})
    assert "converged" not in result.status and result.status != "solved"
    assert not result.certified
    assert f"subproblem of iteration {result.iterations}, whose answer" in result.reason
    assert "optimal_inaccurate" in result.reason

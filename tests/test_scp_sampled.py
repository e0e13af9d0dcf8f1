"""The sampled SCP for nonlinear chasers: its directly assembled subproblem, and its optimum.

The model the subproblem holds is compared with the true rollouts of the chaser (its error must
vanish at the reference and shrink quadratically away from it), the solve with the IPOPT NLP on
the same formulation (``nlp:ipopt``, CasADi's own RK4 graph), and the answer's limits with an
independent simulation (solve_ivp, ``ocp_reference``).
"""

import dataclasses

import numpy as np
import pytest
from ocp_reference import nonlinear_states

import rgocp.scenario as scenarios
from rgocp.errors import InvalidInputError
from rgocp.ocp import SCPRGOCP
from rgocp.ocp.scp_sampled import SampledFormulation


def drag_field(x, u, mass, drag):
    v = x[:, 3:]
    return np.hstack([v, u / mass - drag * np.linalg.norm(v, axis=1, keepdims=True) * v])


@pytest.fixture(scope="module")
def drag():
    return dataclasses.replace(scenarios.build(scenarios.load("drag"))[1], containment="sampled")


@pytest.fixture(scope="module")
def short_drag(drag):
    """``drag`` on 10 intervals of 3 s (same horizon), small enough for IPOPT in a test."""
    return dataclasses.replace(drag, N=10, dt=3 * drag.dt)


def reference_point(p, rng):
    V, M = len(p.target_vertices), len(p.directions)
    lam = rng.random((V, M))
    return {
        "u": 0.2 * p.u_max * rng.uniform(-1, 1, (p.N, 3)),
        "R_delta": np.array(0.05 * p.u_max),
        "lam": lam / lam.sum(axis=1, keepdims=True),
    }


def test_the_assembled_model_is_the_first_order_expansion(drag):
    """Model minus truth: zero at the reference, and quartered when the step is halved."""
    rng = np.random.default_rng(3)
    sub = SampledFormulation(drag)
    ref = reference_point(drag, rng)
    sub.linearize(ref)
    true, model = sub.evaluate(ref), sub.linear_model(ref)
    assert np.max(np.abs(model["limits"] - true.g[0])) <= 1e-10
    assert np.max(np.abs(model["containment"] - true.g[1])) <= 1e-10
    direction = {
        "u": rng.uniform(-1, 1, ref["u"].shape),
        "R_delta": np.array(1.0),
        "lam": rng.uniform(-1, 1, ref["lam"].shape),
    }
    errors = []
    for h in (0.04, 0.02, 0.01):
        point = {k: ref[k] + h * np.asarray(direction[k]) for k in ref}
        true, model = sub.evaluate(point), sub.linear_model(point)
        X = sub.rollouts(point)[0]
        errors.append(
            (
                np.max(np.abs(model["states"] - X)),
                np.max(np.abs(model["limits"] - true.g[0])),
                np.max(np.abs(model["containment"] - true.g[1])),
            )
        )
    errors = np.array(errors)
    assert np.all(errors[0] > 1e-9), errors  # the drag makes the rollouts nonlinear
    ratios = errors[:-1] / errors[1:]
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios  # second-order remainder


def test_sampled_scp_respects_the_limits_in_simulation(short_drag):
    p = short_drag
    result = SCPRGOCP(p, formulation="sampled").solve()
    assert result.status == "solved" and not result.certified, result.reason
    assert "sampled formulation" in result.reason
    dyn = p.dynamics
    controls = (
        result.u_nominal[None] + result.R_delta * np.vstack([np.zeros(3), p.directions])[:, None]
    )
    X = nonlinear_states(
        lambda x, u: drag_field(x, u, dyn.mass, dyn.drag_coefficient), p.x0, controls, p.dt
    )
    kappa = SampledFormulation(p).kappa[:, 3:]
    # every rollout within v_max less its padding (the formulation's limit), to 1e-7 m/s
    assert np.max(np.abs(X[:, :, 3:]) + result.R_delta * kappa[None]) <= p.v_max + 1e-7
    assert np.max(np.abs(X[0, -1, :3] - p.nominal_endpoint)) <= p.delta_nom + 1e-7
    ends = X[1:, -1, :3]
    assert np.max(np.abs(result.Lambda @ ends - p.target_vertices)) <= 1e-6
    assert np.max(np.abs(result.u_nominal) + result.R_delta) <= p.u_max + 1e-9


@pytest.mark.slow
def test_sampled_scp_reaches_the_ipopt_optimum(short_drag):
    pytest.importorskip("casadi")
    from rgocp.ocp.nlp import solve_nlp

    nlp = solve_nlp(short_drag)
    scp = SCPRGOCP(short_drag, formulation="sampled").solve()
    assert nlp["status"] == "solved" and scp.status == "solved"
    assert abs(scp.cost - nlp["cost"]) <= 1e-4 * nlp["cost"], (scp.cost, nlp["cost"])
    assert abs(scp.R_delta - nlp["R_delta"]) <= 1e-4 * nlp["R_delta"]


def test_an_infeasible_sampled_problem_says_what_blocks(short_drag):
    """``v_max = 0.1`` m/s cannot carry the chaser 5 m in 30 s; the start's linearisation says
    `v_max` blocks, but for nonlinear dynamics that is no proof, so the result makes no claim
    (``converged_infeasible``, not ``infeasible``) and says why."""
    result = SCPRGOCP(dataclasses.replace(short_drag, v_max=0.1), formulation="sampled").solve()
    assert result.status == "converged_infeasible" and not result.success
    words = result.reason
    assert "local verdict" in words and "`v_max` of this program" in words, words


def test_resolve_with_another_initial_state(short_drag):
    p = short_drag
    scp = SCPRGOCP(p, formulation="sampled")
    first = scp.solve()
    moved = p.x0.copy()
    moved[:3] += 0.5
    again = scp.solve(x0=moved)
    assert first.status == again.status == "solved"
    assert not np.allclose(first.u_nominal, again.u_nominal)
    np.testing.assert_allclose(again.x_nominal[0], moved)
    with pytest.raises(InvalidInputError, match="vertices"):
        scp.solve(target=np.asarray(p.target_vertices)[:5])


def test_only_clarabel_solves_the_assembled_subproblem(short_drag):
    with pytest.raises(InvalidInputError, match="CLARABEL"):
        SCPRGOCP(short_drag, solver="OSQP", formulation="sampled")
    with pytest.raises(InvalidInputError, match="Unknown option `no_such_setting`"):
        SCPRGOCP(short_drag, formulation="sampled", no_such_setting=1)


def test_the_direct_engine_checks_its_settings_and_start(short_drag):
    from rgocp.sequential import DirectSCPSolver

    sub = SampledFormulation(short_drag)
    with pytest.raises(InvalidInputError, match="trust_region='inf'"):
        DirectSCPSolver(sub, trust_region="2")
    engine = DirectSCPSolver(sub)
    with pytest.raises(InvalidInputError, match="missing"):
        engine.solve({"u": np.zeros((short_drag.N, 3))})
    with pytest.raises(InvalidInputError, match="initial"):
        engine.solve({"u": np.zeros((2, 3)), "R_delta": 0.0, "lam": sub_lam(short_drag)})


def sub_lam(p):
    V, M = len(p.target_vertices), len(p.directions)
    return np.full((V, M), 1.0 / M)


def test_an_exact_linearisation_stops_within_three_iterations():
    """A callable the SCP cannot see is linear (example 05's damped mass): the start is optimal
    up to the solver's residue, which must not make the ratio test reject on noise."""
    import itertools

    from rgocp.dynamics import Dynamics
    from rgocp.ocp import RGOCP, solve

    def damped(x, u):
        return np.hstack([x[:, 3:], u / 10.0 - 0.02 * x[:, 3:]])

    dynamics = Dynamics(
        damped, 6, 3, vectorized=True, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5]
    )
    centre = np.array([3.0, 1.0, 0.5])
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    problem = RGOCP(
        dynamics=dynamics,
        x0=np.zeros(6),
        N=20,
        dt=2.0,
        u_max=0.2,
        target_vertices=centre + 0.1 * corners,
        nominal_endpoint=centre,
        delta_nom=0.01,
        directions=24,
        v_max=0.5,
    )
    result = solve(problem, method="scp")
    assert result.status == "solved", result.reason
    assert result.iterations <= 3, [h.ratio for h in result.history]


@pytest.mark.parametrize("formulation", ["sampled", "certified"])
def test_ball_controls_take_the_cone_rows(short_drag, formulation):
    p = dataclasses.replace(short_drag, control_set="ball")
    result = SCPRGOCP(p, formulation=formulation).solve()
    assert result.status == "solved", result.reason
    assert result.certified == (formulation == "certified")
    worst = np.max(np.linalg.norm(result.u_nominal, axis=1)) + result.R_delta
    assert worst <= p.u_max * (1 + 1e-7)
    assert np.max(np.abs(result.u_nominal)) + result.R_delta > p.u_max / np.sqrt(3)  # not slack

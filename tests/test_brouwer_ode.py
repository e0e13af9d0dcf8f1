"""The Brouwer certificate of a quadratic-drag answer holds for the ODE, not only its RK4 model.

Independent reference: ``p' = v, v' = u/m - c|v|v`` by solve_ivp (DOP853, rtol 1e-12). The
pinned case (issue 19, stop 37) is an answer whose nominal endpoint sits on ``delta_nom`` on
the RK4 model and lies 5.7e-6 m outside it on the ODE: certified before the flow's distance was
in the rows.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rgocp.scenario as scenarios
from rgocp.dynamics import QuadraticDrag
from rgocp.geometry import TargetSet
from rgocp.ocp import RGOCP, solve
from rgocp.ocp.certificate import ENDPOINT_ALLOWANCE


def ode_states(dyn, x0, u, dt):
    m, c = dyn.mass, dyn.drag_coefficient
    x, out = np.asarray(x0, dtype=float), [np.asarray(x0, dtype=float)]
    for uk in u:

        def f(t, y, uk=uk):
            return np.r_[y[3:], uk / m - c * np.linalg.norm(y[3:]) * y[3:]]

        x = solve_ivp(f, (0.0, dt), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        out.append(x)
    return np.array(out)


def pinned_problem(seed=135, scale=None, delta=None):
    """The red team's draws: seed 135 is c = 0.02, N = 5, dt = 2 s, delta_nom = 0.01 m."""
    rng = np.random.default_rng(seed)
    c = float(rng.choice([0.02, 0.05]))
    N = int(rng.choice([3, 5, 8]))
    dt = float(rng.choice([1.0, 2.0]))
    u_max = float(rng.uniform(0.2, 0.6))
    x0 = np.r_[0, 0, 0, rng.uniform(-0.1, 0.1, 3)]
    base = 0.5 * u_max * np.tanh(rng.standard_normal((1, 3)) + 0.2 * rng.standard_normal((N, 3)))
    dyn = QuadraticDrag(1.0, c)
    X = ode_states(dyn, x0, base, dt)
    v_max = float(np.max(np.abs(X[:, 3:]))) * float(rng.choice([1.001, 1.01, 1.05, 2.0]))
    centre, drawn = X[-1, :3], float(rng.choice([0.002, 0.01, 0.03]))
    points = centre + (drawn if scale is None else scale) * rng.uniform(-1, 1, (6, 3))
    drawn = float(rng.choice([0.0, 0.001, 0.01]))
    return RGOCP(
        dynamics=dyn,
        x0=x0,
        N=N,
        dt=dt,
        u_max=u_max,
        target=TargetSet(points),
        nominal_endpoint=centre,
        delta_nom=drawn if delta is None else delta,
        v_max=v_max,
        containment="exact",
        offsets="constant",
    )


def ode_rows_hold(problem, result):
    """The nominal endpoint and velocity limits of the answer, on the ODE."""
    X = ode_states(problem.dynamics, problem.x0, np.asarray(result.u_nominal), problem.dt)
    end = np.abs(X[-1, :3] - problem.nominal_endpoint).max()
    return end <= problem.delta_nom + ENDPOINT_ALLOWANCE, end


def test_pinned_answer_is_certified_with_the_ode_endpoint_inside():
    """Main certified it with the ODE's endpoint 5.7e-6 m outside delta_nom."""
    p = pinned_problem()
    r = solve(p, method="scp")
    assert r.certified, r.reason
    holds, end = ode_rows_hold(p, r)
    assert holds, end - p.delta_nom


def test_exact_endpoint_is_not_certified_when_the_ode_misses_it():
    """delta_nom = 0: the model's endpoint is exact, the ODE's 4.4e-6 m off (main: certified)."""
    p = pinned_problem(105, scale=1e-4, delta=0.0)
    r = solve(p, method="scp")
    holds, end = ode_rows_hold(p, r)
    assert not holds, end  # the case still probes the gap
    assert not r.certified
    assert "nominal endpoint" in r.reason


@pytest.mark.parametrize("name", ["drag"])
def test_certified_drag_answer_holds_on_the_ode(name):
    _, p = scenarios.build(scenarios.load(name))
    r = solve(p, method="scp")
    assert r.certified
    assert "for the ODE itself" in r.reason
    holds, end = ode_rows_hold(p, r)
    assert holds, end - p.delta_nom


def test_no_endpoint_tolerance_certifies_what_the_ode_misses():
    """The re-check of the delta_nom = 0 answer at tolerances from 0 to twice the ODE's miss
    (the flow's distance in the endpoint row, brouwer.py step 4): certified only where the
    ODE's endpoint is within the tolerance, and certified somewhere (the bound is within 2x of
    the true 4.4e-6 m here). Half the flow's distance certifies a tolerance the ODE misses."""
    import dataclasses

    from rgocp.ocp.assemble import RawAnswer, assemble
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound
    from rgocp.status import Status

    p = pinned_problem(105, scale=1e-4, delta=0.0)
    r = solve(p, method="scp")
    _, miss = ode_rows_hold(p, r)
    raw = RawAnswer(Status.OPTIMAL, "optimal", r.u_nominal, r.R_delta, method="scp")
    verdicts = []
    for delta in np.linspace(0.0, 2.0 * miss, 41):
        q = dataclasses.replace(p, delta_nom=float(delta))
        certified = assemble(raw, BrouwerCertifier(q, known_bound(q))).certified
        assert not certified or miss <= delta + ENDPOINT_ALLOWANCE, (delta, miss)
        verdicts.append(certified)
    assert any(verdicts) and not all(verdicts)

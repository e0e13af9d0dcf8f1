"""rgocp.online: the set-membership update, the bounds it rests on, and the loop's guarantee.

Every bound is checked against dense independent sampling (truths propagated by scipy
``solve_ivp``, not the library's integrator); the guarantee of the loop by the harness's own
simulation of the chaser and its least-norm witness of the true grasp point.
"""

import dataclasses

import numpy as np
import pytest
from reference import ball_rotations
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from rgocp.dynamics import RigidBody
from rgocp.errors import InvalidInputError
from rgocp.geometry import GeodesicBall, TargetSet, so3
from rgocp.online import (
    LinearPlant,
    Measurement,
    MeasurementModel,
    OnlineInterception,
    Sensor,
    check_consistency,
    check_step,
    drift_ball,
    drift_radius,
    final_tolerance,
    measured_tube,
    momentum_ball,
    monte_carlo,
    nominal_motion,
    online_from_scenario,
    reach_point,
    sample_truth,
)
from rgocp.scenario import load, target_body

INERTIA = np.diag([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])


def _propagate(R0: np.ndarray, w0: np.ndarray, T: float) -> np.ndarray:
    """Orientations at T of K bodies (K, 3, 3) with body rates w0 (K, 3), by solve_ivp."""
    J_inv = np.linalg.inv(INERTIA)
    K = len(R0)

    def rhs(_, y):
        R, w = y[: 9 * K].reshape(K, 3, 3), y[9 * K :].reshape(K, 3)
        dw = -np.cross(w, w @ INERTIA.T) @ J_inv.T
        return np.concatenate([(R @ so3.hat(w)).ravel(), dw.ravel()])

    sol = solve_ivp(
        rhs, (0, T), np.concatenate([R0.ravel(), w0.ravel()]), "DOP853", rtol=1e-11, atol=1e-12
    )
    return sol.y[: 9 * K, -1].reshape(K, 3, 3)


def _rate_samples(rng, center, radius, count):
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = radius * rng.random(count) ** (1 / 3)
    r[: count // 3] = radius
    return center + d * r[:, None]


@pytest.fixture(scope="module")
def paper():
    scenario = load("paper")
    body, ball = target_body(scenario)
    return scenario, online_from_scenario(scenario), body, ball


@pytest.mark.parametrize("frame", ["world", "body"])
def test_momentum_ball_holds_every_momentum_of_the_set(frame):
    rng = np.random.default_rng(3)
    body = RigidBody(INERTIA, [0.01, 0.0698, -0.02], omega_frame=frame, omega_radius=0.004)
    center = so3.exp([0.3, -0.2, 0.5])
    ball = GeodesicBall(center, 0.1)
    bound = momentum_ball(body, ball, body.omega, body.omega_radius)
    R = ball_rotations(rng, center, 0.1, 4000)
    w = _rate_samples(rng, body.omega, 0.004, 4000)
    w_body = np.einsum("kji,kj->ki", R, w) if frame == "world" else w
    L = np.einsum("kij,jl,kl->ki", R, INERTIA, w_body)
    distance = np.linalg.norm(L - bound.center, axis=1)
    assert distance.max() <= bound.radius
    # Not vacuous: the samples come within a factor 3 of the bound.
    assert distance.max() > bound.radius / 3


@pytest.mark.parametrize("enclosure", ["lifted", "prism"])
def test_measured_tube_encloses_every_truth_consistent_with_the_measurement(enclosure):
    rng = np.random.default_rng(5)
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    truth_R = so3.exp([0.05, 0.4, -0.03])
    truth_w = np.array([0.002, 0.071, -0.001])
    model = MeasurementModel(0.02, 0.0005)
    measurement = Measurement(3.0, truth_R @ so3.exp([0.0, 0.0, 0.0199]), truth_w + 4e-4)
    T = 8.0
    tube = measured_tube(
        body, measurement, model, [0.0, T], GRASP, center=[5.5, 0, 0], enclosure=enclosure
    )
    target = tube.target_set(-1)
    R0 = ball_rotations(rng, measurement.orientation, model.eps_R, 600)
    w0 = _rate_samples(rng, measurement.omega, model.eps_omega, 600)
    w0_body = np.einsum("kji,kj->ki", R0, w0)
    points = np.array([5.5, 0, 0]) + _propagate(R0, w0_body, T) @ GRASP
    assert np.all(target.contains(points, 1e-12))


def test_the_drift_ball_holds_every_motion_of_the_measured_set():
    rng = np.random.default_rng(6)
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    model = MeasurementModel(0.02, 0.0005)
    measurement = Measurement(3.0, so3.exp([0.05, 0.4, -0.03]), [0.002, 0.071, -0.001])
    times = [0.0, 1.0, 6.0]
    nominal = nominal_motion(body, measurement.orientation, measurement.omega, times)
    speed = float(np.linalg.norm(measurement.omega))
    radii = drift_radius(body, model.eps_R, speed, model.eps_omega, times)
    R0 = ball_rotations(rng, measurement.orientation, model.eps_R, 600)
    w0 = _rate_samples(rng, measurement.omega, model.eps_omega, 600)
    w0_body = np.einsum("kji,kj->ki", R0, w0)
    for t, centre, radius in zip(times[1:], nominal[1:], radii[1:], strict=True):
        assert np.all(so3.distance(centre, _propagate(R0, w0_body, t)) <= radius)
    # The prior's first-measurement ball of the loop is one such ball (no rate radius).
    assert drift_ball(nominal[1], radii[1]).radius == radii[1]
    assert drift_ball(nominal[1], 2.0) is None


def test_the_update_s_estimate_and_next_prior_follow_the_measured_motion(paper):
    """The estimate (read off the tube's nominal sample) is the measured ball's centre moved
    to T_f at the measured rate, by solve_ivp; the prior ball of the next cycle (from the tube's
    own integration, at the next cycle's time) holds every motion of the measured set."""
    _, online, body, _ = paper
    assert np.allclose(body.inertia, INERTIA) and body.omega_frame == "world"
    p0 = online.problem
    t, T = 1.0, p0.N * p0.dt
    R_m = online.initial.center @ so3.exp([0.03, -0.05, 0.02])
    w_m = body.omega  # world frame; the scenario's eps_omega is 0
    consistency, info = online._update_target(
        Measurement(t, R_m, w_m), online.prior_info, [online.momentum]
    )
    assert consistency.consistent
    R_T = _propagate(R_m[None], (R_m.T @ w_m)[None], T - t)[0]
    assert np.linalg.norm(info.estimate - (online.center[-1] + R_T @ online.grasp_point)) < 1e-9
    rng = np.random.default_rng(3)
    starts = ball_rotations(rng, R_m, online.model.eps_R, 60)
    ball = online._prior_ball(info, t + online.period)
    rates = np.einsum("kji,j->ki", starts, w_m)
    next_cycle = _propagate(starts, rates, online.period)
    assert np.max(so3.distance(ball.center, next_cycle)) <= ball.radius
    # At T_f they lie within the radius the step reports of the estimate's orientation.
    assert np.max(so3.distance(R_T, _propagate(starts, rates, T - t))) <= info.radius


def test_consistency_accepts_the_truth_and_reports_violations():
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    model = MeasurementModel(0.02)
    prior = GeodesicBall(np.eye(3), 0.1)
    momenta = [momentum_ball(body, GeodesicBall(np.eye(3), 0.17), body.omega, 0.0)]
    edge = so3.exp([0.0, 0.0, 0.1])  # a truth on the prior ball's boundary
    rate = edge @ np.linalg.solve(INERTIA, edge.T @ momenta[0].center)  # its world rate
    ok, own = check_consistency(
        Measurement(1.0, edge @ so3.exp([0.0, 0.0, 0.0199]), rate), model, prior, momenta, body
    )
    assert ok.consistent and own.meets(momenta[0])
    far = Measurement(1.0, so3.exp([0.0, 0.0, 0.1 + 0.02 + 1e-3]), rate)
    bad, _ = check_consistency(far, model, prior, momenta, body)
    assert not bad.consistent and "orientation" in bad.reason
    fast = Measurement(1.0, edge, 2.0 * rate)
    bad, _ = check_consistency(fast, model, prior, momenta, body)
    assert not bad.consistent and "angular momentum" in bad.reason


def test_final_tolerance_bounds_the_grasp_distance_of_every_pair():
    rng = np.random.default_rng(7)
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    model = MeasurementModel(0.02, 0.001)
    h, count = 6.0, 300
    base = ball_rotations(rng, np.eye(3), 0.5, count)
    rates = _rate_samples(rng, body.omega, 0.0, count)
    # Estimate and truth at the corners of the bounds.
    d = rng.normal(size=(count, 3))
    d *= model.eps_R / np.linalg.norm(d, axis=1, keepdims=True)
    shift = rng.normal(size=(count, 3))
    shift *= model.eps_omega / np.linalg.norm(shift, axis=1, keepdims=True)
    truth = base @ so3.exp(d)
    w_est = np.einsum("kji,kj->ki", base, rates)
    w_true = np.einsum("kji,kj->ki", truth, rates + shift)
    gap = np.linalg.norm(
        (_propagate(base, w_est, h) - _propagate(truth, w_true, h)) @ GRASP, axis=1
    )
    omega_norm = float(np.linalg.norm(rates, axis=1).max())
    assert gap.max() <= final_tolerance(body, model, h, omega_norm, GRASP)


@pytest.mark.parametrize("shape", [(3, 3), (3, 4)])
def test_reach_point_is_the_nearest_point_of_the_ellipsoid(shape):
    rng = np.random.default_rng(11)
    for trial in range(20):
        G = rng.normal(size=shape)
        R = 0.3
        e = rng.normal(size=3) * (0.1 if trial % 2 else 3.0)
        s = reach_point(G, R, e)
        assert np.linalg.norm(s) <= 1.0 + 1e-12
        reference = minimize(
            lambda v, G=G, e=e, R=R: np.sum((R * G @ v - e) ** 2),
            np.zeros(shape[1]),
            constraints=[{"type": "ineq", "fun": lambda v: 1.0 - v @ v}],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        v = reference.x / max(1.0, float(np.linalg.norm(reference.x)))  # feasible reference
        assert np.sum((R * G @ s - e) ** 2) <= np.sum((R * G @ v - e) ** 2) * (1 + 1e-9)
        if np.linalg.norm(np.linalg.pinv(G) @ e / R) <= 1:
            assert np.allclose(R * G @ s, e, atol=1e-12)


def test_every_step_keeps_the_guarantee_and_the_miss_its_tolerance(paper):
    scenario, _, body, ball = paper
    # Aiming at the estimate the loop re-plans to the end of the horizon (a miss budget makes
    # it go final earlier), where seed 1 used to fall back.
    online = online_from_scenario(dict(scenario, online=dict(scenario["online"], miss_budget=0.0)))
    reports = monte_carlo(online, body, ball, 4, seed=1, corner_fraction=0.5)
    modes = {step.mode for r in reports for step in r.run.steps}
    assert "replan" in modes
    # Seed 1 used to fall back late on v_max; the plan in force's set is now always feasible.
    assert "kept_final" not in modes
    for r in reports:
        assert r.run.model_violation is None
        assert len(r.run.steps) >= 20
        assert all(r.guaranteed), r.witness_norms
        assert all(r.in_set)
        assert r.run.steps[r.run.final_step].mode in ("final", "final_prior_set")
        assert r.miss_m <= r.run.tolerance_m <= online.problem.delta_nom
        # The controls applied stay in the admissible box.
        assert np.abs(r.run.controls).max() <= online.problem.u_max
    assert {r.noise for r in reports} == {"corner", "uniform"}


def test_guarantee_with_the_chaser_integrated_by_solve_ivp(paper):
    scenario, _, body, ball = paper
    scenario = dict(scenario, online=dict(scenario["online"], period=5.0))
    online5 = online_from_scenario(scenario, cheaper_final=False)  # every cycle checked
    (report,) = monte_carlo(online5, body, ball, 1, seed=4, method="solve_ivp")
    assert len(report.run.steps) == 5
    assert all(report.guaranteed) and all(report.in_set)
    assert report.miss_m <= report.run.tolerance_m


def test_stopping_when_it_costs_no_more_keeps_the_guarantee(paper):
    """Step 3 (a'): a committing re-plan made final spends, from its step on, exactly its
    controls with the offset (F), which is within its nominal alone (C); the harness's
    independent check holds at every step and the miss is within its tolerance."""
    _, online, body, ball = paper
    reports = monte_carlo(online, body, ball, 4, seed=3, corner_fraction=0.5)
    stopped = 0
    for r in reports:
        assert all(r.guaranteed) and r.miss_m <= r.run.tolerance_m <= online.problem.delta_nom
        final = r.run.steps[r.run.final_step]
        if "offset towards the estimate" not in final.why:
            continue
        stopped += 1
        plan, k = final.plan, final.k
        assert final.mode == "final" and plan.offset_start == online.P
        # A final re-plan after it spends less still (step 3 (e)), so from k on within C too.
        spent = float(np.sum(r.run.controls[k:] ** 2))
        nominal = float(np.sum(plan.u**2))
        assert spent <= nominal + 1e-12
        # The controls applied are the plan's, its offset from the next measurement on, up to
        # the first final re-plan.
        end = next((s.k for s in r.run.steps[r.run.final_step + 1 :]), online.problem.N)
        applied = r.run.controls[k:end] - plan.u[: end - k]
        assert np.allclose(applied[: online.P], 0.0)
        if len(applied) > online.P:
            assert np.allclose(applied[online.P :], applied[online.P], atol=1e-15)
            assert np.linalg.norm(applied[online.P]) <= plan.R * (1 + 1e-12)
    assert stopped >= 2
    # Without the rule the loop commits while it can: a later final, never this one.
    late = online_from_scenario(paper[0], cheaper_final=False)
    (kept,) = monte_carlo(late, body, ball, 1, seed=3, corner_fraction=0.5)
    assert all(kept.guaranteed)
    assert kept.run.steps[kept.run.final_step].k > reports[0].run.steps[reports[0].run.final_step].k
    assert "offset towards the estimate" not in kept.run.steps[kept.run.final_step].why


def test_the_guarantee_check_can_fail(paper):
    _, online, body, ball = paper
    (report,) = monte_carlo(online, body, ball, 1, seed=2)
    step = report.run.steps[3]
    checker = LinearPlant(online.problem.dynamics, online.problem.dt, online.problem.x0)
    far = report.truth.grasp(online.problem.N) + np.array([0.0, 0.5, 0.0])
    ok, norm = check_step(online, report.run, step, checker, far)
    assert not ok and norm > 1
    assert not step.target.contains(far[None])[0]


class _Liar:
    """A sensor whose orientation error is ten times its declared bound, alternating in sign."""

    def __init__(self, sensor, eps):
        self.sensor, self.eps, self.calls = sensor, eps, 0

    def __call__(self, t):
        m = self.sensor(t)
        self.calls += 1
        sign = 1.0 if self.calls % 2 else -1.0
        R = m.orientation @ so3.exp([0.0, 0.0, sign * 10 * self.eps])
        return Measurement(t, R, m.omega)


def test_a_measurement_beyond_its_bound_is_reported_not_absorbed(paper):
    _, online, body, ball = paper
    p = online.problem
    rng = np.random.default_rng(9)
    truth = sample_truth(body, ball, p.times, GRASP, online.center, 0.0, rng)
    sensor = _Liar(Sensor(truth, online.model, body, p.dt, rng, "uniform"), online.model.eps_R)
    run = online.run(sensor, LinearPlant(p.dynamics, p.dt, p.x0))
    assert run.model_violation is not None and "model violation" in run.model_violation
    assert run.steps[-1].mode == "model_violation"
    assert run.tolerance_m == float("inf")
    assert sensor.calls == len(run.steps)  # no measurement after the violation is used


def test_bad_input_is_named(paper):
    scenario, online, body, ball = paper
    args = (online.problem, body, ball)
    where = {"grasp_point": GRASP, "center": [5.5, 0.0, 0.0]}
    with pytest.raises(InvalidInputError, match="multiple of dt"):
        OnlineInterception(*args, 1.5, online.model, **where)
    with pytest.raises(InvalidInputError, match="divide the horizon"):
        OnlineInterception(*args, 4.0, online.model, **where)
    with pytest.raises(InvalidInputError, match="initial orientation uncertainty"):
        OnlineInterception(*args, 1.0, MeasurementModel(0.2), **where)
    with pytest.raises(InvalidInputError, match="enclosure"):
        OnlineInterception(*args, 1.0, online.model, enclosure="box", **where)
    with pytest.raises(InvalidInputError, match="eps_R"):
        MeasurementModel(-0.1)
    bad = dict(scenario, online=dict(scenario["online"], period=7.0))
    with pytest.raises(InvalidInputError, match=r"`online\.period`"):
        online_from_scenario(bad)
    with pytest.raises(InvalidInputError, match=r"online\.solver"):
        load({"online": {"solver": "gurobi"}})
    with pytest.raises(InvalidInputError, match=r"did you mean `online\.period`"):
        load({"online": {"periode": 1.0}})
    with pytest.raises(InvalidInputError, match="center"):
        OnlineInterception(*args, 1.0, online.model, grasp_point=GRASP, center=np.zeros((5, 3)))


def test_the_tail_of_a_plan_is_checked_exactly(paper):
    _, online, body, ball = paper
    (report,) = monte_carlo(online, body, ball, 1, seed=2)
    step = report.run.steps[5]  # a re-plan at t = 6 s with the offset from t = 7 s
    assert step.mode == "replan"
    plan, k = step.plan, step.k + online.P  # the next measurement
    x = online._state_at(plan, k)
    final, _, _ = online.endpoint_map(plan, k, x)
    small = TargetSet(final + 0.002 * np.eye(3), 0.001)
    far = TargetSet(final + np.array([[0.3, 0.0, 0.0]]), 0.0)
    assert online.tail_reaches(plan, k, x, small)
    assert not online.tail_reaches(plan, k, x, far)
    # Independently: the tail reaches every vertex of `small`, simulated from that state.
    checker = LinearPlant(online.problem.dynamics, online.problem.dt, online.problem.x0)
    probe = dataclasses.replace(step, k=k, reference=x, pad=0.0)
    for vertex in small.vertices:
        direction = (vertex - final) / np.linalg.norm(vertex - final)
        ok, _ = check_step(online, report.run, probe, checker, vertex + small.pad * direction)
        assert ok


def test_a_program_that_cannot_be_posed_claims_no_infeasibility(paper):
    # Committing every remaining step leaves no step to carry the offset (offset_start = N):
    # the program is refused as input, which proves nothing of the RG-OCP's feasibility.
    _, online, _, _ = paper
    p = online.problem
    result, _, _ = online._solve(p.N, p.N, p.x0, p.target, p.nominal_endpoint)
    assert result.status == "solver_error"
    assert not result.certified
    assert "offset_start" in result.reason and "no claim" in result.reason

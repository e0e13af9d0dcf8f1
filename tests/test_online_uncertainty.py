"""rgocp.online under chaser uncertainty: the bounds against independent simulation, and the loop.

The supports of :mod:`rgocp.online.uncertainty` are checked against the disturbance and the
state error that attain them (bang-bang along the worst direction, integrated by scipy
``solve_ivp``), and against random ones; the loop by the harness's disturbed chaser. One test
shows the check can fail: without the tightening, the adversary breaks ``v_max``.
"""

import copy

import numpy as np
import pytest
from reference import attained_support
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from rgocp.dynamics import HCW, DoubleIntegrator, step_responses
from rgocp.errors import InvalidInputError
from rgocp.online import ChaserBounds, ChaserUncertainty, monte_carlo, online_from_scenario
from rgocp.online.simulate import FLOOR_ROUNDING
from rgocp.scenario import load, target_body

UNCERTAINTY = ChaserUncertainty(w_max=1e-4, eps_position=1e-3, eps_velocity=1e-4)
PAPER_BOUNDS = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}


def _unit(v):
    norm = np.linalg.norm(v)
    return v / norm if norm > 0 else v


@pytest.mark.parametrize("dynamics", [DoubleIntegrator(32.0), HCW(0.02, 32.0)], ids=["di", "hcw"])
def test_supports_are_attained_and_bound_every_disturbance(dynamics):
    N, dt = 10, 1.0
    bounds = ChaserBounds(
        dynamics.A, dynamics.position_indices, dynamics.velocity_indices, dt, N, UNCERTAINTY
    )
    rng = np.random.default_rng(0)
    Q = bounds.Q
    for c in (0, 4):
        for i in (Q, 3 * Q + 5, N * Q):  # a sample, a point between samples, the end
            tau = i * bounds.q
            bound = bounds.g[i, c] + bounds.D[i, c]
            worst = attained_support(dynamics, c, tau, UNCERTAINTY)
            assert worst <= bound * (1 + 1e-9)
            assert worst >= bound * (1 - 1e-2)  # attained: the bound is the support
            # Random errors and disturbances (piecewise constant) stay below it.
            A, vel = dynamics.A, dynamics.velocity_indices
            for _ in range(1):
                x = np.zeros(A.shape[0])
                x[dynamics.position_indices] = 1e-3 * _unit(rng.normal(size=3)) * rng.random()
                x[vel] = 1e-4 * _unit(rng.normal(size=3)) * rng.random()
                ws = [1e-4 * _unit(rng.normal(size=3)) for _ in range(4)]
                for j, w in enumerate(ws):
                    piece = (tau / 4) * np.array([j, j + 1])
                    sol = solve_ivp(
                        lambda _s, y, w=w, A=A: A @ y + np.concatenate([np.zeros(3), w]),
                        piece, x, method="DOP853", rtol=1e-10, atol=1e-14,
                    )  # fmt: skip
                    x = sol.y[:, -1]
                assert abs(x[c]) <= bound
    # The sup of g over the horizon bounds g between the grid points too.
    dense = np.linspace(0.0, N * dt, 397)
    for c in (0, 4):
        g = [
            UNCERTAINTY.eps_position * np.linalg.norm(expm(dynamics.A * t)[c, :3])
            + UNCERTAINTY.eps_velocity * np.linalg.norm(expm(dynamics.A * t)[c, 3:])
            for t in dense
        ]
        assert max(g) <= bounds.ghat(N)[c] * (1 + 1e-12)


def test_the_double_integrators_velocity_bounds_are_exact():
    bounds = ChaserBounds(np.block([[np.zeros((3, 3)), np.eye(3)], [np.zeros((3, 6))]]),
                          range(3), range(3, 6), 1.0, 30, UNCERTAINTY)  # fmt: skip
    # g_v = eps_v and D_v(tau) = w_max tau exactly; the window's bound covers one sub-grid
    # piece more than the period: U^c(n) = 3 eps_v + w_max (n dt + q).
    assert np.allclose(bounds.tightening(30, 1)[3:], 3e-4 + 1e-4 * (30 + 1 / 16), rtol=1e-12)
    assert np.allclose(bounds.tightening(30, 0)[3:], 1e-4 + 30e-4, rtol=1e-12)
    # rho_0(h) = eps_p + h eps_v, W(h) >= w_max h^2 / 2 (within q h / 2 of it).
    assert bounds.tolerance(4) == pytest.approx(1e-3 + 4e-4 + 1e-4 * 8, rel=1e-2)


@pytest.mark.parametrize("dynamics", [DoubleIntegrator(32.0), HCW(0.02, 32.0)], ids=["di", "hcw"])
def test_the_commit_tightening_leaves_room_for_the_next_measurement(dynamics):
    N, P, dt, per = 12, 2, 1.0, 200
    A = dynamics.A
    b = ChaserBounds(A, range(3), range(3, 6), dt, N, UNCERTAINTY)
    u = UNCERTAINTY
    # Phi on a grid of its own (step dt / 200), for the independent supports.
    step = expm(A * dt / per)
    flows = [np.eye(6)]
    for _ in range(N * per):
        flows.append(flows[-1] @ step)
    flows = np.array(flows)
    g = u.eps_position * np.linalg.norm(flows[:, :, :3], axis=2) + u.eps_velocity * np.linalg.norm(
        flows[:, :, 3:], axis=2
    )
    f = np.linalg.norm(flows[:, :, 3:], axis=2)  # |E^T Phi(r)^T e_c|
    room = b.tightening(N, P) - b.tightening(N - P, 0)
    for i in range(0, (N - P) * per + 1, 37):  # tau' = i dt / per after the next measurement
        # The largest move of the tail: the errors e, e' and the disturbance over the period,
        # each at its support (trapezoid, with a margin far above its error).
        window = f[i : i + P * per + 1]
        disturbance = u.w_max * np.trapezoid(window, dx=dt / per, axis=0) * (1 + 1e-3)
        move = g[i + P * per] + g[i] + disturbance
        assert np.all(move <= room + 1e-12)


def test_the_pad_covers_the_move_of_the_reach():
    dyn = DoubleIntegrator(32.0)
    n, P, dt = 20, 1, 1.0
    b = ChaserBounds(dyn.A, range(3), range(3, 6), dt, n, UNCERTAINTY)
    rng = np.random.default_rng(4)
    Phi = lambda t: expm(dyn.A * t)  # noqa: E731
    worst = 0.0
    for _ in range(200):
        e = np.concatenate([1e-3 * _unit(rng.normal(size=3)), 1e-4 * _unit(rng.normal(size=3))])
        e2 = np.concatenate([1e-3 * _unit(rng.normal(size=3)), 1e-4 * _unit(rng.normal(size=3))])
        w = 1e-4 * _unit(rng.normal(size=3))  # constant: the attaining one for the DI
        drift = np.concatenate([0.5 * w * (P * dt) ** 2, w * P * dt])
        shift = Phi((n - P) * dt) @ (Phi(P * dt) @ e + drift - e2)
        worst = max(worst, float(np.linalg.norm(shift[:3])))
    assert worst <= b.pad(n, P)
    assert worst >= 0.8 * b.pad(n, P)  # not vacuous: aligned draws come close


def test_bad_bounds_are_named():
    with pytest.raises(InvalidInputError, match="w_max"):
        ChaserUncertainty(w_max=-1.0)
    for key, value, message in [
        ("w_max", -1e-3, r"`online\.w_max` to be a finite number >= 0 \(m/s\^2\), got -0\.001"),
        ("chaser_eps_position", "x", r"`online\.chaser_eps_position`"),
        ("drop_fraction", 0.7, r"drop_fraction` \+ `online\.late_fraction` <= 1"),
        ("delay", 2.0, r"`online\.delay` shorter than `online\.period`"),
        ("chaser_drop_fraction", 0.7, r"chaser_drop_fraction` \+ `online\.chaser_late_fraction"),
        ("chaser_late_fraction", -0.1, r"`online\.chaser_late_fraction` to be a finite number"),
    ]:
        online = {key: value}
        if key.endswith("drop_fraction"):
            online[key.replace("drop", "late")] = 0.5
        with pytest.raises(InvalidInputError, match=message):
            load({"online": online})


@pytest.fixture(scope="module")
def disturbed():
    scenario = load({"online": PAPER_BOUNDS})
    body, ball = target_body(scenario)
    return scenario, online_from_scenario(scenario), body, ball


def test_the_loop_keeps_the_guarantee_under_disturbance_and_lost_measurements(disturbed):
    _, online, body, ball = disturbed
    reports = monte_carlo(online, body, ball, 3, seed=3, drop=0.2, late=0.2, delay=0.5)
    sources = {step.source.split(" ")[0] for r in reports for step in r.run.steps}
    assert {"measured", "late", "dropped:"} <= sources
    assert [r.disturbance for r in reports] == ["corner", "random", "adversarial"]
    for r in reports:
        assert r.run.model_violation is None
        assert all(r.guaranteed) and all(r.in_set)
        assert all(step.mode != "kept_final" for step in r.run.steps)
        assert r.speed_excess <= 0.0
        assert r.miss_m <= r.run.tolerance_m <= online.problem.delta_nom
        step = r.run.steps[0]
        assert step.bounds["w_max"] == 1e-4 and step.bounds["pad_m"] > 0
        assert step.bounds["v_max_used"] < online.problem.v_max


def _worst_speed(online, uncertainty: ChaserUncertainty):
    """The initial plan's largest velocity under the adversary of its worst velocity row.

    Per-step offsets along ``H[k, j]^T e_c`` (the control set's worst), the initial error and
    the disturbance along ``e_c`` (their supports' attaining choices for the double
    integrator), integrated by ``solve_ivp``.
    """
    p, plan = online.problem, online.initial_plan
    Ad, Bd = p.dynamics.discretize(p.dt)
    N = p.N
    H = step_responses(np.broadcast_to(Ad, (N, 6, 6)), np.broadcast_to(Bd, (N, 6, 3)))
    H[:, : plan.offset_start] = 0.0
    x = [p.x0]
    for uk in plan.u:
        x.append(Ad @ x[-1] + Bd @ uk)
    spread = np.linalg.norm(H, axis=3).sum(axis=1)  # (N+1, n)
    worst = np.abs(np.array(x)) + plan.R * spread
    k, c = np.unravel_index(np.argmax(worst[:, 3:]), worst[:, 3:].shape)
    c += 3
    sign = np.sign(np.array(x)[k, c])
    s = np.array([sign * _unit(H[k, j].T @ np.eye(6)[c]) for j in range(N)])
    u = plan.u + plan.R * s
    state = p.x0.copy()
    state[c] += sign * uncertainty.eps_velocity
    w = np.zeros(3)
    w[c - 3] = sign * uncertainty.w_max
    A, B = p.dynamics.A, p.dynamics.B
    for j in range(k):
        sol = solve_ivp(
            lambda _t, y, j=j: A @ y + B @ u[j] + np.concatenate([np.zeros(3), w]),
            (0.0, p.dt), state, method="DOP853", rtol=1e-12, atol=1e-14,
        )  # fmt: skip
        state = sol.y[:, -1]
    return abs(state[c])


def test_without_the_tightening_an_adversary_breaks_v_max(disturbed):
    scenario, online, _, _ = disturbed
    plain = copy.deepcopy(scenario)
    plain["online"].update(w_max=0.0, chaser_eps_position=0.0, chaser_eps_velocity=0.0)
    untightened = online_from_scenario(plain)
    v_max = online.problem.v_max
    assert _worst_speed(untightened, UNCERTAINTY) > v_max  # the check can fail
    assert _worst_speed(online, UNCERTAINTY) <= v_max


class _Replay:
    """A sensor that, at the listed cycles, hands back an older measurement (stale)."""

    def __init__(self, sensor, stale_at):
        self.sensor, self.stale_at, self.seen = sensor, stale_at, []

    def __call__(self, t):
        if round(t) in self.stale_at and self.seen:
            return self.seen[0]
        m = self.sensor(t)
        if m is not None:
            self.seen.append(m)
        return m


def test_a_stale_measurement_is_not_used_and_a_late_one_from_its_own_time(disturbed):
    from rgocp.online import DisturbedPlant, Sensor, sample_truth

    _, online, body, ball = disturbed
    p = online.problem
    rng = np.random.default_rng(8)
    truth = sample_truth(body, ball, p.times, online.grasp_point, online.center, 0.0, rng)
    base = Sensor(truth, online.model, body, p.dt, rng, "uniform", late=0.5, delay=0.5)
    sensor = _Replay(base, stale_at={4, 9})
    plant = DisturbedPlant(p.dynamics, p.dt, p.x0, online.uncertainty, rng, "adversarial")
    run = online.run(sensor, plant)
    by_time = {round(step.t): step for step in run.steps}
    assert by_time[4].source.startswith("stale") and by_time[9].source.startswith("stale")
    late = [step for step in run.steps if step.source.startswith("late by 0.5 s")]
    assert late
    # A late measurement's tube runs from its own time: its set still holds the truth.
    y = truth.grasp(p.N)
    assert all(step.target.contains(y[None], 1e-12)[0] for step in run.steps)
    assert np.linalg.norm(plant.state[online.pos] - y) <= run.tolerance_m
    assert plant.speed_excess(p.v_max) <= 0


def test_going_final_within_a_miss_bound(disturbed):
    scenario, _, body, ball = disturbed
    early = copy.deepcopy(scenario)
    early["online"]["final_within"] = 0.045
    early["online"]["miss_budget"] = 0.0  # the bound of the information, not a budget's
    online = online_from_scenario(early)
    (report,) = monte_carlo(online, body, ball, 1, seed=5)
    final = report.run.steps[report.run.final_step]
    assert final.mode == "final" and "final_within" in final.why
    assert final.k < online.problem.N - 3  # earlier than the commits' own end
    assert report.miss_m <= report.run.tolerance_m <= 0.045
    assert all(report.guaranteed) and report.speed_excess <= 0


def test_the_guarantee_with_the_disturbed_chaser_integrated_by_solve_ivp(disturbed):
    scenario, _, body, ball = disturbed
    slow = copy.deepcopy(scenario)
    slow["online"]["period"] = 5.0
    online = online_from_scenario(slow, cheaper_final=False)  # every cycle checked
    (report,) = monte_carlo(
        online, body, ball, 1, seed=6, method="solve_ivp", disturbances=("adversarial",)
    )
    assert report.disturbance == "adversarial" and len(report.run.steps) == 5
    assert all(report.guaranteed) and all(report.in_set)
    assert report.speed_excess <= 0.0
    assert report.miss_m <= report.run.tolerance_m


def _velocity_limit(online, n, p):
    """The upper velocity limit per component as the program's rows impose it, m/s (3,):
    the ``v_max`` row (scaled by ``1 - tau``) or the state row (margin ``tau max(1, |b|)``),
    whichever is tighter."""
    from rgocp.ocp.containment import CERTIFICATE_MARGIN as tau

    limits = online.limits_for(n, p)
    vel = np.asarray(online.problem.dynamics.velocity_indices)
    limit = np.full(3, (1.0 - tau) * limits["v_max"])
    upper = limits.get("state_upper")
    if upper is not None:
        b = upper[vel]
        limit = np.minimum(limit, b - tau * np.maximum(1.0, np.abs(b)))
    return limit


def test_hcw_velocity_rows_leave_each_component_the_room_of_its_move():
    """HCW at n = 0.05 rad/s, dt = 1 s, P = 1 (the red team's case): the committing program's
    velocity rows, moved by the largest move of the tail at the next measurement (independent
    supports on a fine grid of its own), stay within the next final program's rows, component
    by component; one scalar v_max tightened by the largest component's bound does not."""
    scenario = copy.deepcopy(load("paper"))
    scenario["chaser"].update(model="hcw", mean_motion=0.05)
    scenario["online"].update(PAPER_BOUNDS)
    online = online_from_scenario(scenario)
    A, u, dt, P, per = online.problem.dynamics.A, UNCERTAINTY, 1.0, online.P, 100
    assert P == 1 and online.problem.dt == dt
    step = expm(A * dt / per)
    flows = [np.eye(6)]
    for _ in range(online.problem.N * per):
        flows.append(flows[-1] @ step)
    flows = np.array(flows)[:, 3:]  # velocity rows of Phi
    g = u.eps_position * np.linalg.norm(flows[:, :, :3], axis=2) + u.eps_velocity * np.linalg.norm(
        flows[:, :, 3:], axis=2
    )
    f = np.linalg.norm(flows[:, :, 3:], axis=2)
    b = online.bounds
    short = 0.0
    for n in (30, 20, 10, 4):
        move = np.zeros(3)
        for i in range(0, (n - P) * per + 1, 7):  # tau' after the next measurement
            window = f[i : i + P * per + 1]
            disturbance = u.w_max * np.trapezoid(window, dx=dt / per, axis=0) * (1 + 1e-3)
            move = np.maximum(move, g[i + P * per] + g[i] + disturbance)
        room = _velocity_limit(online, n - P, 0) - _velocity_limit(online, n, P)
        assert np.all(move <= room + 1e-12), (n, move - room)
        vel = [3, 4, 5]
        scalar_room = b.tightening(n, P)[vel].max() - b.tightening(n - P, 0)[vel].max()
        short = min(short, float((scalar_room - move).min()))
    assert short < -1e-5  # the scalar row leaves a component short of its move


def test_the_bounds_sit_on_their_floors_and_a_third_less_is_caught(disturbed, monkeypatch):
    """Every plan's tightenings and pad against the supports they must cover
    (:mod:`rgocp.online.chaser_floor`, computed without the loop's bounds): never below, and
    within 2 % of them on the double integrator; the loop run with its pad and tightenings at
    0.7 of themselves is caught, which the simulated runs alone need not see."""
    scenario, online, body, ball = disturbed
    (report,) = monte_carlo(online, body, ball, 1, seed=8, late=0.3, delay=0.5)
    assert 0.98 <= report.floor_ratio <= 1 + FLOOR_ROUNDING
    for name in ("pad", "tightening"):
        sound = getattr(ChaserBounds, name)
        monkeypatch.setattr(
            ChaserBounds, name, lambda self, *a, sound=sound, **k: 0.7 * sound(self, *a, **k)
        )
    short = online_from_scenario(scenario)
    (report,) = monte_carlo(short, body, ball, 1, seed=8, late=0.3, delay=0.5)
    assert report.floor_ratio > 1.3


@pytest.mark.parametrize("dynamics", [DoubleIntegrator(32.0), HCW(0.06, 32.0)], ids=["di", "hcw"])
def test_the_bounds_are_at_least_their_floors_at_every_age(dynamics):
    """ChaserBounds' pads and tightenings (final and committing) against the floors of
    :mod:`rgocp.online.chaser_floor` for fresh, late and lost information: never below; the
    final tightening and the pad within 2.5 % of them (tight enough that 0.98 of either fails)."""
    from rgocp.online.chaser_floor import ChaserFloors

    u, dt, N = UNCERTAINTY, 1.0, 30
    args = (dynamics.A, dynamics.position_indices, dynamics.velocity_indices, dt)
    bounds = ChaserBounds(*args, N + 5, u)
    floors = ChaserFloors(*args, u.eps_position, u.eps_velocity, u.w_max)
    for n, P, age in [(30, 1, 0.0), (17, 1, 0.5), (10, 2, 1.0), (6, 1, 3.0), (3, 1, 0.0)]:
        pad, floor = bounds.pad(n, P, (age, age)), floors.pad(n, P, age)
        assert floor <= pad * (1 + FLOOR_ROUNDING) and floor >= 0.98 * pad, (n, P, age)
        final, low = bounds.tightening(n, 0, (age, age)), floors.tightening(n, age)
        assert np.all(low <= final * (1 + FLOOR_ROUNDING)) and np.all(low >= final / 1.025)
        assert np.all(low <= bounds.tightening(n, P, (age, age)) * (1 + FLOOR_ROUNDING))

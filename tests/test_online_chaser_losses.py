"""Lost and late chaser measurements: the aged bounds against independent supports, the loop.

The bounds of :mod:`rgocp.online.uncertainty` step 7 are checked against the state error and the
disturbance that attain the supports (integrated by scipy ``solve_ivp``) and against supports on
a fine grid of their own; the loop by the harness's disturbed chaser, whose measurements are lost
and late, with every committing plan's promise checked one cycle on from the state the next cycle
predicts.
"""

import copy

import numpy as np
import pytest
from reference import attained_support
from scipy.linalg import expm

from rgocp.dynamics import HCW, DoubleIntegrator
from rgocp.errors import InvalidInputError
from rgocp.online import (
    ChaserBounds,
    ChaserUncertainty,
    DisturbedPlant,
    Sensor,
    StateMeasurement,
    monte_carlo,
    online_from_scenario,
    sample_truth,
)
from rgocp.scenario import load, target_body

UNCERTAINTY = ChaserUncertainty(w_max=1e-4, eps_position=1e-3, eps_velocity=1e-4)
BOUNDS = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}
MODELS = [DoubleIntegrator(32.0), HCW(0.02, 32.0)]


class _Fine:
    """Supports of uncertainty step 2 on a grid of its own (``dt / per``), for the checks."""

    def __init__(self, dynamics, T, per, u=UNCERTAINTY):
        A = dynamics.A
        self.step = 1.0 / per
        flows = [np.eye(6)]
        one = expm(A * self.step)
        for _ in range(round(T * per)):
            flows.append(flows[-1] @ one)
        flows = np.array(flows)
        self.g = u.eps_position * np.linalg.norm(flows[:, :, :3], axis=2) + (
            u.eps_velocity * np.linalg.norm(flows[:, :, 3:], axis=2)
        )
        f = np.linalg.norm(flows[:, :, 3:], axis=2)
        self.D = u.w_max * np.concatenate([np.zeros((1, 6)), np.cumsum(f[1:] + f[:-1], 0) / 2])
        self.D *= self.step
        self.rho = u.eps_position * np.linalg.norm(flows[:, :3, :3], 2, axis=(1, 2)) + (
            u.eps_velocity * np.linalg.norm(flows[:, :3, 3:], 2, axis=(1, 2))
        )
        fW = np.linalg.norm(flows[:, :3, 3:], 2, axis=(1, 2))
        self.W = u.w_max * self.step * np.concatenate([[0.0], np.cumsum(fW[1:] + fW[:-1]) / 2])

    def i(self, t):
        return round(t / self.step)


@pytest.mark.parametrize("dynamics", MODELS, ids=["di", "hcw"])
def test_a_final_plans_bounds_hold_for_every_age_of_its_bucket(dynamics):
    """Bucket (1, 2] s: the attained supports at ages 1, 1.5 and 2 s and at times of the plan
    stay within its tightening, and the largest comes close to it (not vacuous)."""
    N, n = 14, 10
    b = ChaserBounds(dynamics.A, range(3), range(3, 6), 1.0, N, UNCERTAINTY)
    age = (1.0, 2.0)
    U = b.tightening(n, 0, age)
    for c in (0, 4):
        worst = max(
            attained_support(dynamics, c, a + tau, UNCERTAINTY)
            for a, tau in ((1.0, 0.0), (1.5, 3.3), (2.0, 7.0), (2.0, float(n)))
        )
        assert worst <= U[c] * (1 + 1e-9)
        assert worst >= 0.95 * U[c]
    # The final miss: the reach of the aged error set at T_f, on a fine grid of its own.
    fine = _Fine(dynamics, N, 50)
    h = float(n)
    miss = max(fine.rho[fine.i(a + h)] + fine.W[fine.i(a + h)] for a in np.linspace(1, 2, 11))
    assert miss <= b.tolerance(n, age) <= 1.01 * miss
    assert b.tolerance(n, age) > b.tolerance(n)  # the age costs miss


@pytest.mark.parametrize("dynamics", MODELS, ids=["di", "hcw"])
def test_a_committing_plan_leaves_room_whatever_the_next_chaser_information(dynamics):
    """Old information of an age in [2, 4] s (bucket 2 of a 2 s period), the next received of
    an age in [0, 2] s (late ones accepted) or lost (bucket 3, no move): the largest move of the
    tail plus the next final plan's tightening stays within the committing tightening, and the
    largest move of the reach within the pad (independent supports on a fine grid)."""
    N, n, P, per = 16, 10, 2, 100
    m = n - P
    b = ChaserBounds(dynamics.A, range(3), range(3, 6), 1.0, N, UNCERTAINTY)
    fine = _Fine(dynamics, N, per)
    old, ahead = (2.0, 4.0), 2.0
    U = b.tightening(n, P, old, ahead)
    room = U - b.tightening(m, 0, (0.0, ahead))
    worst = np.zeros(6)
    reach = 0.0
    for a in (2.0, 3.0, 4.0):
        for a2 in (0.0, 0.5, 2.0):
            for i in range(0, m * per + 1, 23):  # tau' after the next cycle
                tau = i / per
                disturbance = fine.D[fine.i(a + P + tau)] - fine.D[fine.i(a2 + tau)]
                move = fine.g[fine.i(a + P + tau)] + fine.g[fine.i(a2 + tau)] + disturbance
                worst = np.maximum(worst, move * (1 + 1e-3))
            moved = fine.rho[fine.i(a + n)] + fine.rho[fine.i(a2 + m)]
            moved += fine.W[fine.i(a + n)] - fine.W[fine.i(a2 + m)]
            reach = max(reach, moved)
    assert np.all(worst <= room + 1e-12)
    assert reach <= b.pad(n, P, old, ahead) <= 1.05 * reach
    # Lost: the tail does not move, and the next final plan is of bucket 3.
    assert np.all(U - b.tightening(m, 0, (4.0, 6.0)) >= 0)
    # Without accepting late ones (a_n = 0) a late next measurement would not fit.
    short = b.tightening(n, P, old) - b.tightening(m, 0, (0.0, ahead))
    assert np.any(worst > short)


@pytest.mark.parametrize("dynamics", MODELS, ids=["di", "hcw"])
def test_the_gap_two_measurements_may_show_is_the_attained_one(dynamics):
    """Uncertainty step 9: measurements made 5 s and 2 s before now (off the sub-grid too),
    both predicted to now, may differ by the two errors' supports plus the disturbance over
    the 3 s between them; independent supports on a fine grid stay within the bound and come
    close to it (a bound without the second error, or the integral from 0, is caught)."""
    b = ChaserBounds(dynamics.A, range(3), range(3, 6), 1.0, 14, UNCERTAINTY)
    fine = _Fine(dynamics, 14, 200)
    for newer, older in ((2.0, 5.0), (0.0, 1.0), (1.37, 6.81)):
        attained = fine.g[fine.i(newer)] + fine.g[fine.i(older)]
        attained = attained + fine.D[fine.i(older)] - fine.D[fine.i(newer)]
        gap = b.gap(newer, older)
        assert np.all(attained <= gap * (1 + 1e-9))
        # off the sub-grid its tents and covering pieces cost up to 1.8 % (measured)
        assert np.all(gap <= 1.03 * attained + 1e-12)


def test_a_chaser_pushed_beyond_w_max_is_reported_as_a_model_violation(losing):
    """A plant whose disturbance is 20 times the loop's ``w_max`` (measured within the
    loop's error bounds): two measurements disagree by more than the model allows, and the
    run says so instead of certifying a miss bound it no longer has."""
    _, online, body, ball = losing
    p = online.problem
    rng = np.random.default_rng(5)
    truth = sample_truth(body, ball, p.times, online.grasp_point, online.center, 0.0, rng)
    strong = ChaserUncertainty(20 * UNCERTAINTY.w_max, 1e-3, 1e-4)
    plant = DisturbedPlant(p.dynamics, p.dt, p.x0, strong, rng, "corner")
    run = online.run(Sensor(truth, online.model, body, p.dt, rng), plant)
    assert run.model_violation is not None and "chaser's measurement" in run.model_violation
    (step,) = [s for s in run.steps if s.mode == "model_violation"]
    assert step.chaser_source.startswith("inconsistent")
    assert np.isinf(run.tolerance_m) or run.tolerance_m != run.tolerance_m  # no bound claimed


def test_obstacle_faces_move_by_the_deviations_support():
    """Uncertainty step 8: a face's tightening covers the attained support of the chaser's
    deviation along its normal at every time of the plan (the errors at their worst and the
    bang-bang disturbance along the normal, on a fine grid of this test's own), within twice
    it (the box of the components' bounds), and every program carries the user's RTC
    semi-major whatever its ``v_max``."""
    scenario = load({"online": BOUNDS})
    scenario["chaser"]["obstacles"] = [{"normal": [0.6, 0.0, -0.8], "offset": -4.0}]
    online = online_from_scenario(scenario)
    p = online.problem
    normal = np.array([0.6, 0.0, -0.8, 0.0, 0.0, 0.0])
    user = 0.5 * np.sqrt(3) * p.dt * p.v_max
    for n, q in ((p.N, online.P), (p.N - online.P, 0), (4, 0)):
        limits = online.limits_for(n, q)
        (face,) = limits["obstacles"]
        semi = 0.5 * np.sqrt(3) * p.dt * limits["v_max"]
        assert (
            abs(face.offset + semi - (-4.0 + user) - np.abs(normal[:3]) @ limits["tightening"][:3])
            <= 1e-12
        )
        moved = face.offset - (-4.0) - (user - semi)  # the support part
        times = np.linspace(0.0, n * p.dt, 50 * n + 1)
        rows = np.array([normal @ expm(p.dynamics.A * t) for t in times])  # n^T Phi(t)
        errors = 1e-3 * np.linalg.norm(rows[:, :3], axis=1) + 1e-4 * np.linalg.norm(
            rows[:, 3:], axis=1
        )
        f = np.linalg.norm(rows[:, 3:], axis=1)
        pushed = (
            1e-4 * np.concatenate([[0.0], np.cumsum(f[1:] + f[:-1]) / 2]) * (times[1] - times[0])
        )
        attained = float((errors + pushed).max())
        assert attained * (1 - 1e-3) <= moved
        if q == 0:
            assert moved <= 2.0 * attained


@pytest.fixture(scope="module")
def losing():
    scenario = load({"online": {**BOUNDS, "delay": 0.5}})
    body, ball = target_body(scenario)
    return scenario, online_from_scenario(scenario), body, ball


def test_the_loop_keeps_the_guarantee_when_chaser_measurements_are_lost_or_late(losing):
    _, online, body, ball = losing
    assert online.chaser_delay == 0.5 and online.next_age == online.period
    reports = monte_carlo(
        online, body, ball, 3, seed=11, drop=0.1, late=0.1, delay=0.5, chaser_drop=0.3,
        chaser_late=0.3, disturbances=("adversarial", "corner", "random"),
    )  # fmt: skip
    sources = {s.chaser_source.split(" ")[0] for r in reports for s in r.run.steps}
    assert {"measured", "late", "lost:"} <= sources
    buckets = {s.bounds["age_bucket"] for r in reports for s in r.run.steps}
    assert {0, 1, 2} <= buckets
    for r in reports:
        assert r.run.model_violation is None
        assert all(r.guaranteed) and all(r.in_set)  # the committing plans' promises included
        assert all(s.mode != "kept_final" for s in r.run.steps)
        assert r.speed_excess <= 0.0
        assert r.miss_m <= r.run.tolerance_m <= online.problem.delta_nom
        for s in r.run.steps:
            if s.chaser_source.startswith("lost"):
                assert s.bounds["chaser_age_s"] >= online.period


@pytest.mark.slow
def test_the_guarantee_with_lost_chaser_measurements_and_the_chaser_by_solve_ivp(losing):
    """The chaser integrated by ``solve_ivp`` under the adversarial and the corner disturbance,
    a fifth of its measurements lost and a fifth late, as many of the target's."""
    _, online, body, ball = losing
    reports = monte_carlo(
        online, body, ball, 2, seed=12, method="solve_ivp", drop=0.1, late=0.1, delay=0.5,
        chaser_drop=0.2, chaser_late=0.2, disturbances=("adversarial", "corner"),
    )  # fmt: skip
    for r in reports:
        assert r.run.model_violation is None and all(r.guaranteed) and all(r.in_set)
        assert all(s.mode != "kept_final" for s in r.run.steps)
        assert r.speed_excess <= 0.0 and r.miss_m <= r.run.tolerance_m


def test_the_prediction_of_an_old_measurement_is_the_state_itself_without_uncertainty():
    """With exact measurements and no disturbance the state predicted from a lost or late
    measurement (a partial interval and whole ones) is the chaser's true state."""
    scenario = load({"online": {"delay": 0.75}})
    online = online_from_scenario(scenario)
    body, ball = target_body(scenario)
    p = online.problem
    rng = np.random.default_rng(2)
    truth = sample_truth(body, ball, p.times, online.grasp_point, online.center, 0.0, rng)
    sensor = Sensor(truth, online.model, body, p.dt, rng)
    plant = DisturbedPlant(
        p.dynamics, p.dt, p.x0, ChaserUncertainty(), rng, "none", drop=0.4, late=0.4, delay=0.75
    )
    run = online.run(sensor, plant)
    assert {"lost", "late"} <= set(plant.log[: len(run.steps)])
    for step in run.steps:
        assert np.allclose(step.reference, run.states[step.k], rtol=0, atol=1e-12)


def test_a_chaser_measurement_too_old_or_from_the_future(losing):
    scenario, online, body, ball = losing
    p = online.problem
    rng = np.random.default_rng(3)
    truth = sample_truth(body, ball, p.times, online.grasp_point, online.center, 0.0, rng)

    class Old(DisturbedPlant):
        def measure(self):  # the first cycle's measurement shifted back in time, then on time
            if self.t > p.dt:
                return super().measure()
            return StateMeasurement(self.t - self.shift, self.state_at(self.t - self.shift))

    plant = Old(p.dynamics, p.dt, p.x0, online.uncertainty, rng, "adversarial")
    plant.shift = 0.9  # older than chaser_delay = 0.5 s: counted as lost
    run = online.run(Sensor(truth, online.model, body, p.dt, rng), plant)
    assert run.steps[0].chaser_source.startswith("too late")
    assert run.steps[0].chaser_source.endswith("predicted from t = 0 s")
    plant = Old(p.dynamics, p.dt, p.x0, online.uncertainty, rng, "adversarial")
    plant.shift = -1e-6  # stamped after the cycle: rejected, the flight goes on as if lost
    run = online.run(Sensor(truth, online.model, body, p.dt, rng), plant)
    assert run.steps[0].chaser_source.startswith("rejected (made at t = 1.000001 s")
    assert run.steps[0].chaser_source.endswith("predicted from t = 0 s")
    assert run.model_violation is None and len(run.controls) == p.N
    late = copy.deepcopy(scenario)
    late["online"]["delay"] = 0.0
    with pytest.raises(InvalidInputError, match="chaser_delay"):
        online_from_scenario(late, chaser_delay=1.0)


def test_programs_built_up_front_serve_every_bucket(losing):
    scenario, _, body, ball = losing
    slow = copy.deepcopy(scenario)
    slow["online"]["period"] = 5.0
    online = online_from_scenario(slow, cheaper_final=False)
    built = online.build_programs(range(6))
    # Cycles at 5..25 s, commit and final (final only at 25 s), buckets up to k / 5.
    assert built == sum((k // 5 + 1) * (1 if k == 25 else 2) for k in range(5, 30, 5))
    assert online.build_programs(range(6)) == 0
    (report,) = monte_carlo(online, body, ball, 1, seed=5, delay=0.5, chaser_drop=0.6,
                            chaser_late=0.3)  # fmt: skip
    assert all(step.build_ms == 0.0 for step in report.run.steps)
    assert any(step.bounds["age_bucket"] >= 2 for step in report.run.steps)
    assert all(report.guaranteed) and report.miss_m <= report.run.tolerance_m


def test_a_refusal_says_its_numbers_are_of_the_tightened_program():
    """The initial plan's refusal quotes the tightened program's limits (its diagnosis is in
    those terms), so it names the scenario's ``v_max`` beside the tightened one."""
    big = {**BOUNDS, "w_max": 1e-3, "cheaper_final": False}
    online = online_from_scenario(load({"online": big, "chaser": {"delta_nom": 0.1}}))
    with pytest.raises(InvalidInputError) as refusal:
        online.run(None, None)
    used = online.limits_for(online.problem.N, online.P)["v_max"]
    assert f"`v_max` 0.25 -> {used:.4g} m/s" in str(refusal.value)
    # The diagnosis starts from the tightened limit, and says so.
    assert f"`v_max` of this program ({used:.4g} m/s) rises by" in str(refusal.value)


def test_the_harness_sees_a_velocity_peak_inside_a_disturbance_piece():
    """HCW's cross-track velocity ``v_z0 cos(nt) - n z0 sin(nt)`` peaks at ``nt = pi / 4``
    (15.7 s), inside a 3 s piece: the harness's speed check finds it (dense ``solve_ivp`` of
    this test's own), where the pieces' ends alone fall 4.4e-5 m/s short."""
    from scipy.integrate import solve_ivp

    dynamics = HCW(0.05, 32.0)
    x0 = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.05])
    plant = DisturbedPlant(dynamics, 12.0, x0, ChaserUncertainty(), np.random.default_rng(0))
    for _ in range(3):
        plant.apply(np.zeros(3))
    motion = solve_ivp(
        lambda _, y: dynamics.A @ y, (0.0, 36.0), x0, method="DOP853", rtol=1e-12, atol=1e-14,
        dense_output=True,
    )  # fmt: skip
    peak = float(np.abs(motion.sol(np.linspace(0.0, 36.0, 36001))[3:]).max())
    ends = float(np.abs(np.array(plant.trace)[:, 3:]).max())
    assert peak - ends > 2e-5  # the ends alone miss it
    assert abs(plant.speed_excess(0.0) - peak) <= 1e-6


def test_every_chaser_measurement_lost_leaves_the_old_informations_bound_beyond_delta_nom(losing):
    """Red team rv35: with every chaser measurement lost the final miss bound is that of the
    information of t = 0, beyond ``delta_nom`` (loop step 3 (a''): no room, the bound is
    ``b``). It is reported as it is, never clamped to the miss budget, it covers the chaser's
    own attainable part (the corner errors and the bang-bang disturbance over the 30 s since
    that information: ``eps_p + eps_v T + w_max T^2 / 2`` for the double integrator, in
    closed form), and the miss stays within it."""
    _, online, body, ball = losing
    p = online.problem
    (report,) = monte_carlo(
        online, body, ball, 1, seed=4, chaser_drop=1.0, disturbances=("adversarial",)
    )
    run = report.run
    assert all(s.chaser_source.startswith("lost") for s in run.steps)
    assert run.model_violation is None and all(report.guaranteed)
    T = p.N * p.dt
    u = online.uncertainty
    attainable = u.eps_position + u.eps_velocity * T + u.w_max * T**2 / 2
    assert run.tolerance_m > p.delta_nom  # not clamped to the budget
    assert run.tolerance_m >= attainable
    assert report.miss_m <= run.tolerance_m

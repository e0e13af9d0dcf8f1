"""Tests of the online cycle's shortcuts (issue 22): each against independent ``solve_ivp``
truth, each shown to catch a deliberately broken version of itself."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from reference import ball_rotations, propagate_attitude

from rgocp.dynamics import RigidBody
from rgocp.dynamics import rigid_body as rigid_body_module
from rgocp.errors import InvalidInputError, SolverError
from rgocp.geometry import GeodesicBall, so3
from rgocp.geometry.covers import ball_cover
from rgocp.online import Measurement, online_from_scenario
from rgocp.online.loop import PRIOR_CYCLES
from rgocp.reach.lifted import _tangent_cover, lifted_tube
from rgocp.scenario import load

INERTIA = np.diag([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])


def _truth(R0: np.ndarray, w0: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Orientations (K, T, 3, 3) of bodies with body rates ``w0`` (K, 3), by solve_ivp
    (``reference.propagate_attitude``), orthonormalised."""
    R, _ = propagate_attitude(np.diag(INERTIA), R0, w0, times, rtol=1e-12, atol=1e-14)
    u, _, vt = np.linalg.svd(R)
    return u @ vt


@pytest.mark.parametrize("count", [59, 600])
def test_energy_steps_and_both_products_match_solve_ivp(count):
    """The Taylor steps sized by each sample's energy, with the dense product (a small batch)
    or the sparse one (600 samples, above the dense work limit), stay within 1e-9 rad of
    solve_ivp, well inside the tubes' allowance (1e-8 rad)."""
    rng = np.random.default_rng(4)
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    R0 = ball_rotations(rng, so3.exp([0.3, -0.1, 0.2]), 0.2, count)
    w0 = body.initial_body_rates(R0)
    times = np.array([0.0, 1.0, 7.5, 25.0])
    R, _ = body.propagate(R0, w0, times)
    rows = np.arange(0, count, count // 5)
    assert so3.distance(_truth(R0[rows], w0[rows], times), R[rows]).max() < 1e-9
    # The two products agree to rounding (the dense one on small batches only).
    small = np.concatenate([body.propagate(R0[i : i + 50], w0[i : i + 50], times)[0]
                            for i in range(0, count, 50)])  # fmt: skip
    assert np.abs(small - R).max() < 1e-13


def test_a_broken_dense_product_or_too_long_steps_are_caught(monkeypatch):
    """The solve_ivp comparison above fails for a dense product whose weights are off by
    0.1 %; a long step beyond the series' reach is done again at the guaranteed angle, and
    steps beyond it at both angles (a broken rate bound) raise rather than return an answer."""
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    R0 = so3.exp(np.array([[0.3, -0.1, 0.2], [0.0, 0.15, -0.1]]))
    w0 = body.initial_body_rates(R0)
    times = np.array([0.0, 25.0])
    truth = _truth(R0, w0, times)
    system = body._systems[False]
    broken = system._replace(dense=system.dense * 1.001)
    monkeypatch.setitem(body._systems, False, broken)
    assert so3.distance(truth, body.propagate(R0, w0, times)[0]).max() > 1e-9
    monkeypatch.setitem(body._systems, False, system)
    fast = RigidBody(INERTIA, [0.1, 1.0, 0.1], omega_frame="body")
    R_fast = fast.propagate(np.eye(3)[None], fast.omega[None], times)[0]
    # A long step that does not converge in time falls back to the guaranteed one.
    monkeypatch.setattr(rigid_body_module, "_LONG_STEP_ANGLE", 100.0)  # one step of 25 rad
    again = fast.propagate(np.eye(3)[None], fast.omega[None], times)[0]
    assert so3.distance(R_fast, again).max() < 1e-9
    monkeypatch.setattr(rigid_body_module, "_STEP_ANGLE", 100.0)  # both broken: a refusal
    with pytest.raises(SolverError, match="did not converge"):
        fast.propagate(np.eye(3)[None], fast.omega[None], times)


def test_the_long_step_is_taken_and_matches_solve_ivp(monkeypatch):
    """A 12 s tumble near the intermediate axis with the sensitivities, and the paper's
    online tube (29 s), are integrated at the long step angle without falling back (one
    kernel call each) and stay within 1e-9 rad of solve_ivp; a long
    angle beyond the majorants' disc (a < sqrt(2)) fails to converge and falls back."""
    calls = []
    kernel = rigid_body_module._integrate

    def counted(*args):
        calls.append(args[5])  # the step angle of each attempt
        return kernel(*args)

    monkeypatch.setattr(rigid_body_module, "_integrate", counted)
    fast = RigidBody(np.diag([3.0, 5.0, 7.0]), [0.02, 1.0, 0.03], omega_frame="body")
    R0 = so3.exp(np.array([[0.1, 0.0, -0.2], [0.0, 0.3, 0.1]]))
    w0 = np.array([fast.omega, fast.omega + 0.01])
    times = np.array([0.0, 7.0, 12.0])
    R = fast.propagate_with_sensitivity(R0, w0, times)[0]
    assert calls == [rigid_body_module._LONG_STEP_ANGLE]
    truth, _ = propagate_attitude(np.array([3.0, 5.0, 7.0]), R0, w0, times, 1e-12, 1e-14)
    u, _, vt = np.linalg.svd(truth)
    assert so3.distance(u @ vt, R).max() < 1e-9
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    starts = ball_rotations(np.random.default_rng(3), so3.exp([0.3, -0.1, 0.2]), 0.02, 59)
    rates = body.initial_body_rates(starts)
    calls.clear()
    R = body.propagate(starts, rates, [0.0, 29.0])[0]
    assert calls == [rigid_body_module._LONG_STEP_ANGLE]
    assert so3.distance(_truth(starts[:4], rates[:4], np.array([0.0, 29.0])), R[:4]).max() < 1e-9
    calls.clear()
    monkeypatch.setattr(rigid_body_module, "_LONG_STEP_ANGLE", 3.0)  # steps of 3 rad
    again = fast.propagate_with_sensitivity(R0, w0, times)[0]
    assert calls == [3.0, rigid_body_module._STEP_ANGLE]
    assert so3.distance(u @ vt, again).max() < 1e-9


def test_the_stacked_roll_out_is_the_recursion_and_a_wrong_one_is_caught(monkeypatch):
    """The re-check's roll-out of a time-invariant model in one product equals the step by
    step recursion of HCW's own ``expm`` (test_between_samples' ``_flow``) to 1e-12
    relative (300 steps, beyond its size limit, go step by step, as a time-varying model
    does); stacked
    responses off by one step are caught by the same comparison."""
    from test_between_samples import _flow, _hcw

    from rgocp.ocp import certificate

    rng = np.random.default_rng(5)
    cases = {}
    for N in (30, 300):
        Ad, Bd = _flow(*_hcw(0.0011, 100.0), 10.0)
        A, B = np.broadcast_to(Ad, (N, 6, 6)), np.broadcast_to(Bd, (N, 6, 3))
        x0, u = rng.normal(size=6), rng.normal(size=(N, 3))
        truth = [x0]
        for k in range(N):
            truth.append(Ad @ truth[-1] + Bd @ u[k])
        truth = np.array(truth)
        x = certificate.roll_out(A, B, None, x0, u)
        assert np.abs(x - truth).max() < 1e-12 * np.abs(truth).max()
        cases[N] = A, B, x0, u, truth
    varying = np.array([Ad * (1.0 + 1e-3 * k) for k in range(N)])
    truth = [x0]
    for k in range(N):
        truth.append(varying[k] @ truth[-1] + Bd @ u[k])
    x = certificate.roll_out(varying, B, None, x0, u)
    assert np.abs(x - np.array(truth)).max() < 1e-12 * np.abs(truth).max()
    stacked = certificate._stacked_responses

    def late(A, B, N):
        powers, responses = stacked(A, B, N)
        n = A.shape[0]
        return powers, np.vstack([np.zeros((n, responses.shape[1])), responses[:-n]])

    monkeypatch.setattr(certificate, "_stacked_responses", late)
    A, B, x0, u, truth = cases[30]
    x = certificate.roll_out(A, B, None, x0, u)
    assert np.abs(x - truth).max() > 1e-3 * np.abs(truth).max()


def test_nominal_times_leave_the_tube_unchanged():
    """Extra output times of the nominal change no sample and no pad (to the bit), and the
    nominal's orientations there are the truth's within 1e-9 rad."""
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    ball = GeodesicBall(so3.exp([0.05, 0.4, -0.03]), 0.02)
    options = {"center": [5.5, 0, 0], "samples": 50, "orientation_term": "gronwall"}
    plain = lifted_tube(body, ball, [0.0, 20.0], GRASP, **options)
    extra = np.array([0.5, 1.0, 7.0])
    tube = lifted_tube(body, ball, [0.0, 20.0], GRASP, **options, _nominal_times=extra)
    assert plain.nominal_orientation is None
    assert np.array_equal(plain.points, tube.points) and np.array_equal(plain.pad, tube.pad)
    times, R = tube.nominal_orientation
    assert np.array_equal(times, extra)
    w0 = body.initial_body_rates(ball.center[None])
    truth = _truth(ball.center[None], w0, np.concatenate([[0.0], extra]))[0, 1:]
    assert so3.distance(truth, R).max() < 1e-9
    with pytest.raises(InvalidInputError, match="_nominal_times"):
        lifted_tube(body, ball, [0.0, 20.0], GRASP, **options, _nominal_times=[20.0])


def test_the_next_priors_from_the_tube_hold_every_motion_and_a_smaller_ball_is_caught():
    """The loop's next prior balls (on time and late, from the measured tube's integration)
    are the balls integrated on their own (to 1e-12 rad) and hold every motion of the
    measured set at their times (solve_ivp, 90 samples); half their radius misses some. So
    does the ball at a time beyond the kept cycles (PRIOR_CYCLES), integrated when asked."""
    scenario = copy.deepcopy(load("paper"))
    scenario["online"].update(delay=0.5)  # late measurements 0.5 s before their cycle
    online = online_from_scenario(scenario)
    t = 3.0
    R_m = online.initial.center @ so3.exp([0.0, 0.2094, 0.0]) @ so3.exp([0.01, -0.01, 0.005])
    w_m = online.body.omega
    consistency, info = online._update_target(
        Measurement(t, R_m, w_m), online.prior_info, [online.momentum]
    )
    assert consistency.consistent and info.ahead is not None
    kept = [t + online.period - 0.5, t + online.period, t + 2 * online.period]
    assert all(np.any(np.abs(info.ahead[0] - s) < 1e-9) for s in kept)
    beyond = t + (PRIOR_CYCLES + 2) * online.period
    assert not np.any(np.abs(info.ahead[0] - beyond) < 1e-9)  # integrated by _prior_ball
    later = [*kept, beyond]
    rng = np.random.default_rng(8)
    starts = ball_rotations(rng, R_m, online.model.eps_R, 90)
    rates = np.einsum("kji,j->ki", starts, w_m)
    motions = _truth(starts, rates, np.concatenate([[0.0], np.array(later) - t]))
    missed = 0
    for i, s in enumerate(later):
        ball = online._prior_ball(info, s)
        R_own, radii = online._motion(info, np.array([s]))
        assert so3.distance(R_own[0], ball.center) < 1e-12 and abs(radii[0] - ball.radius) < 1e-15
        distance = so3.distance(ball.center, motions[:, i + 1])
        assert distance.max() <= ball.radius
        missed += int(np.any(distance > ball.radius / 2))
    assert missed == len(later)


def test_the_cached_cover_is_the_cover_and_read_only():
    unit, radius, turns = _tangent_cover(2, (7, 50), 0.02)
    expected, expected_radius = ball_cover(2, [7, 50], radii=[0.5, 1.0])
    assert np.array_equal(unit, expected) and radius == expected_radius
    assert np.array_equal(turns[1:], so3.exp(0.02 * expected)) and np.array_equal(
        turns[0], np.eye(3)
    )
    with pytest.raises(ValueError):
        unit[0, 0] = 1.0
    assert _tangent_cover(2, (7, 50), 0.02)[0] is unit  # cached


def test_with_rate_is_the_body_built_with_that_rate():
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    other = body.with_rate([0.01, 0.07, -0.002], 0.001)
    built = RigidBody(INERTIA, [0.01, 0.07, -0.002], omega_frame="world", omega_radius=0.001)
    assert np.array_equal(other.omega, built.omega) and other.omega_radius == 0.001
    assert np.array_equal(body.omega, [0.0, 0.0698, 0.0])  # the original is untouched
    R0 = so3.exp(np.array([[0.1, 0.2, 0.3]]))
    times = np.array([0.0, 5.0])
    assert np.array_equal(
        other.propagate(R0, other.initial_body_rates(R0), times)[0],
        built.propagate(R0, built.initial_body_rates(R0), times)[0],
    )
    with pytest.raises(InvalidInputError, match="omega_radius"):
        body.with_rate([0.0, 0.1, 0.0], -1.0)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_orientations_at_are_the_propagation_read_where_wanted(frame):
    """The tube's reads of one integration (every motion's grasp point at the tube's times,
    the nominal's orientation at the next-prior times) are the full reads' entries to the bit,
    the matrix propagation's to rounding, and solve_ivp's within 1e-9 rad; a read at the
    neighbouring output time is not (the test can fail)."""
    rng = np.random.default_rng(12)
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame=frame)
    R0 = ball_rotations(rng, so3.exp([0.05, 0.4, -0.03]), 0.02, 12)
    w0 = body.initial_body_rates(R0)
    times = np.array([0.0, 0.5, 1.0, 3.5, 7.0, 20.0])
    at, nominal = np.array([0, 5]), np.array([1, 2, 4])
    p_at, R_nominal = body._turned_points(R0, w0, times, GRASP, at, nominal)
    p_all = body._turned_points(R0, w0, times, GRASP)
    assert np.array_equal(p_at, p_all[:, at])
    R_all, _ = body._propagate(R0, w0, times)
    assert np.abs(p_all - R_all @ GRASP).max() < 1e-14
    assert np.abs(R_nominal - R_all[0, nominal]).max() < 1e-14
    truth = _truth(R0, w0, times)
    assert np.abs(truth[:, at] @ GRASP - p_at).max() < 1e-9 * np.linalg.norm(GRASP)
    assert so3.distance(truth[0, nominal], R_nominal).max() < 1e-9
    assert so3.distance(truth[0, nominal + 1], R_nominal).min() > 1e-3


def test_the_balls_of_known_rotations_are_the_checked_balls():
    """The cycle's unchecked balls (a measured orientation, an integrated one) equal the
    checked constructor's, their radius is still checked, and the drift ball still gives up
    at pi/2; the consistency test's kernels give the public momentum ball and distance."""
    from rgocp.online.measurement import (
        _drift_ball,
        _momentum_ball,
        drift_ball,
        momentum_ball,
    )

    R = so3.exp([0.3, -0.2, 0.1])
    assert GeodesicBall._of_rotation(R, 0.02) == GeodesicBall(R, 0.02)
    with pytest.raises(InvalidInputError, match="radius"):
        GeodesicBall._of_rotation(R, np.pi / 2)
    assert _drift_ball(R, 0.3) == drift_ball(R, 0.3)
    assert _drift_ball(R, np.pi / 2) is None and drift_ball(R, np.pi / 2) is None
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    w = np.array([0.01, 0.07, -0.002])
    public = momentum_ball(body, GeodesicBall(R, 0.02), w, 0.001)
    kernel = _momentum_ball(body, R, 0.02, w, 0.001)
    assert np.array_equal(public.center, kernel.center) and public.radius == kernel.radius
    assert float(so3._angle(np.eye(3).T @ R)) == float(so3.distance(np.eye(3), R))


@pytest.mark.parametrize("count", [59, 600])
def test_the_batched_truncation_test_stops_where_each_order_tested_would(monkeypatch, count):
    """The Taylor kernel computes a step's first orders before reading any (the paper's
    tubes stop at 15 to 17) and then tests them at once: every step stops at the same order
    as with each order tested as it comes (``_UNTESTED_ORDERS`` 2: the first test at order 2,
    then one per order), with the same bits, on the dense product (59 samples) and the
    paired one (600), plain and with the sensitivities; with 40 orders computed ahead the
    stop is still found inside the batch (a test that ended at the batch's last order would
    read 40)."""
    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    starts = ball_rotations(np.random.default_rng(5), so3.exp([0.3, -0.1, 0.2]), 0.02, count)
    rates = body.initial_body_rates(starts)
    times = np.array([0.0, 0.5, 1.0, 29.0])
    kernel = rigid_body_module._integrate
    found: dict[int, list] = {}

    def recorded(*args, **kwargs):
        return kernel(*args, **kwargs, _orders=found.setdefault(ahead, []))

    monkeypatch.setattr(rigid_body_module, "_integrate", recorded)
    answers = {}
    for ahead in (2, rigid_body_module._UNTESTED_ORDERS, 40):
        monkeypatch.setattr(rigid_body_module, "_UNTESTED_ORDERS", ahead)
        answers[ahead] = (
            body.propagate(starts, rates, times)[0],
            body.propagate_with_sensitivity(starts[:5], rates[:5], times)[2],
        )
    one_by_one = found[2]
    assert len(one_by_one) == 4 and min(one_by_one) >= 12  # 2 steps, plain and sensitivity
    for ahead in (rigid_body_module._UNTESTED_ORDERS, 40):
        assert found[ahead] == one_by_one
        for got, expected in zip(answers[ahead], answers[2], strict=True):
            assert np.array_equal(got, expected)
    assert max(found[40]) < 40


def test_the_loop_s_later_tubes_skip_the_checks_and_are_the_same_tubes(monkeypatch):
    """After the first measured tube has checked the loop's tube inputs, the later ones go
    through ``lifted_tube`` as checked: the same tube to the bit (points, pads, nominal
    orientations); the first still refuses bad options, and an inertia tolerance always
    takes the checked route (the box's tube, which the unchecked flag would skip)."""
    from rgocp.online import measurement as measurement_module
    from rgocp.online.measurement import MeasurementModel, measured_tube

    body = RigidBody(INERTIA, [0.0, 0.0698, 0.0], omega_frame="world")
    model = MeasurementModel(0.02, 0.0)
    seen = Measurement(2.0, so3.exp([0.05, 0.4, -0.03]), body.omega)
    options = {"center": np.array([[5.5, 0, 0], [5.5, 0, 0]]), "samples": 50,
               "order": "second", "orientation_term": "gronwall"}  # fmt: skip
    extra = np.array([0.5, 1.0])
    args = (body, seen, model, [0.0, 20.0], GRASP)
    tubes = [
        measured_tube(*args, **options, nominal_times=extra, _checked=checked)
        for checked in (False, True)
    ]
    assert np.array_equal(tubes[0].points, tubes[1].points)
    assert np.array_equal(tubes[0].pad, tubes[1].pad)
    assert np.array_equal(tubes[0].nominal_orientation[1], tubes[1].nominal_orientation[1])
    with pytest.raises(InvalidInputError, match="order"):
        measured_tube(body, seen, model, [0.0, 20.0], GRASP, **{**options, "order": "third"})
    calls = []
    monkeypatch.setattr(measurement_module, "lifted_tube", lambda *a, **k: calls.append(k))
    measured_tube(body, seen, model, [0.0, 20.0], GRASP, **options, _checked=True,
                  inertia_tolerance=0.05)  # fmt: skip
    assert "_checked" not in calls[0]
    scenario = copy.deepcopy(load("paper"))
    online = online_from_scenario(scenario)
    assert not online._tube_checked
    calls.clear()
    R_m = online.initial.center @ so3.exp([0.0, 0.2094, 0.0])
    for t in (1.0, 2.0):
        try:
            online._update_target(Measurement(t, R_m, online.body.omega), online.prior_info, [])
        except (AttributeError, TypeError):  # the recorder returns no tube
            pass
    assert [k.get("_checked", False) for k in calls] == [False, True]

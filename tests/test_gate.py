"""The certification gate is shown bad answers, one per row family and chaser model.

Each case takes a certified answer and moves one limit of its problem to just inside the answer's
own worst case, computed here by an oracle that shares no code with rgocp (closed-form double
integrator motion, HCW by its own ``expm``), or breaks the answer itself (a radius a hair too
small for the target, a pad the plan never saw). The gate (:func:`rgocp.ocp.assemble.assemble`)
must then refuse the certificate and name the row family.
"""

from __future__ import annotations

import numpy as np
import pytest
from ocp_reference import double_integrator_states, offset_gain_velocity
from test_between_samples import _hcw, _problem, worst_velocity

from rgocp import scenario as scenarios
from rgocp.geometry import TargetSet
from rgocp.ocp import solve
from rgocp.ocp.assemble import Certifier, RawAnswer, assemble
from rgocp.ocp.certificate import limit_excess, roll_out
from rgocp.ocp.control_set import OffsetResponse, discrete_model
from rgocp.status import Status

MASS, DT = 32.0, 1.0
#: How far inside its worst case a limit is moved: far above rounding, far below any margin.
HAIR = 1e-7


@pytest.fixture(scope="module")
def paper():
    problem = scenarios.build(scenarios.load("paper"))[1]
    result = solve(problem, solver="qp:piqp")
    assert result.certified, result.reason
    return problem, result


def _gate(problem, result, **changes):
    """The gate's verdict on ``result``'s raw answer for ``problem`` with ``changes``."""
    changed = problem.replace(**changes) if changes else problem
    raw = RawAnswer(Status.OPTIMAL, "optimal", result.u_nominal, result.R_delta, backend="test")
    return assemble(raw, Certifier(changed))


def _excess(problem, result):
    """:func:`limit_excess` of ``result``'s answer for ``problem``, by family."""
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    u, R = result.u_nominal, result.R_delta
    x = roll_out(*model, problem.x0, u)
    return {e.family: e for e in limit_excess(problem, u, x, R, response, problem.nominal_endpoint)}


def test_the_unchanged_answer_passes(paper):
    problem, result = paper
    assert _gate(problem, result).certified


def test_a_control_limit_a_hair_inside_is_refused(paper):
    problem, result = paper
    worst = np.abs(result.u_nominal).max() + result.R_delta  # box: |u_i| + R
    verdict = _gate(problem, result, u_max=worst - HAIR)
    assert not verdict.certified and "u_max" in verdict.reason
    # Every other row holds with room, so the worst slack is this row's, relative to u_max.
    assert verdict.recheck_slack == pytest.approx(HAIR / (worst - HAIR), rel=1e-3)
    control = _excess(problem.replace(u_max=worst - HAIR), result)["control"]
    assert control.absolute == pytest.approx(HAIR, rel=1e-3)  # N, for the residuals


def test_a_ball_control_limit_a_hair_inside_is_refused():
    problem = _problem(0.02, 1.0, 30, "per_step", "ball")
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.certified, result.reason
    worst = np.linalg.norm(result.u_nominal, axis=1).max() + result.R_delta  # ball: |u_k| + R
    verdict = _gate(problem, result, u_max=worst - HAIR)
    assert not verdict.certified and "u_max" in verdict.reason
    assert _gate(problem, result, u_max=worst + HAIR).certified


def test_a_velocity_limit_a_hair_inside_is_refused(paper):
    problem, result = paper
    u, R = result.u_nominal, result.R_delta
    v = double_integrator_states(problem.x0, u[None], DT, MASS)[0, :, 3:]
    # Per-step offsets: every step's offset adds dt/m along the component (affine in time).
    rows = np.abs(v) + R * offset_gain_velocity(problem.N, DT, MASS)[:, None]  # (N+1, 3)
    worst = float(rows.max())
    assert worst <= problem.v_max  # the answer holds its own limit
    verdict = _gate(problem, result, v_max=worst - HAIR)
    assert not verdict.certified and "v_max" in verdict.reason
    assert verdict.recheck_slack == pytest.approx(HAIR / (worst - HAIR), rel=1e-3)
    k, c = np.unravel_index(np.argmax(rows), rows.shape)  # the row it names: where and when
    assert f"(component {3 + c}, at t = {k * DT:g} s)" in verdict.reason


def test_the_fastest_velocity_component_is_checked_whichever_it_is(paper):
    """The paper's target lies along x; swapped into y, the fastest component is v_y."""
    problem, _ = paper
    swap = [1, 0, 2]
    target = TargetSet(np.asarray(problem.target.points)[:, swap], problem.target.pad)
    mirrored = problem.replace(target=target, nominal_endpoint=problem.nominal_endpoint[swap])
    result = solve(mirrored, solver="qp:piqp")
    assert result.certified, result.reason
    u, R = result.u_nominal, result.R_delta
    v = double_integrator_states(mirrored.x0, u[None], DT, MASS)[0, :, 3:]
    worst = np.abs(v) + R * offset_gain_velocity(mirrored.N, DT, MASS)[:, None]  # (N+1, 3)
    assert worst[:, 1].max() > worst[:, 0].max() + 1e-3
    verdict = _gate(mirrored, result, v_max=float(worst.max()) - HAIR)
    assert not verdict.certified and "v_max" in verdict.reason


def test_the_rollout_adds_the_models_drift():
    """``x_{k+1} = A_k x_k + B_k u_k + c_k``, against the recursion written out here."""
    rng = np.random.default_rng(3)
    A, B, c = rng.normal(size=(4, 2, 2)), rng.normal(size=(4, 2, 1)), rng.normal(size=(4, 2))
    u, x = rng.normal(size=(4, 1)), [np.array([1.0, -2.0])]
    for k in range(4):
        x.append(A[k] @ x[k] + B[k] @ u[k] + c[k])
    assert np.abs(roll_out(A, B, c, x[0], u) - np.array(x)).max() <= 1e-12


def _worst_position(problem, result, c, sign):
    """Largest ``sign * x_c`` over the set and the horizon (41 times per interval)."""
    u, R = result.u_nominal, result.R_delta
    x = double_integrator_states(problem.x0, u[None], DT, MASS)[0]
    # Position c between samples: p_k + v_k tau + a_k tau^2 / 2; every offset |s| <= 1 at
    # every step moves it by at most R sum_j (response of step j); for a position and a
    # per-step offset the response to step j at t_k + tau is dt (t_k + tau - t_{j+1/2}) / m
    # for j < k and tau^2 / (2 m) for j = k.
    worst = -np.inf
    for k in range(problem.N):
        for tau in np.linspace(0.0, DT, 41):
            nominal = x[k, c] + x[k, 3 + c] * tau + 0.5 * u[k, c] / MASS * tau**2
            spread = sum(DT * (k * DT + tau - (j + 0.5) * DT) / MASS for j in range(k))
            spread += tau**2 / (2 * MASS)
            worst = max(worst, sign * nominal + R * spread)
    return worst


def test_a_state_bound_a_hair_inside_is_refused(paper):
    problem, result = paper
    upper = np.full(6, np.inf)
    upper[0] = _worst_position(problem, result, 0, 1.0) - HAIR
    verdict = _gate(problem, result, state_upper=upper)
    assert not verdict.certified and "at state_upper:" in verdict.reason
    lower = np.full(6, -np.inf)
    lower[2] = -(_worst_position(problem, result, 2, -1.0) - HAIR)  # z falls to the target
    verdict = _gate(problem, result, state_lower=lower)
    assert not verdict.certified and "at state_lower:" in verdict.reason
    # 1 mm outside the worst case each bound holds: the between-sample bound's conservatism
    # over this oracle (41 times per interval) is its curvature term, measured 8e-6 m here.
    upper[0] += HAIR + 1e-3
    lower[2] -= HAIR + 1e-3
    assert _gate(problem, result, state_upper=upper).certified
    assert _gate(problem, result, state_lower=lower).certified


def test_the_state_family_reports_its_worst_rows(paper):
    """With lower bounds on y (-1.5 m) and z (-5 m), both kept, the state family's absolute
    excess is y's (the largest in metres) and its relative excess and named row are z's (the
    largest relative to ``max(1, |b|)``, as the certificate measures it), each within the
    between-sample bound's conservatism of the oracle's worst cases (41 times per interval).
    Then upper bounds on x and y, where each component must keep its own worst case."""
    problem, result = paper
    lower = np.full(6, -np.inf)
    lower[1], lower[2] = -1.5, -5.0
    state = _excess(problem.replace(state_lower=lower), result)["state"]
    worst = {c: _worst_position(problem, result, c, -1.0) for c in (1, 2)}  # of -x_c
    y, z = worst[1] + lower[1], worst[2] + lower[2]
    assert y <= state.absolute <= y + 1e-4 and y > z
    assert z / 5.0 <= state.relative <= (z + 1e-4) / 5.0 and z / 5.0 > (y + 1e-4) / 1.5
    assert state.where.startswith("state_lower:") and "(component 2," in state.where
    # Upper bounds on x (6 m) and y (1.5 m), both kept: each component keeps its own worst case
    # (x's, 5.2 m, is the larger excess in both measures).
    upper = np.full(6, np.inf)
    upper[0], upper[1] = 6.0, 1.5
    state = _excess(problem.replace(state_upper=upper), result)["state"]
    x, y = (_worst_position(problem, result, c, 1.0) - upper[c] for c in (0, 1))
    assert x <= state.absolute <= x + 1e-4 and x > y
    assert x / 6.0 <= state.relative <= (x + 1e-4) / 6.0 and x / 6.0 > (y + 1e-4) / 1.5
    assert state.where.startswith("state_upper:") and "(component 0," in state.where


def _rtc_support(problem, result, normal):
    """Largest support in ``normal`` of the RTC ellipsoids over the set (the obstacle row's
    bound at offset 0), from the closed-form double integrator: the ellipsoid of interval k
    has foci x_k, x_{k+1} and semi-major axis ``a = sqrt(3) v_max dt / 2``; over per-step
    offsets its centre moves along ``normal`` by at most ``R rho_k`` and its half chord
    across ``normal`` by at most ``R sigma_k`` (a step-j offset moves p_k by dt^2 (k - j -
    1/2) / m along its own direction, j < k)."""
    u, R, dt = result.u_nominal, result.R_delta, problem.dt
    p = double_integrator_states(problem.x0, u[None], dt, MASS)[0, :, :3]
    a = 0.5 * np.sqrt(3) * problem.v_max * dt
    worst = -np.inf
    for k in range(problem.N):
        centre, half = 0.5 * (p[k] + p[k + 1]), 0.5 * (p[k + 1] - p[k])
        rho = dt**2 / MASS * (sum(k - j for j in range(k)) + 0.25)
        sigma = dt**2 / MASS * (0.5 * k + 0.25)
        perp = np.linalg.norm(half - (half @ normal) * normal)
        t = np.clip(perp - R * sigma, 0.0, a)
        worst = max(worst, centre @ normal + R * rho + np.sqrt(a**2 - t**2))
    return worst, a


@pytest.mark.parametrize("dt", [1.0, 2.0])
def test_an_obstacle_a_hair_inside_the_rtc_support_is_refused(paper, dt):
    """An obstacle (halfspace n.p + offset <= 0) moved to a hair inside the answer's RTC
    support, computed here, is refused by name, and a hair outside it holds; the obstacle
    family's excess is that support to rounding (three planes; the paper's dt = 1 s, where a
    ``dt`` in the wrong place does not show, and 2 s with a semi-major axis over 1 m)."""
    from rgocp.ocp.problem import Halfspace

    problem, result = paper
    if dt != DT:
        base = scenarios.load("paper")
        base["chaser"].update(N=15, dt=dt, v_max=0.6)  # a = 1.04 m: relative to a itself
        problem = scenarios.build(base)[1]
        result = solve(problem, solver="qp:piqp")
        assert result.certified, result.reason
    # A floor, a tilted plane, and a wall normal to the last step's chord: no part of that
    # chord lies in the wall's plane, so the set's worst chord there has none (the root's
    # argument is clipped at 0).
    path = double_integrator_states(problem.x0, result.u_nominal[None], dt, MASS)[0, :, :3]
    end = path[-1] - path[-2]
    planes = (np.array([0.0, 0.0, -1.0]), np.array([0.6, 0.3, -1.0]) / np.sqrt(1.45))
    for normal in (*planes, end / np.linalg.norm(end)):
        support, a = _rtc_support(problem, result, normal)
        for hair, expected in ((-HAIR, True), (HAIR, False)):
            plane = (Halfspace(normal=normal, offset=hair - support),)
            verdict = _gate(problem, result, obstacles=plane)
            assert verdict.certified is expected, verdict.reason
            family = _excess(problem.replace(obstacles=plane), result)["obstacles"]
            assert family.absolute == pytest.approx(hair, abs=1e-12)
            assert family.relative == pytest.approx(hair / max(1.0, a), abs=1e-12)
        assert "obstacle 0" in verdict.reason


def test_an_endpoint_box_a_hair_inside_is_refused(paper):
    problem, result = paper
    end = double_integrator_states(problem.x0, result.u_nominal[None], DT, MASS)[0, -1, :3]
    off = float(np.abs(end - problem.nominal_endpoint).max())
    verdict = _gate(problem, result, delta_nom=off - 1e-6)
    assert not verdict.certified and "delta_nom" in verdict.reason
    # The residuals read the family by name: 1e-6 m over, and relative to delta_nom after the
    # 1e-9 m allowance.
    endpoint = _excess(problem.replace(delta_nom=off - 1e-6), result)["endpoint"]
    assert endpoint.absolute == pytest.approx(1e-6, rel=1e-4)
    assert endpoint.relative == pytest.approx((1e-6 - 1e-9) / (off - 1e-6), rel=1e-4)


def test_a_radius_a_hair_too_small_is_refused(paper):
    problem, result = paper
    raw = RawAnswer(
        Status.OPTIMAL, "optimal", result.u_nominal, result.R_delta * (1 - 1e-4), backend="test"
    )
    verdict = assemble(raw, Certifier(problem))
    assert not verdict.certified and "containment" in verdict.reason


def test_a_pad_the_plan_never_saw_is_refused(paper):
    problem, _ = paper
    bare = TargetSet(problem.target.points, 0.0)
    planned = solve(problem.replace(target=bare), solver="qp:piqp")
    assert planned.certified  # for the bare hull
    verdict = _gate(problem, planned)  # the certified pad is back
    assert not verdict.certified and "containment" in verdict.reason


def test_an_hcw_velocity_a_hair_below_its_worst_between_samples_is_refused():
    problem = _problem(0.05, 3.0, 10)
    result = solve(problem, solver="qp:piqp")
    assert result.certified, result.reason
    A, B = _hcw(0.05)
    worst, (k, tau, c) = worst_velocity(
        A, B, problem.x0, result.u_nominal, result.R_delta, 3.0, "per_step"
    )
    assert 0.0 < tau < 3.0
    verdict = _gate(problem, result, v_max=worst - HAIR)
    assert not verdict.certified and "v_max" in verdict.reason
    # It names the oracle's worst component and a control interval [t_j, t_j + dt] next to the
    # oracle's: the velocity is flat within the bound's conservatism over two intervals here
    # (the oracle's peak at 28.95 s, the largest certified bound in [24, 27] s).
    named = verdict.reason.split(f"(component {c}, between samples in [")[1].split("] s)")[0]
    start, end = (float(t) for t in named.split(", "))
    assert end - start == 3.0 and abs(start - 3.0 * k) <= 3.0
    # The mirror image (HCW is linear, x0 = 0: -u moves the chaser along -x(t)) breaks the
    # limit on the other side, by -v, between samples, and holds it otherwise.
    mirror = problem.replace(
        target=TargetSet(-np.asarray(problem.target.points), problem.target.pad),
        nominal_endpoint=-problem.nominal_endpoint,
        directions=-problem.directions,  # the facet containment's directions mirrored too
    )
    for v_max, expected in ((problem.v_max, True), (worst - HAIR, False)):
        raw = RawAnswer(Status.OPTIMAL, "optimal", -result.u_nominal, result.R_delta, backend="t")
        verdict = assemble(raw, Certifier(mirror.replace(v_max=v_max)))
        assert verdict.certified is expected, verdict.reason


def test_a_failed_solve_is_never_certified(paper):
    problem, result = paper
    for status in (Status.USER_LIMIT, Status.SOLVER_ERROR, Status.INFEASIBLE):
        raw = RawAnswer(status, "stopped", result.u_nominal, result.R_delta, backend="test")
        verdict = assemble(raw, Certifier(problem))
        assert verdict.status is status and not verdict.certified
        # Its point is not reported as a solution, and the backend's reason is kept.
        assert np.isnan(verdict.R_delta) and np.isnan(verdict.u_nominal).all()
        assert verdict.reason == "stopped"
    pointless = RawAnswer(Status.OPTIMAL, "no point", None, backend="test")
    verdict = assemble(pointless, Certifier(problem))
    assert not verdict.certified and np.isnan(verdict.R_delta)
    inaccurate = RawAnswer(
        Status.OPTIMAL_INACCURATE, "loose", result.u_nominal, result.R_delta, backend="test"
    )
    assert not assemble(inaccurate, Certifier(problem)).certified
    for u in (result.u_nominal[:-1], result.u_nominal[:, :2]):  # a malformed answer
        verdict = assemble(RawAnswer(Status.OPTIMAL, "ok", u, result.R_delta), Certifier(problem))
        assert verdict.status is Status.SOLVER_ERROR and not verdict.certified
        assert f"controls of shape {u.shape}" in verdict.reason


def test_a_row_that_evaluates_to_nan_refuses_the_answer(paper, monkeypatch):
    """Fail closed on a numerical failure in one family alone: the containment row is last,
    and ``max`` over rows skips a NaN that does not come first (the mutation audit's note)."""
    problem, result = paper
    certifier = Certifier(problem)
    assert _gate(problem, result).certified
    monkeypatch.setattr(
        type(certifier.target_rows), "check", lambda self, *a: (float("nan"), "a NaN support")
    )
    raw = RawAnswer(Status.OPTIMAL, "optimal", result.u_nominal, result.R_delta, backend="test")
    verdict = assemble(raw, certifier)
    assert not verdict.certified and "a NaN support" in verdict.reason


def test_the_gate_checks_the_values_in_force(paper):
    """A re-solve passes its target and nominal endpoint (or a problem carrying them): the
    gate checks the answer against those, not the ones the certifier was built with."""
    problem, result = paper
    raw = RawAnswer(Status.OPTIMAL, "optimal", result.u_nominal, result.R_delta, backend="test")
    certifier = Certifier(problem)
    moved = TargetSet(
        np.asarray(problem.target.points) + np.array([0.0, 0.05, 0.0]), problem.target.pad
    )
    verdict = assemble(raw, certifier, problem=problem.replace(target=moved))
    assert not verdict.certified and "containment" in verdict.reason
    shifted = problem.nominal_endpoint + 2.0 * problem.delta_nom
    verdict = assemble(raw, certifier, endpoint=shifted)
    assert not verdict.certified and "delta_nom" in verdict.reason
    assert assemble(raw, certifier, problem=problem).certified


def test_the_result_holds_the_sets_trajectories(paper):
    """``rollouts[j]`` is the motion under ``u* + R S_j`` (constant offsets along the
    directions), by the closed-form double integrator; controls given as lists come back as
    float arrays."""
    problem, result = paper
    u, R = result.u_nominal, result.R_delta
    raw = RawAnswer(Status.OPTIMAL, "optimal", u.tolist(), R, backend="test")
    verdict = assemble(raw, Certifier(problem))
    assert verdict.certified and verdict.recheck_slack <= 0.0
    assert verdict.u_nominal.dtype == float
    zero = RawAnswer(Status.OPTIMAL, "optimal", np.zeros(u.shape, dtype=int), 0.0, backend="test")
    assert assemble(zero, Certifier(problem)).u_nominal.dtype == float
    S = problem.directions
    truth = double_integrator_states(problem.x0, u[None] + R * S[:, None, :], DT, MASS)
    assert np.abs(verdict.rollouts - truth).max() <= 1e-9
    assert (
        np.abs(verdict.x_nominal - double_integrator_states(problem.x0, u[None], DT, MASS)[0]).max()
        <= 1e-9
    )


def test_constant_offsets_are_rechecked_as_constant():
    """A Certifier built from the problem alone re-checks one offset for all steps: an HCW
    answer whose v_max sits just above its worst case for one offset (but below the per-step
    set's worst case, a larger set) is certified."""
    problem = _problem(0.05, 3.0, 10, "constant")
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.certified, result.reason
    A, B = _hcw(0.05)
    u, R = result.u_nominal, result.R_delta
    worst, _ = worst_velocity(A, B, problem.x0, u, R, 3.0, "constant")
    per_step, _ = worst_velocity(A, B, problem.x0, u, R, 3.0, "per_step")
    v_max = worst + 2e-4 * problem.v_max  # above the certified bound's measured conservatism
    assert per_step > v_max
    assert _gate(problem, result, v_max=v_max).certified

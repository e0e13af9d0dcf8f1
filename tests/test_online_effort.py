"""The effort of the closed loop: the stop rule waits for a miss bound within ``delta_nom``, and
the final offset may spend the miss budget (``rgocp.online.loop`` step 3 (a') and (a'')).

Checked by independent simulation: the true chaser disturbed by the adversary or at a corner of
its bound and integrated by scipy ``solve_ivp``, the truth's grasp point from ``solve_ivp``, the
final offset's endpoint simulated by an exact zero-order hold of the test's own.
"""

import copy

import numpy as np
import pytest
from scipy.linalg import expm

from rgocp.online import monte_carlo, online_from_scenario, reach_point
from rgocp.scenario import load, target_body

BOUNDS = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4, "delay": 0.5}
LOSSES = {"drop": 0.1, "late": 0.1, "delay": 0.5, "chaser_drop": 0.1, "chaser_late": 0.1}


def _zoh(dynamics, dt):
    """The exact zero-order hold of ``x' = A x + B u`` over ``dt`` (its own ``expm``)."""
    A, B = dynamics.A, dynamics.B
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    F = expm(block * dt)
    return F[:n, :n], F[:n, n:]


def _endpoint(Ad, Bd, x, controls, positions):
    for u in controls:
        x = Ad @ x + Bd @ u
    return x[positions]


@pytest.fixture(scope="module")
def budget():
    scenario = load({"online": {**BOUNDS, "miss_budget": 0.05}})
    body, ball = target_body(scenario)
    return scenario, online_from_scenario(scenario), body, ball


@pytest.mark.slow
def test_spending_the_miss_budget_keeps_the_guarantee(budget):
    """The chaser by ``solve_ivp`` under the adversary and at a corner, measurements lost and
    late: every step keeps the guarantee, the true miss is within its bound and the bound
    within the budget; the final offset moved the endpoint (the budget was spent)."""
    _, online, body, ball = budget
    reports = monte_carlo(
        online, body, ball, 2, seed=7, method="solve_ivp", disturbances=("adversarial", "corner"),
        **LOSSES,
    )  # fmt: skip
    p = online.problem
    Ad, Bd = _zoh(p.dynamics, p.dt)
    moved = []
    for r in reports:
        assert r.run.model_violation is None and all(r.guaranteed) and all(r.in_set)
        assert all(s.mode != "kept_final" for s in r.run.steps)
        assert r.speed_excess <= 0.0
        assert np.abs(r.run.controls).max() <= p.u_max
        assert r.miss_m <= r.run.tolerance_m <= online.miss_budget
        # The final offset's endpoint against the nearest point to the estimate, simulated.
        final = r.run.steps[r.run.last_final]  # the final plan in force at the end
        plan, k = final.plan, final.k
        applied = r.run.controls[k:]
        z = _endpoint(Ad, Bd, final.reference, applied, online.pos)
        rel = plan.offset_start - (k - plan.start)
        tail = plan.u[k - plan.start :]
        end = _endpoint(Ad, Bd, final.reference, tail, online.pos)
        G = np.empty((3, 3))
        for i in range(3):
            unit = np.zeros_like(tail)
            unit[rel:, i] = 1.0
            G[:, i] = _endpoint(Ad, Bd, np.zeros(6), unit, online.pos)
        z0 = end + plan.R * G @ reach_point(G, plan.R, final.estimate - end)
        moved.append(float(np.linalg.norm(z - z0)))
        # What the offset moved is within the room the bound left.
        assert moved[-1] <= online.miss_budget - (r.run.tolerance_m - moved[-1]) + 1e-9
    assert max(moved) > 1e-3  # millimetres of the budget were spent


def test_the_final_offset_spends_less_within_its_room(budget):
    """``_final_offset`` with room: within the unit ball, its endpoint within the room of the
    nearest point's (simulated), it reports exactly that distance, and the tail spends no more
    than with the nearest point; more room spends less. Without room it is the nearest point."""
    _, online, body, ball = budget
    (report,) = monte_carlo(online, body, ball, 1, seed=3)
    p = online.problem
    Ad, Bd = _zoh(p.dynamics, p.dt)
    step = next(s for s in report.run.steps if s.mode == "replan" and s.k >= 15)
    plan, k, x = step.plan, step.k, step.reference
    tail = plan.u[k - plan.start :]
    rel = plan.offset_start

    def spend_and_end(s):
        controls = tail.copy()
        controls[rel:] += plan.R * s
        return float(np.sum(controls**2)), _endpoint(Ad, Bd, x, controls, online.pos)

    s0 = online._final_offset(plan, k, step.estimate, x)
    cost0, z0 = spend_and_end(s0)
    assert np.allclose(online._final_offset(plan, k, step.estimate, x, 0.0, True)[0], s0)
    costs = []
    for room in (0.002, 0.01, 0.03):
        s, shift = online._final_offset(plan, k, step.estimate, x, room, True)
        cost, z = spend_and_end(s)
        assert np.linalg.norm(s) <= 1.0 + 1e-12
        assert abs(np.linalg.norm(z - z0) - shift) <= 1e-9 and shift <= room
        assert cost <= cost0 + 1e-12
        costs.append(cost)
    assert costs[0] > costs[1] > costs[2]  # the room is spent on effort
    assert costs[-1] < cost0 - 1e-3


def test_the_stop_rule_waits_for_a_miss_bound_within_delta_nom():
    """HCW at n = 0.04 rad/s: the stop rule's test held at t = 2 s already, where a final plan's
    miss bound was 113 mm and the run missed by 54 mm (more than ``delta_nom``); it now goes
    final only where the bound is within ``delta_nom``. The chaser by the harness's exact
    zero-order hold (``expm`` of the continuous model), disturbed at a corner of its bound."""
    scenario = copy.deepcopy(load({"online": BOUNDS}))
    scenario["chaser"].update(model="hcw", mean_motion=0.04)
    online = online_from_scenario(scenario)
    body, ball = target_body(scenario)
    (report,) = monte_carlo(online, body, ball, 1, seed=0, **LOSSES)
    p = online.problem
    final = report.run.steps[report.run.final_step]
    assert final.mode == "final" and "offset towards the estimate" in final.why
    assert final.t > 2.0  # the old rule's stop
    assert report.run.model_violation is None and all(report.guaranteed)
    assert all(s.mode != "kept_final" for s in report.run.steps)
    assert report.speed_excess <= 0.0
    assert report.miss_m <= report.run.tolerance_m <= p.delta_nom
    # Every earlier cycle committed: the bound a final plan would have had there was larger.
    assert all(s.mode == "replan" for s in report.run.steps[: report.run.final_step])


def test_the_committed_nominal_aims_at_the_estimate():
    """Every committing re-plan's nominal endpoint, simulated from its reference, lies within
    ``commit_box`` of the estimate in every component; with the box off the committed nominal
    rides farther out (the check can fail). Whether the box spends less on one run is not a
    property: the stop and budget rules are discontinuous, and a rounding-level change in the
    tube flipped it (over 200 runs the box was neutral, BENCHMARKS.md)."""
    scenario = load({"online": BOUNDS})
    body, ball = target_body(scenario)
    farthest = {}
    for box in (0.01, 0.0):
        online = online_from_scenario(scenario, commit_box=box)
        (report,) = monte_carlo(online, body, ball, 1, seed=0, **LOSSES)
        p = online.problem
        Ad, Bd = _zoh(p.dynamics, p.dt)
        assert all(report.guaranteed) and report.miss_m <= report.run.tolerance_m
        gaps = []
        for step in report.run.steps:
            if step.mode != "replan":
                continue
            end = _endpoint(Ad, Bd, step.reference, step.plan.u, online.pos)
            gaps.append(float(np.abs(end - step.estimate).max()))
        farthest[box] = max(gaps)
    assert farthest[0.01] <= 0.01 + 1e-9
    assert farthest[0.0] > 0.03


def _offset_in_force(plan, controls, k):
    """The constant offset ``R s`` a final plan applies at step ``k``, read off the applied
    controls (not the loop's record)."""
    return controls[k] - plan.u[k - plan.start]


def test_final_again_spends_less_and_keeps_the_guarantee(budget):
    """Step 3 (e): after the final plan the loop re-plans final and takes the re-plan only
    where its controls to go cost less. Against the same runs without it (the same truth,
    noise and decisions up to the stop): the controls before the first re-final are the same,
    each re-final's controls to go (applied, read off the record) cost less than the plan in
    force's tail with its offset (rebuilt from the applied controls), the effort is lower,
    and the harness's independent check holds at every step, the miss within its bound and
    the bound within the budget; the last plan's endpoint (simulated by the test's own
    zero-order hold) is within the room of the nearest point of its own reach."""
    scenario, _, body, ball = budget
    # Both loops fresh: a loop's programs keep their solver's state from earlier solves, and
    # the same decisions up to the stop are compared exactly.
    online = online_from_scenario(scenario)
    alone = online_from_scenario(scenario, final_again=False)
    options = {**LOSSES, "disturbances": ("aim_miss", "corner", "adversarial")}
    again = monte_carlo(online, body, ball, 3, seed=0, **options)
    once = monte_carlo(alone, body, ball, 3, seed=0, **options)
    p = online.problem
    Ad, Bd = _zoh(p.dynamics, p.dt)
    replaced = 0
    for r, s in zip(again, once, strict=True):
        assert r.run.model_violation is None and all(r.guaranteed) and all(r.in_set)
        assert all(step.mode != "kept_final" for step in r.run.steps)
        assert r.speed_excess <= 0.0 and np.abs(r.run.controls).max() <= p.u_max
        assert r.miss_m <= r.run.tolerance_m <= online.miss_budget
        assert s.run.last_final == s.run.final_step and not s.run.kept
        stop = r.run.steps[r.run.final_step]
        assert stop.k == s.run.steps[s.run.final_step].k
        finals = [i for i, step in enumerate(r.run.steps) if i > r.run.final_step]
        assert all(r.run.steps[i].mode == "final" for i in finals)
        first = r.run.steps[finals[0]].k if finals else p.N
        assert np.array_equal(r.run.controls[:first], s.run.controls[:first])
        before = stop
        for i in finals:
            step = r.run.steps[i]
            k = step.k
            old = before.plan.u[k - before.plan.start :] + _offset_in_force(
                before.plan, r.run.controls, k - 1
            )
            assert np.sum(r.run.controls[k:] ** 2) < np.sum(old**2)
            before = step
            replaced += 1
        assert r.run.effort <= s.run.effort + 1e-12
        if finals:
            assert r.run.effort < s.run.effort
        # The last final plan: its applied offset is constant, within R, and its endpoint
        # within the room of the nearest point of its reach to its estimate.
        last = r.run.steps[r.run.last_final]
        plan, k = last.plan, last.k
        offset = r.run.controls[k:] - plan.u
        assert np.allclose(offset, offset[0], atol=1e-15)
        assert np.linalg.norm(offset[0]) <= plan.R * (1 + 1e-12)
        end = _endpoint(Ad, Bd, last.reference, plan.u, online.pos)
        G = np.empty((3, 3))
        for c in range(3):
            unit = np.zeros_like(plan.u)
            unit[:, c] = 1.0
            G[:, c] = _endpoint(Ad, Bd, np.zeros(6), unit, online.pos)
        z0 = end + plan.R * G @ reach_point(G, plan.R, last.estimate - end)
        z = _endpoint(Ad, Bd, last.reference, r.run.controls[k:], online.pos)
        moved = float(np.linalg.norm(z - z0))
        assert moved <= online.miss_budget - (r.run.tolerance_m - moved) + 1e-9
        # The bound less that move is at least the target's own: the grasp point's chord of
        # the measurement's orientation error (the drift to T_f only adds to it).
        chord = 2 * np.linalg.norm(online.grasp_point) * np.sin(online.model.eps_R / 2)
        assert r.run.tolerance_m - moved >= chord
        # The cycle that kept the plan in force is recorded beside the steps; none after it.
        assert len(r.run.kept) <= 1
        assert all(c.mode == "kept" and c.k > r.run.steps[-1].k for c in r.run.kept)
    assert replaced >= 2  # re-finals happened

"""HCW's recursive step: the rows between samples do not move with the start state.

The programs of the online loop take their a-priori curvature allowance between samples from one
state bound for the whole run (``OnlineInterception.state_bound``), so the committing plan's
tail, moved by the next chaser measurement, meets the next final program's rows between samples
as it meets them at the samples (the room of the tightening). Checked on the rows themselves:
the allowance of programs built from far-apart start states, and the tail of every committing
plan of a disturbed HCW run against the next final program's rows.
"""

import copy
import dataclasses

import numpy as np
import pytest

from rgocp.ocp.between_samples import interval_grid, prior_bounds
from rgocp.ocp.control_set import OffsetResponse, discrete_model
from rgocp.ocp.limits import limit_rows
from rgocp.online import monte_carlo, online_from_scenario
from rgocp.scenario import load, target_body

BOUNDS = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4, "delay": 0.5}


@pytest.fixture(scope="module")
def hcw():
    scenario = copy.deepcopy(load("paper"))
    scenario["chaser"].update(model="hcw", mean_motion=0.02)
    scenario["online"].update(BOUNDS)
    body, ball = target_body(scenario)
    return online_from_scenario(scenario), body, ball


def _allowance(problem):
    """``Q_c`` and the a-priori allowance ``(a, b)`` (``M <= a + b R``, times ``h^2 / 8``)."""
    A, B, _ = discrete_model(problem)
    response = OffsetResponse(A, B, problem.offsets, problem.offset_start)
    grid = interval_grid(problem, response)
    return problem.dt / grid.h, grid.prior_allowance(*prior_bounds(problem))


def test_the_allowance_between_samples_is_the_same_from_every_start(hcw):
    """A committing program (21 steps, offsets from step 1) and the final programs of its tail
    (20 steps) built from its start and from one 5 m away: the same grid and allowance."""
    online, _, _ = hcw
    p0 = online.problem
    far = p0.x0.copy()
    far[:3] += 5.0
    cases = ((21, 1, p0.x0), (20, 0, p0.x0), (20, 0, far))
    found = {}
    for bound in (online.state_bound, None):
        for n, start, x0 in cases:
            limits = online.limits_for(n, start)
            changes = {k: limits[k] for k in ("v_max", "state_upper", "state_lower") if k in limits}
            problem = dataclasses.replace(
                p0, N=n, x0=x0, offset_start=start, state_bound=bound, **changes
            )
            found[(bound is None, n, x0 is far)] = _allowance(problem)
    (Q, (a, b)), rest = found[(False, 21, False)], [found[(False, 20, f)] for f in (False, True)]
    assert a.min() > 0 and b.min() > 0
    for Q2, (a2, b2) in rest:
        assert (
            np.array_equal(Q2, Q)
            and np.array_equal(a2, a)
            and np.allclose(b2, b, rtol=1e-12, atol=0)
        )
    # Without the loop's bound the allowance grows with the start's distance (the check can
    # fail): a tail on its row would not meet the row of a program built from farther away.
    assert np.all(found[(True, 20, True)][1][0] > found[(True, 20, False)][1][0])


def _excess_between_samples(program, x0, u, R):
    """The largest excess of ``program``'s rows between samples at the plan ``(x0, u, R)``."""
    p = program.problem
    A, B, _ = discrete_model(p)
    x = [np.asarray(x0, dtype=float)]
    for uk in u:
        x.append(A[0] @ x[-1] + B[0] @ uk)
    x = np.array(x)
    table = limit_rows(p, program.qp.response if hasattr(program, "qp") else program.response)
    rows = table.X @ x.ravel() + table.U @ np.ravel(u) + R * table.radius - table.bound
    return float(rows[table.between].max())


def test_every_committing_tail_meets_the_next_final_programs_rows(hcw):
    online, body, ball = hcw
    reports = monte_carlo(
        online, body, ball, 1, seed=4, drop=0.1, late=0.1, delay=0.5, chaser_drop=0.2,
        chaser_late=0.2, disturbances=("adversarial",),
    )  # fmt: skip
    checked, closest = 0, -np.inf
    for r in reports:
        assert all(r.guaranteed) and r.speed_excess <= 0
        assert all(s.mode != "kept_final" for s in r.run.steps)
        for before, step in zip(r.run.steps, r.run.steps[1:], strict=False):
            if before.mode != "replan":
                continue
            plan, k, j = before.plan, step.k, step.bounds["age_bucket"]
            n = online.problem.N - k
            program = online._program(n, 0, step.reference, plan.target, plan.endpoint, j)
            excess = _excess_between_samples(program, step.reference, plan.u[k - plan.start :],
                                             plan.R)  # fmt: skip
            assert excess <= 1e-12
            closest = max(closest, excess)
            checked += 1
    assert checked >= 5
    assert closest > -0.05 * online.problem.v_max  # rows near their limit were checked


def test_a_bad_state_bound_is_named(hcw):
    from rgocp.errors import InvalidInputError

    p0 = hcw[0].problem
    for bad in (np.ones(5), -np.ones(6)):
        with pytest.raises(InvalidInputError, match="`state_bound` to have shape"):
            dataclasses.replace(p0, state_bound=bad)


def test_the_harness_takes_the_largest_witness_of_the_moved_truth_exactly():
    """``max |a + M d|`` over ``|d| <= rho`` against a dense sphere of ``d``: never below it, and
    where ``M`` is not isotropic below the triangle bound the check used before."""
    from rgocp.online.simulate import _largest_norm

    rng = np.random.default_rng(0)
    d = rng.normal(size=(40000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for M in (np.diag([30.0, 3.0, 1.0]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0], np.eye(3)):
        for a in (rng.normal(size=3), np.zeros(3), np.array([0.0, 0.0, 1e-3])):
            rho = 0.05
            exact = _largest_norm(a, M, rho)
            sampled = np.linalg.norm(a + rho * d @ M.T, axis=1).max()
            assert sampled <= exact * (1 + 1e-12) and exact <= sampled * (1 + 1e-3)
            assert exact <= np.linalg.norm(a) + rho * np.linalg.norm(M, 2) * (1 + 1e-12)
    a = np.array([1.0, 0.0, 0.0])
    M = np.diag([1.0, 10.0, 1.0])
    assert _largest_norm(a, M, 0.1) < np.linalg.norm(a) + 0.1 * 10 - 1e-3  # the triangle: loose

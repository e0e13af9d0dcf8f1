"""The condensed re-plan QP (DAQP, rgocp.online.condensed): the same program as PIQP's, every
answer through the exact re-check, and the loop's guarantee checked by independent simulation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgocp.errors import InvalidInputError
from rgocp.ocp import QPRGOCP
from rgocp.online import monte_carlo, online_from_scenario
from rgocp.online.condensed import CondensedQP
from rgocp.online.loop import PIQP_SETTINGS, QP_DIRECTIONS
from rgocp.scenario import load, target_body
from rgocp.status import Status


@pytest.fixture(scope="module")
def facets_problem():
    """The online loop's re-plan program of the paper's scenario (its QP form)."""
    problem = online_from_scenario(load("paper")).problem
    return dataclasses.replace(problem, containment="facets", directions=QP_DIRECTIONS)


def test_the_condensed_program_has_piqps_optimum_and_is_certified(facets_problem):
    """Same feasible set, same strictly convex cost in (u, R): the optimum agrees with PIQP's
    to PIQP's accuracy, from several initial states, each answer certified by the re-check."""
    condensed = CondensedQP(facets_problem, solver="qp:daqp")
    full = QPRGOCP(facets_problem, solver="qp:piqp", **PIQP_SETTINGS)
    rng = np.random.default_rng(2)
    for trial in range(4):
        x0 = facets_problem.x0 + (0.0 if trial == 0 else 0.02) * rng.normal(size=6)
        a, b = condensed.solve(x0=x0), full.solve(x0=x0)
        assert a.status == b.status == Status.OPTIMAL, (a.reason, b.reason)
        assert a.certified and b.certified and a.backend == "qp:daqp"
        assert np.abs(a.u_nominal - b.u_nominal).max() < 1e-5
        assert abs(a.R_delta - b.R_delta) < 1e-6
        assert a.cost <= b.cost + 1e-9  # the active-set optimum, PIQP's within its tolerance
        # The states of step 1 are the controls' rollout of the planning model.
        assert np.allclose(condensed.answer.x[0], x0, atol=1e-12)
        assert np.allclose(condensed.answer.x, a.x_nominal, atol=1e-9)


def test_an_infeasible_start_is_reported_infeasible_not_certified(facets_problem):
    """A start far beyond the reach: DAQP's infeasibility becomes the status; no plan."""
    condensed = CondensedQP(facets_problem, solver="qp:daqp")
    far = facets_problem.x0.copy()
    far[:3] += 50.0
    result = condensed.solve(x0=far)
    assert result.status is Status.INFEASIBLE and not result.certified
    assert result.status == QPRGOCP(facets_problem, solver="qp:piqp").solve(x0=far).status


def test_a_wrong_answer_is_refused_by_the_recheck(facets_problem, monkeypatch):
    """The gate, not DAQP's word, certifies: a point moved off the optimum beyond the control
    box comes back refused (not optimal) although DAQP reported success."""
    condensed = CondensedQP(facets_problem, solver="qp:daqp")
    assert condensed.solve().certified
    model = condensed._daqp

    class Broken:
        def update(self, **vectors):
            return model.update(**vectors)

        def solve(self):
            f, fval, flag, info = model.solve()
            f = f.copy()
            f[:-1] += 2 * facets_problem.u_max  # every control beyond its bound
            return f, fval, flag, info

    monkeypatch.setattr(condensed, "_daqp", Broken())
    result = condensed.solve()
    assert not result.certified


def test_the_sampled_containment_is_refused(facets_problem):
    sampled = dataclasses.replace(facets_problem, containment="sampled")
    with pytest.raises(InvalidInputError, match="facet"):
        CondensedQP(sampled, solver="qp:daqp")


@pytest.mark.slow
def test_the_loop_with_the_condensed_qp_keeps_the_guarantee():
    """The online loop on qp:daqp: every step's plan reaches the truth (the harness's own
    simulation and witness), no fallback, every miss within its tolerance."""
    scenario = load("paper")
    scenario["online"].update(solver="qp:daqp", w_max=1e-4, chaser_eps_position=1e-3,
                              chaser_eps_velocity=1e-4)  # fmt: skip
    online = online_from_scenario(scenario)
    body, ball = target_body(scenario)
    reports = monte_carlo(online, body, ball, 3, seed=2, corner_fraction=0.5, drop=0.1, late=0.1)
    for r in reports:
        assert r.run.model_violation is None
        assert all(r.guaranteed) and all(r.in_set)
        assert "kept_final" not in {s.mode for s in r.run.steps}
        assert r.miss_m <= r.run.tolerance_m <= online.problem.delta_nom
    assert all(isinstance(p, CondensedQP) for p in online.programs.values())

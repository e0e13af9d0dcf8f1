"""``containment="auto"`` (the default): the facet form, and the exact form where the facet
program's restriction left its answer uncertified, on every path: :func:`rgocp.ocp.solve`, every
program :func:`rgocp.ocp.make_solver` returns (re-solves included), the online loop's programs
and the linear SCP (:mod:`rgocp.ocp.resolve`, :meth:`rgocp.ocp.scp.SCPRGOCP.solve`); an
explicit ``"facets"`` is never switched (issue 19: no silent override, one record).

The pinned case is the fuzz test's example (``test_fuzz``): the facet program is proved
infeasible, the RG-OCP's necessary conditions are not, and their answer fails the exact
re-check. Every solve here runs the real solvers; a certified answer is checked by simulation
(:func:`rgocp.verify.verify`, the fuzz test's check), not by the gate that certified it.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from test_false_infeasible import _per_step_point
from test_infeasible_claim import LOOSE, _problem

from rgocp.cli import main
from rgocp.ocp import make_solver, solve
from rgocp.ocp.problem import Halfspace
from rgocp.results import read_result, result_document, write_result
from rgocp.scenario import build, dump_toml, load, target_body
from rgocp.status import Status
from rgocp.verify import verify
from rgocp.verify_document import verify_document

#: The fuzz test's pinned example (orientation radius 0.25 rad, world rate, u_max 0.25 N,
#: v_max 0.1015625 m/s, N 10).
PINNED_TARGET = {"orientation_radius": 0.25, "omega_frame": "world", "center": [3.0, 0.0, 0.0]}
PINNED_CHASER = {"mass": 10.0, "u_max": 0.25, "v_max": 0.1015625, "N": 10, "dt": 3.0}


def _pinned(containment: str | None) -> dict:
    """The pinned scenario, resolved; ``containment`` None leaves the default ("auto")."""
    data = load("paper")
    data["target"].update(PINNED_TARGET, samples=300)
    data["chaser"].update(PINNED_CHASER, directions=12)
    if containment is not None:
        data["chaser"]["containment"] = containment
    return load(data)


@pytest.fixture(scope="module")
def pinned():
    """The pinned scenario with the default containment, its tube, problem and result."""
    scenario = _pinned(None)
    tube, problem = build(scenario)
    return scenario, tube, problem, solve(problem)


def test_the_default_is_auto_and_poses_facets(pinned):
    scenario, _, problem, _ = pinned
    assert scenario["chaser"]["containment"] == "auto"
    assert problem.containment == "facets" and problem.auto_containment


def test_auto_certifies_the_pinned_scenario_in_the_exact_form(pinned):
    """The switched answer is the exact form's own (the same controls and radius as
    ``containment="exact"`` asked), its reason keeps the facet attempt's status and why, and
    simulation confirms it."""
    scenario, tube, problem, result = pinned
    assert result.status is Status.OPTIMAL and result.certified, result.reason
    assert result.containment == "exact"
    assert "containment='auto' switched to 'exact'" in result.reason
    assert "the facet form's answer was inaccurate" in result.reason
    assert "its facet containment (inner to the reach)" in result.reason
    exact = solve(problem.replace(containment="exact"))
    assert exact.certified and exact.containment == "exact"
    assert np.allclose(result.u_nominal, exact.u_nominal, rtol=0.0, atol=1e-12)
    assert result.R_delta == pytest.approx(exact.R_delta, rel=1e-12)
    body, ball = target_body(scenario)
    report = verify(
        tube, body, ball, problem, result, samples=500, controls=100, lp_samples=10, points=10
    )
    assert report.verified, report.format()


def test_explicit_facets_is_not_switched():
    """The same scenario with ``containment = "facets"`` asked: today's answer, uncertified,
    with the hint."""
    _, problem = build(_pinned("facets"))
    assert not problem.auto_containment
    result = solve(problem)
    assert result.status is Status.OPTIMAL_INACCURATE and not result.certified
    assert result.containment == "facets"
    assert "try containment='exact'" in result.reason and "switched" not in result.reason
    built = make_solver(problem, "cvxpy:clarabel")
    assert built.exact_form is None
    again = built.solve()
    assert (
        again.containment == "facets" and not again.certified and "exact form" not in again.reason
    )


@pytest.mark.parametrize(
    ("backend", "exact_backend"),
    [("qp:piqp", "conic:clarabel"), ("cvxpy:clarabel", "cvxpy:clarabel")],
)
def test_a_built_program_switches_as_solve_does(pinned, backend, exact_backend):
    """``make_solver(...).solve()`` (the benchmarks', the online loop's, a user's re-solve): the
    exact form's answer, from the backend's own family where it takes the exact form, else from
    ``conic:clarabel`` (the QP family takes none), said once; main returned the facet answer,
    uncertified. A re-solve with a moved state is switched with the values in force."""
    scenario, tube, problem, _ = pinned
    program = make_solver(problem, backend)
    result = program.solve()
    assert result.status is Status.OPTIMAL and result.certified, result.reason
    assert result.containment == "exact" and result.backend == exact_backend
    assert result.reason.count("containment='auto' switched to 'exact'") == 1
    assert (" with conic:clarabel (" in result.reason) is (backend != exact_backend)
    exact = make_solver(problem.replace(containment="exact"), exact_backend).solve()
    assert np.allclose(result.u_nominal, exact.u_nominal, rtol=0.0, atol=1e-12)
    body, ball = target_body(scenario)
    report = verify(tube, body, ball, problem, result, samples=300, controls=50, lp_samples=5)
    assert report.verified, report.format()
    moved = problem.x0 + np.array([-0.01, 0.0, 0.0, 0.0, 0.0, 0.0])  # still restricted
    again = program.solve(x0=moved)
    assert again.certified and again.containment == "exact", again.reason
    assert np.array_equal(again.x_nominal[0], moved)
    fresh = make_solver(problem.replace(containment="exact", x0=moved), exact_backend).solve()
    assert again.R_delta == pytest.approx(fresh.R_delta, rel=1e-6)


def test_the_switched_time_counts_both_attempts(pinned, monkeypatch):
    """Each attempt slowed by 0.3 s: the switched result's total holds both (main's
    ``_exact_instead`` counted both too, but only through ``solve``)."""
    import time

    import rgocp.ocp.resolve as resolve

    relax = resolve.relax
    monkeypatch.setattr(resolve, "relax", lambda *a, **k: (time.sleep(0.3), relax(*a, **k))[1])
    program = make_solver(pinned[2], "qp:piqp")
    build = program.exact_form
    program.exact_form = lambda p: (time.sleep(0.3), build(p))[1]
    result = program.solve()
    assert result.containment == "exact" and result.certified
    assert result.timings_ms["total"] >= 600.0
    assert result.timings_ms["total"] >= result.timings_ms["build"] + 600.0 - 1e-9


def test_a_certified_or_proved_solve_builds_no_exact_form(paper_problem):
    """A feasible cycle pays nothing for "auto": the paper's problem certifies on facets, and
    a proved-infeasible problem is not re-solved; the exact form's builder is never called."""
    calls = []
    program = make_solver(paper_problem, "qp:piqp")
    program.exact_form = calls.append
    assert program.solve().certified and program.solve(x0=paper_problem.x0 + 0.001).certified
    blocked = _problem(0.05, 3.0, 10, v_max=0.02).replace(u_max=LOOSE)
    refused = make_solver(blocked, "cvxpy:clarabel")
    refused.exact_form = calls.append
    assert refused.solve().status is Status.INFEASIBLE
    assert calls == []


def test_the_online_loop_switches_its_initial_plan():
    """The pinned scenario online with ``cvxpy:clarabel`` (12 directions, as the scenario asks):
    the initial plan is the exact form's, certified; main's loop gave the facet answer."""
    from rgocp.online.simulate import online_from_scenario

    data = _pinned(None)
    data["online"].update(period=6.0, solver="cvxpy:clarabel")
    online = online_from_scenario(load(data))
    plan = online.open_loop()
    assert plan.certified and plan.containment == "exact", plan.reason
    assert plan.reason.count("containment='auto' switched to 'exact'") == 1


def test_the_online_loops_condensed_qp_tries_the_exact_form():
    """The default ``qp:daqp`` loop (256 facet directions) at ``v_max`` 0.099 m/s: the facet
    plan is restricted, ``conic:clarabel``'s exact plan (per-step offsets held constant) is not
    certified either, so the facet plan stands and its reason says what the exact form gave;
    main's loop never tried it."""
    from rgocp.online.simulate import online_from_scenario

    data = _pinned(None)
    data["chaser"]["v_max"] = 0.099
    data["online"]["period"] = 6.0
    plan = online_from_scenario(load(data)).open_loop()
    assert plan.containment == "facets" and plan.backend == "qp:daqp" and not plan.certified
    assert plan.reason.count("containment='auto' tried the exact form too: ") == 1


def _with_obstacle(problem):
    """A floor 50 m away: the SCP path (method "auto" with an obstacle), no row it binds."""
    return problem.replace(obstacles=(Halfspace((0.0, 0.0, 1.0), -50.0),))


def test_the_linear_scp_switches_with_an_obstacle(pinned):
    """``method="auto"`` takes the SCP with an obstacle: its facet run ends with no certified
    answer and no proof, so the exact run follows, certified and checked by simulation; main
    returned the facet run's solver error. The explicit facets run is that error still."""
    scenario, tube, problem, _ = pinned
    auto = _with_obstacle(problem)
    result = solve(auto)
    assert result.method == "scp" and result.certified, result.reason
    assert result.containment == "exact"
    assert result.reason.count("containment='auto' switched to 'exact'") == 1
    body, ball = target_body(scenario)
    report = verify(tube, body, ball, auto, result, samples=300, controls=50, lp_samples=5)
    assert report.verified, report.format()
    plain = solve(auto.replace(containment="facets"))
    assert plain.method == "scp" and not plain.certified and plain.containment == "facets"
    assert "exact form" not in plain.reason and "switched" not in plain.reason


def test_a_proved_infeasible_scp_is_not_re_solved(monkeypatch):
    """Nothing reaches the target (``v_max`` 0.02 m/s): the SCP's start proves it, and the exact
    run is never tried."""
    import rgocp.ocp.scp as scp

    def fail(self):
        pytest.fail("the exact run was tried")

    monkeypatch.setattr(scp.SCPRGOCP, "_solve_exact", fail, raising=False)
    blocked = _with_obstacle(_problem(0.05, 3.0, 10, v_max=0.02).replace(u_max=LOOSE))
    assert blocked.auto_containment
    result = solve(blocked, "scp")
    assert result.status is Status.INFEASIBLE and result.containment == "facets"


def test_a_nonlinear_scp_says_which_form_it_posed():
    """The drag chaser (test_scp_infeasible_claim): its formulations pose their own form, so
    "auto" (or "facets") asked is said in the reason, never switched silently."""
    from test_scp_infeasible_claim import _braking

    for asked in ("auto", "facets"):
        result = solve(_braking(2.0).replace(containment=asked), "scp")
        assert f"containment {asked!r} asked: the certified formulation poses its own" in (
            result.reason
        )
    sampled = solve(_braking(2.0).replace(containment="sampled"), "scp")
    assert "asked: the" not in sampled.reason
    # per-step offsets asked of the certified formulation, which proves constant ones only: a
    # weaker guarantee than asked, said in the reason
    _, drag = build(load("drag"))
    per_step = solve(drag.replace(offsets="per_step"), "scp")
    assert per_step.certified and per_step.offsets == "constant"
    assert "offsets 'per_step' asked: the certified formulation proves 'constant'" in (
        per_step.reason
    )


def test_the_switch_has_one_record_in_result_json(pinned, tmp_path):
    """result.json: the containment field, the scenario's key and one note say "exact", the
    reason is the result's; the document verifies; the explicit form's document has no note."""
    scenario, tube, problem, result = pinned
    path = write_result(
        tmp_path / "result.json", result_document(scenario, tube, problem, result, 0)
    )
    doc = read_result(path)
    assert doc["containment"] == result.containment == "exact"
    assert doc["scenario"]["chaser"]["containment"] == "exact"
    assert doc["reason"] == result.reason and doc["certified"] is True
    notes = [n for n in doc["notes"] if "containment" in n]
    assert len(notes) == len(doc["notes"]) == 1
    assert notes[0].startswith("chaser.containment = 'exact' (the scenario asks 'auto')")
    report = verify_document(doc, samples=500, controls=100, lp_samples=10)
    assert report.verified, report.format()
    plain_scenario = _pinned("facets")
    plain_tube, plain = build(plain_scenario)
    plain_doc = result_document(plain_scenario, plain_tube, plain, solve(plain), 0)
    assert plain_doc["notes"] == [] and plain_doc["containment"] == "facets"


def test_a_named_qp_backend_has_one_note_too(pinned):
    """``solver.solver = "qp:piqp"`` switched to ``conic:clarabel``: the containment's note names
    the backend, so no second note says the backend changed (main did not switch at all)."""
    scenario, tube, problem, _ = pinned
    asked = {**scenario, "solver": {**scenario["solver"], "solver": "qp:piqp"}}
    result = solve(problem, solver="qp:piqp")
    doc = result_document(asked, tube, problem, result, 0)
    assert doc["containment"] == "exact" and doc["solver"]["backend"] == "conic:clarabel"
    assert len(doc["notes"]) == 1 and "(conic:clarabel) solves and certifies" in doc["notes"][0]


def test_the_cli_prints_the_one_note_it_writes(pinned, tmp_path):
    scenario, _, _, result = pinned
    toml = tmp_path / "pinned.toml"
    toml.write_text(dump_toml(scenario), encoding="utf-8")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["solve", str(toml), "--out", str(tmp_path), "--no-figures"])
    assert status == 0
    doc = json.loads((tmp_path / "result.json").read_text(encoding="utf-8"))
    printed = [line.split(None, 1)[1] for line in out.getvalue().splitlines() if line[:4] == "note"]
    assert printed == doc["notes"] and len(printed) == 1
    assert doc["containment"] == "exact" and doc["R_delta"] == pytest.approx(result.R_delta)
    assert "containment='auto' switched to 'exact'" in out.getvalue()


def test_a_certified_facet_answer_is_kept(paper_problem):
    """The paper's problem certifies on facets: "auto" returns that answer, not the exact one."""
    auto = solve(paper_problem)
    facets = solve(paper_problem.replace(containment="facets"))
    assert paper_problem.auto_containment and auto.certified and auto.containment == "facets"
    assert np.array_equal(auto.u_nominal, facets.u_nominal) and auto.R_delta == facets.R_delta
    assert auto.reason == facets.reason


def test_the_facet_answer_stands_when_the_exact_form_does_not_certify_either():
    """HCW's per-step point (test_false_infeasible): both forms hold constant offsets, so the
    exact form is infeasible too; the facet answer is returned, its reason saying so."""
    problem = _per_step_point()[0].replace(containment="auto")
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.containment == "facets" and not result.certified
    assert result.status is not Status.INFEASIBLE
    assert "containment='auto' tried the exact form too: inaccurate" in result.reason


def test_a_proved_infeasible_problem_is_not_re_solved():
    """test_infeasible_claim's problem that nothing reaches (``v_max`` 0.02 m/s): the claim
    rests on the RG-OCP's necessary conditions, which the exact form cannot loosen."""
    problem = _problem(0.05, 3.0, 10, v_max=0.02).replace(u_max=LOOSE)
    assert problem.auto_containment
    result = solve(problem, solver="cvxpy:clarabel")
    assert result.status is Status.INFEASIBLE and result.containment == "facets"
    assert "exact form" not in result.reason and "switched" not in result.reason


def test_replace_keeps_auto_until_containment_is_given(paper_problem):
    import dataclasses

    assert paper_problem.replace(x0=paper_problem.x0 + 0.01).auto_containment
    assert not paper_problem.replace(containment="facets").auto_containment
    assert paper_problem.replace(containment="exact").containment == "exact"
    assert not dataclasses.replace(paper_problem, N=paper_problem.N).auto_containment

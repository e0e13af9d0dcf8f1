"""The front door: solver names, options, statuses, the re-check, results, verbose, the CLI."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys

import numpy as np
import pytest

from rgocp import scenario as scenarios
from rgocp.cli import main
from rgocp.errors import InvalidInputError, SolverError, SolverNotAvailableError
from rgocp.ocp import (
    QPRGOCP,
    ConvexRGOCP,
    RGOCPResult,
    available_backends,
    get_backend,
    make_solver,
    solve,
)
from rgocp.ocp import registry as bk
from rgocp.ocp.solve import AUTO_ORDER, pick_backend
from rgocp.status import Status, map_status

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@pytest.fixture(scope="module")
def sampled():
    """The paper's own chain (prism, 32 directions, sampled containment): every family's form."""
    return scenarios.build(scenarios.load("paper_prism"))[1]


@pytest.fixture(scope="module")
def exact(paper_problem):
    """The paper problem with the exact (second-order cone) containment."""
    return paper_problem.replace(containment="exact")


def fitting(name, paper_problem, sampled):
    """The paper problem in a containment form backend ``name`` takes."""
    family = get_backend(name).family
    if family == "conic":
        return paper_problem.replace(containment="exact")
    return sampled if family in ("qp", "nlp") else paper_problem


@pytest.fixture(scope="module")
def obstacle_problem():
    config = scenarios.load("paper_obstacle")
    config["target"]["samples"] = 300  # feasible still; keeps the module fast
    return scenarios.build(config)[1]


# -- names --------------------------------------------------------------------------------------


def test_every_entry_point_takes_the_registry_names(paper_problem, sampled, exact):
    assert solve(sampled, solver="qp:piqp").backend == "qp:piqp"
    assert solve(exact, solver="conic:clarabel").backend == "conic:clarabel"
    assert solve(paper_problem, solver="clarabel").backend == "cvxpy:clarabel"  # bare alias
    assert solve(paper_problem, solver="CVXPY:Clarabel").backend == "cvxpy:clarabel"
    assert ConvexRGOCP(paper_problem, "cvxpy:clarabel").solve().backend == "cvxpy:clarabel"
    assert ConvexRGOCP(paper_problem, "CLARABEL").solve().backend == "cvxpy:clarabel"
    assert QPRGOCP(sampled, "qp:piqp").solve().backend == "qp:piqp"
    assert QPRGOCP(sampled, "piqp").solve().backend == "qp:piqp"
    assert make_solver(sampled, "qp:piqp").solve().backend == "qp:piqp"


@pytest.mark.parametrize(
    ("name", "suggestion"),
    [("clarabl", "'cvxpy:clarabel'"), ("qp:piqq", "'qp:piqp'"), ("piqp", "'qp:piqp'")],
)
def test_unknown_names_get_the_closest_ones(paper_problem, name, suggestion):
    with pytest.raises(InvalidInputError, match=rf"Did you mean .*{suggestion}"):
        solve(paper_problem, solver=name)


def test_a_cvxpy_solver_outside_the_registry_is_refused(paper_problem):
    with pytest.raises(InvalidInputError, match="'SCIPY'"):
        solve(paper_problem, solver="SCIPY")
    with pytest.raises(InvalidInputError, match="solver"):
        ConvexRGOCP(paper_problem, "SCIPY")


def test_a_missing_backend_says_how_to_install_it(monkeypatch, paper_problem):
    fake = bk.Backend("qp:fake", "qp", "fake", "rgocp_no_such_module", "fake-solver")
    monkeypatch.setitem(bk.BACKENDS, "qp:fake", fake)
    with pytest.raises(SolverNotAvailableError, match="pip install fake-solver"):
        solve(paper_problem, solver="qp:fake")


def test_a_backend_that_cannot_take_the_problem_says_why(exact, sampled):
    with pytest.raises(InvalidInputError, match=r"qp:piqp cannot take .*second-order cone"):
        solve(exact, solver="qp:piqp")  # the exact containment
    with pytest.raises(InvalidInputError, match="second-order cone"):
        solve(sampled.replace(control_set="ball"), solver="qp:piqp")
    with pytest.raises(InvalidInputError, match="conic:clarabel cannot take"):
        solve(sampled, solver="conic:clarabel")
    with pytest.raises(InvalidInputError, match="a cvxpy backend, or 'conic:clarabel', for"):
        solve(exact, "scp", solver="qp:piqp")


def test_auto_takes_the_first_installed_backend_that_fits(paper_problem, exact, sampled):
    for problem in (paper_problem, exact, sampled, paper_problem.replace(control_set="ball")):
        fits = [
            n
            for n in AUTO_ORDER
            if n in available_backends() and bk.BACKENDS[n].formulation.supports(problem) is None
        ]
        assert pick_backend(problem).name == fits[0]
        assert solve(problem).backend == fits[0]
    assert pick_backend(paper_problem.replace(control_set="ball")).family == "cvxpy"


# -- options ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", available_backends())
def test_an_unknown_option_is_named_back(paper_problem, sampled, name):
    problem = fitting(name, paper_problem, sampled)
    with pytest.raises(InvalidInputError, match=r"max_iterz|No such IPOPT option"):
        solve(problem, solver=name, options={"max_iterz": 3})


def test_the_valid_options_are_listed(sampled):
    with pytest.raises(
        InvalidInputError, match=r"Did you mean `eps_abs`.*Valid options: .*eps_rel"
    ):
        solve(sampled, solver="qp:osqp", options={"eps_abz": 1e-3})


def test_callback_and_stray_settings_are_refused_up_front(paper_problem):
    with pytest.raises(InvalidInputError, match="callback"):
        solve(paper_problem, callback=print)
    with pytest.raises(InvalidInputError, match="callback"):
        solve(paper_problem, options={"callback": print})
    with pytest.raises(InvalidInputError, match=r"Unknown SCP setting `max_iterations`.*max_iter"):
        solve(paper_problem, "scp", scp={"max_iterations": 3})
    with pytest.raises(InvalidInputError, match="method='scp' only"):
        solve(paper_problem, "convex", scp={"max_iter": 3})
    with pytest.raises(InvalidInputError, match="method='scp' only"):
        solve(paper_problem, "convex", formulation="sampled")


# -- statuses -----------------------------------------------------------------------------------

#: Each backend's own name of its iteration cap. A test caps at one iteration only a backend
#: that needs more uncapped, so that no test assumes how fast a release converges.
#: (SCS reports its cap as "solved (inaccurate - reached max_iters)", which cvxpy passes on as
#: optimal_inaccurate: through cvxpy that is OPTIMAL_INACCURATE, not USER_LIMIT; not listed.)
CAP_OPTION = {
    "cvxpy:clarabel": "max_iter",
    "conic:clarabel": "max_iter",
    "qp:piqp": "max_iter",
    "qp:osqp": "max_iter",
    "qp:proxqp": "max_iter",
    "qp:clarabel": "max_iter",
    "qp:highs": "qp_iteration_limit",
    "qp:daqp": "iter_limit",
    "nlp:ipopt": "max_iter",
}


@pytest.mark.parametrize("name", [n for n in CAP_OPTION if n in available_backends()])
def test_an_iteration_cap_is_user_limit_everywhere(paper_problem, sampled, name):
    problem = fitting(name, paper_problem, sampled)
    uncapped = make_solver(problem, name)
    assert uncapped.solve().success
    needed = uncapped.solver_iterations
    if needed is not None and needed < 2:  # (None: the backend does not report its count)
        pytest.skip(f"{name} converged in {needed} iteration: no cap below that to test")
    # One iteration, where this release needs more (each solver counts its iterations its own
    # way, so half of `needed` may not be below what the cap counts).
    cap = {CAP_OPTION[name]: 1}
    result = solve(problem, solver=name, options=cap)
    assert result.status is Status.USER_LIMIT, result.reason
    assert not result.success and str(result.status) == "user_limit"
    # Fail closed: a stopped solve is never certified, on the front door or a built solver.
    assert not result.certified
    assert not make_solver(problem, name, **cap).solve().certified


def test_an_scp_iteration_cap_is_user_limit(obstacle_problem):
    result = solve(obstacle_problem, "scp", scp={"max_iter": 1})
    assert result.status is Status.USER_LIMIT, result.reason
    assert not result.certified


def test_a_result_is_certified_only_when_a_check_said_so(sampled):
    from rgocp.ocp import RGOCPResult

    unsolved = RGOCPResult.unsolved(sampled, Status.OPTIMAL, "made up", "convex", "qp:piqp")
    assert not unsolved.certified  # the default claims nothing
    claimed = RGOCPResult.unsolved(
        sampled, Status.USER_LIMIT, "capped", "convex", "qp:piqp", certified=True
    )
    assert not claimed.certified  # and no path can certify an answer that is not OPTIMAL


@pytest.mark.skipif("nlp:ipopt" not in available_backends(), reason="CasADi not installed")
def test_the_ipopt_baseline_on_drag_is_a_status_never_certified():
    # The paper's sampled NLP on nonlinear dynamics: nothing certifies it (it raised
    # AttributeError from the linear re-check). Short, six directions and capped, so that the
    # test stays quick (CasADi's graph of 32 directions took 5 s; solved at N = 10, about 19
    # s, it is `solved`, uncertified, "sampled formulation: ... not certified").
    _, drag = scenarios.build(scenarios.load("drag"))
    axes = np.vstack([np.eye(3), -np.eye(3)])
    problem = drag.replace(containment="sampled", N=3, dt=drag.dt * drag.N / 3, directions=axes)
    result = solve(problem, "convex", solver="nlp:ipopt", options={"max_iter": 2})
    assert result.status is Status.USER_LIMIT, result.reason
    assert not result.certified


def test_an_unmapped_code_is_an_error_of_the_table():
    with pytest.raises(SolverError, match="'Brand_New_Code'"):
        map_status({"Solved": Status.OPTIMAL}, "Brand_New_Code", "a solver")


def test_status_words_are_stable_and_read_back():
    assert [s.value for s in Status] == [
        "solved",
        "inaccurate",
        "infeasible",
        "converged_infeasible",
        "user_limit",
        "solver_error",
    ]
    assert Status.parse("iteration_limit") is Status.USER_LIMIT
    assert Status.parse("solver_failure") is Status.SOLVER_ERROR
    assert Status.parse("OPTIMAL") is Status.OPTIMAL and Status.parse("solved") is Status.OPTIMAL
    assert Status.OPTIMAL == "solved" and json.dumps(Status.OPTIMAL) == '"solved"'
    with pytest.raises(InvalidInputError, match="status"):
        Status.parse("fine")


# -- a program's failure path -----------------------------------------------------------------

#: Clarabel cannot make progress with steps this short: cvxpy raises SolverError.
STUCK = {"max_step_fraction": 1e-12}


def test_a_first_solve_that_raises_is_a_failed_result(paper_problem):
    solver = make_solver(paper_problem, "cvxpy:clarabel", **STUCK)
    result = solver.solve()
    assert result.status is Status.SOLVER_ERROR and "CLARABEL" in result.reason
    assert solver.answer is None and math.isnan(solver.solver_ms)
    assert solver.solver_iterations is None and np.all(np.isnan(result.u_nominal))


def test_a_later_failure_reports_nothing_of_the_earlier_solve(paper_problem):
    program = ConvexRGOCP(paper_problem)
    first = program.solve()
    assert first.success and program.answer is not None and program.solver_iterations
    program.settings = STUCK  # the same program, now failing for real
    failed = program.solve()
    assert failed.status is Status.SOLVER_ERROR
    assert program.answer is None and program.solver_iterations is None
    assert math.isnan(program.solver_ms) and math.isnan(failed.timings_ms["solver"])


# -- the re-check -------------------------------------------------------------------------------


@pytest.mark.skipif("cvxpy:scs" not in available_backends(), reason="SCS is not installed")
def test_an_answer_that_misses_the_target_is_inaccurate(sampled):
    # A solver's "optimal" whose control set misses the target: the certified answer with its
    # radius 2 % short, below the least radius the program admits (SCS at loose tolerances
    # returned such points on an older target; what a release returns is not a property).
    from rgocp.ocp.assemble import Certifier, RawAnswer, assemble

    good = solve(sampled, solver="qp:piqp")
    assert good.certified
    short = 0.98 * good.R_delta
    raw = RawAnswer(Status.OPTIMAL, "optimal", good.u_nominal, short, None, backend="qp:piqp")
    result = assemble(raw, Certifier(sampled), problem=sampled)
    assert result.status is Status.OPTIMAL_INACCURATE and not result.success
    assert not result.certified
    assert "re-check" in result.reason  # naming the worst row, with its violation


#: Backends that take over 5 s on it (2 cores): first-order and active-set methods.
SLOW = {"qp:proxqp", "qp:daqp", "nlp:ipopt"}


def _marked(name):
    return pytest.param(name, marks=[pytest.mark.slow] if name in SLOW else [])


@pytest.mark.parametrize("name", [_marked(n) for n in available_backends()])
def test_every_backend_passes_the_recheck_on_the_paper_problem(paper_problem, sampled, name):
    result = solve(fitting(name, paper_problem, sampled), solver=name)
    assert result.success, result.reason


def test_a_resolve_is_checked_against_the_problem_it_solved(sampled):
    paper_problem = sampled
    solver = make_solver(paper_problem, "qp:piqp")
    x0 = paper_problem.x0 + np.array([0.05, 0.0, -0.02, 0.0, 0.0, 0.0])
    moved = solver.solve(x0=x0)
    assert moved.success, moved.reason
    assert np.allclose(moved.x_nominal[0], x0)
    fresh = solve(paper_problem.replace(x0=x0), solver="qp:piqp")
    assert moved.cost == pytest.approx(fresh.cost, rel=1e-7)


@pytest.mark.parametrize(
    "name",
    [
        "qp:piqp",
        "cvxpy:clarabel",
        "conic:clarabel",
        pytest.param("nlp:ipopt", marks=pytest.mark.slow),
    ],
)
def test_resolve_values_persist_to_the_next_solve(paper_problem, sampled, name):
    if name not in available_backends():
        pytest.skip(f"{name} is not installed")
    paper_problem = fitting(name, paper_problem, sampled)
    solver = make_solver(paper_problem, name)
    x0 = paper_problem.x0 + np.array([0.05, 0.0, -0.02, 0.0, 0.0, 0.0])
    vertices = paper_problem.target_vertices + 0.01
    solver.solve(x0=x0)
    both = solver.solve(target_vertices=vertices)  # x0 of the previous solve still holds
    assert both.success, both.reason
    assert np.allclose(both.x_nominal[0], x0)
    fresh = solve(paper_problem.replace(x0=x0, target_vertices=vertices), solver=name)
    assert both.cost == pytest.approx(fresh.cost, rel=1e-6)


# -- results ------------------------------------------------------------------------------------


def test_a_result_prints_short_and_converts_to_plain_data(paper_problem):
    result = solve(paper_problem)
    text = str(result)
    assert len(text) < 600 and "OPTIMAL" in text and "R_delta" in text and "[" not in text
    assert repr(result).startswith("RGOCPResult(status=OPTIMAL")
    plain = json.loads(json.dumps(result.to_dict()))
    assert plain["status"] == "solved" and plain["success"] is True
    assert np.allclose(plain["u_nominal"], result.u_nominal)
    assert set(plain["timings_ms"]) == {"build", "solve", "total", "solver"}


def test_a_result_cannot_be_changed_after_construction(paper_problem):
    result = solve(paper_problem)
    with pytest.raises(TypeError):
        result.timings_ms["total"] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.status = Status.INFEASIBLE
    assert isinstance(result, RGOCPResult) and isinstance(result.history, tuple)


def test_a_frozen_problem_says_how_to_change_it(paper_problem):
    with pytest.raises(dataclasses.FrozenInstanceError, match=r"problem.replace\(x0=...\)"):
        paper_problem.x0 = np.zeros(6)
    changed = paper_problem.replace(v_max=0.2)
    assert changed.v_max == 0.2 and paper_problem.v_max == 0.25
    with pytest.raises(InvalidInputError, match="did you mean `v_max`"):
        paper_problem.replace(vmax=0.2)


# -- verbose ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_verbose_is_one_log_line_per_iteration(paper_problem, obstacle_problem, caplog):
    with caplog.at_level(logging.INFO, logger="rgocp"):
        solve(paper_problem, verbose=True)
    assert len([r for r in caplog.records if r.name == "rgocp.ocp"]) == 1
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="rgocp"):
        solve(paper_problem)
    assert not caplog.records  # not verbose: DEBUG only
    with caplog.at_level(logging.INFO, logger="rgocp"):
        result = solve(obstacle_problem, method="scp", verbose=True)
    per_iteration = [r for r in caplog.records if r.name == "rgocp.sequential"]
    assert len(per_iteration) >= result.iterations >= 1


# -- scenario key and CLI -----------------------------------------------------------------------


def test_the_scenario_key_is_solver_and_backend_its_alias():
    assert scenarios.load({"solver": {"backend": "qp:piqp"}})["solver"]["solver"] == "qp:piqp"
    assert scenarios.load("paper")["solver"] == {"method": "auto", "solver": "auto"}
    with pytest.raises(InvalidInputError, match="both"):
        scenarios.load({"solver": {"backend": "qp:piqp", "solver": "qp:piqp"}})
    with pytest.raises(InvalidInputError, match=r"`solver.solver`.*Did you mean"):
        scenarios.load({"solver": {"solver": "clarabl"}})


def test_help_shows_defaults_and_the_toml_says_its_units(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    assert "(default: out)" in text and "sequential convex programming" in text
    assert "qp:piqp" in text
    assert main(["scenario", "paper"]) == 0
    toml = capsys.readouterr().out
    assert "rotation vector" in toml and "rad/s" in toml
    assert scenarios.load(tomllib.loads(toml)) == scenarios.load("paper")


def test_cli_solver_flag_takes_registry_names(tmp_path, capsys):
    assert (
        main(
            ["solve", "paper", "--solver", "cvxpy:clarabel", "--out", str(tmp_path), "--no-figures"]
        )
        == 0
    )
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["solver"]["backend"] == "cvxpy:clarabel" and doc["status"] == "solved"
    capsys.readouterr()
    assert main(["solve", "paper", "--solver", "clarabl", "--out", str(tmp_path)]) == 2
    assert "cvxpy:clarabel" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_plot_redraws_the_scp_history(tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="plotting needs the `plot` extra")
    assert main(["solve", "paper_obstacle", "--method", "scp", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scp_history.png").exists()
    (tmp_path / "scp_history.png").unlink()
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "result.json")]) == 0
    out = capsys.readouterr().out
    assert "re-ran the SCP" in out and (tmp_path / "scp_history.png").stat().st_size > 5000


@pytest.mark.slow
def test_the_readme_tour_runs_top_to_bottom(capsys):
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    tour = text.split("## A tour of the API", 1)[1].split("\n## ", 1)[0]
    blocks = [b.split("```", 1)[0] for b in tour.split("```python\n")[1:]]
    assert len(blocks) >= 3
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["result"].success and namespace["again"].success
    assert namespace["quick"].success and namespace["quick"].backend == "qp:piqp"
    assert namespace["moved"].success and namespace["own"].success
    assert namespace["changed"].v_max == 0.2
    assert "OPTIMAL" in capsys.readouterr().out


def test_the_progress_bar_is_optional(monkeypatch):
    from rgocp.progress import progress_bar

    tqdm = pytest.importorskip("tqdm", reason="the `progress` extra")
    with progress_bar(2, "cells") as bar:
        assert isinstance(bar, tqdm.tqdm)
        bar.update()
        assert bar.n == 1
    with progress_bar(2, "cells", enabled=False) as bar:
        assert not isinstance(bar, tqdm.tqdm)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # as if tqdm were not installed
    with progress_bar(2, "cells") as bar:
        bar.update()
        bar.set_postfix_str("still fine")
        assert not isinstance(bar, tqdm.tqdm)


def test_every_status_table_covers_its_solvers_codes():
    """One table per solver family, each covering every code its solver can return (an unmapped
    code would be a SolverError at run time); the Clarabel paths share one table."""
    import clarabel
    import cvxpy as cp

    from rgocp.ocp import rows
    from rgocp.ocp.clarabel_form import CLARABEL_STATUS, clarabel_status
    from rgocp.ocp.qp_status import QP_STATUS

    codes = [m for m in dir(clarabel.SolverStatus) if m[0].isupper()]
    assert set(codes) == set(CLARABEL_STATUS)
    assert clarabel_status(clarabel.SolverStatus.CallbackTerminated) is Status.USER_LIMIT
    assert QP_STATUS["clarabel"][1] is CLARABEL_STATUS
    s = cp.settings
    cvxpy_codes = {*s.SOLUTION_PRESENT, *s.INF_OR_UNB, *s.ERROR, *s.INACCURATE}
    cvxpy_codes |= {s.INFEASIBLE, s.UNBOUNDED}
    assert cvxpy_codes <= set(rows.CVXPY_STATUS)
    if "qp:piqp" in available_backends():
        import piqp

        piqp_codes = {m for m in dir(piqp.Status) if m.startswith("PIQP_")}
        assert piqp_codes == set(QP_STATUS["piqp"][1])
    if "qp:proxqp" in available_backends():
        import proxsuite

        proxqp_codes = {m for m in dir(proxsuite.proxqp.QPSolverOutput) if m.startswith("PROXQP")}
        assert proxqp_codes == set(QP_STATUS["proxqp"][1])
    if "qp:osqp" in available_backends():
        import osqp

        osqp_codes = [m for m in dir(osqp.SolverStatus) if m.startswith("OSQP_")]
        assert len(osqp_codes) == len(QP_STATUS["osqp"][1])  # its words are C strings
    if "qp:highs" in available_backends():
        import highspy

        highs_codes = {m for m in dir(highspy.HighsModelStatus) if m.startswith("k")}
        assert highs_codes == set(QP_STATUS["highs"][1])
    if "qp:daqp" in available_backends():
        _daqp_codes_map_as_read()
    with pytest.raises(SolverError, match="Clarabel"):
        clarabel_status("BrandNewStatus")


def _daqp_codes_map_as_read():
    """DAQP names no exit flags in its Python package: the installed one is run to an optimum,
    its iteration limit and its time limit on a random QP, and to the infeasibility of
    ``-0.5 <= x_1 + x_2 <= -1``, and its flags read through the table."""
    import daqp

    from rgocp.ocp.qp_status import QP_STATUS

    table = QP_STATUS["daqp"][1]
    rng = np.random.default_rng(0)
    A, f = rng.normal(size=(400, 100)), 10.0 * rng.normal(size=100)
    box = (np.eye(100), f, A, np.full(400, 0.1), np.full(400, -0.1), np.zeros(400, np.int32))
    cases = [({}, Status.OPTIMAL), ({"iter_limit": 1}, Status.USER_LIMIT)]
    cases.append(({"time_limit": 1e-7}, Status.USER_LIMIT))
    for settings, status in cases:
        flag = daqp.solve(*box, **settings)[2]
        assert table[flag] is status, (settings, flag)
    empty = (np.eye(2), np.ones(2), np.array([[1.0, 1.0]]), np.array([-1.0]), np.array([-0.5]))
    flag = daqp.solve(*empty, np.zeros(1, np.int32))[2]
    assert table[flag] is Status.INFEASIBLE, flag


@pytest.mark.parametrize("name", ["qp:piqp", "cvxpy:clarabel", "conic:clarabel"])
def test_the_gates_work_counts_in_the_solve_time(paper_problem, sampled, monkeypatch, name):
    # An infeasible report is relaxed and diagnosed inside the solve (Program._finish): that
    # time is the user's too. A relaxation made 0.2 s slower must show in `solve` and `total`.
    import time

    from rgocp.ocp.resolve import Program

    relax = Program._relax

    def slow(self, message):
        time.sleep(0.2)
        return relax(self, message)

    monkeypatch.setattr(Program, "_relax", slow)
    problem = fitting(name, paper_problem, sampled).replace(u_max=0.01)
    result = make_solver(problem, name).solve()
    assert result.status is Status.INFEASIBLE
    assert result.timings_ms["solve"] >= 200.0
    assert result.timings_ms["total"] >= result.timings_ms["solve"]

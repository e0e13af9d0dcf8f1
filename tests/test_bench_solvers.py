"""The solver benchmark on a tiny size: its verdicts, tables and summary (no timing assertions)."""

import csv
import importlib.util
import io
import json
import math

import numpy as np
import pytest

from rgocp import scenario
from rgocp.bench import solvers as bench
from rgocp.bench import verdict
from rgocp.bench.metrics import normalized, shifted_geometric_mean, success_rate
from rgocp.errors import InvalidInputError
from rgocp.ocp.containment import CERTIFICATE_MARGIN

BACKENDS = ["qp:piqp", "cvxpy:clarabel"]
HAS_IPOPT = importlib.util.find_spec("casadi") is not None


@pytest.fixture(scope="module")
def rows():
    return bench.run(sizes=[(15, 16)], repeat=1, backends=BACKENDS, timeout_s=120.0)


@pytest.fixture(scope="module")
def problem():
    _, base = scenario.build(scenario.load("paper_prism"))  # the benchmark's problem
    return bench.problem_of_size(base, 15, 16)


def test_run_checks_every_answer(rows):
    assert [r.backend for r in rows] == BACKENDS
    for r in rows:
        assert (r.N, r.M, r.form) == (15, 16, "sampled")
        assert r.status == "solved" and r.verified == "yes", r.note
        assert r.total_ms.size == r.resolve_ms.size == 1
        assert r.residual <= bench.TOL_RESIDUAL
        assert abs(r.cost_diff) <= bench.TOL_COST
        assert r.margin == CERTIFICATE_MARGIN and r.certified
    # Each is judged against the other: the same program, at the solver tolerance.
    assert [r.reference for r in rows] == BACKENDS[::-1]
    assert abs(rows[0].cost - rows[1].cost) <= 1e-6 * rows[1].cost
    assert 0 < rows[0].fastest_solver_ms <= min(np.median(r.solver_ms) for r in rows)


@pytest.mark.skipif(not HAS_IPOPT, reason="the IPOPT baseline needs casadi (rgocp[nlp])")
def test_certified_answers_are_not_wrong_against_ipopt():
    """The issue's run: the certified rows carry the 1e-6 margin, IPOPT's optimum has none.

    Before the margin-aware verdict every convex row was WRONG ("cost off the best by
    2.4e-06"): their price of the margin exceeded the solver tolerance. The price depends on
    which rows are active (main's between-sample rows bring it to 8e-8 here), so this run
    asserts its sign and the verdicts; ``test_margin_window`` pins a price above the solver
    tolerance.
    """
    backends = ["qp:piqp", "qp:clarabel", "nlp:ipopt"]
    out = bench.run(sizes=[(15, 16)], repeat=1, backends=backends, timeout_s=120.0)
    by = {r.backend: r for r in out}
    assert all(r.verified == "yes" for r in out), [r.note for r in out]
    assert by["nlp:ipopt"].margin == 0.0 and by["nlp:ipopt"].margin_free_diff == 0.0
    for name in ("qp:piqp", "qp:clarabel"):
        price = by[name].margin_free_diff
        assert 0 < price < verdict.MARGIN_ELASTICITY * CERTIFICATE_MARGIN
    # Every row names another backend's answer as its reference.
    assert all(r.reference and r.reference != r.backend for r in out)
    # IPOPT, the only margin-free row, is judged against the cheapest certified answer.
    cheapest = min((by["qp:piqp"], by["qp:clarabel"]), key=lambda r: r.cost)
    assert by["nlp:ipopt"].reference == cheapest.backend
    assert by["nlp:ipopt"].cost_diff < 0


def _candidate(name, answer, margin, residual=0.0, status="solved"):
    return verdict.Candidate(name, status, answer, residual, "control", margin)


def _scaled(answer, factor):
    return answer._replace(u=answer.u * factor)


def test_margin_window(rows, problem):
    """A certified answer costs more than the margin-free optimum by the margin's price, not
    more; the window is one-sided and does not excuse a peer of the same margin."""
    good = rows[0].answer
    J = problem.cost(good.u, good.R)
    u2 = float(np.sum(good.u**2)) * problem.control_weight / 2
    # Factor on u that raises the cost by a relative `rel`.
    factor = lambda rel: math.sqrt(1 + rel * J / u2)  # noqa: E731
    tau = CERTIFICATE_MARGIN
    price = 3 * tau  # within kappa tau, above the solver tolerance
    free = _candidate("nlp:ipopt", good, 0.0)
    priced = _candidate("qp:piqp", _scaled(good, factor(price)), tau)
    v_free, v_priced = verdict.judge(problem, [free, priced])
    assert v_priced.verified == "yes" and v_priced.reference == "nlp:ipopt"
    assert v_priced.cost_diff == pytest.approx(price, rel=1e-3)
    assert v_free.verified == "yes" and v_free.reference == "qp:piqp"
    # The same price on a margin-free answer against a certified one is WRONG (cheaper is
    # what a looser program buys, dearer is not).
    v = verdict.judge(problem, [_candidate("qp:piqp", good, tau), _replace_margin(priced, 0.0)])
    assert v[1].verified == "WRONG" and "cost off qp:piqp" in v[1].failures[0]
    # A 3e-4 error (ProxQP at qpsolvers' default tolerance) is WRONG even across margins.
    bad = _candidate("qp:proxqp", _scaled(good, factor(3e-4)), tau)
    assert verdict.judge(problem, [free, bad])[1].verified == "WRONG"
    # With a certified peer the reference is the peer, at the solver tolerance.
    peer = _candidate("qp:clarabel", good, tau)
    v = verdict.judge(problem, [free, peer, priced])
    assert v[2].reference == "qp:clarabel" and v[2].verified == "WRONG"
    assert v[1].reference == "nlp:ipopt" and v[1].verified == "yes"
    assert v[2].margin_free_diff == pytest.approx(price, rel=1e-3)


def _replace_margin(candidate, margin):
    import dataclasses

    return dataclasses.replace(candidate, margin=margin, backend="nlp:ipopt")


def test_controls_window_across_margins(rows, problem):
    """Across margins u may differ by sqrt(2 dJ / w_u) (strong convexity), not more."""
    good = rows[0].answer
    tau = CERTIFICATE_MARGIN
    u = good.u.copy()
    u[0, 0] += 5e-3  # costs about u0 * 5e-3 + 1.25e-5: far more than its u bound allows
    moved = _candidate("qp:piqp", good._replace(u=u), tau)
    v = verdict.judge(problem, [_candidate("nlp:ipopt", good, 0.0), moved])[1]
    assert v.u_diff == pytest.approx(5e-3)
    dJ = abs(problem.cost(u, good.R) - problem.cost(good.u, good.R))
    assert v.u_tol == pytest.approx(bench.TOL_U + math.sqrt(2 * dJ / problem.control_weight))
    assert v.verified == "WRONG"


def test_unsolved_and_unknown_families(rows, problem):
    v = verdict.judge(problem, [_candidate("qp:piqp", rows[0].answer, 1e-6, status="inaccurate")])
    assert v[0].verified == "no"
    assert verdict.declared_margin("nlp:ipopt") == 0.0
    assert verdict.declared_margin("conic:clarabel") == CERTIFICATE_MARGIN
    assert verdict.solved_form("nlp:ipopt", problem.replace(containment="facets")) == "sampled"


def test_formats(rows):
    md = bench.format_table(rows, "md").splitlines()
    assert md[0].startswith("| N:M") and len(md) == 2 + len(rows)
    table = list(csv.DictReader(io.StringIO(bench.format_table(rows, "csv"))))
    assert [t["backend"] for t in table] == BACKENDS and table[0]["verified"] == "yes"
    records = json.loads(bench.format_table(rows, "json"))
    assert set(records[0]) == set(bench.COLUMNS)
    with pytest.raises(InvalidInputError, match="fmt"):
        bench.format_table(rows, "xml")


def test_plot(rows, tmp_path):
    pytest.importorskip("matplotlib")
    path = bench.plot_scaling(rows, tmp_path / "scaling.png")
    assert path.stat().st_size > 1000


def test_wrong_answer_is_flagged(rows, problem):
    good = rows[0]
    u, x, R, mu = good.answer
    bad_mu = mu.copy()
    bad_mu[0, 0] += 2e-2  # the size of HiGHS's containment error measured in the issue
    bad = bench._row(
        problem,
        15,
        16,
        "qp:highs",
        {
            "times": {k: np.array([1.0]) for k in ("build", "solve", "total", "solver", "resolve")},
            "status": "solved",
            "reason": "optimal",
            "iterations": 1,
            "answer": (u, x, R, bad_mu),
        },
    )
    checked = bench._checked(problem, [good, bad])
    assert checked[0].verified == "yes"
    assert checked[1].verified == "WRONG" and "violated" in checked[1].note


def test_problem_of_size_keeps_the_horizon():
    _, base = scenario.build(scenario.load("paper_prism"))
    p = bench.problem_of_size(base, 60, 16)
    assert p.N == 60 and len(p.directions) == 16
    assert p.N * p.dt == pytest.approx(base.N * base.dt)
    assert np.array_equal(p.target_vertices, base.target_vertices)
    with pytest.raises(InvalidInputError, match="sizes"):
        bench.run(sizes=[(10,)], backends=["qp:piqp"])


def test_main_prints_json(capsys):
    code = bench.main(
        ["--sizes", "15:16", "--repeat", "1", "--backends", "qp:piqp", "--format", "json"]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert json.loads(out)[0]["verified"] == "yes"


def test_forms_skip_ipopt_off_its_form():
    out = bench.run(sizes=[(15, 16)], repeat=1, backends=["qp:piqp", "nlp:ipopt"], forms=["facets"])
    assert [r.form for r in out] == ["facets", "facets"]
    assert out[0].verified == "yes"
    assert out[1].status == "skipped" and "sampled form only" in out[1].note
    with pytest.raises(InvalidInputError, match="forms"):
        bench.run(sizes=[(10, 8)], backends=["qp:piqp"], forms=["lambda"])


def test_shifted_geometric_mean():
    assert shifted_geometric_mean([0.0, 3.0], 1.0) == pytest.approx(1.0)  # sqrt(1 * 4) - 1
    assert shifted_geometric_mean([2.0, 2.0, 2.0], 10.0) == pytest.approx(2.0)
    # Less swayed by an outlier than the arithmetic mean, more than the geometric one's zero.
    v = [1e-3, 1e-3, 10.0]
    assert 1e-3 < shifted_geometric_mean(v, 1.0) < np.mean(v)
    assert normalized({"a": 2.0, "b": 5.0}) == {"a": 1.0, "b": 2.5}
    assert success_rate([True, False, True, True]) == 75.0
    for bad in ([], [-1.0], [math.nan]):
        with pytest.raises(InvalidInputError, match="values"):
            shifted_geometric_mean(bad, 1.0)
    with pytest.raises(InvalidInputError, match="shift"):
        shifted_geometric_mean([1.0], 0.0)


def test_summary_counts_failures_at_the_time_limit(rows):
    import dataclasses

    failed = dataclasses.replace(rows[1], verified="WRONG")
    records = bench.summarize([rows[0], failed], time_limit_s=300.0)
    by = {r["backend"]: r for r in records}
    assert by["qp:piqp"]["success %"] == 100.0 and by["cvxpy:clarabel"]["success %"] == 0.0
    assert by["cvxpy:clarabel"]["runtime shm ms (sh 10 s)"] == pytest.approx(300e3)
    assert by["qp:piqp"]["runtime x best (sh 10 s)"] == 1.0
    expected = 300 / (rows[0].median_ms / 1e3)  # one cell each: the mean is the value
    assert by["cvxpy:clarabel"]["runtime x best (sh 10 s)"] == pytest.approx(expected)
    assert by["qp:piqp"]["runtime shm ms (sh 1 ms)"] == pytest.approx(rows[0].median_ms)
    assert by["cvxpy:clarabel"]["residual x best (sh 10)"] >= 1.0
    table = bench.format_summary(records).splitlines()
    assert table[0].startswith("| form | backend") and len(table) == 4


def test_one_undercutting_answer_does_not_condemn_the_others(rows, problem):
    """The run that motivated the consensus reference (paper, sampled, 30:32): OSQP's answer
    undercut the six interior-point answers by 1.8e-6, within its residual tolerance, and as
    the cheapest it made all of them WRONG."""
    good = rows[0].answer
    J = problem.cost(good.u, good.R)
    u2 = float(np.sum(good.u**2)) * problem.control_weight / 2
    tau = CERTIFICATE_MARGIN
    names = ["qp:piqp", "qp:clarabel", "cvxpy:clarabel"]
    agree = [_candidate(n, good, tau) for n in names]
    cheaper = _scaled(good, math.sqrt(1 - 1.8e-6 * J / u2))
    osqp = _candidate("qp:osqp", cheaper, tau)
    free = _candidate("nlp:ipopt", _scaled(good, math.sqrt(1 - 6.3e-7 * J / u2)), 0.0)
    verdicts = verdict.judge(problem, [*agree, osqp, free])
    assert [v.verified for v in verdicts] == ["yes"] * 5, [v.failures for v in verdicts]
    assert all(v.reference != "qp:osqp" for v in verdicts)
    assert verdicts[3].cost_diff == pytest.approx(-1.8e-6, rel=1e-3)  # within OSQP's 1e-5
    # The same undercut from a backend that declares the default accuracy is WRONG, alone.
    highs = _candidate("qp:highs", _scaled(good, math.sqrt(1 - 3e-6 * J / u2)), tau)
    verdicts = verdict.judge(problem, [*agree, highs, free])
    assert [v.verified for v in verdicts] == ["yes"] * 3 + ["WRONG", "yes"]
    assert verdict.cost_tolerance("qp:osqp") > verdict.cost_tolerance("qp:piqp") == bench.TOL_COST


def test_the_conic_path_is_judged_from_its_result():
    # conic:clarabel keeps no raw point; its result's (u, x, R) is the answer the verdict reads.
    out = bench.run(
        sizes=[(15, 16)], repeat=1, backends=["conic:clarabel", "cvxpy:clarabel"], forms=["exact"]
    )
    assert [r.verified for r in out] == ["yes", "yes"], [r.note for r in out]
    assert out[0].reference == "cvxpy:clarabel" and abs(out[0].cost_diff) <= 2 * bench.TOL_COST


def test_summary_counts_a_dropped_backend_as_failed(rows):
    import dataclasses

    empty = np.array([])
    dropped = bench.SolverRow(
        30,
        32,
        "sampled",
        "qp:piqp",
        "skipped",
        empty,
        empty,
        empty,
        empty,
        note="skipped: timed out at 15:16",
    )
    unsupported = dataclasses.replace(dropped, backend="cvxpy:clarabel", note="skipped: ball")
    records = bench.summarize([rows[0], dropped, unsupported])
    assert [(r["backend"], r["cells"], r["success %"]) for r in records] == [("qp:piqp", 2, 50.0)]

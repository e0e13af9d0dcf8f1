"""Smoke test of the solver benchmark on a tiny size (no timing assertions)."""

import csv
import io
import json

import numpy as np
import pytest

from rgocp import scenario
from rgocp.bench import solvers as bench
from rgocp.errors import InvalidInputError

BACKENDS = ["qp:piqp", "cvxpy:clarabel"]


@pytest.fixture(scope="module")
def rows():
    return bench.run(sizes=[(15, 16)], repeat=1, backends=BACKENDS, timeout_s=120.0)


def test_run_checks_every_answer(rows):
    assert [r.backend for r in rows] == BACKENDS
    for r in rows:
        assert (r.N, r.M) == (15, 16)
        assert r.status == "solved" and r.verified == "yes", r.note
        assert r.total_ms.size == r.resolve_ms.size == 1
        assert r.residual <= bench.TOL_RESIDUAL
        assert abs(r.cost_diff) <= bench.TOL_COST
    assert abs(rows[0].cost - rows[1].cost) <= 1e-6 * rows[1].cost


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


def test_wrong_answer_is_flagged(rows):
    _, base = scenario.build(scenario.load("paper_prism"))  # the benchmark's problem
    problem = bench.problem_of_size(base, 15, 16)
    good = rows[0]
    u, x, R, mu = good.answer
    bad_mu = mu.copy()
    bad_mu[0, 0] += 2e-2  # the size of HiGHS's containment error measured in the issue
    bad = bench._row(
        problem,
        15,
        16,
        "qp:bad",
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

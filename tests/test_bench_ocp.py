"""``python -m rgocp.bench ocp`` and the IPOPT baseline: tables, costs, agreement; no timings."""

import dataclasses
import math
import sys

import numpy as np
import pytest

from rgocp.bench.__main__ import main
from rgocp.bench.ocp import BASELINE, COLUMNS, paper_problem
from rgocp.errors import InvalidInputError, SolverNotAvailableError
from rgocp.ocp import ConvexRGOCP, Halfspace
from rgocp.ocp.nlp import solve_nlp

RGOCP_METHODS = ["convex", "convex re-solve", "scp"]
IPOPT_METHODS = [BASELINE, "ipopt nlp (whole set)"]


def parse_table(text):
    lines = [line for line in text.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]
    return header, {row[0]: dict(zip(header, row, strict=True)) for row in rows}


@pytest.fixture(scope="module")
def problem():
    return paper_problem()[0]


@pytest.fixture(scope="module")
def convex(problem):
    result = ConvexRGOCP(problem).solve()
    assert result.success
    return result


def check_rgocp_rows(rows):
    for method in RGOCP_METHODS:
        row = rows[method]
        assert row["status"] == "solved"
        assert math.isfinite(float(row["cost"])) and float(row["cost"]) > 0
        assert float(row["total median ms"]) == pytest.approx(
            float(row["build ms"]) + float(row["solve ms"]), abs=0.02
        )
    assert float(rows["convex re-solve"]["build ms"]) == 0.0  # DPP: nothing rebuilt
    # SCP starts from the convex program and, without obstacles, must stay at its optimum.
    costs = [float(rows[m]["cost"]) for m in RGOCP_METHODS]
    assert costs == pytest.approx([costs[0]] * 3, rel=1e-6)


def test_ocp_benchmark_without_casadi_keeps_the_other_rows(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` now raises ImportError
    assert main(["ocp", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    header, rows = parse_table(out)
    assert tuple(header) == COLUMNS
    assert list(rows) == RGOCP_METHODS
    check_rgocp_rows(rows)
    assert all(row["ratio vs ipopt"] == "-" for row in rows.values())
    assert "pip install rgocp[nlp]" in out


@pytest.mark.slow  # over 5 s on 2 cores
def test_ocp_benchmark_prints_its_table(capsys):
    pytest.importorskip("casadi")
    assert main(["ocp", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    header, rows = parse_table(out)
    assert tuple(header) == COLUMNS
    assert list(rows) == RGOCP_METHODS + IPOPT_METHODS
    check_rgocp_rows(rows)
    for method in IPOPT_METHODS:
        assert rows[method]["status"] == "solved"
        assert math.isfinite(float(rows[method]["cost"]))
        assert int(rows[method]["iterations"]) > 0
    assert float(rows[BASELINE]["ratio vs ipopt"]) == 1.0
    convex = float(rows["convex"]["cost"])
    assert float(rows["ipopt nlp (whole set)"]["cost"]) == pytest.approx(convex, rel=1e-5)
    # Sampled velocity limits relax the exact ones: never a higher optimum.
    assert float(rows[BASELINE]["cost"]) <= convex * (1 + 1e-7)
    assert "2658 ms" in out


def unit_directions(count, seed):
    s = np.random.default_rng(seed).normal(size=(count, 3))
    return s / np.linalg.norm(s, axis=1, keepdims=True)


def velocity_excess(problem, out, directions):
    """Largest ``|v|_inf - v_max`` over the rollouts of ``u + R s`` for the given ``s``."""
    controls = out["u"][None] + out["R_delta"] * directions[:, None, :]
    x0 = np.broadcast_to(problem.x0, (len(directions), len(problem.x0)))
    X = problem.dynamics.rollout(x0, controls, problem.dt)
    return float(np.abs(X[:, :, problem.dynamics.velocity_indices]).max() - problem.v_max)


def test_whole_set_nlp_reaches_the_convex_optimum(problem, convex):
    pytest.importorskip("casadi")
    out = solve_nlp(problem, whole_set=True)
    assert out["status"] == "solved"
    assert out["cost"] == pytest.approx(convex.cost, rel=1e-5)
    assert out["R_delta"] == pytest.approx(convex.R_delta, rel=1e-5)
    # The cost is strongly convex in (u, R): the minimiser is unique, so u agrees as well.
    assert np.max(np.abs(out["u"] - convex.u_nominal)) < 1e-4 * problem.u_max
    # Independently of either formulation: dense random controls of the set respect the limits.
    assert velocity_excess(problem, out, unit_directions(20000, 1)) <= 1e-7
    assert np.max(np.abs(out["u"])) + out["R_delta"] <= problem.u_max + 1e-7
    X = problem.dynamics.rollout(
        np.broadcast_to(problem.x0, (len(problem.directions), 6)),
        out["u"][None] + out["R_delta"] * problem.directions[:, None, :],
        problem.dt,
    )
    ends = X[:, -1, problem.position_indices]
    assert np.max(np.abs(out["Lambda"] @ ends - problem.target_vertices)) < 1e-6
    assert np.min(out["Lambda"]) > -1e-7
    np.testing.assert_allclose(out["Lambda"].sum(axis=1), 1.0, atol=1e-9)


def test_paper_nlp_meets_its_limits_on_the_samples_only(problem, convex):
    pytest.importorskip("casadi")
    out = solve_nlp(problem)
    assert out["status"] == "solved"
    assert out["cost"] < convex.cost
    assert velocity_excess(problem, out, problem.directions) <= 1e-7
    # Between the samples some control of the set breaks the limit: that is why it is cheaper.
    assert velocity_excess(problem, out, unit_directions(20000, 2)) > 1e-4
    endpoint = out["x_nominal"][-1, problem.position_indices] - problem.nominal_endpoint
    assert np.max(np.abs(endpoint)) <= problem.delta_nom + 1e-7


def test_missing_casadi_names_the_extra(problem, monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(SolverNotAvailableError, match=r"pip install rgocp\[nlp\]"):
        solve_nlp(problem)


def test_problems_outside_the_baseline_are_rejected(problem):
    pytest.importorskip("casadi")
    floor = dataclasses.replace(problem, obstacles=(Halfspace([0.0, 0.0, -1.0], -1.4),))
    with pytest.raises(InvalidInputError, match="obstacles"):
        solve_nlp(floor)
    with pytest.raises(InvalidInputError, match="RGOCP"):
        solve_nlp("paper")

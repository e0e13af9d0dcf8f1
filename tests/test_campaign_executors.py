"""Executors give identical tables, and a failing case is a row, never a crashed campaign.

The campaign mixes solved and infeasible cases (a large orientation radius), each checked
against an independent solve. The serial, pool and Dask tables must agree in every column but
the timings. Dask is optional: its test skips when ``dask.distributed`` is not importable.
"""

import math

import pytest

from rgocp.campaign.case import CaseOptions, run_case
from rgocp.campaign.executors import PoolExecutor, SerialExecutor, make_executor
from rgocp.campaign.grid import Case, cases, parse_grid, validate
from rgocp.campaign.sweep import run_sweep
from rgocp.errors import InvalidInputError
from rgocp.ocp import solve
from rgocp.scenario import build, load

GRID = "target.orientation_radius=0.1,1.4,chaser.u_max=0.3,0.8"


def _comparable(rows):
    return [
        {
            k: "nan" if isinstance(v, float) and math.isnan(v) else v
            for k, v in r.items()
            if not k.endswith("_ms")
        }
        for r in rows
    ]


@pytest.fixture(scope="module")
def campaign():
    base = load("paper")
    listed = cases(base, parse_grid(GRID))
    validate(base, listed)  # every value is valid alone
    return base, listed


@pytest.fixture(scope="module")
def serial(campaign, tmp_path_factory):
    base, listed = campaign
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(base, listed, CaseOptions(), out, SerialExecutor(), fmt="csv")


def test_rows_match_independent_solves(campaign, serial):
    base, listed = campaign
    statuses = {r["status"] for r in serial.rows}
    assert "solved" in statuses and "infeasible" in statuses
    for case, row in zip(listed, serial.rows, strict=True):
        scenario = load(base)
        for key, value in case.overrides:
            table, name = key.split(".")
            scenario[table][name] = value
        if row["status"] == "invalid_input":
            with pytest.raises(InvalidInputError) as info:
                build(scenario)
            assert str(info.value) == row["reason"]
            continue
        _, problem = build(scenario)
        result = solve(problem)
        assert (result.status, result.reason) == (row["status"], row["reason"])
        if result.success:
            assert result.R_delta == row["R_delta"] and result.cost == row["cost"]
            assert row["certified"] is True
    assert sum(serial.statuses.values()) == len(listed)


def test_pool_gives_the_serial_table(campaign, serial, tmp_path):
    base, listed = campaign
    with PoolExecutor(2) as pool:
        rows = run_sweep(base, listed, CaseOptions(), tmp_path, pool, fmt="csv").rows
    assert _comparable(rows) == _comparable(serial.rows)


@pytest.mark.slow
def test_dask_local_gives_the_serial_table(campaign, serial, tmp_path):
    pytest.importorskip("dask.distributed", reason="Dask is an optional extra")
    base, listed = campaign
    with make_executor("local:2") as dask:
        assert dask.name == "dask local:2"
        rows = run_sweep(base, listed, CaseOptions(), tmp_path, dask, fmt="csv").rows
    assert _comparable(rows) == _comparable(serial.rows)


def test_a_case_that_cannot_be_solved_is_a_row_with_its_status(tmp_path):
    # Names are checked up front now (an unknown solver stops the campaign before any case), so
    # the failing cases are infeasible ones: each is a row with its status and reason.
    base = load("paper")
    listed = cases(base, parse_grid("chaser.v_max=0.05,0.06"))
    validate(base, listed)
    summary = run_sweep(base, listed, CaseOptions(), tmp_path, SerialExecutor(), fmt="csv")
    assert summary.statuses == {"infeasible": 2}
    for row in summary.rows:
        assert "v_max" in row["reason"]
        assert row["certified"] is False and math.isnan(row["R_delta"])


def test_executor_choice_errors():
    with pytest.raises(InvalidInputError, match="either `--workers`"):
        make_executor("local:2", workers=2)
    with pytest.raises(InvalidInputError, match="positive integer"):
        make_executor(None, workers=0)
    assert isinstance(make_executor(None, workers=1), SerialExecutor)


def test_quick_verification_column():
    base = load("paper")
    options = CaseOptions(verify=True)
    solved = run_case(base, Case(0, (("chaser.u_max", 0.8),)), options)
    infeasible = run_case(base, Case(1, (("chaser.u_max", 0.3),)), options)
    assert (solved["status"], solved["verified"]) == ("solved", True)
    assert (infeasible["status"], infeasible["verified"]) == ("infeasible", False)

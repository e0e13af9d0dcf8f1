"""Smoke test of ``python -m rgocp.bench hard``: rows print, certificates sit above the limit."""

import pytest
from test_bench_reach import parse_table

from rgocp.bench.__main__ import main
from rgocp.bench.hard_tumbles import COLUMNS, run


def test_hard_benchmark_prints_its_table(capsys):
    assert main(["hard", "--realisations", "2000", "--cases", "paper, 20 samples"]) == 0
    header, rows = parse_table(capsys.readouterr().out)
    assert tuple(header) == COLUMNS
    (row,) = rows
    # The certified set contains the realisations, so no certificate is below their limit; the
    # pad is not below the bare hull's measured miss.
    assert float(row["x limit"]) >= 1.0
    assert float(row["pad / miss"]) >= 1.0


def test_refused_cases_are_rows():
    (row,) = run(500, ["body, rate radius 0.02 (1 N)"])
    assert "R_delta (N)" in row or row["note"].startswith("refused")


def test_unknown_cases_are_named():
    with pytest.raises(ValueError, match="Unknown cases"):
        run(10, ["nope"])

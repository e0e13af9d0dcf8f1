"""Smoke test of ``python -m rgocp.bench hard``: rows print, certificates sit above the limit."""

import pytest
from test_bench_reach import parse_table

from rgocp.bench.__main__ import main
from rgocp.bench.hard_tumbles import _WIDE, CASES, COLUMNS, run


def test_hard_benchmark_prints_its_table(capsys):
    assert main(["hard", "--realisations", "2000", "--cases", "paper, 20 samples"]) == 0
    header, rows = parse_table(capsys.readouterr().out)
    assert tuple(header) == COLUMNS
    (row,) = rows
    # The certified set contains the realisations, so no certificate is below their limit; the
    # pad is not below the bare hull's measured miss.
    assert float(row["x limit"]) >= 1.0
    assert float(row["pad / miss"]) >= 1.0


def test_refused_cases_are_rows(monkeypatch):
    # An 80-degree orientation ball tumbling at 0.3 rad/s for 60 s: the pad is metres, so the
    # case is refused at once (0.4 s) with the key to change; the table keeps it as a row.
    case = ({"orientation_radius": 1.4, "omega": [0.0, 0.3, 0.0]}, {"N": 60, **_WIDE})
    monkeypatch.setitem(CASES, "refused", case)
    (row,) = run(500, ["refused"])
    assert "R_delta (N)" not in row
    assert row["note"].startswith("refused: The certified pad")
    assert "`target.samples`" in row["note"]


def test_unknown_cases_are_named():
    with pytest.raises(ValueError, match="Unknown cases"):
        run(10, ["nope"])

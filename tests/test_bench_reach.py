"""Smoke test of ``python -m rgocp.bench reach``: the table prints; no timing is asserted."""

import pytest

from rgocp.bench.__main__ import main
from rgocp.bench.reach import COLUMNS


def parse_table(text):
    lines = [line for line in text.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]
    return header, [dict(zip(header, row, strict=True)) for row in rows]


def test_reach_benchmark_prints_its_table(capsys):
    assert main(["reach", "--repeat", "1", "--samples", "30"]) == 0
    header, rows = parse_table(capsys.readouterr().out)
    assert tuple(header) == COLUMNS
    assert [(row["method"], row["samples"]) for row in rows] == [
        ("solve_ivp + Karcher", "30"),
        ("rgocp target_tube", "30"),
    ]
    baseline, tube = rows
    assert float(baseline["ratio vs baseline"]) == 1.0
    # The vectorised tube beats thirty separate solve_ivp calls by a wide margin (about 10x).
    assert float(tube["ratio vs baseline"]) > 1
    # Same samples, two independent integrators: the same enclosing radius.
    sample_radius = float(tube["final sample radius (rad)"])
    assert sample_radius == pytest.approx(float(baseline["final sample radius (rad)"]), abs=2e-6)
    padded = float(tube["padded radius (rad)"])
    assert padded == pytest.approx(sample_radius + float(tube["padding (rad)"]), abs=2e-6)
    assert baseline["padding (rad)"] == "none"


@pytest.mark.parametrize("samples", ["3", "30,x", ""])
def test_bad_sample_counts_are_rejected(samples, capsys):
    with pytest.raises(SystemExit):
        main(["reach", "--samples", samples])
    assert "--samples" in capsys.readouterr().err

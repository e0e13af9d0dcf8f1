"""``python -m rgocp.bench.campaign``: every executor row present and consistent; no timings."""

import math

import pytest

from rgocp.bench.campaign import format_table, main, notes, run


def _parse(text):
    lines = [line for line in text.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]
    return {row[0]: dict(zip(header, row, strict=True)) for row in rows}


@pytest.mark.slow
def test_small_run_has_every_row_and_the_same_statuses():
    rows = run(cases=4, repeat=1, workers=2, dask=False)
    assert [r.executor for r in rows] == ["hand loop", "one process", "pool:2"]
    assert all(r.cases == 4 and r.run_s > 0 for r in rows)
    # The campaign rows solved the same cases (the hand loop counts only the solved ones).
    assert rows[1].statuses == rows[2].statuses
    solved = rows[0].statuses.removeprefix("solved ")
    assert f"solved {solved}" in rows[1].statuses
    table = _parse(format_table(rows))
    assert table["one process"]["ratio vs one process"] == "1.00"
    ratio = float(table["pool:2"]["ratio vs one process"])
    assert ratio == pytest.approx(rows[2].rate / rows[1].rate, abs=0.006)
    text = notes(rows)
    # The overhead is reported, not bounded here (its size is the benchmark's finding): it is
    # finite and >= 0, since each case's total time contains its reach and OCP times, and the
    # note states the measured value.
    for row in rows[1:]:
        assert math.isfinite(row.overhead) and row.overhead >= 0
        line = f"campaign overhead in {row.executor}: {100 * row.overhead:.1f}% of the solve time"
        assert any(note.startswith(line) for note in text)
    assert any(line.startswith("pool:2 vs one process") for line in text)


def test_bad_arguments_exit_with_usage():
    with pytest.raises(SystemExit) as info:
        main(["--cases", "2"])
    assert info.value.code == 2

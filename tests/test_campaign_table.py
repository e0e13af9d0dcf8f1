"""The campaign table: exact round trips, resumption, and a campaign killed half way then rerun.

The kill test runs the real command in a subprocess with the default executor (the local pool),
kills it with SIGKILL once some rows are on disk, reruns the same command, and checks that the
rerun skipped the finished cases and that the final table equals an uninterrupted run's.
"""

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from rgocp.campaign.case import CaseOptions
from rgocp.campaign.executors import SerialExecutor
from rgocp.campaign.grid import cases, parse_grid
from rgocp.campaign.sweep import run_sweep
from rgocp.campaign.table import TableWriter, read_table
from rgocp.errors import InvalidInputError
from rgocp.scenario import load

FORMATS = [
    "csv",
    pytest.param(
        "parquet",
        marks=pytest.mark.skipif(
            __import__("importlib").util.find_spec("pyarrow") is None,
            reason="pyarrow not installed",
        ),
    ),
]

TYPES = {"case": "int", "a": "float", "name": "str", "ok": "bool", "n": "int"}


def _rows():
    return [
        {"case": 2, "a": 0.1 + 0.2, "name": 'comma, "quote"\nnewline', "ok": True, "n": 3},
        {"case": 0, "a": float("nan"), "name": "", "ok": False, "n": -1},
        {"case": 1, "a": float("inf"), "name": "x", "ok": True, "n": 0},
    ]


def _same(a, b):
    return a == b or (
        isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    )


@pytest.mark.parametrize("fmt", FORMATS)
def test_rows_round_trip_exactly_and_come_back_sorted(tmp_path, fmt):
    writer = TableWriter(tmp_path, {"what": "test"}, TYPES, fmt)
    for row in _rows():
        writer.append(row)
    writer.flush()
    again = TableWriter(tmp_path, {"what": "test"}, TYPES, fmt)  # a rerun sees the rows
    assert again.finished() == {0, 1, 2}
    path = again.close()
    assert path.name == f"table.{fmt}"
    rows = read_table(tmp_path)
    assert [r["case"] for r in rows] == [0, 1, 2]
    expected = sorted(_rows(), key=lambda r: r["case"])
    for got, want in zip(rows, expected, strict=True):
        assert all(_same(got[k], want[k]) for k in TYPES), (got, want)
    assert not (tmp_path / "rows.csv").exists() and not (tmp_path / "rows").exists()


def test_a_torn_csv_line_is_dropped_on_resume(tmp_path):
    writer = TableWriter(tmp_path, {}, TYPES, "csv")
    writer.append(_rows()[1])
    writer.append(_rows()[2])
    stream = tmp_path / "rows.csv"
    data = stream.read_bytes()
    stream.write_bytes(data[:-4])  # killed while writing the last row
    assert [r["case"] for r in read_table(tmp_path)] == [0]
    writer = TableWriter(tmp_path, {}, TYPES, "csv")
    assert writer.finished() == {0}
    writer.append(_rows()[2])
    assert writer.finished() == {0, 1}
    assert read_table(tmp_path)[1]["a"] == float("inf")


def test_another_campaign_in_the_same_folder_is_refused(tmp_path):
    TableWriter(tmp_path, {"grid": "a"}, TYPES, "csv")
    with pytest.raises(InvalidInputError, match="holds another campaign"):
        TableWriter(tmp_path, {"grid": "b"}, TYPES, "csv")


def test_resume_in_process_skips_finished_cases(tmp_path):
    base = load("paper")
    campaign = cases(base, parse_grid("chaser.u_max=0.3,0.8"))
    first = run_sweep(
        base, campaign[:1], CaseOptions(), tmp_path / "a", SerialExecutor(), fmt="csv"
    )
    assert first.ran == 1
    with pytest.raises(InvalidInputError, match="another campaign"):  # other cases
        run_sweep(base, campaign, CaseOptions(), tmp_path / "a", SerialExecutor(), fmt="csv")
    full = run_sweep(base, campaign, CaseOptions(), tmp_path / "b", SerialExecutor(), fmt="csv")
    again = run_sweep(base, campaign, CaseOptions(), tmp_path / "b", SerialExecutor(), fmt="csv")
    assert (full.ran, full.skipped) == (2, 0)
    assert (again.ran, again.skipped) == (0, 2)
    assert _without_times(again.rows) == _without_times(full.rows)
    assert [r["total_ms"] for r in again.rows] == [r["total_ms"] for r in full.rows]  # not rerun
    assert [r["status"] for r in full.rows] == ["infeasible", "solved"]
    assert "u_max" in full.rows[0]["reason"]


def _without_times(rows):
    """The rows without the timing columns, NaN made comparable (NaN != NaN)."""
    return [
        {k: "nan" if _same(v, math.nan) else v for k, v in r.items() if not k.endswith("_ms")}
        for r in rows
    ]


def _processes_in(folder):
    """Pids of the processes whose working folder is ``folder`` (Linux /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.readlink(f"/proc/{entry}/cwd") == str(folder):
                    found.append(int(entry))
            except OSError:
                continue
    return found


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs Linux /proc to see the workers")
def test_campaign_killed_half_way_resumes_to_the_same_table(tmp_path):
    # CSV streams each row at once, so the kill lands after a known few rows whatever the speed.
    grid = "chaser.u_max=0.4:0.8:6,target.orientation_radius=0.1,0.2"
    total = 12
    command = [sys.executable, "-m", "rgocp.cli", "sweep", "paper", "--grid", grid]
    command += ["--out", "c", "--workers", "2", "--format", "csv", "--no-figures"]
    process = subprocess.Popen(
        command, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    stream = tmp_path / "c" / "rows.csv"
    deadline = time.monotonic() + 120
    while not (stream.exists() and stream.read_bytes().count(b"\n") >= 3):  # header + 2 rows
        assert process.poll() is None, "the campaign ended before it was killed"
        assert time.monotonic() < deadline, "no rows written within 120 s"
        time.sleep(0.01)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    deadline = time.monotonic() + 15
    while _processes_in(tmp_path):  # the pool's workers see their parent die and end
        assert time.monotonic() < deadline, f"orphan workers: {_processes_in(tmp_path)}"
        time.sleep(0.1)
    done_before = len(read_table(tmp_path / "c"))
    assert 2 <= done_before < total, done_before
    assert not (tmp_path / "c" / "table.csv").exists()  # it really stopped half way
    rerun = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{total - done_before} run now" in rerun.stdout
    assert f"{done_before} already in the table" in rerun.stdout
    resumed = read_table(tmp_path / "c")
    base = load("paper")
    reference = run_sweep(
        base,
        cases(base, parse_grid(grid)),
        CaseOptions(),
        tmp_path / "ref",
        SerialExecutor(),
        fmt="csv",
    )
    assert [r["case"] for r in resumed] == list(range(total))
    assert _without_times(resumed) == _without_times(reference.rows)

"""Benchmark of the campaign machinery: throughput of each executor and the machinery's overhead.

On the built-in scenario ``paper``, one campaign of ``--cases`` cases (a grid of orientation
radius and two control limits, mostly solvable), in ``--repeat`` rounds (each executor once
a round) after one warm-up case (a plain solve and a one-case campaign):

- ``hand loop``: ``scenario.build`` + ``rgocp.ocp.solve`` per case in a plain loop, no table,
  no campaign code: the baseline of the overhead;
- ``one process``: :func:`rgocp.campaign.run_sweep` with the serial executor;
- ``pool:W``: the local process pool (a new pool each run: its start is included);
- ``dask local:W``: a Dask ``LocalCluster`` (started each run).

Each executor is started and its workers warmed up (one two-step solve each) before the run;
that start is timed apart (``start s``) and is included in ``cases/s incl. start``.

Columns: ``start s`` (executor start), ``run s`` (cases, table included), ``cases/s`` on the run,
``cases/s incl. start``, the ratio of cases/s to ``one process``, and ``case ms``, the median
time of one case inside its worker: when it is longer in the pool than in one process, the
workers did not have a core each (other work shares the machine); ``occupancy``, the time the
workers spent inside cases over ``workers x run s``: near 1 when the machinery keeps every
worker busy, whatever the load. Below the table, the overhead
of the campaign (``one process`` against ``hand loop``: table, overrides, scheduling). Medians
of the runs. The load average is printed: the machine may be shared, and a pool on 2 cores can only
reach 2x when nothing else runs.
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:  # one BLAS thread: the pool already puts a process on each core
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

import argparse
import statistics
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter

__all__ = ["CampaignRow", "format_table", "main", "run"]


@dataclass(frozen=True)
class CampaignRow:
    """Medians over the runs of one executor; times in s.

    ``overhead``: what the campaign adds to the solves, as a fraction of them: in each worker
    ``total_ms - reach_ms - ocp_ms`` (overrides, resolution, checks), plus the time spent on the
    table in the campaign's process, over the sum of ``reach_ms + ocp_ms``. Times measured in
    the same process over the same cases, so a loaded machine scales both sides alike.
    """

    executor: str
    runs: int
    start_s: float
    run_s: float
    cases: int
    statuses: str
    case_ms: float
    overhead: float = float("nan")
    busy_s: float = float("nan")
    workers: int = 1

    @property
    def occupancy(self) -> float:
        """Fraction of ``workers x run s`` the workers spent inside cases."""
        return self.busy_s / (self.workers * self.run_s)

    @property
    def rate(self) -> float:
        return self.cases / self.run_s

    @property
    def rate_with_start(self) -> float:
        return self.cases / (self.start_s + self.run_s)


def _grid(count: int) -> str:
    radii = max(2, count // 2)
    return f"target.orientation_radius=0.05:0.3:{radii},chaser.u_max=0.5,0.8"


def _hand_loop(base: dict, campaign: Sequence) -> tuple[float, str, float]:
    from ..ocp import solve
    from ..scenario import build, resolve

    start = perf_counter()
    solved = 0
    times = []
    for case in campaign:
        begin = perf_counter()
        scenario = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
        for key, value in case.overrides:
            table, name = key.split(".")
            scenario[table][name] = value
        _, problem = build(resolve(scenario))
        solved += solve(problem).success
        times.append(1e3 * (perf_counter() - begin))
    return perf_counter() - start, f"solved {solved}", statistics.median(times)


def _timed_sweep(base: dict, campaign: Sequence, make: Callable) -> tuple[float, float, str, float]:
    from ..campaign import CaseOptions, run_sweep

    start = perf_counter()
    executor = make()
    executor.start(base, CaseOptions())
    started = perf_counter()
    try:
        with tempfile.TemporaryDirectory() as folder:
            summary = run_sweep(base, campaign, CaseOptions(), Path(folder), executor)
    finally:
        executor.close()
    ran = perf_counter()
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(summary.statuses.items()))
    case_ms = statistics.median(r["total_ms"] for r in summary.rows)
    solves = sum(r["reach_ms"] + r["ocp_ms"] for r in summary.rows)
    added = sum(r["total_ms"] - r["reach_ms"] - r["ocp_ms"] for r in summary.rows)
    overhead = (added + 1e3 * summary.table_s) / solves
    busy = 1e-3 * sum(r["total_ms"] for r in summary.rows)
    return started - start, ran - started, statuses, case_ms, overhead, busy


def run(cases: int = 24, repeat: int = 3, workers: int = 2, dask: bool = True) -> list[CampaignRow]:
    """Time each executor ``repeat`` times on a campaign of about ``cases`` cases."""
    from ..campaign import PoolExecutor, SerialExecutor, make_executor
    from ..campaign.grid import cases as make_cases
    from ..campaign.grid import parse_grid
    from ..scenario import load

    base = load("paper")
    campaign = make_cases(base, parse_grid(_grid(cases)))
    _hand_loop(base, campaign[:1])  # warm-up: imports, first compilation
    _timed_sweep(base, campaign[:1], SerialExecutor)  # and the table's (pyarrow's) imports
    rows = []
    methods: list[tuple[str, Callable | None]] = [
        ("hand loop", None),
        ("one process", SerialExecutor),
        (f"pool:{workers}", lambda: PoolExecutor(workers)),
    ]
    if dask:
        try:
            import dask.distributed

            methods.append((f"dask local:{workers}", lambda: make_executor(f"local:{workers}")))
        except ImportError:
            print("dask row left out: dask.distributed is not installed (pip install rgocp[dask])")
    # Rounds: every executor once per round, so that a change of the machine's load in the
    # course of the benchmark falls on every row alike.
    times: dict[str, list[tuple[float, ...]]] = {name: [] for name, _ in methods}
    statuses: dict[str, str] = {}
    for _ in range(repeat):
        for name, make in methods:
            if make is None:
                elapsed, statuses[name], case_ms = _hand_loop(base, campaign)
                times[name].append((0.0, elapsed, case_ms, float("nan"), elapsed))
            else:
                start_s, run_s, statuses[name], case_ms, extra, busy_s = _timed_sweep(
                    base, campaign, make
                )
                times[name].append((start_s, run_s, case_ms, extra, busy_s))
    for name, _ in methods:
        starts, runs, case_times, overheads, busy = zip(*times[name], strict=True)
        rows.append(
            CampaignRow(
                name,
                repeat,
                statistics.median(starts),
                statistics.median(runs),
                len(campaign),
                statuses[name],
                statistics.median(case_times),
                statistics.median(overheads),
                statistics.median(busy),
                workers if ":" in name else 1,
            )
        )
    return rows


def format_table(rows: Sequence[CampaignRow]) -> str:
    """A markdown table with the ratios to ``one process`` and the overhead to ``hand loop``."""
    by = {r.executor: r for r in rows}
    serial = by.get("one process")
    lines = [
        "| executor | runs | start s | run s | cases/s | cases/s incl. start | ratio vs one "
        "process | case ms | occupancy | statuses |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r.rate / serial.rate if serial else float("nan")
        lines.append(
            f"| {r.executor} | {r.runs} | {r.start_s:.2f} | {r.run_s:.2f} | {r.rate:.2f} | "
            f"{r.rate_with_start:.2f} | {ratio:.2f} | {r.case_ms:.0f} | {r.occupancy:.2f} | "
            f"{r.statuses} |"
        )
    return "\n".join(lines)


def notes(rows: Sequence[CampaignRow]) -> list[str]:
    """The aims, each with the measured value."""
    by = {r.executor: r for r in rows}
    out = []
    hand, serial = by.get("hand loop"), by.get("one process")
    for row in rows:
        if row.overhead == row.overhead:  # not NaN
            out.append(
                f"campaign overhead in {row.executor}: {100 * row.overhead:.1f}% of the solve "
                "time (overrides, resolution, table; aim < 10%)"
            )
    if hand and serial:
        change = (serial.run_s - hand.run_s) / hand.run_s
        out.append(
            f"one process vs hand loop, wall: {100 * change:+.1f}% (the same, end to end; "
            "sensitive to the machine's load between the two)"
        )
    pool = next((r for r in rows if r.executor.startswith("pool:")), None)
    dask = next((r for r in rows if r.executor.startswith("dask")), None)
    if pool and serial:
        out.append(
            f"{pool.executor} vs one process: {pool.rate / serial.rate:.2f}x on the run, "
            f"{pool.rate_with_start / serial.rate:.2f}x with the pool's start (aim >= 1.8x)"
        )
    if dask and pool:
        out.append(
            f"{dask.executor} vs {pool.executor}: {dask.rate / pool.rate:.2f}x on the run, "
            f"{dask.rate_with_start / pool.rate_with_start:.2f}x with the starts (aim >= 0.8x)"
        )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rgocp.bench.campaign", description=__doc__)
    parser.add_argument("--cases", type=int, default=24, help="campaign size (even, >= 4)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each executor")
    parser.add_argument("--workers", type=int, default=2, help="workers of the pool and Dask")
    parser.add_argument("--no-dask", action="store_true", help="leave the Dask row out")
    args = parser.parse_args(argv)
    if args.cases < 4 or args.repeat < 1 or args.workers < 1:
        parser.error("expected --cases >= 4, --repeat >= 1, --workers >= 1")
    load_before = os.getloadavg()
    rows = run(args.cases, args.repeat, args.workers, not args.no_dask)
    load_after = os.getloadavg()
    print(
        f"Campaign of {rows[0].cases} cases of the scenario 'paper' on {os.cpu_count()} cores "
        f"(BLAS 1 thread; medians of {args.repeat} runs; load average 1 min "
        f"{load_before[0]:.2f} before, {load_after[0]:.2f} after: other work shares the cores "
        "when it exceeds 0).\n"
    )
    print(format_table(rows))
    print()
    for note in notes(rows):
        print(f"- {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A campaign from start to end: check, resume, run every remaining case, write the table.

:func:`run_sweep` is what ``rgocp sweep`` runs, usable from Python too. Everything that can be wrong
with the input is checked before any case runs (:func:`rgocp.campaign.grid.validate`, the table
folder, the executor's connection). Cases already in the table are skipped, so the same call
after an interruption finishes the campaign.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter
from typing import Any

from .case import CaseOptions, result_columns
from .executors import Executor
from .grid import Case
from .table import TableWriter, column_types, default_format

__all__ = ["SweepSummary", "blocking_limits", "describe", "run_sweep", "summarise"]


@dataclass(frozen=True)
class SweepSummary:
    """What a campaign did: its table, case counts by status and, for the infeasible, by limit.

    ``wall_s`` is the whole call; ``table_s`` the part of it spent reading and writing the table.
    """

    table: Path
    cases: int
    skipped: int
    ran: int
    statuses: dict[str, int]
    blocking: dict[str, int]
    wall_s: float
    executor: str
    table_s: float = 0.0
    rows: list[dict[str, Any]] = field(repr=False, default_factory=list)

    def format(self) -> str:
        """A few lines for the terminal."""
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items()))
        lines = [
            f"cases        {self.cases} ({self.ran} run now with {self.executor}, "
            f"{self.skipped} already in the table)",
            f"statuses     {statuses}",
        ]
        if self.blocking:
            why = ", ".join(f"{k}: {v}" for k, v in sorted(self.blocking.items(), key=_by_count))
            lines.append(f"not solved   {why}")
        rate = self.ran / self.wall_s if self.wall_s > 0 else float("nan")
        lines.append(f"time         {self.wall_s:.1f} s ({rate:.2f} cases/s)")
        lines.append(f"wrote        {self.table}")
        return "\n".join(lines)


def _by_count(item: tuple[str, int]) -> tuple[int, str]:
    return -item[1], item[0]


def describe(
    base: Mapping[str, Any], cases: Sequence[Case], options: CaseOptions, source: Mapping
) -> dict[str, Any]:
    """The identity of a campaign (``campaign.json``): a rerun resumes only the same one."""
    listing = json.dumps([[c.index, c.overrides] for c in cases], sort_keys=True)
    return {
        "scenario": dict(base),
        "source": dict(source),
        "cases": len(cases),
        "cases_sha256": hashlib.sha256(listing.encode()).hexdigest(),
        "options": options.describe(),
    }


_RISES = re.compile(r"`(\w+)` rises")


def blocking_limits(row: Mapping[str, Any]) -> str:
    """Which limits block an unsolved case, read from its reason (for the summary only)."""
    reason = str(row.get("reason", ""))
    names = _RISES.findall(reason)
    if "state box widens" in reason:
        names.append("state box")
    if "obstacles move back" in reason:
        names.append("obstacles")
    if names:
        return " + ".join(names)
    return f"{row.get('status')}: {reason[:60]}"


def summarise(rows: Sequence[Mapping[str, Any]]) -> tuple[dict[str, int], dict[str, int]]:
    """Counts by status, and of the unsolved by blocking limits."""
    statuses = Counter(str(r["status"]) for r in rows)
    blocking = Counter(blocking_limits(r) for r in rows if r["status"] != "solved")
    return dict(statuses), dict(blocking)


def run_sweep(
    base: Mapping[str, Any],
    cases: Sequence[Case],
    options: CaseOptions,
    out: str | Path,
    executor: Executor,
    *,
    fmt: str = "auto",
    source: Mapping[str, Any] | None = None,
    progress: Callable[[int, int], Any] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> SweepSummary:
    """Run a campaign into the folder ``out`` (resuming it if it is there); return its summary.

    Parameters
    ----------
    base : dict
        The resolved scenario the cases override.
    cases : sequence of Case
        Already validated (:func:`rgocp.campaign.grid.validate`).
    options : CaseOptions
    out : path
        The campaign folder (:mod:`rgocp.campaign.table`).
    executor : Executor
        Not closed here.
    fmt : {"auto", "parquet", "csv"}
    source : dict, optional
        How the cases were given (grid, list file, samples and seed), recorded in campaign.json.
    progress : callable, optional
        ``progress(total, initial)`` returns an object with ``update(n)`` and ``close()``
        (tqdm's signature), for a progress bar.
    on_row : callable, optional
        Called with each row as it is written.
    """
    start = perf_counter()
    fmt = default_format(fmt)
    parameters = [dict(c.parameters()) for c in cases]
    names = list(parameters[0]) if parameters else []
    types = {"case": "int"} | column_types(parameters, names) | result_columns(options)
    table_start = perf_counter()
    writer = TableWriter(out, describe(base, cases, options, source or {}), types, fmt)
    finished = writer.finished()
    table_s = perf_counter() - table_start
    remaining = [c for c in cases if c.index not in finished]
    if remaining:
        executor.start(base, options)
    bar = progress(len(cases), len(cases) - len(remaining)) if progress else None
    try:
        for row in executor.run(base, remaining, options):
            tick = perf_counter()
            writer.append(row)
            table_s += perf_counter() - tick
            if on_row is not None:
                on_row(row)
            if bar is not None:
                bar.update(1)
    finally:
        writer.flush()
        if bar is not None:
            bar.close()
    tick = perf_counter()
    table = writer.close()
    rows = writer.rows()
    table_s += perf_counter() - tick
    statuses, blocking = summarise(rows)
    return SweepSummary(
        table=table,
        cases=len(cases),
        skipped=len(cases) - len(remaining),
        ran=len(remaining),
        statuses=statuses,
        blocking=blocking,
        wall_s=perf_counter() - start,
        executor=executor.name,
        table_s=table_s,
        rows=rows,
    )

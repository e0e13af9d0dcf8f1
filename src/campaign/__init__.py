"""Campaigns: the earliest guaranteed interception time, and many cases of a scenario at once.

- :func:`find_earliest`: the smallest final time on the scenario's ``dt`` grid whose RG-OCP is
  feasible, with the certified solution there and the reason one step earlier fails.
- :func:`run_sweep`: every case of a grid, a list or a Monte Carlo draw, solved and checked on an
  executor (this process, a local process pool, or Dask), streamed to a resumable table.

Dask, pyarrow, tqdm and matplotlib are optional; nothing here imports them until used. The
names load on first use, so that the command line stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Axis": "grid",
    "Case": "grid",
    "CaseOptions": "case",
    "DaskExecutor": "executors",
    "EarliestResult": "earliest",
    "Evaluation": "earliest",
    "PoolExecutor": "executors",
    "SerialExecutor": "executors",
    "SweepSummary": "sweep",
    "cases": "grid",
    "find_earliest": "earliest",
    "make_executor": "executors",
    "parse_grid": "grid",
    "read_table": "table",
    "run_case": "case",
    "run_sweep": "sweep",
    "validate": "grid",
}

__all__ = [
    "Axis",
    "Case",
    "CaseOptions",
    "DaskExecutor",
    "EarliestResult",
    "Evaluation",
    "PoolExecutor",
    "SerialExecutor",
    "SweepSummary",
    "cases",
    "find_earliest",
    "make_executor",
    "parse_grid",
    "read_table",
    "run_case",
    "run_sweep",
    "validate",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)

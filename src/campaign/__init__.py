"""Campaigns: the earliest guaranteed interception time, and many cases of a scenario at once.

- :func:`earliest`: the smallest final time on the scenario's ``dt`` grid whose RG-OCP is
  feasible, with the certified solution there and the reason one step earlier fails.
- :func:`sweep`: every case of a grid, a list or a Monte Carlo draw, solved and checked on an
  executor (this process, a local process pool, or Dask), streamed to a resumable table.

Dask, pyarrow, tqdm and matplotlib are optional; nothing here imports them until used.
"""

from __future__ import annotations

from .case import CaseOptions, run_case
from .earliest import EarliestResult, Evaluation, earliest
from .executors import DaskExecutor, PoolExecutor, SerialExecutor, make_executor
from .grid import Axis, Case, cases, parse_grid, validate
from .sweep import SweepSummary, sweep
from .table import read_table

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
    "earliest",
    "make_executor",
    "parse_grid",
    "read_table",
    "run_case",
    "sweep",
    "validate",
]

"""One case of a campaign: overrides -> resolved scenario -> build -> solve -> check -> one row.

Nothing a case does raises: malformed combinations come back as status ``"invalid_input"``,
anything unexpected as status ``"error"`` with the exception in the reason, so one bad case never
stops a campaign.

Row columns (after ``case`` and the parameters):

- ``status``, ``reason``: the solve's (:data:`rgocp.ocp.result.STATUSES`, or the two above);
- ``R_delta`` (N), ``cost``, ``T_f`` (s, the horizon solved), ``certified`` (a solved result
  carrying the guarantee: :attr:`rgocp.ocp.RGOCPResult.certified`);
- with ``earliest``: the row's solve is at the earliest feasible horizon (or the last one searched
  when none is feasible), and ``earliest_T_f`` (s, NaN when none), ``reason_below`` (why one step
  earlier fails), ``monotone`` (:mod:`rgocp.campaign.earliest`) follow;
- with ``verify``: ``verified``, a quick independent check of a solved case
  (:func:`rgocp.verify.verify` with :data:`QUICK` draws; false for an unsolved one);
- ``reach_ms``, ``ocp_ms``: building the tube and problem, and the wall time of
  :func:`rgocp.ocp.solve` (an infeasible case's diagnosis included), summed over the horizons
  solved with ``earliest``; ``total_ms``: the case's whole time in the worker, so that
  ``total_ms - reach_ms - ocp_ms`` is what the campaign adds to the case (overrides, checks).
"""

from __future__ import annotations

import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from time import perf_counter
from typing import Any

from ..errors import InvalidInputError
from .grid import Case

__all__ = ["QUICK", "CaseOptions", "result_columns", "run_case", "warm_up"]

#: Draws of the quick verification (``verify``): cheap, about 0.2 s on the paper's case.
QUICK = {"samples": 200, "controls": 50, "lp_samples": 10, "points": 20}


@dataclass(frozen=True)
class CaseOptions:
    """What each case computes besides the solve."""

    earliest: bool = False
    t_max: float | None = None
    stride: int | None = None
    verify: bool = False

    def describe(self) -> dict[str, Any]:
        return {
            "earliest": self.earliest,
            "t_max": self.t_max,
            "stride": self.stride,
            "verify": self.verify,
        }


def result_columns(options: CaseOptions) -> dict[str, str]:
    """The result columns of a row and their types, in order."""
    columns = {
        "status": "str",
        "reason": "str",
        "R_delta": "float",
        "cost": "float",
        "T_f": "float",
        "certified": "bool",
    }
    if options.earliest:
        columns |= {"earliest_T_f": "float", "reason_below": "str", "monotone": "bool"}
    if options.verify:
        columns["verified"] = "bool"
    return columns | {"reach_ms": "float", "ocp_ms": "float", "total_ms": "float"}


def run_case(base: Mapping[str, Any], case: Case, options: CaseOptions) -> dict[str, Any]:
    """Run one case and return its row (never raises for the case's own failures)."""
    from .grid import apply_overrides

    start = perf_counter()
    row: dict[str, Any] = {"case": case.index, **case.parameters()}
    nan = float("nan")
    row |= {"status": "", "reason": "", "R_delta": nan, "cost": nan, "T_f": nan}
    row |= {"certified": False, "reach_ms": 0.0, "ocp_ms": 0.0}
    if options.earliest:
        row |= {"earliest_T_f": nan, "reason_below": "", "monotone": True}
    if options.verify:
        row["verified"] = False
    try:
        scenario = apply_overrides(base, case.overrides)
        if options.earliest:
            _earliest(scenario, options, row)
        else:
            _single(scenario, row)
        if options.verify and row["status"] == "solved":
            row["verified"] = _quick_verify(row.pop("_objects"), scenario)
        row.pop("_objects", None)
    except InvalidInputError as exc:
        row.pop("_objects", None)
        row |= {"status": "invalid_input", "reason": str(exc), "certified": False}
    except Exception as exc:  # a case must never stop the campaign: report it as a row
        row.pop("_objects", None)
        where = traceback.extract_tb(exc.__traceback__)[-1]
        row |= {
            "status": "error",
            "reason": f"{type(exc).__name__}: {exc} (at {where.filename}:{where.lineno})",
            "certified": False,
        }
    row["total_ms"] = 1e3 * (perf_counter() - start)
    return row


def _single(scenario: Mapping[str, Any], row: dict[str, Any]) -> None:
    from .earliest import solve_horizon

    evaluation, tube, problem, result = solve_horizon(scenario, scenario["chaser"]["N"])
    row["T_f"] = evaluation.T_f
    _fill(row, evaluation.status, evaluation.reason, result)
    row["reach_ms"], row["ocp_ms"] = evaluation.reach_ms, evaluation.ocp_ms
    row["_objects"] = (tube, problem, result)


def _earliest(scenario: Mapping[str, Any], options: CaseOptions, row: dict[str, Any]) -> None:
    from .earliest import find_earliest

    found = find_earliest(scenario, t_max=options.t_max, stride=options.stride)
    at = next(e for e in found.evaluations if e.N == found.N)
    row["T_f"] = found.T_f
    _fill(row, at.status, at.reason, found.result)
    row["earliest_T_f"] = found.T_f if found.found else float("nan")
    row["reason_below"] = found.reason_below
    row["monotone"] = found.monotone
    row["reach_ms"] = sum(e.reach_ms for e in found.evaluations)
    row["ocp_ms"] = sum(e.ocp_ms for e in found.evaluations)
    row["_objects"] = (found.tube, found.problem, found.result)


def _fill(row: dict[str, Any], status: str, reason: str, result: Any) -> None:
    row["status"], row["reason"] = status, reason
    if result is not None:
        row["R_delta"] = float(result.R_delta)
        row["cost"] = float(result.cost)
        row["certified"] = bool(result.success and result.certified)


def _quick_verify(objects: tuple[Any, Any, Any], scenario: Mapping[str, Any]) -> bool:
    from ..scenario import target_body
    from ..verify import verify

    tube, problem, result = objects
    body, ball = target_body(scenario)
    return bool(verify(tube, body, ball, problem, result, **QUICK).verified)


def warm_up(base: Mapping[str, Any]) -> None:
    """Load everything a case needs and solve a two-step version of ``base`` once.

    A fresh worker otherwise spends its first case importing cvxpy and the solvers and filling
    their caches; executors call this once per worker when they start.
    """
    from .earliest import solve_horizon

    try:
        solve_horizon(base, 2)
    except Exception:  # the warm-up's only purpose is loading code: the cases report errors
        pass

"""Benchmark: target enclosures x containment forms on the built-in ``paper`` scenario.

For each enclosure of the target at ``T_f`` (the paper's prism around the padded geodesic ball,
the lifted sample hull with its certified first- or second-order pad) and each containment form
of the RG-OCP (the paper's 32 sampled directions, the facets of 256 sampled endpoints, the exact
ellipsoid), the table gives the samples, the pad, the certified ``R_delta``, its ratio to the
*limit*, and the reach and OCP times (medians of ``repeat`` runs after a warm-up, BLAS on one
thread).

The limit is the smallest ``R_delta`` that reaches every one of ``realisations`` target
realisations propagated independently (scipy ``solve_ivp``, :func:`rgocp.verify` 's sampler):
the same program, exact containment, with the realisations' hull as the target and no pad. No
certificate can go below it (up to the sampling of the truth, which can only lower it), so
``ratio`` is the price of the guarantee. The IPOPT NLP of the paper, run in the same process, is
the baseline of the end-to-end time: ``x ipopt`` is its time over a row's reach + OCP.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from .. import scenario as scenarios
from ..geometry import TargetSet
from ..ocp import QPRGOCP, ConicRGOCP, ConvexRGOCP
from ..verify import _target_grasp_points
from .tables import markdown_table

__all__ = ["format_table", "run"]

COLUMNS = (
    "enclosure",
    "containment",
    "backend",
    "samples",
    "pad (mm)",
    "R_delta (N)",
    "x limit",
    "reach ms",
    "ocp ms",
    "total ms",
    "x ipopt",
    "certified",
)


def _median_ms(function: Callable[[], object], repeat: int) -> tuple[float, object]:
    value = function()  # warm-up (imports, caches)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        times.append(1e3 * (time.perf_counter() - start))
    return float(np.median(times)), value


def _enclosures(samples: Sequence[int]) -> list[tuple[str, int, dict]]:
    """(label, samples, scenario target overrides)."""
    rows = [("paper prism (ball pad)", 2000, {"enclosure": "prism", "samples": 2000})]
    for count in samples:
        rows.append(
            (
                "lifted, order 1",
                count,
                {"enclosure": "lifted", "samples": count, "pad_order": "first"},
            )
        )
        rows.append(
            (
                "lifted, order 2",
                count,
                {"enclosure": "lifted", "samples": count, "pad_order": "second"},
            )
        )
    return rows


def run(
    repeat: int = 5, samples: Sequence[int] = (100, 210, 300), realisations: int = 20_000
) -> tuple[list[dict], float, float]:
    """Measure every (enclosure, containment) pair; return rows, the limit and IPOPT's ms."""
    base = scenarios.load("paper")
    tube, problem = scenarios.build(base)
    body, ball = scenarios.target_body(base)
    truth = _target_grasp_points(tube, body, ball, realisations, np.random.default_rng(1))
    limit_problem = dataclasses.replace(problem, target=TargetSet(truth), containment="exact")
    # The direct Clarabel form: the cvxpy form of 20,000 cone rows needs about 27 GiB.
    limit = ConicRGOCP(limit_problem).solve().R_delta

    from ..ocp.solve import make_solver

    ipopt_ms, _ = _median_ms(
        lambda: make_solver(
            dataclasses.replace(problem, containment="sampled"), "nlp:ipopt"
        ).solve(),
        max(1, repeat // 2),
    )
    rows = []
    forms = (
        ("sampled", "qp:piqp", 32),
        ("facets", "qp:piqp", 256),
        ("exact", "cvxpy:clarabel", 32),
        ("exact", "conic:clarabel", 32),
    )
    for label, count, overrides in _enclosures(samples):
        data = scenarios.resolve({"target": overrides})
        try:
            reach_ms, built = _median_ms(lambda data=data: scenarios.build(data), repeat)
        except Exception as exc:  # an enclosure that cannot certify this case is a row too
            rows.append({"enclosure": label, "samples": count, "note": str(exc)})
            continue
        tube, problem = built
        target = problem.target
        for form, backend, directions in forms:
            p = dataclasses.replace(problem, containment=form, directions=directions)

            def solve(p=p, backend=backend):
                if backend.startswith("qp:"):
                    return QPRGOCP(p, backend[3:]).solve()
                if backend.startswith("conic:"):
                    return ConicRGOCP(p).solve()
                return ConvexRGOCP(p).solve()

            ocp_ms, result = _median_ms(solve, repeat)
            rows.append(
                {
                    "enclosure": label,
                    "containment": f"{form} ({directions})" if form != "exact" else form,
                    "backend": backend,
                    "samples": count,
                    "pad (mm)": 1e3 * target.pad,
                    "R_delta (N)": result.R_delta,
                    "x limit": result.R_delta / limit,
                    "reach ms": reach_ms,
                    "ocp ms": ocp_ms,
                    "total ms": reach_ms + ocp_ms,
                    "x ipopt": ipopt_ms / (reach_ms + ocp_ms),
                    "certified": result.certified,
                }
            )
    return rows, limit, ipopt_ms


def format_table(rows: Sequence[dict]) -> str:
    """A markdown table of :func:`run`'s rows (a row's ``note`` replaces its last cell)."""
    return markdown_table(
        rows, COLUMNS, lambda column: column == "R_delta (N)", lambda _, note: note
    )

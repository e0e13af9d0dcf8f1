"""Benchmark of the nonlinear chaser (scenario ``drag``): SCP against the IPOPT NLP.

Rows, all on the built-in scenario ``drag`` (quadratic drag ``c = 0.05 1/m``, N = 30, M = 32):

- ``scp sampled``: :class:`~rgocp.ocp.scp.SCPRGOCP` with ``formulation="sampled"``, the paper's
  sampled problem, built and solved (end to end);
- ``nlp:ipopt``: the same sampled problem as one NLP with the model's RK4 in CasADi, IPOPT
  (:func:`~rgocp.ocp.nlp.solve_nlp`), graph build included;
- ``scp certified``: the certified (Brouwer) formulation, end to end, with its cost premium;
- ``convex (paper)``: one solve of the convex program of the linear paper problem of the same
  size, the reference for the time of one SCP iteration;
- ``infeasible``: ``drag`` with ``v_max = 0.1 m/s``, which no control set meets.

Times are medians of ``repeat`` runs (IPOPT: ``nlp_repeat`` runs, it is slow) after a warm-up;
ratios are to the rows of the same run. Run: ``rgocp bench --scenario drag [--repeat K]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_int

__all__ = ["NonlinearRow", "format_table", "main", "nlp_problem", "run"]


@dataclass(frozen=True)
class NonlinearRow:
    """One measured configuration: median time (s), status, cost, iterations, per-iteration s."""

    name: str
    seconds: float
    status: str
    cost: float
    R_delta: float
    iterations: int
    per_iteration: float
    note: str = ""


def _median(run: Callable[[], tuple], repeat: int) -> tuple[float, tuple]:
    run()  # warm-up: imports, caches
    times, last = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        last = run()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), last


def nlp_problem(problem: object) -> object:
    """The IPOPT row's problem: the scenario states the exact containment its certificate
    covers, the NLP poses the paper's sampled one, the same problem as the sampled SCP's."""
    return dataclasses.replace(problem, containment="sampled")


def run(repeat: int = 3, nlp_repeat: int = 1) -> list[NonlinearRow]:
    """Measure the rows of the module docstring; returns them in order."""
    repeat = as_positive_int(repeat, "repeat")  # a median of no run is no time
    nlp_repeat = as_positive_int(nlp_repeat, "nlp_repeat")
    from ..ocp import SCPRGOCP, ConvexRGOCP
    from ..ocp.nlp import solve_nlp
    from ..scenario import build, load

    _, problem = build(load("drag"))
    _, paper = build(load("paper"))
    rows = []

    def scp(form: str, p=problem) -> Callable[[], tuple]:
        def once() -> tuple:
            result = SCPRGOCP(p, formulation=form).solve()
            iters = [h.timings.total for h in result.history]
            return result, float(np.median(iters)) if iters else float("nan")

        return once

    seconds, (result, per) = _median(scp("sampled"), repeat)
    rows.append(
        NonlinearRow(
            "scp sampled",
            seconds,
            result.status,
            result.cost,
            result.R_delta,
            result.iterations,
            per,
            "not certified",
        )
    )
    sampled = nlp_problem(problem)
    seconds, out = _median(lambda: solve_nlp(sampled), nlp_repeat)
    rows.append(
        NonlinearRow(
            "nlp:ipopt",
            seconds,
            out["status"],
            out["cost"],
            out["R_delta"],
            out["iterations"],
            out["solve_s"] / max(out["iterations"], 1),
            f"build {out['build_s']:.1f} s, IPOPT {out['solve_s']:.2f} s",
        )
    )
    seconds, (result, per) = _median(scp("certified"), repeat)
    rows.append(
        NonlinearRow(
            "scp certified",
            seconds,
            result.status,
            result.cost,
            result.R_delta,
            result.iterations,
            per,
            f"certified: {result.certified}",
        )
    )
    program = ConvexRGOCP(paper)
    seconds, convex = _median(lambda: (program.solve(),), repeat)
    rows.append(
        NonlinearRow(
            "convex (paper)",
            seconds,
            convex[0].status,
            convex[0].cost,
            convex[0].R_delta,
            1,
            seconds,
            "re-solve of the linear problem",
        )
    )
    blocked = dataclasses.replace(problem, v_max=0.1)
    seconds, (result, _) = _median(scp("auto", blocked), 1)
    rows.append(
        NonlinearRow(
            "infeasible (v_max 0.1)",
            seconds,
            result.status,
            result.cost,
            result.R_delta,
            result.iterations,
            float("nan"),
            result.reason[:120],
        )
    )
    return rows


def format_table(rows: Sequence[NonlinearRow]) -> str:
    """A markdown table of ``rows``."""
    lines = [
        "| configuration | time (s) | status | cost | R_delta (N) | iterations | s/iteration "
        "| note |",
        "|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.name} | {r.seconds:.3f} | {r.status} | {r.cost:.8f} | {r.R_delta:.6f} | "
            f"{r.iterations} | {r.per_iteration:.4f} | {r.note} |"
        )
    return "\n".join(lines)


def notes(rows: Sequence[NonlinearRow]) -> list[str]:
    """The aims of issue 11, measured: speed-up, cost agreement, premium, iteration ratio."""
    by = {r.name: r for r in rows}
    scp, nlp, cert, convex = (
        by[k] for k in ("scp sampled", "nlp:ipopt", "scp certified", "convex (paper)")
    )
    out = [
        f"SCP (sampled) end to end is {nlp.seconds / scp.seconds:.1f}x faster than IPOPT "
        f"(aim >= 50x); certified SCP {nlp.seconds / cert.seconds:.1f}x.",
        f"cost: SCP sampled vs IPOPT relative difference "
        f"{(scp.cost - nlp.cost) / abs(nlp.cost):+.2e} (aim within 1e-4, or lower).",
        f"certified premium: {(cert.cost - scp.cost) / scp.cost:+.2e} relative to the sampled "
        "SCP (which is not certified).",
        f"one SCP iteration: sampled {scp.per_iteration / convex.seconds:.1f}x, certified "
        f"{cert.per_iteration / convex.seconds:.1f}x the convex program's solve (aim ~3x).",
    ]
    return out


def main(argv: Sequence[str] | None = None, prog: str = "rgocp bench --scenario drag") -> int:
    """Print the table; returns the exit status."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="drag", choices=["drag"])
    parser.add_argument("--repeat", type=int, default=3, help="timed SCP runs after a warm-up")
    parser.add_argument("--nlp-repeat", type=int, default=1, help="timed IPOPT runs")
    args = parser.parse_args(argv)
    rows = run(args.repeat, args.nlp_repeat)
    print(f"Scenario drag (medians of {args.repeat} runs; IPOPT {args.nlp_repeat}).\n")
    print(format_table(rows))
    print()
    for line in notes(rows):
        print(f"- {line}")
    return 0

"""Build-and-solve and re-solve times of the convex RG-OCP per linear chaser model and backend.

``python -m rgocp.bench.linear_models [--repeat K] [--builds B] [--clock wall|cpu]`` prints one
row per (model, backend): the median time of building and solving the program (over B builds,
1 by default), of re-solving it with a new initial state (K re-solves, each moved by 1 cm), the
cost and whether the answer is certified; wall time by default, this process's CPU time with
``--clock cpu``. Models:
the paper's double integrator (its velocities are affine within an interval: no rows between
samples) and HCW (n = 0.02 and 0.05 rad/s), whose between-sample rows
(:mod:`rgocp.ocp.between_samples`) are what the comparison measures.

The script imports rgocp by absolute name and runs as a file too, so that the same table can be
taken of an older checkout side by side (a folder holding a link ``rgocp -> OLD/src`` first on
``PYTHONPATH``, then ``python src/bench/linear_models.py``); the imports of the solver stack
happen before any timing.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence

import numpy as np

#: (name, chaser keys over the paper scenario).
MODELS = (
    ("double integrator", {}),
    ("hcw n=0.02", {"model": "hcw", "mean_motion": 0.02}),
    ("hcw n=0.05 dt=3", {"model": "hcw", "mean_motion": 0.05, "N": 10, "dt": 3.0, "v_max": 0.3}),
)

#: Backends and the containment form each takes.
BACKENDS = (("qp:piqp", "facets"), ("conic:clarabel", "exact"), ("cvxpy:clarabel", "facets"))


def run(repeat: int = 9, builds: int = 1, clock: str = "wall") -> list[dict[str, object]]:
    """One dict per (model, backend): medians in ms, cost, certified.

    ``builds`` builds and first solves per row (their median; the later ones find what a
    build keeps between builds of the same problem), ``clock`` ``"wall"``
    (:func:`time.perf_counter`) or ``"cpu"`` (:func:`time.process_time`: this process's CPU
    time, less sensitive to a loaded machine).
    """
    now = {"wall": time.perf_counter, "cpu": time.process_time}[clock]
    import rgocp.ocp.conic
    import rgocp.ocp.convex
    import rgocp.ocp.qp  # noqa: F401
    from rgocp import scenario
    from rgocp.ocp import make_solver

    rows = []
    for name, chaser in MODELS:
        doc = scenario.load("paper")
        doc["chaser"].update(chaser)
        _, base = scenario.build(doc)
        for backend, containment in BACKENDS:
            problem = base.replace(containment=containment)
            firsts = []
            for _ in range(builds):
                start = now()
                solver = make_solver(problem, backend)
                result = solver.solve()
                firsts.append(now() - start)
            times = []
            for k in range(repeat):
                x0 = problem.x0 + np.array([0.01 * (k + 1), 0.0, 0.0, 0.0, 0.0, 0.0])
                start = now()
                result = solver.solve(x0=x0)
                times.append(now() - start)
            rows.append(
                {
                    "model": name,
                    "backend": backend,
                    "build+solve ms": 1e3 * statistics.median(firsts),
                    "re-solve ms": 1e3 * statistics.median(times),
                    "cost": float(result.cost),
                    "certified": bool(result.certified),
                }
            )
    return rows


def format_table(rows: Sequence[dict[str, object]]) -> str:
    """A markdown table of :func:`run`'s rows.

    Written here rather than with :func:`rgocp.bench.tables.markdown_table`, so that the file
    also runs against older checkouts, which lack that module (see the module docstring).
    """
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for row in rows:
        cells = []
        for key in keys:
            value = row[key]
            cells.append(
                f"{value:.6f}"
                if key == "cost"
                else f"{value:.3g}"
                if isinstance(value, float)
                else str(value)
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=9, help="re-solves per row (median)")
    parser.add_argument("--builds", type=int, default=1, help="builds per row (median)")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="what to time")
    args = parser.parse_args(argv)
    print(format_table(run(args.repeat, args.builds, args.clock)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

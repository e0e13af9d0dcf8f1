"""The paper's experiment: intercepting a tumbling target with a guarantee.

What it teaches: the whole pipeline through the built-in scenario, and what the certificate is.
The target (J = diag(29.2, 30, 38.4) kg m^2, spinning at 0.0698 rad/s about the world y axis
near its intermediate axis, initial orientation uncertain within 0.17 rad) is propagated from a
cover of its uncertainty set and lifted to the grasp point at once: the target set at T_f is the
hull of the samples' grasp positions padded by a certified second-order bound, so that it holds
every position the target can really have. The RG-OCP then finds a nominal control u* and a
radius R_delta such that every control u*(t) + R_delta s(t), |s(t)| <= 1, respects every limit,
and every point of the target set is reached by one of them (its witness offset); for this
linear chaser (32 kg double integrator) it is one exact convex program.

The script prints our numbers beside the paper's (section VII; the paper's times are on an
i5-4300U, and its 30 target samples certify nothing about the continuous set) and the same
problem with the paper's chain (padded geodesic ball -> 8-vertex prism, 32 sampled directions),
whose guarantee costs nearly twice the control radius.
``--plot DIR`` writes the figures of :func:`rgocp.plot.save_figures`.

Run: ``python examples/02_paper_interception.py [--quick] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from time import perf_counter

import numpy as np

from rgocp import scenario
from rgocp.ocp import solve

#: Section VII of the paper.
PAPER = {"reach_ms": 7.0, "ocp_ms": 2658.0, "M": 32, "M_target": 8, "N": 30, "samples": 30}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer target samples (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    args = parser.parse_args(argv)

    config = scenario.load("paper")
    if args.quick:
        config["target"]["samples"] = 60  # a larger pad, a faster run
    start = perf_counter()
    tube, problem = scenario.build(config)
    reach_ms = 1e3 * (perf_counter() - start)
    result = solve(problem)
    ocp_ms = result.timings_ms["total"]
    paper_chain = scenario.load("paper")
    paper_chain["target"].update(enclosure="prism", samples=300 if args.quick else 2000)
    paper_chain["chaser"]["containment"] = "sampled"
    _, prism_problem = scenario.build(paper_chain)
    prism = solve(prism_problem)

    print("Paper's tumbling-target interception (section VII)")
    print(f"{'':28}{'paper':>12}{'rgocp':>12}")
    rows = [
        ("reachability time [ms]", f"{PAPER['reach_ms']:g}", f"{reach_ms:.1f}"),
        ("RG-OCP time [ms]", f"{PAPER['ocp_ms']:g}", f"{ocp_ms:.1f}"),
        ("control directions M", PAPER["M"], "exact"),
        ("target points M_target", PAPER["M_target"], len(problem.target.vertices)),
        ("intervals N", PAPER["N"], problem.N),
        ("target samples", PAPER["samples"], tube.samples),
    ]
    for name, theirs, ours in rows:
        print(f"{name:28}{theirs!s:>12}{ours!s:>12}")
    print()
    print("Certificate")
    print(f"  status          {result.status}: {result.reason}")
    print(f"  method          {result.method} ({result.backend}, {result.iterations} solve(s))")
    print(
        f"  target set      hull of {len(problem.target.vertices)} lifted points + certified pad "
        f"{1e3 * tube.pad[-1]:.2f} mm ({tube.pad_order[-1]} order) at T_f = {tube.times[-1]:g} s"
    )
    if result.success:
        print(f"  R_delta         {result.R_delta:.6f} N (radius of the control ball)")
        print(
            f"  paper's chain   R_delta {prism.R_delta:.6f} N with the padded ball's prism "
            f"({prism.R_delta / result.R_delta:.2f}x)"
        )
        print(f"  cost            {result.cost:.6f}")
        norms = np.linalg.norm(result.witnesses, axis=1)
        print(
            f"  witnesses       {len(norms)} offsets s (one per target point), |s| <= "
            f"{norms.max():.6f}; certified: {result.certified} ({result.offsets} offsets)"
        )
    if args.plot or args.show:
        _figures(tube, problem, result, args.plot, args.show)
    return 0 if result.success else 1


def _figures(tube, problem, result, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rgocp.plot import plot_interception, plot_lifted_sets, plot_so3_tube, save_figures
    from rgocp.reach import TargetTube

    if directory:
        for path in save_figures(directory, tube, problem, result):
            print(f"wrote           {path}")
    if show:
        # pyplot figures, so that they open; rgocp draws into the axes it is given.
        if isinstance(tube, TargetTube):
            fig = plt.figure(figsize=(10, 4.3), layout="constrained")
            plot_so3_tube(
                tube, ax=[fig.add_subplot(1, 3, k + 1, projection="3d") for k in range(3)]
            )
        else:
            plot_lifted_sets(
                tube, axes=plt.subplots(1, 3, figsize=(10, 3.9), layout="constrained")[1]
            )
        fig = plt.figure(figsize=(7, 6), layout="constrained")
        plot_interception(tube, problem, result, fig.add_subplot(projection="3d"))
        plt.show()


if __name__ == "__main__":
    raise SystemExit(main())

"""The ``rgocp`` command: ``demo``, ``solve``, ``verify``, ``plot``, ``bench``, ``online``,
``scenario``, ``earliest`` and ``sweep`` (:mod:`rgocp.campaign.cli`).

Every library error becomes one line on stderr and exit status 2; an infeasible or unconverged
problem is a result (status in the summary and in ``result.json``) with exit status 1, and so is
a demo whose quick verification fails.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from time import perf_counter

from . import __version__
from .campaign.cli import register as register_campaign
from .errors import RGOCPError

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    _one_blas_thread()
    try:
        if argv[:1] == ["bench"] and "--scenario" in argv:  # the nonlinear benchmark
            from .bench.nonlinear import main as nonlinear_main

            return nonlinear_main(argv[1:])
        if argv[:1] == ["bench"]:  # its own options, parsed by the benchmark
            from .bench.solvers import main as bench_main

            return bench_main(argv[1:], prog="rgocp bench")
        args = _parser(online=argv[:1] == ["online"]).parse_args(argv)
        return int(args.run(args))
    except RGOCPError as exc:
        print(f"rgocp: error: {exc}", file=sys.stderr)
        return 2


def _one_blas_thread() -> None:
    """Ask numpy's BLAS for one thread, unless the user chose a number (before numpy loads).

    rgocp's dense algebra is on small matrices (the chaser's 6 x 6 flows, 3 x 3 rotations,
    batches of them), where OpenBLAS's threads cost more than they give: ``scipy.linalg.expm``
    of a 9 x 9 matrix took 0.155 ms with the default threads and 0.011 ms with one, on the
    2-core machine of BENCHMARKS.md under a load of 3.6, and 8 ms per call inside a test run
    under load 5. The sparse solvers keep their own threads. A library import never does this:
    only the command, which owns its process.
    """
    for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one ``rgocp: error:`` line, like the library's errors."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"rgocp: error: {message} (see rgocp --help)\n")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except None (the help says where the value then comes from)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def _parser(online: bool = True) -> argparse.ArgumentParser:
    """The parser; ``online=False`` lists ``online`` without importing :mod:`rgocp.online`.

    Importing :mod:`rgocp.online` imports the solver stack (cvxpy among it) through
    :mod:`rgocp.online.loop`: a command other than ``online`` should not pay for it.
    """
    formatter = _Formatter
    parser = _Parser(
        prog="rgocp",
        description="Reachability-Guaranteed Optimal Control: plan controls that provably reach "
        "every configuration of an uncertain tumbling target.",
        formatter_class=formatter,
    )
    parser.add_argument("--version", action="version", version=f"rgocp {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name: str, text: str) -> argparse.ArgumentParser:
        return commands.add_parser(name, help=text, description=text, formatter_class=formatter)

    demo = command("demo", "solve the built-in `paper` scenario, verify it quickly, draw it")
    demo.add_argument("--out", default="out", help="folder for result.json and the figures")
    _no_figures(demo)
    demo.set_defaults(run=_demo)

    solve = command("solve", "solve a scenario (TOML file or built-in name)")
    solve.add_argument(
        "scenario",
        help="path of a TOML file (see `rgocp scenario paper`), or a "
        "built-in name: " + ", ".join(_builtin()),
    )
    solve.add_argument(
        "--method",
        choices=("auto", "convex", "scp"),
        default=None,
        help="convex: the exact convex program (linear dynamics); scp: sequential convex "
        "programming (any dynamics, tighter obstacle bound); auto: convex for linear dynamics "
        "without obstacles, else scp. Default: the scenario's solver.method",
    )
    solve.add_argument(
        "--solver",
        default=None,
        help="backend, as the scenario key solver.solver: auto (the fastest installed exact "
        "one), or a name of `rgocp bench` (qp:piqp, cvxpy:clarabel, nlp:ipopt, ...; a bare "
        "cvxpy name such as clarabel works too). Default: the scenario's solver.solver",
    )
    solve.add_argument("--out", default="out", help="folder for result.json and the figures")
    _no_figures(solve)
    solve.set_defaults(run=_solve)

    verify = command("verify", "check a result.json by independent simulation")
    verify.add_argument("result", help="path of a result.json written by demo or solve")
    verify.add_argument(
        "--samples",
        type=int,
        default=10_000,
        help="target realisations simulated (attitude, rate and centre drawn from the "
        "scenario's uncertainty) whose grasp point must lie in the reachable set",
    )
    verify.add_argument(
        "--controls",
        type=int,
        default=1000,
        help="random controls of the guaranteed set simulated against every limit",
    )
    verify.set_defaults(run=_verify)

    plot = command("plot", "draw the figures of a result.json as PNG files")
    plot.add_argument("result", help="path of a result.json written by demo or solve")
    plot.add_argument(
        "--out", default=None, help="folder for the PNG files (default: beside result.json)"
    )
    plot.set_defaults(run=_plot)

    # Listed for --help; main() hands `rgocp bench ...` to the benchmark's own parser.
    command(
        "bench",
        "compare every installed solver on the RG-OCP at several sizes "
        "(rgocp bench -h for its options)",
    )

    if online:
        from .online.cli import register as register_online

        register_online(commands)
    else:  # listed for --help; main() builds the real one for `rgocp online ...`
        command(
            "online",
            "receding-horizon interception with bounded-error measurements "
            "(rgocp online -h for its options)",
        )
    register_campaign(commands)  # earliest, sweep

    scenario = command("scenario", "print a built-in scenario as TOML, with units")
    scenario.add_argument("name", help="built-in name: " + ", ".join(_builtin()))
    scenario.set_defaults(run=_print_scenario)
    return parser


def _no_figures(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--no-figures",
        dest="figures",
        action="store_false",
        help="write result.json and the summary only (no matplotlib import, no PNG files)",
    )


def _builtin() -> list[str]:
    from .scenario import BUILTIN

    return list(BUILTIN)


def _demo(args: argparse.Namespace) -> int:
    args.scenario, args.method, args.solver = "paper", None, None
    return _solve(args)


def _solve(args: argparse.Namespace) -> int:
    from .ocp import solve
    from .results import result_document, write_result
    from .scenario import build, load, resolve

    scenario = load(args.scenario)
    if args.method:
        scenario["solver"]["method"] = args.method
    if args.solver:
        scenario["solver"]["solver"] = args.solver
        scenario = resolve(scenario)  # checks the name as the scenario key would be
    start = perf_counter()
    tube, problem = build(scenario)
    reach_ms = 1e3 * (perf_counter() - start)
    name = scenario["solver"]["solver"]
    result = solve(problem, scenario["solver"]["method"], None if name == "auto" else name)
    document = result_document(scenario, tube, problem, result, reach_ms)
    path = write_result(Path(args.out) / "result.json", document)
    _summary(scenario, tube, problem, result, document, path)
    verified = True
    if result.success and args.command == "demo":
        from .verify_document import verify_document

        quick = verify_document(document, samples=1000, controls=200, lp_samples=30)
        failed = [c.name for c in quick.checks if not c.ok]
        verdict = "yes" if quick.verified else "NO: " + ", ".join(failed)
        verified = quick.verified
        print(
            f"verified     {verdict} (quick: 1000 target realisations, 200 controls; "
            f"rgocp verify {path} for the full check)"
        )
    if result.success and args.figures:
        # The summary is complete before the figures start: shown now even when piped.
        sys.stdout.flush()
        _figures(path.parent, tube, problem, result)
    return 0 if result.success and verified else 1


def _figures(directory: Path, tube, problem, result) -> None:
    from .errors import SolverNotAvailableError

    try:
        from .plot import save_figures

        written = save_figures(directory, tube, problem, result)
    except SolverNotAvailableError:
        print("figures      skipped: matplotlib is not installed (pip install rgocp[plot])")
        return
    print(f"figures      {', '.join(p.name for p in written)}")


def _plot(args: argparse.Namespace) -> int:
    from .plot import save_figures
    from .results import load_solution, read_result

    _, tube, problem, result = load_solution(read_result(args.result))
    if result.method == "scp" and not result.history:
        result = _with_history(problem, result)
    directory = Path(args.out) if args.out else Path(args.result).parent
    for path in save_figures(directory, tube, problem, result):
        print(f"wrote {path}")
    return 0


def _with_history(problem, result):
    """``result`` with the SCP history of a re-run that reproduces its controls.

    result.json does not store the per-iteration history; the SCP is deterministic for a
    given scenario and backend, so a re-run recovers it. A re-run whose controls differ from
    the stored ones by more than 1e-6 of ``u_max`` is not used (the figure is then skipped).
    """
    import dataclasses

    import numpy as np

    from .ocp import solve

    rerun = solve(problem, "scp", result.backend)
    same = rerun.success and np.allclose(
        rerun.u_nominal, result.u_nominal, rtol=0.0, atol=1e-6 * problem.u_max
    )
    if not same:
        print("scp history  not redrawn: a re-run of the SCP did not reproduce the stored controls")
        return result
    print(f"scp history  re-ran the SCP ({rerun.iterations} iterations; result.json keeps none)")
    return dataclasses.replace(result, history=rerun.history)


def _verify(args: argparse.Namespace) -> int:
    from .results import read_result
    from .verify_document import verify_document

    report = verify_document(read_result(args.result), samples=args.samples, controls=args.controls)
    print(report.format())
    return 0 if report.verified else 1


def _summary(scenario, tube, problem, result, document, path) -> None:
    times = document["timings_ms"]
    print(f"scenario     {scenario['name']}")
    print(f"target       {tube.summary()}")
    if hasattr(problem.target, "summary"):
        print(f"target set   {problem.target.summary()}")
    print(f"status       {result.status}: {result.reason}")
    print(f"method       {result.method} ({result.backend}, {result.iterations} iteration(s))")
    for note in document["notes"]:
        print(f"note         {note}")
    if result.success:
        print(
            f"R_delta      {result.R_delta:.6f} N "
            f"({result.offsets} offsets, {result.containment} containment)"
        )
        print(f"cost         {result.cost:.6f}")
    print(
        f"time         reach {times['reach']:.1f} ms, ocp {times['ocp']:.1f} ms, "
        f"total {times['total']:.1f} ms"
    )
    print(f"wrote        {path}")


def _print_scenario(args: argparse.Namespace) -> int:
    from .scenario import BUILTIN, dump_toml, load

    if args.name not in BUILTIN:
        raise RGOCPError(
            f"Unknown built-in scenario {args.name!r}; built-in ones: {', '.join(BUILTIN)}."
        )
    sys.stdout.write(dump_toml(load(args.name)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

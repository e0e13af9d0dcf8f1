"""Benchmarks from the command line.

``python -m rgocp.bench reach [--repeat K] [--samples ...]``: the target tube.
``python -m rgocp.bench ocp [--repeat K]``: the RG-OCP solvers against the IPOPT NLP.
``python -m rgocp.bench targets [--repeat K] [--samples ...]``: target enclosures x containment
forms against the limit of the true set (:mod:`rgocp.bench.target_sets`).
``python -m rgocp.bench hard [--realisations N] [--cases ...]``: hard tumbles against their limits
(:mod:`rgocp.bench.hard_tumbles`).

Each subcommand prints a markdown table. BLAS is limited to one thread so that timings do not
depend on the machine's core count: through threadpoolctl when it is installed, otherwise by
the ``*_NUM_THREADS`` variables, which BLAS reads only when numpy is first imported.
"""

from __future__ import annotations

import os
import sys

#: Whether the thread variables were set before numpy (hence BLAS) loaded, so that they hold.
_THREADS_PINNED = "numpy" not in sys.modules
if _THREADS_PINNED:
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_name] = "1"

import argparse  # noqa: E402  (stdlib; numpy must not load before the variables are set)
from collections.abc import Sequence  # noqa: E402


def _counts(text: str) -> list[int]:
    try:
        counts = [int(item) for item in text.split(",") if item.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from exc
    if not counts or min(counts) < 4:
        raise argparse.ArgumentTypeError(f"expected sample counts >= 4, got {text!r}")
    return counts


def _thread_note(note: str | None) -> str:
    if note is not None:
        return note
    if _THREADS_PINNED:
        return "BLAS limited to 1 thread by OPENBLAS_NUM_THREADS"
    return "BLAS threads not limited: numpy was loaded first and threadpoolctl is missing"


def _reach(args: argparse.Namespace) -> int:
    from .reach import format_table, run

    rows, note = run(repeat=args.repeat, samples=args.samples)
    print(f"Target tube of the paper's tumbling target ({_thread_note(note)}).\n")
    print(format_table(rows))
    return 0


def _ocp(args: argparse.Namespace) -> int:
    from importlib.util import find_spec

    from .ocp import format_table, notes, paper_problem, run

    problem, build_ms = paper_problem()
    rows = run(repeat=args.repeat, problem=problem)
    pinned = "BLAS limited to 1 thread by threadpoolctl" if find_spec("threadpoolctl") else None
    print(
        f"RG-OCP of the paper's experiment ({_thread_note(pinned)}; median, min, max of "
        f"{args.repeat} runs after a warm-up).\n"
    )
    print(
        f"Problem built once from the scenario 'paper' in {build_ms:.1f} ms (target tube, "
        "not in the table).\n"
    )
    print(format_table(rows))
    print()
    for note in notes(rows):
        print(f"- {note}")
    return 0


def _targets(args: argparse.Namespace) -> int:
    from .target_sets import format_table, run

    rows, limit, ipopt_ms = run(args.repeat, args.samples, args.realisations)
    print(
        f"Target sets of the paper scenario ({_thread_note(None)}; median of {args.repeat} runs "
        f"after a warm-up). Limit R_delta {limit:.5f} N ({args.realisations} independent "
        f"realisations, exact containment); the paper's NLP in IPOPT: {ipopt_ms:.0f} ms.\n"
    )
    print(format_table(rows))
    return 0


def _hard(args: argparse.Namespace) -> int:
    from .hard_tumbles import format_table, run

    cases = None if args.cases is None else [c for c in args.cases.split(";") if c.strip()]
    rows = run(args.realisations, cases, lambda row: print(format_table([row]), file=sys.stderr))
    print(
        f"Hard tumbles ({_thread_note(None)}): certified lifted sets against the limit of "
        f"{args.realisations} independent realisations (exact containment, same limits and "
        "cost).\n"
    )
    print(format_table(rows))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark named by the first argument; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m rgocp.bench", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    reach = commands.add_parser("reach", help="target tube against a solve_ivp baseline")
    reach.add_argument("--repeat", type=int, default=5, help="timed runs after one warm-up")
    reach.add_argument(
        "--samples",
        type=_counts,
        default=[30, 300, 3000],
        help="comma-separated sample counts of the tube (default 30,300,3000)",
    )
    reach.set_defaults(handler=_reach)
    ocp = commands.add_parser("ocp", help="RG-OCP solvers against an IPOPT NLP baseline")
    ocp.add_argument("--repeat", type=int, default=5, help="timed runs after one warm-up")
    ocp.set_defaults(handler=_ocp)
    targets = commands.add_parser(
        "targets", help="target enclosures x containment forms against the true set's limit"
    )
    targets.add_argument("--repeat", type=int, default=5, help="timed runs after one warm-up")
    targets.add_argument(
        "--samples",
        type=_counts,
        default=[100, 210, 300],
        help="comma-separated boundary sample counts of the lifted set (default 100,210,300)",
    )
    targets.add_argument(
        "--realisations", type=int, default=20_000, help="independent realisations of the truth"
    )
    targets.set_defaults(handler=_targets)
    hard = commands.add_parser("hard", help="hard tumbles: certified sets against their limits")
    hard.add_argument(
        "--realisations", type=int, default=20_000, help="independent realisations of the truth"
    )
    hard.add_argument("--cases", default=None, help="';'-separated case names (default all)")
    hard.set_defaults(handler=_hard)
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())

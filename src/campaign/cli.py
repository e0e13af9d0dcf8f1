"""``rgocp earliest`` and ``rgocp sweep``: registered on the main command by :func:`register`.

Exit statuses, as for the other commands: 2 for bad input (one line, before any case runs);
``earliest``: 0 when a feasible time was found and its solution is certified and passes the quick
verification, 1 otherwise; ``sweep``: 0 when every case has its row (infeasible cases are rows,
not failures), 1 when some case ended with status ``error`` (an unexpected exception, in its row),
130 when interrupted (the rows written are kept: rerun to resume).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

__all__ = ["register"]

_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def register(commands: Any) -> None:
    """Add the ``earliest`` and ``sweep`` commands to the main parser's subparsers."""
    early = commands.add_parser(
        "earliest", help="earliest guaranteed interception time on the scenario's dt grid"
    )
    early.add_argument("scenario", help="path of a TOML file, or a built-in name")
    _search_options(early)
    early.add_argument("--out", default="out", help="folder for result.json (default: out)")
    early.add_argument(
        "--no-verify", action="store_true", help="skip the quick independent verification"
    )
    early.set_defaults(run=_earliest)

    sweep = commands.add_parser(
        "sweep", help="solve many cases of a scenario (grid, list or Monte Carlo) into a table"
    )
    sweep.add_argument("scenario", help="path of a TOML file, or a built-in name")
    sweep.add_argument(
        "--grid",
        help='axes "key=lo:hi:n,key=a,b,c", e.g. "target.orientation_radius=0.05:0.35:13,'
        'chaser.u_max=0.3,0.5,0.8" (Cartesian product)',
    )
    sweep.add_argument("--cases", help="a list of cases: CSV with the keys as header, or JSON")
    sweep.add_argument(
        "--samples",
        type=int,
        help="Monte Carlo draws of the orientation radius, rate direction and grasp point",
    )
    sweep.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    sweep.add_argument(
        "--earliest", action="store_true", help="search the earliest feasible T_f of each case"
    )
    _search_options(sweep)
    sweep.add_argument(
        "--verify", action="store_true", help="quick independent verification of solved cases"
    )
    sweep.add_argument(
        "--scheduler", help="Dask: local:W or tcp://HOST:PORT (pip install rgocp[dask])"
    )
    sweep.add_argument(
        "--connect-timeout",
        type=float,
        default=5.0,
        help="seconds to wait for a tcp:// Dask scheduler (default 5)",
    )
    sweep.add_argument(
        "--workers", type=int, help="processes of the local pool (default: one per core)"
    )
    sweep.add_argument(
        "--format", default="auto", choices=("auto", "parquet", "csv"), help="table format"
    )
    sweep.add_argument("--out", default="campaign", help="campaign folder (default: campaign)")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sweep.add_argument("--no-figures", action="store_true", help="no PNG figures")
    sweep.set_defaults(run=_sweep)


def _search_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--t-max", type=float, help="last final time searched, s (default: twice N dt)"
    )
    parser.add_argument(
        "--stride", type=int, help="coarse scan step in grid steps (default: N_max / 10)"
    )


def _pin_threads() -> None:
    if "numpy" not in sys.modules:  # BLAS reads these once, when numpy loads
        for name in _THREAD_VARIABLES:
            os.environ.setdefault(name, "1")


def _earliest(args: argparse.Namespace) -> int:
    _pin_threads()
    from ..results import result_document, write_result
    from ..scenario import load
    from .earliest import find_earliest

    scenario = load(args.scenario)

    def show(e: Any) -> None:
        print(f"T_f {e.T_f:8.2f} s  N {e.N:4d}  {e.status}", flush=True)

    found = find_earliest(scenario, t_max=args.t_max, stride=args.stride, on_evaluation=show)
    out = Path(args.out)
    print(
        f"scenario     {scenario['name']} (dt {found.dt:g} s, searched up to "
        f"{found.N_max * found.dt:g} s, coarse stride {found.stride})"
    )
    if not found.monotone:
        print(
            "monotone     NO: a feasible horizon is followed by an infeasible one; the answer "
            "is the first feasible time of the coarse scan, refined (see earliest.json)"
        )
    document_path = write_result(out / "earliest.json", _earliest_document(found))
    if not found.found:
        at = found.evaluations[-1]
        print(f"earliest     none up to T_f = {found.T_f:g} s")
        print(f"at T_f max   {at.status}: {at.reason}")
        print(f"wrote        {document_path}")
        return 1
    result = found.result
    document = result_document(found.scenario, found.tube, found.problem, result, found.reach_ms)
    path = write_result(out / "result.json", document)
    print(f"earliest     T_f = {found.T_f:g} s (N = {found.N})")
    print(
        f"certified    {'yes' if result.certified else 'NO'} ({result.method}, "
        f"{result.backend}); R_delta {result.R_delta:.6f} N, cost {result.cost:.6f}"
    )
    print(f"one step     T_f = {found.T_f - found.dt:g} s: {found.reason_below}")
    verified = True
    if not args.no_verify:
        from ..verify_document import verify_document

        quick = verify_document(document, samples=1000, controls=200, lp_samples=30)
        verified = quick.verified
        failed = [c.name for c in quick.checks if not c.ok]
        print(
            f"verified     {'yes' if verified else 'NO: ' + ', '.join(failed)} (quick: 1000 "
            f"target realisations, 200 controls; rgocp verify {path} for the full check)"
        )
    print(f"wrote        {path}, {document_path}")
    return 0 if result.certified and verified else 1


def _earliest_document(found: Any) -> dict[str, Any]:
    return {
        "format": "rgocp.earliest/1",
        "found": found.found,
        "T_f": found.T_f if found.found else None,
        "N": found.N if found.found else None,
        "dt": found.dt,
        "N_max": found.N_max,
        "stride": found.stride,
        "monotone": found.monotone,
        "reason_below": found.reason_below,
        "evaluations": [
            {"N": e.N, "T_f": e.T_f, "status": e.status, "reason": e.reason}
            for e in found.evaluations
        ],
    }


def _sweep(args: argparse.Namespace) -> int:
    _pin_threads()
    from ..scenario import load
    from .case import CaseOptions
    from .executors import make_executor, parse_scheduler
    from .grid import cases, parse_grid, read_case_file, validate
    from .sweep import run_sweep
    from .table import default_format

    if not args.earliest and (args.t_max is not None or args.stride is not None):
        from ..errors import InvalidInputError

        raise InvalidInputError("Expected `--t-max` and `--stride` only with `--earliest`.")
    if args.scheduler is not None:
        parse_scheduler(args.scheduler)  # a malformed address fails before anything else
    fmt = default_format(args.format)
    base = load(args.scenario)
    axes = parse_grid(args.grid) if args.grid is not None else []
    listed = read_case_file(args.cases) if args.cases is not None else None
    campaign = cases(base, axes, listed, args.samples, args.seed)
    validate(base, campaign, sampled=args.samples is not None)
    options = CaseOptions(
        earliest=args.earliest, t_max=args.t_max, stride=args.stride, verify=args.verify
    )
    source = {
        "grid": args.grid,
        "cases": args.cases,
        "samples": args.samples,
        "seed": args.seed if args.samples is not None else None,
    }
    with make_executor(args.scheduler, args.workers, args.connect_timeout) as executor:
        print(
            f"campaign     {len(campaign)} cases of {base['name']} on {executor.name} -> "
            f"{args.out} ({fmt})",
            flush=True,
        )
        try:
            summary = run_sweep(
                base,
                campaign,
                options,
                args.out,
                executor,
                fmt=fmt,
                source=source,
                progress=None if args.no_progress else _progress_bar(),
            )
        except KeyboardInterrupt:
            print(
                f"interrupted: the rows written are kept in {args.out}; rerun to resume",
                file=sys.stderr,
            )
            return 130
    print(summary.format())
    if not args.no_figures:
        _figures(Path(args.out), summary.rows, [a.key for a in axes])
    return 1 if summary.statuses.get("error") else 0


def _progress_bar() -> Any:
    try:
        from tqdm import tqdm
    except ImportError:
        return None

    def bar(total: int, initial: int) -> Any:
        return tqdm(total=total, initial=initial, unit="case", desc="sweep", disable=None)

    return bar


def _figures(directory: Path, rows: list[dict[str, Any]], swept: list[str]) -> None:
    from ..errors import SolverNotAvailableError
    from .figures import save_figures

    try:
        written = save_figures(directory, rows, swept)
    except SolverNotAvailableError:
        print("figures      skipped: matplotlib is not installed (pip install rgocp[plot])")
        return
    if written:
        print(f"figures      {', '.join(str(p) for p in written)}")

"""Wall and CPU times of ``rgocp`` commands, this checkout against a baseline, interleaved.

Each run is a fresh process (``python -c "from rgocp.cli import main; ..."``), so imports count as
they do for a user. The two checkouts alternate run by run, so that a change of the shared
machine's load hits both alike; the report gives medians and the ratio of the medians.

Usage (from the repository root; each PYTHONPATH holds an ``rgocp`` link to a ``src``)::

    python tools/command_times.py --runs 3 --new /tmp/pkg-new --baseline /tmp/pkg-main \\
        -- demo --out OUT

``OUT`` in the command is replaced by a folder per checkout under ``--scratch``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path


def run_once(pythonpath: str, argv: list[str]) -> tuple[float, float, int]:
    """Wall time, s; CPU time (user + system) of the child, s; and its exit status."""
    env = dict(os.environ, PYTHONPATH=pythonpath, OPENBLAS_NUM_THREADS="1")
    code = "import sys; from rgocp.cli import main; sys.exit(main())"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code, *argv], env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs per checkout")
    parser.add_argument("--new", required=True, help="PYTHONPATH of the checkout measured")
    parser.add_argument("--baseline", required=True, help="PYTHONPATH of the baseline")
    parser.add_argument("--scratch", default="/tmp/command_times", help="folder for OUT")
    parser.add_argument("command", nargs="+", help="the rgocp command (OUT: an output folder)")
    args = parser.parse_args()
    times: dict[str, list[tuple[float, float, int]]] = {"baseline": [], "new": []}
    for _ in range(args.runs):
        for name, path in (("baseline", args.baseline), ("new", args.new)):
            out = str(Path(args.scratch) / name)
            argv = [out if word == "OUT" else word for word in args.command]
            times[name].append(run_once(path, argv))
    print(
        f"rgocp {' '.join(args.command)}: {args.runs} interleaved runs, load average at the end "
        f"{os.getloadavg()[0]:.1f}"
    )
    medians = {}
    for name, runs in times.items():
        walls, cpus = [r[0] for r in runs], [r[1] for r in runs]
        medians[name] = statistics.median(walls)
        listed = ", ".join(f"{w:.2f}" for w in walls)
        print(
            f"  {name:8s} wall median {medians[name]:6.2f} s (runs {listed}), "
            f"CPU median {statistics.median(cpus):6.2f} s, exit {sorted({r[2] for r in runs})}"
        )
    print(f"  new / baseline (wall medians) {medians['new'] / medians['baseline']:.2f}")


if __name__ == "__main__":
    main()

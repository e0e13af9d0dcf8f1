"""CPU time of one target reach (``scenario.build``), this checkout against a baseline, interleaved.

Each run is a fresh process that builds the case once as a warm-up (covers, caches, imports)
and then times one more build in process CPU (``time.process_time``). The two checkouts
alternate run by run, so a change of the shared machine's load hits both alike; the table gives
the median CPU ms of each, their ratio, and whether the certified numbers agree: the pad at the
last time and the last target set's vertices (largest difference, m) and their count.

Usage (from the repository root; each PYTHONPATH holds an ``rgocp`` link to a ``src``)::

    python tools/reach_times.py --runs 7 --new /tmp/pkg-new --baseline /tmp/pkg-main \\
        "paper" "world rate 0.3 rad/s, 60 s (1 N)"

A case is ``paper`` (the built-in scenario) or a name of ``rgocp.bench.hard_tumbles.CASES``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

import numpy as np

_CHILD = """
import json, sys, time
import numpy as np
from rgocp import scenario
from rgocp.bench.hard_tumbles import CASES
name = sys.argv[1]
target, chaser = ({}, {}) if name == "paper" else CASES[name]
data = scenario.resolve({"target": target, "chaser": chaser})
scenario.build(data)  # warm-up
start = time.process_time()
tube, problem = scenario.build(data)
cpu = time.process_time() - start
vertices = problem.target.vertices
np.save(sys.argv[2], vertices)
print(json.dumps({"cpu": cpu, "pad": float(tube.pad[-1]), "vertices": len(vertices)}))
"""


def run_once(pythonpath: str, case: str, scratch: str) -> tuple[dict, np.ndarray]:
    """One fresh process: its report and the last target set's vertices."""
    env = dict(os.environ, PYTHONPATH=pythonpath, OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, case, scratch],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), np.load(scratch)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="fresh processes per checkout")
    parser.add_argument("--new", required=True, help="PYTHONPATH of the checkout measured")
    parser.add_argument("--baseline", required=True, help="PYTHONPATH of the baseline")
    # A fresh folder by default: runs side by side must not read each other's vertices.
    parser.add_argument("--scratch", default=None, help="folder for vertices (default: new)")
    parser.add_argument("cases", nargs="+", help="'paper' or hard-tumble case names")
    args = parser.parse_args()
    args.scratch = args.scratch or tempfile.mkdtemp(prefix="reach_times-")
    os.makedirs(args.scratch, exist_ok=True)
    print(
        "| case | baseline CPU ms | new CPU ms | new / baseline | pad baseline (mm) | pad new "
        "(mm) | vertices | largest vertex difference (m) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for case in args.cases:
        cpu: dict[str, list[float]] = {"baseline": [], "new": []}
        last: dict[str, tuple[dict, np.ndarray]] = {}
        for _ in range(args.runs):
            for name, path in (("baseline", args.baseline), ("new", args.new)):
                report, vertices = run_once(path, case, f"{args.scratch}/{name}.npy")
                cpu[name].append(1e3 * report["cpu"])
                last[name] = (report, vertices)
        base, new = (statistics.median(cpu[name]) for name in ("baseline", "new"))
        (rb, vb), (rn, vn) = last["baseline"], last["new"]
        difference = float(np.abs(vb - vn).max()) if vb.shape == vn.shape else float("nan")
        count = f"{rb['vertices']}" + (
            "" if rb["vertices"] == rn["vertices"] else f"/{rn['vertices']}"
        )
        print(
            f"| {case} | {base:.1f} | {new:.1f} | {new / base:.2f} | {1e3 * rb['pad']:.6f} | "
            f"{1e3 * rn['pad']:.6f} | {count} | {difference:.1e} |",
            flush=True,
        )
    print(
        f"\n{args.runs} interleaved runs per checkout; load average at the end "
        f"{os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()

"""Two trees' online cycle side by side on a shared machine, paired run by run (issue 22).

``python tools/online_pair.py PKG_A PKG_B [SEEDS] [REPEATS] [SOLVER]`` starts one worker per
tree (``PYTHONPATH=PKG_A``, ``PKG_B``: directories holding an ``rgocp`` link), each set up as
the benchmark's aim row (:mod:`rgocp.bench.online`: the ``paper`` scenario at 1 Hz, the
disturbed chaser, 10 % of the target's and the chaser's measurements lost and 10 % late,
programs built once for the age buckets 0 to 2, one warm-up run not counted), and has them
run the same Monte Carlo run (``monte_carlo(..., 1, seed=s)``) in turn, A then B, then B then
A, each seed ``REPEATS`` times. The runs are deterministic, so a seed's cycles are the same
cycles in every repeat: per cycle the least process CPU time over the repeats is what it
costs with the least interference from other processes, and its median over all cycles is
the figure compared (with the plain medians too). On a machine shared by many processes a
bench run's median moves by 10-30 % from one minute to the next; the run-by-run pairing and
the per-cycle least time leave each tree the same conditions.

Prints both trees' medians and 99th percentiles, ms, their ratio (B over A) and the load.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np


def worker(solver: str) -> None:
    """Set the aim row up, then run one Monte Carlo run per seed read from stdin and print
    its cycles' CPU times (ms) as one JSON line."""
    import copy

    # The aim row set up here from the scenario's keys, not by a helper of rgocp.bench: the
    # worker runs against older trees too.
    from rgocp.bench.online import DISTURBED, LOSSES
    from rgocp.online import monte_carlo, online_from_scenario
    from rgocp.scenario import load, target_body

    scenario = copy.deepcopy(load("paper"))
    scenario["online"].update(
        solver=solver, period=1.0, eps_R=0.02, delay=LOSSES["delay"], **DISTURBED
    )
    online = online_from_scenario(scenario, rebuild=False, cheaper_final=True)
    body, ball = target_body(scenario)
    online.build_programs(range(3))
    options = {**LOSSES, "disturbances": ("corner", "random", "adversarial")}
    monte_carlo(online, body, ball, 1, seed=10_000, **options)  # warm-up, not counted
    print("ready", flush=True)
    for line in sys.stdin:
        report = monte_carlo(online, body, ball, 1, seed=int(line), **options)[0]
        # Every cycle: the steps and the cycles after the final plan that kept it (if any).
        cycles = report.run.steps + list(getattr(report.run, "kept", []))
        print(json.dumps([s.cycle_cpu_ms for s in cycles]), flush=True)


def main(a: str, b: str, seeds: int = 8, repeats: int = 2, solver: str = "qp:piqp") -> None:
    """Pair the trees ``a`` and ``b`` (PYTHONPATH directories) over seeds 0 to ``seeds - 1``,
    each ``repeats`` times, on the ``solver`` (``qp:piqp`` or ``qp:daqp``); print the table."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    command = ["nice", "-n", "10", sys.executable, __file__, "--worker", solver]
    workers = {
        name: subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**env, "PYTHONPATH": path},
        )
        for name, path in (("A", a), ("B", b))
    }
    for w in workers.values():
        if w.stdout.readline().strip() != "ready":
            raise SystemExit("a worker failed to start (see its error above)")
    cycles: dict[str, dict[int, list]] = {"A": {}, "B": {}}
    loads = []
    for turn in range(repeats * seeds):
        seed = turn % seeds
        for name in ("A", "B") if turn % 2 == 0 else ("B", "A"):
            w = workers[name]
            w.stdin.write(f"{seed}\n")
            w.stdin.flush()
            cycles[name].setdefault(seed, []).append(json.loads(w.stdout.readline()))
        loads.append(os.getloadavg()[0])
    for w in workers.values():
        w.stdin.close()
        w.wait()
    least = {n: np.concatenate([np.min(r, axis=0) for r in cycles[n].values()]) for n in "AB"}
    every = {n: np.concatenate([np.ravel(r) for r in cycles[n].values()]) for n in "AB"}
    print(
        f"{solver}: {seeds} seeds x {repeats} repeats, {len(least['A'])} cycles each, "
        f"load {min(loads):.1f}-{max(loads):.1f}"
    )
    for label, data in (("least over repeats", least), ("every run", every)):
        med = {n: float(np.median(data[n])) for n in "AB"}
        p99 = {n: float(np.percentile(data[n], 99)) for n in "AB"}
        print(
            f"  {label}: A median {med['A']:.2f} p99 {p99['A']:.2f} ms; B median "
            f"{med['B']:.2f} p99 {p99['B']:.2f} ms; B / A {med['B'] / med['A']:.3f}"
        )


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        worker(sys.argv[2])
    else:
        args = sys.argv[1:]
        main(args[0], args[1], *(int(x) for x in args[2:4]), *args[4:5])

"""Where the online cycle's CPU time goes, per phase (issue 22).

``PYTHONPATH=... python tools/online_phases.py [RUNS] [SEED] [SOLVER]`` runs the benchmark's aim row
(:mod:`rgocp.bench.online`: the ``paper`` scenario at 1 Hz, PIQP, programs built once for the
chaser information's age buckets 0 to 2, the disturbed chaser, 10 % of the measurements lost
and 10 % late, one warm-up run not counted) and prints the mean process CPU time per cycle
of each phase, ms: the functions each phase calls are wrapped with ``process_time`` while a
cycle runs (a few wrapped calls per cycle, so the wrappers cost little). The measurement
update (chaser state, the target's prior ball and consistency test), the target's tube and
set, the program's parameter writes, PIQP, the exact re-check, the decisions, the rest of the
clocked cycle; and the writing of ``online.json`` (``RunReport.document`` and
``json.dumps``), which the cycle's clock does not include.
"""

from __future__ import annotations

import os
import sys

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import collections  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
from time import process_time  # noqa: E402

import numpy as np  # noqa: E402

from rgocp.bench.online import DISTURBED, LOSSES  # noqa: E402
from rgocp.ocp import assemble, qp, qp_status, resolve  # noqa: E402
from rgocp.online import condensed, loop, monte_carlo, online_from_scenario  # noqa: E402
from rgocp.reach.lifted import LiftedTube  # noqa: E402
from rgocp.scenario import load, target_body  # noqa: E402

CLOCKED = ("_update_target", "_solve", "chaser state", "stop rule", "miss bound", "tail check")


def main(runs: int = 10, seed: int = 0, solver: str = "qp:piqp") -> None:
    """``solver``: ``qp:piqp`` (the default) or ``qp:daqp`` (the condensed program,
    :mod:`rgocp.online.condensed`; its solve row is its ``_solve`` less the parameter writes
    and the re-check)."""
    spent: dict[str, float] = collections.defaultdict(float)
    active = [False]

    def wrap(owner: object, name: str, label: str) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            if not active[0]:
                return original(*args, **kwargs)
            start = process_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent[label] += process_time() - start

        setattr(owner, name, timed)

    cls = loop.OnlineInterception
    wrap(cls, "_chaser_state", "measurement: chaser state")
    wrap(cls, "_prior_ball", "measurement: target prior ball")
    wrap(loop, "check_consistency", "measurement: target consistency")
    wrap(loop, "measured_tube", "tube: measured lifted tube")
    wrap(LiftedTube, "target_set", "tube: target set (hull)")
    wrap(cls, "_update_target", "_update_target")
    wrap(cls, "_solve", "_solve")
    wrap(qp.RGOCPQP, "update", "program: parameter writes (qp.update)")
    wrap(qp_status.KeptPIQP, "solve", "solve: PIQP (kept: update, solve, copy)")
    wrap(condensed.CondensedQP, "_solve", "condensed: the whole solve")
    wrap(assemble.Certifier, "check", "recheck: certificate (exact)")
    wrap(resolve, "assemble", "recheck and assembly")
    wrap(cls, "_cheaper_final", "decision: stop rule")
    wrap(cls, "_tolerance", "decision: miss bound")
    wrap(cls, "tail_reaches", "decision: tail check")
    cycle = cls._cycle

    def clocked(self, *args):
        active[0] = True
        try:
            return cycle(self, *args)
        finally:
            active[0] = False

    cls._cycle = clocked
    scenario = copy.deepcopy(load("paper"))
    scenario["online"].update(
        solver=solver, period=1.0, eps_R=0.02, delay=LOSSES["delay"], **DISTURBED
    )
    online = online_from_scenario(scenario, rebuild=False, cheaper_final=True)
    body, ball = target_body(scenario)
    online.build_programs(range(3))
    options = {**LOSSES, "disturbances": ("corner", "random", "adversarial")}
    monte_carlo(online, body, ball, 1, seed=seed + 1, **options)  # warm-up, not counted
    spent.clear()
    reports = monte_carlo(online, body, ball, runs, seed=seed, **options)
    steps = [s for r in reports for s in r.run.steps]
    cpu = np.array([s.cycle_cpu_ms for s in steps])
    start = process_time()
    for r in reports:
        json.dumps(r.document())
    record = 1e3 * (process_time() - start) / len(steps)
    ms = {k: 1e3 * v / len(steps) for k, v in spent.items()}
    get = lambda key: ms.get(key, 0.0)  # noqa: E731
    inside = sum(v for k, v in ms.items() if k.endswith(CLOCKED) or k in CLOCKED)
    rows = {k: v for k, v in ms.items() if k not in ("_update_target", "_solve")}
    rows.pop("recheck and assembly", None)
    whole = rows.pop("condensed: the whole solve", 0.0)
    if whole:  # DAQP's: its _solve less the parameter writes and the re-check inside it
        rows["solve: DAQP condensed (right-hand sides, update, solve)"] = whole - sum(
            get(k) for k in ("program: parameter writes (qp.update)", "recheck and assembly")
        )
    rows["tube: rest of the target update (drift radii, next times)"] = get("_update_target") - sum(
        get(k) for k in ("measurement: target prior ball", "measurement: target consistency",
                         "tube: measured lifted tube", "tube: target set (hull)")
    )  # fmt: skip
    rows["program: lookup, pad, validation, result (rest of _solve)"] = get("_solve") - sum(
        get(k) for k in ("program: parameter writes (qp.update)",
                         "solve: PIQP (kept: update, solve, copy)", "recheck and assembly")
    ) - rows.get("solve: DAQP condensed (right-hand sides, update, solve)", 0.0)  # fmt: skip
    rows["recheck: result assembly (outside the certificate)"] = get("recheck and assembly") - get(
        "recheck: certificate (exact)"
    )
    rows["bookkeeping: rest of the clocked cycle"] = float(np.mean(cpu)) - inside
    rows["online.json: document + json.dumps (outside the clock)"] = record
    print(
        f"{len(steps)} cycles, CPU (the bench's field): median {np.median(cpu):.2f}, mean "
        f"{np.mean(cpu):.2f}, p99 {np.percentile(cpu, 99):.2f} ms; load {os.getloadavg()[0]:.1f}"
    )
    print("| phase | ms per cycle (mean CPU) |\n|---|---:|")
    for key in sorted(rows):
        print(f"| {key} | {rows[key]:.3f} |")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]), *sys.argv[3:4])

"""``rgocp online SCENARIO [--runs K] [--period S] [--seed N] [--out DIR] [bounds]``: Monte Carlo.

The bounds (``--w-max``, ``--chaser-eps-position``, ``--chaser-eps-velocity``, ``--drop``,
``--late``, ``--chaser-drop``, ``--chaser-late``, ``--delay``, ``--final-within``) override the
scenario's ``[online]`` keys of the same names (``drop_fraction``, ``late_fraction``,
``chaser_drop_fraction``, ``chaser_late_fraction`` for the fractions) and are checked like
them; ``--commit-to-end`` sets ``cheaper_final = false`` (no stop rule), ``--final-once``
``final_again = false`` (no final re-plan after the final plan: loop step 3 (e)).
Writes ``online.json`` (the resolved scenario, a summary and one entry per run: the true target,
its disturbance, ``miss_m``, ``tolerance_m``, ``speed_excess_mps``, ``limit_excess`` (how far
the true trajectory went past each limit of the problem, <= 0 where it held), ``limits_broken``
and the steps with ``t``, ``mode``, ``why``, ``source``, ``chaser_source``, ``bounds`` (the
bounds in force, of the plan made at ``plan_made_t``, with the chaser information's age),
``radius``, ``R_delta``, ``status``, ``cycle_ms``, ``cycle_cpu_ms`` and ``guaranteed``) and
``kept`` (the cycle after the final plan that kept it, in the same fields without the checks:
it claims nothing new; the summary counts those cycles and the information they used) and,
with matplotlib, the figures of :mod:`rgocp.online.figures`. Exit status 0 when every step of
every run keeps the guarantee with the truth inside its target set, no fallback happens without a
model violation and none is reported, every miss is within its tolerance, no limit of the problem
is broken on the true trajectory (``u_max``, ``v_max``, the state box, the obstacles:
``limit_excess`` per run) and no bound of the chaser's uncertainty is below its independent
floor (:mod:`rgocp.online.chaser_floor`); 1 otherwise (each broken count printed), 2 on bad
input. A certified miss bound over ``delta_nom`` (too few measurements for
the chaser's own uncertainty) is printed as a note. The programs of every cycle are built before
the runs (as ``python -m rgocp.bench.online`` does): the cycle figures (wall and CPU) are of the
cycles that built none, those that built one on first use are counted and timed apart.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["register", "summary"]


def register(subparsers: Any) -> None:
    """Add the ``online`` command to the ``rgocp`` parser's subparsers."""
    online = subparsers.add_parser(
        "online", help="receding-horizon interception with bounded-error measurements"
    )
    online.add_argument("scenario", help="path of a TOML file, or a built-in name")
    online.add_argument("--runs", type=int, help="Monte Carlo runs (default: online.runs)")
    online.add_argument("--period", type=float, help="seconds between measurements (override)")
    online.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    online.add_argument("--out", default="out", help="folder for online.json (default: out)")
    online.add_argument(
        "--commit-to-end",
        action="store_true",
        help="no stop rule: commit while a commit is certified (online.cheaper_final = false)",
    )
    online.add_argument(
        "--final-once",
        action="store_true",
        help="no final re-plan after the final plan (online.final_again = false)",
    )
    for flag, key, words in _BOUND_OPTIONS:
        online.add_argument(flag, type=float, dest=key, help=f"{words} (default: online.{key})")
    online.set_defaults(run=run)


#: The options that override the scenario's bounds: (flag, [online] key, help).
_BOUND_OPTIONS = (
    ("--w-max", "w_max", "bound of the chaser's additive acceleration, m/s^2"),
    ("--chaser-eps-position", "chaser_eps_position", "chaser position measurement error, m"),
    ("--chaser-eps-velocity", "chaser_eps_velocity", "chaser velocity measurement error, m/s"),
    ("--drop", "drop_fraction", "probability that a target measurement is lost"),
    ("--late", "late_fraction", "probability that a target measurement is late"),
    ("--chaser-drop", "chaser_drop_fraction", "probability that a chaser measurement is lost"),
    ("--chaser-late", "chaser_late_fraction", "probability that a chaser measurement is late"),
    ("--delay", "delay", "age of a late measurement (target's and chaser's), s"),
    ("--final-within", "final_within", "go final once the miss bound is within this, m"),
    ("--miss-budget", "miss_budget", "the final offset spends the miss bound up to this, m"),
)


def summary(reports: list, open_loop: Any, delta_nom: float) -> dict[str, Any]:
    """Aggregates of the runs: guarantee, misses, cycle times, effort against the open loop."""
    from .loop import MODES

    cycles = np.array([s.cycle_ms for r in reports for s in r.run.steps + r.run.kept])
    misses = np.array([r.miss_m for r in reports])
    tolerances = np.array([r.run.tolerance_m for r in reports])
    effort = np.array([r.run.effort for r in reports])
    open_effort = float(np.sum(open_loop.u_nominal**2)) if open_loop.certified else float("nan")
    return {
        "runs": len(reports),
        "steps": int(cycles.size),
        "guarantee_lost_steps": int(sum(not ok for r in reports for ok in r.guaranteed)),
        "fallbacks_without_violation": sum(r.fallbacks_without_violation for r in reports),
        "limit_broken_runs": int(sum(bool(r.limits_broken) for r in reports)),
        "limits_broken": _limits_broken(reports),
        "floor_ratio_max": max(r.floor_ratio for r in reports),
        "truth_outside_set_steps": int(sum(not ok for r in reports for ok in r.in_set)),
        "model_violations": int(sum(r.run.model_violation is not None for r in reports)),
        "miss_max_m": float(misses.max()),
        "miss_median_m": float(np.median(misses)),
        "tolerance_max_m": float(tolerances.max()),
        "within_tolerance": int(np.sum(misses <= tolerances)),
        "within_delta_nom": int(np.sum(misses <= delta_nom)),
        "tolerance_over_delta_nom": int(np.sum(tolerances > delta_nom)),
        # Wall and CPU time of the cycles that built no program (tube update + re-plan), and
        # of those that did (a program built on first use, tens of ms): reported apart.
        **_cycle_times(reports),
        "effort_closed_median": float(np.median(effort)),
        "effort_open_loop": open_effort,
        "open_loop_R_delta": float(open_loop.R_delta),
        # Every cycle's mode, the kept ones (loop step 3 (e)) too: they sum to "steps".
        "modes": {
            mode: int(sum(s.mode == mode for r in reports for s in r.run.steps + r.run.kept))
            for mode in (*MODES, "kept")
        },
        "chaser_sources": _sources(reports, "steps", "chaser_source"),
        # After the final plan (loop step 3 (e)): the final re-plans taken, and the cycles that
        # kept the plan in force with the information they used (neither is a promise).
        "final_again_replans": int(
            sum(
                s.mode == "final"
                for r in reports
                if r.run.final_step is not None
                for s in r.run.steps[r.run.final_step + 1 :]
            )
        ),
        "kept": {
            "cycles": int(sum(len(r.run.kept) for r in reports)),
            "sources": _sources(reports, "kept", "source"),
            "chaser_sources": _sources(reports, "kept", "chaser_source"),
        },
    }


def _sources(reports: list, cycles: str, name: str) -> dict[str, int]:
    """How many of the runs' ``cycles`` (``steps`` or ``kept``) used information of each kind,
    by their ``name`` (``source``, the target's, or ``chaser_source``)."""
    used = [_kind(getattr(s, name)) for r in reports for s in getattr(r.run, cycles)]
    return {kind: used.count(kind) for kind in ("measured", "late", "lost")}


def _cycle_times(reports: list) -> dict[str, Any]:
    """Median and 99th percentile of the cycles' wall and CPU times, ms, of the cycles that
    built no program (``cycle_*``) and of those that did (``build_cycle_*``)."""
    steps = [s for r in reports for s in r.run.steps + r.run.kept]  # every cycle
    out: dict[str, Any] = {"cycles_with_build": int(sum(s.build_ms > 0 for s in steps))}
    for prefix, built in (("cycle", False), ("build_cycle", True)):
        chosen = [s for s in steps if (s.build_ms > 0) == built]
        for clock, name in (("", "cycle_ms"), ("_cpu", "cycle_cpu_ms")):
            times = np.array([getattr(s, name) for s in chosen])
            for stat, q in (("median", 50), ("p99", 99)):
                value = float(np.percentile(times, q)) if times.size else float("nan")
                out[f"{prefix}{clock}_{stat}_ms"] = value
    return out


def _limits_broken(reports: list) -> dict[str, int]:
    """Runs that broke each limit of the problem, by name (every limit checked, 0 or more)."""
    names = dict.fromkeys(name for r in reports for name in r.limit_excess)
    return {name: int(sum(name in r.limits_broken for r in reports)) for name in names}


def broken_promises(totals: dict[str, Any], runs: int) -> list[str]:
    """The counts of :func:`summary` that mean a broken promise, as words; empty when every
    promise held (the exit status is 1 otherwise)."""
    from .simulate import FLOOR_ROUNDING

    broken = [
        f"{totals[key]} {words}"
        for key, words in (
            ("guarantee_lost_steps", "steps without the guarantee"),
            ("truth_outside_set_steps", "steps with the truth outside the target set"),
            ("fallbacks_without_violation", "fallbacks without a model violation"),
            ("model_violations", "model violations"),
            ("limit_broken_runs", "runs breaking a limit"),
        )
        if totals[key] > 0
    ]
    if totals["within_tolerance"] < runs:
        broken.append(f"{runs - totals['within_tolerance']} misses over their tolerance")
    if not totals["floor_ratio_max"] <= 1 + FLOOR_ROUNDING:
        broken.append(f"a bound below its floor ({totals['floor_ratio_max']:.6g})")
    return broken


def _counts(kinds: dict[str, int]) -> str:
    """``measured 3, late 1, lost 0``."""
    return ", ".join(f"{kind} {n}" for kind, n in kinds.items())


def _kind(source: str) -> str:
    """``measured``, ``late`` or ``lost`` (also too late or stale: the older one used)."""
    return source if source == "measured" else "late" if source.startswith("late") else "lost"


def run(args: argparse.Namespace) -> int:
    from ..checks import as_positive_int
    from ..errors import SolverNotAvailableError
    from ..results import write_result
    from ..scenario import load, resolve, target_body
    from .simulate import monte_carlo, online_from_scenario

    scenario = load(args.scenario)
    if args.period is not None:
        scenario["online"]["period"] = args.period
    if args.runs is not None:
        scenario["online"]["runs"] = args.runs
    if args.commit_to_end:
        scenario["online"]["cheaper_final"] = False
    if args.final_once:
        scenario["online"]["final_again"] = False
    for _, key, _ in _BOUND_OPTIONS:
        if getattr(args, key) is not None:
            scenario["online"][key] = getattr(args, key)
    scenario = resolve(scenario)  # the overrides checked like the file's own values
    runs = as_positive_int(scenario["online"]["runs"], "online.runs")
    online = online_from_scenario(scenario)
    body, ball = target_body(scenario)
    o = scenario["online"]
    # The programs built before the runs, as the bench does: a cycle's time is then the tube
    # update and the re-plan (those still built on first use are counted apart).
    start_wall, start_cpu = time.perf_counter(), time.process_time()
    built = online.build_programs(
        range(3) if o["chaser_drop_fraction"] or o["chaser_late_fraction"] else (0,)
    )
    build_wall, build_cpu = time.perf_counter() - start_wall, time.process_time() - start_cpu
    reports = monte_carlo(
        online, body, ball, runs, seed=args.seed, drop=o["drop_fraction"],
        late=o["late_fraction"], delay=o["delay"], chaser_drop=o["chaser_drop_fraction"],
        chaser_late=o["chaser_late_fraction"],
    )  # fmt: skip
    totals = summary(reports, online.open_loop(), online.problem.delta_nom)
    totals.update(programs_built_first=built, build_wall_s=build_wall, build_cpu_s=build_cpu)
    document = {
        "format": "rgocp-online/1",
        "scenario": scenario,
        "summary": totals,
        "runs": [r.document() for r in reports],
    }
    path = write_result(Path(args.out) / "online.json", document)
    print(
        f"scenario     {scenario['name']} (period {scenario['online']['period']:g} s, "
        f"eps_R {scenario['online']['eps_R']:g} rad, eps_omega "
        f"{scenario['online']['eps_omega']:g} rad/s)"
    )
    print(f"runs         {runs}, {totals['steps']} measurement cycles, modes {totals['modes']}")
    print(
        f"chaser       w_max {o['w_max']:g} m/s^2, measured within {o['chaser_eps_position']:g} "
        f"m and {o['chaser_eps_velocity']:g} m/s; target measurements lost "
        f"{o['drop_fraction']:g}, late {o['late_fraction']:g}; chaser measurements lost "
        f"{o['chaser_drop_fraction']:g}, late {o['chaser_late_fraction']:g} (by "
        f"{o['delay']:g} s)"
    )
    limits = ", ".join(f"{k} {v}" for k, v in totals["limits_broken"].items())
    print(
        f"guarantee    lost at {totals['guarantee_lost_steps']} steps; truth outside the step's "
        f"target set at {totals['truth_outside_set_steps']} steps; model violations "
        f"{totals['model_violations']}; fallbacks without one "
        f"{totals['fallbacks_without_violation']}; runs breaking a limit "
        f"{totals['limit_broken_runs']} ({limits or 'no limits'}, on the true trajectory); "
        f"largest bound floor / bound {totals['floor_ratio_max']:.4f} (at most 1)"
    )
    print(
        f"miss         max {1e3 * totals['miss_max_m']:.2f} mm, median "
        f"{1e3 * totals['miss_median_m']:.2f} mm; within tolerance "
        f"{totals['within_tolerance']}/{runs} (max {1e3 * totals['tolerance_max_m']:.2f} mm), "
        f"within delta_nom {totals['within_delta_nom']}/{runs}"
    )
    if totals["tolerance_over_delta_nom"]:
        p = online.problem
        last = online.measurement_steps[-1] if online.measurement_steps else 0
        print(
            f"note         the certified miss bound exceeds delta_nom ({1e3 * p.delta_nom:g} "
            f"mm) in {totals['tolerance_over_delta_nom']}/{runs} runs (max "
            f"{1e3 * totals['tolerance_max_m']:.1f} mm): it is the target's spread at T_f from "
            f"the last measurement used plus the chaser's own uncertainty (at least "
            f"{1e3 * online.bounds.tolerance(p.N - last):.1f} mm, from t = {last * p.dt:g} s, the "
            "last cycle); a shorter period lowers both"
        )
    print(
        f"programs     {built} built before the runs ({build_wall:.2f} s wall, {build_cpu:.2f} "
        f"s CPU); {totals['cycles_with_build']} cycles built one on first use"
    )
    print(
        f"cycle        tube update + re-plan, no build: median {totals['cycle_median_ms']:.1f} "
        f"ms wall, {totals['cycle_cpu_median_ms']:.1f} ms CPU; p99 "
        f"{totals['cycle_p99_ms']:.1f} ms wall, {totals['cycle_cpu_p99_ms']:.1f} ms CPU"
    )
    if totals["cycles_with_build"]:
        print(
            f"             with a program build: median {totals['build_cycle_median_ms']:.1f} "
            f"ms wall, {totals['build_cycle_cpu_median_ms']:.1f} ms CPU"
        )
    print(
        f"effort       closed loop median {totals['effort_closed_median']:.4f} N^2, open-loop "
        f"plan {totals['effort_open_loop']:.4f} N^2"
    )
    kept = totals["kept"]
    print(
        f"final again  {totals['final_again_replans']} final re-plans after the stop, "
        f"{kept['cycles']} cycles kept the plan in force (target information "
        f"{_counts(kept['sources'])}; chaser {_counts(kept['chaser_sources'])})"
        if o["final_again"]
        else "final again  off (online.final_again = false): the final plan is the last decision"
    )
    print(f"wrote        {path}")
    try:
        from .figures import save_online_figures

        written = save_online_figures(path.parent, reports)
        print(f"figures      {', '.join(p.name for p in written)}")
    except SolverNotAvailableError:
        print("figures      skipped: matplotlib is not installed (pip install rgocp[plot])")
    broken = broken_promises(totals, runs)
    if broken:
        print(f"FAILED       {'; '.join(broken)}")
    return 1 if broken else 0

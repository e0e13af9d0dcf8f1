"""Benchmark: the online interception of the built-in ``paper`` scenario (issues 13 and 22).

``python -m rgocp.bench.online [--runs K] [--seed N]`` runs ``K`` Monte Carlo interceptions
(:func:`rgocp.online.monte_carlo`: true targets inside the initial uncertainty, half of the runs
with measurement noise at the corners of its bounds) per configuration, 1 Hz measurements,
``eps_R = 0.02`` rad, and prints one row per configuration:

- the chaser's uncertainty (``w_max`` m/s^2, position and velocity measurement errors), the
  target's measurements lost and late and the chaser's (fractions; late ones made 0.5 s
  before they arrive); the disturbance cycles over the runs: at a corner of its bound, random,
  adversarial (bang-bang along the velocity limit's worst direction), and the reach
  adversaries of :mod:`rgocp.online.adversary` (``aim_miss``: the committing plans' promise and
  the final miss; ``aim_bias``: the same with the target's errors a persistent bias along the
  first aim; ``aim_limits``: the tightest limit; all with the measurement errors of the
  chaser and of the target at their aimed corners);
- the final miss (median, max) against its tolerance (each run's own, the max shown) and
  ``delta_nom``; the runs within each;
- the steps at which the independent check finds the guarantee lost, the fallbacks without a
  model violation, the model violations, the runs whose true (disturbed) velocity broke
  ``v_max`` (all must be 0); ``floor ratio``: the largest of each plan's tightenings and pad
  over its independent floor (:mod:`rgocp.online.chaser_floor`; at most 1, and near 1 where
  the bounds are tight);
- the cycle time (tube update + re-plan, wall clock): median and 99th percentile, over every
  measurement of every run, and the 99th percentile without the cycles that built a program;
  the same for the process's CPU time over each cycle (``cpu``: on a shared machine the wall
  clock includes waiting for a core); ``x rebuild``: the median wall cycle over the
  rebuild-every-cycle baseline's;
- the control effort ``sum_k |u_k|^2`` of the closed loop (median over runs) against the
  open-loop plan of the same bounds (the scenario's RG-OCP solved once over the whole horizon,
  offsets from the start): its nominal alone (``effort open``, which does not intercept the
  truth) and its control that reaches each truth (``open to truth``, nominal plus the constant
  witness offset of the true grasp point, which only an oracle could apply; median over runs),
  and the least effort of any control that brings the undisturbed chaser to the true grasp
  point (``least to truth``, no limits: a lower bound for every controller that ends there);
- ``stops``: whether a committing re-plan goes final where that costs no more than its
  nominal (``when cheaper``, the loop's default, :mod:`rgocp.online.loop` step 3 (a')) or the
  loop commits while it can (``at the end``).

Rows: the baseline (every program rebuilt at every cycle), the aim (programs built once,
``runs`` runs), the aim committing to the end (``runs`` runs: the same cycles as before
the stop rule, for the cycle times), the aim going final once its miss bound is within 45 mm
(``final within``: fewer late commits), the aim whose final offset aims at the nearest point
to the estimate (``miss budget`` 0, ``runs`` runs; every other row's final offset spends the
room between its miss bound and ``delta_nom`` = 50 mm on effort, the default,
:mod:`rgocp.online.loop` step 3 (a'')), and the undisturbed loop without losses (issue 13's
setting). Options: ``--rows`` picks configurations
(``rebuilt,aim,commit,within,nearest,calm``); ``--drop``,
``--late``, ``--chaser-drop``, ``--chaser-late``, ``--delay`` set the losses of the disturbed
rows; ``--disturbances`` the cycle of disturbances
(``corner,random,adversarial,aim_miss,aim_bias,aim_limits``). A second table gives, per row
and per disturbance, the counts that must be 0 and the closest margins (:func:`margins`: the
largest witness norm, the largest miss over its tolerance, each limit's largest excess).
Each row warms up with one run first (imports; each remaining-horizon program built once per
configuration), which the table does not count; the rows whose programs are built once build
them first for the chaser information's age buckets 0 to 2 (``build_programs``: a lost or late
chaser measurement plans with the programs of its bucket). BLAS runs on one thread. The
machine may be shared: the numbers are medians of many cycles, but a loaded machine shifts
them.
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:  # one BLAS thread, for timings independent of the cores
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

import argparse
import copy
from collections.abc import Sequence

import numpy as np

__all__ = ["format_margins", "format_table", "main", "margins", "run"]

COLUMNS = (
    "programs",
    "stops",
    "final within (mm)",
    "miss budget (mm)",
    "w_max",
    "eps x, v",
    "lost, late",
    "chaser lost, late",
    "runs",
    "miss med (mm)",
    "miss max (mm)",
    "tol max (mm)",
    "<= tol",
    "<= delta_nom",
    "lost",
    "fallbacks",
    "violations",
    "limits broken",
    "outside set",
    "floor ratio",
    "cycle med (ms)",
    "cycle p99 (ms)",
    "p99 no build",
    "x rebuild",
    "cpu med (ms)",
    "cpu p99 (ms)",
    "effort closed",
    "effort open",
    "open to truth",
    "least to truth",
    "final_prior_set",
)

#: The chaser's bounds and the losses of the aim (issue 22): w_max m/s^2, position m, velocity
#: m/s; fractions of target measurements lost and late, and the age of a late one, s.
DISTURBED = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}
LOSSES = {"drop": 0.1, "late": 0.1, "chaser_drop": 0.1, "chaser_late": 0.1, "delay": 0.5}

#: The configurations by name (``--rows``).
ROWS = ("rebuilt", "aim", "commit", "within", "nearest", "calm")


def _configurations(
    runs: int, losses: dict, rows: Sequence[str] = ROWS
) -> list[tuple[str, bool, dict, dict, int]]:
    """(programs, cheaper_final, bounds, losses, runs): the baseline, the aim, the aim
    committing to the end (no stop rule), the aim going final once its miss bound is within
    45 mm, the undisturbed loop."""
    few = max(4, runs // 4)
    calm = {key: 0.0 for key in DISTURBED}
    early = {**DISTURBED, "final_within": 0.045}
    nearest = {**DISTURBED, "miss_budget": 0.0}
    table = {
        "rebuilt": ("rebuilt", True, DISTURBED, losses, few),
        "aim": ("built once", True, DISTURBED, losses, runs),
        "commit": ("built once", False, DISTURBED, losses, runs),
        "within": ("built once", True, early, losses, few),
        "nearest": ("built once", True, nearest, losses, runs),
        "calm": ("built once", True, calm, {}, few),
    }
    return [table[name] for name in rows]


def run(
    runs: int = 200,
    seed: int = 0,
    losses: dict | None = None,
    rows: Sequence[str] = ROWS,
    disturbances: tuple[str, ...] | None = None,
    solver: str = "qp:daqp",
) -> list[dict]:
    """One row per configuration of :func:`_configurations`; ``solver`` the re-plans' QP
    backend (``"qp:daqp"``: the condensed program, :mod:`rgocp.online.condensed`)."""
    from ..online import monte_carlo, online_from_scenario, reach_point
    from ..online.simulate import DISTURBANCE_CYCLE
    from ..scenario import load, target_body

    disturbances = DISTURBANCE_CYCLE if disturbances is None else tuple(disturbances)
    base = load("paper")
    losses = LOSSES if losses is None else losses
    out = []
    for programs, cheaper, bounds, lost, count in _configurations(runs, losses, rows):
        scenario = copy.deepcopy(base)
        scenario["online"].update(
            solver=solver, period=1.0, eps_R=0.02, delay=lost.get("delay", 0.0), **bounds
        )
        online = online_from_scenario(
            scenario, rebuild=programs == "rebuilt", cheaper_final=cheaper
        )
        body, ball = target_body(scenario)
        options = {**lost, "disturbances": disturbances}
        if programs == "built once":  # the chaser information's age buckets 0 to 2
            online.build_programs(range(3))
        monte_carlo(online, body, ball, 1, seed=seed + 1, **options)  # warm-up, not counted
        reports = monte_carlo(online, body, ball, count, seed=seed, **options)
        steps = [s for r in reports for s in r.run.steps]
        # Every cycle's time: the steps and the cycles after the final plan that kept it.
        timed = steps + [s for r in reports for s in r.run.kept]
        cycles = np.array([s.cycle_ms for s in timed])
        unbuilt = np.array([s.cycle_ms for s in timed if s.build_ms == 0.0])
        misses = np.array([r.miss_m for r in reports])
        tolerances = np.array([r.run.tolerance_m for r in reports])
        open_loop = online.open_loop()
        # The open-loop set's control that reaches each truth: one constant offset, the
        # nearest point of its reach to the true grasp point (reached: the witness itself).
        G = online._G(online.problem.N, 0)
        final = open_loop.x_nominal[-1][online.pos]
        to_truth = []
        for r in reports:
            s = reach_point(G, open_loop.R_delta, r.truth.grasp(online.problem.N) - final)
            to_truth.append(float(np.sum((open_loop.u_nominal + open_loop.R_delta * s) ** 2)))
        least = _least_effort(online, [r.truth.grasp(online.problem.N) for r in reports])
        cpu = [s.cycle_cpu_ms for s in timed]
        out.append(
            {
                "programs": programs,
                "stops": "when cheaper" if cheaper else "at the end",
                "final within (mm)": 1e3 * bounds.get("final_within", 0.0),
                "miss budget (mm)": 1e3 * online.miss_budget,
                "w_max": bounds["w_max"],
                "eps x, v": f"{bounds['chaser_eps_position']:g}, {bounds['chaser_eps_velocity']:g}",
                "lost, late": f"{lost.get('drop', 0):g}, {lost.get('late', 0):g}",
                "chaser lost, late": (
                    f"{lost.get('chaser_drop', 0):g}, {lost.get('chaser_late', 0):g}"
                ),
                "runs": count,
                "miss med (mm)": 1e3 * float(np.median(misses)),
                "miss max (mm)": 1e3 * float(misses.max()),
                "tol max (mm)": 1e3 * float(tolerances.max()),
                "<= tol": int(np.sum(misses <= tolerances)),
                "<= delta_nom": int(np.sum(misses <= online.problem.delta_nom)),
                "lost": int(sum(not ok for r in reports for ok in r.guaranteed)),
                "fallbacks": sum(r.fallbacks_without_violation for r in reports),
                "violations": int(sum(r.run.model_violation is not None for r in reports)),
                "limits broken": int(sum(bool(r.limits_broken) for r in reports)),
                "limits by name": {
                    name: int(sum(name in r.limits_broken for r in reports))
                    for name in dict.fromkeys(k for r in reports for k in r.limit_excess)
                },
                "outside set": int(sum(not ok for r in reports for ok in r.in_set)),
                "floor ratio": max(r.floor_ratio for r in reports),
                "cycle med (ms)": float(np.median(cycles)),
                "cycle p99 (ms)": float(np.percentile(cycles, 99)),
                "p99 no build": float(np.percentile(unbuilt, 99)) if unbuilt.size else np.nan,
                "cpu med (ms)": float(np.median(cpu)),
                "cpu p99 (ms)": float(np.percentile(cpu, 99)),
                "effort closed": float(np.median([r.run.effort for r in reports])),
                "effort open": float(np.sum(open_loop.u_nominal**2)),
                "open to truth": float(np.median(to_truth)),
                "least to truth": float(np.median(least)),
                "final_prior_set": int(sum(s.mode == "final_prior_set" for s in steps)),
                "by disturbance": margins(reports),
            }
        )
    baseline = [row["cycle med (ms)"] for row in out if row["programs"] == "rebuilt"]
    for row in out:
        row["x rebuild"] = row["cycle med (ms)"] / baseline[0] if baseline else np.nan
    return out


#: The columns of :func:`format_margins`.
MARGIN_COLUMNS = (
    "runs",
    "lost",
    "fallbacks",
    "violations",
    "limits broken",
    "outside set",
    "witness max",
    "miss - tol max (mm)",
    "u_max excess max",
    "v_max excess max",
)


def margins(reports: Sequence) -> dict[str, dict]:
    """Per disturbance mode of ``reports``: the counts that must be 0 and the closest
    margins. ``witness max``: the largest witness norm of any step (at most 1: the guarantee
    and each committing plan's promise, :func:`rgocp.online.simulate.check_step`); ``miss -
    tol max``: the largest final miss over its tolerance (<= 0; runs with a model violation,
    whose tolerance is infinite, left out); ``<limit> excess max``: the largest excess of the
    true run over each limit of the problem (<= 0; the slack left is its negative)."""
    out: dict[str, dict] = {}
    for mode in dict.fromkeys(r.disturbance for r in reports):
        group = [r for r in reports if r.disturbance == mode]
        finite = [r.miss_m - r.run.tolerance_m for r in group if np.isfinite(r.run.tolerance_m)]
        row = {
            "runs": len(group),
            "lost": int(sum(not ok for r in group for ok in r.guaranteed)),
            "fallbacks": sum(r.fallbacks_without_violation for r in group),
            "violations": int(sum(r.run.model_violation is not None for r in group)),
            "limits broken": int(sum(bool(r.limits_broken) for r in group)),
            "outside set": int(sum(not ok for r in group for ok in r.in_set)),
            "witness max": max((n for r in group for n in r.witness_norms), default=np.nan),
            "miss - tol max (mm)": 1e3 * max(finite) if finite else np.nan,
        }
        for name in dict.fromkeys(k for r in group for k in r.limit_excess):
            row[f"{name} excess max"] = max(r.limit_excess.get(name, -np.inf) for r in group)
        out[mode] = row
    return out


def format_margins(rows: Sequence[dict]) -> str:
    """A markdown table of each row's :func:`margins`, one line per disturbance mode."""

    def cell(value: object) -> str:
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    head = ("row", "disturbance", *MARGIN_COLUMNS)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        name = f"{row['programs']}, {row['stops']}, within {row['final within (mm)']:g}"
        name += f", budget {row['miss budget (mm)']:g}, w_max {row['w_max']:g}"
        for mode, m in row["by disturbance"].items():
            cells = [cell(m.get(c, np.nan)) for c in MARGIN_COLUMNS]
            lines.append("| " + " | ".join([name, mode, *cells]) + " |")
    return "\n".join(lines)


def _least_effort(online, points: Sequence[np.ndarray]) -> np.ndarray:
    """``min sum_k |u_k|^2`` over controls that bring the undisturbed chaser from ``x0`` to
    each point at ``T_f`` (no limits: a lower bound of what any controller that ends there
    spends), N^2: ``|H^+ (y - P A^N x0)|^2`` with ``H`` the map of the stacked controls."""
    p = online.problem
    A, B = online.Ad, online.Bd
    blocks, power = [], np.eye(A.shape[0])
    for _ in range(p.N):  # A^(N-1-k) B for k = N-1 down to 0
        blocks.append((power @ B)[online.pos])
        power = A @ power
    H = np.hstack(blocks[::-1])
    free = (power @ p.x0)[online.pos]
    pinv = np.linalg.pinv(H)
    return np.array([float(np.sum((pinv @ (y - free)) ** 2)) for y in points])


def format_table(rows: Sequence[dict]) -> str:
    """A markdown table of :func:`run`'s rows."""

    def cell(value: object) -> str:
        if isinstance(value, float):
            return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
        return str(value)

    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(cell(row[c]) for c in COLUMNS) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table; exit 1 if any step lost the guarantee, any miss exceeds its tolerance,
    any run fell back without a model violation or broke a limit of the problem on its true
    trajectory (``u_max``, ``v_max``, the state box, the obstacles), any truth lay outside its
    step's target set, or any bound is below its floor."""
    parser = argparse.ArgumentParser(prog="python -m rgocp.bench.online", description=__doc__)
    parser.add_argument("--runs", type=int, default=200, help="runs of the aim row (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rows", default=",".join(ROWS), help="configurations, by name")
    for key, value in LOSSES.items():
        flag = "--" + key.replace("_", "-")
        parser.add_argument(flag, type=float, default=value, dest=key, help=f"default {value:g}")
    parser.add_argument(
        "--disturbances", default="corner,random,adversarial,aim_miss,aim_bias,aim_limits",
        help="the cycle of the chaser's disturbances (rgocp.online.simulate.DISTURBANCES)",
    )  # fmt: skip
    parser.add_argument(
        "--solver", default="qp:daqp", choices=("qp:piqp", "qp:daqp"),
        help="the re-plans' QP backend (qp:daqp: condensed, a kept active-set model)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error(f"expected --runs >= 1, got {args.runs}")
    from ..online.simulate import DISTURBANCES, FLOOR_ROUNDING

    cycle = tuple(args.disturbances.split(","))
    if not cycle or any(name not in DISTURBANCES for name in cycle):
        parser.error(
            f"expected --disturbances among {','.join(DISTURBANCES)}, got {args.disturbances!r}"
        )
    names = tuple(args.rows.split(","))
    if not names or any(name not in ROWS for name in names):
        parser.error(f"expected --rows among {','.join(ROWS)}, got {args.rows!r}")
    losses = {key: getattr(args, key) for key in LOSSES}
    rows = run(args.runs, args.seed, losses, names, cycle, args.solver)

    print(
        "Online interception of the paper's scenario: 1 Hz measurements, eps_R = 0.02 rad, "
        "disturbed chaser and lost/late measurements as the columns say (BLAS on 1 thread; "
        "cycle = tube update + re-plan, wall clock, every measurement of every run; the "
        "machine may be shared).\n"
    )
    print(format_table(rows))
    print(
        "\nBy disturbance (rgocp.online.adversary: aim_miss and aim_limits aim at the final "
        "reach and at the tightest limit, aim_bias as aim_miss with a persistent target bias; "
        "adversarial is the greedy bang-bang on the largest velocity component): the counts "
        "that must be 0 and the closest margins.\n"
    )
    print(format_margins(rows))
    bad = any(
        r["lost"] or r["<= tol"] < r["runs"] or r["violations"] or r["fallbacks"]
        or r["limits broken"] or r["outside set"] or r["floor ratio"] > 1 + FLOOR_ROUNDING
        for r in rows
    )  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

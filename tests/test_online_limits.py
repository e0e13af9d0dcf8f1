"""The Monte Carlo harness checks every limit of the problem on the true (disturbed) trajectory,
and the CLI's exit status and output carry every count that means a broken promise."""

import contextlib
import io
import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rgocp.geometry.target_set as target_sets
import rgocp.online.figures as figures
from rgocp.cli import main
from rgocp.dynamics import HCW
from rgocp.ocp.problem import Halfspace
from rgocp.online import ChaserUncertainty
from rgocp.online.cli import broken_promises
from rgocp.online.simulate import DisturbedPlant, RunReport


def _limits(**limits):
    """A stand-in for a problem: only the limits the harness reads."""
    base = {"u_max": 1.0, "control_set": "box", "v_max": None, "state_lower": None}
    return SimpleNamespace(**{**base, "state_upper": None, "obstacles": (), **limits})


def _peak_run():
    """HCW with a constant disturbance and control over 48 s: its cross-track position
    ``z(t)`` peaks at t ~ 47 s, inside a 3 s disturbance piece; the peak and the pieces' ends
    from this test's own dense ``solve_ivp``."""
    dynamics = HCW(0.05, 32.0)
    x0 = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.05])
    w_max, u = 1e-5, np.array([0.0, 0.0, 2e-5])
    plant = DisturbedPlant(
        dynamics, 12.0, x0, ChaserUncertainty(w_max=w_max), np.random.default_rng(0), "corner"
    )
    for _ in range(4):
        plant.apply(u)
    w = w_max * plant.direction
    motion = solve_ivp(
        lambda _, y: dynamics.A @ y + dynamics.B @ u + np.r_[0, 0, 0, w],
        (0.0, 48.0), x0, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True,
    )  # fmt: skip
    z = motion.sol(np.linspace(0.0, 48.0, 48001))[2]
    ends = motion.sol(np.arange(17) * 3.0)[2]
    return plant, float(z.max()), float(ends.max()), u


def test_every_limit_is_checked_between_samples_on_the_true_trajectory():
    plant, peak, ends, u = _peak_run()
    assert peak - ends > 1e-3  # the pieces' ends alone miss the peak
    bound = 0.5 * (peak + ends)  # broken between the ends only
    z_up = np.full(6, np.inf)
    z_up[2] = bound
    broken = plant.limit_excess(
        _limits(u_max=0.9 * u[2], v_max=1.0, state_upper=z_up, state_lower=np.full(6, -np.inf),
                obstacles=(Halfspace(np.array([0.0, 0.0, 2.0]), -2 * bound),))
    )  # fmt: skip
    assert broken["u_max"] == pytest.approx(0.1 * u[2], rel=1e-12)
    for name in ("state_upper", "obstacles"):
        assert broken[name] == pytest.approx(peak - bound, abs=1e-4), name
    assert broken["state_lower"] == -np.inf and broken["v_max"] < 0
    # Just above the dense truth's peak (the harness's points inside a piece, 1e-4 m): held.
    z_up[2] = peak + 1e-4
    held = plant.limit_excess(
        _limits(u_max=1.1 * np.linalg.norm(u), control_set="ball", state_upper=z_up,
                obstacles=(Halfspace(np.array([0.0, 0.0, 1.0]), -(peak + 1e-4)),))
    )  # fmt: skip
    assert set(held) == {"u_max", "state_upper", "obstacles"}
    assert max(held.values()) < 0 and held["state_upper"] > -2e-4


def _run(argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(argv)
    return code, out.getvalue()


def test_the_exit_status_and_the_output_carry_every_broken_promise(tmp_path, monkeypatch):
    """A stand-in for a tube that misses the truth (the target set's ``contains`` says
    "outside") and for a fallback without a model violation: the witness check still passes,
    exit 1 all the same, and both counts are printed."""
    monkeypatch.setattr(
        target_sets.TargetSet, "contains", lambda self, points, tol=0.0: np.zeros(len(points), bool)
    )
    monkeypatch.setattr(RunReport, "fallbacks_without_violation", property(lambda self: 1))
    monkeypatch.setattr(figures, "save_online_figures", lambda *_: [])  # not what is tested
    argv = ["online", "paper", "--runs", "1", "--period", "10", "--out", str(tmp_path)]
    code, out = _run(argv)
    summary = json.loads((tmp_path / "online.json").read_text())["summary"]
    steps = summary["steps"]
    assert summary["guarantee_lost_steps"] == 0 and summary["truth_outside_set_steps"] == steps
    assert code == 1
    assert f"truth outside the step's target set at {steps} steps" in out
    assert f"FAILED       {steps} steps with the truth outside the target set; 1 fallbacks" in out
    assert set(summary["limits_broken"]) == {"u_max", "v_max"}
    assert summary["limit_broken_runs"] == 0
    # The programs are built before the runs: the cycle figures are of cycles without a build.
    assert summary["programs_built_first"] > 0 and summary["cycles_with_build"] == 0
    assert summary["cycle_cpu_median_ms"] > 0 and "no build: median" in out


def test_each_count_of_a_broken_promise_fails_alone():
    good = {
        "guarantee_lost_steps": 0, "truth_outside_set_steps": 0, "fallbacks_without_violation": 0,
        "model_violations": 0, "limit_broken_runs": 0, "within_tolerance": 3,
        "floor_ratio_max": 1.0,
    }  # fmt: skip
    assert broken_promises(good, 3) == []
    for key, bad in [*((k, 1) for k in list(good)[:5]), ("within_tolerance", 2)]:
        assert len(broken_promises({**good, key: bad}, 3)) == 1, key
    assert broken_promises({**good, "floor_ratio_max": 1.01}, 3)
    assert broken_promises({**good, "floor_ratio_max": float("nan")}, 3)


def test_a_kept_plan_records_the_bounds_it_was_made_under():
    """Every re-plan of one cycle made to fail (a stand-in for a failing solver): the step
    keeps the plan in force and records that plan's bounds, not those of a plan not made."""
    from rgocp.online import monte_carlo, online_from_scenario
    from rgocp.scenario import load, target_body

    bounds = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}
    scenario = load({"online": {**bounds, "period": 10.0, "cheaper_final": False}})
    online = online_from_scenario(scenario)
    body, ball = target_body(scenario)
    solve = online._solve

    def failing(n, *args):
        result, solved, built = solve(n, *args)
        if n == online.problem.N - 20 / online.problem.dt:  # the cycle at t = 20 s
            result = SimpleNamespace(certified=False, status="inaccurate", reason="stand-in")
        return result, solved, built

    online._solve = failing
    (report,) = monte_carlo(online, body, ball, 1, seed=0)
    step = next(s for s in report.run.steps if s.t == 20.0)
    assert step.mode == "kept_final" and step.plan.start < step.k
    plan = step.plan
    made = online.limits_for(online.problem.N - plan.start, plan.offset_start, plan.age)
    not_made = online.limits_for(online.problem.N - step.k, 0, 0)
    assert step.bounds["tightening"] == list(made["tightening"])
    assert step.bounds["tightening"] != list(not_made["tightening"])
    assert step.bounds["plan_made_t"] == step.plan.start * online.problem.dt
    assert all(report.guaranteed) and report.miss_m <= report.run.tolerance_m


def test_a_huge_finite_state_bound_is_no_bound_and_a_near_one_is_kept():
    """``state_lower = -1e9`` ("no bound") stalled PIQP on the initial plan; a side beyond
    every reachable state (``state_bound``) is now open, one within it keeps its row."""
    from rgocp.online import online_from_scenario
    from rgocp.scenario import load

    scenario = load({"online": {"solver": "qp:piqp", "w_max": 1e-4}})
    scenario["chaser"]["state_lower"] = [-1e9, -1e9, -1e9, -1e9, -1e9, -1e9]
    scenario["chaser"]["state_upper"] = [1e9, 1e9, 3.0, 1e9, 1e9, 1e9]
    online = online_from_scenario(scenario)
    assert online.initial_plan is not None, online.initial_result.reason
    limits = online.limits_for(online.problem.N, online.P)
    assert np.all(limits["state_lower"] == -np.inf)
    assert np.isinf(np.delete(limits["state_upper"], 2)).all()
    assert limits["state_upper"][2] == 3.0 - limits["tightening"][2] < online.state_bound[2]


def test_osqp_re_plans_pass_the_exact_re_check():
    """A re-plan of the red team's OSQP run (w_max 1e-4, the chaser's measurement lost: age
    bucket 1; its target set, start and estimate saved from that run): at the registry's
    1e-7 OSQP missed the exact re-check by 2.55e-7 relative and the loop fell back; the
    loop's OSQP settings make it certified."""
    from pathlib import Path

    from rgocp.geometry import TargetSet
    from rgocp.online import online_from_scenario
    from rgocp.scenario import load

    saved = np.load(Path(__file__).parent / "data" / "osqp_replan_issue22.npz")
    bounds = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}
    online = online_from_scenario(load({"online": {**bounds, "solver": "qp:osqp", "delay": 0.9}}))
    target = TargetSet(saved["points"], float(saved["pad"]))
    n, p, j = (int(saved[key]) for key in ("n", "offset_start", "age_bucket"))
    result = online._solve(n, p, saved["x"], target, saved["endpoint"], j)[0]
    assert result.certified, result.reason

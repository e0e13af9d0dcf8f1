"""``rgocp online``: online.json's fields, the [online] scenario table, errors as one line."""

import contextlib
import io
import json

import pytest

import rgocp.scenario as scenarios
from rgocp.cli import main
from rgocp.errors import InvalidInputError

STEP_KEYS = {"t", "radius", "R_delta", "status", "cycle_ms", "guaranteed"}


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_online_writes_every_run_and_step(tmp_path):
    code, out, _ = _run(["online", "paper", "--runs", "2", "--period", "5", "--out", str(tmp_path)])
    assert code == 0, out
    document = json.loads((tmp_path / "online.json").read_text())
    assert document["scenario"]["online"]["period"] == 5.0
    assert len(document["runs"]) == 2
    for run in document["runs"]:
        assert set(run["truth"]) == {"orientation", "omega_body"}
        assert run["miss_m"] <= run["tolerance_m"]
        # t = 5, 10, ... to the cycle that went final (25 at the latest).
        times = [step["t"] for step in run["steps"]]
        assert times == [5.0 * (i + 1) for i in range(len(times))] and 1 <= len(times) <= 5
        assert run["steps"][-1]["mode"] in ("final", "final_prior_set")
        for step in run["steps"]:
            assert STEP_KEYS <= set(step)
            assert step["guaranteed"] is True and step["cycle_ms"] > 0
    summary = document["summary"]
    assert summary["guarantee_lost_steps"] == 0 and summary["within_tolerance"] == 2
    assert "guarantee    lost at 0 steps" in out
    assert summary["tolerance_over_delta_nom"] == 0 and "note" not in out
    pytest.importorskip("matplotlib")
    assert (tmp_path / "online_sets.png").stat().st_size > 0


@pytest.mark.slow
def test_a_miss_bound_over_delta_nom_is_noted(tmp_path):
    """One plan for the whole horizon (period = T_f): nothing shrinks the target's spread or
    the chaser's drift, the certified miss bound exceeds delta_nom, and the output says so
    (the guarantee itself holds: exit 0)."""
    argv = ["online", "paper", "--runs", "1", "--period", "30", "--w-max", "1e-4"]
    code, out, _ = _run([*argv, "--out", str(tmp_path)])
    assert code == 0, out
    summary = json.loads((tmp_path / "online.json").read_text())["summary"]
    assert summary["tolerance_over_delta_nom"] == 1 and summary["tolerance_max_m"] > 0.05
    assert "the certified miss bound exceeds delta_nom (50 mm) in 1/1 runs" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--period", "4"], "`online.period` to divide the horizon"),
        (["--period", "0.5"], "`online.period` to be a multiple of dt"),
        (["--runs", "0"], "`online.runs`"),
        (["--w-max", "-1"], "`online.w_max` to be a finite number >= 0 (m/s^2), got -1.0"),
        (["--chaser-eps-velocity", "nan"], "`online.chaser_eps_velocity`"),
        (["--drop", "0.8", "--late", "0.5"], "`online.drop_fraction` + `online.late_fraction`"),
        (["--delay", "3"], "`online.delay` shorter than `online.period`"),
        (["--chaser-drop", "0.8", "--chaser-late", "0.5"], "`online.chaser_drop_fraction` + "),
        (["--miss-budget", "-0.01"], "`online.miss_budget` to be a finite number >= 0 (m)"),
    ],
)
def test_bad_online_input_is_one_line_and_exit_2(tmp_path, argv, message):
    code, _, err = _run(["online", "paper", "--out", str(tmp_path), *argv])
    assert code == 2
    assert err.count("\n") == 1 and message in err


def test_eps_R_beyond_the_prior_is_an_error(tmp_path):
    path = tmp_path / "wide.toml"
    path.write_text("[online]\neps_R = 0.3\n")
    code, _, err = _run(["online", str(path), "--runs", "1", "--out", str(tmp_path)])
    assert code == 2 and "initial orientation uncertainty" in err


def test_the_online_table_round_trips_through_toml(tmp_path):
    paper = scenarios.load("paper")
    text = scenarios.dump_toml(paper)
    assert "[online]" in text and "eps_R = 0.02" in text
    path = tmp_path / "paper.toml"
    path.write_text(text)
    assert scenarios.load(path) == paper


def test_online_records_the_bounds_the_mode_and_why(tmp_path):
    bounds = ["--w-max", "1e-4", "--chaser-eps-position", "1e-3", "--chaser-eps-velocity", "1e-4"]
    losses = ["--drop", "0.3", "--late", "0.3", "--delay", "0.5", "--seed", "2"]
    losses += ["--chaser-drop", "0.3", "--chaser-late", "0.3"]
    argv = ["online", "paper", "--runs", "1", "--period", "5", "--out", str(tmp_path)]
    code, out, _ = _run([*argv, *bounds, *losses])
    assert code == 0, out
    assert "fallbacks without one 0; runs breaking a limit 0" in out
    document = json.loads((tmp_path / "online.json").read_text())
    assert document["scenario"]["online"]["w_max"] == 1e-4
    (run,) = document["runs"]
    assert run["speed_excess_mps"] <= 0 and run["disturbance"] == "corner"
    for step in run["steps"]:
        assert step["bounds"]["eps_position"] == 1e-3 and step["why"]
        assert step["bounds"]["v_max_used"] < 0.25
        assert step["source"].split(" ")[0] in ("measured", "late", "dropped:")
        kind = step["chaser_source"].split(" ")[0]
        assert kind in ("measured", "late", "lost:")
        assert (step["bounds"]["age_bucket"] == 0) is (kind == "measured")
    chaser = document["summary"]["chaser_sources"]
    assert chaser["lost"] + chaser["late"] > 0 and sum(chaser.values()) == len(run["steps"])
    assert document["scenario"]["online"]["chaser_drop_fraction"] == 0.3


def test_the_stop_rule_is_a_scenario_key_and_an_option(tmp_path):
    path = tmp_path / "yes.toml"
    path.write_text('[online]\ncheaper_final = "yes"\n')
    code, _, err = _run(["online", str(path), "--runs", "1", "--out", str(tmp_path)])
    assert code == 2 and "`online.cheaper_final` to be true or false" in err
    argv = ["online", "paper", "--runs", "1", "--period", "5", "--seed", "3"]
    finals = {}
    for extra in ([], ["--commit-to-end"]):
        out = tmp_path / ("end" if extra else "rule")
        code, text, _ = _run([*argv, "--out", str(out), *extra])
        assert code == 0, text
        document = json.loads((out / "online.json").read_text())
        assert document["scenario"]["online"]["cheaper_final"] is not bool(extra)
        (run,) = document["runs"]
        # The stop (final_t): later steps are final re-plans that spend less (step 3 (e)).
        stop = next(step for step in run["steps"] if step["t"] == run["final_t"])
        finals[bool(extra)] = (stop["t"], stop["why"])
    assert "offset towards the estimate" in finals[False][1]
    assert "offset towards the estimate" not in finals[True][1]
    assert finals[True][0] > finals[False][0]


def test_the_miss_budget_is_a_scenario_key_and_an_option(tmp_path):
    """``--miss-budget`` reaches the loop and online.json: every run's bound within it."""
    argv = ["online", "paper", "--runs", "2", "--period", "5", "--miss-budget", "0.05"]
    code, text, _ = _run([*argv, "--out", str(tmp_path)])
    assert code == 0, text
    document = json.loads((tmp_path / "online.json").read_text())
    assert document["scenario"]["online"]["miss_budget"] == 0.05
    for run in document["runs"]:
        assert run["miss_m"] <= run["tolerance_m"] <= 0.05


CHECKS = {"guaranteed", "witness_norm", "truth_in_set"}


def test_final_again_is_a_scenario_key_and_an_option(tmp_path):
    """``final_again`` reaches the loop from ``[online]`` and ``--final-once``: with it on the
    run re-plans after the stop and online.json records the cycle that kept the plan in force
    (mode ``kept``, why, the bounds of the plan in force: the last final step's); with it off
    no step follows the stop and nothing is kept."""
    argv = ["online", "paper", "--runs", "1", "--period", "5", "--seed", "3"]
    runs, outs, summaries = {}, {}, {}
    for extra in ([], ["--final-once"]):
        out = tmp_path / ("once" if extra else "again")
        code, text, _ = _run([*argv, "--out", str(out), *extra])
        assert code == 0, text
        document = json.loads((out / "online.json").read_text())
        assert document["scenario"]["online"]["final_again"] is not bool(extra)
        (runs[bool(extra)],) = document["runs"]
        outs[bool(extra)], summaries[bool(extra)] = text, document["summary"]
    once, again = runs[True], runs[False]
    assert once["final_t"] == again["final_t"]  # the same decisions up to the stop
    assert once["steps"][-1]["t"] == once["final_t"] and once["kept"] == []
    assert summaries[True]["final_again_replans"] == 0 and summaries[True]["kept"]["cycles"] == 0
    assert "final again  off (online.final_again = false)" in outs[True]
    after = [step for step in again["steps"] if step["t"] > again["final_t"]]
    assert after and all(step["mode"] == "final" for step in after)
    assert summaries[False]["final_again_replans"] == len(after)
    (kept,) = again["kept"]
    last = again["steps"][-1]
    assert kept["mode"] == "kept" and kept["why"].startswith(("kept", "final not certified"))
    assert "kept: " in kept["why"] and kept["t"] > last["t"]
    assert set(kept) == set(last) - CHECKS and set(kept["bounds"]) == set(last["bounds"])
    # The bounds it used: those of the plan in force, made by the last final step.
    assert kept["bounds"]["plan_made_t"] == last["t"] == last["bounds"]["plan_made_t"]
    assert kept["bounds"]["tightening"] == last["bounds"]["tightening"]
    assert summaries[False]["kept"]["cycles"] == 1
    for summary in summaries.values():  # every cycle's mode counted once, the kept ones too
        assert sum(summary["modes"].values()) == summary["steps"]
        assert summary["modes"]["kept"] == summary["kept"]["cycles"]
    assert sum(summaries[False]["kept"]["sources"].values()) == 1
    assert summaries[False]["kept"]["chaser_sources"]["measured"] == 1  # none lost here
    assert "1 cycles kept the plan in force" in outs[False]


def test_online_json_round_trips_the_kept_cycle(tmp_path):
    """The kept cycles written to online.json and read back are the loop's own records (time,
    mode, why, information and bounds), in the steps' fields without their checks; with the
    chaser's bounds, whose tightening and pad the record carries."""
    from rgocp.online import monte_carlo, online_from_scenario
    from rgocp.results import write_result

    bounds = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}
    scenario = scenarios.load({"online": {"period": 5.0, **bounds}})
    body, ball = scenarios.target_body(scenario)
    online = online_from_scenario(scenario)
    reports = monte_carlo(online, body, ball, 3, seed=3)
    path = write_result(tmp_path / "online.json", {"runs": [r.document() for r in reports]})
    written = json.loads(path.read_text())["runs"]
    assert sum(len(r.run.kept) for r in reports) >= 1
    for report, run in zip(reports, written, strict=True):
        assert len(run["kept"]) == len(report.run.kept) <= 1
        for kept, cycle in zip(run["kept"], report.run.kept, strict=True):
            assert set(kept) == set(run["steps"][0]) - CHECKS
            assert (kept["t"], kept["mode"], kept["why"]) == (cycle.t, "kept", cycle.why)
            assert (kept["source"], kept["chaser_source"]) == (cycle.source, cycle.chaser_source)
            assert kept["bounds"] == cycle.bounds and kept["bounds"]["w_max"] == 1e-4
            assert kept["bounds"]["plan_made_t"] == cycle.plan.start * online.problem.dt
            assert min(kept["bounds"]["tightening"]) > 0 and kept["bounds"]["pad_m"] > 0
            # The bounds it used are the plan in force's: those of the step that made it.
            (made,) = [s for s in run["steps"] if s["t"] == kept["bounds"]["plan_made_t"]]
            for key in ("tightening", "pad_m", "v_max_used", "delta_nom_used"):
                assert kept["bounds"][key] == made["bounds"][key]
            assert kept["cycle_cpu_ms"] == cycle.cycle_cpu_ms > 0


@pytest.mark.parametrize(("value", "read"), [('"yes"', "'yes'"), ("1", "1"), ("0", "0")])
def test_a_non_boolean_final_again_is_named(tmp_path, value, read):
    path = tmp_path / "again.toml"
    path.write_text(f"[online]\nfinal_again = {value}\n")
    code, _, err = _run(["online", str(path), "--runs", "1", "--out", str(tmp_path)])
    assert code == 2 and err.count("\n") == 1
    assert f"`online.final_again` to be true or false, got {read}." in err
    with pytest.raises(InvalidInputError, match=r"`online.final_again` to be true or false"):
        scenarios.load({"online": {"final_again": None}})

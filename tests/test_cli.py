"""The ``rgocp`` command: result.json format, scenario round trip, errors and exit statuses.

Most runs go through :func:`rgocp.cli.main` in-process (fast); a few through a real subprocess
(``python -m rgocp.cli``) to check the exit statuses the shell sees.
"""

import contextlib
import io
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from ocp_reference import double_integrator_states

import rgocp.scenario as scenarios
from rgocp.cli import main
from rgocp.ocp.solve import pick_backend

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TOP_KEYS = {
    "certified",
    "certificate",
    "format",
    "status",
    "reason",
    "notes",
    "scenario",
    "times",
    "u_nominal",
    "x_nominal",
    "R_delta",
    "offsets",
    "containment",
    "directions",
    "lambda",
    "target",
    "witnesses",
    "cost",
    "timings_ms",
    "solver",
}
TARGET_KEYS = {"points", "pad", "vertices", "nominal_endpoint", "enclosure", "rows"}
SHAPES = {
    "times": (31,),
    "u_nominal": (30, 3),
    "x_nominal": (31, 6),
    "directions": (256, 3),
}


def run(argv):
    """``main(argv)`` with captured streams: (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def read(folder):
    return json.loads((folder / "result.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demo")
    status, out, err = run(["demo", "--out", str(folder)])
    return status, out, err, read(folder), folder


# -- demo and result.json ------------------------------------------------------------------------


def test_demo_verifies_and_draws_its_figures(demo, tmp_path):
    status, out, _, _, folder = demo
    assert status == 0
    assert "verified     yes" in out
    names = {"target_sets.png", "interception.png", "interception_planes.png"}
    assert names <= {p.name for p in folder.glob("*.png")}
    # `rgocp plot` redraws them from result.json alone.
    status, out, err = run(["plot", str(folder / "result.json"), "--out", str(tmp_path)])
    assert status == 0 and err == ""
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _readme_demo_lines():
    """The lines of the README's shown ``rgocp demo`` output (the block after its intro)."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    after = text[text.index("`rgocp demo` builds") :]
    block = after.split("```", 2)[1]
    return [line for line in block.strip("\n").splitlines() if line.strip()]


def test_readme_shows_what_the_demo_prints(demo):
    """The README's demo output is what `rgocp demo` prints on the Quickstart install: the same
    keys in the same order, the same target, status and method lines (the backend `auto` picks
    there), the same R_delta and cost to their printed digits; only the times differ."""
    status, out, _, _, folder = demo
    assert status == 0
    shown = _readme_demo_lines()
    printed = out.replace(str(folder), "out").strip("\n").splitlines()
    assert [line.split()[0] for line in printed] == [line.split()[0] for line in shown]
    for mine, theirs in zip(printed, shown, strict=True):
        key = mine.split()[0]
        if key == "time":  # machine-dependent: the same fields, other numbers
            pattern = r"time +reach [0-9.]+ ms, ocp [0-9.]+ ms, total [0-9.]+ ms"
            assert re.fullmatch(pattern, mine) and re.fullmatch(pattern, theirs)
        elif key in ("R_delta", "cost"):
            numbers = [float(line.split()[1]) for line in (mine, theirs)]
            assert numbers[0] == pytest.approx(numbers[1], abs=2e-6)
            assert mine.split()[2:] == theirs.split()[2:]
        else:
            assert mine == theirs


def test_no_figures_writes_the_result_without_importing_matplotlib(tmp_path):
    """Nor the solver stacks the default backend (qp:piqp, kept by rgocp) does not use: cvxpy,
    and qpsolvers, whose package import loads every solver interface it knows."""
    code = (
        "import sys; from rgocp.cli import main; "
        f"status = main(['solve', 'paper', '--no-figures', '--out', {str(tmp_path)!r}]); "
        "print(*(name in sys.modules for name in ('matplotlib', 'cvxpy', 'qpsolvers')), status)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "False False False 0"
    assert "\nfigures " not in done.stdout and "status       solved" in done.stdout
    assert read(tmp_path)["status"] == "solved" and not list(tmp_path.glob("*.png"))


def test_verify_command_passes_on_the_demo_result(demo):
    folder = demo[4]
    status, out, err = run(
        ["verify", str(folder / "result.json"), "--samples", "500", "--controls", "100"]
    )
    assert status == 0 and err == ""
    assert out.strip().endswith("verified: yes")


@pytest.mark.parametrize("edit", ["x_nominal", "cost", "R_delta"])
def test_verify_checks_the_documents_own_fields(demo, edit):
    """The loaded result recomputes its trajectory, cost and certificate from the controls, so
    verify compares the document's stored fields with them: an edited trajectory or cost fails
    its field check, and a radius a hair too small fails the certified claim."""
    from rgocp.verify_document import verify_document

    document = demo[3]
    edited = dict(document)
    if edit == "x_nominal":
        x = np.array(document["x_nominal"])
        x[-1, 0] += 1e-4
        edited["x_nominal"] = x.tolist()
    elif edit == "cost":
        edited["cost"] = document["cost"] * (1 + 1e-6)
    else:
        edited["R_delta"] = document["R_delta"] * (1 - 1e-4)
    report = verify_document(edited, samples=100, controls=20)
    failed = [c.name for c in report.checks if not c.ok]
    field = {"x_nominal": "x_nominal", "cost": "cost", "R_delta": "certified"}[edit]
    assert not report.verified and any(f"field `{field}`" in name for name in failed), failed


def test_demo_exits_0_and_writes_the_documented_format(demo, paper_problem):
    status, out, err, doc, _ = demo
    assert status == 0 and err == ""
    assert "solved" in out
    assert set(doc) == TOP_KEYS
    assert set(doc["target"]) == TARGET_KEYS
    assert set(doc["timings_ms"]) == {"reach", "ocp", "total"}
    assert set(doc["solver"]) == {"method", "backend", "iterations"}
    assert doc["format"] == "rgocp.result/2" and doc["status"] == "solved"
    for key, shape in SHAPES.items():
        assert np.shape(doc[key]) == shape, key
    points = np.shape(doc["target"]["points"])
    assert points[1] == 3 and np.shape(doc["witnesses"]) == (points[0], 3)
    assert np.shape(doc["target"]["nominal_endpoint"]) == (3,)
    assert doc["lambda"] is None and doc["containment"] == "facets"
    assert doc["offsets"] == "per_step" and doc["certified"] is True
    for key in ("R_delta", "cost"):
        assert isinstance(doc[key], float) and np.isfinite(doc[key])
    scenario = scenarios.load("paper")
    assert doc["target"]["enclosure"]["kind"] == scenario["target"]["enclosure"]
    assert doc["target"]["enclosure"]["samples"] >= scenario["target"]["samples"]
    assert doc["scenario"] == scenarios.load("paper")
    auto = pick_backend(paper_problem).name  # the fastest installed exact backend
    assert doc["solver"] == {"method": "convex", "backend": auto, "iterations": 1}
    assert np.allclose(doc["times"], np.arange(31.0))
    total = doc["timings_ms"]
    assert total["total"] == pytest.approx(total["reach"] + total["ocp"])


def test_demo_result_is_a_valid_solution(demo):
    # The document alone is enough to check the containment and the limits independently.
    doc = demo[3]
    u, R = np.array(doc["u_nominal"]), doc["R_delta"]
    witnesses, points = np.array(doc["witnesses"]), np.array(doc["target"]["points"])
    assert np.linalg.norm(witnesses, axis=1).max() <= 1.0
    states = double_integrator_states(np.zeros(6), u[None] + R * witnesses[:, None, :], 1.0, 32.0)
    assert np.max(np.abs(states[:, -1, :3] - points)) <= 1e-9
    # The pad: the endpoint map is (T^2 / 2m) I, so a point within `pad` of a witnessed point is
    # reached by an offset at most pad / (R T^2 / 2m) longer.
    reach = R * 30.0**2 / (2 * 32.0)
    assert np.linalg.norm(witnesses, axis=1).max() + doc["target"]["pad"] / reach <= 1.0
    assert np.max(np.abs(u) + R) <= 0.5
    # The velocity's worst case over every offset of the set, one per step: for the double
    # integrator it is the constant offset along the velocity component, attained on the axes.
    axes = np.vstack([np.eye(3), -np.eye(3)])
    extremes = double_integrator_states(np.zeros(6), u[None] + R * axes[:, None, :], 1.0, 32.0)
    assert np.max(np.abs(extremes[:, :, 3:])) <= 0.25
    nominal = double_integrator_states(np.zeros(6), u[None], 1.0, 32.0)[0]
    assert np.max(np.abs(nominal - np.array(doc["x_nominal"]))) <= 1e-9
    assert doc["cost"] == pytest.approx(0.5 * (np.sum(u**2) + 30 * R**2), rel=1e-7)


# -- scenario round trip -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper", "paper_obstacle"])
def test_scenario_prints_toml_that_parses_back(name):
    status, out, err = run(["scenario", name])
    assert status == 0 and err == ""
    parsed = tomllib.loads(out)
    assert parsed == scenarios.load(name)
    assert scenarios.resolve(parsed) == scenarios.load(name)


def test_solving_the_printed_file_gives_the_same_result(demo, tmp_path):
    path = tmp_path / "paper.toml"
    path.write_text(run(["scenario", "paper"])[1], encoding="utf-8")
    status, _, err = run(["solve", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert status == 0 and err == ""
    doc, ref = read(tmp_path / "out"), demo[3]
    assert doc["scenario"] == ref["scenario"]
    assert doc["status"] == ref["status"] == "solved"
    assert doc["cost"] == pytest.approx(ref["cost"], rel=1e-12)
    assert np.allclose(doc["u_nominal"], ref["u_nominal"], rtol=0, atol=1e-12)
    assert np.allclose(doc["target"]["vertices"], ref["target"]["vertices"], rtol=0, atol=1e-12)


@pytest.mark.slow  # over 5 s on 2 cores (an SCP solve of the lifted target)
def test_method_override_is_recorded_and_agrees(tmp_path):
    # Both methods pose the containment the file asks (the paper's sampled form): the costs agree.
    file = tmp_path / "sampled.toml"
    file.write_text('[chaser]\ncontainment = "sampled"\n', encoding="utf-8")
    costs = {}
    for method in ("scp", "convex"):
        status, _, _ = run(
            [
                "solve",
                str(file),
                "--method",
                method,
                "--out",
                str(tmp_path / method),
                "--no-figures",
            ]
        )
        doc = read(tmp_path / method)
        assert status == 0
        assert doc["solver"]["method"] == method and doc["scenario"]["solver"]["method"] == method
        costs[method] = doc["cost"]
    assert costs["scp"] == pytest.approx(costs["convex"], rel=1e-6)


# -- bad input: exit 2, one line on stderr -------------------------------------------------------

BAD_FILES = [
    ("toml_syntax", "[chaser\nmass = 3.0", "Invalid TOML"),
    ("unknown_key", "[chaser]\nmas = 3.0", "did you mean `chaser.mass`"),
    ("unknown_table", "[chasr]\nmass = 3.0", "did you mean `chaser`"),
    ("obstacle_key", "[[chaser.obstacles]]\nnormal = [0.0, 0.0, -1.0]\noffest = 1.0",
     "did you mean `chaser.obstacles[0].offset`"),
    ("mass_string", '[chaser]\nmass = "abc"', "chaser.mass"),
    ("mass_negative", "[chaser]\nmass = -1.0", "chaser.mass"),
    ("rho_half_pi", "[target]\norientation_radius = 1.6", "pi/2"),
    ("rho_spreads", '[target]\nenclosure = "prism"\norientation_radius = 1.2', "convexity radius"),
    ("N_zero", "[chaser]\nN = 0", "chaser.N"),
    ("N_float", "[chaser]\nN = 2.5", "chaser.N"),
    ("N_date", "[chaser]\nN = 1979-05-27", "chaser.N"),
    ("dt_negative", "[chaser]\ndt = -1.0", "chaser.dt"),
    ("u_max_zero", "[chaser]\nu_max = 0.0", "u_max"),
    ("u_max_nan", "[chaser]\nu_max = nan", "u_max"),
    ("u_max_inf", "[chaser]\nu_max = inf", "u_max"),
    ("v_max_string", '[chaser]\nv_max = "fast"', "v_max"),
    ("method_choice", '[solver]\nmethod = "fast"', "solver.method"),
    ("backend_unknown", '[solver]\nbackend = "nosuch"', "`solver.solver` to be one of"),
    ("control_set", '[chaser]\ncontrol_set = "sphere"', "chaser.control_set"),
    ("x0_shape", "[chaser]\nx0 = [0.0, 0.0, 0.0]", "x0"),
    ("x0_string", '[chaser]\nx0 = "abc"', "chaser.x0"),
    ("state_lower_shape", "[chaser]\nstate_lower = [1.0, 2.0]", "chaser.state_lower"),
    ("obstacle_no_offset", "[[chaser.obstacles]]\nnormal = [0.0, 0.0, -1.0]", "`offset`"),
    ("obstacle_zero_normal", "[[chaser.obstacles]]\nnormal = [0.0, 0.0, 0.0]\noffset = 1.0",
     "non-zero"),
    ("obstacle_offset_string", '[[chaser.obstacles]]\nnormal = [0.0, 0.0, -1.0]\noffset = "x"',
     "chaser.obstacles[0].offset"),
    ("obstacles_not_array", "[chaser]\nobstacles = 3", "array of tables"),
    ("name_number", "name = 3", "`name`"),
    ("target_not_table", "target = 3", "`target` to be a table"),
    ("inertia_shape", "[target]\ninertia = [1.0, 2.0]", "inertia"),
    ("inertia_negative", "[target]\ninertia = [-1.0, 2.0, 3.0]", "positive definite"),
    ("grasp_origin", "[target]\ngrasp_point = [0.0, 0.0, 0.0]", "non-zero"),
    ("samples_few", "[target]\nsamples = 3", "samples"),
    ("directions_few", "[chaser]\ndirections = 2", "directions"),
    ("orientation_not_rotation",
     "[target]\norientation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]",
     "orthonormal"),
    ("omega_frame", '[target]\nomega_frame = "inertial"', "target.omega_frame"),
    ("hcw_without_mean_motion", '[chaser]\nmodel = "hcw"', "chaser.mean_motion"),
]  # fmt: skip


def assert_one_error_line(status, out, err, fragment):
    assert status == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rgocp: error: ")
    assert fragment in lines[0]
    assert out == ""


@pytest.mark.parametrize(
    ("text", "fragment"), [c[1:] for c in BAD_FILES], ids=[c[0] for c in BAD_FILES]
)
def test_bad_scenario_file_exits_2_with_one_line(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    status, out, err = run(["solve", str(path), "--out", str(tmp_path / "out")])
    assert_one_error_line(status, out, err, fragment)
    assert not (tmp_path / "out" / "result.json").exists()


BAD_ARGUMENTS = [
    ("missing_file", ["solve", "{tmp}/nope.toml"], "Cannot read scenario"),
    ("unknown_name", ["solve", "nope"], "built-in ones: paper, paper_obstacle"),
    ("unknown_builtin", ["scenario", "nope"], "Unknown built-in scenario 'nope'"),
    ("solver_override", ["solve", "paper", "--solver", "nosuch"], "`solver.solver` to be one of"),
    ("out_under_a_file", ["solve", "paper", "--out", "{tmp}/file/out"], "Cannot write"),
]


@pytest.mark.parametrize(
    ("argv", "fragment"), [c[1:] for c in BAD_ARGUMENTS], ids=[c[0] for c in BAD_ARGUMENTS]
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, argv, fragment):
    (tmp_path / "file").write_text("not a folder", encoding="utf-8")
    argv = [a.format(tmp=tmp_path) for a in argv]
    if argv[0] == "solve" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    assert_one_error_line(*run(argv), fragment)


# Inputs that once escaped as raw Python exceptions (tracebacks) instead of "rgocp: error:".
LEAKS = [
    ("name_as_table", "[name]\na = 1", "`name`"),
    ("state_bound_strings", '[chaser]\nstate_lower = ["a", "b", "c", "d", "e", "f"]',
     "chaser.state_lower"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "fragment"), [c[1:] for c in LEAKS], ids=[c[0] for c in LEAKS])
def test_bad_values_that_leak_python_errors(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    status, out, err = run(["solve", str(path), "--out", str(tmp_path / "out")])
    assert_one_error_line(status, out, err, fragment)


def test_non_utf8_file_exits_2_with_one_line(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"name = 'caf\xe9'\n")
    status, out, err = run(["solve", str(path), "--out", str(tmp_path / "out")])
    assert_one_error_line(status, out, err, "latin1.toml")


def test_unknown_method_flag_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["solve", "paper", "--method", "fast", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "invalid choice: 'fast'" in err.strip().splitlines()[-1]


def test_unknown_method_flag_prints_one_error_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["solve", "paper", "--method", "fast", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert_one_error_line(exit_info.value.code, captured.out, captured.err, "invalid choice")


# -- infeasible: exit 1 with a result ------------------------------------------------------------


def test_infeasible_scenario_exits_1_with_its_status(tmp_path):
    path = tmp_path / "strict.toml"
    path.write_text("[chaser]\nv_max = 0.2\n", encoding="utf-8")
    status, out, err = run(["solve", str(path), "--out", str(tmp_path / "out")])
    assert status == 1 and err == ""
    assert "infeasible" in out
    doc = read(tmp_path / "out")
    assert doc["status"] == "infeasible"
    assert "v_max" in doc["reason"]
    assert doc["scenario"]["chaser"]["v_max"] == 0.2
    assert doc["R_delta"] is None and doc["cost"] is None
    assert np.shape(doc["u_nominal"]) == (30, 3)
    assert all(value is None for row in doc["u_nominal"] for value in row)


# -- the real command ----------------------------------------------------------------------------


def command(*argv, cwd):
    return subprocess.run(
        [sys.executable, "-m", "rgocp.cli", *argv],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


@pytest.mark.slow  # over 5 s on 2 cores
def test_exit_statuses_of_the_real_command(tmp_path):
    done = command("demo", "--out", "demo", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert read(tmp_path / "demo")["status"] == "solved"

    (tmp_path / "bad.toml").write_text("[chaser]\nN = 0\n", encoding="utf-8")
    done = command("solve", "bad.toml", cwd=tmp_path)
    assert done.returncode == 2
    assert_one_error_line(2, done.stdout, done.stderr, "chaser.N")

    (tmp_path / "strict.toml").write_text("[chaser]\nv_max = 0.2\n", encoding="utf-8")
    done = command("solve", "strict.toml", "--out", "strict", cwd=tmp_path)
    assert done.returncode == 1 and done.stderr == ""
    assert read(tmp_path / "strict")["status"] == "infeasible"


def test_a_malformed_result_is_one_error_line(demo, tmp_path):
    document = json.loads((demo[4] / "result.json").read_text(encoding="utf-8"))
    document["witnesses"] = document["witnesses"][:3]
    path = tmp_path / "result.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    status, out, err = run(["verify", str(path)])
    assert status == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rgocp: error:") and "`witnesses`" in lines[0]


def test_the_same_scenario_gives_the_same_result_bit_for_bit(demo, tmp_path):
    status, _, _ = run(["solve", "paper", "--out", str(tmp_path), "--no-figures"])
    assert status == 0
    again, first = read(tmp_path), dict(demo[3])
    for document in (again, first):
        document.pop("timings_ms")
    assert again == first


@pytest.mark.slow
def test_a_switched_form_is_said_and_recorded_once(tmp_path):
    """The nonlinear SCP certifies constant offsets: asked for per-step ones, it says so, and
    result.json's scenario records what was solved, so that verify re-builds that problem."""
    (tmp_path / "drag.toml").write_text(
        '[chaser]\nmodel = "drag"\nv_max = 0.4\ndirections = 32\n', encoding="utf-8"
    )
    done = command("solve", "drag.toml", "--out", "d", "--no-figures", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "note         chaser.offsets = 'constant' (the scenario asks 'per_step')" in done.stdout
    doc = read(tmp_path / "d")
    assert doc["scenario"]["chaser"]["offsets"] == doc["offsets"] == "constant"
    assert doc["scenario"]["chaser"]["containment"] == doc["containment"]
    assert len(doc["notes"]) == 2
    checked = command(
        "verify", "d/result.json", "--samples", "200", "--controls", "50", cwd=tmp_path
    )
    assert checked.returncode == 0, checked.stdout


def test_a_form_the_solver_cannot_take_is_refused_with_the_key(tmp_path):
    done = command("solve", "paper", "--solver", "nlp:ipopt", "--out", "never", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "chaser.containment" in done.stderr
    # the default "auto" is named as asked, not as the facets it is posed as
    assert "got 'auto' (posed as facets)" in done.stderr


def test_a_backend_switched_by_the_method_is_noted():
    """The linear SCP (obstacles) poses cvxpy subproblems: `--solver conic:clarabel` runs as
    cvxpy:clarabel, and the note says so (rt-gate31 found it silent); a name of the backend
    used, or its bare cvxpy alias, gets no note."""
    import copy

    from rgocp.ocp import solve as solve_problem
    from rgocp.results import solved_forms
    from rgocp.scenario import build, load

    scenario = load("paper_obstacle")
    scenario["solver"]["solver"] = "conic:clarabel"
    result = solve_problem(build(scenario)[1], solver="conic:clarabel")
    assert result.certified and result.backend == "cvxpy:clarabel"
    _, notes = solved_forms(scenario, result)
    assert notes == [
        "solver.solver = 'conic:clarabel': scp solved with 'cvxpy:clarabel', the backend its "
        "subproblems take for that solver"
    ]
    for name in ("cvxpy:clarabel", "clarabel", "auto"):
        same = copy.deepcopy(scenario)
        same["solver"]["solver"] = name
        assert solved_forms(same, result)[1] == []

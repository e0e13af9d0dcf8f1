"""Campaign cases: grid parsing, list files, Monte Carlo draws, and bad input caught up front.

Bad input must be one line on stderr with exit status 2 before any case runs: the command-line
tests run a real subprocess and check that no campaign folder was created.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from rgocp.campaign.grid import (
    MONTE_CARLO,
    Axis,
    apply_overrides,
    cases,
    monte_carlo,
    parse_grid,
    read_case_file,
    validate,
)
from rgocp.errors import InvalidInputError
from rgocp.scenario import load


@pytest.fixture(scope="module")
def base():
    return load("paper")


def test_grid_of_the_issue_is_the_cartesian_product(base):
    axes = parse_grid("target.orientation_radius=0.05:0.35:13,chaser.u_max=0.3,0.5,0.8")
    assert axes[0].key == "target.orientation_radius"
    np.testing.assert_allclose(axes[0].values, np.linspace(0.05, 0.35, 13), rtol=0, atol=0)
    assert axes[1] == Axis("chaser.u_max", (0.3, 0.5, 0.8))
    campaign = cases(base, axes)
    assert len(campaign) == 39
    assert [c.index for c in campaign] == list(range(39))
    # The first axis is outermost.
    assert campaign[1].overrides == (
        ("target.orientation_radius", 0.05),
        ("chaser.u_max", 0.5),
    )
    assert campaign[3].overrides[0] == ("target.orientation_radius", axes[0].values[1])
    validate(base, campaign)


def test_integer_ranges_components_and_choices(base):
    axes = parse_grid("chaser.N=10:30:5,target.grasp_point[1]=0.0,0.5,chaser.control_set=box,ball")
    assert axes[0].values == (10, 15, 20, 25, 30)
    assert all(isinstance(v, int) for v in axes[0].values)
    assert axes[2].values == ("box", "ball")
    scenario = apply_overrides(base, [("target.grasp_point[1]", 0.5), ("chaser.u_max", 1)])
    assert scenario["target"]["grasp_point"] == [1.0, 0.5, 0.0]
    assert scenario["chaser"]["u_max"] == 1.0 and isinstance(scenario["chaser"]["u_max"], float)
    assert base["target"]["grasp_point"] == [1.0, 0.0, 0.0]  # the base is not modified
    validate(base, cases(base, axes))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("target.orientaton_radius=0.1,0.2", "did you mean `target.orientation_radius`"),
        ("u_max=0.3", "did you mean `chaser.u_max`"),
        ("chaser.u_max=0.5:0.3:3", "Empty range"),
        ("chaser.u_max=0.3:0.5:0", "Empty range"),
        ("chaser.u_max=0.3:0.3:1,chaser.u_max=0.2", "twice"),
        ("chaser.u_max=0.1:0.3:3,0.5", "either one range"),
        ("chaser.u_max=0.1:0.3:2.5", "integer count"),
        ("chaser.u_max=-1,0.5", "`chaser.u_max=-1`"),
        ("target.orientation_radius=0.1,2.0", "`target.orientation_radius=2.0`"),
        ("chaser.N=10.5", "integer"),
        ("target.grasp_point=1", "shape (3,)"),
        ("target.grasp_point[3]=1", "index below 3"),
        ("chaser.control_set=boxx", "one of box, ball"),
        ("0.3,chaser.u_max=0.5", "start with `key=`"),
    ],
)
def test_bad_grids_are_named_before_any_case(base, spec, message):
    with pytest.raises(InvalidInputError, match=None) as info:
        validate(base, cases(base, parse_grid(spec)))
    assert message in str(info.value)


def test_monte_carlo_is_deterministic_and_follows_its_laws(base):
    first, again, other = (monte_carlo(base, 200, s) for s in (7, 7, 8))
    assert first == again
    assert first != other
    lo, hi = MONTE_CARLO["target.orientation_radius"]
    radius = np.array([dict(d)["target.orientation_radius"] for d in first])
    assert radius.min() >= lo and radius.max() <= hi
    assert radius.max() - radius.min() > 0.8 * (hi - lo)  # spread over the interval
    for key in ("target.omega", "target.grasp_point"):
        vectors = np.array([dict(d)[key] for d in first])
        np.testing.assert_allclose(
            np.linalg.norm(vectors, axis=1), np.linalg.norm(base["target"][key.split(".")[1]])
        )
        assert np.abs(vectors.mean(axis=0)).max() < 0.25 * np.linalg.norm(vectors[0])
    campaign = cases(base, parse_grid("chaser.u_max=0.4,0.6"), samples=3, seed=1)
    assert len(campaign) == 6
    assert campaign[0].overrides[1:] == campaign[3].overrides[1:]  # the same draws per grid case
    assert "target.omega[2]" in campaign[0].parameters()
    validate(base, campaign, sampled=True)
    with pytest.raises(InvalidInputError, match="either swept or drawn"):
        cases(base, parse_grid("target.orientation_radius=0.1"), samples=2)


def test_case_lists_csv_and_json(base, tmp_path):
    listed = tmp_path / "cases.csv"
    listed.write_text("chaser.u_max,target.orientation_radius\n0.4,0.1\n0.6,0.2\n")
    rows = read_case_file(listed)
    assert rows == [
        {"chaser.u_max": 0.4, "target.orientation_radius": 0.1},
        {"chaser.u_max": 0.6, "target.orientation_radius": 0.2},
    ]
    as_json = tmp_path / "cases.json"
    as_json.write_text(
        json.dumps([{"target.grasp_point": [0, 1, 0]}, {"target.grasp_point": [1, 0, 0]}])
    )
    campaign = cases(base, listed=read_case_file(as_json))
    assert campaign[0].parameters() == {
        "target.grasp_point[0]": 0,
        "target.grasp_point[1]": 1,
        "target.grasp_point[2]": 0,
    }
    validate(base, campaign)
    ragged = tmp_path / "ragged.json"
    ragged.write_text(json.dumps([{"chaser.u_max": 0.4}, {"chaser.v_max": 0.3}]))
    with pytest.raises(InvalidInputError, match="set the keys"):
        read_case_file(ragged)
    with pytest.raises(InvalidInputError, match="Cannot read"):
        read_case_file(tmp_path / "missing.csv")


UNREACHABLE = ["--grid", "chaser.u_max=0.5", "--connect-timeout", "1", "--scheduler"]
UNREACHABLE.append("tcp://127.0.0.1:9")


def _rgocp(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "rgocp.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "chaser.umax=0.3,0.5"], "did you mean `chaser.u_max`?"),
        (["--grid", "chaser.u_max=0.8:0.3:4"], "Empty range"),
        (["--grid", "chaser.v_max=0,0.25"], "`chaser.v_max=0`"),
        (["--grid", "chaser.u_max=0.5", "--scheduler", "udp://x"], "tcp://HOST:PORT"),
        # Nothing listens on port 9 of the loopback: connection refused, reported in one line.
        (UNREACHABLE, "Cannot reach"),
    ],
)
def test_command_line_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    if "tcp://127.0.0.1:9" in args:
        pytest.importorskip("dask.distributed", reason="Dask is an optional extra")
    done = _rgocp("sweep", "paper", *args, "--out", "c", cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rgocp: error:"), done.stderr
    assert message in lines[0]
    assert not (tmp_path / "c").exists()  # before any case ran

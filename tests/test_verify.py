"""The independent verifier accepts a correct solve and catches each kind of wrong one."""

import dataclasses

import pytest

from rgocp.geometry import TargetSet
from rgocp.ocp import solve
from rgocp.scenario import build, load, target_body
from rgocp.verify import verify

QUICK = {"samples": 1500, "controls": 200, "lp_samples": 30, "points": 20}


@pytest.fixture(scope="module")
def paper():
    scenario = load("paper")
    tube, problem = build(scenario)
    body, ball = target_body(scenario)
    return tube, body, ball, problem, solve(problem)


def failed(report):
    return {c.name for c in report.checks if not c.ok}


def test_a_correct_solve_is_verified(paper):
    report = verify(*paper, **QUICK)
    assert report.verified, report.format()
    names = {c.name for c in report.checks}
    assert "target realisations inside the target set" in names
    assert "largest velocity of the simulated controls (m/s)" in names


def test_same_input_same_report(paper):
    assert verify(*paper, **QUICK) == verify(*paper, **QUICK)


def test_a_shrunken_control_set_misses_the_vertices(paper):
    tube, body, ball, problem, result = paper
    smaller = dataclasses.replace(result, R_delta=0.5 * result.R_delta)
    assert "witness endpoint error (m)" in failed(
        verify(tube, body, ball, problem, smaller, **QUICK)
    )


def test_a_larger_control_set_breaks_the_limits(paper):
    tube, body, ball, problem, result = paper
    larger = dataclasses.replace(result, R_delta=1.2 * result.R_delta)
    wrong = failed(verify(tube, body, ball, problem, larger, **QUICK))
    assert {
        "largest control over the set (N)",
        "largest velocity of the simulated controls (m/s)",
    } <= wrong


def test_a_target_set_too_small_is_caught(paper):
    tube, body, ball, problem, result = paper
    # The prism shrunk to 40 % about its centre (it is loose: rotations about the grasp axis do
    # not move the grasp point, so only a gross shrink leaves realisations outside).
    points = problem.target.vertices
    centre = points.mean(axis=0)
    small = dataclasses.replace(problem, target=TargetSet(centre + 0.4 * (points - centre)))
    assert "target realisations inside the target set" in failed(
        verify(tube, body, ball, small, result, **QUICK)
    )


def test_obstacle_clearance_is_checked_between_samples():
    scenario = load("paper_obstacle")
    tube, problem = build(scenario)
    body, ball = target_body(scenario)
    result = solve(problem)
    report = verify(tube, body, ball, problem, result, **QUICK)
    assert report.verified, report.format()
    # Raise the floor by 20 cm under the same plan: the verifier must see the violation.
    moved = dataclasses.replace(
        problem,
        obstacles=(
            dataclasses.replace(problem.obstacles[0], offset=problem.obstacles[0].offset + 0.2),
        ),
    )
    assert any(
        "obstacle" in name for name in failed(verify(tube, body, ball, moved, result, **QUICK))
    )


def test_the_pad_is_reported_against_the_bare_hull_miss(paper):
    tube, body, ball, problem, result = paper
    check = next(c for c in verify(*paper, **QUICK).checks if c.name.startswith("bare sample hull"))
    assert check.ok and 0 < check.value <= check.limit == problem.target.pad
    # A pad below the measured miss fails the check (the same vertices, a tenth of the pad).
    thin = TargetSet(problem.target.vertices, 0.1 * check.value)
    report = verify(tube, body, ball, dataclasses.replace(problem, target=thin), result, **QUICK)
    assert "bare sample hull's miss within the certified pad (m)" in failed(report)

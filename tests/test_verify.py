"""The independent verifier accepts a correct solve and catches each kind of wrong one."""

import dataclasses

import numpy as np
import pytest

from rgocp.geometry import TargetSet
from rgocp.ocp import solve
from rgocp.scenario import build, load, target_body
from rgocp.verify import largest_offset_on_balls, verify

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


def test_the_padded_targets_largest_offset_is_bounded_from_above_and_tight():
    """largest_offset_on_balls against its closed forms and dense sampling of the spheres
    (a lower estimate): never below a sampled point, and within 1e-3 of it (the spacing of
    1e5 points on a sphere), where the triangle bound |c| + sigma_max r is percents off."""
    rng = np.random.default_rng(3)
    Q = np.diag([3.0, 1.0, 0.5])
    along = np.array([[2.0, 0.0, 0.0]])  # c along the top direction: |c| + sigma_max r
    assert abs(largest_offset_on_balls(along, Q, 0.1) - 2.3) <= 1e-12
    across = np.array([[0.0, 0.2, 0.0]])  # the hard case b_max = 0: sqrt(|c|^2 + ...)
    assert abs(largest_offset_on_balls(across, Q, 1.0) - np.sqrt(9.0 + 0.04 / (1 - 1 / 9))) <= 1e-9
    for _ in range(20):
        Q, c = rng.normal(size=(3, 3)), rng.normal(size=(5, 3))
        radius = float(rng.choice([1e-3, 0.1, 1.0]))
        y = rng.normal(size=(100_000, 3))
        y *= radius / np.linalg.norm(y, axis=1, keepdims=True)
        sampled = float(np.linalg.norm(c[:, None] + (y @ Q.T)[None], axis=2).max())
        bound = largest_offset_on_balls(c, Q, radius)
        assert sampled * (1 - 1e-12) <= bound <= sampled * (1 + 1e-3)


# HCW, the red team's escape (mean_motion 0.05, N = 10, dt = 3 s, per-step offsets), with a
# position bound and an obstacle: a family of every limit, each checked by expm responses.
HCW_QUICK = {"samples": 200, "controls": 50, "lp_samples": 10, "points": 20}
EDIT = 1e-7  # each edit sets a limit this far inside the answer's true worst case


@pytest.fixture(scope="module")
def hcw():
    import numpy as np

    scenario = load("paper")
    chaser = scenario["chaser"]
    chaser.update(model="hcw", mean_motion=0.05, N=10, dt=3.0, v_max=0.3)
    chaser["state_upper"] = [np.inf, 1.5, np.inf, np.inf, np.inf, np.inf]
    chaser["state_lower"] = [-np.inf] * 6
    chaser["obstacles"] = [{"normal": [0.0, 0.0, 1.0], "offset": -5.0}]
    tube, problem = build(scenario)
    body, ball = target_body(scenario)
    result = solve(problem)
    assert result.certified, result.reason
    return scenario, tube, body, ball, problem, result


def _worst(problem, result):
    """The answer's worst cases over the control set by the independent oracle of
    tests/test_between_samples.py (its own expm, 60 times per interval, attained by controls of
    the set): velocity, the bounded position y, the obstacle's z; and the exact control and
    nominal endpoint gap."""
    import numpy as np
    from test_between_samples import _flow, _hcw, worst_state

    A, B = _hcw(0.05)
    u, R = result.u_nominal, result.R_delta
    args = (A, B, problem.x0, u, R, problem.dt, problem.offsets)
    velocity, (_, tau, _) = worst_state(*args)
    assert 0.0 < tau < problem.dt  # the worst velocity lies between samples
    y = worst_state(*args, components=(1,), absolute=False)[0]
    z = worst_state(*args, components=(2,), absolute=False)[0]
    Ad, Bd = _flow(A, B, problem.dt)
    x = problem.x0
    for uk in u:
        x = Ad @ x + Bd @ uk
    gap = float(np.abs(x[:3] - problem.nominal_endpoint).max())
    return {"v": velocity, "y": y, "z": z, "u": float(np.abs(u).max() + R), "gap": gap}


def test_verify_rejects_every_limit_family_edited_just_inside_the_worst_case(hcw):
    """verify's exact (expm) worst cases answer to rounding only (verify.rounding_tolerance):
    each limit moved 1e-7 inside the answer's true worst case is refused by verify's own check,
    not only by the library's re-check (its simulations used to allow 1e-6)."""
    _, tube, body, ball, problem, result = hcw
    truth = _worst(problem, result)
    checks = {
        "control": "largest control over the set (N)",
        "velocity": "worst velocity over the whole set (m/s)",
        "state": "worst state upper bound excess over the whole set (m or m/s)",
        "obstacle": "worst obstacle 0 clearance over the whole set (m)",
        "endpoint": "nominal endpoint gap (m)",
    }
    report = verify(tube, body, ball, problem, result, **HCW_QUICK)
    assert report.verified, report.format()
    assert set(checks.values()) <= {c.name for c in report.checks}
    upper = problem.state_upper.copy()
    upper[1] = truth["y"] - EDIT
    obstacle = dataclasses.replace(problem.obstacles[0], offset=-(truth["z"] - EDIT))
    edited = dataclasses.replace(
        problem,
        u_max=truth["u"] - EDIT,
        v_max=truth["v"] - EDIT,
        state_upper=upper,
        obstacles=(obstacle,),
        delta_nom=truth["gap"] - EDIT,
    )
    wrong = failed(verify(tube, body, ball, edited, result, **HCW_QUICK))
    for family, name in checks.items():
        assert name in wrong, family


def test_verify_checks_the_certificate_the_backend_and_the_notes(hcw):
    """A result.json with its backend, recheck slack, margin, notes, witnesses, enclosure and
    v_max edited: each claim refused by its own check; a note verify cannot read is listed
    unchecked."""
    import copy

    from rgocp.results import result_document
    from rgocp.verify_document import verify_document

    scenario, tube, _, _, problem, result = hcw
    document = result_document(scenario, tube, problem, result, 0.0)
    assert verify_document(document, **HCW_QUICK).verified
    edited = copy.deepcopy(document)
    edited["solver"]["backend"] = "qp:nonexistent"
    edited["certificate"]["recheck_slack"] = -0.5
    edited["certificate"]["margin"] = 1e-3
    edited["notes"] = [
        "chaser.offsets = 'constant' (the scenario asks 'per_step'): a form it did not solve",
        "a word verify cannot read",
    ]
    edited["scenario"]["chaser"]["v_max"] = _worst(problem, result)["v"] - EDIT
    edited["witnesses"][0][0] += 1e-6
    edited["target"]["enclosure"]["pad_m"] *= 0.5
    edited["target"]["rows"] = {"kind": "per_direction", "largest_pad_m": 0.0}  # none here
    edited["format"] = "rgocp.result/999"  # read_result refuses it; the library call checks it
    report = verify_document(edited, **HCW_QUICK)
    assert not report.verified
    assert {
        "field `solver.backend` is a backend of the registry",
        "field `certificate.recheck_slack` matches the gate's re-check",
        "field `certificate.recheck_slack` is no lower than verify's own worst slack",
        "field `certificate.margin` is the margin rgocp poses",
        "field `offsets` is the scenario's, and its notes agree",
        "worst velocity over the whole set (m/s)",
        "field `witnesses` matches the re-derived one",
        "field `target.enclosure` matches the rebuilt tube's certificate",
        "field `target.rows` matches the rebuilt target set's",
        "field `format` is 'rgocp.result/2'",
    } <= failed(report)
    skipped = [c for c in report.checks if not c.checked]
    assert any(c.detail == "a word verify cannot read" for c in skipped)
    assert all(not c.ok for c in skipped) and "unchecked" in report.format()

"""The linear SCP with obstacles solves and certifies the containment the scenario asks.

``rgocp solve paper_obstacle`` (the lifted target, 256 directions, the facet form, a floor that
the RTC rows make active) takes the SCP; its result.json is checked by ``rgocp verify``
(solve_ivp simulation), its facet containment by scipy's ConvexHull of closed-form
double-integrator endpoints, and the gate is shown the same controls with ``R_delta`` a hair
above the largest that the limits allow, computed here in closed form.
"""

import io
import json
from contextlib import redirect_stdout
from types import SimpleNamespace

import numpy as np
import pytest
from ocp_reference import double_integrator_states, hull_margin, offset_gain_velocity
from test_gate import _rtc_support

import rgocp.scenario as scenarios
from rgocp.cli import main
from rgocp.ocp import solve
from rgocp.ocp.assemble import Certifier, RawAnswer, assemble
from rgocp.status import Status

# The paper scenario's chaser, restated so that the checks do not read it back from the problem.
MASS, DT, N, U_MAX, V_MAX = 32.0, 1.0, 30, 0.5, 0.25
X0 = np.zeros(6)
FLOOR = (np.array([0.0, 0.0, -1.0]), -1.2)
#: How far past the largest allowed radius the refused answer lies, N: far above the rounding
#: of the closed forms (1e-15), far below the solver rows' margin (1e-6 relative).
HAIR = 1e-8


def _run(argv):
    out = io.StringIO()
    with redirect_stdout(out):
        status = main(argv)
    return status, out.getvalue()


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paper_obstacle")
    status, out = _run(["solve", "paper_obstacle", "--no-figures", "--out", str(folder)])
    assert status == 0, out
    doc = json.loads((folder / "result.json").read_text(encoding="utf-8"))
    problem = scenarios.build(scenarios.load("paper_obstacle"))[1]
    assert np.array_equal(problem.target.vertices, np.array(doc["target"]["points"]))
    return folder, out, doc, problem


def test_the_scp_solves_and_certifies_the_facets_it_was_asked(solved):
    _, out, doc, _ = solved
    assert doc["solver"]["method"] == "scp" and doc["status"] == "solved"
    assert doc["containment"] == "facets" and doc["certified"]
    assert "note" not in out  # no switched containment form to report


@pytest.mark.slow  # over 5 s on 2 cores (the simulation of 1500 target realisations)
def test_rgocp_verify_accepts_the_written_result(solved):
    folder = solved[0]
    status, report = _run(
        ["verify", str(folder / "result.json"), "--samples", "1500", "--controls", "200"]
    )
    assert status == 0, report


def test_the_facet_containment_holds_on_simulated_endpoints(solved):
    """Every hull vertex's pad ball lies in the hull of the endpoints of ``u* + R s_j``."""
    doc = solved[2]
    u, R = np.array(doc["u_nominal"]), doc["R_delta"]
    points, pad = np.array(doc["target"]["points"]), doc["target"]["pad"]
    directions = np.array(doc["directions"])  # (256, 3), offsets held over the horizon

    def deepest_miss(radius):
        controls = u[None] + radius * directions[:, None, :]
        ends = double_integrator_states(X0, controls, DT, MASS)[:, -1, :3]
        return float(np.max(hull_margin(ends, points)) + pad)

    assert deepest_miss(R) <= 0.0
    # The containment is active at the optimum: a radius 1e-4 smaller misses.
    assert deepest_miss((1.0 - 1e-4) * R) > 0.0


def _room(u, R, problem):
    """The largest ``R`` whose control, velocity and floor rows hold for ``u``, and its family."""
    velocity = double_integrator_states(X0, u[None], DT, MASS)[0, :, 3:]
    gain = offset_gain_velocity(N, DT, MASS)[1:, None]  # per-step offsets, box controls
    rooms = {
        "u_max": U_MAX - np.abs(u).max(),
        "v_max": float(np.min((V_MAX - np.abs(velocity[1:])) / gain)),
    }
    normal, offset = FLOOR

    def floor(radius):
        answer = SimpleNamespace(u_nominal=u, R_delta=radius)
        return _rtc_support(problem, answer, normal)[0] + offset

    low, high = R, R + 1e-3  # the floor's support rises with the radius
    assert floor(low) <= 0.0 < floor(high)
    for _ in range(60):  # 1e-3 N / 2^60: far below the hair
        middle = 0.5 * (low + high)
        low, high = (middle, high) if floor(middle) <= 0.0 else (low, middle)
    rooms["obstacle"] = low
    family = min(rooms, key=rooms.get)
    return rooms[family], family


def test_a_radius_a_hair_too_large_is_refused(solved):
    _, _, doc, problem = solved
    u, R = np.array(doc["u_nominal"]), doc["R_delta"]
    largest, family = _room(u, R, problem)
    assert largest >= R
    for radius, expected in ((largest - HAIR, True), (largest + HAIR, False)):
        raw = RawAnswer(Status.OPTIMAL, "optimal", u, radius, backend="test")
        verdict = assemble(raw, Certifier(problem))
        assert verdict.certified is expected, verdict.reason
    names = {"u_max": "u_max", "v_max": "v_max", "obstacle": "obstacle 0: RTC beyond it"}
    assert names[family] in verdict.reason


def test_the_exact_form_is_solved_and_certified_too(solved):
    """The cone rows fit the SCP's program: each hull vertex's pad ball lies in the ellipsoid
    ``x_N + R G B`` of the endpoints, ``G`` from closed-form motion under unit offsets."""
    problem = solved[3].replace(containment="exact")
    result = solve(problem)
    assert result.method == "scp" and result.containment == "exact", result.reason
    assert result.certified, result.reason
    u, R = result.u_nominal, result.R_delta
    ends = double_integrator_states(X0, np.vstack([u[None], u + np.eye(3)[:, None]]), DT, MASS)
    G = (ends[1:, -1, :3] - ends[0, -1, :3]).T  # (3, 3): endpoint per unit offset held
    inverse = np.linalg.inv(G)

    def deepest_miss(radius):
        offsets = (problem.target.vertices - ends[0, -1, :3]) @ inverse.T
        norms = np.linalg.norm(offsets, axis=1) + problem.target.pad * np.linalg.norm(inverse, 2)
        return float(norms.max() - radius)

    assert deepest_miss(R) <= 0.0
    assert deepest_miss((1.0 - 1e-4) * R) > 0.0  # active: a radius 1e-4 smaller misses

"""The earliest guaranteed interception time against dense independent scans.

The dense scans solve every horizon of the grid with ``scenario.build`` and ``rgocp.ocp.solve``
directly (no campaign code): the search must return the first feasible horizon of the scan, the
reason of the horizon just below, and a solution that the independent verifier accepts. On the
paper's scenario both its own 1 s grid and a 0.5 s grid are scanned (about 15 s of solves).
"""

import json

import pytest

from rgocp.campaign.earliest import find_earliest
from rgocp.cli import main
from rgocp.errors import InvalidInputError
from rgocp.ocp import solve
from rgocp.scenario import build, load


def _dense_scan(scenario, last):
    """Status and reason of every horizon N = 1..last, solved independently."""
    return _solve_at(scenario, range(1, last + 1))


def _solve_at(scenario, horizons):
    found = {}
    for N in horizons:
        s = load(scenario)
        s["chaser"]["N"] = N
        try:
            _, problem = build(s)
        except InvalidInputError as exc:
            found[N] = ("invalid_input", str(exc))
            continue
        name = s["solver"]["solver"]
        result = solve(problem, s["solver"]["method"], None if name == "auto" else name)
        found[N] = (result.status, result.reason)
    return found


def _first_feasible(scan):
    return min(N for N, (status, _) in scan.items() if status == "solved")


@pytest.mark.slow
def test_paper_earliest_time_is_the_dense_scans_and_is_certified(tmp_path, capsys):
    code = main(["earliest", "paper", "--t-max", "34", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out  # found, certified and passing the quick verification
    assert "verified     yes" in out
    search = json.loads((tmp_path / "earliest.json").read_text())
    document = json.loads((tmp_path / "result.json").read_text())
    N = search["N"]
    scan = _dense_scan(load("paper"), N + 2)
    assert N == _first_feasible(scan)
    assert search["T_f"] == N * 1.0 and search["monotone"] is True
    assert search["reason_below"] == scan[N - 1][1]
    assert "rises by" in search["reason_below"]  # it names the limit that blocks
    # result.json is the solution at that horizon, and it carries the certificate.
    assert document["status"] == "solved" and document["certified"] is True
    assert document["scenario"]["chaser"]["N"] == N and len(document["u_nominal"]) == N
    # The search solved far fewer horizons than the scan.
    assert len(search["evaluations"]) < N


@pytest.mark.slow
def test_paper_on_a_half_second_grid_matches_a_scan_every_half_second():
    scenario = load("paper")
    scenario["chaser"]["dt"] = 0.5
    found = find_earliest(scenario, t_max=32.0)
    assert found.found and found.N_max == 64
    scan = _dense_scan(scenario, found.N + 1)
    assert found.N == _first_feasible(scan)
    assert found.T_f == 0.5 * found.N
    assert found.reason_below == scan[found.N - 1][1]
    assert (found.result.status, found.result.reason) == scan[found.N]
    assert found.result.certified


def test_non_monotone_feasibility_is_detected_and_reported():
    # A fast tumble: feasible from some horizon on, until the certified target set's pad grows
    # past the grasp radius and no guarantee can be built any more (status invalid_input).
    scenario = load("paper")
    scenario["target"]["omega"] = [0.0, 0.35, 0.0]
    # Gronwall's orientation term: the search's logic is under test, not the pad (the
    # body-rate grid costs seconds per horizon of this tumble).
    scenario["target"]["orientation_term"] = "gronwall"
    found = find_earliest(scenario, t_max=50.0, stride=5)
    # Every horizon the search solved, solved again independently.
    horizons = [e.N for e in found.evaluations]
    independent = _solve_at(scenario, horizons)
    assert {e.N: (e.status, e.reason) for e in found.evaluations} == independent
    ordered = [independent[N][0] == "solved" for N in sorted(independent)]
    first = ordered.index(True)
    assert found.monotone == all(ordered[first:])
    assert found.found and not found.monotone  # this scenario is not monotone
    assert independent[found.N][0] == "solved" and independent[found.N - 1][0] != "solved"
    assert found.reason_below == independent[found.N - 1][1]
    assert all(independent[N][0] != "solved" for N in range(5, found.N, 5))
    assert independent[50][0] == "invalid_input"


def test_bad_search_window():
    with pytest.raises(InvalidInputError, match="at least one step"):
        find_earliest(load("paper"), t_max=0.5)
    with pytest.raises(InvalidInputError, match="stride"):
        find_earliest(load("paper"), stride=0)

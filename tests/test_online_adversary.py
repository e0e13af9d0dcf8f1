"""The harness's reach adversaries (:mod:`rgocp.online.adversary`).

The exact maximiser is checked against a brute-force search over piecewise-constant
disturbances (every pair of directions of a fine sphere grid on two pieces, values from this
test's own quadrature of the flow) and its value against ``solve_ivp``; the search also catches
a deliberately wrong maximiser (the pointwise worst direction at each piece's start). On the
paper's loop the aimed adversary must find a pad halved on purpose where the old bang-bang
adversary does not, and must leave the sound loop's guarantee intact.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

import rgocp.online.uncertainty as uncertainty_module
from rgocp.dynamics.linear import HCW
from rgocp.errors import InvalidInputError
from rgocp.online import monte_carlo, online_from_scenario
from rgocp.online.adversary import ReachAdversary, largest_witness, worst_disturbance
from rgocp.online.simulate import DisturbedPlant
from rgocp.online.uncertainty import ChaserUncertainty
from rgocp.scenario import load, target_body

BOUNDS = {"w_max": 1e-4, "chaser_eps_position": 1e-3, "chaser_eps_velocity": 1e-4}


def _sphere(count: int) -> np.ndarray:
    """A Fibonacci grid of ``count`` unit vectors, shape (count, 3)."""
    i = np.arange(count) + 0.5
    z = 1 - 2 * i / count
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _gain(A, E, c, t_star, a, b):
    """``int_a^b E^T expm(A (t* - s))^T c ds`` by adaptive quadrature (this test's own)."""
    return quad_vec(lambda s: E.T @ expm(A * (t_star - s)).T @ c, a, b, epsabs=1e-13)[0]


@pytest.fixture(scope="module")
def hcw_case():
    """HCW at a mean motion fast enough that the worst direction turns within a piece."""
    A = HCW(0.2).A
    E = np.vstack([np.zeros((3, 3)), np.eye(3)])
    c = np.array([0.3, -1.0, 0.4, 2.0, 0.5, -1.5])
    h, t_star = 4.0, 6.5  # two pieces; t* inside the second (a between-sample time)
    starts = np.array([0.0, h])
    gains = [_gain(A, E, c, t_star, a, min(a + h, t_star)) for a in starts]
    return A, E, c, h, t_star, starts, gains


def test_the_worst_disturbance_beats_a_brute_force_search_and_its_value_is_attained(hcw_case):
    A, E, c, h, t_star, starts, gains = hcw_case
    w_max = 1e-3
    w, value = worst_disturbance(A, E, c, t_star, starts, h, w_max)
    assert np.allclose(np.linalg.norm(w, axis=1), w_max)
    # Its value, by solve_ivp from rest under the two pieces' disturbances.
    x = np.zeros(6)
    for i, a in enumerate(starts):
        end = min(a + h, t_star)
        x = solve_ivp(lambda _t, y, wi=w[i]: A @ y + E @ wi, (a, end), x, rtol=1e-12, atol=1e-15).y[
            :, -1
        ]
    assert c @ x == pytest.approx(value, rel=1e-8)
    # Brute force: every pair of 4000 directions, each piece's value by quadrature.
    grid = w_max * _sphere(4000)
    first, second = grid @ gains[0], grid @ gains[1]
    brute = float((first[:, None] + second[None, :]).max())
    assert brute <= value * (1 + 1e-9)
    assert brute >= value * (1 - 2e-3)  # the grid's spacing, about 0.06 rad
    # Below the model's worst case over measurable disturbances (uncertainty step 2).
    pointwise = quad_vec(
        lambda s: np.linalg.norm(E.T @ expm(A * (t_star - s)).T @ c), 0.0, t_star, epsabs=1e-13
    )[0]
    assert value <= w_max * pointwise * (1 + 1e-9)


def test_the_brute_force_search_catches_a_pointwise_maximiser(hcw_case):
    """The worst direction at each piece's start, held over the piece: the search beats it."""
    A, E, c, _, t_star, starts, gains = hcw_case
    w_max = 1e-3
    naive = 0.0
    for a, g in zip(starts, gains, strict=True):
        direction = E.T @ expm(A * (t_star - a)).T @ c
        naive += w_max * float(g @ direction) / np.linalg.norm(direction)
    grid = w_max * _sphere(4000)
    brute = float((grid @ gains[0]).max() + (grid @ gains[1]).max())
    assert brute > naive * (1 + 1e-2)


def test_the_largest_witness_and_its_maximiser():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(3, 3)) @ np.diag([3.0, 1.0, 0.2])
    a = rng.normal(size=3)
    value, d = largest_witness(a, M, 0.4)
    assert np.linalg.norm(d) == pytest.approx(0.4)
    assert np.linalg.norm(a + M @ d) == pytest.approx(value, rel=1e-12)
    sampled = np.linalg.norm(a + 0.4 * _sphere(20000) @ M.T, axis=1).max()
    assert sampled <= value * (1 + 1e-12) and sampled >= value * (1 - 1e-3)


@pytest.fixture(scope="module")
def paper():
    scenario = load({"online": dict(BOUNDS)})
    body, ball = target_body(scenario)
    return scenario, online_from_scenario(scenario), body, ball


def test_the_aimed_adversaries_keep_the_sound_loops_guarantee(paper):
    _, online, body, ball = paper
    modes = ("aim_miss", "aim_limits", "aim_bias")
    reports = monte_carlo(online, body, ball, 3, seed=0, disturbances=modes)
    assert tuple(r.disturbance for r in reports) == modes
    assert {r.noise for r in reports} == {"aimed"}
    assert reports[1].aims.keys() == {"v_max"} and "promise" in reports[0].aims
    for r in reports:
        assert r.run.model_violation is None and all(r.guaranteed) and all(r.in_set)
        assert not r.limits_broken and r.miss_m <= r.run.tolerance_m
        assert r.fallbacks_without_violation == 0
    # The promise aimed at comes closer to its bound than the velocity-limit aim's.
    assert max(reports[0].witness_norms) > max(reports[1].witness_norms)


def test_the_aimed_adversary_finds_a_halved_pad_the_old_one_misses(monkeypatch):
    pad = uncertainty_module.ChaserBounds.pad
    monkeypatch.setattr(
        uncertainty_module.ChaserBounds, "pad", lambda self, *a, **k: 0.5 * pad(self, *a, **k)
    )
    scenario = load({"online": dict(BOUNDS)})
    body, ball = target_body(scenario)
    online = online_from_scenario(scenario)
    old, aimed = (
        monte_carlo(online, body, ball, 1, seed=0, disturbances=(mode,))[0]
        for mode in ("adversarial", "aim_miss")
    )
    assert old.run.model_violation is None and aimed.run.model_violation is None
    assert all(old.guaranteed)  # the bang-bang on the velocity does not see it
    assert sum(not ok for ok in aimed.guaranteed) >= 5
    assert max(aimed.witness_norms) > 1.02


def test_the_aimed_adversary_shows_an_understated_w_max_at_once(paper):
    """The truth's disturbance twice the loop's: the loop's own consistency check reports the
    model violation at the first measurement under the aimed disturbance."""
    _, online, body, ball = paper
    truth = ChaserUncertainty(2e-4, 1e-3, 1e-4)
    (report,) = monte_carlo(
        online, body, ball, 1, seed=0, disturbances=("aim_miss",), truth_uncertainty=truth
    )
    assert report.run.model_violation is not None and report.run.final_step == 0


def test_bad_input_names_the_argument(paper):
    _, online, body, ball = paper
    p = online.problem
    rng = np.random.default_rng(0)
    plant = DisturbedPlant(p.dynamics, p.dt, p.x0, online.uncertainty, rng, "aim_miss")
    with pytest.raises(InvalidInputError, match="adversary"):
        plant.apply(np.zeros(3))
    with pytest.raises(InvalidInputError, match="`aim`"):
        ReachAdversary(online, plant, np.zeros(3), "speed", 7)
    with pytest.raises(InvalidInputError, match="`disturbances`"):
        monte_carlo(online, body, ball, 1, disturbances=("aimed",))
    with pytest.raises(InvalidInputError, match="`c`"):
        worst_disturbance(np.eye(2), np.eye(2)[:, :1], np.ones(3), 1.0, [0.0], 1.0, 1.0)


def test_the_bench_margins_group_the_runs_by_disturbance():
    from types import SimpleNamespace

    from rgocp.bench.online import format_margins, margins

    def report(mode, ok, norms, miss, tol, excess, violation=None):
        run = SimpleNamespace(tolerance_m=tol, model_violation=violation)
        return SimpleNamespace(
            disturbance=mode, guaranteed=ok, witness_norms=norms, in_set=[True] * len(ok),
            miss_m=miss, run=run, limit_excess=excess, fallbacks_without_violation=0,
            limits_broken=[k for k, v in excess.items() if v > 0],
        )  # fmt: skip

    reports = [
        report("aim_miss", [True, False], [0.5, 1.2], 0.03, 0.05, {"v_max": -1e-3}),
        report("aim_miss", [True], [0.9], 0.04, float("inf"), {"v_max": 2e-4}, "seen"),
        report("corner", [True], [0.3], 0.01, 0.05, {"v_max": -5e-3}),
    ]
    out = margins(reports)
    assert list(out) == ["aim_miss", "corner"]
    m = out["aim_miss"]
    assert (m["runs"], m["lost"], m["violations"], m["limits broken"]) == (2, 1, 1, 1)
    assert m["witness max"] == 1.2 and m["v_max excess max"] == 2e-4
    assert m["miss - tol max (mm)"] == pytest.approx(-20.0)  # the infinite tolerance left out
    row = {"programs": "p", "stops": "s", "final within (mm)": 0.0, "miss budget (mm)": 50.0}
    table = format_margins([{**row, "w_max": 1e-4, "by disturbance": out}])
    assert table.count("\n") == 3 and "aim_miss" in table

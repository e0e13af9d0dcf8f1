"""Limits between samples for linear chasers, against an independent dense evaluation.

The oracle is written here: HCW by its own ``expm``, and at ``POINTS`` times per interval the
exact worst velocity over the control set (per-step offsets: each step's offset along that
step's response at that time; one offset: along the sum), which is attained. It is a lower
bound of the supremum over the interval, so a certified answer must stay below its limit there,
and the library's certified bound must stay above it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from rgocp import scenario as scenarios
from rgocp.ocp import between_samples as between
from rgocp.ocp import solve
from rgocp.ocp.certificate import limit_excess, roll_out
from rgocp.ocp.control_set import OffsetResponse, discrete_model
from rgocp.ocp.resolve import _TIGHTENED

POINTS = 60
MASS = 32.0


def _hcw(n, mass=MASS):
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n**2, 2 * n, -2 * n, -(n**2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / mass])
    return A, B


def _flow(A, B, tau):
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    E = expm(block * tau)
    return E[:n, :n], E[:n, n:]


def worst_state(
    A, B, x0, u, R, dt, offsets, components=(3, 4, 5), absolute=True, start=0, points=POINTS
):
    """Largest ``|x_c(t)|`` (or ``x_c(t)``) over the set at ``points`` times per interval (both
    ends included), over ``components``, and where: ``(value, (k, tau, c))``."""
    N, m = u.shape
    Ad, Bd = _flow(A, B, dt)
    x = [x0]
    for uk in u:
        x.append(Ad @ x[-1] + Bd @ uk)
    H = np.zeros((N + 1, N, len(x0), m))  # H[k, j]: response of x_k to the offset of step j
    for j in range(start, N):
        H[j + 1, j] = Bd
        for k in range(j + 1, N):
            H[k + 1, j] = Ad @ H[k, j]
    best, where = -np.inf, None
    for tau in np.linspace(0.0, dt, points + 1):
        Phi, Gam = _flow(A, B, tau)
        for k in range(N):
            state = Phi @ x[k] + Gam @ u[k]
            rows = [Phi @ H[k, j] for j in range(k)] + [Gam * (k >= start)]
            for c in components:
                if offsets == "per_step":
                    spread = sum(np.linalg.norm(r[c]) for r in rows)
                else:
                    spread = np.linalg.norm(sum(r[c] for r in rows))
                value = (abs(state[c]) if absolute else state[c]) + R * spread
                if value > best:
                    best, where = value, (k, tau, c)
    return best, where


def worst_velocity(A, B, x0, u, R, dt, offsets, start=0, points=POINTS):
    """Largest |v_c(t)| over the set at ``points`` times per interval, and where."""
    return worst_state(A, B, x0, u, R, dt, offsets, start=start, points=points)


def _problem(n, dt, N, offsets="per_step", control_set="box", v_max=0.3):
    base = scenarios.load("paper")
    base["chaser"].update(model="hcw", mean_motion=n, N=N, dt=dt, v_max=v_max)
    base["chaser"].update(offsets=offsets, control_set=control_set)
    if control_set == "ball":
        base["chaser"]["containment"] = "exact"
    return scenarios.build(base)[1]


CASES = [
    # n (rad/s), dt (s), N, offsets, control set, v_max (m/s), backend
    (0.05, 3.0, 10, "per_step", "box", 0.3, "qp:piqp"),  # the escape found by the red team
    (0.05, 3.0, 10, "constant", "box", 0.3, "cvxpy:clarabel"),
    (0.02, 1.0, 30, "per_step", "ball", 0.3, "cvxpy:clarabel"),
    (0.01, 3.0, 10, "per_step", "box", 0.3, "conic:clarabel"),
    (0.06, 5.0, 6, "per_step", "box", 0.35, "qp:clarabel"),  # 0.3 is infeasible there
    (0.001, 2.0, 15, "per_step", "box", 0.3, "qp:piqp"),
]


@pytest.mark.parametrize(("n", "dt", "N", "offsets", "control_set", "v_max", "backend"), CASES)
def test_certified_velocity_holds_between_samples(n, dt, N, offsets, control_set, v_max, backend):
    problem = _problem(n, dt, N, offsets, control_set, v_max)
    if backend == "conic:clarabel":
        problem = problem.replace(containment="exact")
    result = solve(problem, solver=backend)
    assert result.status == "solved" and result.certified, result.reason
    A, B = _hcw(n)
    worst, where = worst_velocity(A, B, problem.x0, result.u_nominal, result.R_delta, dt, offsets)
    assert worst <= problem.v_max + 1e-9, f"{worst - problem.v_max:.3g} m/s over at {where}"


def _prism_hcw(n, dt, N, v_max=0.3):
    """An HCW problem in the IPOPT baseline's form (paper_prism: 32 directions, sampled)."""
    base = scenarios.load("paper_prism")
    base["chaser"].update(model="hcw", mean_motion=n, N=N, dt=dt, v_max=v_max)
    return scenarios.build(base)[1]


def test_ipopt_poses_the_rows_between_samples_and_its_hcw_answer_certifies():
    """The IPOPT baseline poses the convex programs' limit rows (rgocp.ocp.nlp): its HCW
    answer passes the exact re-check at the convex optimum, and the oracle's worst velocity
    stays within ``v_max`` (main's NLP, with its rows at the samples, failed the re-check by
    4 % here). With the paper's rows instead (``whole_set=False``: the sampled rollouts' own
    velocities at the samples) the oracle sees the set escape, and the gate refuses it."""
    pytest.importorskip("casadi")
    from rgocp.ocp.assemble import Certifier, RawAnswer, assemble
    from rgocp.ocp.nlp import solve_nlp

    problem = _prism_hcw(0.05, 3.0, 10)
    A, B = _hcw(0.05)
    result = solve(problem, solver="nlp:ipopt")
    assert result.status == "solved" and result.certified, result.reason
    assert result.cost == pytest.approx(solve(problem, solver="qp:piqp").cost, rel=1e-5)
    u, R = result.u_nominal, result.R_delta
    worst, where = worst_velocity(A, B, problem.x0, u, R, 3.0, problem.offsets)
    assert worst <= problem.v_max + 1e-9, f"{worst - problem.v_max:.3g} m/s over at {where}"
    paper = solve_nlp(problem, whole_set=False)
    u, R = paper["u"], paper["R_delta"]
    assert worst_velocity(A, B, problem.x0, u, R, 3.0, problem.offsets)[0] > 1.01 * problem.v_max
    raw = RawAnswer(paper["status"], paper["return_status"], u, R, backend="nlp:ipopt")
    judged = assemble(raw, Certifier(problem))
    assert paper["status"] == "solved" and not judged.certified and "v_max" in judged.reason


def test_ipopts_report_of_infeasibility_is_relaxed_on_its_model():
    """The gate's relaxation of an infeasible report poses on the IPOPT baseline's exact
    discretisation (``v_max = 0.02`` m/s reaches nothing: test_infeasible_claim's proof)."""
    pytest.importorskip("casadi")
    from rgocp.ocp import make_solver

    problem = _prism_hcw(0.05, 3.0, 10, v_max=0.02)
    reach = np.sqrt(3) * problem.v_max * problem.N * problem.dt  # a component-wise speed limit
    gap = np.linalg.norm(problem.nominal_endpoint - problem.x0[:3]) - np.sqrt(3) * problem.delta_nom
    assert gap > reach  # the independent proof that nothing reaches
    program = make_solver(problem, "nlp:ipopt")
    status, message, relaxed = program._relax("IPOPT: Infeasible_Problem_Detected")
    assert status == "infeasible" and not relaxed
    assert message.endswith("its relaxation without the prior allowance between samples is "
                            "infeasible too")  # fmt: skip


def _bound_and_truth(problem, result):
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    u, R = result.u_nominal, result.R_delta
    x = roll_out(*model, problem.x0, u)
    (velocity,) = [
        e for e in limit_excess(problem, u, x, R, response, problem.nominal_endpoint)
        if e.family == "velocity"
    ]  # fmt: skip
    A, B = _hcw(problem.dynamics.mean_motion)
    truth, _ = worst_velocity(A, B, problem.x0, u, R, problem.dt, problem.offsets)
    return velocity.absolute + problem.v_max, truth


def test_a_plan_exact_at_the_samples_only_is_refused(monkeypatch):
    """The program without its interior rows breaks v_max between samples (the oracle shows
    it); the exact re-check sees it and withholds the certificate."""
    from rgocp.ocp import limits

    problem = _problem(0.05, 3.0, 10)
    monkeypatch.setattr(limits, "interval_grid", lambda *args: None)  # the sample rows only
    result = solve(problem, solver="qp:piqp")
    bound, truth = _bound_and_truth(problem, result)
    assert truth > problem.v_max + 1e-4  # a real escape: 7e-4 m/s measured
    assert bound >= truth
    assert not result.certified and "between samples" in result.reason


@pytest.mark.parametrize(
    ("n", "dt", "N", "v_max", "pieces"),
    [(0.02, 1.0, 30, 0.25, {3: 1, 4: 1, 5: 1}), (0.05, 3.0, 10, 0.3, {3: 4, 4: 7, 5: 3})],
)
def test_the_fewest_pieces_hold_with_their_allowance_and_escape_without(
    monkeypatch, n, dt, N, v_max, pieces
):
    """Each velocity takes the fewest grid pieces its allowance affords (one, the interval's
    chord, at n = 0.02, dt = 1 s): the certified answer holds v_max between samples under the
    oracle; the same rows without the prior allowance let the set escape between samples
    (measured +1e-5 and +4e-5 m/s), and the re-check refuses that answer."""
    problem = _problem(n, dt, N, v_max=v_max)
    response = OffsetResponse(*discrete_model(problem)[:2], problem.offsets, 0)
    grid = between.interval_grid(problem, response)
    found = {int(c): round(dt / h) for c, h in zip(grid.components, grid.h, strict=True)}
    assert found == pieces
    A, B = _hcw(n)
    result = solve(problem, solver="qp:piqp")
    assert result.certified, result.reason
    worst, where = worst_velocity(
        A, B, problem.x0, result.u_nominal, result.R_delta, dt, "per_step"
    )
    assert worst <= problem.v_max, f"{worst - problem.v_max:.3g} m/s over at {where}"
    monkeypatch.setattr(
        between.IntervalGrid,
        "prior_allowance",
        lambda self, X, W: (np.zeros(len(self.components)), np.zeros(len(self.components))),
    )
    bare = solve(problem, solver="qp:piqp")
    worst, _ = worst_velocity(A, B, problem.x0, bare.u_nominal, bare.R_delta, dt, "per_step")
    assert worst > problem.v_max + 1e-6  # a real escape between samples
    assert not bare.certified and "between samples" in bare.reason


def test_the_sample_rows_left_out_are_implied_by_the_grids():
    """Of a bending component only the row at t_0 stands at the samples: at every later sample
    t_k a grid row (q = 0, or t_N's) has the same state part, no control part, at least the
    sample row's spread per unit R and at most its limit, so it implies the sample row."""
    from rgocp.ocp.containment import CERTIFICATE_MARGIN
    from rgocp.ocp.limits import limit_rows

    problem = _problem(0.05, 3.0, 10)
    response = OffsetResponse(*discrete_model(problem)[:2], problem.offsets, 0)
    table, spread = limit_rows(problem, response), response.spread()
    X, U, n = table.X.toarray(), table.U.toarray(), problem.dynamics.n_state
    checked = 0
    for k in range(problem.N + 1):
        for c in problem.dynamics.velocity_indices:
            for sign in (1.0, -1.0):
                row = np.zeros(X.shape[1])
                row[k * n + c] = sign
                same = np.flatnonzero(np.all(X == row, axis=1) & ~U.any(axis=1))
                assert same.size == 1 and table.between[same[0]] == (k > 0)
                assert table.radius[same[0]] >= spread[k, c] * (1.0 - 1e-12)
                assert table.bound[same[0]] <= (1.0 - CERTIFICATE_MARGIN) * problem.v_max
                checked += 1
    assert checked == 2 * 3 * (problem.N + 1)


@pytest.mark.parametrize("offsets", ["per_step", "constant"])
def test_the_certified_bound_is_above_the_truth_and_close(offsets):
    problem = _problem(0.05, 3.0, 10, offsets)
    result = solve(problem, solver="cvxpy:clarabel")
    bound, truth = _bound_and_truth(problem, result)
    assert bound >= truth
    # Its conservatism is the curvature term M h^2 / 8 (measured 2e-5 m/s here).
    assert bound - truth <= 1e-4 * problem.v_max


@pytest.mark.parametrize(
    ("n", "dt", "N", "offsets", "control_set"),
    [
        (0.05, 3.0, 10, "per_step", "box"),
        (0.05, 3.0, 10, "constant", "box"),
        (0.02, 1.0, 20, "per_step", "ball"),
        (0.06, 5.0, 6, "constant", "ball"),
    ],
)
def test_the_re_checks_bound_holds_on_arbitrary_answers(n, dt, N, offsets, control_set):
    """The re-check's bound is above the oracle on answers no program chose (random nominal
    controls and radii), where ``v_max`` need not be active and the curvature term is not
    shaped by the program's rows, and it stays within the grid's allowance of the truth."""
    problem = _problem(n, dt, N, offsets, control_set)
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    A, B = _hcw(n)
    rng = np.random.default_rng(7)
    for _ in range(3):
        R = rng.uniform(0.002, 0.04)
        u = rng.uniform(-1.0, 1.0, size=(N, 3)) * (problem.u_max - R) / np.sqrt(3)
        x = roll_out(*model, problem.x0, u)
        (velocity,) = [
            e for e in limit_excess(problem, u, x, R, response, problem.nominal_endpoint)
            if e.family == "velocity"
        ]  # fmt: skip
        bound = velocity.absolute + problem.v_max
        truth, where = worst_velocity(A, B, problem.x0, u, R, dt, offsets)
        assert bound >= truth, f"bound {bound:.9f} below the truth {truth:.9f} at {where}"
        assert bound - truth <= between.ALLOWANCE * problem.v_max


def test_the_curvature_bound_holds_for_random_controls_of_the_set():
    """Step 3 of the derivation: ``M`` bounds ``|v''|`` of every control of the set, here
    measured by second differences of the oracle's exact trajectories."""
    problem = _problem(0.05, 3.0, 10)
    result = solve(problem, solver="qp:piqp")
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    u, R = result.u_nominal, result.R_delta
    x = roll_out(*model, problem.x0, u)
    grid = between.interval_grid(problem, response)
    M = grid.curvature(x, u, R)  # (N, C)
    A, B = _hcw(0.05)
    rng = np.random.default_rng(1)
    h = 1e-2
    # The flows at the probe times within an interval, the same for every interval and control.
    trios = [
        [_flow(A, B, t) for t in (tau - h, tau, tau + h)]
        for tau in np.linspace(h, problem.dt - h, 12)
    ]
    Phi_dt, Gam_dt = _flow(A, B, problem.dt)
    worst_ratio = 0.0
    for _ in range(40):
        s = rng.normal(size=u.shape)
        s /= np.linalg.norm(s, axis=1, keepdims=True)  # per-step offsets on the sphere
        w = u + R * s
        state = problem.x0
        for k in range(problem.N):
            for trio in trios:
                v = np.array([Phi @ state + Gam @ w[k] for Phi, Gam in trio])[:, 3:6]
                second = np.abs(v[0] - 2 * v[1] + v[2]) / h**2
                worst_ratio = max(worst_ratio, float(np.max(second / M[k])))
            state = Phi_dt @ state + Gam_dt @ w[k]
    assert worst_ratio <= 1.0 + 1e-3  # (second differences carry O(h^2) error)
    # and close: measured 0.995 (40 random controls), so a bound twice too loose is caught
    assert worst_ratio > 0.9, worst_ratio


def certified_bound(A, B, dt, Q, x, u, R, offsets, components):
    """Steps 1 to 4 of :mod:`rgocp.ocp.between_samples`' derivation, written out here with
    this file's own flows: the curvature bound ``M`` (N, C), the certified worst of ``l`` and
    of ``-l`` over each interval, (N, C) each, and the exact spread at the samples per unit
    ``R``, (N+1, C)."""
    N, m = u.shape
    n = len(x[0])
    h = dt / Q
    Ad, Bd = _flow(A, B, dt)
    H = np.zeros((N + 1, N, n, m))
    for j in range(N):
        H[j + 1, j] = Bd
        for k in range(j + 1, N):
            H[k + 1, j] = Ad @ H[k, j]
    flows = [_flow(A, B, q * h) for q in range(Q)]
    grow = 0.5 * h**2 * np.exp(np.linalg.norm(A, 2) * h)

    def spread(rows):  # worst of e_c.(sum_j Z_j s_j) over the set, rows Z_j^T e_c
        if offsets == "per_step":
            return sum(np.linalg.norm(r) for r in rows)
        return np.linalg.norm(sum(rows))

    def gain(blocks):  # bound of |xdot| over the offsets, per unit R: operator norms
        if offsets == "per_step":
            return sum(np.linalg.norm(D, 2) for D in blocks)
        return np.linalg.norm(sum(blocks), 2)

    M, up, down = (np.zeros((N, len(components))) for _ in range(3))
    samples = np.array([[spread(H[k, :, c]) for c in components] for k in range(N + 1)])
    for k in range(N):
        xdot = A @ x[k] + B @ u[k]
        D = [A @ H[k, j] for j in range(k)] + [B]
        for i, c in enumerate(components):
            e = np.eye(n)[c]
            curvature, highest, lowest = 0.0, -np.inf, -np.inf
            for Phi, Gam in flows:
                r, rho = Phi.T @ A.T @ e, Phi.T @ A.T @ A.T @ e
                kappa = Phi.T @ A.T @ A.T @ A.T @ e

                def F(v, D=D, xdot=xdot):  # sup over the set of |v . xdot(t_k^+)|
                    return abs(v @ xdot) + R * spread([Dj.T @ v for Dj in D])

                lipschitz = np.linalg.norm(xdot) + R * gain(D)
                here = F(r) + h * F(rho) + lipschitz * grow * np.linalg.norm(kappa)
                curvature = max(curvature, here)
                rows = [(Phi @ H[k, j])[c] for j in range(k)] + [Gam[c]]
                value = (Phi @ x[k] + Gam @ u[k])[c]
                highest = max(highest, value + R * spread(rows))
                lowest = max(lowest, -value + R * spread(rows))
            end = R * samples[k + 1, i]  # the sample t_{k+1}
            M[k, i] = curvature
            up[k, i] = max(highest, x[k + 1][c] + end) + curvature * h**2 / 8
            down[k, i] = max(lowest, -x[k + 1][c] + end) + curvature * h**2 / 8
    return M, up, down, samples


@pytest.mark.parametrize("offsets", ["per_step", "constant"])
def test_the_certified_bound_is_the_derivations(offsets):
    """The grid's ``M`` and worst cases are steps 3 and 4 of the derivation to rounding, for
    any answer (here random controls). The realisations cannot show a term that is missing
    or small, as the bound exceeds the truth by its own curvature term ``M h^2 / 8``: mutants
    with ``- R`` in the Lipschitz constant or ``h^2 / 9`` passed every other test."""
    problem = _problem(0.05, 3.0, 10, offsets)
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    grid = between.interval_grid(problem, response)
    pieces = np.round(problem.dt / grid.h).astype(int)
    assert list(pieces) == [4, 7, 3]  # n = 0.05, dt = 3 s: each velocity its own grid
    A, B = _hcw(0.05)
    rng = np.random.default_rng(7)
    u, R = rng.uniform(-0.3, 0.3, size=(problem.N, 3)), 0.05
    Ad, Bd = _flow(A, B, problem.dt)
    x = [rng.normal(scale=0.1, size=6)]
    for uk in u:
        x.append(Ad @ x[-1] + Bd @ uk)
    x = np.array(x)
    c = grid.components
    M, up, down, samples = (np.zeros((problem.N + (i == 3), len(c))) for i in range(4))
    for i, Q in enumerate(pieces):
        M[:, [i]], up[:, [i]], down[:, [i]], samples[:, [i]] = certified_bound(
            A, B, problem.dt, Q, x, u, R, offsets, c[[i]]
        )
    assert np.abs(grid.curvature(x, u, R) - M).max() <= 1e-9 * M.max()
    got_up, got_down = grid.worst(x, u, R, x[:, c] + R * samples, -x[:, c] + R * samples)
    assert np.abs(got_up - up).max() <= 1e-12 and np.abs(got_down - down).max() <= 1e-12


def test_the_double_integrator_keeps_its_exact_sample_rows():
    """Its velocities are affine within an interval: no grid, and the paper's answer as before."""
    problem = scenarios.build(scenarios.load("paper"))[1]
    model = discrete_model(problem)
    response = OffsetResponse(*model[:2], problem.offsets, problem.offset_start)
    assert between.interval_grid(problem, response) is None
    with_bounds = dataclasses.replace(
        problem,
        state_upper=np.array([np.inf, np.inf, 0.3, np.inf, np.inf, np.inf]),
        state_lower=np.full(6, -np.inf),
    )
    grid = between.interval_grid(with_bounds, OffsetResponse(*model[:2], "per_step", 0))
    assert grid is not None and list(grid.components) == [2]  # a position bends: a t^2 term


@pytest.mark.parametrize(
    ("n", "dt", "offsets"),
    [pytest.param(0.01, 3.0, "constant", marks=pytest.mark.slow), (0.05, 3.0, "per_step")],
)
def test_a_just_feasible_limit_is_certified(n, dt, offsets):
    """The program's allowance bounds the re-check's curvature term: an answer on its rows
    passes the re-check (the red team found v_max just above its least feasible value refused,
    M 3.47e-4 against an allowance sized for 3.35e-4, when the allowance left out step 3's
    drift term). The least feasible v_max by bisection on the solves, to 1e-4 relative."""
    N = int(30 / dt)

    def attempt(v_max):
        result = solve(_problem(n, dt, N, offsets, v_max=v_max), solver="cvxpy:clarabel")
        # Never an answer of the program that the re-check refuses: feasible means certified,
        # down to the edge (near it the solver may stop at its iteration limit: undecided,
        # counted infeasible). Below the program's edge its tightened rows are infeasible and
        # the gate solves their relaxation (Program._finish): an answer the re-check may
        # refuse, and says so, rather than a claim of infeasibility nothing proves.
        if "re-check" in result.reason:
            assert result.reason.startswith(_TIGHTENED) and not result.certified, result.reason
        return result

    low, high = 0.15, 0.5
    assert attempt(low).status != "solved" and attempt(high).status == "solved"
    while high - low > 1e-4 * high:
        middle = 0.5 * (low + high)
        if attempt(middle).status == "solved":
            high = middle
        else:
            low = middle
    result = attempt(high)
    assert result.status == "solved" and result.certified, result.reason
    A, B = _hcw(n)
    worst, _ = worst_velocity(A, B, np.zeros(6), result.u_nominal, result.R_delta, dt, offsets)
    assert worst <= high


def test_verify_checks_state_bounds_at_the_sets_worst_case(tmp_path):
    """A state bound (y <= b on HCW) is checked at the whole set's worst case between samples,
    not only on random controls; infinite entries survive result.json (null read as inf)."""
    import json

    from rgocp.cli import main

    scenario = tmp_path / "hcw.toml"
    scenario.write_text(
        '[chaser]\nmodel = "hcw"\nmean_motion = 0.05\nN = 10\ndt = 3.0\nv_max = 0.3\n'
        "state_upper = [inf, 1.38, inf, inf, inf, inf]\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert (
        main(["solve", str(scenario), "--out", str(out), "--solver", "qp:piqp", "--no-figures"])
        == 0
    )
    path = out / "result.json"
    quick = ["--samples", "200", "--controls", "50"]
    assert main(["verify", str(path), *quick]) == 0  # the null entries read back as inf
    document = json.loads(path.read_text(encoding="utf-8"))
    u, R = np.array(document["u_nominal"]), document["R_delta"]
    A, B = _hcw(0.05)
    worst, _ = worst_state(A, B, np.zeros(6), u, R, 3.0, "per_step", (1,), absolute=False)
    assert 1.38 - 5e-3 < worst <= 1.38 + 1e-9  # certified, held, and near its bound
    document["scenario"]["chaser"]["state_upper"][1] = worst - 1e-5
    path.write_text(json.dumps(document), encoding="utf-8")
    assert main(["verify", str(path), *quick]) != 0


def test_verify_checks_obstacles_at_the_sets_worst_case(tmp_path):
    """An obstacle (the plane y = b on HCW) is checked at the whole set's worst case in
    continuous time, from the step responses, not only on the controls it simulates: moved to
    just inside that worst case, the check fails (by name), as the oracle says it must."""
    import json

    from rgocp.cli import main
    from rgocp.verify_document import verify_document

    scenario = tmp_path / "hcw.toml"
    scenario.write_text(
        '[chaser]\nmodel = "hcw"\nmean_motion = 0.05\nN = 10\ndt = 3.0\nv_max = 0.3\n'
        "obstacles = [{normal = [0.0, 1.0, 0.0], offset = -1.38}]\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    command = ["solve", str(scenario), "--out", str(out), "--method", "convex", "--no-figures"]
    assert main(command) == 0
    document = json.loads((out / "result.json").read_text(encoding="utf-8"))
    quick = {"samples": 200, "controls": 50}
    name = "worst obstacle 0 clearance over the whole set (m)"
    (check,) = [c for c in verify_document(document, **quick).checks if c.name == name]
    assert check.ok
    u, R = np.array(document["u_nominal"]), document["R_delta"]
    A, B = _hcw(0.05)
    # 600 points per interval: the oracle's grid misses the peak by 1e-6 m at 60 (verify's
    # refined worst is the higher; 1.4e-11 m from a 3000-point grid).
    worst, _ = worst_state(
        A, B, np.zeros(6), u, R, 3.0, "per_step", (1,), absolute=False, points=600
    )
    assert worst <= 1.38 + 1e-9 and abs(check.value - (1.38 - worst)) <= 1e-7
    document["scenario"]["chaser"]["obstacles"][0]["offset"] = -(worst - 1e-5)
    (check,) = [c for c in verify_document(document, **quick).checks if c.name == name]
    assert not check.ok and check.value < 0.0


@pytest.mark.slow
def test_verify_finds_a_fast_gyroscopic_peak_between_its_grid_points():
    """A chaser whose velocity turns at 1 rad/s (a Coriolis term ``2 W`` with W = 0.5 rad/s)
    peaks between the verifier's 16 points per interval: a grid alone missed 1.2e-3 m/s and
    verified a v_max below the truth. Refined in continuous time, the verifier's worst case
    matches the oracle's (expm, 801 points per interval: below the true peak by at most its
    curvature |v| (2 W)^2 h^2 / 8 <= 2e-6 m/s) and a v_max a hair below it fails."""
    from rgocp.dynamics import LinearDynamics
    from rgocp.scenario import target_body
    from rgocp.verify import verify

    W = 0.5
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 4], A[4, 3] = 2 * W, -2 * W
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / MASS])
    base = scenarios.load("paper")
    base["chaser"].update(N=10, dt=3.0, v_max=1.0, u_max=5.0)
    tube, problem = scenarios.build(base)
    chaser = LinearDynamics(A, B, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5])
    problem = problem.replace(dynamics=chaser)
    result = solve(problem, solver="qp:piqp")
    assert result.certified, result.reason
    truth, _ = worst_velocity(
        A, B, np.zeros(6), result.u_nominal, result.R_delta, 3.0, problem.offsets, points=801
    )
    grid, _ = worst_velocity(
        A, B, np.zeros(6), result.u_nominal, result.R_delta, 3.0, problem.offsets, points=17
    )
    assert truth - grid > 1e-4  # the grid alone misses the peak
    body, orientation = target_body(base)

    def verdict(v_max):
        report = verify(
            tube, body, orientation, problem.replace(v_max=v_max), result, samples=200, controls=50
        )
        (check,) = [c for c in report.checks if c.name.startswith("worst velocity")]
        return report.verified, check.value

    verified, found = verdict(problem.v_max)
    assert verified and truth - 1e-7 <= found <= truth + 3e-6
    assert not verdict(truth - 1e-5)[0]

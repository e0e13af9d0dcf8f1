"""Powered descent with mass depletion by SCP: nonconvex dynamics, and a glide slope kept
between samples.

What it teaches: the third classic SCP problem (3-DoF planetary landing, the problem of the
lossless-convexification papers, here on Mars numbers of that literature): a lander of
decreasing mass, ``r' = v``, ``v' = T / m + g``, ``m' = -alpha Gamma``, with thrust ``T`` and
its magnitude bound ``Gamma`` held over each interval. Convex: ``|T_k| <= Gamma_k``, the
relaxed thrust annulus ``rho_1 <= Gamma_k <= rho_2`` (lossless: ``|T| = Gamma`` at the optimum),
the pointing cone ``T_z >= Gamma cos(theta)``, the mass update (linear in ``Gamma``), the dry
mass, least fuel ``alpha sum Gamma_k dt`` (kg). Nonconvex: the velocity and position updates, whose
``T / m`` with ``m`` falling linearly over the interval integrates to
``T_k phi_1(m_k, Gamma_k)`` and ``T_k phi_2(m_k, Gamma_k)`` (logarithms), declared as
equality :class:`~rgocp.sequential.NonconvexConstraint` with their Jacobians.

Between samples. The glide slope (the lander stays in a cone of half-angle ``beta`` about the
vertical, apex ``Z_APEX`` below the pad) is a convex cone; an inner point's distance to its
surface is ``sin(beta) (r_z + z_a) - cos(beta) |r_xy|``. On interval ``k`` the acceleration is
at most ``a_sup = rho_2 / m_dry + |g|``, so every point is within
``sigma_k dt / 2 + a_sup dt^2 / 8`` of the nearer sample, with ``sigma_k >= |v_k|, |v_{k+1}|``;
the cone rows at both samples of the interval carry that margin, and the whole path stays in
the cone. A dense ``solve_ivp`` of the nonlinear dynamics (200 points per interval) counts the
crossings: 0, and lands on the pad (the exact discretisation). The path rides the cone (with
its margin) down to about 500 m; that stretch is nearly straight, so the optimum with the rows
at the samples only happens not to cross between them (a chord of a convex set stays in it):
the margin's price, 0.016 kg, buys the guarantee rather than a visible repair.

The same problem is solved by a hand-written cvxpy SCP (penalised trust region, every step
taken) for the comparison table. ``--plot DIR`` saves the convergence plot and the trajectory.

Run: ``python examples/09_powered_descent.py [--quick] [--plot DIR]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from time import perf_counter

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from rgocp.sequential import NonconvexConstraint, SCPProblem, solve_scp

G = np.array([0.0, 0.0, -3.7114])  # Mars gravity, m/s^2
M_WET, M_DRY = 1905.0, 1505.0  # kg
ALPHA = 1.0 / (225.0 * 9.807)  # s/m, Isp 225 s
T_MAX = 6 * 3100.0 * np.cos(np.radians(27.0))  # N, six engines canted 27 deg
RHO_1, RHO_2 = 0.3 * T_MAX, 0.8 * T_MAX  # thrust annulus, N
POINTING = np.radians(45.0)  # largest thrust angle from the vertical, rad
BETA = np.radians(40.0)  # glide-slope cone half-angle about the vertical, rad
Z_APEX = 30.0  # the cone's apex below the pad, m
R0 = np.array([1500.0, 0.0, 2000.0])  # m
V0 = np.array([-75.0, 0.0, 100.0]) * np.array([1.0, 1.0, -1.0])  # m/s, descending
T_F = 72.0  # s
N = 36


def a_sup() -> float:
    """Largest acceleration, m/s^2: full thrust on the dry mass, plus gravity."""
    return RHO_2 / M_DRY + float(np.linalg.norm(G))


def phis(m: np.ndarray, gamma: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``phi_1 = int_0^dt ds / m(s)`` and ``phi_2 = int_0^dt (dt - s) / m(s) ds``, s/kg, s^2/kg,
    for ``m(s) = m - alpha Gamma s``: the velocity and position gains of a held thrust."""
    a = ALPHA * gamma
    phi1 = -np.log1p(-a * dt / m) / a
    phi2 = dt / a - (m - a * dt) * phi1 / a
    return phi1, phi2


def phi_partials(m, gamma, dt, rel=1e-6):
    """Central differences of :func:`phis` in ``m`` and ``Gamma``: four arrays of shape (N,)."""
    hm, hg = rel * m, rel * gamma
    p1m = (phis(m + hm, gamma, dt)[0] - phis(m - hm, gamma, dt)[0]) / (2 * hm)
    p2m = (phis(m + hm, gamma, dt)[1] - phis(m - hm, gamma, dt)[1]) / (2 * hm)
    p1g = (phis(m, gamma + hg, dt)[0] - phis(m, gamma - hg, dt)[0]) / (2 * hg)
    p2g = (phis(m, gamma + hg, dt)[1] - phis(m, gamma - hg, dt)[1]) / (2 * hg)
    return p1m, p1g, p2m, p2g


def dynamics_rows(x: dict, dt: float) -> np.ndarray:
    """``v_{k+1} - v_k - g dt - T_k phi_1`` then ``r_{k+1} - r_k - v_k dt - g dt^2/2 - T_k phi_2``,
    shape (6 N,): zero on a trajectory of the exact discretisation."""
    r, v, m, T, gamma = x["r"], x["v"], x["m"], x["T"], x["gamma"]
    phi1, phi2 = phis(m[:-1], gamma, dt)
    dv = v[1:] - v[:-1] - G * dt - T * phi1[:, None]
    dr = r[1:] - r[:-1] - v[:-1] * dt - G * dt**2 / 2 - T * phi2[:, None]
    return np.concatenate([dv.ravel(), dr.ravel()])


def dynamics_jacobian(x: dict, dt: float) -> list[sp.csr_matrix]:
    """Blocks of the Jacobian of :func:`dynamics_rows` in ``r, v, m, T, Gamma`` (C order)."""
    m, T, gamma = x["m"], x["T"], x["gamma"]
    n = len(T)
    phi1, phi2 = phis(m[:-1], gamma, dt)
    p1m, p1g, p2m, p2g = phi_partials(m[:-1], gamma, dt)
    k = np.repeat(np.arange(n), 3)
    i = np.tile(np.arange(3), n)
    row_v, row_r = 3 * k + i, 3 * n + 3 * k + i
    ones = np.ones(3 * n)

    def block(rows, cols, vals, width):
        return sp.csr_matrix((vals, (rows, cols)), (6 * n, width))

    d_r = block(
        np.r_[row_r, row_r], np.r_[3 * (k + 1) + i, 3 * k + i], np.r_[ones, -ones], 3 * (n + 1)
    )
    d_v = block(
        np.r_[row_v, row_v, row_r],
        np.r_[3 * (k + 1) + i, 3 * k + i, 3 * k + i],
        np.r_[ones, -ones, -dt * ones],
        3 * (n + 1),
    )
    Tf = T.ravel()
    d_m = block(np.r_[row_v, row_r], np.r_[k, k], np.r_[-Tf * p1m[k], -Tf * p2m[k]], n + 1)
    d_T = block(np.r_[row_v, row_r], np.r_[3 * k + i, 3 * k + i], np.r_[-phi1[k], -phi2[k]], 3 * n)
    d_g = block(np.r_[row_v, row_r], np.r_[k, k], np.r_[-Tf * p1g[k], -Tf * p2g[k]], n)
    return [d_r, d_v, d_m, d_T, d_g]


def convex_part(n: int = N, samples_only: bool = False, beta: float = BETA):
    """The variables, the fuel cost and the convex constraints; ``samples_only`` drops the
    between-sample margin (the cone rows hold at the samples only); ``beta`` is the cone's
    half-angle, rad."""
    dt = T_F / n
    r = cp.Variable((n + 1, 3), name="r")
    v = cp.Variable((n + 1, 3), name="v")
    m = cp.Variable(n + 1, name="m")
    T = cp.Variable((n, 3), name="T")
    gamma = cp.Variable(n, name="gamma")
    sigma = cp.Variable(n, name="sigma")  # speed bound per interval, m/s
    pad = a_sup() * dt**2 / 8
    margin = 0 * sigma if samples_only else sigma * dt / 2 + pad
    slope = np.sin(beta) * (r[:, 2] + Z_APEX)
    flat = np.cos(beta) * cp.norm(r[:, :2], 2, axis=1)
    constraints = [
        r[0] == R0,
        v[0] == V0,
        m[0] == M_WET,
        r[n] == 0,
        v[n] == 0,
        m[1:] == m[:-1] - ALPHA * gamma * dt,
        m >= M_DRY,
        cp.norm(T, 2, axis=1) <= gamma,
        gamma >= RHO_1,
        gamma <= RHO_2,
        T[:, 2] >= np.cos(POINTING) * gamma,
        cp.norm(v[:-1], 2, axis=1) <= sigma,
        cp.norm(v[1:], 2, axis=1) <= sigma,
        flat[:-1] + margin <= slope[:-1],
        flat[1:] + margin <= slope[1:],
    ]
    cost = ALPHA * dt * cp.sum(gamma)  # fuel, kg
    return (r, v, m, T, gamma, sigma), cost, constraints, dt


def initial_guess(n: int = N) -> dict[str, np.ndarray]:
    """Straight-line positions and velocities, hover-ish thrust, linear mass."""
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    gamma = np.full(n, 0.5 * (RHO_1 + RHO_2))
    m = M_WET - ALPHA * np.concatenate([[0.0], np.cumsum(gamma)]) * (T_F / n)
    return {
        "r": (1 - s) * R0,
        "v": (1 - s) * V0,
        "m": m,
        "T": np.tile([0.0, 0.0, 1.0], (n, 1)) * gamma[:, None],
        "gamma": gamma,
        "sigma": np.full(n, np.linalg.norm(V0)),
    }


def build(n: int = N, samples_only: bool = False, beta: float = BETA):
    """The problem for :func:`rgocp.sequential.solve_scp` and its initial guess."""
    (r, v, m, T, gamma, sigma), cost, convex, dt = convex_part(n, samples_only, beta)
    dynamics = NonconvexConstraint(
        lambda x: dynamics_rows(x, dt),
        [r, v, m, T, gamma],
        lambda x: dynamics_jacobian(x, dt),
        kind="eq",
        name="dynamics",
    )
    problem = SCPProblem(
        [r, v, m, T, gamma, sigma], cost, convex, [dynamics], trust_region_variables=[T, gamma]
    )
    return problem, initial_guess(n)


def solve_rgocp(n: int = N, samples_only: bool = False, beta: float = BETA):
    """rgocp's SCvx: build, solve; the result and the wall time, s."""
    start = perf_counter()
    problem, guess = build(n, samples_only, beta)
    result = solve_scp(problem, guess, trust_radius=3000.0, penalty=1e3, max_iter=50)
    return result, perf_counter() - start


def solve_handwritten(n: int = N, max_iter: int = 60, tol: float = 1e-6, trust_weight=0.1):
    """A plain SCP in cvxpy: the dynamics linearised at the reference (Parameters: the
    subproblem compiles once), virtual controls with an l1 penalty, the soft trust region
    ``w |(T - T_ref) / 1 kN|^2``, every step taken; it stops when the fuel changes by less than
    ``tol`` (relative) and the true dynamics hold within ``tol``. ``trust_weight`` is the
    best of those tried (1e-3 to 1, by decades): none converges within 60 iterations here,
    where the fixed soft trust region lets the linearised dynamics overshoot. Returns (values,
    iterations, history of (cost, max violation), seconds)."""
    start = perf_counter()
    (r, v, m, T, gamma, sigma), cost, convex, dt = convex_part(n)
    P = {
        key: cp.Parameter((n, 3))
        for key in ("phi1", "phi2", "a1m", "a1g", "a2m", "a2g", "k1", "k2")
    }
    T_ref = cp.Parameter((n, 3))
    nu = [cp.Variable((n, 3)), cp.Variable((n, 3))]
    m3 = cp.reshape(m[:-1], (n, 1), order="C") @ np.ones((1, 3))
    g3 = cp.reshape(gamma, (n, 1), order="C") @ np.ones((1, 3))
    rows = [
        v[1:]
        - v[:-1]
        - np.tile(G * dt, (n, 1))
        - cp.multiply(P["phi1"], T)
        - cp.multiply(P["a1m"], m3)
        - cp.multiply(P["a1g"], g3)
        + P["k1"]
        == nu[0],
        r[1:]
        - r[:-1]
        - dt * v[:-1]
        - np.tile(G * dt**2 / 2, (n, 1))
        - cp.multiply(P["phi2"], T)
        - cp.multiply(P["a2m"], m3)
        - cp.multiply(P["a2g"], g3)
        + P["k2"]
        == nu[1],
    ]
    objective = (
        cost
        + 1e3 * (cp.sum(cp.abs(nu[0])) + cp.sum(cp.abs(nu[1])))
        + trust_weight * cp.sum_squares((T - T_ref) / 1e3)
    )
    sub = cp.Problem(cp.Minimize(objective), [*convex, *rows])
    ref = initial_guess(n)
    history: list[tuple[float, float]] = []
    for _ in range(max_iter):
        mk, gk, Tk = ref["m"][:-1], ref["gamma"], ref["T"]
        phi1, phi2 = phis(mk, gk, dt)
        p1m, p1g, p2m, p2g = phi_partials(mk, gk, dt)
        values = {
            "phi1": np.repeat(phi1[:, None], 3, 1),
            "phi2": np.repeat(phi2[:, None], 3, 1),
            "a1m": Tk * p1m[:, None],
            "a1g": Tk * p1g[:, None],
            "a2m": Tk * p2m[:, None],
            "a2g": Tk * p2g[:, None],
        }
        values["k1"] = values["a1m"] * mk[:, None] + values["a1g"] * gk[:, None]
        values["k2"] = values["a2m"] * mk[:, None] + values["a2g"] * gk[:, None]
        for key, value in values.items():
            P[key].value = value
        T_ref.value = Tk
        sub.solve(solver=cp.CLARABEL)
        ref = {
            "r": r.value,
            "v": v.value,
            "m": m.value,
            "T": T.value,
            "gamma": gamma.value,
            "sigma": sigma.value,
        }
        violation = float(np.abs(dynamics_rows(ref, dt)).max())
        J = float(cost.value)
        done = bool(history) and abs(J - history[-1][0]) <= tol * abs(J) and violation <= tol
        history.append((J, violation))
        if done:
            break
    return ref, len(history), history, perf_counter() - start


def dense_crossings(
    x: dict, n: int = N, per_interval: int = 200, beta: float | None = None
) -> tuple[int, float, float]:
    """Simulate the nonlinear dynamics under the held ``T_k, Gamma_k`` (``solve_ivp``).

    Returns
    -------
    (crossings, clearance, landing_miss)
        Dense points outside the glide-slope cone (half-angle ``beta``, :data:`BETA` by
        default), the smallest distance inside it (m), and the distance of the simulated end
        from the pad (m).
    """
    beta = BETA if beta is None else beta
    dt = T_F / n
    state = np.concatenate([R0, V0, [M_WET]])
    crossings, worst = 0, np.inf
    for k in range(n):
        T, gamma = x["T"][k], x["gamma"][k]

        def field(_t, z, T=T, gamma=gamma):
            return np.concatenate([z[3:6], T / z[6] + G, [-ALPHA * gamma]])

        times = np.linspace(0.0, dt, per_interval + 1)
        sol = solve_ivp(field, (0.0, dt), state, t_eval=times, rtol=1e-10, atol=1e-9)
        r = sol.y[:3].T
        inside = np.sin(beta) * (r[:, 2] + Z_APEX) - np.cos(beta) * np.linalg.norm(r[:, :2], axis=1)
        crossings += int(np.sum(inside < 0))
        worst = min(worst, float(inside.min()))
        state = sol.y[:, -1]
    return crossings, worst, float(np.linalg.norm(state[:3]))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timed run (for CI)")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    args = parser.parse_args(argv)
    runs = 1 if args.quick else args.repeat
    ours = [solve_rgocp() for _ in range(runs)]
    theirs = [solve_handwritten() for _ in range(runs)]
    result = ours[-1][0]
    hand, hand_iterations, hand_history, _ = theirs[-1]
    t_ours = float(np.median([t for _, t in ours]))
    t_hand = float(np.median([t[3] for t in theirs]))
    hand_fuel = M_WET - float(hand["m"][-1])
    hand_crossings = dense_crossings(hand)[0]
    crossings, clearance, miss = dense_crossings(result.values)
    fuel = M_WET - float(result["m"][-1])
    slack = float(np.max(result["gamma"] - np.linalg.norm(result["T"], axis=1)))
    print(f"powered descent, N = {N}, T_f = {T_F:.0f} s, glide slope {np.degrees(BETA):.0f} deg")
    print(
        f"\n| SCP | iterations | time ms (median of {runs}) | fuel kg | dynamics error | "
        "crossings | x hand |"
    )
    print("|---|---|---|---|---|---|---|")
    print(
        f"| rgocp.sequential | {result.iterations} | {1e3 * t_ours:.0f} | {fuel:.3f} | "
        f"{result.max_violation:.1e} | {crossings} | {t_ours / t_hand:.2f} |"
    )
    print(
        f"| hand-written cvxpy | {hand_iterations} | {1e3 * t_hand:.0f} | {hand_fuel:.3f} | "
        f"{hand_history[-1][1]:.1e} | {hand_crossings} | 1.00 |\n"
    )
    print(f"status      {result.status}: {result.reason}")
    print(f"lossless    max Gamma - |T| = {slack:.2e} N (0: the relaxation is exact)")
    print(
        f"dense check {crossings} crossings in {N * 201} simulated points, clearance "
        f"{clearance:.2f} m; simulated landing {miss:.3f} m from the pad"
    )
    if args.plot:
        _figures(result, hand_history, Path(args.plot))
    return 0 if result.success and crossings == 0 else 1


def _figures(result, hand_history, out: Path) -> None:
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 3.4), layout="constrained")
    ax_cost, ax_viol = fig.subplots(1, 2)
    iters = [h.iteration for h in result.history]
    hand_iters = range(1, len(hand_history) + 1)
    ax_cost.plot(iters, [h.cost for h in result.history], "o-", label="rgocp.sequential")
    ax_cost.plot(hand_iters, [c for c, _ in hand_history], "s--", label="hand-written cvxpy")
    ax_cost.set_xlabel("iteration")
    ax_cost.set_ylabel("fuel, kg")
    ax_viol.semilogy(iters, [max(h.max_violation, 1e-16) for h in result.history], "o-")
    ax_viol.semilogy(hand_iters, [max(v, 1e-16) for _, v in hand_history], "s--")
    ax_viol.set_xlabel("iteration")
    ax_viol.set_ylabel("dynamics error, m and m/s")
    fig.legend(loc="outside right upper")
    fig.suptitle("Powered descent SCP: convergence")
    fig.savefig(out / "descent_convergence.png", dpi=110)

    fig = Figure(figsize=(6, 5), layout="constrained")
    ax = fig.subplots()
    r = result["r"]
    ax.plot(r[:, 0], r[:, 2], "o-", ms=3, label="samples")
    z = np.linspace(-Z_APEX, 1.1 * R0[2], 50)
    reach = np.tan(BETA) * (z + Z_APEX)
    ax.fill_betweenx(z, -reach, reach, color="tab:green", alpha=0.15, label="glide slope")
    ax.set_xlabel("x (downrange), m")
    ax.set_ylabel("z (altitude), m")
    ax.set_title("Powered descent (y = 0 section)")
    fig.legend(loc="outside lower center", ncols=2)
    fig.savefig(out / "descent_path.png", dpi=110)
    print(f"wrote       {out / 'descent_convergence.png'}, {out / 'descent_path.png'}")


if __name__ == "__main__":
    raise SystemExit(main())

"""A quadrotor through ellipsoidal obstacles by SCP, with the obstacles avoided between samples.

What it teaches: the classic first SCP problem of the tutorial literature (the quadrotor of
SCPToolbox.jl: N = 30 samples, thrust bounds, a tilt limit, ellipsoidal obstacles, converged
within 15 iterations) posed for :mod:`rgocp.sequential`, and how to make a constraint hold
*between* the samples, where a solver never looks.

The vehicle is a point mass with thrust acceleration ``a`` (m/s^2) held over each interval
(zero-order hold), ``r'' = a - g e_z``, from rest at the origin to rest at ``R_GOAL`` in
``T`` seconds, at least ``sum |a_k|^2 dt``. Convex: the exact discretisation, ``|a_k| <= a_max``,
the tilt cone ``|a_k| cos(theta_max) <= a_k,z``, and ``|v_k| <= v_max``. Nonconvex, declared as
:class:`~rgocp.sequential.NonconvexConstraint` with Jacobians: the thrust floor
``a_min - |a_k| <= 0`` and each obstacle ``1 - |H_i (r - c_i)| <= 0``.

Between samples. Under zero-order hold the velocity is affine in time on each interval, so
``|v(t)| <= v_max`` holds everywhere once it holds at the samples (a convex function of an
affine path is at most its value at an end). The obstacle rows are imposed at ``n_sub``
sub-samples per interval, spaced ``delta = dt / n_sub`` (their positions are affine in the
interval's ``r_k, v_k, a_k``), with the margin

.. math:: |H_i (s - c_i)| \\ge 1 + |H_i|_2 v_{max} \\delta / 2,

because every point of the path is within ``v_max delta / 2`` of a sub-sample, and
``|H (r - c)|`` is ``|H|_2``-Lipschitz in ``r``: so ``|H_i (r(t) - c_i)| >= 1`` at every ``t``
(the RTC idea: a speed bound turns a sampled condition into a continuous one). A dense
simulation (``solve_ivp`` at 200 points per interval) counts the crossings: 0 with these rows,
and some for the same problem with its obstacle rows at the samples only (``--samples-only``).

The same problem is also solved by a hand-written SCP in plain cvxpy (a penalised trust region
with every step taken, the textbook method), and the two are compared in a table: iterations,
time (median of several runs), cost, dense crossings. ``--plot DIR`` saves the convergence plot
and the trajectory.

Run: ``python examples/07_quadrotor_obstacles.py [--quick] [--samples-only] [--plot DIR]``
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

GRAVITY = 9.81  # m/s^2
E_Z = np.array([0.0, 0.0, 1.0])
R_GOAL = np.array([2.5, 6.0, 0.0])  # m
T = 4.0  # s
N = 30  # samples' intervals, as SCPToolbox's quadrotor
A_MIN, A_MAX = 5.0, 20.0  # thrust acceleration bounds, m/s^2
TILT = np.radians(45.0)  # largest angle of the thrust from the vertical, rad
V_MAX = 4.0  # m/s
#: Ellipsoids {r : |H (r - c)| <= 1}: centres (m) and semi-axes (m).
CENTERS = np.array([[1.0, 2.0, 0.0], [2.0, 4.5, 0.2]])
SEMI_AXES = np.array([[0.6, 0.6, 1.0], [0.5, 0.7, 0.8]])
SHAPES = np.array([np.diag(1.0 / s) for s in SEMI_AXES])  # H_i, 1/m
ITERATION_BUDGET = 15  # SCPToolbox's quadrotor converges within it


class Layout:
    """Sizes of one instance: ``N`` intervals, ``n_sub`` sub-samples per interval (1: the
    samples only)."""

    def __init__(self, N: int = N, n_sub: int = 4) -> None:
        self.N, self.n_sub = N, n_sub

    @property
    def dt(self) -> float:
        """Interval, s."""
        return T / self.N

    @property
    def delta(self) -> float:
        """Sub-sample spacing, s."""
        return self.dt / self.n_sub

    @property
    def points(self) -> int:
        """Sub-samples of the whole path, ends included."""
        return self.N * self.n_sub + 1

    @property
    def margins(self) -> np.ndarray:
        """Each obstacle's margin ``|H_i|_2 v_max delta / 2`` (0 at the samples only), m."""
        if self.n_sub == 1:
            return np.zeros(len(SHAPES))
        return np.array([np.linalg.norm(H, 2) for H in SHAPES]) * V_MAX * self.delta / 2


def sub_sample_matrices(lay: Layout) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """``S_r, S_v, S_a`` with sub-sample positions ``s = S_r r + S_v v + S_a (a - g e_z)``.

    Shapes (P, N+1), (P, N+1), (P, N) for P = :attr:`Layout.points`: sub-sample ``j`` of
    interval ``k`` is ``r_k + t v_k + t^2/2 (a_k - g e_z)`` at ``t = j delta``; the last is
    ``r_N``.
    """
    rows, ks, ts = [], [], []
    for k in range(lay.N):
        for j in range(lay.n_sub):
            rows.append(k * lay.n_sub + j)
            ks.append(k)
            ts.append(j * lay.delta)
    rows, ks, ts = np.array(rows), np.array(ks), np.array(ts)
    P = lay.points
    S_r = sp.csr_matrix((np.ones(P), (np.arange(P), np.append(ks, lay.N))), (P, lay.N + 1))
    S_v = sp.csr_matrix((ts, (rows, ks)), (P, lay.N + 1))
    S_a = sp.csr_matrix((0.5 * ts**2, (rows, ks)), (P, lay.N))
    return S_r, S_v, S_a


def obstacle_rows(s: np.ndarray, margins: np.ndarray) -> np.ndarray:
    """``1 + margin_i - |H_i (s_j - c_i)|`` (<= 0 to keep out), shape (n_obstacles * P,)."""
    return np.concatenate(
        [
            1.0 + m - np.linalg.norm((s - c) @ H.T, axis=1)
            for H, c, m in zip(SHAPES, CENTERS, margins, strict=True)
        ]
    )


def obstacle_gradients(s: np.ndarray) -> np.ndarray:
    """The gradient of each row of :func:`obstacle_rows` in its own ``s_j``, shape (n_obs P, 3)."""
    grads = []
    for H, c in zip(SHAPES, CENTERS, strict=True):
        w = (s - c) @ H.T
        grads.append(-(w @ H) / np.linalg.norm(w, axis=1, keepdims=True))
    return np.vstack(grads)


def obstacle_jacobian(s: np.ndarray) -> sp.csr_matrix:
    """The Jacobian of :func:`obstacle_rows` in ``s`` (C order), shape (n_obs P, 3 P).

    Row ``(i, j)`` depends on ``s_j`` only: columns ``3 j .. 3 j + 2``.
    """
    P = len(s)
    grads = obstacle_gradients(s)
    rows = np.repeat(np.arange(len(grads)), 3)
    cols = np.tile(np.arange(3 * P), len(SHAPES))
    return sp.csr_matrix((grads.ravel(), (rows, cols)), (len(grads), 3 * P))


def thrust_floor_jacobian(a: np.ndarray) -> sp.csr_matrix:
    """The Jacobian of ``a_min - |a_k|`` in ``a`` (C order), shape (N, 3 N)."""
    grad = -a / np.linalg.norm(a, axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(a)), 3)
    return sp.csr_matrix((grad.ravel(), (rows, np.arange(a.size))), (len(a), a.size))


def convex_part(lay: Layout):
    """The variables, the cost and the convex constraints (shared by both SCP codes)."""
    dt = lay.dt
    r = cp.Variable((lay.N + 1, 3), name="r")  # m
    v = cp.Variable((lay.N + 1, 3), name="v")  # m/s
    a = cp.Variable((lay.N, 3), name="a")  # m/s^2
    s = cp.Variable((lay.points, 3), name="s")  # m
    S_r, S_v, S_a = sub_sample_matrices(lay)
    net = a - np.tile(GRAVITY * E_Z, (lay.N, 1))
    constraints = [
        r[1:] == r[:-1] + dt * v[:-1] + 0.5 * dt**2 * net,
        v[1:] == v[:-1] + dt * net,
        r[0] == 0,
        v[0] == 0,
        r[lay.N] == R_GOAL,
        v[lay.N] == 0,
        s == S_r @ r + S_v @ v + S_a @ net,
        cp.norm(a, 2, axis=1) <= A_MAX,
        cp.norm(a, 2, axis=1) * np.cos(TILT) <= a[:, 2],
        cp.norm(v, 2, axis=1) <= V_MAX,
    ]
    cost = dt * cp.sum_squares(a)
    return (r, v, a, s), cost, constraints


def initial_guess(lay: Layout) -> dict[str, np.ndarray]:
    """The straight line at hover thrust (it crosses both obstacles)."""
    line = np.linspace(0.0, 1.0, lay.N + 1)[:, None] * R_GOAL
    S_r = sub_sample_matrices(lay)[0]
    return {
        "r": line,
        "v": np.zeros((lay.N + 1, 3)),
        "a": np.tile(GRAVITY * E_Z, (lay.N, 1)),
        "s": S_r @ line,
    }


def build(lay: Layout) -> tuple[SCPProblem, dict[str, np.ndarray]]:
    """The problem for :func:`rgocp.sequential.solve_scp` and its initial guess."""
    (r, v, a, s), cost, convex = convex_part(lay)
    margins = lay.margins
    obstacles = NonconvexConstraint(
        lambda x: obstacle_rows(x["s"], margins),
        [s],
        lambda x: obstacle_jacobian(x["s"]),
        name="obstacles",
    )
    floor = NonconvexConstraint(
        lambda x: A_MIN - np.linalg.norm(x["a"], axis=1),
        [a],
        lambda x: thrust_floor_jacobian(x["a"]),
        name="thrust_floor",
    )
    problem = SCPProblem([r, v, a, s], cost, convex, [obstacles, floor], trust_region_variables=[a])
    return problem, initial_guess(lay)


def solve_rgocp(lay: Layout):
    """rgocp's SCvx: build, solve; the result and the wall time, s."""
    start = perf_counter()
    problem, guess = build(lay)
    result = solve_scp(problem, guess, trust_radius=10.0, penalty=1e3, max_iter=50)
    return result, perf_counter() - start


def solve_handwritten(
    lay: Layout, max_iter: int = 50, tol: float = 1e-6, trust_weight: float = 1e-2
):
    """A plain SCP written in cvxpy: penalised trust region, every step taken.

    Each iteration linearises the obstacle and thrust-floor rows at the reference (Parameters,
    so the subproblem compiles once), relaxes them by virtual controls ``nu >= 0`` with an l1
    penalty ``w_nu``, adds the soft trust region ``w_tr |a - a_ref|^2``, solves, and takes the
    solution as the next reference; it stops when the cost changes by less than ``tol``
    (relative) and the true rows hold within ``tol``, the test rgocp's loop applies to its
    predicted improvement. Returns (values, iterations, history of (cost, max violation),
    seconds).

    ``trust_weight`` is the fastest of those tried (1e-3 to 1, by decades): the baseline is
    tuned, not a straw man.
    """
    start = perf_counter()
    (r, v, a, s), cost, convex = convex_part(lay)
    P, n_obs = lay.points, len(SHAPES)
    a_ref = cp.Parameter((lay.N, 3))
    # The linearisation's value and gradient at the reference, as Parameters (DPP).
    # g + d.(z - z_ref) written as (g - d.z_ref) + d.z: a Parameter times a Variable only.
    c_obs = cp.Parameter(n_obs * P)
    d_obs = cp.Parameter((n_obs * P, 3))
    c_floor = cp.Parameter(lay.N)
    d_floor = cp.Parameter((lay.N, 3))
    nu_obs = cp.Variable(n_obs * P, nonneg=True)
    nu_floor = cp.Variable(lay.N, nonneg=True)
    rows = [
        c_obs + cp.sum(cp.multiply(d_obs, cp.vstack([s] * n_obs)), axis=1) <= nu_obs,
        c_floor + cp.sum(cp.multiply(d_floor, a), axis=1) <= nu_floor,
    ]
    objective = cost + 1e3 * (cp.sum(nu_obs) + cp.sum(nu_floor))
    objective += trust_weight * cp.sum_squares(a - a_ref)
    sub = cp.Problem(cp.Minimize(objective), convex + rows)
    ref = initial_guess(lay)
    margins = lay.margins
    history: list[tuple[float, float]] = []
    for _ in range(max_iter):
        a_ref.value = ref["a"]
        d = obstacle_gradients(ref["s"])
        d_obs.value = d
        c_obs.value = obstacle_rows(ref["s"], margins) - np.sum(
            d * np.tile(ref["s"], (n_obs, 1)), 1
        )
        d = -ref["a"] / np.linalg.norm(ref["a"], axis=1, keepdims=True)
        d_floor.value = d
        c_floor.value = A_MIN - np.linalg.norm(ref["a"], axis=1) - np.sum(d * ref["a"], axis=1)
        sub.solve(solver=cp.CLARABEL)
        ref = {"r": r.value, "v": v.value, "a": a.value, "s": s.value}
        violation = max(
            0.0,
            float(obstacle_rows(ref["s"], margins).max()),
            float((A_MIN - np.linalg.norm(ref["a"], axis=1)).max()),
        )
        J = float(cost.value)
        done = bool(history) and abs(J - history[-1][0]) <= tol * abs(J) and violation <= tol
        history.append((J, violation))
        if done:
            break
    return ref, len(history), history, perf_counter() - start


def dense_crossings(a: np.ndarray, lay: Layout, per_interval: int = 200) -> tuple[int, float]:
    """Simulate ``r'' = a_k - g e_z`` (``solve_ivp``, RK45 at rtol 1e-10) from rest at 0.

    Returns
    -------
    (crossings, clearance)
        How many of the ``N per_interval`` dense points lie inside an obstacle, and the
        smallest ``|H_i (r(t) - c_i)| - 1`` over them (>= 0: outside every obstacle).
    """
    state = np.zeros(6)
    points = []
    for k in range(lay.N):
        acc = a[k] - GRAVITY * E_Z

        def field(_t, x, acc=acc):
            return np.concatenate([x[3:], acc])

        times = np.linspace(0.0, lay.dt, per_interval, endpoint=False)
        sol = solve_ivp(field, (0.0, lay.dt), state, t_eval=times, rtol=1e-10, atol=1e-12)
        points.append(sol.y[:3].T)
        state = solve_ivp(field, (0.0, lay.dt), state, rtol=1e-10, atol=1e-12).y[:, -1]
    dense = np.vstack(points)
    depth = np.stack(
        [np.linalg.norm((dense - c) @ H.T, axis=1) for H, c in zip(SHAPES, CENTERS, strict=True)]
    )
    return int(np.sum(depth.min(axis=0) < 1.0)), float(depth.min() - 1.0)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timed run each (for CI)")
    parser.add_argument(
        "--samples-only", action="store_true", help="obstacle rows at the samples only"
    )
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of each SCP")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    args = parser.parse_args(argv)

    lay = Layout(n_sub=1 if args.samples_only else 4)
    runs = 1 if args.quick else args.repeat
    ours = [solve_rgocp(lay) for _ in range(runs)]
    theirs = [solve_handwritten(lay) for _ in range(runs)]
    result = ours[-1][0]
    hand, hand_iterations, hand_history, _ = theirs[-1]
    t_ours = float(np.median([t for _, t in ours]))
    t_hand = float(np.median([t[3] for t in theirs]))
    crossings, clearance = dense_crossings(result["a"], lay)
    hand_crossings, _ = dense_crossings(hand["a"], lay)
    hand_cost = float(lay.dt * np.sum(hand["a"] ** 2))

    where = "samples only" if lay.n_sub == 1 else f"{lay.n_sub} sub-samples per interval"
    print(f"quadrotor, N = {lay.N}, T = {T} s, two ellipsoids, obstacle rows at {where}")
    print(f"margins     {np.array2string(lay.margins, precision=4)} (|H|_2 v_max delta / 2)")
    print(
        f"\n| SCP | iterations | time ms (median of {runs}) | cost m^2/s^3 | crossings | x hand |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| rgocp.sequential | {result.iterations} | {1e3 * t_ours:.0f} | {result.cost:.5f} | "
        f"{crossings} | {t_ours / t_hand:.2f} |"
    )
    print(
        f"| hand-written cvxpy | {hand_iterations} | {1e3 * t_hand:.0f} | {hand_cost:.5f} | "
        f"{hand_crossings} | 1.00 |\n"
    )
    print(f"status      {result.status}: {result.reason}")
    budget = "within" if result.iterations <= ITERATION_BUDGET else "over"
    print(f"iterations  {result.iterations}, {budget} SCPToolbox's budget of {ITERATION_BUDGET}")
    print(
        f"dense check {crossings} crossings in {lay.N * 200} simulated points, clearance "
        f"{clearance:.2e} (|H (r - c)| - 1, >= 0 outside)"
    )
    if args.plot:
        _figures(result, hand_history, lay, Path(args.plot))
    return 0 if result.success and crossings == 0 else 1


def _figures(result, hand_history, lay: Layout, out: Path) -> None:
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 3.4), layout="constrained")
    ax_cost, ax_viol = fig.subplots(1, 2)
    iters = [h.iteration for h in result.history]
    ax_cost.plot(iters, [h.cost for h in result.history], "o-", label="rgocp.sequential")
    ax_cost.plot(
        range(1, len(hand_history) + 1),
        [c for c, _ in hand_history],
        "s--",
        label="hand-written cvxpy",
    )
    ax_cost.set_xlabel("iteration")
    ax_cost.set_ylabel("cost, m^2/s^3")
    viol = [max(h.max_violation, 1e-16) for h in result.history]
    ax_viol.semilogy(iters, viol, "o-")
    ax_viol.semilogy(
        range(1, len(hand_history) + 1), [max(v, 1e-16) for _, v in hand_history], "s--"
    )
    ax_viol.set_xlabel("iteration")
    ax_viol.set_ylabel("largest nonconvex row violation")
    fig.legend(loc="outside right upper")
    fig.suptitle("Quadrotor SCP: convergence")
    fig.savefig(out / "quadrotor_convergence.png", dpi=110)

    fig = Figure(figsize=(5, 6), layout="constrained")
    ax = fig.subplots()
    for c, axes in zip(CENTERS, SEMI_AXES, strict=True):
        ax.add_patch(Ellipse(c[:2], 2 * axes[0], 2 * axes[1], color="tab:red", alpha=0.3))
    ax.plot(*result["s"][:, :2].T, "-", lw=1, label="sub-samples")
    ax.plot(*result["r"][:, :2].T, "o", ms=3, label="samples")
    ax.plot([0, R_GOAL[0]], [0, R_GOAL[1]], "--", color="0.5", label="initial guess")
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_aspect("equal")
    ax.set_title("Quadrotor path (obstacles at z = 0 sections)")
    fig.legend(loc="outside lower center", ncols=3)
    fig.savefig(out / "quadrotor_path.png", dpi=110)
    print(f"wrote       {out / 'quadrotor_convergence.png'}, {out / 'quadrotor_path.png'}")


if __name__ == "__main__":
    raise SystemExit(main())

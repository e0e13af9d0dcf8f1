"""Sequential convex programming from scratch with rgocp's generic engine.

What it teaches: how to pose a nonconvex optimal control problem for :mod:`rgocp.sequential`.
A 2-D double integrator (point mass, SI units) flies from rest at the origin to rest at
(10, 0) m in T = N dt seconds, at least control effort sum |u_k|^2 dt, around a circular keep-out
zone. The dynamics, boundary conditions and cost are convex and written directly in cvxpy; the
keep-out constraint ``r^2 - |p_k - c|^2 <= 0`` is not, and is declared as a
:class:`~rgocp.sequential.NonconvexConstraint` with its Jacobian. The engine then

- linearises it at the current reference trajectory (the subproblem is built once, with cvxpy
  Parameters, and only re-solved),
- adds a virtual control ``nu >= 0`` with an exact l1 penalty, so the straight-line initial
  guess, which crosses the zone, still gives a feasible subproblem,
- bounds the control step by a trust region and accepts or rejects each step on the ratio of
  actual to predicted improvement of the penalised cost (SCvx).

Two rules of the loop a user meets here: the first step from a guess that violates the convex
constraints (this straight line is dynamically consistent, but a guess need not be) is taken
without a ratio test (first-step restoration); and the run stops as soon as the predicted
improvement falls within ``cost_tol``, so a start that is already optimal costs one subproblem.
A Jacobian returned as a scipy sparse matrix makes the engine keep only its nonzeros as
Parameters (the fast form, detected automatically; ``sparsity=`` fixes the pattern explicitly).

Constraints at the samples only are not enough: between two samples the point mass flies a
parabola, and the optimum, which grazes the zone at its samples, cuts the disk between them (by
about 6 cm here; ``--naive`` shows it). The fix is the idea of the paper's reachable temporal
coverage: with a speed bound ``|v| <= V_MAX`` (convex, and enough at the samples: under a
constant control the velocity is affine in time, so its norm is largest at an end), any point
of the path within a sub-interval of length ``s`` lies within ``V_MAX s / 2`` of one of its two
ends. So the keep-out is imposed at ``S`` sub-samples per interval (points affine in the
sample's position, velocity and control), on the disk grown by ``V_MAX s / 2``, ``s = dt / S``:
the whole continuous path then avoids the zone, which the script checks by dense simulation.

The iteration history is printed as a table; ``--plot DIR`` saves the convergence plot and the
trajectory.

Run: ``python examples/01_scp_from_scratch.py [--quick] [--naive] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from rgocp.sequential import NonconvexConstraint, SCPProblem, solve_scp

GOAL = np.array([10.0, 0.0])  # m
CENTER = np.array([5.0, 0.2])  # m, slightly above the straight line: the path goes below
RADIUS = 2.0  # m
V_MAX = 4.0  # m/s, speed bound (the unconstrained optimum peaks near 3.2 m/s)
SUB_SAMPLES = 8  # keep-out points per interval


def build(
    N: int, dt: float, sub_samples: int = SUB_SAMPLES, naive: bool = False
) -> tuple[SCPProblem, dict[str, np.ndarray]]:
    """The SCP problem and a straight-line initial guess (infeasible for the keep-out zone).

    ``naive``: the keep-out at the samples only, radius ``RADIUS`` (the path may cut the disk
    between samples); else at ``sub_samples`` points per interval on the disk grown by the
    margin ``V_MAX dt / (2 sub_samples)`` that covers the path between them.
    """
    p = cp.Variable((N + 1, 2), name="p")  # positions, m
    v = cp.Variable((N + 1, 2), name="v")  # velocities, m/s
    u = cp.Variable((N, 2), name="u")  # accelerations, m/s^2
    convex = [
        # Exact discretisation of p'' = u under a control held over each step.
        p[1:] == p[:-1] + dt * v[:-1] + 0.5 * dt**2 * u,
        v[1:] == v[:-1] + dt * u,
        p[0] == 0,
        v[0] == 0,
        p[N] == GOAL,
        v[N] == 0,
    ]
    if naive:
        points, radius = p, RADIUS
    else:
        # q_(k, j) = p_k + tau_j v_k + tau_j^2 u_k / 2, the exact position at t_k + tau_j, is
        # affine in the variables: a variable tied to them by equalities keeps the one
        # nonconvex constraint on points, as at the samples.
        S = sub_samples
        tau = dt * np.arange(S) / S  # s
        points = cp.Variable((N * S + 1, 2), name="q")
        inner = [
            points[j::S][:N] == p[:-1] + tau[j] * v[:-1] + 0.5 * tau[j] ** 2 * u for j in range(S)
        ]
        convex += [*inner, points[N * S] == p[N], cp.norm(v, 2, axis=1) <= V_MAX]
        radius = RADIUS + V_MAX * dt / (2 * S)
    name = points.name()
    count = points.shape[0]

    def keep_out(values):
        return radius**2 - np.sum((values[name] - CENTER) ** 2, axis=1)

    rows = np.repeat(np.arange(count), 2)  # row k depends on point k only: columns 2k, 2k + 1
    columns = np.arange(2 * count)

    def keep_out_jacobian(values):
        # d/dq_k (r^2 - |q_k - c|^2) = -2 (q_k - c). Returned as a scipy sparse matrix, so the
        # engine keeps one Parameter per structural nonzero (the fast form) instead of a dense
        # (count) x 2(count) Parameter block.
        gradient = -2.0 * (values[name] - CENTER)
        return sp.csr_matrix((gradient.ravel(), (rows, columns)), shape=(count, 2 * count))

    constraint = NonconvexConstraint(keep_out, [points], keep_out_jacobian, name="keep_out")
    variables = [p, v, u] if naive else [p, v, u, points]
    problem = SCPProblem(
        variables,
        dt * cp.sum_squares(u),
        convex,
        [constraint],
        trust_region_variables=[u],
    )
    s = np.linspace(0.0, 1.0, N + 1)[:, None]
    guess = {"p": s * GOAL, "v": np.zeros((N + 1, 2)), "u": np.zeros((N, 2))}
    if not naive:
        guess[name] = np.linspace(0.0, 1.0, count)[:, None] * GOAL
    return problem, guess


def dense_path(p: np.ndarray, v: np.ndarray, u: np.ndarray, dt: float, per_step: int = 200):
    """Positions (N per_step + 1, 2) of the exact flight under the piecewise-constant controls."""
    tau = dt * np.arange(per_step) / per_step
    inside = p[:-1, None] + tau[:, None] * v[:-1, None] + 0.5 * tau[:, None] ** 2 * u[:, None]
    return np.vstack([inside.reshape(-1, 2), p[-1:]])


def print_history(history) -> None:
    """One row per convex subproblem."""
    print(
        f"{'iter':>4} {'cost':>10} {'penalised':>10} {'ratio':>7} {'acc':>3} {'step':>9} "
        f"{'trust':>8} {'|nu|_1':>9} {'max viol':>9}"
    )
    for h in history:
        ratio = "-" if np.isnan(h.ratio) else f"{h.ratio:.3f}"
        print(
            f"{h.iteration:>4} {h.cost:>10.4f} {h.penalized_cost:>10.4f} {ratio:>7} "
            f"{'yes' if h.accepted else 'no':>3} {h.step_norm:>9.2e} {h.trust_radius:>8.3g} "
            f"{h.virtual_control_norm:>9.2e} {h.max_violation:>9.2e}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller problem (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    parser.add_argument(
        "--naive", action="store_true", help="keep-out at the samples only (cuts the disk)"
    )
    args = parser.parse_args(argv)

    N = 15 if args.quick else 40
    dt = 5.0 / N  # s, a 5 s manoeuvre either way
    problem, guess = build(N, dt, naive=args.naive)
    result = solve_scp(problem, guess, trust_radius=5.0, penalty=1e3)

    form = (
        "keep-out at the samples only"
        if args.naive
        else f"keep-out at {SUB_SAMPLES} sub-samples per interval, margin "
        f"{100 * V_MAX * dt / (2 * SUB_SAMPLES):.2f} cm, speed <= {V_MAX:g} m/s"
    )
    print(f"2-D double integrator, N = {N}, dt = {dt:.3f} s, keep-out radius {RADIUS} m ({form})")
    print_history(result.history)
    clearance = np.linalg.norm(result["p"] - CENTER, axis=1).min() - RADIUS
    path = dense_path(result["p"], result["v"], result["u"], dt)
    between = np.linalg.norm(path - CENTER, axis=1).min() - RADIUS
    print(
        "note        ratio ~1 and every step accepted: r^2 - |p - c|^2 is concave in p, so its "
        "linearisation is conservative\n            and the virtual control only absorbs the "
        "initial guess's violation (iteration 1)"
    )
    print(f"status      {result.status}: {result.reason}")
    print(f"cost        {result.cost:.6f} m^2/s^3 after {result.iterations} subproblems")
    print(f"clearance   {clearance:.2e} m at the samples")
    verdict = "avoided between the samples too" if between >= -1e-6 else "CUT between the samples"
    print(
        f"dense       {between:.2e} m over 200 points per interval of the exact flight: {verdict}"
    )
    print(
        f"time        {1e3 * result.setup:.1f} ms to build the subproblem once, "
        f"{1e3 * result.timings.total:.1f} ms for the iterations"
    )
    if (args.plot or args.show) and result.history:
        margin = 0.0 if args.naive else V_MAX * dt / (2 * SUB_SAMPLES)
        _figures(result, path, margin, args.plot, args.show)
    return 0 if result.success and between >= -1e-6 else 1


def _figures(result, path: np.ndarray, margin: float, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")  # a script's choice; the library itself never switches backends
    import matplotlib.pyplot as plt

    from rgocp.plot import plot_scp_history

    axes = plot_scp_history(result.history)
    fig_path, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    angle = np.linspace(0, 2 * np.pi, 400)
    circle = np.column_stack([np.cos(angle), np.sin(angle)])
    ax.fill(*(CENTER + RADIUS * circle).T, color="tab:red", alpha=0.25, label="keep-out zone")
    if margin > 0:
        ax.plot(
            *(CENTER + (RADIUS + margin) * circle).T,
            "--",
            color="tab:red",
            linewidth=0.8,
            label=f"zone grown by the margin {100 * margin:.1f} cm (sub-samples kept out of it)",
        )
    ax.plot(*path.T, "-", color="tab:blue", linewidth=1.0, label="exact flight between samples")
    ax.plot(*result["p"].T, "o", color="tab:blue", markersize=3, label="SCP solution (samples)")
    ax.plot([0, GOAL[0]], [0, GOAL[1]], "--", color="0.5", label="initial guess")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    fig_path.legend(loc="outside lower center", ncols=2, fontsize=8)
    ax.set_title("Double integrator around a keep-out zone (minimum effort, 5 s)", fontsize=10)
    if directory:
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        for fig, name in ((axes[0].figure, "scp_convergence.png"), (fig_path, "trajectory.png")):
            fig.savefig(out / name, dpi=150)
            print(f"wrote       {out / name}")
    if show:
        plt.show()
    plt.close("all")


if __name__ == "__main__":
    raise SystemExit(main())

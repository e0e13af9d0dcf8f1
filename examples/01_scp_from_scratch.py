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

The iteration history is printed as a table; ``--plot DIR`` saves the convergence plot and the
trajectory.

Run: ``python examples/01_scp_from_scratch.py [--quick] [--plot DIR] [--show]``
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


def build(N: int, dt: float) -> tuple[SCPProblem, dict[str, np.ndarray]]:
    """The SCP problem and a straight-line initial guess (infeasible for the keep-out zone)."""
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

    def keep_out(values):
        return RADIUS**2 - np.sum((values["p"] - CENTER) ** 2, axis=1)

    rows = np.repeat(np.arange(N + 1), 2)  # row k depends on p_k only: columns 2k, 2k + 1
    columns = np.arange(2 * (N + 1))

    def keep_out_jacobian(values):
        # d/dp_k (r^2 - |p_k - c|^2) = -2 (p_k - c). Returned as a scipy sparse matrix, so the
        # engine keeps one Parameter per structural nonzero (the fast form) instead of a dense
        # (N+1) x 2(N+1) Parameter block.
        gradient = -2.0 * (values["p"] - CENTER)
        return sp.csr_matrix((gradient.ravel(), (rows, columns)), shape=(N + 1, 2 * (N + 1)))

    constraint = NonconvexConstraint(keep_out, [p], keep_out_jacobian, name="keep_out")
    problem = SCPProblem(
        [p, v, u],
        dt * cp.sum_squares(u),
        convex,
        [constraint],
        trust_region_variables=[u],
    )
    s = np.linspace(0.0, 1.0, N + 1)[:, None]
    guess = {"p": s * GOAL, "v": np.zeros((N + 1, 2)), "u": np.zeros((N, 2))}
    return problem, guess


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
    args = parser.parse_args(argv)

    N = 15 if args.quick else 40
    dt = 5.0 / N  # s, a 5 s manoeuvre either way
    problem, guess = build(N, dt)
    result = solve_scp(problem, guess, trust_radius=5.0, penalty=1e3)

    print(f"2-D double integrator, N = {N}, dt = {dt:.3f} s, keep-out radius {RADIUS} m")
    print_history(result.history)
    clearance = np.linalg.norm(result["p"] - CENTER, axis=1).min() - RADIUS
    print(
        "note        ratio ~1 and every step accepted: r^2 - |p - c|^2 is concave in p, so its "
        "linearisation is conservative\n            and the virtual control only absorbs the "
        "initial guess's violation (iteration 1)"
    )
    print(f"status      {result.status}: {result.reason}")
    print(f"cost        {result.cost:.6f} m^2/s^3 after {result.iterations} subproblems")
    print(f"clearance   {clearance:.2e} m (>= 0 at every sample: the zone is avoided)")
    print(
        f"time        {1e3 * result.setup:.1f} ms to build the subproblem once, "
        f"{1e3 * result.timings.total:.1f} ms for the iterations"
    )
    if (args.plot or args.show) and result.history:
        _figures(result, args.plot, args.show)
    return 0 if result.success else 1


def _figures(result, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rgocp.plot import plot_scp_history

    axes = plot_scp_history(result.history)
    fig_path, ax = plt.subplots(figsize=(7, 4))
    angle = np.linspace(0, 2 * np.pi, 200)
    ax.fill(
        CENTER[0] + RADIUS * np.cos(angle),
        CENTER[1] + RADIUS * np.sin(angle),
        color="tab:red",
        alpha=0.25,
        label="keep-out zone",
    )
    ax.plot(*result["p"].T, "o-", markersize=3, label="SCP solution (samples)")
    ax.plot([0, GOAL[0]], [0, GOAL[1]], "--", color="0.5", label="initial guess")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title("Double integrator around a keep-out zone")
    if directory:
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        for fig, name in ((axes[0].figure, "scp_convergence.png"), (fig_path, "trajectory.png")):
            fig.tight_layout()
            fig.savefig(out / name, dpi=110, bbox_inches="tight")
            print(f"wrote       {out / name}")
    if show:
        plt.show()
    plt.close("all")


if __name__ == "__main__":
    raise SystemExit(main())

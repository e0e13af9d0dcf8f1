"""A nonlinear chaser: the paper's interception with quadratic drag, solved by SCP, then checked.

What it teaches: RG-OCP for dynamics given as a plain Python callable, and what is (and is not)
guaranteed then. The chaser is a 32 kg point mass with quadratic drag,

    p' = v,    v' = u / m - c |v| v,    c = 0.05 1/m,

wrapped in :class:`rgocp.dynamics.Dynamics` (RK4 under zero-order-hold controls, with the exact
Jacobian given). ``rgocp.ocp.solve(problem, method="scp")`` linearises the sampled rollouts
``x_j = F(x0, u* + R_delta s_j)`` around each iterate and solves a convex subproblem per
iteration. The velocity limit is v_max = 0.4 m/s: with the paper's 0.25 m/s the first-order
padding of the sampled set (below) makes the problem infeasible.

The certificate is then checked by simulation. For each target vertex y_i the solution gives
convex weights Lambda_ij with y_i = sum_j Lambda_ij x_j(T_f); the witness control
u_i = sum_j Lambda_ij (u* + R_delta s_j) lies in the control set, and for linear dynamics it
would reach y_i exactly. Here it is simulated with scipy's solve_ivp and the endpoint error is
reported.

Honest limits. For nonlinear dynamics the hull of sampled endpoints is only approximately
reachable: a convex combination of controls does not give the convex combination of endpoints,
which is what the witness error measures. The padding that protects the limits between samples
of the control set is *estimated* from the sensitivities at the samples (``certified = False``
below) unless Lipschitz bounds of f are passed as ``RGOCP(lipschitz=(l_x, l_u))`` (see
``src/reach/rollouts.py``).

Run: ``python examples/04_nonlinear_drag.py [--quick] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp

from rgocp import scenario
from rgocp.dynamics import Dynamics
from rgocp.ocp import solve
from rgocp.reach import rollouts

MASS = 32.0  # kg
DRAG = 0.05  # 1/m: v' = u / m - DRAG |v| v
V_MAX = 0.4  # m/s


def drag_field(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """f(x, u) on a batch: x (B, 6) = [p, v], u (B, 3) -> (B, 6)."""
    v = x[:, 3:]
    speed = np.linalg.norm(v, axis=1, keepdims=True)
    return np.concatenate([v, u / MASS - DRAG * speed * v], axis=1)


def drag_jacobian(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(df/dx (B, 6, 6), df/du (B, 6, 3)); d(|v| v)/dv = |v| I + v v^T / |v| (0 at v = 0)."""
    batch = x.shape[0]
    v = x[:, 3:]
    speed = np.linalg.norm(v, axis=1)
    outer = np.einsum("bi,bj->bij", v, v) / np.where(speed > 0, speed, 1.0)[:, None, None]
    Fx = np.zeros((batch, 6, 6))
    Fx[:, :3, 3:] = np.eye(3)
    Fx[:, 3:, 3:] = -DRAG * (speed[:, None, None] * np.eye(3) + outer)
    Fu = np.zeros((batch, 6, 3))
    Fu[:, 3:, :] = np.eye(3) / MASS
    return Fx, Fu


def simulate(x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Independent check: solve_ivp interval by interval (controls held), final state (6,)."""
    x = np.array(x0, dtype=float)
    for u_k in u:
        sol = solve_ivp(
            lambda _t, s, a=u_k: drag_field(s[None], a[None])[0],
            (0.0, dt),
            x,
            rtol=1e-10,
            atol=1e-12,
        )
        x = sol.y[:, -1]
    return x


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer target samples (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    args = parser.parse_args(argv)

    config = scenario.load("paper")
    if args.quick:
        config["target"]["samples"] = 300
    tube, paper_problem = scenario.build(config)
    dynamics = Dynamics(
        drag_field,
        6,
        3,
        drag_jacobian,
        vectorized=True,
        position_indices=[0, 1, 2],
        velocity_indices=[3, 4, 5],
    )
    problem = dataclasses.replace(paper_problem, dynamics=dynamics, v_max=V_MAX)
    result = solve(problem, method="scp")

    print(f"Quadratic drag c = {DRAG} 1/m, chaser {MASS:g} kg, v_max = {V_MAX} m/s, SCP")
    print(f"status      {result.status}: {result.reason}")
    if not result.success:
        return 1
    print(
        f"SCP         {result.iterations} iterations, {result.timings_ms['total']:.0f} ms; "
        f"R_delta {result.R_delta:.6f} N, cost {result.cost:.6f}"
    )
    sampled = rollouts(
        dynamics, problem.x0, result.u_nominal, result.R_delta, result.directions, problem.dt
    )
    print(
        f"padding     {sampled.pad[-1]:.2e} m at T_f, certified: {sampled.certified} "
        "(estimated from sensitivities; pass RGOCP(lipschitz=...) to certify)"
    )

    # The witness controls, one per target vertex, simulated independently.
    s = result.directions
    offsets = result.Lambda @ s  # (V, 3): sum_j Lambda_ij s_j, inside the unit ball
    errors = []
    for vertex, offset in zip(problem.target_vertices, offsets, strict=True):
        u = result.u_nominal + result.R_delta * offset
        end = simulate(problem.x0, u, problem.dt)
        errors.append(np.linalg.norm(end[:3] - vertex))
    errors = np.array(errors)
    rk4_error = np.linalg.norm(
        simulate(problem.x0, result.u_nominal, problem.dt)[:3] - result.x_nominal[-1, :3]
    )
    spread = np.ptp(problem.target_vertices, axis=0).max()
    print(
        f"witnesses   |offset| <= {np.linalg.norm(offsets, axis=1).max():.3f} (in the unit "
        f"ball), endpoint error vs the {len(errors)} target vertices:"
    )
    print(
        f"            max {errors.max():.2e} m, mean {errors.mean():.2e} m "
        f"(target extent {spread:.2f} m; RK4 vs solve_ivp on the nominal {rk4_error:.1e} m)"
    )
    print(
        f"note        nonzero because the dynamics are nonlinear (the hull of sampled endpoints "
        f"is only approximately\n            reachable); within the estimated padding "
        f"{sampled.pad[-1]:.2e} m: {bool(errors.max() <= sampled.pad[-1])}"
    )
    if args.plot or args.show:
        _figures(tube, problem, result, args.plot, args.show)
    return 0


def _figures(tube, problem, result, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rgocp.plot import save_figures

    if directory:
        for path in save_figures(directory, tube, problem, result):
            print(f"wrote       {path}")
    if show:
        plt.show()


if __name__ == "__main__":
    raise SystemExit(main())

"""A nonlinear chaser: the paper's interception with quadratic drag, certified by the SCP.

What it teaches: RG-OCP for nonlinear dynamics, and what is guaranteed then. The chaser is a
32 kg point mass with quadratic drag,

    p' = v,    v' = u / m - c |v| v,    c = 0.05 1/m,

the model :class:`rgocp.dynamics.QuadraticDrag` (RK4 under zero-order-hold controls, closed-form
Jacobian and second-derivative bounds). ``rgocp.ocp.solve`` picks the *certified* SCP for it
(the built-in scenario ``drag`` is the same problem): with ``G`` the offset Jacobian of the end
positions at ``u*`` and ``K`` a certified bound of the endpoint map's second derivative (discrete
Gronwall on RK4, :mod:`rgocp.reach.nonlinear_bounds`), every target vertex ``y`` meets
``|G^+ (y - E(0))| + |G^+|_2 K R^2 / 2 <= R``, so by Brouwer's fixed-point theorem some constant
offset ``|s| <= 1`` reaches it; the velocity limits hold for the whole set with the same ``K``.
The velocity limit is v_max = 0.4 m/s.

The certificate is then checked independently: the witness offset of every vertex is found by
Newton's method on the endpoint map simulated by scipy's solve_ivp, and its norm (<= 1) and
endpoint residual are printed (every vertex in one batch of simulations: one ODE system of all
the probes, so the check takes a fraction of a second). ``formulation="sampled"`` gives the
paper's sampled problem instead (uncertified, the IPOPT baseline's formulation), for comparison.

Run: ``python examples/04_nonlinear_drag.py [--quick] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp

from rgocp import scenario
from rgocp.ocp import solve

MASS = 32.0  # kg
DRAG = 0.05  # 1/m: v' = u / m - DRAG |v| v
V_MAX = 0.4  # m/s


def drag_field(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """f(x, u) on a batch: x (B, 6) = [p, v], u (B, 3) -> (B, 6)."""
    v = x[:, 3:]
    speed = np.linalg.norm(v, axis=1, keepdims=True)
    return np.concatenate([v, u / MASS - DRAG * speed * v], axis=1)


def simulate(x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Independent check: final states (B, 6) of B chasers from ``x0`` under controls u (B, N, 3).

    solve_ivp interval by interval (controls held), all B trajectories as one ODE system, so
    that a Newton step for every target vertex at once is a single batch of simulations.
    """
    u = np.asarray(u, dtype=float)
    x = np.tile(np.asarray(x0, dtype=float), (len(u), 1))
    for k in range(u.shape[1]):
        a = u[:, k]
        sol = solve_ivp(
            lambda _t, s, a=a: drag_field(s.reshape(-1, 6), a).ravel(),
            (0.0, dt),
            x.ravel(),
            rtol=1e-10,
            atol=1e-12,
        )
        x = sol.y[:, -1].reshape(-1, 6)
    return x


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer target samples (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    args = parser.parse_args(argv)

    config = scenario.load("drag")
    if args.quick:
        config["target"]["samples"] = 300
    tube, problem = scenario.build(config)
    result = solve(problem, method="scp")
    print(f"Quadratic drag c = {DRAG} 1/m, chaser {MASS:g} kg, v_max = {V_MAX} m/s, SCP")
    print(f"status      {result.status}: {result.reason}")
    if not result.success:
        return 1
    print(
        f"SCP         {result.iterations} iterations, {result.timings_ms['total']:.0f} ms "
        f"(build {result.timings_ms['build']:.0f} ms); R_delta {result.R_delta:.6f} N, cost "
        f"{result.cost:.6f}, certified: {result.certified}"
    )
    sampled = solve(problem, method="scp", formulation="sampled")
    print(
        f"sampled     cost {sampled.cost:.6f} (uncertified paper formulation): the certificate "
        f"costs {(result.cost - sampled.cost) / sampled.cost:+.2%}"
    )
    # Independent witnesses: Newton on the solve_ivp endpoint map, every target vertex at once.
    offsets, residuals = witnesses(problem, result.u_nominal, result.R_delta)
    norms = np.linalg.norm(offsets, axis=1)
    print(
        f"witnesses   Newton on solve_ivp: |s| <= {max(norms):.4f} (must be <= 1), endpoint "
        f"residual <= {max(residuals):.1e} m over the {len(norms)} target vertices"
    )
    if args.plot or args.show:
        _figures(tube, problem, result, args.plot, args.show)
    return 0 if max(norms) <= 1.0 else 1


def witnesses(problem, u, R, h=1e-6, tol=1e-9):
    """For every target vertex y, the constant offset s with simulated endpoint y (Newton with
    central differences, all vertices in one batch); returns s (V, 3) and the misses (V,), m."""
    targets = np.asarray(problem.target_vertices, dtype=float)
    s = np.zeros((len(targets), 3))
    steps = np.vstack([np.zeros(3), h * np.eye(3), -h * np.eye(3)])  # (7, 3) probes around s
    for _ in range(8):
        probes = s[:, None, :] + steps[None]  # (V, 7, 3)
        controls = u[None, None] + R * probes[..., None, :]  # (V, 7, N, 3)
        ends = simulate(problem.x0, controls.reshape(-1, *u.shape), problem.dt)[:, :3]
        ends = ends.reshape(len(targets), 7, 3)
        miss = ends[:, 0] - targets
        if np.linalg.norm(miss, axis=1).max() < tol:
            break
        jacobian = np.transpose(ends[:, 1:4] - ends[:, 4:7], (0, 2, 1)) / (2 * h)  # (V, 3, 3)
        s = s - np.linalg.solve(jacobian, miss[..., None])[..., 0]
    else:
        controls = u[None] + R * s[:, None, :]
        miss = simulate(problem.x0, controls, problem.dt)[:, :3] - targets
    return s, np.linalg.norm(miss, axis=1)


def _figures(tube, problem, result, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")  # a script's choice; the library itself never switches backends
    import matplotlib.pyplot as plt

    from rgocp.plot import plot_interception, save_figures

    if directory:
        for path in save_figures(directory, tube, problem, result):
            print(f"wrote       {path}")
    if show:  # a pyplot figure, so that it opens; rgocp draws into the axes it is given
        fig = plt.figure(figsize=(7, 6), layout="constrained")
        plot_interception(tube, problem, result, fig.add_subplot(projection="3d"))
        plt.show()


if __name__ == "__main__":
    raise SystemExit(main())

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
endpoint residual are printed. ``formulation="sampled"`` gives the paper's sampled problem
instead (uncertified, the IPOPT baseline's formulation), for comparison.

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
    # Independent witnesses: Newton on the solve_ivp endpoint map, for every target vertex.
    norms, residuals = [], []
    for y in problem.target_vertices:
        s, residual = witness(problem, result.u_nominal, result.R_delta, y)
        norms.append(np.linalg.norm(s))
        residuals.append(residual)
    print(
        f"witnesses   Newton on solve_ivp: |s| <= {max(norms):.4f} (must be <= 1), endpoint "
        f"residual <= {max(residuals):.1e} m over the {len(norms)} target vertices"
    )
    if args.plot or args.show:
        _figures(tube, problem, result, args.plot, args.show)
    return 0 if max(norms) <= 1.0 else 1


def witness(problem, u, R, y, h=1e-6):
    """The constant offset s with simulated endpoint y, by Newton with central differences."""
    s = np.zeros(3)
    for _ in range(8):
        probes = np.vstack([s, s + h * np.eye(3), s - h * np.eye(3)])
        ends = np.array([simulate(problem.x0, u + R * q, problem.dt)[:3] for q in probes])
        miss = ends[0] - y
        if np.linalg.norm(miss) < 1e-9:
            return s, float(np.linalg.norm(miss))
        s = s - np.linalg.solve((ends[1:4] - ends[4:7]).T / (2 * h), miss)
    return s, float(np.linalg.norm(simulate(problem.x0, u + R * s, problem.dt)[:3] - y))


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

"""Using rgocp from your own code: your dynamics, your target set, your settings.

What it teaches: the smallest complete use of the library without any built-in scenario.

- Dynamics: any ``f(x, u)``; here a 3-D point mass with linear damping (an air-bearing robot on a
  test bed, say), ``v' = u / m - k v``, given as a callable to :class:`rgocp.dynamics.Dynamics`
  with no Jacobian (central finite differences are used). Written for a batch of states and
  declared ``vectorized=True``, it is called a few hundred times on arrays instead of half a
  million times on single states: the difference between 0.3 s and 15 s here.
- Target: any convex polytope given by its vertices; here a box region of half-size 0.1 m (a
  docking window) around a point 3 m away.
- Settings: the SCP's own (``scp={...}``, the fields of :class:`rgocp.sequential.SCPSettings`)
  and the solver's (``options={...}``); here a larger initial trust radius when
  ``--trust-radius`` is given. The subproblems of a nonlinear chaser are assembled for Clarabel
  directly (no cvxpy compilation), so Clarabel is the solver.

The damping is linear, but rgocp cannot know that of a callable: it uses SCP (``method="auto"``
would too), in its sampled formulation (no second-derivative bound is known for a bare
callable, so the answer is not certified), whose linearisation is then exact. The first
iteration only cleans up the convex start's residue at the solver's accuracy, the second finds
nothing left to improve (2 iterations).

It then reads every field of the :class:`rgocp.ocp.RGOCPResult`.

Run: ``python examples/05_own_problem.py [--quick] [--trust-radius R] [--plot DIR]``
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence

import numpy as np

from rgocp.dynamics import Dynamics
from rgocp.geometry import Polytope
from rgocp.ocp import RGOCP, solve

MASS, DAMPING = 10.0, 0.02  # kg, 1/s
WINDOW_CENTRE = np.array([3.0, 1.0, 0.5])  # m
WINDOW_HALF = 0.1  # m


def damped_point_mass(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x = [p, v] (B, 6), u (B, 3) force in N -> x' (B, 6), for a batch of B states."""
    v = x[..., 3:]
    return np.concatenate([v, u / MASS - DAMPING * v], axis=-1)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter horizon (for CI)")
    parser.add_argument("--trust-radius", type=float, help="initial SCP trust radius, N")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR (no target tube here)")
    args = parser.parse_args(argv)

    dynamics = Dynamics(
        damped_point_mass,
        6,
        3,
        vectorized=True,
        position_indices=[0, 1, 2],
        velocity_indices=[3, 4, 5],
    )
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    window = Polytope.from_vertices(WINDOW_CENTRE + WINDOW_HALF * corners)
    N = 10 if args.quick else 20
    problem = RGOCP(
        dynamics=dynamics,
        x0=np.zeros(6),
        N=N,
        dt=2.0,  # s
        u_max=0.2,  # N per component
        target_vertices=window.vertices,
        nominal_endpoint=WINDOW_CENTRE,
        delta_nom=0.01,  # m
        directions=24,
        v_max=0.5,  # m/s
    )
    scp = {} if args.trust_radius is None else {"trust_radius": args.trust_radius}
    result = solve(problem, method="scp", scp=scp, options={"tol_gap_rel": 1e-9})

    print(f"Own problem: damped point mass, box window of {2 * WINDOW_HALF} m at {WINDOW_CENTRE}")
    print(f"status      {result.status} (success={result.success}): {result.reason}")
    print(f"method      {result.method}, backend {result.backend}, {result.iterations} solves")
    if result.success:
        print(f"R_delta     {result.R_delta:.6f} N")
        print(f"cost        {result.cost:.6f}")
        print(
            f"u_nominal   shape {result.u_nominal.shape}, "
            f"max |u*| + R_delta = {np.abs(result.u_nominal).max() + result.R_delta:.4f} N "
            f"(limit {problem.u_max})"
        )
        print(
            f"x_nominal   shape {result.x_nominal.shape}, ends at "
            f"{np.array2string(result.x_nominal[-1, :3], precision=4)} m"
        )
        print(f"directions  shape {result.directions.shape}; rollouts {result.rollouts.shape}")
        reached = result.Lambda @ result.rollouts[:, -1, :3]
        print(
            f"Lambda      shape {result.Lambda.shape}; Lambda @ endpoints reproduces the window "
            f"vertices within {np.abs(reached - problem.target_vertices).max():.1e} m"
        )
        print(f"history     {len(result.history)} SCP iterations")
        print(f"timings     {', '.join(f'{k} {v:.1f} ms' for k, v in result.timings_ms.items())}")
    if args.plot:
        from rgocp.plot import save_figures  # Figure objects: no backend to choose

        for path in save_figures(args.plot, None, problem, result):
            print(f"wrote       {path}")
    return 0 if result.success else 1


if __name__ == "__main__":
    raise SystemExit(main())

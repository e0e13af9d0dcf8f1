"""The quadrotor of example 07 in OpenSCvx, side by side with rgocp and the hand-written SCP.

What it teaches: how the same problem reads in OpenSCvx (a JAX-based successive convexification
library: symbolic states and controls, dynamics as a dictionary, continuous-time constraints by
its CTCS augmentation), and what its ahead-of-time compilation costs against one solve. Optional:
without the ``openscvx`` extra (``pip install rgocp[openscvx]``, which pulls JAX) it says so and
exits cleanly.

The problem is example 07's, with its constants: from rest at the origin to rest at ``R_GOAL`` in
``T = 4 s``, ``N = 30`` intervals, thrust acceleration held over each interval (OpenSCvx's
``"ZOH"`` parameterisation), ``|a| <= a_max``, the tilt cone, ``|v| <= v_max`` and the thrust
floor ``|a| >= a_min`` at the nodes, and the two ellipsoidal obstacles kept out in continuous time
by OpenSCvx's CTCS (an integrated violation state) instead of example 07's sub-sample rows. The
cost ``sum |a_k|^2 dt`` is OpenSCvx's minimised final value of a state whose rate is ``|a|^2``.
Every SCP is checked by example 07's dense simulation, each held ``a_k`` over its own interval:
OpenSCvx dilates time per interval, so its nodes are not evenly spaced even with ``T`` fixed.
OpenSCvx runs on its defaults but for ``float64``: no tuning. With them its CTCS accepts an
integrated violation up to ``licq_max = 1e-4``, and the path enters the first obstacle (the table's
crossings); ``licq_max = 1e-8`` was tried and still crossed (190 of 6000 points).

Times: OpenSCvx's ``initialize()`` (JAX tracing and compilation, once per problem) is reported
apart from its ``solve()``; its solve time is the median of ``--repeat`` solves of the compiled
problem from the same guess (``reset()`` in between). The rgocp and hand-written times are example
07's (build and solve, median of ``--repeat``).

Run: ``python examples/10_quadrotor_openscvx.py [--quick] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Sequence
from pathlib import Path
from time import perf_counter

import numpy as np


def _quadrotor():
    """Example 07, loaded from its file (examples are scripts, not a package)."""
    path = Path(__file__).resolve().parent / "07_quadrotor_obstacles.py"
    spec = importlib.util.spec_from_file_location("quadrotor_07", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_openscvx(ox, q):
    """The quadrotor of example 07 (module ``q``) as an ``openscvx.Problem``."""
    nodes = q.N + 1
    position = ox.State("position", shape=(3,))
    position.min, position.max = -20.0 * np.ones(3), 20.0 * np.ones(3)
    position.initial, position.final = np.zeros(3), q.R_GOAL
    position.guess = np.linspace(0.0, 1.0, nodes)[:, None] * q.R_GOAL  # example 07's guess
    velocity = ox.State("velocity", shape=(3,))
    velocity.min, velocity.max = -q.V_MAX * np.ones(3), q.V_MAX * np.ones(3)
    velocity.initial, velocity.final = np.zeros(3), np.zeros(3)
    velocity.guess = np.zeros((nodes, 3))
    energy = ox.State("energy", shape=(1,))  # int |a|^2 dt, m^2/s^3
    energy.min, energy.max = [0.0], [1e5]
    energy.initial, energy.final = [0.0], [ox.Minimize(0.0)]
    energy.guess = np.zeros((nodes, 1))
    thrust = ox.Control("thrust", shape=(3,), parameterization="ZOH")  # m/s^2
    thrust.min, thrust.max = -q.A_MAX * np.ones(3), q.A_MAX * np.ones(3)
    thrust.guess = np.tile(q.GRAVITY * q.E_Z, (nodes, 1))  # hover, as example 07

    magnitude = ox.linalg.Norm(thrust)
    dynamics = {
        "position": velocity,
        "velocity": thrust - q.GRAVITY * q.E_Z,
        "energy": magnitude**2,
    }
    constraints = [
        (magnitude <= q.A_MAX).convex(),
        (np.cos(q.TILT) * magnitude <= thrust[2]).convex(),
        (ox.linalg.Norm(velocity) <= q.V_MAX).convex(),
        q.A_MIN <= magnitude,
    ]
    for H, c in zip(q.SHAPES, q.CENTERS, strict=True):
        offset = position - c
        constraints.append(ox.ctcs(1.0 <= offset.T @ (H.T @ H) @ offset))
    time = ox.Time(initial=0.0, final=q.T, min=0.0, max=q.T)
    problem = ox.Problem(
        dynamics=dynamics,
        states=[position, velocity, energy],
        controls=[thrust],
        time=time,
        constraints=constraints,
        N=nodes,
        float_dtype="float64",  # as cvxpy and Clarabel; OpenSCvx's default is float32
    )
    problem.settings.dev.printing = False
    return problem


def solve_openscvx(ox, q, repeat: int):
    """Compile once, solve ``repeat`` times; (result, compile s, median solve s)."""
    problem = build_openscvx(ox, q)
    start = perf_counter()
    problem.initialize()
    compile_time = perf_counter() - start
    times = []
    for k in range(repeat):
        if k:
            problem.reset()
        start = perf_counter()
        result = problem.solve()
        times.append(perf_counter() - start)
    return result, compile_time, float(np.median(times))


def dense_crossings(a: np.ndarray, durations: np.ndarray, q, per_interval: int = 200) -> int:
    """Example 07's dense check with each held ``a_k`` over its own duration (s).

    OpenSCvx dilates time per interval (its ``time`` state), so its nodes are not evenly spaced
    even with the final time fixed: the path is simulated on its own node times.
    """
    from scipy.integrate import solve_ivp

    state, points = np.zeros(6), []
    for acc, duration in zip(a - q.GRAVITY * q.E_Z, durations, strict=True):

        def field(_t, x, acc=acc):
            return np.concatenate([x[3:], acc])

        times = np.linspace(0.0, duration, per_interval, endpoint=False)
        sol = solve_ivp(field, (0.0, duration), state, t_eval=times, rtol=1e-10, atol=1e-12)
        points.append(sol.y[:3].T)
        state = solve_ivp(field, (0.0, duration), state, rtol=1e-10, atol=1e-12).y[:, -1]
    dense = np.vstack(points)
    depth = np.stack(
        [
            np.linalg.norm((dense - c) @ H.T, axis=1)
            for H, c in zip(q.SHAPES, q.CENTERS, strict=True)
        ]
    )
    return int(np.sum(depth.min(axis=0) < 1.0))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timed run each (for CI)")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of each SCP")
    args = parser.parse_args(argv)
    try:
        import openscvx as ox
    except ImportError as exc:
        print(f"openscvx not installed ({exc}): pip install rgocp[openscvx] to run this comparison")
        return 0

    q = _quadrotor()
    lay = q.Layout(n_sub=4)
    runs = 1 if args.quick else args.repeat
    ours = [q.solve_rgocp(lay) for _ in range(runs)]
    theirs = [q.solve_handwritten(lay) for _ in range(runs)]
    result, t_ours = ours[-1][0], float(np.median([t for _, t in ours]))
    hand, hand_iterations, _, _ = theirs[-1]
    t_hand = float(np.median([t[3] for t in theirs]))
    ox_result, ox_compile, t_ox = solve_openscvx(ox, q, runs)

    a_ox = np.asarray(ox_result.nodes["thrust"])[: q.N]  # ZOH: node k holds over interval k
    durations_ox = np.diff(np.asarray(ox_result.nodes["time"]).ravel())
    ox_iterations = len(ox_result.X) - 1  # the iterates after the guess
    even = np.full(q.N, lay.dt)
    rows = [
        ("rgocp.sequential", result.iterations, t_ours, None, result["a"], even, result.success),
        ("hand-written cvxpy", hand_iterations, t_hand, None, hand["a"], even, True),
        ("OpenSCvx", ox_iterations, t_ox, ox_compile, a_ox, durations_ox, ox_result.converged),
    ]
    print(f"quadrotor of example 07, N = {q.N}, T = {q.T} s, OpenSCvx {_version()}")
    print(
        f"\n| SCP | iterations | solve ms (median of {runs}) | compile s | cost m^2/s^3 | "
        "crossings | converged |"
    )
    print("|---|---|---|---|---|---|---|")
    crossings = {}
    for name, iterations, seconds, compiled, a, durations, converged in rows:
        crossings[name] = dense_crossings(a, durations, q)
        cost = float(np.sum(durations * np.sum(a**2, axis=1)))
        compiled_text = "-" if compiled is None else f"{compiled:.1f}"
        print(
            f"| {name} | {iterations} | {1e3 * seconds:.0f} | {compiled_text} | {cost:.5f} | "
            f"{crossings[name]} | {converged} |"
        )
    print(
        "\nrgocp and hand-written: build + solve (cvxpy compiles in it); OpenSCvx: solve() of "
        "the problem compiled once by initialize()."
    )
    spread = (durations_ox.min(), durations_ox.max())
    print(f"OpenSCvx intervals {spread[0]:.4f} to {spread[1]:.4f} s (its time dilation)")
    print(f"openscvx dense check {crossings['OpenSCvx']} crossings in {q.N * 200} points")
    return 0 if ox_result.converged else 1


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("openscvx")
    except PackageNotFoundError:
        return "(version unknown)"


if __name__ == "__main__":
    raise SystemExit(main())

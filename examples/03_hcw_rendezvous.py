"""Rendezvous with a tumbling target in Hill-Clohessy-Wiltshire relative orbital dynamics.

What it teaches: the library's API without the scenario helper. Every piece is built by hand:

1. the target: a torque-free :class:`~rgocp.dynamics.RigidBody` (the paper's inertia and spin),
   its uncertain initial orientation as a :class:`~rgocp.geometry.GeodesicBall`, and the
   certified set of its grasp positions over the horizon from :func:`~rgocp.reach.lifted_tube`
   (the hull of lifted samples, padded by a certified second-order bound);
2. the chaser: a 32 kg spacecraft in :class:`~rgocp.dynamics.HCW` dynamics about a circular low
   Earth orbit (mean motion 0.0011 rad/s, a period of about 95 min), starting at rest 5 m behind
   the target on the along-track axis (V-bar), a natural equilibrium of HCW;
3. the :class:`~rgocp.ocp.RGOCP` with that :class:`~rgocp.geometry.TargetSet` at T_f, solved by
   :func:`~rgocp.ocp.solve` (HCW is linear: one exact convex program, which guarantees the
   paper's per-step control set ``u*(t) + B(0, R_delta)``).

Frames. HCW lives in the rotating Hill frame (x radial, y along-track, z orbit normal), which
turns at n about z with respect to inertial space. The target's attitude is torque-free in
inertial space, so it is propagated there (the frames coincide at t = 0) and rotated into the
Hill frame at T_f by Rz(-n T_f). A rotation is an isometry of R^3: the lifted points turn and
the pad (a ball about each) keeps its radius.

The run is compared with the same problem for a double integrator: over 30 s, n T_f = 0.033 rad
and the orbital terms change the answer only slightly.

Run: ``python examples/03_hcw_rendezvous.py [--quick] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rgocp.dynamics import HCW, DoubleIntegrator, RigidBody
from rgocp.geometry import GeodesicBall, TargetSet
from rgocp.ocp import RGOCP, solve
from rgocp.reach import lifted_tube

MEAN_MOTION = 0.0011  # rad/s, low Earth orbit
MASS = 32.0  # kg, the chaser
N, DT = 30, 1.0  # intervals, s
GRASP = np.array([1.0, 0.0, 0.0])  # m, body frame
X0 = np.array([0.0, -5.0, 0.0, 0.0, 0.0, 0.0])  # m, m/s: at rest on V-bar behind the target


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer target samples (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    args = parser.parse_args(argv)

    # 1. The target at the origin of the Hill frame, tumbling as in the paper.
    body = RigidBody([29.2, 30.0, 38.4], [0.0, 0.0698, 0.0], omega_frame="world")
    orientation = GeodesicBall(np.eye(3), 0.17)
    times = DT * np.arange(N + 1)
    tube = lifted_tube(body, orientation, times, GRASP, samples=100 if args.quick else 210)

    # Into the rotating Hill frame at T_f: the points turn by Rz(-n T_f), the pad stays.
    T_f = times[-1]
    to_hill = Rotation.from_rotvec([0.0, 0.0, -MEAN_MOTION * T_f]).as_matrix()
    target = TargetSet(tube.points[:, -1] @ to_hill.T, float(tube.pad[-1]))
    nominal_endpoint = to_hill @ tube.nominal[-1]

    # 2-3. The chaser and its RG-OCP, then the same with a double integrator.
    results = {}
    for name, dynamics in (("HCW", HCW(MEAN_MOTION, MASS)), ("double integrator", None)):
        problem = RGOCP(
            dynamics=dynamics or DoubleIntegrator(MASS),
            x0=X0,
            N=N,
            dt=DT,
            u_max=0.5,  # N per component, for every control of the set
            target=target,
            nominal_endpoint=nominal_endpoint,
            delta_nom=0.05,  # m
            directions=32,
            v_max=0.25,  # m/s per component, at every sample
        )
        results[name] = (problem, solve(problem))

    print(f"HCW rendezvous, n = {MEAN_MOTION} rad/s, chaser {MASS:g} kg from V-bar y = {X0[1]} m")
    print(
        f"target: {tube.samples} samples, certified pad {1e3 * target.pad:.1f} mm at T_f = "
        f"{T_f:g} s, Hill-frame turn {MEAN_MOTION * T_f:.4f} rad, {len(target.vertices)} points"
    )
    print(f"{'model':20}{'status':>10}{'R_delta [N]':>14}{'cost':>12}{'time [ms]':>11}")
    for name, (_, result) in results.items():
        print(
            f"{name:20}{result.status:>10}{result.R_delta:>14.6f}{result.cost:>12.6f}"
            f"{result.timings_ms['total']:>11.1f}"
        )
    problem, result = results["HCW"]
    if result.success:
        end = result.x_nominal[-1, :3]
        print(
            f"nominal endpoint {np.array2string(end, precision=3)} m, "
            f"{np.abs(end - nominal_endpoint).max():.3f} m from the target's (limit 0.05 m)"
        )
    if (args.plot or args.show) and result.success:
        _figures(tube, problem, result, args.plot, args.show)
    return 0 if result.success else 1


def _figures(tube, problem, result, directory: str | None, show: bool) -> None:
    import matplotlib

    if not show:
        matplotlib.use("Agg")  # a script's choice; the library itself never switches backends
    import matplotlib.pyplot as plt

    from rgocp.plot import plot_interception_planes

    # A pyplot figure, so that --show can open it; rgocp draws into the axes it is given.
    fig, axes = plt.subplots(1, 3, figsize=(10, 4.4), layout="constrained")
    # The tube's grasp path is in inertial axes; at 30 s it is within n t of the Hill frame's.
    plot_interception_planes(tube, problem, result, axes, zoom=False)
    fig.suptitle("HCW rendezvous (Hill frame: x radial, y along-track, z normal)", fontsize=10)
    if directory:
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        fig.savefig(out / "hcw_planes.png", dpi=150)
        print(f"wrote {out / 'hcw_planes.png'}")
    if show:
        plt.show()
    plt.close("all")


if __name__ == "__main__":
    raise SystemExit(main())

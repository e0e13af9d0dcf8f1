"""Online interception: re-plan as bounded-error measurements shrink the target's uncertainty.

What it teaches: :mod:`rgocp.online` by hand, on the paper's scenario. The open-loop RG-OCP
guarantees that *some* control of its set reaches the target wherever it is, but without
information it cannot say which: applying the nominal lands on the nominal endpoint, centimetres
to decimetres from the true grasp point. Online, the target is measured every ``period``
seconds with an orientation error of at most ``eps_R`` (the bound is what keeps a guarantee
possible); each measurement gives a new certified target set at ``T_f`` (the tube from the
measured ball), and the RG-OCP is re-solved from the chaser's state over the remaining horizon
with the control up to the next measurement committed (nominal) and the offset ball acting from
the next measurement on. After the last useful measurement the chaser applies the offset that
heads for the best estimate of the grasp point.

For one true target (sampled inside the initial uncertainty, propagated by scipy ``solve_ivp``)
the script prints each cycle: the mode, the target set's size, ``R_delta``, the witness ``|s|``
of the *true* grasp point for the plan in force (<= 1: the plan reaches the truth, checked by
simulating the chaser), and the cycle time. Then the final miss against its tolerance, derived
from ``eps_R`` by the drift bound, and the open-loop miss. ``--plot DIR`` writes the figures of
:func:`rgocp.online.figures.save_online_figures`.

Run: ``python examples/06_online_interception.py [--quick] [--plot DIR] [--show]``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from rgocp import scenario
from rgocp.online import LinearPlant, Sensor, check_step, online_from_scenario, sample_truth
from rgocp.online.simulate import RunReport


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a measurement every 5 s (for CI)")
    parser.add_argument("--plot", metavar="DIR", help="save figures into DIR")
    parser.add_argument("--show", action="store_true", help="show the figures")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args(argv)

    config = scenario.load("paper")
    if args.quick:
        config["online"]["period"] = 5.0
    o = config["online"]
    online = online_from_scenario(config)  # the prior tube, the initial plan, the cached programs
    body, ball = scenario.target_body(config)
    p = online.problem
    print(
        f"scenario     paper: T_f = {p.N * p.dt:g} s, a measurement every {o['period']:g} s, "
        f"eps_R = {o['eps_R']:g} rad, eps_omega = {o['eps_omega']:g} rad/s"
    )
    print(f"initial plan R_delta {online.initial_plan.R:.4f} N (offset from the 1st measurement)")

    rng = np.random.default_rng(args.seed)
    truth = sample_truth(body, ball, p.times, config["target"]["grasp_point"],
                         online.center, online.center_radius, rng)  # fmt: skip
    sensor = Sensor(truth, online.model, body, p.dt, rng, mode="corner")  # worst-case noise
    plant = LinearPlant(p.dynamics, p.dt, p.x0)
    run = online.run(sensor, plant)

    y = truth.grasp(p.N)
    checker = LinearPlant(p.dynamics, p.dt, p.x0)
    print(f"\n{'t (s)':>6} {'mode':>10} {'set (mm)':>9} {'R_delta':>8} {'|s| truth':>9} {'ms':>6}")
    kept = True
    checks = []
    for step in run.steps:
        ok, norm = check_step(online, run, step, checker, y)
        checks.append((ok, norm))
        kept &= ok
        print(
            f"{step.t:6.0f} {step.mode:>10} {1e3 * step.diameter:9.1f} {step.R_delta:8.4f} "
            f"{norm:9.3f} {step.cycle_ms:6.1f}"
        )
    miss = float(np.linalg.norm(run.states[-1][online.pos] - y))
    open_loop = online.open_loop()
    open_miss = float(np.linalg.norm(open_loop.x_nominal[-1][online.pos] - y))
    print(f"\nguarantee    {'kept at every step' if kept else 'LOST'}")
    print(f"final miss   {1e3 * miss:.2f} mm (tolerance {1e3 * run.tolerance_m:.2f} mm from eps_R; "
          f"delta_nom {1e3 * p.delta_nom:.0f} mm)")  # fmt: skip
    print(f"open loop    the nominal of the open-loop plan misses by {1e3 * open_miss:.1f} mm")
    print(f"effort       closed loop {run.effort:.4f} N^2, open-loop plan "
          f"{float(np.sum(open_loop.u_nominal**2)):.4f} N^2")  # fmt: skip

    if args.plot or args.show:
        from rgocp.online.figures import save_online_figures

        in_set = [bool(s.target.contains(y[None])[0]) for s in run.steps]
        report = RunReport(truth, "corner", run, miss, [c[0] for c in checks],
                           [c[1] for c in checks], in_set)  # fmt: skip
        if args.plot:
            for path in save_online_figures(args.plot, [report]):
                print(f"wrote        {path}")
        if args.show:  # pyplot figures, so that they open; rgocp draws into the given axes
            import matplotlib.pyplot as plt

            from rgocp.online.figures import plot_shrinking_sets, plot_uncertainty

            plot_shrinking_sets(
                report, plt.subplots(1, 3, figsize=(10, 3.9), layout="constrained")[1]
            )
            plot_uncertainty(
                [report], plt.subplots(1, 2, figsize=(9, 3.8), layout="constrained")[1]
            )
            plt.show()
    return 0 if kept and miss <= run.tolerance_m else 1


if __name__ == "__main__":
    raise SystemExit(main())

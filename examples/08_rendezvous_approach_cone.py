"""3-D rendezvous under HCW dynamics by SCP: a keep-out sphere, then an approach cone.

What it teaches: the second classic SCP problem (rendezvous and proximity operations of the
tutorial literature: a chaser in the target's Hill frame, a keep-out sphere it may not enter
and an approach cone along the docking axis it must fly in) posed for :mod:`rgocp.sequential`,
with both constraints kept *between* the samples by a variable speed bound, and verified by a
dense simulation of the true dynamics.

The chaser obeys the Hill-Clohessy-Wiltshire equations at mean motion ``n`` (x radial, y along
track, z cross track; m, s), with thrust acceleration ``u`` held over each interval, from
``R0`` at rest to the docking point ``R_DOCK`` on the axis ``d = -y`` at rest, in ``T`` s, at
least fuel ``sum |u_k| dt``, ``|u_k| <= u_max``. For the first ``2/3`` of the horizon it stays
outside the keep-out sphere ``|r| >= rho`` (nonconvex: a
:class:`~rgocp.sequential.NonconvexConstraint`); from then on inside the cone
``sin(theta) d.r - cos(theta) |r - (d.r) d| >= 0`` (convex: its left side is the distance of an
inner point to the cone's surface).

Between samples. The states at ``n_sub`` sub-samples per interval are affine in the interval's
``x_k, u_k`` (the exact discretisation over ``j delta``), and a variable ``sigma_k`` bounds the
speed on interval ``k``: ``sigma_k >= |v_s| + a_sup delta / 2`` at its sub-samples, with
``a_sup`` a bound on the HCW acceleration (thrust plus the ``3 n^2 |r| + 2 n |v|`` of the frame,
under the convex limits ``|r| <= r_max``, ``|v| <= v_max`` at the sub-samples). Every point of
interval ``k`` is then within ``sigma_k delta / 2`` of a sub-sample, and both constraints are
imposed there with that margin: ``|r_s| >= rho + sigma_k delta / 2`` and
``distance(r_s, cone surface) >= sigma_k delta / 2``. Because the margin follows the speed, it
shrinks on the slow final approach (to 0.8 m on the last interval here), where the
fixed bound ``v_max delta / 2 = 5.6 m`` would not fit the cone at the docking point. A dense
``solve_ivp`` of the HCW equations (200 points per interval) counts the crossings: 0 here.
With the rows at the samples only (``--samples-only``) the optimum touches the constraints at
samples (clearance about 5e-9 m) and, at this N, happens not to cross between them: nothing but
chance keeps it off (example 07's quadrotor does cross).

A hand-written SCP in plain cvxpy solves the same problem for the comparison table
(iterations, time as the median of several runs, cost, crossings). ``--plot DIR`` saves the
convergence plot and the trajectory.

Run: ``python examples/08_rendezvous_approach_cone.py [--quick] [--samples-only] [--plot DIR]``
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
from scipy.linalg import expm

from rgocp.sequential import NonconvexConstraint, SCPProblem, solve_scp

MEAN_MOTION = 0.0011  # rad/s, a low Earth orbit (95 min)
AXIS = np.array([0.0, -1.0, 0.0])  # docking axis d: the chaser arrives from behind (-y)
HALF_ANGLE = np.radians(20.0)  # of the approach cone, rad
R0 = np.array([80.0, 60.0, 10.0])  # m: above and ahead of the target
R_DOCK = 5.0 * AXIS  # m
KEEP_OUT = 50.0  # keep-out sphere radius rho, m
T = 1200.0  # s
N = 40
U_MAX = 0.02  # thrust acceleration, m/s^2
R_MAX, V_MAX = 400.0, 1.5  # convex limits at the sub-samples, m and m/s
CONE_SHARE = 2 / 3  # of the horizon outside the keep-out sphere; in the cone after it


def hcw_matrices(n: float = MEAN_MOTION) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (6, 6) and ``B`` (6, 3) of ``x' = A x + B u``, ``x = (r, v)``."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4] = 3 * n**2, 2 * n
    A[4, 3] = -2 * n
    A[5, 2] = -(n**2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    return A, B


def discretize(t: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi(t)``, ``Gamma(t)``: the state after ``t`` s under a held ``u`` (exact)."""
    A, B = hcw_matrices()
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:] = A, B
    E = expm(M * t)
    return E[:6, :6], E[:6, 6:]


def acceleration_bound() -> float:
    """``a_sup = u_max + 3 n^2 r_max + 2 n v_max`` (slightly inflated limits), m/s^2."""
    n = MEAN_MOTION
    return U_MAX + 3 * n**2 * 1.1 * R_MAX + 2 * n * 1.1 * V_MAX


class Layout:
    """``N`` intervals of ``dt = T / N`` with ``n_sub`` sub-samples each (1: samples only)."""

    def __init__(self, N: int = N, n_sub: int = 4) -> None:
        self.N, self.n_sub = N, n_sub
        self.dt = T / N
        self.delta = self.dt / n_sub
        self.points = N * n_sub + 1
        #: First interval in the cone; the keep-out sphere before it.
        self.cone_from = round(CONE_SHARE * N)
        #: The interval of each sub-sample (the last point belongs to the last interval).
        self.interval = np.minimum(np.arange(self.points) // n_sub, N - 1)
        self.cone = self.interval >= self.cone_from
        # The sample that starts the cone phase is in both phases.
        self.sphere = ~self.cone
        self.sphere[self.cone_from * n_sub] = True

    @property
    def margin_scale(self) -> float:
        """``delta / 2``: the margin per unit speed, s (0 at the samples only)."""
        return 0.0 if self.n_sub == 1 else self.delta / 2


def convex_part(lay: Layout):
    """The variables, the fuel cost and the convex constraints (shared by both SCP codes)."""
    x = cp.Variable((lay.N + 1, 6), name="x")
    u = cp.Variable((lay.N, 3), name="u")
    s = cp.Variable((lay.points, 6), name="s")  # sub-sample states
    sigma = cp.Variable(lay.N, name="sigma")  # speed bound per interval, m/s
    Phi, Gamma = discretize(lay.dt)
    constraints = [
        x[1:] == x[:-1] @ Phi.T + u @ Gamma.T,
        x[0] == np.concatenate([R0, np.zeros(3)]),
        x[lay.N] == np.concatenate([R_DOCK, np.zeros(3)]),
        cp.norm(u, 2, axis=1) <= U_MAX,
        s[lay.points - 1] == x[lay.N],
        cp.norm(s[:, :3], 2, axis=1) <= R_MAX,
        cp.norm(s[:, 3:], 2, axis=1) <= V_MAX,
    ]
    for j in range(lay.n_sub):
        Phi_j, Gamma_j = discretize(j * lay.delta)
        constraints.append(s[j : lay.N * lay.n_sub : lay.n_sub] == x[:-1] @ Phi_j.T + u @ Gamma_j.T)
    # sigma_k bounds the speed on interval k: at its sub-samples (and its end), plus a_sup delta/2.
    pad = acceleration_bound() * lay.delta / 2 if lay.n_sub > 1 else 0.0
    constraints.append(cp.norm(s[:, 3:], 2, axis=1) + pad <= sigma[lay.interval])
    ends = np.arange(1, lay.N) * lay.n_sub  # each interval's end is the next one's start
    constraints.append(cp.norm(s[ends, 3:], 2, axis=1) + pad <= sigma[:-1])
    # The approach cone with the speed margin: a second-order cone per sub-sample.
    c = np.flatnonzero(lay.cone)
    along = s[c, :3] @ AXIS
    across = s[c, :3] - cp.reshape(along, (len(c), 1), order="C") @ AXIS[None, :]
    constraints.append(
        np.cos(HALF_ANGLE) * cp.norm(across, 2, axis=1) + lay.margin_scale * sigma[lay.interval[c]]
        <= np.sin(HALF_ANGLE) * along
    )
    cost = lay.dt * cp.sum(cp.norm(u, 2, axis=1))
    return (x, u, s, sigma), cost, constraints


def sphere_rows(s: np.ndarray, sigma: np.ndarray, lay: Layout) -> np.ndarray:
    """``rho + sigma_k delta / 2 - |r_s|`` (<= 0 to keep out) at the sphere phase's points."""
    idx = np.flatnonzero(lay.sphere)
    return (
        KEEP_OUT + lay.margin_scale * sigma[lay.interval[idx]] - np.linalg.norm(s[idx, :3], axis=1)
    )


def sphere_jacobian(s: np.ndarray, lay: Layout) -> list[sp.csr_matrix]:
    """Blocks of the Jacobian of :func:`sphere_rows` in ``s`` (C order) and in ``sigma``."""
    idx = np.flatnonzero(lay.sphere)
    r = s[idx, :3]
    grad = -r / np.linalg.norm(r, axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(idx)), 3)
    cols = (6 * idx[:, None] + np.arange(3)).ravel()
    d_s = sp.csr_matrix((grad.ravel(), (rows, cols)), (len(idx), s.size))
    d_sigma = sp.csr_matrix(
        (np.full(len(idx), lay.margin_scale), (np.arange(len(idx)), lay.interval[idx])),
        (len(idx), lay.N),
    )
    return [d_s, d_sigma]


def initial_guess(lay: Layout) -> dict[str, np.ndarray]:
    """The straight line at constant velocity, no thrust (it cuts the keep-out sphere)."""
    frac = np.linspace(0.0, 1.0, lay.N + 1)[:, None]
    r = R0 + frac * (R_DOCK - R0)
    x = np.hstack([r, np.tile((R_DOCK - R0) / T, (lay.N + 1, 1))])
    t = np.linspace(0.0, 1.0, lay.points)[:, None]
    s = np.hstack([R0 + t * (R_DOCK - R0), np.tile((R_DOCK - R0) / T, (lay.points, 1))])
    sigma = np.full(lay.N, np.linalg.norm(R_DOCK - R0) / T + 0.2)
    return {"x": x, "u": np.zeros((lay.N, 3)), "s": s, "sigma": sigma}


def build(lay: Layout) -> tuple[SCPProblem, dict[str, np.ndarray]]:
    """The problem for :func:`rgocp.sequential.solve_scp` and its initial guess."""
    (x, u, s, sigma), cost, convex = convex_part(lay)
    sphere = NonconvexConstraint(
        lambda v: sphere_rows(v["s"], v["sigma"], lay),
        [s, sigma],
        lambda v: sphere_jacobian(v["s"], lay),
        name="keep_out_sphere",
    )
    problem = SCPProblem([x, u, s, sigma], cost, convex, [sphere], trust_region_variables=[u])
    return problem, initial_guess(lay)


def solve_rgocp(lay: Layout):
    """rgocp's SCvx: build, solve; the result and the wall time, s."""
    start = perf_counter()
    problem, guess = build(lay)
    result = solve_scp(problem, guess, trust_radius=U_MAX, penalty=10.0, max_iter=50)
    return result, perf_counter() - start


def solve_handwritten(lay: Layout, max_iter: int = 50, tol: float = 1e-6, trust_weight=10.0):
    """A plain SCP in cvxpy: penalised trust region ``w |u - u_ref|^2``, every step taken.

    The keep-out rows are linearised at the reference (Parameters: the subproblem compiles
    once) and relaxed by virtual controls with an l1 penalty; it stops when the cost changes
    by less than ``tol`` (relative) and the true rows hold within ``tol``. Returns (values,
    iterations, history of (cost, max violation), seconds).

    ``trust_weight`` is the fastest of those tried (0 to 1e5, by decades): the baseline is
    tuned, not a straw man.
    """
    start = perf_counter()
    (x, u, s, sigma), cost, convex = convex_part(lay)
    idx = np.flatnonzero(lay.sphere)
    u_ref = cp.Parameter((lay.N, 3))
    grad = cp.Parameter((len(idx), 3))
    const = cp.Parameter(len(idx))
    nu = cp.Variable(len(idx), nonneg=True)
    row = const + cp.sum(cp.multiply(grad, s[idx, :3]), axis=1)
    row += lay.margin_scale * sigma[lay.interval[idx]]
    objective = cost + 10.0 * cp.sum(nu) + trust_weight * cp.sum_squares(u - u_ref)
    sub = cp.Problem(cp.Minimize(objective), [*convex, row <= nu])
    ref = initial_guess(lay)
    history: list[tuple[float, float]] = []
    for _ in range(max_iter):
        u_ref.value = ref["u"]
        r = ref["s"][idx, :3]
        g = -r / np.linalg.norm(r, axis=1, keepdims=True)
        grad.value = g
        # rho - |r_ref| - g.r_ref: the affine part of the linearised rho - |r|.
        const.value = KEEP_OUT - np.linalg.norm(r, axis=1) - np.sum(g * r, axis=1)
        sub.solve(solver=cp.CLARABEL)
        ref = {"x": x.value, "u": u.value, "s": s.value, "sigma": sigma.value}
        violation = max(0.0, float(sphere_rows(ref["s"], ref["sigma"], lay).max()))
        J = float(cost.value)
        done = bool(history) and abs(J - history[-1][0]) <= tol * abs(J) and violation <= tol
        history.append((J, violation))
        if done:
            break
    return ref, len(history), history, perf_counter() - start


def dense_crossings(u: np.ndarray, lay: Layout, per_interval: int = 200) -> tuple[int, float]:
    """Simulate HCW under the held ``u_k`` (``solve_ivp``, RK45 at rtol 1e-10).

    Returns
    -------
    (crossings, clearance)
        Dense points inside the keep-out sphere (before the cone phase) or outside the cone
        (from it on), and the smallest signed clearance, m (>= 0: every constraint holds).
    """
    A, B = hcw_matrices()
    state = np.concatenate([R0, np.zeros(3)])
    worst, crossings = np.inf, 0
    for k in range(lay.N):

        def field(_t, z, uk=u[k]):
            return A @ z + B @ uk

        times = np.linspace(0.0, lay.dt, per_interval + 1)
        sol = solve_ivp(field, (0.0, lay.dt), state, t_eval=times, rtol=1e-10, atol=1e-12)
        r = sol.y[:3].T
        if k < lay.cone_from:
            clearance = np.linalg.norm(r, axis=1) - KEEP_OUT
        else:
            along = r @ AXIS
            across = np.linalg.norm(r - along[:, None] * AXIS, axis=1)
            clearance = np.sin(HALF_ANGLE) * along - np.cos(HALF_ANGLE) * across
        crossings += int(np.sum(clearance < 0))
        worst = min(worst, float(clearance.min()))
        state = sol.y[:, -1]
    return crossings, worst


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timed run each (for CI)")
    parser.add_argument("--samples-only", action="store_true", help="rows at the samples only")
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
    crossings, clearance = dense_crossings(result["u"], lay)
    hand_crossings, _ = dense_crossings(hand["u"], lay)
    hand_cost = float(lay.dt * np.sum(np.linalg.norm(hand["u"], axis=1)))

    where = "samples only" if lay.n_sub == 1 else f"{lay.n_sub} sub-samples per interval"
    print(
        f"HCW rendezvous, N = {lay.N}, T = {T:.0f} s, keep-out sphere {KEEP_OUT:.0f} m then a "
        f"{np.degrees(HALF_ANGLE):.0f} deg cone, rows at {where}"
    )
    print(f"\n| SCP | iterations | time ms (median of {runs}) | fuel m/s | crossings | x hand |")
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
    print(
        f"dense check {crossings} crossings in {lay.N * 201} simulated points, clearance "
        f"{clearance:.3f} m (>= 0: outside the sphere, then inside the cone)"
    )
    last = lay.interval == lay.N - 1
    speed = float(np.linalg.norm(result["s"][last, 3:], axis=1).max())
    pad = acceleration_bound() * lay.delta / 2 if lay.n_sub > 1 else 0.0
    print(
        f"margin      {lay.margin_scale * (speed + pad):.3f} m needed on the last interval "
        f"((|v|_max + a_sup delta / 2) delta / 2; a fixed v_max would need "
        f"{V_MAX * lay.margin_scale:.1f} m)"
    )
    if args.plot:
        _figures(result, hand_history, Path(args.plot))
    return 0 if result.success and crossings == 0 else 1


def _figures(result, hand_history, out: Path) -> None:
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Polygon

    out.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(8, 3.4), layout="constrained")
    ax_cost, ax_viol = fig.subplots(1, 2)
    iters = [h.iteration for h in result.history]
    hand_iters = range(1, len(hand_history) + 1)
    ax_cost.plot(iters, [h.cost for h in result.history], "o-", label="rgocp.sequential")
    ax_cost.plot(hand_iters, [c for c, _ in hand_history], "s--", label="hand-written cvxpy")
    ax_cost.set_xlabel("iteration")
    ax_cost.set_ylabel("fuel, m/s")
    ax_viol.semilogy(iters, [max(h.max_violation, 1e-16) for h in result.history], "o-")
    ax_viol.semilogy(hand_iters, [max(v, 1e-16) for _, v in hand_history], "s--")
    ax_viol.set_xlabel("iteration")
    ax_viol.set_ylabel("keep-out violation, m")
    fig.legend(loc="outside right upper")
    fig.suptitle("HCW rendezvous SCP: convergence")
    fig.savefig(out / "rendezvous_convergence.png", dpi=110)

    fig = Figure(figsize=(6, 5), layout="constrained")
    ax = fig.subplots()
    ax.add_patch(Circle((0, 0), KEEP_OUT, color="tab:red", alpha=0.2, label="keep-out sphere"))
    reach = 150.0
    tip = reach * np.array([np.sin(HALF_ANGLE), -np.cos(HALF_ANGLE)])
    ax.add_patch(
        Polygon([(0, 0), tip, (-tip[0], tip[1])], color="tab:green", alpha=0.2, label="cone")
    )
    ax.plot(result["s"][:, 0], result["s"][:, 1], lw=1, label="path")
    ax.plot(result["x"][:, 0], result["x"][:, 1], "o", ms=3, label="samples")
    ax.set_xlabel("x (radial), m")
    ax.set_ylabel("y (along track), m")
    ax.set_aspect("equal")
    ax.set_title("Rendezvous in the Hill frame (z = 0 section)")
    fig.legend(loc="outside lower center", ncols=4)
    fig.savefig(out / "rendezvous_path.png", dpi=110)
    print(f"wrote       {out / 'rendezvous_convergence.png'}, {out / 'rendezvous_path.png'}")


if __name__ == "__main__":
    raise SystemExit(main())

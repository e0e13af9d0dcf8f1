"""The body-frame pad's terms (local_bounds step 8) against each one-ball hull's true miss.

``python tools/body_pad_terms.py {0.005,0.02,axisymmetric}``: the hard-tumble rows "body, rate
radius 0.005", "body, rate radius 0.02 (1 N)" and "axisymmetric, body rate radius 0.005 (1 N)"
(250 samples, the default rate cover, ``(2, [80, 120])`` since branch tube31, 30 s). Prints the
pad's rate and cap parts and, per time, the rate pad against the miss of the rate cover's hull
of ``Psi(t; d_j) r`` on 2e4 rates (half on the sphere), and the cap pad against the miss of the
orientation samples' hull of ``exp(xi_k) u`` on 2e4 orientations for 40 unit ``u``, all
propagated by solve_ivp (``tests/reference.py``), nothing of rgocp's integrator.

Then the joint: the product cover's hull of ``exp(xi_k) Psi(t; d_j) r`` against the exact true
set, whose support is ``|r| cos(max(angle(a, U) - rho, 0))`` over the 2e4 rates' grasps ``U``
(every rate's orientations trace the exact geodesic cap of radius ``rho``; checked against a
brute force over 2e5 boundary orientations at the worst direction), and the pad that one
second-order remainder over cells of the product ball would give (``local_bounds``, step 8,
"Why not one remainder over cells of the product ball"): its two possible cases, both balls on
their spheres and rank two, from the same rate envelopes and cap constants as the summed pad.
"""

import sys
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference import propagate_attitude

from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import lifted, local_bounds
from rgocp.reach.attitude_bounds import cap_curvature

ROWS = {
    "0.005": ([29.2, 30.0, 38.4], [0.0, 0.0698, 0.0], 0.005, [1.0, 0.0, 0.0]),
    "0.02": ([29.2, 30.0, 38.4], [0.0, 0.0698, 0.0], 0.02, [1.0, 0.0, 0.0]),
    "axisymmetric": ([30.0, 30.0, 50.0], [0.05, 0.1, 0.2], 0.005, [1.0, 1.0, 0.0]),
}
DIRECTIONS = sphere_cover(3000)[0]


def miss(points: np.ndarray, truth: np.ndarray) -> float:
    """``max_a h_truth(a) - max_k a.p_k`` over a sphere cover and the hull's facet normals, m."""
    a = np.concatenate([DIRECTIONS, ConvexHull(points).equations[:, :3]])
    return float(((truth @ a.T).max(0) - (points @ a.T).max(0)).max())


def ball(radius: float, n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r = radius * rng.random(n) ** (1 / 3)
    r[: n // 2] = radius
    return v * r[:, None]


def exact_joint(
    tangents: np.ndarray, samples: np.ndarray, truth: np.ndarray, rho: float, rng
) -> None:
    """Print the product cover's hull miss against the exact set of the rates ``truth`` (n, 3)
    turned by every orientation of the ball, and the brute-force check of its support."""
    size = float(np.linalg.norm(truth[0]))
    hull = np.einsum("kij,mj->kmi", Rotation.from_rotvec(tangents).as_matrix(), samples)
    hull = hull.reshape(-1, 3)
    a = np.concatenate([sphere_cover(20_000)[0], ConvexHull(hull).equations[:, :3]])
    blocks = range(0, len(a), 4096)
    angle = np.arccos(
        np.clip(
            np.concatenate([(truth @ a[i : i + 4096].T).max(0) for i in blocks]) / size, -1.0, 1.0
        )
    )
    exact = size * np.cos(np.maximum(angle - rho, 0.0))
    gap = exact - np.concatenate([(hull @ a[i : i + 4096].T).max(0) for i in blocks])
    worst = int(np.argmax(gap))
    top = truth[np.argsort(-(truth @ a[worst]))[:50]]
    turns = Rotation.from_rotvec(ball(rho, 200_000, rng)[:100_000]).as_matrix()
    brute = max(float((turns @ x @ a[worst]).max()) for x in top)
    print(
        f"joint: the product cover's hull misses the exact set by {1e3 * gap[worst]:.2f} mm "
        f"(its support there {exact[worst]:.6f} m, a brute force over 1e5 boundary "
        f"orientations {brute:.6f})"
    )


def product_cover_pad(args: tuple, kwargs: dict, index: int) -> float:
    """The pad of one second-order remainder over product cells at ``times[index]``, m.

    ``local_bounds`` step 8, "Why not one remainder over cells of the product ball": per rate
    sample, ``lambda`` terms ``|r| l_xi^2 / (2 rho) + Lambda_d l_d^2 / (2 omega_radius)`` plus
    half of ``|r| (K_cap + 1) l_xi^2 + 2 l_xi Lambda_d l_d + |r| (K_d + q_d^2) l_d^2`` at the
    boundary chords (both balls on their spheres), or the rank-two case
    ``(|r| delta_xi + Lambda_d delta_d)^2 / (2 |r|)`` at the covering radii.
    """
    body, _, _, offsets, times, grasp = args
    rho, wr = kwargs["radii"]
    chords, covering, on_d = kwargs["chords"], kwargs["covering"], kwargs["boundary"][1]
    size = float(np.linalg.norm(grasp))
    var, c, norms = local_bounds.rate_variations(body, offsets + body.omega, times, grasp)

    def envelope(length: float) -> tuple[np.ndarray, ...]:
        q, lam, K, _ = local_bounds._envelopes(var, norms, c, times, np.array([length]), size)[:4]
        return q[:, index, 0], lam[:, index, 0], K[:, index, 0, 0]

    lx, ld = chords
    q, lam, K = envelope(ld)
    both = (
        size * lx**2 / (2 * rho)
        + lam * ld**2 / (2 * wr)
        + 0.5 * (size * (cap_curvature(rho) + 1) * lx**2 + 2 * lx * lam * ld)
        + 0.5 * size * (K + q**2) * ld**2
    )[on_d].max()
    _, lam, _ = envelope(covering[1])
    rank_two = float((size * covering[0] + lam * covering[1]).max()) ** 2 / (2 * size)
    return max(float(both), rank_two)


def main(row: str) -> None:
    inertia, omega, omega_radius, grasp = ROWS[row]
    J, w, r = np.asarray(inertia), np.asarray(omega), np.asarray(grasp)
    body = RigidBody(np.diag(J), w, omega_frame="body", omega_radius=omega_radius)
    times = np.arange(0.0, 31.0)
    seen = {}
    original = lifted.local_pad

    def spy(*args, **kwargs):
        seen["out"], seen["args"], seen["kwargs"] = original(*args, **kwargs), args, kwargs
        return seen["out"]

    lifted.local_pad = spy
    tube = lifted.lifted_tube(body, GeodesicBall(np.eye(3), 0.17), times, r, samples=250)
    lifted.local_pad = original
    out, (_, _, tangents, offsets) = seen["out"], seen["args"][:4]
    second = out.pad_second <= out.pad_first
    rate = np.where(second, out.rate_second, out.rate_first)
    cap = np.where(second, out.pad_second, out.pad_first) - rate
    print(
        f"pad {1e3 * tube.pad[-1]:.2f} mm: rate part {1e3 * rate[-1]:.2f}, cap {1e3 * cap[-1]:.2f}"
    )
    rng = np.random.default_rng(0)
    n = 20_000
    R, _ = propagate_attitude(
        J, np.broadcast_to(np.eye(3), (n, 3, 3)), w + ball(omega_radius, n, rng), times
    )
    Rs, _ = propagate_attitude(
        J, np.broadcast_to(np.eye(3), (len(offsets), 3, 3)), w + offsets, times
    )
    for i in (10, 20, 30):
        truth = miss((Rs @ r)[:, i], (R @ r)[:, i])
        print(
            f"t = {i} s: rate pad {1e3 * rate[i]:.2f} mm, "
            f"the rate cover's hull misses {1e3 * truth:.2f}"
        )
    dense = Rotation.from_rotvec(ball(0.17, n, rng)).as_matrix()
    samples = Rotation.from_rotvec(tangents).as_matrix()
    size = float(np.linalg.norm(r))
    worst = max(miss(samples @ u * size, dense @ u * size) for u in sphere_cover(40)[0])
    print(f"cap pad {1e3 * cap[-1]:.2f} mm, the orientation samples' hull misses {1e3 * worst:.2f}")
    exact_joint(tangents, (Rs @ r)[:, -1], (R @ r)[:, -1], 0.17, rng)
    product = product_cover_pad(seen["args"], seen["kwargs"], -1)
    print(
        f"one remainder over product cells: {1e3 * product:.2f} mm against the sum's "
        f"{1e3 * min(out.pad_second[-1], out.pad_first[-1]):.2f}"
    )


if __name__ == "__main__":
    main(sys.argv[1])

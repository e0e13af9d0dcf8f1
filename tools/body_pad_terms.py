"""The body-frame pad's terms (local_bounds step 8) against each one-ball hull's true miss.

``python tools/body_pad_terms.py {0.005,0.02,axisymmetric}``: the hard-tumble rows "body, rate
radius 0.005", "body, rate radius 0.02 (1 N)" and "axisymmetric, body rate radius 0.005 (1 N)"
(250 samples, rate cover (2, 120), 30 s). Prints the pad's rate and cap parts and, per time, the
rate pad against the miss of the rate cover's hull of ``Psi(t; d_j) r`` on 2e4 rates (half on
the sphere), and the cap pad against the miss of the orientation samples' hull of
``exp(xi_k) u`` on 2e4 orientations for 40 unit ``u``, all propagated by solve_ivp
(``tests/reference.py``), nothing of rgocp's integrator.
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
from rgocp.reach import lifted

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


def main(row: str) -> None:
    inertia, omega, omega_radius, grasp = ROWS[row]
    J, w, r = np.asarray(inertia), np.asarray(omega), np.asarray(grasp)
    body = RigidBody(np.diag(J), w, omega_frame="body", omega_radius=omega_radius)
    times = np.arange(0.0, 31.0)
    seen = {}
    original = lifted.local_pad

    def spy(*args, **kwargs):
        seen["out"], seen["args"] = original(*args, **kwargs), args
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


if __name__ == "__main__":
    main(sys.argv[1])

"""Benchmark of the certified lifted target set on the paper's tumbling target.

``python -m rgocp.bench.lifted [--repeat K] [--realisations N] [--samples 30,100,...]``

For each boundary sample count: the certified pad at the final time (first and second order),
the measured miss of the bare sample hull against ``N`` realisations propagated by scipy's
``solve_ivp`` (DOP853 on the rotation matrix and the body rate, independent of rgocp; half of the
initial orientations on the ball's boundary), the ratio pad / miss (>= 1 is the certificate;
its size is the price of certifying), and the median time of
:func:`~rgocp.reach.lifted.lifted_tube`; then the pad and time with ``sensitivities=False``
(global bounds only, no variational equations). The miss is ``max_a h_truth(a) - max_k a.p_k``
over a dense sphere cover of directions plus the facet normals of the sample hull.
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:  # BLAS reads these once, when numpy loads
    for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_name, "1")

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from ..checks import as_positive_int
from ..geometry.covers import sphere_cover
from ..reach.lifted import lifted_tube
from .reach import CENTER, GRASP, INERTIA, OMEGA_WORLD, RADIUS, TIMES, _paper_case

__all__ = ["LiftedRow", "format_table", "reference_grasp", "run"]

COLUMNS = (
    "samples",
    "orientation samples",
    "pad first (mm)",
    "pad second (mm)",
    "pad used (mm)",
    "order",
    "bare-hull miss (mm)",
    "pad / miss",
    "median ms",
    "pad, global bounds only (mm)",
    "median ms, global bounds only",
)


@dataclass(frozen=True)
class LiftedRow:
    """One line of the table (pads and miss at the final time, m; times in ms)."""

    samples: int
    orientation_samples: int
    pad_first: float
    pad_second: float
    pad: float
    order: str
    miss: float
    times_ms: np.ndarray
    pad_global: float
    times_global_ms: np.ndarray


def independent_rotations(
    R0: np.ndarray, w0: np.ndarray, inertia: np.ndarray, T: float
) -> np.ndarray:
    """Orientations at ``T`` of torque-free bodies, by one ``solve_ivp`` (DOP853, rtol 1e-11)
    of ``R' = R hat(w)``, ``J w' = (J w) x w`` written here, independent of rgocp's integrator.

    Parameters
    ----------
    R0 : ndarray, shape (n, 3, 3)
    w0 : ndarray, shape (n, 3)
        Body-frame rates, rad/s.
    inertia : ndarray, shape (3,) or (n, 3)
        Principal moments, kg m^2 (one set for all, or one per body).
    T : float
        s.

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    n = len(R0)
    J = np.broadcast_to(np.asarray(inertia, float), (n, 3))

    def rhs(_: float, y: np.ndarray) -> np.ndarray:
        R = y[: 9 * n].reshape(n, 3, 3)
        w = y[9 * n :].reshape(n, 3)
        W = np.zeros((n, 3, 3))
        W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
        W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
        return np.concatenate([(R @ W).ravel(), (-np.cross(w, w * J) / J).ravel()])

    y0 = np.concatenate([np.asarray(R0, float).ravel(), np.asarray(w0, float).ravel()])
    sol = solve_ivp(rhs, (0.0, T), y0, method="DOP853", t_eval=[T], rtol=1e-11, atol=1e-12)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y[: 9 * n, -1].reshape(n, 3, 3)


def reference_grasp(n: int, seed: int = 0) -> np.ndarray:
    """Grasp positions at the final time of ``n`` realisations by solve_ivp, m, shape (n, 3)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    radius = RADIUS * rng.random(n) ** (1 / 3)
    radius[: n // 2] = RADIUS
    R0 = Rotation.from_rotvec(v * radius[:, None]).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA_WORLD)
    R = independent_rotations(R0, w0, np.diag(INERTIA), TIMES[-1])
    return CENTER + R @ GRASP


def _miss(points: np.ndarray, truth: np.ndarray) -> float:
    directions = np.concatenate([sphere_cover(3000)[0], ConvexHull(points).equations[:, :3]])
    return float(np.max((truth @ directions.T).max(0) - (points @ directions.T).max(0)))


def run(
    repeat: int = 5, samples: Sequence[int] = (30, 100, 300, 1000, 2000), realisations: int = 20000
) -> list[LiftedRow]:
    """One row per sample count (see the module docstring)."""
    repeat = as_positive_int(repeat, "repeat")
    truth = reference_grasp(as_positive_int(realisations, "realisations"))
    body, ball = _paper_case()
    rows = []
    for m in samples:
        m = as_positive_int(m, "samples", minimum=4)

        def build(m: int, sensitivities: bool) -> object:
            return lifted_tube(
                body, ball, TIMES, GRASP, center=CENTER, samples=m, sensitivities=sensitivities
            )

        tubes, timings = {}, {}
        for sensitivities in (True, False):
            build(m, sensitivities)  # warm-up (cover caches)
            times = []
            for _ in range(repeat):
                start = time.perf_counter()
                tubes[sensitivities] = build(m, sensitivities)
                times.append(1e3 * (time.perf_counter() - start))
            timings[sensitivities] = np.array(times)
        tube = tubes[True]
        rows.append(
            LiftedRow(
                samples=m,
                orientation_samples=tube.samples,
                pad_first=float(tube.pad_first[-1]),
                pad_second=float(tube.pad_second[-1]),
                pad=float(tube.pad[-1]),
                order=tube.pad_order[-1],
                miss=_miss(tube.points[:, -1], truth),
                times_ms=timings[True],
                pad_global=float(tubes[False].pad[-1]),
                times_global_ms=timings[False],
            )
        )
    return rows


def format_table(rows: Sequence[LiftedRow]) -> str:
    """A markdown table of :func:`run`'s rows."""
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "|".join("---:" for _ in COLUMNS) + "|",
    ]
    for row in rows:
        cells = (
            str(row.samples),
            str(row.orientation_samples),
            f"{1e3 * row.pad_first:.2f}",
            f"{1e3 * row.pad_second:.2f}",
            f"{1e3 * row.pad:.2f}",
            row.order,
            f"{1e3 * row.miss:.3f}",
            f"{row.pad / row.miss:.1f}" if row.miss > 0 else "inf",
            f"{np.median(row.times_ms):.1f}",
            f"{1e3 * row.pad_global:.2f}",
            f"{np.median(row.times_global_ms):.1f}",
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(prog="python -m rgocp.bench.lifted")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--realisations", type=int, default=20000)
    parser.add_argument("--samples", default="30,100,300,1000,2000")
    args = parser.parse_args(argv)
    counts = [int(s) for s in args.samples.split(",") if s.strip()]
    rows = run(repeat=args.repeat, samples=counts, realisations=args.realisations)
    print(
        "Certified lifted target set, paper target, t = 30 s (pads and miss in mm). Pads and"
        " time with the computed Jacobians (sensitivities=True), then with the global bounds"
        " only (sensitivities=False, the default).\n"
    )
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the target tube on the paper's tumbling target (section VII).

The target: ``J = diag(29.2, 30, 38.4)`` kg m^2, angular velocity ``[0, 0.0698, 0]`` rad/s known
in the world frame, initial orientation in the geodesic ball of radius 0.17 rad around I, 31
times over 30 s, grasp point ``[1, 0, 0]`` m (body), centre ``[5.5, 0, 0]`` m.

:func:`~rgocp.reach.target.target_tube` is timed for each sample count against a plain baseline,
run in the same process: each of M boundary samples integrated on its own by scipy's
``solve_ivp`` (DOP853, rtol 1e-10, on the rotation matrix and the body rate) and enclosed at every
time by the Karcher ball of :func:`~rgocp.geometry.means.enclosing_ball`. The baseline encloses
the samples only (no padding, no guarantee for the continuous set); the tube also pads and lifts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..checks import as_positive_int
from ..dynamics import RigidBody
from ..geometry.covers import so3_sphere_cover
from ..geometry.geodesic_ball import GeodesicBall
from ..geometry.means import enclosing_ball
from ..reach.target import target_tube

__all__ = ["ReachRow", "baseline_radii", "format_table", "run"]

INERTIA = np.diag([29.2, 30.0, 38.4])
OMEGA_WORLD = np.array([0.0, 0.0698, 0.0])
RADIUS = 0.17
TIMES = np.linspace(0.0, 30.0, 31)
GRASP = np.array([1.0, 0.0, 0.0])
CENTER = np.array([5.5, 0.0, 0.0])
BASELINE_SAMPLES = 30

COLUMNS = (
    "method",
    "samples",
    "median ms",
    "min ms",
    "max ms",
    "ratio vs baseline",
    "final sample radius (rad)",
    "padding (rad)",
    "padded radius (rad)",
)


@dataclass(frozen=True)
class ReachRow:
    """One line of the table.

    Attributes
    ----------
    method : str
        ``"rgocp target_tube"`` or ``"solve_ivp + Karcher"``.
    samples : int
        Boundary samples of the orientation ball.
    times_ms : ndarray, shape (K,)
        Wall-clock time of each timed run, ms.
    sample_radius : float
        Radius of the enclosing ball of the samples at the last time, rad.
    pad : float or None
        Certified padding at the last time, rad; None for the baseline, which has none.
    """

    method: str
    samples: int
    times_ms: np.ndarray
    sample_radius: float
    pad: float | None

    @property
    def median_ms(self) -> float:
        """Median time, ms."""
        return float(np.median(self.times_ms))


def _paper_case() -> tuple[RigidBody, GeodesicBall]:
    return RigidBody(INERTIA, OMEGA_WORLD, omega_frame="world"), GeodesicBall(np.eye(3), RADIUS)


def baseline_radii(samples: int = BASELINE_SAMPLES, *, rtol: float = 1e-10) -> np.ndarray:
    """Enclosing-ball radii (T,), rad, of ``samples`` motions integrated one by one by solve_ivp.

    The state is the rotation matrix (9) and the body rate (3),
    ``dR/dt = R hat(w)``, ``J dw/dt = -w x J w``, with ``w(0) = R(0)^T w_world``; the samples are
    the boundary cover of :func:`~rgocp.geometry.covers.so3_sphere_cover`, as in the tube.
    """
    samples = as_positive_int(samples, "samples", minimum=4)
    _, ball = _paper_case()
    R0 = so3_sphere_cover(ball, samples).rotations
    J = np.diag(INERTIA)

    def rhs(_: float, y: np.ndarray) -> np.ndarray:
        R = y[:9].reshape(3, 3)
        w = y[9:]
        W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        return np.concatenate([(R @ W).ravel(), -np.cross(w, J * w) / J])

    paths = np.empty((samples, len(TIMES), 3, 3))
    for k, R in enumerate(R0):
        y0 = np.concatenate([R.ravel(), R.T @ OMEGA_WORLD])
        sol = solve_ivp(
            rhs,
            (TIMES[0], TIMES[-1]),
            y0,
            method="DOP853",
            t_eval=TIMES,
            rtol=rtol,
            atol=1e-12,
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on sample {k}: {sol.message}")
        paths[k] = sol.y[:9].T.reshape(len(TIMES), 3, 3)
    return np.array([enclosing_ball(paths[:, i]).radius for i in range(len(TIMES))])


def _time(function: Callable[[], object], repeat: int) -> tuple[np.ndarray, object]:
    function()  # warm-up: caches, imports, first-call allocations
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(1e3 * (time.perf_counter() - start))
    return np.array(times), result


def _blas_limit() -> tuple[AbstractContextManager[object], str | None]:
    """A context limiting BLAS to one thread and a note, or a null context and None."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return nullcontext(), None
    return threadpool_limits(limits=1, user_api="blas"), "BLAS limited to 1 thread by threadpoolctl"


def run(
    repeat: int = 5,
    samples: Sequence[int] = (30, 300, 3000),
    baseline_samples: int = BASELINE_SAMPLES,
) -> tuple[list[ReachRow], str | None]:
    """Time the tube for each sample count and the baseline, in one process.

    Parameters
    ----------
    repeat : int, optional
        Timed runs of each method, after one warm-up run.
    samples : sequence of int, optional
        Sample counts of the tube.
    baseline_samples : int, optional
        Sample count of the baseline.

    Returns
    -------
    rows : list of ReachRow
        The baseline first, then the tube in the order of ``samples``.
    note : str or None
        How BLAS was limited to one thread, or None when threadpoolctl is not installed (the
        caller then relies on ``OPENBLAS_NUM_THREADS``, see :mod:`rgocp.bench.__main__`).
    """
    repeat = as_positive_int(repeat, "repeat")
    counts = [as_positive_int(m, "samples", minimum=4) for m in samples]
    body, ball = _paper_case()
    context, note = _blas_limit()
    with context:
        times, radii = _time(lambda: baseline_radii(baseline_samples), repeat)
        rows = [ReachRow("solve_ivp + Karcher", baseline_samples, times, float(radii[-1]), None)]
        for m in counts:
            times, tube = _time(
                lambda m=m: target_tube(body, ball, TIMES, GRASP, center=CENTER, samples=m),
                repeat,
            )
            rows.append(
                ReachRow(
                    "rgocp target_tube",
                    m,
                    times,
                    float(tube.sample_radius[-1]),
                    float(tube.pad[-1]),
                )
            )
    return rows, note


def format_table(rows: Sequence[ReachRow]) -> str:
    """A markdown table; the ratio is the baseline's median time over the row's."""
    baseline = next(row for row in rows if row.pad is None).median_ms
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(COLUMNS))) + "|",
    ]
    for row in rows:
        padded = "-" if row.pad is None else f"{row.sample_radius + row.pad:.6f}"
        cells = (
            row.method,
            str(row.samples),
            f"{row.median_ms:.2f}",
            f"{row.times_ms.min():.2f}",
            f"{row.times_ms.max():.2f}",
            f"{baseline / row.median_ms:.2f}",
            f"{row.sample_radius:.6f}",
            "none" if row.pad is None else f"{row.pad:.6f}",
            padded,
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)

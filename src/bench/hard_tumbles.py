"""Benchmark: certified target sets of hard tumbles against the limit of their true sets.

``python -m rgocp.bench hard [--realisations N] [--cases name,...]``

Each case is the ``paper`` scenario with the target changed (rate frame and size, orientation,
rate and centre radii, inertia box, horizon, sample count). Per case: the certified pad at
``T_f`` and which bounds certify it, the certified ``R_delta`` (exact containment, the
lifted set), the *limit* (the same program, the hull of ``N`` independent realisations as the
target and no pad), their ratio, the bare sample hull's miss against the realisations
(``max_a h_truth(a) - max_k a.p_k`` over a dense sphere of directions plus the hull's facet
normals; pad / miss >= 1 is the certificate, its size the price), and the reach time (one
:func:`rgocp.scenario.build`, target tube included, after a warm-up). A case whose tube is
refused is a row with the refusal. Where the scenario's target set is the polytope of
per-direction pads (:func:`rgocp.reach.facet_pad.chosen_target_set`) the row also gives the
``R_delta`` of the hull with its uniform pad (``pad (mm)``) in the same program.

The realisations are propagated by scipy's ``solve_ivp`` (DOP853 on the rotation matrix and
the body rate, ``rtol = 1e-11``), nothing of rgocp's integrator or covers: half of the
orientations on the ball's boundary sphere, half of the rate offsets on theirs, half of the
centre offsets on theirs, half of the inertias at random corners of their box, the other
halves uniform.

With the rate known in the body frame a random pair (orientation, rate) almost never sits at the
true set's extremes (both balls' worst points at once, a product of two spheres): 2e4 such
pairs put the bare hull's miss at a third of its true value on the axisymmetric row. The body
frame has an exact structure that reaches them: ``R(T) = Ro exp(hat(xi)) Psi(T; d)``, so every
realisation's rate fixes ``u = Psi(T; d) r`` and its orientations trace the exact geodesic cap
of radius ``rho`` around ``u`` (a rotation by an angle at most ``rho`` moves ``u`` by at most
that angle, and reaches every point so close about the axis ``u x v``). For each direction ``a``
of :data:`_EXTREME_DIRECTIONS` (``b = Ro^T a``) the realisation with the largest ``b.u`` gives
the point of its cap farthest along ``b``: ``u`` turned towards ``b`` by ``min(angle, rho)``
(the cap's support ``|r| cos(max(angle - rho, 0))`` grows with ``b.u``), plus the centre
offset ``center_radius a``. Those points are realisations too (an orientation in the ball, a
propagated rate, a centre in its ball), so the miss and the limit stay below the truth's.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from .. import scenario as scenarios
from ..geometry import TargetSet
from ..geometry.covers import sphere_cover
from .lifted import independent_rotations
from .tables import markdown_table

__all__ = ["CASES", "format_table", "realisations", "run"]

#: Directions of the extreme realisations of a body-frame rate (the module docstring).
_EXTREME_DIRECTIONS = 20_000

_AXIS = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])

#: Chaser limits for the cases whose true set the paper's chaser (0.5 N, 0.25 m/s) cannot reach
#: at all (their limit program is infeasible, so the row would say nothing); "(1 N)" in a name.
_WIDE = {"u_max": 1.0, "v_max": 0.5}
_AXISYMMETRIC = {"inertia": [30.0, 30.0, 50.0], "grasp_point": [1.0, 1.0, 0.0]}

#: name -> (target overrides, chaser overrides) of the ``paper`` scenario.
CASES: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "paper (default samples)": ({}, {}),
    "paper, 210 samples": ({"samples": 210}, {}),
    "paper, 20 samples": ({"samples": 20}, {}),
    # The fewest boundary samples that meet 1.10x with per-direction pads (rgocp.reach.facet_pad).
    "paper, 30 samples": ({"samples": 30}, {}),
    "paper, 1000 samples": ({"samples": 1000}, {}),
    # The default samples' certificate on 20, 25 or 40 of their points (rgocp.reach.thinning):
    # a polytope as small as "paper, 20 samples"' own, certified by the dense tube. For 40 the
    # tube is rebuilt denser (477 samples: thinning.thin_dense_tube, the pad within 3x its miss).
    "paper, 20 vertices": ({"vertices": 20}, {}),
    "paper, 25 vertices": ({"vertices": 25}, {}),
    "paper, 40 vertices": ({"vertices": 40}, {}),
    # The same 40 vertices thinned from the 1000 samples' certificate (its pad the smaller).
    "paper, 40 vertices of 1000 samples": ({"vertices": 40, "samples": 1000}, {}),
    # The Gronwall bound with the samples' computed Jacobians (L_f from |Df_k|, not |r| L_1).
    "paper, sensitivities": ({"sensitivities": True}, {}),
    # The boundary case from the boundary samples' exact curvature (rgocp.reach
    # .boundary_curvature), which "auto" skips where Gronwall's pad is small (as here).
    "paper, curvature": ({"orientation_term": "curvature"}, {}),
    "world, rho 0.35": ({"orientation_radius": 0.35}, {}),
    "world, rho 0.5 (1 N)": ({"orientation_radius": 0.5}, _WIDE),
    "body, rate radius 0.005": ({"omega_frame": "body", "omega_radius": 0.005}, {}),
    "body, rate radius 0.02 (1 N)": ({"omega_frame": "body", "omega_radius": 0.02}, _WIDE),
    "body, rate radius 0.02, rate cover (2, 120) (1 N)": (
        {"omega_frame": "body", "omega_radius": 0.02, "omega_cover": [2, 120]},
        _WIDE,
    ),
    "world, rho 0.35 + rate 0.01 + centre 0.03 (1 N)": (
        {"orientation_radius": 0.35, "omega_radius": 0.01, "center_radius": 0.03},
        _WIDE,
    ),
    "axisymmetric, world rate 0.25 (1 N)": (
        {**_AXISYMMETRIC, "omega": (0.25 * _AXIS).tolist(), "samples": 300},
        _WIDE,
    ),
    "axisymmetric, world rate 0.25, 1000 samples (1 N)": (
        {**_AXISYMMETRIC, "omega": (0.25 * _AXIS).tolist(), "samples": 1000},
        _WIDE,
    ),
    "axisymmetric, body rate radius 0.005 (1 N)": (
        {**_AXISYMMETRIC, "omega": [0.05, 0.1, 0.2], "omega_frame": "body", "omega_radius": 0.005},
        _WIDE,
    ),
    "fast body rate 1 rad/s, 100 s": (
        {"omega": [0.2, 1.0, 0.1], "omega_frame": "body"},
        {"N": 100},
    ),
    "world rate 0.3 rad/s, 30 s (1 N)": ({"omega": [0.0, 0.3, 0.0]}, _WIDE),
    "world rate 0.3 rad/s, 60 s (1 N)": ({"omega": [0.0, 0.3, 0.0]}, {"N": 60, **_WIDE}),
    "world rate 0.3 rad/s, 60 s, 1000 samples (1 N)": (
        {"omega": [0.0, 0.3, 0.0], "samples": 1000},
        {"N": 60, **_WIDE},
    ),
    "inertia +-5 %": ({"inertia_tolerance": 0.05}, {}),
    "inertia +-5 %, 300 samples": ({"inertia_tolerance": 0.05, "samples": 300}, {}),
}


def realisations(scenario: dict[str, Any], n: int, seed: int = 0) -> np.ndarray:
    """Grasp positions at ``T_f`` of ``n`` independent realisations, m, shape (n, 3); with the
    rate in the body frame also the extreme realisation of each of :data:`_EXTREME_DIRECTIONS`
    directions (the module docstring), shape (n + 20000, 3)."""
    t, c = scenario["target"], scenario["chaser"]
    rng = np.random.default_rng(seed)

    def ball(radius: float) -> np.ndarray:
        v = rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        r = radius * rng.random(n) ** (1 / 3)
        r[rng.permutation(n)[: n // 2]] = radius
        return v * r[:, None]

    inertia = np.asarray(t["inertia"], float)
    scale = rng.uniform(-1.0, 1.0, (n, 3))
    scale[: n // 2] = np.sign(scale[: n // 2])
    J = inertia * (1 + np.asarray(t["inertia_tolerance"], float) * scale)
    R0 = (
        Rotation.from_rotvec(t["orientation"]).as_matrix()
        @ Rotation.from_rotvec(ball(t["orientation_radius"])).as_matrix()
    )
    rates = np.asarray(t["omega"], float) + ball(t["omega_radius"])
    w0 = np.einsum("kji,kj->ki", R0, rates) if t["omega_frame"] == "world" else rates

    R = independent_rotations(R0, w0, J, c["N"] * c["dt"])
    center, grasp = np.asarray(t["center"], float), np.asarray(t["grasp_point"], float)
    points = center + R @ grasp + ball(t["center_radius"])
    if t["omega_frame"] != "body":
        return points
    # u = Psi(T; d) r of every realisation (R(T) = R0 Psi), then each direction's extreme.
    u = np.einsum("kji,kj->ki", R0, R @ grasp)
    directions = sphere_cover(_EXTREME_DIRECTIONS)[0]
    Ro = Rotation.from_rotvec(t["orientation"]).as_matrix()
    extremes = [
        center
        + _cap_extremes(u, block @ Ro, t["orientation_radius"]) @ Ro.T
        + t["center_radius"] * block
        for block in np.array_split(directions, max(1, len(directions) // 2048))
    ]
    return np.concatenate([points, *extremes])


def _cap_extremes(u: np.ndarray, b: np.ndarray, rho: float) -> np.ndarray:
    """For every unit ``b`` (m, 3): the point of the caps ``{exp(hat(xi)) u_i : |xi| <= rho}``
    (``u`` (n, 3), one cap per realisation) farthest along ``b``, shape (m, 3), m."""
    best = u[np.argmax(b @ u.T, axis=1)]  # the cap's support grows with b.u (docstring)
    size = np.linalg.norm(best, axis=1, keepdims=True)
    along = np.sum(best * b, axis=1, keepdims=True) / size
    angle = np.arccos(np.clip(along, -1.0, 1.0))
    turn = np.minimum(angle, rho)
    # In the plane of u and b: cos(turn) u + sin(turn) |u| e, e the unit of b's part normal to u.
    normal = b - along * best / size
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    e = np.divide(normal, norm, out=np.zeros_like(normal), where=norm > 1e-12)
    return np.cos(turn) * best + np.sin(turn) * size * e


def _miss(points: np.ndarray, truth: np.ndarray) -> float:
    directions = np.concatenate([sphere_cover(3000)[0], ConvexHull(points).equations[:, :3]])
    # In blocks of directions: tens of thousands of points and facets do not fit at once.
    return max(
        float(np.max((truth @ block.T).max(0) - (points @ block.T).max(0)))
        for block in np.array_split(directions, max(1, len(directions) // 2048))
    )


def _row(name: str, overrides: tuple[dict, dict], realisation_count: int) -> dict[str, Any]:
    # The direct Clarabel form: every sample on the grasp sphere is a hull vertex, and the
    # cvxpy form of tens of thousands of cone rows needs gigabytes.
    from ..ocp import ConicRGOCP

    data = scenarios.resolve({"target": overrides[0], "chaser": overrides[1]})
    row: dict[str, Any] = {"case": name}
    truth = realisations(data, realisation_count)
    try:
        scenarios.build(data)  # warm-up (covers, caches)
        start = time.perf_counter()
        tube, problem = scenarios.build(data)
        row["reach ms"] = 1e3 * (time.perf_counter() - start)
    except Exception as exc:  # a refused case is a row too
        row["note"] = f"refused: {exc}"
        return row
    exact = dataclasses.replace(problem, containment="exact")
    certified = ConicRGOCP(exact).solve()
    limit = ConicRGOCP(dataclasses.replace(exact, target=TargetSet(truth))).solve()
    miss = _miss(tube.points[:, -1], truth)
    row.update(
        {
            # "+cap_grid" or "+boundary_curvature": the orientation constants of
            # rgocp.reach.world_orientation or the boundary case of
            # rgocp.reach.boundary_curvature lowered the pad (an exact world-frame rate).
            "bounds": tube.bound
            + (
                "+" + tube.orientation_bound
                if getattr(tube, "orientation_bound", "gronwall") != "gronwall"
                else ""
            ),
            "samples": tube.samples,
            "pad (mm)": 1e3 * float(tube.pad[-1]),
            "bare-hull miss (mm)": 1e3 * miss,
            "pad / miss": float(tube.pad[-1]) / miss if miss > 0 else float("inf"),
            "R_delta (N)": certified.R_delta if certified.success else float("nan"),
            "limit (N)": limit.R_delta if limit.success else float("nan"),
        }
    )
    row["x limit"] = row["R_delta (N)"] / row["limit (N)"]
    if getattr(problem.target, "pad", 0.0) == 0 and hasattr(tube, "boundary_curvature"):
        # The scenario chose the per-direction polytope (rgocp.reach.facet_pad): the hull and
        # its uniform pad, side by side.
        uniform = ConicRGOCP(dataclasses.replace(exact, target=tube.target_set(-1))).solve()
        row["target set"] = "per-direction"
        row["hull + pad R_delta (N)"] = uniform.R_delta if uniform.success else float("nan")
    elif hasattr(tube, "boundary_curvature"):
        row["target set"] = "hull + pad"
    failures = [
        f"{label} program {answer.status}"
        for label, answer in (("certified", certified), ("limit", limit))
        if not answer.success
    ]
    if failures:
        row["note"] = ", ".join(failures)
    return row


COLUMNS = (
    "case",
    "bounds",
    "samples",
    "pad (mm)",
    "bare-hull miss (mm)",
    "pad / miss",
    "R_delta (N)",
    "limit (N)",
    "x limit",
    "reach ms",
    "target set",
    "hull + pad R_delta (N)",
)


def run(
    realisation_count: int = 20_000,
    cases: Sequence[str] | None = None,
    progress: Callable[[dict], None] | None = None,
) -> list[dict]:
    """One row per case of :data:`CASES` (all by default); ``progress`` sees each row."""
    names = list(CASES) if cases is None else list(cases)
    unknown = [name for name in names if name not in CASES]
    if unknown:
        raise ValueError(f"Unknown cases {unknown}; known: {list(CASES)}")
    rows = []
    for name in names:
        rows.append(_row(name, CASES[name], realisation_count))
        if progress is not None:
            progress(rows[-1])
    return rows


def format_table(rows: Sequence[dict]) -> str:
    """A markdown table of :func:`run`'s rows (a row's ``note`` joins its last cell)."""
    return markdown_table(
        rows, COLUMNS, lambda column: "(N)" in column, lambda cell, note: f"{cell}; {note}"
    )

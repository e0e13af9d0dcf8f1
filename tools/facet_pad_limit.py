"""What per-direction pads on a tube's sample hull can reach, exact and certified.

``python tools/facet_pad_limit.py "paper, 20 samples" ["case" ...]``: cases of
``rgocp.bench.hard_tumbles``. At ``T_f``, against 2e4 independent realisations
(``hard_tumbles.realisations``, solve_ivp), prints the R_delta (exact containment, direct
Clarabel, as the benchmark) of

- the certified set (the tube's uniform pad) and the limit (the realisations' hull);
- the hull dilated by its exact uniform miss (``tools/dilated_hull_limit.py``'s bound);
- the polytope ``{n_i.x <= h_i + m_i}`` over the hull's facet normals with ``m_i`` the
  realisations' exact miss along ``n_i``, and the same over the facet normals and a
  400-point sphere cover (``rgocp.reach.facet_pad``'s directions);
- that module's certified per-direction polytope, with its CPU time.
"""

import dataclasses
import sys
import time

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection

from rgocp import scenario as scenarios
from rgocp.bench.hard_tumbles import CASES, _miss, realisations
from rgocp.geometry import TargetSet
from rgocp.geometry.covers import sphere_cover
from rgocp.ocp import ConicRGOCP
from rgocp.reach.facet_pad import SPHERE_DIRECTIONS, direction_pad_set


def _planes(points: np.ndarray, directions: np.ndarray, offsets: np.ndarray) -> TargetSet:
    """The polytope ``{a.x <= offset}`` (its vertices), the points' mean inside it."""
    halfspaces = np.hstack([directions, -offsets[:, None]])
    return TargetSet(HalfspaceIntersection(halfspaces, points.mean(axis=0)).intersections)


def main(name: str) -> None:
    data = scenarios.resolve({"target": CASES[name][0], "chaser": CASES[name][1]})
    truth = realisations(data, 20_000)
    tube, problem = scenarios.build(data)
    exact = dataclasses.replace(problem, containment="exact")

    def solve(target: TargetSet) -> float:
        return ConicRGOCP(dataclasses.replace(exact, target=target)).solve().R_delta

    hull = tube.points[:, -1]
    limit = solve(TargetSet(truth))
    rows = {"certified (uniform pad)": solve(tube.target_set(-1))}
    rows["exact uniform miss"] = solve(TargetSet(hull, _miss(hull, truth)))
    normals = ConvexHull(hull).equations[:, :3]
    for label, directions in (
        ("exact facet misses", normals),
        ("exact misses, facets + sphere", np.concatenate([normals, sphere_cover(400)[0]])),
    ):
        support = (hull @ directions.T).max(axis=0)
        miss = np.maximum((truth @ directions.T).max(axis=0) - support, 0.0)
        rows[label] = solve(_planes(hull, directions, support + miss))
    start = time.process_time()
    certified = direction_pad_set(tube, -1, SPHERE_DIRECTIONS)
    cpu = 1e3 * (time.process_time() - start)
    if certified is not None:
        rows[f"certified per direction ({cpu:.0f} ms CPU)"] = solve(certified[0])
    print(f"{name}: limit {limit:.5f} N, uniform pad {1e3 * tube.pad[-1]:.2f} mm")
    for label, value in rows.items():
        print(f"  {label}: {value:.5f} N ({value / limit:.3f}x)")


if __name__ == "__main__":
    for case in sys.argv[1:] or ["paper, 20 samples"]:
        main(case)

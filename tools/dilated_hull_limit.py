"""What any pad on a tube's sample hull can reach: the hull dilated by its measured true miss.

``python tools/dilated_hull_limit.py "paper, 20 samples" [PAD_M ...]``: a case of
``rgocp.bench.hard_tumbles``; prints the certified R_delta, the R_delta of the samples' hull at
``T_f`` dilated by its own measured miss against 2e4 independent realisations (the smallest pad
of that hull that contains them), of the hull dilated by each ``PAD_M`` (m), and the limit (the
realisations' hull, no pad), all with exact containment and direct Clarabel, as the benchmark.
"""

import dataclasses
import sys

from rgocp import scenario as scenarios
from rgocp.bench.hard_tumbles import CASES, _miss, realisations
from rgocp.geometry import TargetSet
from rgocp.ocp import ConicRGOCP


def main(name: str, pads: list[float]) -> None:
    data = scenarios.resolve({"target": CASES[name][0], "chaser": CASES[name][1]})
    truth = realisations(data, 20_000)
    tube, problem = scenarios.build(data)
    exact = dataclasses.replace(problem, containment="exact")
    hull = tube.points[:, -1]
    miss = _miss(hull, truth)

    def solve(target: TargetSet) -> float:
        return ConicRGOCP(dataclasses.replace(exact, target=target)).solve().R_delta

    limit = solve(TargetSet(truth))
    print(f"{name}: {tube.samples} samples, pad {1e3 * tube.pad[-1]:.2f} mm, miss {1e3 * miss:.2f}")
    print(f"limit {limit:.5f} N; certified {ConicRGOCP(exact).solve().R_delta / limit:.3f}x")
    for pad in [miss, *pads]:
        print(f"hull + {1e3 * pad:.1f} mm: {solve(TargetSet(hull, pad)) / limit:.3f}x")


if __name__ == "__main__":
    main(sys.argv[1], [float(x) for x in sys.argv[2:]])

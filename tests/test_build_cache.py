"""The process-wide cache of :func:`rgocp.ocp.control_set.memo` hands back what a fresh build
computes: problems that differ in one input each (the limits, the start state, the model, the
offsets, the directions, the target's pad), solved one after another with the cache warm, give
bit for bit the rows and answers of the same problems solved with the cache emptied first. A
key that left out one of those inputs would hand one problem another's rows."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from rgocp import scenario as scenarios
from rgocp.ocp import control_set, solve
from rgocp.ocp.control_set import OffsetResponse, discrete_model
from rgocp.ocp.limits import limit_rows

HCW = {"model": "hcw", "mean_motion": 0.05, "N": 10, "dt": 3.0, "v_max": 0.3}
CHANGES = [
    {},
    {"v_max": 0.28},
    {"x0": [1.0, -0.5, 0.2, 0.01, 0.0, -0.01]},
    {"state_upper": [50.0, 50.0, 50.0, 0.29, 0.29, 0.29]},
    {"state_upper": [50.0, 50.0, 50.0, 0.28, 0.29, 0.29]},
    {"offsets": "constant"},
    {"mean_motion": 0.04},
    {"directions": 128},
    {"model": "double_integrator", "mean_motion": 0.0},
]


def _problems():
    base = scenarios.load("paper")
    base["chaser"].update(HCW)
    out = []
    for change in CHANGES:
        scenario = copy.deepcopy(base)
        scenario["chaser"].update(change)
        out.append(scenarios.build(scenario)[1])
    first = out[0]
    padded = copy.copy(first.target)
    padded.pad = first.target.pad + 1e-3
    padded.__dict__.pop("outer_vertices", None)
    return [*out, dataclasses.replace(first, target=padded)]


def _rows_and_answer(problem):
    response = OffsetResponse(*discrete_model(problem)[:2], problem.offsets, 0)
    table = limit_rows(problem, response)
    result = solve(problem, solver="qp:piqp")
    arrays = [table.X.toarray(), table.U.toarray(), table.radius, table.bound]
    return arrays, (result.status, result.certified, result.R_delta, result.cost)


def test_the_cache_hands_back_what_a_fresh_build_computes():
    problems = _problems()
    warm = [_rows_and_answer(p) for p in problems]  # each after the others' entries
    warm += [_rows_and_answer(p) for p in problems]  # and again, every entry a hit
    for i, problem in enumerate(problems):
        control_set._KEPT.clear()
        rows, answer = _rows_and_answer(problem)
        for seen in (warm[i], warm[i + len(problems)]):
            assert all(np.array_equal(a, b) for a, b in zip(seen[0], rows, strict=True)), i
            assert seen[1] == answer, (i, seen[1], answer)
    assert len({w[1][2] for w in warm[: len(problems)]}) >= len(problems) - 2  # they differ

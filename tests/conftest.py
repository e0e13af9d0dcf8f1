"""Fixtures shared by the test modules: the paper's scenario, its target tube and its problem.

Built once per test session (the tube certifies 2000 attitude samples, about a quarter of a
second). The problem and the tube are immutable; the scenario is a shared dict, so a test that
edits one takes ``rgocp.scenario.load("paper")`` (a fresh copy) instead.
"""

from __future__ import annotations

import os

# One BLAS thread, as the `rgocp` command asks (rgocp.cli._one_blas_thread): the tests' dense
# algebra is on small matrices, where OpenBLAS's threads slowed expm-heavy tests 2.6x on the
# 2-core machine. Set before numpy is first imported; a value the caller set is kept.
for _name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402

from rgocp import scenario as scenarios  # noqa: E402


@pytest.fixture(scope="session")
def _paper_built():
    config = scenarios.load("paper")
    tube, problem = scenarios.build(config)
    return config, tube, problem


@pytest.fixture(scope="session")
def paper_scenario(_paper_built):
    """The resolved ``paper`` scenario (shared: do not edit it)."""
    return _paper_built[0]


@pytest.fixture(scope="session")
def paper_tube(_paper_built):
    """The paper scenario's :class:`~rgocp.reach.TargetTube`."""
    return _paper_built[1]


@pytest.fixture(scope="session")
def paper_problem(_paper_built):
    """The paper scenario's :class:`~rgocp.ocp.RGOCP` (frozen)."""
    return _paper_built[2]


def pytest_collection_modifyitems(config, items):
    """The modules with slow tests first, the others after them, each module's tests together
    and in collection order (a stable sort, so module fixtures are still built once).

    Under ``-n auto`` (pytest-xdist) the workers then spend the end of the run on the quick
    modules and finish together; in collection order the slow modules test_world_* came last
    and one worker waited for the other's last slow tube test. Without xdist only the order
    of the modules changes.
    """
    slow = {item.module for item in items if item.get_closest_marker("slow") is not None}
    items.sort(key=lambda item: item.module not in slow)

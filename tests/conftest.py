"""Fixtures shared by the test modules: the paper's scenario, its target tube and its problem.

Built once per test session (the tube certifies 2000 attitude samples, about a quarter of a
second); the problem and the tube are immutable, and the scenario is handed out as a fresh copy
so that a test may edit it.
"""

from __future__ import annotations

import copy

import pytest

from rgocp import scenario as scenarios


@pytest.fixture(scope="session")
def _paper_built():
    config = scenarios.load("paper")
    tube, problem = scenarios.build(config)
    return config, tube, problem


@pytest.fixture
def paper_scenario(_paper_built):
    """The resolved ``paper`` scenario (a copy: edit it freely)."""
    return copy.deepcopy(_paper_built[0])


@pytest.fixture(scope="session")
def paper_tube(_paper_built):
    """The paper scenario's :class:`~rgocp.reach.TargetTube`."""
    return _paper_built[1]


@pytest.fixture(scope="session")
def paper_problem(_paper_built):
    """The paper scenario's :class:`~rgocp.ocp.RGOCP` (frozen)."""
    return _paper_built[2]

"""Sampled reachability: target tubes on SO(3)/SE(3), controlled rollouts, temporal coverage."""

from .attitude_bounds import drift_gains
from .coverage import TemporalCoverage, speed_bound, temporal_coverage
from .lifted import LiftedTube, lifted_tube
from .rollouts import Rollouts, ball_covering_radius, hull_gap, rollouts
from .target import TargetTube, target_tube
from .thinning import thin_dense_tube, thin_tube

__all__ = [
    "LiftedTube",
    "Rollouts",
    "TargetTube",
    "TemporalCoverage",
    "ball_covering_radius",
    "drift_gains",
    "hull_gap",
    "lifted_tube",
    "rollouts",
    "speed_bound",
    "target_tube",
    "temporal_coverage",
    "thin_dense_tube",
    "thin_tube",
]

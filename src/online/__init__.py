"""Online guaranteed interception: bounded-error measurements, set-membership, re-planning.

Built on :mod:`rgocp.reach` and :mod:`rgocp.ocp` (nothing below imports it):
:mod:`~rgocp.online.measurement` (the measurement model and the set-membership update),
:mod:`~rgocp.online.uncertainty` (the chaser's disturbance and measured state, and their bounds),
:mod:`~rgocp.online.loop` (the receding-horizon loop and what it guarantees),
:mod:`~rgocp.online.simulate` (the Monte Carlo harness and its independent checks).
"""

from .loop import (
    MODES,
    OnlineInterception,
    OnlineRun,
    OnlineStep,
    Plan,
    final_tolerance,
    reach_point,
)
from .measurement import (
    ENCLOSURES,
    Consistency,
    Measurement,
    MeasurementModel,
    MomentumBall,
    check_consistency,
    drift_ball,
    drift_radius,
    measured_tube,
    momentum_ball,
    nominal_motion,
)
from .simulate import (
    DISTURBANCES,
    DisturbedPlant,
    LinearPlant,
    RunReport,
    Sensor,
    TrueTarget,
    check_step,
    monte_carlo,
    online_from_scenario,
    sample_truth,
    uncertainty_from_scenario,
)
from .uncertainty import ChaserBounds, ChaserUncertainty, StateMeasurement

__all__ = [
    "DISTURBANCES",
    "ENCLOSURES",
    "MODES",
    "ChaserBounds",
    "ChaserUncertainty",
    "Consistency",
    "DisturbedPlant",
    "LinearPlant",
    "Measurement",
    "MeasurementModel",
    "MomentumBall",
    "OnlineInterception",
    "OnlineRun",
    "OnlineStep",
    "Plan",
    "RunReport",
    "Sensor",
    "StateMeasurement",
    "TrueTarget",
    "check_consistency",
    "check_step",
    "drift_ball",
    "drift_radius",
    "final_tolerance",
    "measured_tube",
    "momentum_ball",
    "monte_carlo",
    "nominal_motion",
    "online_from_scenario",
    "reach_point",
    "sample_truth",
    "uncertainty_from_scenario",
]

r"""Receding-horizon guaranteed interception with a fixed interception time ``T_f``.

Every ``period`` (a multiple of ``dt`` dividing the horizon) the loop reads the chaser's
measured state (bounded error, :mod:`~rgocp.online.uncertainty`) and, when one arrives, a
measurement of the target (:mod:`~rgocp.online.measurement`), possibly late; the target set at
``T_f`` is rebuilt from the measured ball (the certified lifted set by default; the loop uses
only ``tube.target_set(-1)``), and the RG-OCP is re-solved from the measured chaser state over
the remaining horizon. One program is built per (remaining steps, committed steps), with the
limits and the endpoint box tightened by the chaser's uncertainty, and re-solved with the new
target set, nominal endpoint and initial state.

Assumptions: the target's measurement bounds (:class:`MeasurementModel`), the chaser's
disturbance and state-measurement bounds (:class:`ChaserUncertainty`), the dynamics of both.
A target measurement inconsistent with the earlier ones proves the model wrong and is reported
(mode ``model_violation``), and so is a chaser measurement farther from the last one than the
disturbance and measurement bounds allow (uncertainty, step 9); a violation that keeps within
those bounds cannot be seen. A measurement that cannot be read (stamped after the cycle's time,
a chaser state that is not finite) is rejected and the cycle goes on as if it were lost.

What the plans are and what they guarantee (numbered as the code's steps; ``n`` remaining
steps at measurement step ``k``, ``P`` steps per period, ``U`` and ``pi`` the tightening and
the pad of :class:`~rgocp.online.uncertainty.ChaserBounds`):

1. A *committing* plan made at step ``k`` has ``offset_start = P``: its first ``P`` controls
   are the nominal alone, its offset ball acts from the next measurement on. It is certified,
   from the measured state ``x_m``, to reach the target set padded by ``pi(n)`` (its reach at
   ``T_f`` is ``E = {x_nom(T_f) + R G s : |s| <= 1}``, ``G`` the response to one constant offset
   from step ``P``), with every limit tightened by ``U^c(n)`` and the endpoint box by
   ``pi(n)``. So for every chaser state consistent with ``x_m``, every disturbance and every
   offset of its set, the limits hold to ``T_f`` (uncertainty, step 5), and whatever the next
   chaser measurement ``x_m'`` says, the tail rolled out from ``x_m'`` reaches the unpadded set
   ``Y`` and keeps its endpoint box (uncertainty, step 6). Its nominal endpoint box is at
   most ``commit_box`` wide about the estimate (:data:`COMMIT_BOX`): the final offset will
   send the endpoint to the estimate anyway, and a committed nominal that rides the edge of
   the ``delta_nom`` box (the cheapest nominal, 40-50 mm short) leaves that gap to be closed
   by the offset in the last steps, where moving the endpoint costs most. A smaller box only
   removes answers, so every bound here stands, and the recursive step 4 too: the tail's
   endpoint moves by at most ``pi`` and stays within ``commit_box + pi <= delta_nom`` of the
   endpoint (the box is the smaller of the two), inside the final program's box.
2. A *final* plan (``offset_start = 0``, the offset ``s`` chosen now) is certified from
   ``x_m`` for ``Y`` with the limits tightened by ``U^f(n)``; ``s`` sends the plan's endpoint
   to the point of ``E`` nearest to the best estimate ``y_e`` of the grasp point (the measured
   nominal motion's grasp point at ``T_f``), the trust-region problem of :func:`reach_point`.
3. **The chain at a measurement** (the plan in force is the committing plan of the previous
   cycle, made at ``k - P``): (a) a committing re-plan with the new set ``Y'`` (mode
   ``replan``); failing that (b) a final re-plan with ``Y'`` (``final``); failing that (c) a
   final re-plan with the plan in force's own set ``Y`` and endpoint (``final_prior_set``);
   failing that (d) the plan in force made final from ``x_m`` (``kept_final``), checked exactly
   (least-norm witnesses), or, if even that check fails, from its own prediction.
   With ``final_within > 0``, (a) is skipped once the final miss bound a final plan would have
   now is within it (each later commit reaches less and moves its last correction later, which
   costs effort).
   (a') **Stopping when it costs no more** (``cheaper_final``, the default). A certified
   committing re-plan is made final at once (mode ``final``, its offset ``s`` towards ``y_e``
   chosen now and applied from the next measurement on) when its controls with that offset,
   ``F = sum_j |u_j + R s 1[j >= P]|^2``, cost no more than its nominal alone, ``C = sum_j
   |u_j|^2``, and the final miss bound it would have (below) is within ``delta_nom``. The
   second condition keeps the rule from giving up information the miss needs: on HCW at
   ``n = 0.04`` rad/s ``F <= C`` held at the first measurements, where the bound of a final
   plan was 92-245 mm (the drift over the remaining horizon), and 4 of 10 runs missed by
   more than ``delta_nom`` (54-152 mm); waiting for the bound, those runs went final at
   ``t = 16`` s with bounds of 48-50 mm and misses of at most 31 mm. The reasoning for the
   first, a rule and not a theorem: kept committing, the loop spends this nominal's first
   ``P`` controls and then the later plans' controls, that is ``C`` plus the changes the
   later plans make, and late in the horizon those changes are mostly increases
   (each commit reaches less, so it pulls its nominal endpoint towards the set and its
   effort-to-go rises from about step ``N - 10`` on, measured on the paper's problem), while
   ``F`` is exactly what stopping spends. A later measurement could lower the effort-to-go
   (an estimate nearer the chaser), so ``F <= C`` does not prove that stopping is cheaper; the
   benchmark measures what it saves and what it costs in miss. The plan keeps the guarantee
   of a final plan (step 2): its reach from ``x_m`` contains the target set padded by
   ``pi(n)``, and its limits hold for every offset with ``U^c(n) >= U^f(n)`` (uncertainty,
   step 5); the final miss argument below holds with its own ``E``. The price is
   information: the measurements after it are not used, so the final miss bound is the one of
   this measurement (larger by the drift over the periods left).
   (a'') **Spending the miss budget** (``miss_budget > 0``; ``delta_nom`` by default). A final
   offset need not send the endpoint to ``z0``, the point of ``E`` nearest to ``y_e``: with
   ``b`` the final miss bound of the information used (below), an offset whose endpoint ``z``
   lies within ``r = miss_budget - b`` of ``z0`` ends within ``b + |z - z0| <= miss_budget`` of
   the truth (the triangle inequality on the final miss argument). Every offset of the unit
   ball is certified (the limits hold for every control of the set, the endpoint is the
   plan's own), so nothing of the guarantee changes but the miss bound, which the run
   reports as ``b + |z - z0|``. The loop moves the offset from ``s0`` towards the one that
   spends least, as far as the unit ball and ``r`` allow (:meth:`_final_offset`), and the
   stop rule (a') compares with that offset. This is the closed loop's use of ``delta_nom``:
   the open-loop nominal ends anywhere within ``delta_nom`` of the prior estimate (and saves
   effort there); with ``miss_budget = delta_nom`` the closed loop ends within ``delta_nom``
   of the truth whenever ``b <= delta_nom``, and the smaller the final uncertainty ``b``, the
   more of the budget goes to effort. Where ``b > miss_budget`` there is no room (``r = 0``:
   the offset is ``s0``) and the run's bound is ``b`` itself, beyond ``delta_nom``: lost
   measurements do that (their bounds are those of the older information), and no offset can
   do better, since ``b`` bounds what the information used cannot tell. Measured (red team
   rv35, the bench's bounds, adversarial losses): every chaser measurement lost, every
   target measurement received, ``b = 77.8`` mm and a miss of 64 mm (about 45 mm of ``b`` is
   the disturbance's reach ``W`` over the 30 s since the last chaser measurement); every
   target measurement lost, ``b = 187`` mm and a miss of 86 mm.
   (e) **Final again** (``final_again``, the default). After the final plan the loop keeps
   measuring: each later cycle updates the information as any cycle does (a measurement
   inconsistent with the model is a violation, reported; the plan in force and its offset
   are then finished), makes a final re-plan (b) with the new set and estimate from the
   measured state, and gives it its offset by (a'') with the room of its own miss bound
   ``b'``. It replaces the plan in force only where its controls to go with that offset cost
   less than the plan in force's with its offset (both exact sums of planned controls) and
   its final miss bound ``b' + |z' - z0'|`` is within the larger of ``miss_budget`` and the
   plan in force's (so the run's bound never grows past both);
   otherwise, or if (b) is not certified, the plan in force and its offset stay (mode
   ``kept``, recorded in :attr:`OnlineRun.kept`, not a step: it claims nothing new), and the
   cycles end there: no measurement is used after it. Measured on the paper's problem (aim
   row, 24 runs, re-planning to the end): the re-plans were cheaper at the first one to four
   cycles after the stop (t = 19 to 23 s), then dearer (t = 20 to 26 s), then not certified
   from t = 24 s on (a final re-plan's reach from few steps no longer contains the set); 3 of
   the 43 cheaper ones came after a dearer one. Those cycles cost up to 93 ms CPU (DAQP
   proving infeasibility); ending at the first kept cycle left the median effort the same
   (to 1e-6, on these 24 runs and on 40 others) and the mean 3e-4 and 7e-4 N^2 higher. Why the
   guarantee stands: a final plan's claims (step 2, and the final miss argument below) are
   made from its own measured state and hold to ``T_f`` whatever comes later, so keeping it
   needs nothing; a replacement is a final plan of step 2 made from this cycle's measured
   state, certified for the new set ``Y'`` (which contains the truth while the model holds),
   with its limits tightened by ``U^f`` for every offset of its ball, so the guarantee and
   the final miss argument hold with its own ``E``, ``b'`` and ``|z' - z0'|``, within
   ``miss_budget``; the run's miss bound is that of the plan in force at the end. So no
   fallback is needed here: a failed re-plan leaves a certified plan in force. Why it
   saves effort: ``b'`` falls with every measurement (the drift to ``T_f`` is shorter), so
   the room of (a'') grows, and a shift of the endpoint by ``r`` with ``m`` steps left moves
   each control by about ``r / m^2``, so the same room takes more off the tail's controls the
   later it is spent; and the plan in force's controls to go only fall (in the planning
   model; the controls are planned, the disturbance moves the state, not them). Measured on
   the paper's problem (bench aim row, 200 runs): median effort 2.9310 -> 2.9236 N^2 against
   the open-loop nominal's 2.9251 (BENCHMARKS.md).
4. **Recursive feasibility of (c).** The plan in force's tail, shifted to start now, rolled out
   from ``x_m`` (its committed segment executed, the disturbance acting), is a feasible point of
   (c): its reach moved by at most ``pi`` and contains ``Y`` (step 1); its nominal endpoint
   stays in the box (tightened by ``pi``); its facet rows are those of (c) (the same ``G``, the
   offset from the same global step, and the same directions); its limit rows, moved by the
   state shift, still meet those of (c), tightened by ``U^f(n - P)``, because ``U^c(n)``
   leaves exactly that room (uncertainty, step 5). So (c) is feasible whenever the model holds,
   and its optimum costs no more than the tail. The tail is also the candidate of (d), which
   is used only when every solve fails: a fallback says so in the step's ``why``. The velocity
   rows are per component where the components' bounds differ
   (:meth:`OnlineInterception.limits_for`), which gives every component its room at the
   samples and sub-grid points (the one scalar ``v_max`` tightened by the largest bound did
   not: -1.4e-4 m/s at ``n = 0.05``, ``dt = 1`` s). **Between samples** (components that bend
   within an interval, HCW's velocities; :mod:`rgocp.ocp.between_samples`) the rows at the
   grid points are those of the samples and move alike, and each row also carries an
   a-priori curvature allowance ``(a + b R) h^2 / 8``. Its ``a`` comes from a bound ``X`` of
   ``|x_c|`` over every answer; built from the program's own start and horizon it moved with
   the start state (5 m farther raises it), so the tail met the next program's rows with less
   room than its move needed. The loop gives every program one ``X`` for the whole run
   (:attr:`OnlineInterception.state_bound`: the truth keeps ``|v_c| <= v_max``, every state
   the loop plans from is within ``dev_c = ghat_c(N) + D_c(N)`` of the truth, so velocities
   within ``v_max + dev_c`` and positions within ``|x0_c| + 2 dev_c + max_c V_c T_f``), and
   then ``a``, the grid ``Q`` (from the same ``X``) and the points are the same in every
   program. ``b`` (per unit ``R``) is a largest value over the intervals of the response's
   reach and offset gain; the final program of ``m = n - P`` steps has the response of the
   committing one's intervals ``P..n-1`` (time invariance, offsets from step ``P``), whose
   first ``P`` intervals contribute zero, so its ``b`` is the same. So the shifted tail meets
   (c)'s rows between samples too, (c) is feasible whenever the model holds, and every answer
   of (c)'s rows passes the exact re-check as long as ``X`` bounds it (the same argument the
   a-priori bound rests on everywhere). A fallback (d) without a model violation is then a
   solver failure, and the step's ``why`` says so.
5. **Late and lost measurements.** A dropped target measurement changes nothing of the
   target's information: the chain runs with the last accepted set and estimate (``source``
   says which). A measurement made ``d`` s before the cycle is tested against the prior at its
   own time and its tube runs from its own time to ``T_f``; one not after the last accepted
   measurement (or, before any, made at or before ``t = 0``, where the prior holds) is
   ignored (``stale``). The chaser's measurements likewise (uncertainty, step 7): a lost one,
   one older than ``chaser_delay`` or one not newer than the last accepted leaves the last
   accepted measurement in use, and the cycle plans from the state predicted from it under
   the controls applied since (``chaser_source`` says which, ``bounds`` the age); a late one
   is predicted from its own time. Every tightening, pad and miss bound is then that of the
   information's age bucket (``j`` periods: the programs are built per bucket), and each
   committing plan leaves the room that the next cycle needs whether its chaser measurement
   arrives on time, late or not at all, so the recursive step 4 holds through any losses.

Final miss. The chaser ends within ``rho_0(h_c) + W(h_c)`` (uncertainty, step 6; ``h_c`` from
the chaser state the offset was chosen from) of ``z0 = proj_E(y_e)`` (of the endpoint ``z`` of
the offset chosen, ``|z - z0|`` from ``z0``, under step 3 (a'')). The truth ``y`` is in ``E``
(convex), and the projection onto a convex set is non-expansive towards its points, so
``|z0 - y| <= |y_e - y|``. The truth's orientation and the estimate's start within ``eps_R`` and
``eps_omega`` of each other at the target measurement's time ``t_m``; by the drift bound of
:func:`~rgocp.reach.drift_gains` they end within ``d = L_theta(h) eps_R + L_omega(h)
eps_omega`` rad, ``h = T_f - t_m``, so the grasp points are within ``2 |g| sin(d / 2)`` plus the
position uncertainty of the body origin: :func:`final_tolerance`, and the run's
``tolerance_m`` is the sum (plus ``|z - z0|``). It holds whenever the model holds (no
violation reported).

What is *not* claimed: feasibility of the committing re-plan (a), which reaches less each period
(the loop then goes final, with the guarantee), feasibility of a final re-plan after the final
plan (step 3 (e): the plan in force then stays), and anything after a model violation (the loop
stops updating, finishes the plan in force towards the last consistent estimate and reports
the violation).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from time import perf_counter, process_time
from typing import Any, Protocol

import numpy as np

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..dynamics import LinearDynamics, RigidBody
from ..errors import InvalidInputError
from ..geometry import GeodesicBall, TargetSet
from ..ocp import QPRGOCP, RGOCP, ConicRGOCP, ConvexRGOCP
from ..ocp.assemble import RawAnswer, assemble
from ..ocp.containment import CERTIFICATE_MARGIN
from ..ocp.control_set import least_norm_map
from ..ocp.problem import Halfspace
from ..ocp.registry import get_backend
from ..ocp.solve import with_exact_form
from ..reach import drift_gains
from ..status import Status
from .condensed import CondensedQP
from .measurement import (
    ENCLOSURES,
    Measurement,
    MeasurementModel,
    _drift_ball,
    check_consistency,
    drift_radius,
    measured_tube,
    momentum_ball,
    nominal_motion,
)
from .uncertainty import ChaserBounds, ChaserUncertainty, StateMeasurement

__all__ = [
    "MODES",
    "OnlineInterception",
    "OnlineRun",
    "OnlineStep",
    "Plan",
    "final_tolerance",
    "reach_point",
]

#: Facet directions of the QP path (within 2 % of the exact ellipsoid on the paper's problem).
QP_DIRECTIONS = 256

#: PIQP's settings for the loop's programs: the KKT system with the inequalities condensed and
#: three Ruiz scaling passes instead of ten. On the paper's re-plans that is 12 iterations
#: instead of 14 and 0.96 ms instead of 1.35 per solve, the same answers to the solver's
#: tolerance (every one re-checked exactly); the multistage KKT solver took 25 ms.
PIQP_SETTINGS = {"kkt_solver": "sparse_ldlt_cond", "preconditioner_iter": 3}

#: OSQP's settings for the loop's programs: its ADMM tolerances ten times tighter than the
#: registry's 1e-7 (polish on, as there). At 1e-7 every re-plan of the red team's run
#: (``repro_osqp_fallback.py``: w_max 1e-4, chaser measurements late and lost) missed the exact
#: re-check by 1e-7 to 2.6e-7 relative beyond the certificate margin (1e-6) and the loop fell
#: back; at 1e-8 (and 1e-9) none did, at about 1.1 s CPU per cycle (1e-9: 1.3 s).
OSQP_SETTINGS = {"eps_abs": 1e-8, "eps_rel": 1e-8}

#: The settings of the loop's programs, by solver (the registry's defaults otherwise).
SOLVER_SETTINGS = {"qp:piqp": PIQP_SETTINGS, "qp:osqp": OSQP_SETTINGS}

#: Half-width of the committing re-plans' nominal endpoint box about the estimate, m (module
#: docstring, step 1): 0.01 m where the box of ``delta_nom`` let the committed nominal ride
#: 40-50 mm short of the estimate and the final offset close that gap in the last steps
#: (paper, 20 runs: median effort 2.943 -> 2.933 N^2, the least to the runs' own endpoints
#: 2.905; misses and bounds unchanged; over 200 runs the medians agree, 2.9536 and 2.9535).
COMMIT_BOX = 0.01

#: How many cycles ahead a measurement's tube also gives the nominal orientation, the next
#: priors (:meth:`OnlineInterception._next_times`): the next accepted measurement is almost
#: always one of these (three lost in a row at the bench's 10 % lost and 10 % late is about
#: 1e-3), and any other time's ball is integrated when it is needed. Each output time costs
#: the integration of every sample there: all later cycles (up to 28 times, 56 with a delay)
#: took the paper's tube integrations 2.84 ms against 2.28 with the tube's 2 times alone.
PRIOR_CYCLES = 3

#: What a cycle can end in (module docstring, step 3).
MODES = ("replan", "final", "final_prior_set", "kept_final", "model_violation")


class Plant(Protocol):
    """The chaser as the loop sees it: its measured state and one control interval.

    ``measure()`` returns the state measured now (an array), a
    :class:`~rgocp.online.uncertainty.StateMeasurement` (made at its own time: late), or None
    (lost).
    """

    def measure(self) -> np.ndarray | StateMeasurement | None: ...

    def apply(self, u: np.ndarray) -> None: ...


@dataclass(frozen=True)
class Plan:
    """A certified control set in force, from global step ``start``.

    Attributes
    ----------
    start : int
        Global step index of ``u[0]``.
    x0 : ndarray, shape (n,)
        The (measured) chaser state at ``start`` the plan is rolled out from.
    u : ndarray, shape (N - start, m)
        Nominal controls to ``T_f``.
    R : float
        Offset radius.
    offset_start : int
        First index of ``u`` whose control carries the offset.
    target : TargetSet
        The target set it was certified for, at ``T_f`` (without its pad).
    endpoint : ndarray, shape (d,)
        The nominal endpoint of its box, m.
    pad : float
        ``pi``: the target set was certified padded by it, m (module docstring, step 1).
    age : int
        The age bucket of the chaser information ``x0`` comes from (uncertainty, step 7).
    """

    start: int
    x0: np.ndarray
    u: np.ndarray
    R: float
    offset_start: int
    target: TargetSet
    endpoint: np.ndarray | None = None
    pad: float = 0.0
    age: int = 0


@dataclass
class OnlineStep:
    """One measurement cycle.

    Attributes
    ----------
    t : float
        Time, s.
    k : int
        Global step index.
    mode : str
        One of :data:`MODES` (module docstring, step 3).
    status, reason : str
        Of the re-plan (of the last one tried).
    why : str
        Why this mode, in words (which solves failed, what the fallback used).
    source : str
        The target information used: ``measured``, ``late by d s``, ``dropped`` or ``stale``
        (the last accepted set then).
    radius : float
        Bound of the orientation uncertainty at ``T_f`` of the information used, rad.
    diameter : float
        Diameter of the target set used, m.
    R_delta : float
        Offset radius of the plan in force, N.
    cycle_ms, tube_ms, solve_ms, build_ms : float
        Wall times: the whole cycle, the tube update, the re-plan solves, program builds.
    cycle_cpu_ms : float
        CPU time of the process over the cycle (what the cycle costs on an unshared core).
    plan : Plan
        The plan in force after the cycle (offsets free from its ``offset_start``).
    target : TargetSet
        The target set of the information used at ``T_f``.
    estimate : ndarray, shape (3,)
        Best estimate of the grasp point at ``T_f``, m.
    omega_norm : float
        Norm of the measured rate the estimate comes from, rad/s.
    reference : ndarray, shape (n,)
        The chaser state the plan in force is claimed from at this step (the measured one, or
        for ``kept_final`` possibly the plan's prediction).
    reference_step : int
        The step whose chaser state ``reference`` is (the plan's start for a prediction).
    reference_age : int
        The age bucket of the chaser information ``reference`` comes from (uncertainty,
        step 7): 0 measured now, ``j`` at most ``j`` periods old.
    chaser_source : str
        The chaser information used: ``measured``, ``late by d s``, or ``lost`` / ``too
        late`` / ``stale`` with the time of the last accepted measurement it is predicted from.
    pad : float
        The target set is claimed reached from ``reference`` padded by this, m.
    bounds : dict
        The bounds used: ``w_max``, ``eps_position``, ``eps_velocity``, ``chaser_age_s`` (the
        age of the chaser information), ``age_bucket``, ``tightening`` (per component, of the
        plan made), ``v_max_used``, ``delta_nom_used``, ``pad_m``.
    """

    t: float
    k: int
    mode: str
    status: str
    reason: str
    radius: float
    diameter: float
    R_delta: float
    cycle_ms: float
    tube_ms: float
    solve_ms: float
    build_ms: float
    plan: Plan
    target: TargetSet
    estimate: np.ndarray
    omega_norm: float
    tube: Any = None
    cycle_cpu_ms: float = float("nan")
    why: str = ""
    source: str = "measured"
    reference: np.ndarray | None = None
    reference_step: int = 0
    reference_age: int = 0
    chaser_source: str = "measured"
    pad: float = 0.0
    bounds: dict[str, Any] = field(default_factory=dict)


@dataclass
class OnlineRun:
    """The record of one interception.

    Attributes
    ----------
    steps : list of OnlineStep
    states : ndarray, shape (N+1, n)
        Chaser states at the sample times, as the plant reports them (the true ones in the
        harness).
    controls : ndarray, shape (N, m)
        Controls applied.
    final_step : int or None
        Index in ``steps`` of the cycle that made the plan final (None: the initial plan).
    last_final : int or None
        Index in ``steps`` of the final plan in force at the end, whose offset is ``offset``:
        ``final_step`` or a later final re-plan that spends less (module docstring, step 3
        (e)).
    offset : ndarray, shape (m,)
        The constant offset of the final plan.
    tolerance_m : float
        The final miss bound of this run (module docstring; inf after a violation).
    model_violation : str or None
    kept : list of OnlineStep
        The cycle after the final plan that kept it (mode ``kept``, module docstring, step 3
        (e); at most one): recorded for its times, it claims nothing new, so it is not one of
        ``steps``.
    """

    initial: Plan
    steps: list[OnlineStep] = field(default_factory=list)
    states: np.ndarray | None = None
    controls: np.ndarray | None = None
    final_step: int | None = None
    last_final: int | None = None
    offset: np.ndarray | None = None
    tolerance_m: float = float("inf")
    model_violation: str | None = None
    kept: list[OnlineStep] = field(default_factory=list)

    @property
    def effort(self) -> float:
        """``sum_k |u_k|^2`` of the applied controls, N^2."""
        return float(np.sum(self.controls**2))


@dataclass
class _TargetInfo:
    """The last accepted target information: the set at ``T_f``, the estimate, and the
    measurement it came from (None: the prior); ``ahead`` its certified orientation balls at
    later times (absolute times (T,), centres (T, 3, 3), radii (T,)), the next priors: the
    prior's on the cycle grid, a measurement's at :meth:`OnlineInterception._next_times`
    from its tube's integration (None where the tube gives none: a ball is then integrated
    when it is needed, :meth:`OnlineInterception._prior_ball`)."""

    target: TargetSet
    estimate: np.ndarray
    measurement: Measurement | None
    omega_norm: float
    radius: float
    tube: Any = None
    ahead: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class _ChaserInfo:
    """The last accepted chaser measurement: the state ``x`` measured at ``t`` s."""

    t: float
    x: np.ndarray


def _padded(target: TargetSet, extra: float) -> TargetSet:
    """``target`` with its pad grown by ``extra`` m: the same hull, not recomputed."""
    out = copy.copy(target)
    out.pad = target.pad + float(extra)
    out.__dict__.pop("outer_vertices", None)  # the one cached value that depends on the pad
    return out


def reach_point(G: np.ndarray, R: float, e: np.ndarray) -> np.ndarray:
    """The offset ``s`` (|s| <= 1) of ``min |R G s - e|``: the nearest point of the reach.

    The least-norm witness ``G^+ e / R`` when its norm is at most 1 (``e`` is reached);
    otherwise the trust-region solution ``s(l) = (R^2 G^T G + l I)^{-1} R G^T e`` with
    ``|s(l)| = 1``, ``l > 0`` found by bisection (``|s(l)|`` decreases in ``l``).

    Parameters
    ----------
    G : ndarray, shape (d, m)
    R : float
    e : ndarray, shape (d,)
        Wanted endpoint minus the nominal endpoint, m.
    """
    m = G.shape[1]
    if R <= 0:
        return np.zeros(m)
    pinv, _ = least_norm_map(G)
    s = pinv @ e / R
    if np.linalg.norm(s) <= 1.0:
        return s
    H, g = R * R * G.T @ G, R * G.T @ e
    low, high = 0.0, float(np.linalg.norm(g)) + 1e-300  # |s(high)| <= |g| / high = 1
    for _ in range(200):
        mid = 0.5 * (low + high)
        if np.linalg.norm(np.linalg.solve(H + mid * np.eye(m), g)) > 1.0:
            low = mid
        else:
            high = mid
        if high - low <= 1e-15 * high:
            break
    s = np.linalg.solve(H + high * np.eye(m), g)
    return s / max(1.0, float(np.linalg.norm(s)))


def final_tolerance(
    body: RigidBody,
    model: MeasurementModel,
    h: float,
    omega_norm: float,
    grasp_point: np.ndarray,
    center_radius: float = 0.0,
) -> float:
    """The target's part of the final miss after a measurement at ``T_f - h`` (module docstring).

    ``2 |g| sin(d / 2) + center_radius`` with ``d = L_theta(h) eps_R + L_omega(h) eps_omega``
    (+ the tube's integration allowance), ``L`` from :func:`~rgocp.reach.drift_gains` with the
    initial speed bound ``omega_norm + eps_omega``; m.
    """
    L_theta, L_omega = drift_gains(
        body.principal_moments,
        float(omega_norm) + model.eps_omega,
        np.array([float(h)]),
        body.omega_frame,
    )
    d = float(L_theta[0] * model.eps_R + L_omega[0] * model.eps_omega) + 1e-8
    chord = 2.0 * np.sin(min(d, np.pi) / 2.0)
    return float(np.linalg.norm(grasp_point) * chord + center_radius)


class OnlineInterception:
    """The receding-horizon loop for one scenario; programs cached per remaining horizon.

    Parameters
    ----------
    problem : RGOCP
        The open-loop problem (linear dynamics); its ``target`` is the prior set at ``T_f``, its
        ``nominal_endpoint`` the prior estimate and its ``x0`` the chaser's measured state at 0.
    body : RigidBody
        The target's dynamics with its nominal rate and rate radius (as the prior was built).
    initial : GeodesicBall
        The initial orientation ball.
    period : float
        Time between measurements, s: a multiple of ``dt`` that divides ``T_f``.
    model : MeasurementModel
        Must be tighter than the initial orientation uncertainty.
    grasp_point : array_like, shape (3,)
        Body frame, m.
    center : array_like, shape (3,) or (N+1, 3)
        Body-origin position on the grid ``dt * arange(N + 1)``, m (linear between its points,
        where a late measurement needs it).
    center_radius : float
        Position uncertainty of the body origin, m (not measured).
    samples : int
        Orientation samples of the measured tubes.
    solver : str
        A registry name (:func:`rgocp.ocp.available_backends`): ``qp:*`` builds
        :class:`~rgocp.ocp.QPRGOCP` with the facet containment (:data:`QP_DIRECTIONS`
        directions; with the problem's ``containment="auto"``, a re-plan whose facet program
        is restricted tries the exact form, :func:`~rgocp.ocp.solve.with_exact_form`), for
        ``qp:daqp`` (the default) condensed
        (:class:`~rgocp.online.condensed.CondensedQP`); ``conic:clarabel`` builds
        :class:`~rgocp.ocp.ConicRGOCP`, the exact containment straight to Clarabel;
        ``cvxpy:*`` builds :class:`~rgocp.ocp.ConvexRGOCP` with the problem's containment.
        The IPOPT baseline builds nothing once and is refused.
    enclosure : {"lifted", "prism", "polytope"}
        Of the measured tubes (:func:`~rgocp.online.measurement.measured_tube`).
    tube_options : dict
        Passed on to the tube function of the measured tubes.
    uncertainty : ChaserUncertainty, optional
        The chaser's disturbance and state-measurement bounds (none by default).
    rebuild : bool
        Build every program anew at every cycle (the baseline of the benchmark).
    final_within : float
        Go final at the first measurement whose final miss bound (target's part plus
        chaser's, module docstring) is at most this, m, skipping the committing re-plan: the
        commits that would follow cost effort (each reaches less, the last correction comes
        late) for a bound already good enough. 0 (the default): commit to the end.
    cheaper_final : bool
        Make a committing re-plan final at once where its controls with the offset towards
        the estimate cost no more than its nominal alone and the final miss bound is within
        ``delta_nom`` (module docstring, step 3 (a')); False: commit while a commit is
        certified.
    miss_budget : float
        The final miss bound the final offset may spend up to, m (module docstring, step 3
        (a'')): the offset moves from the nearest point to the estimate towards the cheapest
        one while the bound stays within it. None (the default): the problem's ``delta_nom``
        (the room the open-loop nominal has; 0 without one); 0: the nearest point.
    commit_box : float
        Half-width of the committing re-plans' nominal endpoint box about the estimate, m,
        where it is smaller than ``delta_nom`` less the pad (module docstring, step 1;
        :data:`COMMIT_BOX`); 0: the box of ``delta_nom``.
    chaser_delay : float
        The oldest chaser measurement the loop uses, s, ``0 <= chaser_delay < period``: an
        older one counts as lost (module docstring, step 5; 0: only measurements made at the
        cycle's time).
    final_again : bool
        After the final plan, keep measuring and replace it by a final re-plan whose controls
        to go, with its own offset, cost less, until a cycle keeps it (module docstring, step 3
        (e)); False: no measurement is used after the final plan.
    """

    def __init__(
        self,
        problem: RGOCP,
        body: RigidBody,
        initial: GeodesicBall,
        period: float,
        model: MeasurementModel,
        *,
        grasp_point: object,
        center: object = (0.0, 0.0, 0.0),
        center_radius: float = 0.0,
        samples: int = 50,
        solver: str = "qp:daqp",
        enclosure: str = "lifted",
        tube_options: dict[str, Any] | None = None,
        uncertainty: ChaserUncertainty | None = None,
        rebuild: bool = False,
        final_within: float = 0.0,
        cheaper_final: bool = True,
        chaser_delay: float = 0.0,
        miss_budget: float | None = None,
        commit_box: float = COMMIT_BOX,
        final_again: bool = True,
    ) -> None:
        if not isinstance(problem, RGOCP) or not isinstance(problem.dynamics, LinearDynamics):
            raise InvalidInputError(
                "Expected `problem` to be an RGOCP with linear dynamics for the online loop."
            )
        if not isinstance(model, MeasurementModel):
            raise InvalidInputError(f"Expected `model` to be a MeasurementModel, got {model!r}.")
        if not isinstance(initial, GeodesicBall):
            raise InvalidInputError(f"Expected `initial` to be a GeodesicBall, got {initial!r}.")
        if enclosure not in ENCLOSURES:
            raise InvalidInputError(f"Expected `enclosure` in {ENCLOSURES}, got {enclosure!r}.")
        uncertainty = ChaserUncertainty() if uncertainty is None else uncertainty
        if not isinstance(uncertainty, ChaserUncertainty):
            raise InvalidInputError(
                f"Expected `uncertainty` to be a ChaserUncertainty, got {uncertainty!r}."
            )
        period = as_positive_float(period, "period")
        steps = period / problem.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise InvalidInputError(
                f"Expected `period` to be a multiple of dt = {problem.dt:g} s, got {period:g} s."
            )
        self.P = round(steps)
        if problem.N % self.P:
            raise InvalidInputError(
                f"Expected `period` to divide the horizon T_f = {problem.N * problem.dt:g} s, "
                f"got {period:g} s ({problem.N} steps are not a multiple of {self.P})."
            )
        if model.eps_R >= initial.radius:
            raise InvalidInputError(
                f"Expected `eps_R` smaller than the initial orientation uncertainty "
                f"{initial.radius:g} rad (a measurement must tell more than the prior), got "
                f"{model.eps_R:g} rad."
            )
        center = as_finite_array(center, "center")
        if center.shape == (3,):
            center = np.broadcast_to(center, (problem.N + 1, 3)).copy()
        if center.shape != (problem.N + 1, 3):
            raise InvalidInputError(
                f"Expected `center` to have shape (3,) or ({problem.N + 1}, 3), got {center.shape}."
            )
        self.problem, self.body, self.model, self.initial = problem, body, model, initial
        self.grasp_point = as_finite_array(grasp_point, "grasp_point", (3,))
        self.center = center
        self.center_radius = as_positive_float(center_radius, "center_radius", allow_zero=True)
        self.period, self.samples = period, as_positive_int(samples, "samples", 4)
        self.backend = get_backend(solver, argument="solver")
        if self.backend.family == "nlp":
            raise InvalidInputError(
                f"Expected `solver` to be a backend whose program is built once (qp:, conic: or "
                f"cvxpy:), got {self.backend.name!r}: the IPOPT baseline rebuilds at every solve."
            )
        self.solver, self.enclosure = self.backend.name, enclosure
        self.tube_options = dict(tube_options or {})
        self.uncertainty, self.rebuild = uncertainty, bool(rebuild)
        self.final_within = as_positive_float(final_within, "final_within", allow_zero=True)
        self.cheaper_final = bool(cheaper_final)
        if miss_budget is None:
            miss_budget = problem.delta_nom or 0.0
        self.miss_budget = as_positive_float(miss_budget, "miss_budget", allow_zero=True)
        self.commit_box = as_positive_float(commit_box, "commit_box", allow_zero=True)
        self.final_again = bool(final_again)
        self.chaser_delay = as_positive_float(chaser_delay, "chaser_delay", allow_zero=True)
        if self.chaser_delay >= period:
            raise InvalidInputError(
                f"Expected `chaser_delay` shorter than `period` = {period:g} s, got "
                f"{self.chaser_delay:g} s."
            )
        # a_n of uncertainty step 7: a late measurement, if accepted, is of bucket 1.
        self.next_age = period if self.chaser_delay > 0 else 0.0
        self._partial: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        # Functions of a measurement's time alone (_next_times, _center_at), kept per time.
        self._later: dict[float, np.ndarray] = {}
        self._centers: dict[float, np.ndarray] = {}
        self._tube_checked = False  # whether a measured tube has checked the tube's inputs
        self.programs: dict[tuple[int, int, int], Any] = {}
        self._limits: dict[tuple[int, int, int], dict[str, Any]] = {}
        self._responses: dict[tuple[int, int], np.ndarray] = {}
        self._pads: dict[tuple[int, int, int], float] = {}
        self.Ad, self.Bd = problem.dynamics.discretize(problem.dt)
        self.pos = problem.position_indices
        dyn = problem.dynamics
        self.bounds = ChaserBounds(
            dyn.A, dyn.position_indices, dyn.velocity_indices, problem.dt, problem.N, uncertainty
        )
        self.state_bound = self._state_bound()
        self.momentum = momentum_ball(body, initial, body.omega, body.omega_radius)
        self.measurement_steps = list(range(self.P, problem.N, self.P))
        self.prior_info = self._ahead(
            _TargetInfo(problem.target, problem.nominal_endpoint, None, 0.0, np.nan)
        )
        start = self._initial_start = self.P if self.measurement_steps else 0
        self.initial_plan_made = False
        self.initial_result = self._solve(
            problem.N, start, problem.x0, problem.target, problem.nominal_endpoint
        )[0]
        r = self.initial_result
        self.initial_plan = (
            Plan(
                0,
                problem.x0,
                r.u_nominal,
                r.R_delta,
                start,
                problem.target,
                problem.nominal_endpoint,
                self.bounds.pad(problem.N, start, next_age=self.next_age),
            )
            if r.certified
            else None
        )
        self.initial_plan_made = True

    def _tightened(self) -> str:
        """What the chaser's uncertainty took off the user's limits for the initial plan, in
        words (a refusal's numbers are those of the tightened program), or ""."""
        if self.uncertainty.exact:
            return ""
        p0 = self.problem
        limits = self.limits_for(p0.N, self._initial_start)
        words = [f"the target set padded by {limits['pad_m']:.4g} m"]
        if p0.v_max is not None:
            words.insert(0, f"`v_max` {p0.v_max:.4g} -> {limits['v_max']:.4g} m/s")
        return (
            "; its numbers are the program's, whose limits the chaser's uncertainty tightened ("
            + ", ".join(words)
            + "): a limit must rise by the amount named from the scenario's own value"
        )

    def _state_bound(self) -> np.ndarray | None:
        """One bound of ``|x_c|`` for every answer of every program of the loop (module
        docstring, step 4), or None without ``v_max``.

        The truth keeps ``|v_c| <= v_max`` (the guarantee) and starts within ``dev_c`` of
        ``x0``; every chaser state the loop plans from is within ``dev_c = ghat_c(N) +
        D_c(N)`` of the truth (uncertainty, steps 2, 3 and 7, any age); an answer keeps its
        velocities within ``v_max``. So velocities within ``V_c = v_max + dev_c`` and positions
        within ``|x0_c| + 2 dev_c + max V T_f``.
        """
        p0 = self.problem
        dyn = p0.dynamics
        pos, vel = np.asarray(dyn.position_indices), np.asarray(dyn.velocity_indices)
        if p0.v_max is None or len(pos) != len(vel):
            return None
        dev = self.bounds.ghat(p0.N) + self.bounds.D[-1]
        X = np.full(dyn.n_state, np.inf)
        X[vel] = p0.v_max + dev[vel]
        X[pos] = np.abs(p0.x0[pos]) + 2 * dev[pos] + X[vel].max() * p0.N * p0.dt
        return X

    def open_loop(self) -> Any:
        """The open-loop plan: the whole horizon, offsets from step 0, the prior target."""
        p = self.problem
        return self._solve(p.N, 0, p.x0, p.target, p.nominal_endpoint)[0]

    # -- programs ----------------------------------------------------------------------------
    def build_programs(self, buckets: Any = (0,)) -> int:
        """Build up front every program a cycle can try from chaser information of the given
        age buckets (a bucket ``j`` only where it can occur, ``(j - 1)`` periods before the
        cycle at the latest); returns how many were built.

        The programs are otherwise built on first use (the first cycle of each remaining
        horizon, commit and bucket), and a cycle that builds one takes tens of milliseconds.
        """
        p0, built = self.problem, 0
        for k in self.measurement_steps:
            commits = (self.P, 0) if k + self.P < p0.N else (0,)
            for j in buckets:
                if j and (j - 1) * self.period >= k * p0.dt:
                    continue
                for p in commits:
                    if (p0.N - k, p, j) in self.programs:
                        continue
                    try:
                        self._program(p0.N - k, p, p0.x0, p0.target, p0.nominal_endpoint, j)
                        built += 1
                    except InvalidInputError:  # no room: the cycle will say so itself
                        pass
        return built

    def age_range(self, j: int) -> tuple[float, float]:
        """The ages of the chaser information of bucket ``j``, s (uncertainty, step 7)."""
        return (0.0, 0.0) if j == 0 else ((j - 1) * self.period, j * self.period)

    def limits_for(self, n: int, p: int, j: int = 0) -> dict[str, Any]:
        """The tightened limits and pad of the program of ``n`` steps committing ``p`` from
        chaser information of age bucket ``j``.

        ``U`` (:meth:`~rgocp.online.uncertainty.ChaserBounds.tightening`) and ``pi``
        (:meth:`~rgocp.online.uncertainty.ChaserBounds.pad`), divided by ``1 - tau`` where the
        program scales the row by it (uncertainty, step 5). Where the velocity components'
        ``U`` differ (HCW) the velocity limit is per component: ``v_max`` is tightened by the
        smallest ``U`` and each component ``c`` gets the state rows ``|v_c| <= v_max - U_c``
        (uncertainty, step 5: each component then has exactly its own room; the one scalar
        tightened by the largest ``U`` left the others less room than their shift); where
        they are equal (the double integrator's, to 1e-12 relative) the scalar alone. Each
        obstacle face moves by its support of the deviation (uncertainty, step 8). A side of
        the state box beyond :attr:`state_bound` (``X``, :meth:`_state_bound`) is opened
        (``-inf``/``inf``): every trajectory of a program that meets its re-checked ``v_max``
        rows from a start the loop plans from keeps ``|x_c| <= X_c``, so that row is implied
        (the true state then keeps the user's side by the tightening ``U``); a huge finite
        "no bound" such as ``-1e9`` otherwise made PIQP stop at its iteration limit.
        """
        if (n, p, j) in self._limits:
            return self._limits[(n, p, j)]
        p0, b = self.problem, self.bounds
        age = self.age_range(j)
        U = b.tightening(n, p, age, self.next_age)
        pad = b.pad(n, p, age, self.next_age)
        scale = 1.0 / (1.0 - CERTIFICATE_MARGIN)
        out: dict[str, Any] = {"tightening": U, "pad_m": pad}
        size = p0.dynamics.n_state
        upper = None if p0.state_upper is None else p0.state_upper - U
        lower = None if p0.state_lower is None else p0.state_lower + U
        if p0.v_max is not None:
            vel = np.asarray(p0.dynamics.velocity_indices)
            Uv = U[vel]
            if Uv.max() - Uv.min() <= 1e-12 * Uv.max():
                out["v_max"] = p0.v_max - float(Uv.max()) * scale
            else:
                out["v_max"] = p0.v_max - float(Uv.min()) * scale
                upper = np.full(size, np.inf) if upper is None else upper
                lower = np.full(size, -np.inf) if lower is None else lower
                upper[vel] = np.minimum(upper[vel], p0.v_max - Uv)
                lower[vel] = np.maximum(lower[vel], -(p0.v_max - Uv))
        out["delta_nom"] = p0.delta_nom - pad * scale
        if p and self.commit_box > 0:  # step 1: the committed nominal aims at the estimate
            out["delta_nom"] = min(out["delta_nom"], self.commit_box)
        if self.state_bound is not None:
            # A side beyond X (every feasible trajectory's |x_c|, whose v_max rows are
            # re-checked exactly) binds no trajectory: it is open (PIQP stalled on -1e9).
            X = self.state_bound
            upper = None if upper is None else np.where(upper > X, np.inf, upper)
            lower = None if lower is None else np.where(lower < -X, -np.inf, lower)
        if upper is not None:
            out["state_upper"] = upper
        if lower is not None:
            out["state_lower"] = lower
        if p0.obstacles:  # uncertainty, step 8: the face's support, the user's semi-major
            pos = np.asarray(p0.position_indices)
            grown = 0.0
            if p0.v_max is not None:  # the RTC's semi-major L dt / 2, user's against used
                used = dataclasses.replace(p0, v_max=out["v_max"]).speed_bound()
                grown = 0.5 * p0.dt * (p0.speed_bound() - used)
            out["obstacles"] = tuple(
                Halfspace(o.normal, o.offset + float(np.abs(o.normal) @ U[pos]) + grown)
                for o in p0.obstacles
            )
        self._limits[(n, p, j)] = out
        return out

    def _program(self, n, p, x, target, endpoint, j=0):
        key = (n, p, j)
        if key not in self.programs:
            limits = self.limits_for(n, p, j)
            changes = {
                name: limits[name]
                for name in ("v_max", "delta_nom", "state_upper", "state_lower", "obstacles")
                if name in limits
            }
            for name in ("v_max", "delta_nom"):
                if name in changes and changes[name] <= 0:
                    raise InvalidInputError(
                        f"the chaser's uncertainty leaves no room under `{name}` "
                        f"({changes[name]:.3g} after its tightening)"
                    )
            base = dataclasses.replace(
                self.problem, N=n, x0=x, target=target, nominal_endpoint=endpoint,
                offset_start=p, state_bound=self.state_bound, **changes,
            )  # fmt: skip
            family = self.backend.family
            # "auto" stays "auto" (dataclasses.replace would pose plain facets): a cycle whose
            # facet program is restricted tries the exact form (rgocp.ocp.resolve), no other.
            facets = "auto" if self.problem.auto_containment else "facets"
            settings = {}
            if family == "qp":
                base = dataclasses.replace(base, containment=facets, directions=QP_DIRECTIONS)
                settings = SOLVER_SETTINGS.get(self.solver, {})
                # DAQP on the condensed program, its model kept (rgocp.online.condensed).
                kind = CondensedQP if self.solver == "qp:daqp" else QPRGOCP
                program = kind(base, solver=self.solver, **settings)
            elif family == "conic":
                # Measured sets vary a little in their hull vertices: room for a few more.
                program = ConicRGOCP(dataclasses.replace(base, containment="exact"), spare=16)
            else:
                if self.problem.auto_containment:
                    base = dataclasses.replace(base, containment="auto")
                program = ConvexRGOCP(base, solver=self.solver)
            self.programs[key] = with_exact_form(program, settings)
        return self.programs[key]

    def _pad(self, n: int, p: int, j: int = 0) -> float:
        """``pi(n; j)`` of :meth:`~rgocp.online.uncertainty.ChaserBounds.pad` for this loop's
        ages, m, kept per (n, p, j): a pure function of them (a few per cycle otherwise)."""
        key = (n, p, j)
        if key not in self._pads:
            self._pads[key] = self.bounds.pad(n, p, self.age_range(j), self.next_age)
        return self._pads[key]

    def _solve(self, n: int, p: int, x, target, endpoint, j: int = 0):
        """Solve the remaining-horizon problem from chaser information of age bucket ``j``;
        returns (result, solve ms, build ms).

        ``target`` is the unpadded set: a committing program (``p > 0``) is given it padded by
        ``pi(n; j)`` (module docstring, step 1).
        """
        pad = self._pad(n, p, j)
        if pad > 0:
            target = _padded(target, pad)
        cached = (n, p, j) in self.programs
        start = perf_counter()
        try:
            program = self._program(n, p, x, target, endpoint, j)
        except InvalidInputError as exc:  # e.g. an offset window too short to move the end
            # A program that cannot be posed proves nothing of the RG-OCP: no "infeasible".
            reason = f"not posed, so no claim of feasibility: {exc}"
            raw = RawAnswer(Status.SOLVER_ERROR, reason, None, backend="-")
            result = assemble(raw, None, problem=self.problem)
            return result, 0.0, 1e3 * (perf_counter() - start)
        built = 0.0 if cached else 1e3 * (perf_counter() - start)
        # The cycle has a deadline: a failed re-plan's cause is the chain's next step, not the
        # diagnosis (a cvxpy solve per limit); the initial plan keeps it, to say why.
        program.diagnose = self.initial_plan_made is False
        program.keep_rollouts = program.diagnose  # nothing of the loop reads them
        # The loop's own values, checked where they were made (the sets and estimates by the
        # tube, the state by _chaser_state or the problem): the family's solve takes them as
        # they are (Program.solve's checks again, then the same _solve).
        result = program._solve(target, endpoint, x)
        return result, 1e3 * (perf_counter() - start) - built, built

    # -- plan geometry -------------------------------------------------------------------------
    def endpoint_map(
        self, plan: Plan, k: int, x: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Nominal final position (d,), constant-offset map ``G`` (d, m) and offset start (rel).

        For ``plan``'s tail from global step ``k``, rolled out from ``x`` (default: the plan's
        own prediction), in the planning model (exact discretisation).
        """
        u = plan.u[k - plan.start :]
        rel = max(plan.offset_start - (k - plan.start), 0)
        x = self._state_at(plan, k) if x is None else np.asarray(x, dtype=float)
        for uk in u:
            x = self.Ad @ x + self.Bd @ uk
        return x[self.pos], self._G(len(u), rel), rel

    def _G(self, n: int, start: int) -> np.ndarray:
        if (n, start) not in self._responses:  # time invariant: one per (n, start)
            G = np.zeros((self.Ad.shape[0], self.Bd.shape[1]))
            for _ in range(start, n):  # sum_{j >= start} A^{n-1-j} B
                G = self.Ad @ G + self.Bd
            self._responses[(n, start)] = G[self.pos]
        return self._responses[(n, start)]

    def _state_at(self, plan: Plan, k: int) -> np.ndarray:
        x = plan.x0
        for uk in plan.u[: k - plan.start]:
            x = self.Ad @ x + self.Bd @ uk
        return x

    def tail_reaches(self, plan: Plan, k: int, x: np.ndarray, target: TargetSet) -> bool:
        """Whether ``plan``'s tail from ``k``, rolled out from ``x``, reaches ``target`` (exact).

        Least-norm witnesses of the hull's vertices plus the pad (:mod:`rgocp.ocp.control_set`).
        """
        if plan.R <= 0:
            return False
        final, G, _ = self.endpoint_map(plan, k, x)
        try:
            pinv, pinv_norm = least_norm_map(G)
        except InvalidInputError:
            return False
        need = np.linalg.norm((target.vertices - final) @ pinv.T, axis=1) + target.pad * pinv_norm
        return bool(need.max() <= plan.R)

    # -- the loop ------------------------------------------------------------------------------
    def run(self, sensor: Any, plant: Plant) -> OnlineRun:
        """Intercept: measure the target with ``sensor(t) -> Measurement | None`` (None: lost;
        a measurement's ``t`` may be earlier than ``t``: late), the chaser with
        ``plant.measure()``, act on ``plant.apply(u)``.

        Raises
        ------
        InvalidInputError
            When the initial plan is not certified (:attr:`initial_result` says why). A
            measurement that cannot be used in flight is recorded, never raised.
        """
        p0 = self.problem
        N = p0.N
        if self.initial_plan is None:
            raise InvalidInputError(
                f"The initial plan is not certified ({self.initial_result.status}: "
                f"{self.initial_result.reason}){self._tightened()}; nothing to run."
            )
        run = OnlineRun(initial=self.initial_plan)
        plan = self.initial_plan
        prior_spread = float(
            np.linalg.norm(p0.target.vertices - p0.nominal_endpoint, axis=1).max() + p0.target.pad
        )
        info = self.prior_info
        chaser = _ChaserInfo(0.0, np.array(p0.x0, dtype=float))
        momenta = [self.momentum]
        offset: np.ndarray | None = None
        states, controls = [np.array(getattr(plant, "state", p0.x0), dtype=float)], []
        if not self.measurement_steps:  # one plan for the whole horizon: final at once
            offset = self._final_offset(plan, 0, info.estimate, p0.x0)
        # The final offset's arguments while the cycles after it may replace it (step 3 (e)).
        chosen: tuple | None = None
        for k in range(N):
            if chosen is not None and k in self.measurement_steps:
                left = plan.u[k - plan.start :].copy()
                left[max(plan.offset_start - (k - plan.start), 0) :] += plan.R * offset
                step, info, chaser = self._cycle(
                    k, sensor, plant, plan, info, momenta, chaser, controls,
                    in_force=(float(np.sum(left**2)), run.tolerance_m),
                )  # fmt: skip
                if step.mode == "final":  # cheaper to go: its own offset, its own bound
                    run.steps.append(step)
                    run.last_final, plan = len(run.steps) - 1, step.plan
                    bound = self._tolerance(info, prior_spread, k, step.reference_age)
                    chosen = (plan, k, info.estimate, step.reference, self._room(bound), True)
                    offset, moved = self._final_offset(*chosen)
                    run.tolerance_m = bound + moved
                else:  # kept: the same offset (computed again, for whoever watches the loop)
                    offset = self._final_offset(*chosen)[0]
                    if step.mode == "model_violation":
                        run.steps.append(step)
                        run.model_violation, run.tolerance_m = step.reason, float("inf")
                    else:
                        run.kept.append(step)
                    chosen = None  # the first cycle that keeps the plan ends the re-plans
            if offset is None and k in self.measurement_steps:
                step, info, chaser = self._cycle(
                    k, sensor, plant, plan, info, momenta, chaser, controls
                )
                run.steps.append(step)
                plan = step.plan
                if step.mode == "model_violation":
                    run.model_violation = step.reason
                if step.mode != "replan":
                    run.final_step = run.last_final = len(run.steps) - 1
                    if step.mode == "model_violation":
                        offset = self._final_offset(plan, k, info.estimate, step.reference)
                    else:
                        bound = self._tolerance(
                            info, prior_spread, step.reference_step, step.reference_age
                        )
                        chosen = (plan, k, info.estimate, step.reference, self._room(bound), True)
                        offset, moved = self._final_offset(*chosen)
                        run.tolerance_m = bound + moved
                        chosen = chosen if self.final_again else None
            j = k - plan.start
            u = plan.u[j].copy()
            if offset is not None and j >= plan.offset_start:
                u = u + plan.R * offset
            plant.apply(u)
            controls.append(u)
            states.append(np.array(getattr(plant, "state", np.nan), dtype=float))
        if not self.measurement_steps:
            run.tolerance_m = prior_spread + self.bounds.tolerance(N)
        run.offset = offset
        run.states, run.controls = np.array(states), np.array(controls)
        return run

    def _tolerance(self, info: _TargetInfo, prior_spread: float, final_k: int, j: int) -> float:
        """The final miss bound: the target's part plus the chaser's (module docstring), for
        a final plan from step ``final_k``'s chaser state of age bucket ``j``."""
        p0 = self.problem
        chaser = self.bounds.tolerance(p0.N - final_k, self.age_range(j))
        if info.measurement is None:  # every measurement lost: the prior's spread
            return prior_spread + chaser
        h = p0.N * p0.dt - info.measurement.t
        target = final_tolerance(
            self.body, self.model, h, info.omega_norm, self.grasp_point, self.center_radius
        )
        return target + chaser

    def _room(self, bound: float) -> float:
        """How far a final offset may move the endpoint from the nearest point to the estimate
        so that the final miss bound stays within ``miss_budget`` (step 3 (a''), m; 0 without
        a budget)."""
        if self.miss_budget <= 0 or not np.isfinite(bound):
            return 0.0
        return max(0.0, self.miss_budget * (1.0 - 1e-9) - bound)

    def _final_offset(
        self, plan: Plan, k: int, estimate: np.ndarray, x: np.ndarray, room: float = 0.0,
        moved: bool = False,
    ):  # fmt: skip
        """The final offset ``s`` of ``plan``'s tail from ``k`` (from ``x``), and with
        ``moved`` how far its endpoint lies from the nearest point to ``estimate`` (m).

        ``s0`` sends the endpoint to the point ``z0`` of the reach nearest to the estimate
        (:func:`reach_point`). With ``room > 0`` (step 3 (a'')) ``s`` moves from ``s0``
        towards the offset ``c`` that spends least, as far as the unit ball and the room
        allow: the tail spends ``sum_j |u_j + R s|^2 = const + m R^2 |s - c|^2`` over its
        ``m`` offset steps, ``c = -sum_j u_j / (m R)``, which falls along the segment from
        ``s0`` to ``c``; both constraints are convex and hold at ``s0``, so they hold on
        ``s0 + t (c - s0)`` for ``t`` in ``[0, t_max]``, ``t_max`` the smallest of 1, the
        unit ball's root and ``room / |R G (c - s0)|``.
        """
        final, G, rel = self.endpoint_map(plan, k, x)
        s0 = reach_point(G, plan.R, estimate - final)
        tail = plan.u[k - plan.start :][rel:]
        if room <= 0 or plan.R <= 0 or not len(tail):
            return (s0, 0.0) if moved else s0
        d = -tail.sum(axis=0) / (len(tail) * plan.R) - s0
        step = float(np.linalg.norm(plan.R * G @ d))
        # A hair inside the room where it binds: at room / step exactly the shift's rounding
        # exceeds the room about half the time, and the check below then dropped the move.
        t = 1.0 if step <= room else room / step * (1 - 1e-9)
        a, b, c = float(d @ d), float(s0 @ d), float(s0 @ s0) - 1.0  # |s0 + t d|^2 <= 1
        if a > 0 and a + 2 * b + c > 0:
            t = min(t, (-b + np.sqrt(max(b * b - a * c, 0.0))) / a)
        s = s0 + max(t, 0.0) * d
        s = s / max(1.0, float(np.linalg.norm(s)))  # rounding: the unit ball exactly
        shift = float(np.linalg.norm(plan.R * G @ (s - s0)))
        if shift > room:  # rounding: never beyond the room
            s, shift = s0, 0.0
        return (s, shift) if moved else s

    def _motion(self, info: _TargetInfo, times: np.ndarray):
        """The nominal motion of ``info``'s ball at absolute ``times`` and its drift radii."""
        m = info.measurement
        if m is None:
            R0, w0, r, rw, t0 = (
                self.initial.center, self.body.omega, self.initial.radius,
                self.body.omega_radius, 0.0,
            )  # fmt: skip
        else:
            R0, w0, r, rw, t0 = m.orientation, m.omega, self.model.eps_R, self.model.eps_omega, m.t
        h = np.concatenate([[0.0], np.asarray(times, dtype=float) - t0])
        R = nominal_motion(self.body, R0, w0, h)[1:]
        radii = drift_radius(self.body, r, float(np.linalg.norm(w0)), rw, h[1:])
        return R, radii

    def _ahead(self, info: _TargetInfo) -> _TargetInfo:
        """``info`` with its balls at the later cycle times and ``T_f`` (one integration)."""
        p0 = self.problem
        t0 = 0.0 if info.measurement is None else info.measurement.t
        times = np.array([k * p0.dt for k in self.measurement_steps if k * p0.dt > t0 + 1e-9])
        times = np.concatenate([times, [p0.N * p0.dt]])
        R, radii = self._motion(info, times)
        return dataclasses.replace(info, ahead=(times, R, radii))

    def _prior_ball(self, info: _TargetInfo, t: float) -> GeodesicBall | None:
        """The certified orientation ball at ``t`` of the last accepted information.

        The prior's balls are kept on the cycle grid (:meth:`_ahead`), a measurement's at the
        times of :meth:`_next_times`, output times of its tube's own integration (which
        costs its step count, not its output times); at any other time (a measurement late by
        another delay) the ball is integrated here from the information's own time to ``t``.
        """
        if info.ahead is not None:
            times, R, radii = info.ahead
            hit = np.flatnonzero(np.abs(times - t) < 1e-9)
            if hit.size:
                return _drift_ball(R[hit[0]], radii[hit[0]])
        R, radii = self._motion(info, np.array([t]))  # a late measurement: off the grid
        return _drift_ball(R[0], radii[0])

    def _center_at(self, t: float) -> np.ndarray:
        """The target's body origin at ``t`` s (the centre trajectory is fixed: kept per time)."""
        key = round(t, 9)
        if key not in self._centers:
            grid = self.problem.times
            center = np.array([np.interp(t, grid, self.center[:, i]) for i in range(3)])
            center.flags.writeable = False
            self._centers[key] = center
        return self._centers[key]

    def _update_target(self, measurement: Measurement, info: _TargetInfo, momenta):
        """The set-membership update from one measurement: (consistency, new info or None)."""
        p0 = self.problem
        prior = self._prior_ball(info, measurement.t)
        consistency, own = check_consistency(measurement, self.model, prior, momenta, self.body)
        if not consistency.consistent:
            return consistency, None
        h = p0.N * p0.dt - measurement.t
        centers = np.array([self._center_at(measurement.t), self.center[-1]])
        later = self._next_times(measurement.t)
        # The tube's inputs are the loop's own, checked at build (grasp point, centres, radius,
        # samples) or made here (times from 0 to h > 0, next times inside): after the first
        # tube has checked the options as well, they are not checked again.
        tube = measured_tube(
            self.body, measurement, self.model, [0.0, h], self.grasp_point, center=centers,
            center_radius=self.center_radius, samples=self.samples, enclosure=self.enclosure,
            nominal_times=later - measurement.t if later.size else None,
            _checked=self._tube_checked, **self.tube_options,
        )  # fmt: skip
        self._tube_checked = True
        omega_norm = float(np.linalg.norm(measurement.omega))
        # The estimate is the grasp point of the nominal motion (the ball's centre at the
        # measured rate) at T_f, which the tube has integrated already as its first sample;
        # over a box of inertias its nominal is one grid member's, so integrate it then.
        if np.any(self.tube_options.get("inertia_tolerance", 0.0)):
            R = nominal_motion(self.body, measurement.orientation, measurement.omega, [0.0, h])
            estimate = self.center[-1] + R[-1] @ self.grasp_point
        else:
            estimate = tube.nominal_grasp[-1]
        momenta.append(own)
        ahead = None
        nominal = getattr(tube, "nominal_orientation", None)
        # The radius at T_f and, with them, the next priors' (module docstring, step 5) from
        # the tube's own integration of the nominal: drift_radius's allowance covers this
        # integration as any other. One call: the bound is a function of each time alone.
        at = [h] if nominal is None else np.concatenate([[h], nominal[0]])
        radii = drift_radius(self.body, self.model.eps_R, omega_norm, self.model.eps_omega, at)
        if nominal is not None:
            ahead = (later, nominal[1], radii[1:])
        new = _TargetInfo(
            tube.target_set(-1), estimate, measurement, omega_norm, float(radii[0]), tube, ahead
        )
        return consistency, new

    def _next_times(self, t: float) -> np.ndarray:
        """The times after ``t`` at which the next target measurement will most likely have
        been made, s: the next :data:`PRIOR_CYCLES` cycle times and, with a chaser delay, each
        that much earlier (the late ones of the benchmark); its prior ball is then kept from
        the tube's integration (:meth:`_prior_ball`; any other time is integrated when it
        comes). A function of ``t`` alone (cycle times, or those less the delay): kept."""
        key = round(t, 9)
        if key not in self._later:
            dt, end = self.problem.dt, self.problem.N * self.problem.dt
            cycles = np.array([k * dt for k in self.measurement_steps], dtype=float)
            cycles = cycles[cycles > t + 1e-9][:PRIOR_CYCLES]
            times = (
                np.concatenate([cycles, cycles - self.chaser_delay])
                if self.chaser_delay
                else cycles
            )
            later = np.unique(times[(times > t + 1e-9) & (times < end - 1e-9)])
            later.flags.writeable = False
            self._later[key] = later
        return self._later[key]

    def _propagate(self, x: np.ndarray, t0: float, k: int, controls) -> np.ndarray:
        """The state at step ``k`` from ``x`` at ``t0`` s under the applied ``controls``: the
        exact zero-order hold of the planning model (a partial interval first if ``t0`` lies
        between samples)."""
        dt = self.problem.dt
        first = int(np.ceil(t0 / dt - 1e-9))
        x = np.array(x, dtype=float)
        rest = first * dt - t0
        if rest > 1e-12:
            key = round(rest, 12)
            if key not in self._partial:
                self._partial[key] = self.problem.dynamics.discretize(rest)
            Ad, Bd = self._partial[key]
            x = Ad @ x + Bd @ controls[first - 1]
        for i in range(first, k):
            x = self.Ad @ x + self.Bd @ controls[i]
        return x

    def _chaser_state(self, k: int, reading: Any, chaser: _ChaserInfo, controls):
        """The chaser state the cycle plans from: (state, age bucket, information, source,
        violation).

        The information is the newest accepted measurement; the state is it propagated to
        now (uncertainty, step 7). A measurement lost, unreadable (not a finite state, or
        stamped after now), older than ``chaser_delay`` or not newer than the information
        leaves the information as it is. One that differs from the information by more than
        the model allows (uncertainty, step 9) is a model violation, its reason returned; the
        information stays the last consistent one.
        """
        t = k * self.problem.dt
        source, violation = "lost", None
        if reading is not None:
            m = reading if isinstance(reading, StateMeasurement) else StateMeasurement(t, reading)
            try:
                made = float(m.t)
                x = as_finite_array(m.x, "the chaser's measured state", (self.Ad.shape[0],))
            except (InvalidInputError, TypeError, ValueError) as error:
                made, source = np.nan, f"rejected ({error})"
            if not np.isfinite(made):
                if not source.startswith("rejected"):
                    source = f"rejected (made at t = {made!r} s)"
            elif made > t + 1e-9:
                source = f"rejected (made at t = {made!r} s, after the cycle's {t!r} s)"
            elif t - made > self.chaser_delay + 1e-9:
                source = f"too late (made at t = {made:g} s)"
            elif made <= chaser.t + 1e-12:
                source = f"stale (made at t = {made:g} s)"
            else:
                violation = self._chaser_inconsistency(k, chaser, made, x, controls)
                if violation is None:
                    chaser = _ChaserInfo(made, x)
                    late = t - made
                    source = "measured" if late < 1e-9 else f"late by {late:.3g} s"
                else:
                    source = "inconsistent"
        if not source.startswith(("measured", "late")):
            source = f"{source}: predicted from t = {chaser.t:g} s"
        age = t - chaser.t
        j = 0 if age < 1e-9 else int(np.ceil(age / self.period - 1e-9))
        x = chaser.x if age < 1e-9 else self._propagate(chaser.x, chaser.t, k, controls)
        return x, j, chaser, source, violation

    def _chaser_inconsistency(self, k, chaser, made, x, controls) -> str | None:
        """Why the measurement ``x`` made at ``made`` s cannot come from the model given the
        information ``chaser`` (uncertainty, step 9), or None when it can."""
        t = k * self.problem.dt
        older = self._propagate(chaser.x, chaser.t, k, controls)
        newer = self._propagate(x, made, k, controls)
        allowed = self.bounds.gap(t - made, t - chaser.t)
        excess = np.abs(newer - older) - allowed - 1e-9 * (1.0 + np.abs(older))
        c = int(np.argmax(excess))
        if excess[c] <= 0:
            return None
        return (
            f"the chaser's measurement of t = {made:g} s is inconsistent with the one of "
            f"t = {chaser.t:g} s: state component {c} differs by {abs(newer - older)[c]:.4g}, "
            f"where the disturbance and measurement bounds allow {allowed[c]:.4g}"
        )

    def _cycle(self, k, sensor, plant, plan, info, momenta, chaser, controls, in_force=None):
        """One measurement: update the information, run the chain; (step, target information,
        chaser information). ``in_force``: after the final plan, what its tail with its offset
        still spends, N^2, and its final miss bound, m (step 3 (e)): only a final re-plan that
        spends less, its bound within the larger of that and ``miss_budget``, replaces it."""
        p0, P, N = self.problem, self.P, self.problem.N
        t = k * p0.dt
        # Both measurements are read before the clock starts, the chaser's as the target's:
        # the cycle is what the loop does with them (the harness simulates the sensors).
        measurement: Measurement | None = sensor(t)
        reading = plant.measure()
        start, start_cpu = perf_counter(), process_time()
        if self.rebuild:
            self.programs.clear()
        x, j, chaser, chaser_source, violation = self._chaser_state(k, reading, chaser, controls)
        if violation is not None:
            words = "the chaser's measurement is inconsistent with its model"
            step = self._violation(k, t, plan, info, x, j, violation, start, start_cpu, words)
            step.chaser_source = chaser_source
            step.bounds["chaser_age_s"] = t - chaser.t
            return step, info, chaser
        n = N - k
        p = P if k + P < N else 0
        source = "dropped"
        if measurement is not None and not measurement.t <= t + 1e-9:
            source = f"rejected (made at t = {measurement.t!r} s, after the cycle's {t!r} s)"
        elif measurement is not None:
            last = info.measurement
            # The prior holds at t = 0: a measurement made then or before adds nothing the
            # tube's forward propagation can use, like one older than the last accepted.
            since = 0.0 if last is None else last.t
            if measurement.t <= since + 1e-12:
                source = f"stale (t = {measurement.t:g} s, not after {since:g} s)"
            else:
                consistency, new = self._update_target(measurement, info, momenta)
                if new is None:
                    step = self._violation(
                        k,
                        t,
                        plan,
                        info,
                        x,
                        j,
                        consistency.reason,
                        start,
                        start_cpu,
                        "the target's measurement is inconsistent with the earlier information",
                    )
                    step.chaser_source = chaser_source
                    step.bounds["chaser_age_s"] = t - chaser.t
                    return step, info, chaser
                info = new
                late = t - measurement.t
                source = "measured" if late < 1e-9 else f"late by {late:.3g} s"
        if source.startswith(("dropped", "stale", "rejected")):
            when = "the prior" if info.measurement is None else f"t = {info.measurement.t:g} s"
            source = f"{source}: the set of {when}"
        tube_ms = 1e3 * (perf_counter() - start)
        solve_ms = build_ms = 0.0
        mode, result, why = None, None, []
        if p and info.measurement is not None and self.final_within > 0:
            bound = self._tolerance(info, np.inf, k, j)
            if bound <= self.final_within:
                why.append(f"final: its miss bound {1e3 * bound:.1f} mm is within final_within")
                p = 0
        if in_force is not None:
            p = 0
        attempts = [("replan", p, info.target, info.estimate)] if p else []
        attempts += [("final", 0, info.target, info.estimate)]
        if in_force is None:
            attempts += [("final_prior_set", 0, plan.target, plan.endpoint)]
        new_plan = plan
        for name, q, target, endpoint in attempts:
            result, solved_ms, built_ms = self._solve(n, q, x, target, endpoint, j)
            solve_ms += solved_ms
            build_ms += built_ms
            if result.certified:
                mode = name
                new_plan = Plan(
                    k, x, result.u_nominal, result.R_delta, q, target, endpoint,
                    self._pad(n, q, j), j,
                )  # fmt: skip
                break
            why.append(f"{name} not certified ({result.status}: {result.reason})")
        if mode == "replan" and self.cheaper_final:
            bound = self._tolerance(info, np.inf, k, j)  # a stop gives up what comes after
            words = None
            if bound <= self.problem.delta_nom:
                words = self._cheaper_final(k, new_plan, x, info.estimate, self._room(bound))
            if words is not None:
                mode = "final"
                why.append(words)
        if in_force is not None:  # step 3 (e): a cheaper final plan replaces the one in force
            spending, tolerance = in_force
            cost = miss = np.inf
            if mode is not None:
                bound = self._tolerance(info, np.inf, k, j)
                cost, moved = self._spends(new_plan, k, info.estimate, x, self._room(bound))
                miss = bound + moved
            if cost < spending * (1.0 - 1e-9) and miss <= max(tolerance, self.miss_budget):
                why.append(f"final again: {cost:.6g} N^2 to go against {spending:.6g}")
            else:
                why.append(
                    "kept: no final re-plan certified, the plan in force stays"
                    if mode is None
                    else f"kept: the final re-plan spends {cost:.6g} N^2 to go against "
                    f"{spending:.6g}, its miss bound {miss:.4g} m"
                )
                mode, new_plan = "kept", plan
        reference, reference_step, reference_age = x, k, j
        if mode is None:  # (a kept cycle of step 3 (e) has its mode: the plan in force stays)
            mode = "kept_final"
            if not self.tail_reaches(plan, k, x, plan.target):
                reference, reference_step = self._state_at(plan, k), plan.start
                reference_age = plan.age
                why.append("fallback: the plan in force from its own prediction")
            else:
                why.append("fallback: the plan in force from the measured state (checked)")
            why.append(
                "no model violation seen: under the model the recursive step makes (c) "
                "feasible, so a solver failed or a violation went unseen"
            )
        elif mode == "final_prior_set":
            why.append("the plan in force's set: its tail is feasible here (recursive step)")
        # The cycle ends with the plan in force: what follows only records it (one span for
        # the wall clock and the CPU time).
        cycle = 1e3 * (perf_counter() - start)
        cpu = 1e3 * (process_time() - start_cpu)
        # The bounds in force: this cycle's program, or (kept) those the plan was made under.
        made = new_plan.start == k
        limits = self.limits_for(
            N - new_plan.start, new_plan.offset_start, j if made else new_plan.age
        )
        step = OnlineStep(
            t, k, mode, result.status, result.reason, info.radius,
            info.target.diameter, new_plan.R, cycle, tube_ms, solve_ms, build_ms, new_plan,
            info.target, info.estimate, info.omega_norm, info.tube,
            why="; ".join(why) or f"{mode}: certified", source=source, reference=reference,
            reference_step=reference_step, reference_age=reference_age,
            chaser_source=chaser_source, pad=new_plan.pad if new_plan.start == k else 0.0,
            bounds=self._bounds_record(limits, t - chaser.t, j, new_plan), cycle_cpu_ms=cpu,
        )  # fmt: skip
        return step, info, chaser

    def _spends(self, plan: Plan, k: int, estimate: np.ndarray, x: np.ndarray, room: float):
        """``sum_j |u_j + R s 1[j >= offset start]|^2`` of ``plan``'s tail from ``k`` with the
        final offset ``s`` of :meth:`_final_offset` (from ``x``, with ``room``), N^2, and how
        far that offset moves the endpoint from the nearest point to ``estimate``, m."""
        u = plan.u[k - plan.start :].copy()
        s, moved = self._final_offset(plan, k, estimate, x, room, True)
        u[max(plan.offset_start - (k - plan.start), 0) :] += plan.R * s
        return float(np.sum(u**2)), moved

    def _cheaper_final(
        self, k: int, committing: Plan, x: np.ndarray, estimate: np.ndarray, room: float = 0.0
    ):
        """Why the committing re-plan should go final now, or None (step 3, (a')).

        Made final (its offset chosen now, acting from the next measurement on) the plan
        applies ``F`` N^2 from here; kept committing, its nominal's ``C`` plus what later
        plans change, mostly increases late in the horizon. Stop when ``F <= C`` (a rule,
        not a proof: module docstring).
        """
        u = committing.u[k - committing.start :]
        nominal = float(np.sum(u**2))
        s = self._final_offset(committing, k, estimate, x, room)
        offset = np.zeros_like(u)
        offset[committing.offset_start :] = committing.R * s
        final = float(np.sum((u + offset) ** 2))
        if final > nominal:
            return None
        return (
            f"final: the re-plan's offset towards the estimate costs {final:.4g} N^2 to go, "
            f"within its nominal alone ({nominal:.4g} N^2)"
        )

    def _bounds_record(
        self, limits: dict[str, Any], age: float, j: int, plan: Plan
    ) -> dict[str, Any]:
        """The record of the bounds in force: those ``plan`` was made under (``plan_made_t``,
        this cycle's where it made the plan), beside this cycle's chaser information."""
        u = self.uncertainty
        return {
            "plan_made_t": float(plan.start * self.problem.dt),
            "w_max": u.w_max,
            "eps_position": u.eps_position,
            "eps_velocity": u.eps_velocity,
            "chaser_age_s": float(age),
            "age_bucket": int(j),
            "tightening": [float(v) for v in limits["tightening"]],
            "v_max_used": limits.get("v_max"),
            "delta_nom_used": limits["delta_nom"],
            "pad_m": limits["pad_m"],
        }

    def _violation(self, k, t, plan, info, x, j, reason, start, start_cpu, why) -> OnlineStep:
        """A model violation: finish the plan in force (checked from ``x``, else predicted)."""
        if self.tail_reaches(plan, k, x, plan.target):
            reference, reference_step, age = x, k, j
        else:
            reference, reference_step, age = self._state_at(plan, k), plan.start, plan.age
        cycle = 1e3 * (perf_counter() - start)
        step = OnlineStep(
            t, k, "model_violation", "model_violation", reason, float("nan"), float("nan"),
            plan.R, cycle, cycle, 0.0, 0.0, plan, plan.target, info.estimate, info.omega_norm,
            why=why, reference=reference, reference_step=reference_step, reference_age=age,
            bounds=self._bounds_record(
                self.limits_for(self.problem.N - plan.start, plan.offset_start, plan.age),
                0.0, j, plan,
            ),
        )  # fmt: skip
        step.cycle_cpu_ms = 1e3 * (process_time() - start_cpu)
        return step

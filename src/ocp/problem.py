"""The RG-OCP problem statement (paper definition FiniteRG-OCP).

Find a nominal control ``u*`` and a radius ``R_delta`` such that every control of
``U = {u* + R_delta s : |s| <= 1}`` is admissible, every trajectory of the set respects the state,
velocity and obstacle limits (between samples too, through the RTC), the target polytope at
``T_f = N dt`` lies in the set reached, and the nominal trajectory ends within ``delta_nom`` of
the target's nominal endpoint, at least cost
``sum_i (w_u u_i.u_i + w_R R_delta^2) / 2``.

The target is a :class:`~rgocp.geometry.TargetSet` (hull of points plus a pad, with an exact
support function); :mod:`rgocp.ocp.control_set` states the control set exactly and derives the
containment and limit rows.
"""

from __future__ import annotations

import weakref
from dataclasses import InitVar, dataclass, field
from typing import Literal

import numpy as np

from ..checks import (
    as_choice,
    as_finite_array,
    as_positive_float,
    as_positive_int,
    checked_replace,
)
from ..dynamics import Dynamics, LinearDynamics
from ..errors import InvalidInputError
from ..geometry import TargetSet
from ..reach.coverage import speed_bound
from .control_set import OFFSETS

__all__ = ["CONTAINMENTS", "CONTROL_SETS", "RGOCP", "Halfspace"]

#: Shapes of the admissible control set: per-component box or Euclidean ball (thrust magnitude).
CONTROL_SETS = ("box", "ball")

#: How the target's containment in the reached set is written (see :class:`RGOCP`; ``"auto"`` is
#: posed as ``"facets"``).
CONTAINMENTS = ("auto", "exact", "facets", "sampled")

#: Default number of control directions per containment form (``directions=None``): the
#: paper's 32 for the sampled form; 256 facet directions keep the facet form within 2 % of the
#: exact ellipsoid on the paper's problem; the exact form uses them only for plotted rollouts.
_DEFAULT_DIRECTIONS = {"exact": 32, "facets": 256, "sampled": 32}


@dataclass(frozen=True)
class Halfspace:
    """The free side ``p.x + h <= 0`` of an obstacle face, in position space (paper C_j).

    Parameters
    ----------
    normal : array_like, shape (d,)
        Normal ``p``; normalised to unit length here (``h`` scaled alike).
    offset : float
        ``h``, m.
    """

    normal: np.ndarray
    offset: float

    def __post_init__(self) -> None:
        p = as_finite_array(self.normal, "normal", (None,))
        norm = float(np.linalg.norm(p))
        if norm == 0:
            raise InvalidInputError("Expected `normal` of a Halfspace to be non-zero, got zeros.")
        offset = float(as_finite_array(self.offset, "offset", ()))
        object.__setattr__(self, "normal", p / norm)
        object.__setattr__(self, "offset", offset / norm)


@dataclass(frozen=True)
class RGOCP:
    """A reachability-guaranteed optimal control problem.

    Parameters
    ----------
    dynamics : Dynamics
        Controlled system; it must declare ``position_indices`` (and ``velocity_indices`` when
        ``v_max`` is set).
    x0 : array_like, shape (n,)
        Initial state.
    N : int
        Number of control intervals.
    dt : float
        Control interval, s.
    u_max : float
        Control limit: ``|u*_i| + R_delta <= u_max`` per component (``control_set="box"``) or
        ``|u*|_2 + R_delta <= u_max`` (``"ball"``), control units (N for a force).
    target : TargetSet or array_like, shape (V, d)
        Every position the target can have at ``T_f``, m: a :class:`~rgocp.geometry.TargetSet`,
        or the vertices of a polytope. ``target_vertices=`` is accepted as an alias, and wins
        when both are given (as in ``dataclasses.replace(problem, target_vertices=V)``).
    nominal_endpoint : array_like, shape (d,)
        The target's nominal position at ``T_f``, m.
    delta_nom : float
        ``|x_nom(T_f) - nominal_endpoint|_inf <= delta_nom``, m.
    directions : int or array_like, shape (M, m), optional
        Number of directions from ``sphere_cover`` (3-D controls), or the unit directions ``s_j``
        of the sampled and facet forms (and of the rollouts a result shows); by default 32 (256
        for ``containment="facets"``).
    containment : {"auto", "facets", "exact", "sampled"}
        How the target is written inside the reached set, for linear dynamics (the three forms
        of :mod:`~rgocp.ocp.containment`): ``"facets"`` (a QP: PIQP solves the paper's problem
        in about 5 ms, within 0.3 % of the exact radius), ``"exact"`` (the tightest, slower
        with many target points) or ``"sampled"`` (the paper's, on the vertices of
        :attr:`target_vertices`). ``"auto"`` (the default) is stored as ``"facets"`` with the
        attribute ``auto_containment`` True (kept by :meth:`replace` unless ``containment`` is
        given; not by ``dataclasses.replace``), and lets every program of
        :func:`~rgocp.ocp.make_solver` and the linear SCP switch to the exact form
        (:mod:`~rgocp.ocp.resolve`). Nonlinear dynamics (SCP) use the sampled form, said so.
    offsets : {"per_step", "constant"}
        The guaranteed control set (:mod:`rgocp.ocp.control_set`): one offset ``|s_k| <= 1``
        per step (the paper's ``U(t) = u*(t) + B(0, R)``), or one for the whole horizon.
    offset_start : int
        First step whose control carries the offset (0: all); earlier steps apply ``u*``.
    control_set : {"box", "ball"}
        Shape of the limit the controls must respect: a box ``|w_i| <= u_max`` per component or a
        ball ``|w|_2 <= u_max``. The offsets are a Euclidean ball ``|s_k| <= 1`` in both cases
        (see ``offsets``); ``"box"`` does not make them a box, so the guarantee covers
        ``u*_k + R_delta B(0, 1)`` inside the box, not the box's corners.
    v_max : float, optional
        ``|v|_inf <= v_max`` for every control of the set, m/s: at every time for linear
        dynamics (:mod:`~rgocp.ocp.between_samples`), at the sample times for nonlinear ones.
    a_max : float, optional
        Bound of the acceleration 2-norm between samples, m/s^2, for the RTC speed bound of
        nonlinear dynamics; linear dynamics need none (see :meth:`speed_bound`).
    state_lower, state_upper : array_like, shape (n,), optional
        State box for every trajectory of the set (``-inf``/``inf`` allowed): at every time for
        linear dynamics, at the sample times for nonlinear ones.
    obstacles : sequence of Halfspace
        Free-space halfspaces that every trajectory of the control set must respect between
        samples too (imposed on the RTC over the whole set).
    control_weight, radius_weight : float
        ``w_u`` and ``w_R`` of the cost.
    lipschitz : (float, float), optional
        ``(l_x, l_u)`` bounds of ``||df/dx||``, ``||df/du||`` for nonlinear dynamics (certifies the
        sampling padding of the limits; see :func:`~rgocp.reach.rollouts.rollouts`).
    state_bound : array_like, shape (n,), optional
        A bound of ``|x_c|`` per component that every answer keeps, for the a-priori curvature
        allowance between samples in place of one from ``x0`` and the horizon
        (:func:`~rgocp.ocp.between_samples.prior_bounds`): a caller that re-solves from many
        start states gives one bound for all, so that the rows do not move with the start.
        Nothing certified rests on it (the exact re-check decides).
    """

    dynamics: Dynamics
    x0: np.ndarray
    N: int
    dt: float
    u_max: float
    target: TargetSet | None = None
    nominal_endpoint: np.ndarray | None = None
    delta_nom: float | None = None
    directions: np.ndarray | int | None = None
    control_set: Literal["box", "ball"] = "box"
    v_max: float | None = None
    a_max: float | None = None
    state_lower: np.ndarray | None = None
    state_upper: np.ndarray | None = None
    obstacles: tuple[Halfspace, ...] = field(default_factory=tuple)
    control_weight: float = 1.0
    radius_weight: float = 1.0
    lipschitz: tuple[float, float] | None = None
    containment: Literal["auto", "exact", "facets", "sampled"] = "auto"
    offsets: Literal["per_step", "constant"] = "per_step"
    offset_start: int = 0
    state_bound: np.ndarray | None = None
    target_vertices: InitVar[object] = None
    auto_containment: bool = field(default=False, init=False, repr=False, compare=False)

    def __repr__(self) -> str:
        """One line: the structure and the limits, no arrays (``print(problem.x0)`` for those)."""
        limits = [f"u_max={self.u_max:g}"]
        limits += [f"{k}={getattr(self, k):g}" for k in ("v_max", "a_max") if getattr(self, k)]
        if self.state_lower is not None or self.state_upper is not None:
            limits.append("state bounds")
        if self.obstacles:
            limits.append(f"{len(self.obstacles)} obstacle(s)")
        return (
            f"RGOCP({self.dynamics!r}, N={self.N}, dt={self.dt:g} s, {', '.join(limits)}, "
            f"target={self.target!r}, delta_nom={self.delta_nom:g}, "
            f"{len(self.directions)} directions, control_set={self.control_set!r}, "
            f"containment={self.containment!r}, offsets={self.offsets!r})"
        )

    def __post_init__(self, target_vertices: object) -> None:
        from ..geometry.covers import sphere_cover

        put = object.__setattr__
        if not isinstance(self.dynamics, Dynamics):
            raise InvalidInputError(
                f"Expected `dynamics` to be a Dynamics, got {type(self.dynamics).__name__}."
            )
        n, m = self.dynamics.n_state, self.dynamics.n_control
        positions = self.dynamics.position_indices
        if positions is None:
            raise InvalidInputError(
                "Expected `dynamics` to declare `position_indices`: the target is a set of "
                "positions."
            )
        put(self, "x0", as_finite_array(self.x0, "x0", (n,)))
        put(self, "N", as_positive_int(self.N, "N"))
        for name in ("dt", "u_max", "control_weight", "radius_weight"):
            put(self, name, as_positive_float(getattr(self, name), name))
        d = len(positions)
        put(self, "target", _check_target(self.target, target_vertices, d))
        for name in ("nominal_endpoint", "delta_nom"):
            if getattr(self, name) is None:
                raise InvalidInputError(f"Expected `{name}` to be given, got None.")
        endpoint = as_finite_array(self.nominal_endpoint, "nominal_endpoint", (d,))
        put(self, "nominal_endpoint", endpoint)
        put(self, "delta_nom", as_positive_float(self.delta_nom, "delta_nom", allow_zero=True))
        for name, allowed in (
            ("containment", CONTAINMENTS),
            ("offsets", OFFSETS),
            ("control_set", CONTROL_SETS),
        ):
            as_choice(getattr(self, name), name, allowed)
        put(self, "auto_containment", self.containment == "auto")
        if self.auto_containment:
            put(self, "containment", "facets")
        start = as_positive_int(self.offset_start, "offset_start", 0)
        if start >= self.N:
            raise InvalidInputError(
                f"Expected `offset_start` < N = {self.N} (some step must carry the offset), "
                f"got {start}."
            )
        put(self, "offset_start", start)
        directions = self.directions
        if directions is None and m == 3:
            directions = _DEFAULT_DIRECTIONS[self.containment]
        count = isinstance(directions, (int, np.integer)) and not isinstance(directions, bool)
        if directions is None or (count and m != 3):
            raise InvalidInputError(
                f"Expected `directions` as an array of unit vectors for {m}-D controls (a count "
                f"is turned into a sphere cover only for 3-D controls), got {directions!r}."
            )
        if count:
            put(self, "directions", sphere_cover(as_positive_int(directions, "directions", 4))[0])
        else:
            s = as_finite_array(directions, "directions", (None, m))
            if len(s) < m + 1 or not np.allclose(np.linalg.norm(s, axis=1), 1.0, atol=1e-9):
                raise InvalidInputError(
                    f"Expected `directions` to hold at least {m + 1} unit vectors, got {len(s)} "
                    "rows (or non-unit ones)."
                )
            put(self, "directions", s)
        if self.v_max is not None:
            put(self, "v_max", as_positive_float(self.v_max, "v_max"))
            if self.dynamics.velocity_indices is None:
                raise InvalidInputError(
                    "Expected `dynamics` to declare `velocity_indices` for the limit `v_max`."
                )
        if self.a_max is not None:
            put(self, "a_max", as_positive_float(self.a_max, "a_max"))
        for name, impossible in (("state_lower", np.inf), ("state_upper", -np.inf)):
            value = getattr(self, name)
            if value is not None:
                try:
                    array = np.asarray(value, dtype=float)  # infinite: an open side of the box
                except (TypeError, ValueError) as exc:
                    raise InvalidInputError(
                        f"Expected `{name}` to be numbers, got {value!r}."
                    ) from exc
                if array.shape != (n,) or np.any(np.isnan(array)):
                    raise InvalidInputError(
                        f"Expected `{name}` to have shape ({n},) without NaN, got {array.shape}."
                    )
                if np.any(array == impossible):
                    raise InvalidInputError(
                        f"Expected `{name}` to hold no {impossible} (no state could meet it), "
                        f"got {array.tolist()}."
                    )
                put(self, name, array)
        if self.state_lower is not None and self.state_upper is not None:
            if np.any(self.state_lower >= self.state_upper):
                raise InvalidInputError("Expected `state_lower` < `state_upper` componentwise.")
        obstacles = tuple(self.obstacles)
        for k, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, Halfspace) or obstacle.normal.shape != (d,):
                raise InvalidInputError(
                    f"Expected `obstacles[{k}]` to be a Halfspace in {d}-D position space, got "
                    f"{obstacle!r}."
                )
        put(self, "obstacles", obstacles)
        if self.lipschitz is not None:
            try:
                lx, lu = self.lipschitz
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(
                    f"Expected `lipschitz` to be a pair (l_x, l_u), got {self.lipschitz!r}."
                ) from exc
            lx = as_positive_float(lx, "lipschitz[0]", allow_zero=True)
            put(self, "lipschitz", (lx, as_positive_float(lu, "lipschitz[1]")))
        if self.state_bound is not None:
            bound = np.asarray(self.state_bound, dtype=float)
            if bound.shape != (n,) or not np.all(bound >= 0):
                raise InvalidInputError(
                    f"Expected `state_bound` to have shape ({n},) with values >= 0, got "
                    f"{self.state_bound!r}."
                )
            put(self, "state_bound", bound)
        if obstacles and isinstance(self.dynamics, LinearDynamics):
            if not _velocities_drive_positions(self.dynamics):
                raise InvalidInputError(
                    "Expected the declared `velocity_indices` to be the positions' time "
                    "derivatives (the position rows of A select them, one per position, and "
                    "B's position rows are zero) with obstacles: the RTC's speed bound "
                    "sqrt(d) v_max between samples holds only then; this model's are not."
                )
        if obstacles and self.speed_bound() is None:
            raise InvalidInputError(
                "Expected `v_max` with obstacles (and `a_max` for nonlinear dynamics): the RTC "
                "needs a speed bound between samples."
            )

    @property
    def times(self) -> np.ndarray:
        """Sample times ``k dt``, s, shape (N+1,)."""
        return self.dt * np.arange(self.N + 1)

    @property
    def position_indices(self) -> np.ndarray:
        """Indices of the position states, shape (d,)."""
        return self.dynamics.position_indices

    def checked_update(
        self, target: object = None, nominal_endpoint: object = None, x0: object = None
    ) -> tuple[TargetSet | None, np.ndarray | None, np.ndarray | None]:
        """Validate new values for a re-solve (dimensions as this problem's); None stays None.

        ``target`` is a :class:`~rgocp.geometry.TargetSet` or the vertices of a polytope (any
        number of them).
        """
        return (
            None if target is None else _check_target(target, None, len(self.position_indices)),
            None
            if nominal_endpoint is None
            else as_finite_array(nominal_endpoint, "nominal_endpoint", self.nominal_endpoint.shape),
            None if x0 is None else as_finite_array(x0, "x0", self.x0.shape),
        )

    def state_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` (n,) each: the state bounds with ``v_max`` on the velocities, the
        tighter of the two per side; infinite where nothing limits a component."""
        n = self.dynamics.n_state
        upper = np.full(n, np.inf) if self.state_upper is None else self.state_upper.copy()
        lower = np.full(n, -np.inf) if self.state_lower is None else self.state_lower.copy()
        if self.v_max is not None:
            vel = self.dynamics.velocity_indices
            upper[vel] = np.minimum(upper[vel], self.v_max)
            lower[vel] = np.maximum(lower[vel], -self.v_max)
        return lower, upper

    def cost(self, u: np.ndarray, radius: float) -> float:
        """``sum_i (w_u u_i.u_i + w_R R_delta^2) / 2`` for nominal controls ``u`` (N, m)."""
        u = np.asarray(u, dtype=float)
        return float(
            0.5 * self.control_weight * np.sum(u * u)
            + 0.5 * self.radius_weight * self.N * radius**2
        )

    def speed_bound(self) -> float | None:
        """The RTC's speed bound ``L`` (2-norm) between samples, m/s, or None without one.

        Linear dynamics whose position rows read ``p' = v`` (:func:`_velocities_drive_positions`;
        None otherwise, a red team's custom models broke the premise): every velocity component
        of every trajectory of the set stays within
        ``v_max`` at every time (the double integrator's velocity is affine within an interval,
        so its sample rows bound it; other models' bending components carry the certified rows
        of :mod:`~rgocp.ocp.between_samples`), so ``|v|_2 <= L = sqrt(d) v_max`` throughout,
        and no acceleration bound is needed. Nonlinear dynamics, whose velocity rows hold at the
        samples only: ``L = sqrt(d) v_max + dt a_max / 2``
        (:func:`~rgocp.reach.coverage.speed_bound`), with the user's ``a_max``.
        """
        if self.v_max is None:
            return None
        v_sup = float(np.sqrt(len(self.position_indices)) * self.v_max)
        if isinstance(self.dynamics, LinearDynamics):
            return v_sup if _velocities_drive_positions(self.dynamics) else None
        if self.a_max is None:
            return None
        return speed_bound(v_sup, self.a_max, self.dt)

    def replace(self, **changes: object) -> RGOCP:
        """A copy with ``changes`` applied, validated like a new problem (the problem is frozen).

        Example: ``problem.replace(x0=new_x0, v_max=0.2)``. An unknown name raises
        :class:`~rgocp.errors.InvalidInputError` naming the closest field.
        """
        if self.auto_containment and "containment" not in changes:
            changes = {**changes, "containment": "auto"}
        return checked_replace(self, changes, "RGOCP field", ("target_vertices",))


def _velocities_drive_positions(dynamics: LinearDynamics) -> bool:
    """Whether ``p' = v`` exactly: the declared velocities, one per position, are the positions'
    time derivatives (the position rows of ``A`` are the identity on the velocity columns and
    zero elsewhere, those of ``B`` zero), the premise of :meth:`RGOCP.speed_bound`. A model
    with a drift or a control in the position rows, or fewer velocities than positions, does
    not bound the speed by ``v_max``."""
    pos, vel = dynamics.position_indices, dynamics.velocity_indices
    if vel is None or len(vel) != len(pos):
        return False
    rows = np.zeros((len(pos), dynamics.n_state))
    rows[np.arange(len(pos)), vel] = 1.0
    A, B = np.asarray(dynamics.A), np.asarray(dynamics.B)
    return bool(np.array_equal(A[pos], rows) and not np.any(B[pos]))


def _target_vertices(problem: RGOCP) -> np.ndarray:
    """Vertices of a polytope that contains ``problem.target``, shape (V, d), m.

    :attr:`~rgocp.geometry.TargetSet.outer_vertices`: the hull's vertices themselves for an
    unpadded target, else those of an outer polytope. For consumers that need vertices:
    containing them contains the target.
    """
    vertices = problem.target.outer_vertices  # cached by the target: the same object each time
    _DERIVED[id(vertices)] = vertices
    return vertices


#: The arrays :attr:`RGOCP.target_vertices` has returned, by identity: ``dataclasses.replace``
#: passes that value back as the ``target_vertices=`` alias, which must not count as a new
#: target (any array computed from it is a new object, and counts).
_DERIVED: weakref.WeakValueDictionary[int, np.ndarray] = weakref.WeakValueDictionary()


# A property, set after the dataclass is made: the class attribute of the same name is the
# default of the `target_vertices=` alias (an InitVar) while the dataclass is being built.
RGOCP.target_vertices = property(_target_vertices)  # type: ignore[assignment,method-assign]


def _check_target(target: object, alias: object, d: int) -> TargetSet:
    if target is not None and alias is not None and _DERIVED.get(id(alias)) is alias:
        alias = None  # dataclasses.replace passes the derived property back as the alias
    # Given, the alias wins: `dataclasses.replace(problem, target_vertices=V)` passes the old
    # `target` along with the new vertices.
    target = alias if alias is not None else target
    name = "target_vertices" if alias is not None else "target"
    if target is None:
        raise InvalidInputError("Expected `target` (a TargetSet or polytope vertices), got None.")
    if not isinstance(target, TargetSet):
        vertices = as_finite_array(target, name, (None, d))
        if len(vertices) == 0:
            raise InvalidInputError(f"Expected `{name}` to hold at least one vertex.")
        target = TargetSet(vertices)
    if target.dim != d:
        raise InvalidInputError(
            f"Expected `{name}` in {d}-D position space, got a {target.dim}-D set."
        )
    return target


def _frozen_setattr(self: RGOCP, name: str, value: object) -> None:
    from dataclasses import FrozenInstanceError

    raise FrozenInstanceError(
        f"cannot assign to field {name!r}: an RGOCP is frozen (its solvers are built from it); "
        f"use problem.replace({name}=...) for a changed copy"
    )


# The dataclass's own frozen __setattr__ says only "cannot assign to field"; this one says what
# to do instead. (A frozen dataclass may not define __setattr__ in its body.)
RGOCP.__setattr__ = _frozen_setattr  # type: ignore[method-assign]

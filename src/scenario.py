"""Scenarios: an RG-OCP and its target, as TOML, validated, with the paper's built in.

A scenario has three tables. ``[target]`` describes the tumbling body and its uncertainty,
``[chaser]`` the controlled system, its limits and its obstacles, ``[solver]`` the method. Every
key has a default (the paper's experiment), so a file need only say what differs; an unknown key
is an error that suggests the closest valid name. :func:`resolve` returns the scenario with every
value explicit, which is what ``result.json`` records.
"""

from __future__ import annotations

import copy
import difflib
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .checks import as_finite_array, as_positive_float, as_positive_int
from .dynamics import HCW, DoubleIntegrator, QuadraticDrag, RigidBody
from .errors import InvalidInputError
from .geometry import GeodesicBall, so3
from .reach import LiftedTube, TargetTube, lifted_tube, target_tube, thin_dense_tube
from .reach.facet_pad import chosen_target_set

if TYPE_CHECKING:  # imported on use: reading or printing a scenario needs no solver stack
    from .ocp import RGOCP

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["BUILTIN", "build", "dump_toml", "load", "resolve", "target_body"]

#: The paper's experiment (section VII) with the values the paper leaves open fixed by rgocp.
PAPER: dict[str, Any] = {
    "name": "paper",
    "target": {
        "inertia": [29.2, 30.0, 38.4],
        "omega": [0.0, 0.0698, 0.0],
        "omega_frame": "world",
        "omega_radius": 0.0,
        "orientation": [0.0, 0.0, 0.0],
        "orientation_radius": 0.17,
        # Orientation samples on the boundary of the ball (plus interior shells for "lifted").
        # The paper used 30: its prism with a certified pad needs 2000 to stay feasible; the
        # lifted set reaches a 10 mm pad with about 200. 250: the fewest that certify the
        # paper's R_delta within 1.03x its limit (python -m rgocp.bench hard, 2e4 realisations:
        # 1.035x at 210, 1.032x at 230, 1.030x at 240, 1.029x at 250; pad 8.4 mm, 8.0 since
        # the Hessian term takes the second variation's quadratic form K_q, 2026-12-25; with
        # the boundary Jacobians below 5.45 mm at 250 and 1.02x, 6.58 mm and 1.023x at 210).
        "samples": 250,
        # Vertices of the lifted set's polytope: "all" samples, or this many of them (at least
        # 4), the pad grown by the dropped samples' exact distance to their hull
        # (rgocp.reach.thinning): a smaller containment program for a few mm more pad. With a
        # count, `samples` is the least: the tube is rebuilt denser while its own pad is more
        # than twice that distance, a lower bound of the polytope's miss, so that the pad is
        # within 3x the miss (thinning.thin_dense_tube; 40 vertices: 477 samples, 4.74 mm).
        "vertices": "all",
        "grasp_point": [1.0, 0.0, 0.0],
        "center": [5.5, 0.0, 0.0],
        "center_radius": 0.0,
        # Relative half-width of the box of each principal moment (0.05 for +-5 %), and the
        # grid of inertias that certifies it (lifted enclosure only).
        "inertia_tolerance": 0.0,
        "inertia_grid": 3,
        # Rate-ball cover (lifted enclosure, with omega_radius > 0): [shells, boundary points];
        # "auto": the tube's default per frame (rgocp.reach.lifted.DEFAULT_RATE_COVER). A string,
        # not None: TOML has no null, and `rgocp scenario` prints every key.
        "omega_cover": "auto",
        # The lifted set's second-order terms that follow computed motions where Gronwall's
        # pad is large (rgocp.reach.lifted.lifted_tube): "auto" tries them (seconds
        # per tube on fast world-frame tumbles), "curvature" also the boundary samples' exact
        # curvature where it is small (the paper: pad 8.0 -> 5.2 mm, reach 20 -> 600 ms),
        # "gronwall" keeps Gronwall's (milliseconds).
        "orientation_term": "auto",
        "rate_term": "auto",
        "enclosure": "lifted",
        "pad_order": "second",
        # Computed Jacobians of the samples' motions in the lifted pad: "boundary" (the boundary
        # samples', one more motion each, at the last time; rgocp.reach.boundary_jacobians: the
        # paper's pad 8.0 -> 5.5 mm), true (the variational equations along every sample, at
        # every time: about 5 times the reach), false (the global Gronwall bounds alone).
        "sensitivities": "boundary",
        "sides": 4,
        "rings": 2,
        "ball_center": "karcher",
    },
    "chaser": {
        "model": "double_integrator",
        "mass": 32.0,
        "mean_motion": 0.0,
        "drag_coefficient": 0.05,  # 1/m, model = "drag" only: v' = u / m - c |v| v
        "x0": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        "N": 30,
        "dt": 1.0,
        # Control directions of the sampled and facet forms (the paper's 32 for "sampled").
        "directions": 256,
        # "auto": facets, and the exact form where the facet answer is not certified
        # (rgocp.ocp.resolve, every convex and linear SCP solve); "facets" never switches.
        "containment": "auto",
        "offsets": "per_step",
        "control_set": "box",
        "u_max": 0.5,
        "v_max": 0.25,  # inf for no velocity limit
        "delta_nom": 0.05,
        "control_weight": 1.0,
        "radius_weight": 1.0,
        "state_lower": [],
        "state_upper": [],
        "obstacles": [],
    },
    # `solver`: a backend of rgocp.ocp.BACKENDS ("qp:piqp", "cvxpy:clarabel", ...) or "auto";
    # `backend` is read as its old name.
    "solver": {"method": "auto", "solver": "auto"},
    # `rgocp online`: measurements every `period` s within eps_R rad and eps_omega rad/s, the
    # measured tubes with `samples` orientations and `enclosure`, re-plans by `solver`; the
    # chaser disturbed by |w| <= w_max m/s^2 and measured within chaser_eps_position m and
    # chaser_eps_velocity m/s; the target's measurements lost with probability drop_fraction
    # or made `delay` s before they arrive with probability late_fraction (Monte Carlo runs),
    # the chaser's with chaser_drop_fraction and chaser_late_fraction (the loop uses a chaser
    # measurement up to `delay` s old);
    # final_within > 0: go final once the final miss bound is within it, m (0: commit to the end);
    # cheaper_final: a committing re-plan goes final where that costs no more than its nominal;
    # final_again: after the final plan, each later cycle may take a final re-plan that spends
    # less, until one keeps the plan in force (false: the final plan is the last decision);
    # miss_budget > 0: the final offset spends the room between the final miss bound and it,
    # m, on effort (0: it aims at the estimate); when not given, chaser.delta_nom (the room the
    # open-loop nominal has too).
    "online": {
        "period": 1.0,
        "eps_R": 0.02,
        "eps_omega": 0.0,
        "runs": 200,
        "samples": 50,
        "enclosure": "lifted",
        "solver": "qp:daqp",
        "w_max": 0.0,
        "chaser_eps_position": 0.0,
        "chaser_eps_velocity": 0.0,
        "drop_fraction": 0.0,
        "late_fraction": 0.0,
        "chaser_drop_fraction": 0.0,
        "chaser_late_fraction": 0.0,
        "delay": 0.0,
        "final_within": 0.0,
        "cheaper_final": True,
        "final_again": True,
        "miss_budget": 0.05,
    },
}

#: The paper's experiment with a floor below the target (z >= -1.2 m): the RTC obstacle rows
#: are active (the unobstructed optimum's trajectories dip to z = -1.10 m, and the RTC ellipsoids
#: below them by up to 0.22 m).
PAPER_OBSTACLE: dict[str, Any] = copy.deepcopy(PAPER)
PAPER_OBSTACLE["name"] = "paper_obstacle"
PAPER_OBSTACLE["chaser"]["obstacles"] = [{"normal": [0.0, 0.0, -1.0], "offset": -1.2}]

#: The paper's interception with a quadratic-drag chaser (c = 0.05 1/m), solved by the certified
#: SCP; v_max = 0.4 m/s leaves room for the drag.
DRAG: dict[str, Any] = copy.deepcopy(PAPER)
DRAG["name"] = "drag"
# 32 rollouts for the SCP; its Brouwer certificate covers one offset for the horizon, reached
# by the exact (least-norm) witnesses.
DRAG["chaser"].update(
    model="drag", v_max=0.4, directions=32, offsets="constant", containment="exact"
)

#: The paper's own chain, to reproduce it: the Karcher ball of 2000 boundary samples padded by
#: the Gronwall bound, lifted to the 8-vertex prism, and the paper's 32 sampled directions.
PAPER_PRISM: dict[str, Any] = copy.deepcopy(PAPER)
PAPER_PRISM["name"] = "paper_prism"
PAPER_PRISM["target"].update(enclosure="prism", samples=2000)
PAPER_PRISM["chaser"].update(containment="sampled", directions=32)

#: Built-in scenarios by name.
BUILTIN: dict[str, dict[str, Any]] = {
    "paper": PAPER,
    "paper_obstacle": PAPER_OBSTACLE,
    "paper_prism": PAPER_PRISM,
    "drag": DRAG,
}

_CHOICES = {
    ("target", "omega_frame"): ("world", "body"),
    ("target", "enclosure"): ("lifted", "prism", "polytope"),
    ("target", "pad_order"): ("second", "first"),
    ("target", "sensitivities"): (False, True, "boundary"),
    ("target", "orientation_term"): ("auto", "curvature", "gronwall"),
    ("target", "rate_term"): ("auto", "gronwall"),
    ("target", "ball_center"): ("karcher", "minimax"),
    ("chaser", "model"): ("double_integrator", "hcw", "drag"),
    ("chaser", "control_set"): ("box", "ball"),
    ("chaser", "containment"): ("auto", "exact", "facets", "sampled"),
    ("chaser", "offsets"): ("per_step", "constant"),
    ("solver", "method"): ("auto", "convex", "scp"),
    ("online", "enclosure"): ("lifted", "prism", "polytope"),
}


def load(source: str | Path | Mapping[str, Any]) -> dict[str, Any]:
    """Read a scenario: a built-in name, a TOML file, or a mapping; return it resolved.

    Raises
    ------
    InvalidInputError
        For an unreadable file, invalid TOML, an unknown key (with the closest valid one) or a
        value of the wrong kind.
    """
    if isinstance(source, Mapping):
        data = dict(source)
    elif isinstance(source, str) and source in BUILTIN:
        data = copy.deepcopy(BUILTIN[source])
    else:
        path = Path(source)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            known = ", ".join(BUILTIN)
            raise InvalidInputError(
                f"Cannot read scenario {str(source)!r} ({exc.strerror}); built-in ones: {known}."
            ) from exc
        except UnicodeDecodeError as exc:
            raise InvalidInputError(
                f"Expected scenario {str(source)!r} to be UTF-8 TOML text, got bytes that are not."
            ) from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InvalidInputError(f"Invalid TOML in {str(path)!r}: {exc}.") from exc
        data.setdefault("name", path.stem)
    return resolve(data)


def resolve(data: Mapping[str, Any]) -> dict[str, Any]:
    """Fill every default from the paper's scenario and check every key and type."""
    resolved = copy.deepcopy(PAPER)
    data = _renamed(data)
    _check_keys(data, resolved, "")
    for key, value in data.items():
        if isinstance(value, Mapping):
            resolved[key].update(copy.deepcopy(dict(value)))
        else:
            resolved[key] = value
    if "miss_budget" not in data.get("online", {}):
        # The online loop's final offset may spend what the open-loop nominal may miss by.
        delta_nom = resolved["chaser"]["delta_nom"]
        numeric = isinstance(delta_nom, (int, float)) and not isinstance(delta_nom, bool)
        resolved["online"]["miss_budget"] = float(delta_nom) if numeric else 0.0
    for (table, key), choices in _CHOICES.items():
        if resolved[table][key] not in choices:
            raise InvalidInputError(
                f"Expected `{table}.{key}` to be one of {', '.join(choices)}, "
                f"got {resolved[table][key]!r}."
            )
    _check_solver(resolved["solver"]["solver"])
    _check_online_solver(resolved["online"]["solver"])
    _check_online_uncertainty(resolved["online"])
    obstacles = resolved["chaser"]["obstacles"]
    if not isinstance(obstacles, list):
        raise InvalidInputError("Expected `chaser.obstacles` to be an array of tables.")
    for k, obstacle in enumerate(obstacles):
        if not isinstance(obstacle, Mapping):
            raise InvalidInputError(f"Expected `chaser.obstacles[{k}]` to be a table.")
        _check_keys(obstacle, {"normal": None, "offset": None}, f"chaser.obstacles[{k}].")
        if set(obstacle) != {"normal", "offset"}:
            raise InvalidInputError(
                f"Expected `chaser.obstacles[{k}]` to have `normal` and `offset`."
            )
    if not isinstance(resolved["name"], str):
        raise InvalidInputError(f"Expected `name` to be a string, got {resolved['name']!r}.")
    return resolved


def _renamed(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """``solver.backend``, the old name of ``solver.solver``, read as the new one."""
    table = data.get("solver")
    if not isinstance(table, Mapping) or "backend" not in table:
        return data
    if "solver" in table:
        raise InvalidInputError(
            "Expected one of `solver.solver` and `solver.backend` (its old name), got both."
        )
    renamed = {("solver" if k == "backend" else k): v for k, v in table.items()}
    return {**data, "solver": renamed}


def _check_solver(name: object) -> None:
    from .ocp.registry import get_backend

    if name != "auto":
        get_backend(name, argument="solver.solver")


def _check_online_solver(name: object) -> None:
    from .ocp.registry import lookup_backend

    backend = lookup_backend(name, argument="online.solver")  # installed or not: a name check
    if backend.family == "nlp":
        raise InvalidInputError(
            "Expected `online.solver` to be a backend whose program is built once (qp:, conic: "
            f"or cvxpy:), got {backend.name!r}."
        )


#: The ``[online]`` keys of the chaser's uncertainty and the measurement losses: their units.
_ONLINE_BOUNDS = {
    "w_max": "m/s^2",
    "chaser_eps_position": "m",
    "chaser_eps_velocity": "m/s",
    "drop_fraction": "a probability",
    "late_fraction": "a probability",
    "chaser_drop_fraction": "a probability",
    "chaser_late_fraction": "a probability",
    "delay": "s",
    "final_within": "m",
    "miss_budget": "m",
}


def _check_online_uncertainty(online: Mapping[str, Any]) -> None:
    """Each bound a finite number >= 0, the fractions at most 1 together, the delay shorter
    than the period (a late measurement is older than the cycle, newer than the last), the
    stop rule and the final re-plans (``cheaper_final``, ``final_again``) booleans."""
    for key in ("cheaper_final", "final_again"):
        if not isinstance(online[key], bool):
            raise InvalidInputError(
                f"Expected `online.{key}` to be true or false, got {online[key]!r}."
            )
    for key, unit in _ONLINE_BOUNDS.items():
        value = online[key]
        number = value if isinstance(value, (int, float)) and not isinstance(value, bool) else None
        if number is None or not np.isfinite(number) or number < 0:
            raise InvalidInputError(
                f"Expected `online.{key}` to be a finite number >= 0 ({unit}), got {value!r}."
            )
    for who in ("", "chaser_"):
        drop, late = online[f"{who}drop_fraction"], online[f"{who}late_fraction"]
        if drop + late > 1:
            raise InvalidInputError(
                f"Expected `online.{who}drop_fraction` + `online.{who}late_fraction` <= 1, got "
                f"{drop!r} + {late!r} = {drop + late:g}."
            )
    period = online["period"]
    if isinstance(period, (int, float)) and online["delay"] >= period:
        raise InvalidInputError(
            f"Expected `online.delay` shorter than `online.period` = {period!r} s, got "
            f"{online['delay']!r} s."
        )


def _check_keys(data: Mapping[str, Any], valid: Mapping[str, Any], prefix: str) -> None:
    for key, value in data.items():
        if key not in valid:
            close = difflib.get_close_matches(str(key), list(valid), n=1)
            hint = f"; did you mean `{prefix}{close[0]}`?" if close else ""
            raise InvalidInputError(f"Unknown scenario key `{prefix}{key}`{hint}")
        if isinstance(valid[key], dict):
            if not isinstance(value, Mapping):
                raise InvalidInputError(f"Expected `{prefix}{key}` to be a table, got {value!r}.")
            _check_keys(value, valid[key], f"{prefix}{key}.")
        elif isinstance(value, Mapping):
            raise InvalidInputError(f"Expected `{prefix}{key}` to be a value, got a table.")


def build(scenario: Mapping[str, Any]) -> tuple[TargetTube | LiftedTube, RGOCP]:
    """The target tube and the RG-OCP of a resolved scenario.

    Errors name the scenario key (``chaser.x0``), not the library argument (``x0``).
    """
    try:
        return _build(scenario)
    except InvalidInputError as exc:
        raise InvalidInputError(_scenario_names(str(exc), scenario)) from exc


def _scenario_names(message: str, scenario: Mapping[str, Any]) -> str:
    """Rewrite backquoted argument names that are scenario keys as ``table.key``."""

    def rename(match: re.Match[str]) -> str:
        name = match.group(1)
        for table in ("chaser", "target", "solver"):
            if name in scenario[table]:
                return f"`{table}.{name}`"
        return match.group(0)

    return re.sub(r"`([A-Za-z_][A-Za-z_0-9]*)`", rename, message)


def _build(scenario: Mapping[str, Any]) -> tuple[TargetTube | LiftedTube, RGOCP]:
    from .ocp import RGOCP, Halfspace  # the package imports cvxpy: on use, not on `import`

    t, c = scenario["target"], scenario["chaser"]
    N = as_positive_int(c["N"], "chaser.N")
    dt = as_positive_float(c["dt"], "chaser.dt")
    body, ball = target_body(scenario)
    common = {
        "center": _field(t, "target", "center"),
        "center_radius": t["center_radius"],
        "samples": t["samples"],
    }
    times, grasp = dt * np.arange(N + 1), _field(t, "target", "grasp_point")
    if t["enclosure"] == "lifted":
        if t["vertices"] != "all" and (
            isinstance(t["vertices"], bool) or not isinstance(t["vertices"], int)
        ):
            raise InvalidInputError(
                f"Expected `target.vertices` to be 'all' or an integer >= 4, got {t['vertices']!r}."
            )

        def lift(samples: int) -> LiftedTube:
            return lifted_tube(
                body,
                ball,
                times,
                grasp,
                order=t["pad_order"],
                sensitivities=t["sensitivities"],
                inertia_tolerance=t["inertia_tolerance"],
                inertia_grid=t["inertia_grid"],
                omega_cover=_omega_cover(t["omega_cover"]),
                orientation_term=t["orientation_term"],
                rate_term=t["rate_term"],
                **{**common, "samples": samples},
            )

        if t["vertices"] == "all":
            tube = lift(t["samples"])
        else:
            # `samples` the least: denser where the thinned pad would be over 3x its miss.
            vertices = as_positive_int(t["vertices"], "target.vertices", minimum=4)
            tube = thin_dense_tube(lift, t["samples"], vertices)
    else:
        if t["vertices"] != "all":
            raise InvalidInputError(
                f"Expected `target.vertices` = 'all' with `target.enclosure` {t['enclosure']!r}: "
                "only the lifted set is thinned."
            )
        if np.any(np.asarray(t["inertia_tolerance"], dtype=float) != 0):
            raise InvalidInputError(
                "Expected `target.inertia_tolerance` = 0 with `target.enclosure` "
                f"{t['enclosure']!r}: inertia uncertainty is certified by the lifted enclosure."
            )
        tube = target_tube(
            body,
            ball,
            times,
            grasp,
            enclosure=t["enclosure"],
            sides=t["sides"],
            rings=t["rings"],
            ball_center=t["ball_center"],
            **common,
        )
    if c["model"] == "double_integrator":
        dynamics = DoubleIntegrator(as_positive_float(c["mass"], "chaser.mass"))
    elif c["model"] == "drag":
        dynamics = QuadraticDrag(
            as_positive_float(c["mass"], "chaser.mass"),
            as_positive_float(c["drag_coefficient"], "chaser.drag_coefficient", allow_zero=True),
        )
    else:
        dynamics = HCW(
            as_positive_float(c["mean_motion"], "chaser.mean_motion"),
            as_positive_float(c["mass"], "chaser.mass"),
        )
    problem = RGOCP(
        dynamics=dynamics,
        x0=_field(c, "chaser", "x0"),
        N=N,
        dt=dt,
        u_max=c["u_max"],
        # The lifted set with per-direction pads where cheap and tighter (few boundary samples
        # on the curved boundary case: rgocp.reach.facet_pad), else the hull with its pad.
        target=chosen_target_set(tube, len(tube.times) - 1),
        nominal_endpoint=tube.nominal_grasp[-1],
        delta_nom=c["delta_nom"],
        directions=c["directions"],
        containment=c["containment"],
        offsets=c["offsets"],
        control_set=c["control_set"],
        v_max=None if c["v_max"] == float("inf") else c["v_max"],
        state_lower=_optional_state(c, "state_lower", dynamics.n_state),
        state_upper=_optional_state(c, "state_upper", dynamics.n_state),
        obstacles=tuple(
            Halfspace(
                _field(o, f"chaser.obstacles[{k}]", "normal"),
                as_finite_array(o["offset"], f"chaser.obstacles[{k}].offset", ()),
            )
            for k, o in enumerate(c["obstacles"])
        ),
        control_weight=c["control_weight"],
        radius_weight=c["radius_weight"],
    )
    return tube, problem


def _omega_cover(value: object) -> tuple[int, int] | None:
    if value is None or value == "auto":  # None: a JSON document's null
        return None
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise InvalidInputError(
            "Expected `target.omega_cover` to be [shells, points] (two integers) or 'auto', "
            f"got {value!r}."
        )
    return as_positive_int(value[0], "target.omega_cover[0]"), as_positive_int(
        value[1], "target.omega_cover[1]", minimum=4
    )


def target_body(scenario: Mapping[str, Any]) -> tuple[RigidBody, GeodesicBall]:
    """The target's dynamics and its initial orientation ball."""
    t = scenario["target"]
    body = RigidBody(
        _field(t, "target", "inertia"),
        _field(t, "target", "omega"),
        omega_frame=t["omega_frame"],
        omega_radius=as_positive_float(t["omega_radius"], "target.omega_radius", allow_zero=True),
    )
    return body, GeodesicBall(_orientation(t["orientation"]), t["orientation_radius"])


def _field(table: Mapping[str, Any], prefix: str, key: str) -> np.ndarray:
    return as_finite_array(table[key], f"{prefix}.{key}")


def _orientation(value: object) -> np.ndarray:
    """A rotation vector (3,) in radians, or a rotation matrix (3, 3)."""
    array = as_finite_array(value, "target.orientation")
    if array.shape == (3,):
        return so3.exp(array)
    if array.shape == (3, 3):
        return so3.as_rotation_matrix(array, "target.orientation")
    raise InvalidInputError(
        "Expected `target.orientation` to be a rotation vector (3,) or a matrix (3, 3), got "
        f"shape {array.shape}."
    )


def _optional_state(chaser: Mapping[str, Any], key: str, n: int) -> np.ndarray | None:
    value = chaser[key]
    if value is None or (isinstance(value, list) and not value):
        return None
    try:
        array = np.asarray(value, dtype=float)  # +-inf allowed: an open side of the box
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"Expected `chaser.{key}` to be numbers, got {value!r}.") from exc
    if np.shape(array) != (n,):
        raise InvalidInputError(
            f"Expected `chaser.{key}` to have {n} entries (or be empty), got {np.shape(array)}."
        )
    return array


#: Units and conventions, written beside each value by :func:`dump_toml`.
_NOTES = {
    "target.inertia": "principal moments of inertia, kg m^2 (only their ratios matter)",
    "target.omega": "initial angular velocity, rad/s",
    "target.omega_frame": "frame of `omega`: world or body",
    "target.omega_radius": "uncertainty ball of omega, rad/s",
    "target.orientation": "initial attitude as a rotation vector (axis * angle), rad",
    "target.orientation_radius": "geodesic radius of the attitude uncertainty ball, rad",
    "target.samples": "attitudes sampled to certify the ball (the least, with target.vertices)",
    "target.grasp_point": "grasp point in the body frame, m",
    "target.center": "target centre in the world frame, m",
    "target.center_radius": "uncertainty ball of the centre, m",
    "target.inertia_tolerance": "relative half-width of each principal moment's box",
    "target.inertia_grid": "grid inertias per principal moment certifying the box",
    "target.omega_cover": "rate-ball cover: [shells, points on the outer shell], or auto",
    "target.orientation_term": (
        "exact world rate: auto (local bounds where gronwall's pad is large), curvature (also "
        "the boundary samples' exact curvature where it is small) or gronwall"
    ),
    "target.rate_term": "world rate ball: auto (second-order pad if tighter) or gronwall",
    "chaser.mass": "kg",
    "chaser.mean_motion": "orbit rate for model = hcw, rad/s",
    "chaser.x0": "initial state: position (m) then velocity (m/s)",
    "chaser.N": "control intervals",
    "chaser.dt": "control interval, s",
    "chaser.directions": "control directions sampled on the unit sphere",
    "chaser.u_max": "control limit per component (box) or in 2-norm (ball), N",
    "chaser.v_max": "velocity limit per component, m/s (inf: none)",
    "chaser.delta_nom": "nominal endpoint tolerance per component, m",
    "solver.method": "auto, convex or scp",
    "solver.solver": "auto, or a backend: qp:piqp, cvxpy:clarabel, nlp:ipopt, ...",
}


def dump_toml(scenario: Mapping[str, Any]) -> str:
    """Write a resolved scenario as TOML (the subset scenarios use)."""
    lines = [f"name = {_toml_value(scenario['name'])}"]
    for table in ("target", "chaser", "solver", "online"):
        lines += ["", f"[{table}]"]
        arrays = []
        for key, value in scenario[table].items():
            if isinstance(value, list) and value and isinstance(value[0], Mapping):
                arrays.append((key, value))
            else:
                note = _NOTES.get(f"{table}.{key}")
                lines.append(f"{key} = {_toml_value(value)}" + (f"  # {note}" if note else ""))
        for key, items in arrays:
            for item in items:
                lines += ["", f"[[{table}.{key}]]"]
                lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        number = float(value)
        if np.isinf(number):
            return "inf" if number > 0 else "-inf"
        return repr(number)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise InvalidInputError(f"Cannot write {value!r} as TOML.")

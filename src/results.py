"""``result.json``: what a solve found, with the full scenario, in a stable documented format.

Format ``rgocp.result/1`` (every array a nested list, SI units, radians):

- ``format``, ``status``, ``reason``, ``scenario`` (every value explicit);
- ``times`` (N+1), ``u_nominal`` (N x m), ``x_nominal`` (N+1 x n, position then velocity),
  ``R_delta``, ``directions`` (M x m), ``lambda`` (M_target x M);
- ``target``: ``vertices`` (M_target x 3), ``nominal_endpoint`` (3), ``ball_center`` (3 x 3),
  ``ball_radius``, and the certificate of the tube: ``sample_radius``, ``pad``, ``samples``,
  ``cover_radius``;
- ``cost``, ``certified`` (false for nonlinear dynamics: see :class:`~rgocp.ocp.RGOCPResult`),
  ``timings_ms`` {``reach``, ``ocp``, ``total``}, ``solver`` {``method``, ``backend``,
  ``iterations``}.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInputError
from .ocp import RGOCP, RGOCPResult
from .reach import TargetTube

__all__ = ["FORMAT", "load_solution", "read_result", "result_document", "write_result"]

#: Identifier of the format written by :func:`write_result`.
FORMAT = "rgocp.result/1"


def result_document(
    scenario: Mapping[str, Any],
    tube: TargetTube,
    problem: RGOCP,
    result: RGOCPResult,
    reach_ms: float,
) -> dict[str, Any]:
    """The JSON-ready document of a solve."""
    last = len(tube.times) - 1
    ocp_ms = result.timings_ms.get("total", float("nan"))
    return {
        "format": FORMAT,
        "status": result.status,
        "reason": result.reason,
        "scenario": scenario,
        "times": problem.times,
        "u_nominal": result.u_nominal,
        "x_nominal": result.x_nominal,
        "R_delta": result.R_delta,
        "directions": result.directions,
        "lambda": result.Lambda,
        "target": {
            "vertices": problem.target_vertices,
            "nominal_endpoint": problem.nominal_endpoint,
            "ball_center": tube.centers[last],
            "ball_radius": float(tube.radius[last]),
            "sample_radius": float(tube.sample_radius[last]),
            "pad": float(tube.pad[last]),
            "samples": tube.cover_size,
            "cover_radius": tube.cover_radius,
        },
        "cost": result.cost,
        "certified": result.certified,
        "timings_ms": {"reach": reach_ms, "ocp": ocp_ms, "total": reach_ms + ocp_ms},
        "solver": {
            "method": result.method,
            "backend": result.backend,
            "iterations": result.iterations,
        },
    }


def write_result(path: str | Path, document: Mapping[str, Any]) -> Path:
    """Write a document as JSON (NaN written as null), creating the folder; return the path."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(_plain(document), indent=1) + "\n", encoding="utf-8")
    except OSError as exc:
        raise InvalidInputError(f"Cannot write {str(path)!r}: {exc.strerror}.") from exc
    return path


def read_result(path: str | Path) -> dict[str, Any]:
    """Read a ``result.json`` and check its format."""
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidInputError(f"Cannot read {str(path)!r}: {exc.strerror}.") from exc
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{str(path)!r} is not JSON: {exc}.") from exc
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InvalidInputError(f"Expected {str(path)!r} to be an {FORMAT} document.")
    return document


def load_solution(
    document: Mapping[str, Any],
) -> tuple[dict[str, Any], TargetTube, RGOCP, RGOCPResult]:
    """Rebuild a solved document's scenario, tube, problem and result (rollouts recomputed).

    The scenario is rebuilt from its resolved values, deterministically, so the tube and the
    problem are the ones that were solved.
    """
    from .scenario import build, load

    if document.get("status") != "solved":
        raise InvalidInputError(f"Expected a solved result, got status {document.get('status')!r}.")
    scenario = load(document["scenario"])
    tube, problem = build(scenario)
    V, M, m = len(problem.target_vertices), len(problem.directions), problem.dynamics.n_control
    expected = {
        "u_nominal": (problem.N, m),
        "x_nominal": (problem.N + 1, problem.dynamics.n_state),
        "directions": (M, m),
        "lambda": (V, M),
    }
    try:
        arrays = {key: np.asarray(document[key], dtype=float) for key in expected}
        R = float(document["R_delta"])
        cost = float(document["cost"])
        method = str(document["solver"]["method"])
        backend = str(document["solver"]["backend"])
        iterations = int(document["solver"]["iterations"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"Expected the fields of an {FORMAT} document: {exc!r}.") from exc
    for key, shape in expected.items():
        if arrays[key].shape != shape or not np.all(np.isfinite(arrays[key])):
            raise InvalidInputError(
                f"Expected `{key}` of the result to be finite with shape {shape}, got "
                f"{arrays[key].shape}."
            )
    u, S = arrays["u_nominal"], arrays["directions"]
    controls = u[None] + R * S[:, None, :]
    x0 = np.broadcast_to(problem.x0, (len(S), len(problem.x0)))
    result = RGOCPResult(
        status="solved",
        reason=str(document.get("reason", "")),
        u_nominal=u,
        x_nominal=arrays["x_nominal"],
        R_delta=R,
        Lambda=arrays["lambda"],
        directions=S,
        rollouts=problem.dynamics.rollout(x0, controls, problem.dt),
        cost=cost,
        method=method,
        backend=backend,
        iterations=iterations,
        certified=bool(document.get("certified", True)),
    )
    return scenario, tube, problem, result


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value

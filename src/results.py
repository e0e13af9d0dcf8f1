"""``result.json``: what a solve found, with the full scenario, in a stable documented format.

Format ``rgocp.result/2`` (every array a nested list, SI units, radians):

- ``format``, ``status``, ``reason``, ``scenario`` (every value explicit);
- ``times`` (N+1), ``u_nominal`` (N x m), ``x_nominal`` (N+1 x n, position then velocity),
  ``R_delta``, ``offsets`` (``"per_step"`` or ``"constant"``: the control set the guarantee
  covers), ``containment`` (its form), ``directions`` (M x m), ``lambda`` (V x M, the sampled
  form only, else null);
- ``target``: the target set at ``T_f``, ``points`` (V x 3, the hull vertices of its points),
  ``pad`` (m), ``vertices`` (an outer polytope's vertices), ``nominal_endpoint`` (3), and
  ``enclosure``: what certifies it (its kind, sample count and bounds);
- ``witnesses`` (V x m): for each target point of the containment rows, the offset ``s`` with
  ``|s| <= 1`` whose control reaches it;
- ``cost``, ``certified`` (see :class:`~rgocp.ocp.RGOCPResult`), ``certificate`` {``margin``
  (relative tightening of the rows given to the solver), ``recheck_slack`` (the worst relative
  slack of the exact re-check)}, ``timings_ms`` {``reach``, ``ocp``, ``total``}, ``solver``
  {``method``, ``backend``, ``iterations``}.

Files of format ``rgocp.result/1`` (rgocp before the target-set change) are refused with a
message: their ``scenario`` table still loads, so re-solving it gives a current file.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInputError
from .ocp import RGOCP, RGOCPResult
from .ocp.assemble import Certifier, CertifierLike, RawAnswer, assemble
from .reach import TargetTube
from .status import Status

__all__ = ["FORMAT", "load_solution", "read_result", "result_document", "write_result"]

#: Identifier of the format written by :func:`write_result`.
FORMAT = "rgocp.result/2"


def result_document(
    scenario: Mapping[str, Any],
    tube: TargetTube,
    problem: RGOCP,
    result: RGOCPResult,
    reach_ms: float,
) -> dict[str, Any]:
    """The JSON-ready document of a solve.

    Its ``scenario`` records the forms the guarantee covers: where the method solved another
    offset set or containment than the scenario asked (the nonlinear SCP certifies constant
    offsets), the scenario's keys say what was solved and ``notes`` says what changed, so that
    the document re-builds the problem its answer solved (``rgocp verify``).
    """
    from .ocp.containment import CERTIFICATE_MARGIN  # on use (the module imports cvxpy)

    ocp_ms = result.timings_ms.get("total", float("nan"))
    scenario, notes = solved_forms(scenario, result)
    return {
        "format": FORMAT,
        "status": result.status,
        "reason": result.reason,
        "notes": notes,
        "scenario": scenario,
        "times": problem.times,
        "u_nominal": result.u_nominal,
        "x_nominal": result.x_nominal,
        "R_delta": result.R_delta,
        "offsets": result.offsets,
        "containment": result.containment,
        "directions": result.directions,
        "lambda": result.Lambda,
        "target": {
            "points": problem.target.vertices,
            "pad": problem.target.pad,
            "vertices": problem.target_vertices,
            "nominal_endpoint": problem.nominal_endpoint,
            "enclosure": tube.certificate(),
            # The per-direction polytope's rows (rgocp.reach.facet_pad), where the set is one.
            "rows": problem.target.certificate(),
        },
        "witnesses": result.witnesses,
        "cost": result.cost,
        "certified": result.certified,
        "certificate": {"margin": CERTIFICATE_MARGIN, "recheck_slack": result.recheck_slack},
        "timings_ms": {"reach": reach_ms, "ocp": ocp_ms, "total": reach_ms + ocp_ms},
        "solver": {
            "method": result.method,
            "backend": result.backend,
            "iterations": result.iterations,
        },
    }


def solved_forms(
    scenario: Mapping[str, Any], result: RGOCPResult
) -> tuple[Mapping[str, Any], list[str]]:
    """``scenario`` with the offsets and containment ``result`` solved, and a note per change
    (the backend too: the linear SCP poses cvxpy subproblems, so ``conic:clarabel`` asked runs
    as ``cvxpy:clarabel``; the scenario keeps the name asked), unless a form's note names the
    backend already. ``containment = "auto"`` is posed as "facets", which is no change; its
    switch to "exact" is one (with the backend that solved it: ``qp:*`` asked, ``conic:*``)."""
    from .ocp.registry import lookup_backend

    chaser = scenario["chaser"]
    solved = {"offsets": result.offsets, "containment": result.containment}
    notes = [
        f"chaser.{key} = {form!r} (the scenario asks {chaser[key]!r}): {result.method} "
        f"({result.backend}) solves and certifies {form!r}"
        for key, form in solved.items()
        if chaser[key] != form and (chaser[key], form) != ("auto", "facets")
    ]
    changed = {**scenario, "chaser": {**chaser, **solved}} if notes else scenario
    asked = scenario.get("solver", {}).get("solver", "auto")
    if asked != "auto" and lookup_backend(asked).name != result.backend and not notes:
        notes.append(
            f"solver.solver = {asked!r}: {result.method} solved with {result.backend!r}, the "
            "backend its subproblems take for that solver"
        )
    return changed, notes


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
    if isinstance(document, dict) and document.get("format") == "rgocp.result/1":
        raise InvalidInputError(
            f"{str(path)!r} is an rgocp.result/1 document, written before target sets carried "
            "their points and pad; re-solve its scenario (its `scenario` table loads as it is) "
            f"to get an {FORMAT} file."
        )
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InvalidInputError(f"Expected {str(path)!r} to be an {FORMAT} document.")
    # JSON has no infinity: an unbounded state component was written as null; read it back.
    chaser = document.get("scenario", {}).get("chaser", {})
    for key, side in (("state_lower", -math.inf), ("state_upper", math.inf)):
        if isinstance(chaser.get(key), list):
            chaser[key] = [side if value is None else value for value in chaser[key]]
    return document


def load_solution(
    document: Mapping[str, Any] | str | Path,
) -> tuple[dict[str, Any], TargetTube, RGOCP, RGOCPResult]:
    """Rebuild a solved document's scenario, tube, problem and result.

    The scenario is rebuilt from its resolved values, deterministically, so the tube and the
    problem are the ones that were solved. The result is the answer ``(u*, R)`` passed through
    the certification gate again (:func:`~rgocp.ocp.assemble.assemble`): its trajectories, cost,
    witnesses and ``certified`` are recomputed, not read (a document whose answer fails the
    re-check loads as ``inaccurate``, not certified).

    Parameters
    ----------
    document : mapping, str or pathlib.Path
        A result document as :func:`read_result` returns it, or the path of a ``result.json``.

    Returns
    -------
    scenario : dict
    tube : TargetTube or LiftedTube
    problem : RGOCP
    result : RGOCPResult
    """
    from .scenario import build, load

    if isinstance(document, (str, Path)):
        document = read_result(document)
    if not isinstance(document, Mapping):
        raise InvalidInputError(
            "Expected `document` to be a result document (a mapping) or the path of a "
            f"result.json, got {type(document).__name__}."
        )
    if document.get("status") != "solved":
        raise InvalidInputError(f"Expected a solved result, got status {document.get('status')!r}.")
    scenario = load(document["scenario"])
    tube, problem = build(scenario)
    M, m = len(problem.directions), problem.dynamics.n_control
    expected = {
        "u_nominal": (problem.N, m),
        "x_nominal": (problem.N + 1, problem.dynamics.n_state),
        "directions": (M, m),
    }
    # The form the result records (an SCP answer writes the sampled form whatever the problem's).
    containment = str(document.get("containment", problem.containment))
    if containment == "sampled":
        expected["lambda"] = (len(problem.target_vertices), M)
    points = problem.target_vertices if containment == "sampled" else problem.target.vertices
    expected["witnesses"] = (len(points), m)
    try:
        arrays = {key: np.asarray(document[key], dtype=float) for key in expected}
        if any(arrays[key].ndim == 0 for key in expected):  # a null where an array belongs
            raise ValueError("null array")
        R = float(document["R_delta"])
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
    if not np.allclose(arrays["directions"], problem.directions, rtol=0.0, atol=1e-12):
        raise InvalidInputError(
            "Expected the result's `directions` to be the scenario's (they are rebuilt from its "
            "seed), got others: the document was edited or written by another rgocp."
        )
    offsets = str(document.get("offsets", problem.offsets))
    # The result is re-checked by the gate like a fresh answer: `certified` is decided again
    # from (u*, R) alone, never read from the document.
    raw = RawAnswer(
        status=Status.OPTIMAL,
        message=str(document.get("reason", "")),
        u=arrays["u_nominal"],
        R=R,
        Lambda=arrays.get("lambda"),
        method=method,
        backend=backend,
        iterations=iterations,
    )
    result = assemble(raw, _certifier(problem, method, containment, offsets))
    return scenario, tube, problem, result


def _certifier(problem: RGOCP, method: str, containment: str, offsets: str) -> CertifierLike:
    """The gate's re-check of an answer solved by ``method`` in the recorded forms."""
    from .dynamics import LinearDynamics
    from .ocp.brouwer import BrouwerCertifier, SampledCertifier
    from .ocp.scp import known_bound

    solved = problem
    if (problem.containment, problem.offsets) != (containment, offsets):
        solved = dataclasses.replace(problem, containment=containment, offsets=offsets)
    if isinstance(problem.dynamics, LinearDynamics):
        return Certifier(solved)
    bound = known_bound(problem) if containment == "exact" else None
    if bound is None:
        return SampledCertifier(solved)
    return BrouwerCertifier(solved, bound)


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

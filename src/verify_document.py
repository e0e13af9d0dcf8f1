"""A result document checked against what it claims, then verified (:func:`rgocp.verify.verify`).

:func:`verify_document` rebuilds the document's scenario and checks the stored target set
against the one re-derived from it, the nominal trajectory, the cost and ``certified`` against
what the controls give; ``solver.backend`` against the registry; ``certificate``
(``recheck_slack`` against the gate's re-check and against verify's own worst slack, ``margin``
against rgocp's constant); ``notes`` against the forms the document solved. A claim verify
cannot check (how the program's rows were posed, a note of no known form) is listed as
unchecked, never as verified.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .ocp import RGOCP, RGOCPResult
from .reach import TargetTube
from .verify import Check, Verification, simulate, unchecked, verify

__all__ = ["SLACK_TOLERANCE", "verify_document"]


def verify_document(document: Mapping[str, Any], **options: Any) -> Verification:
    """Verify a ``result.json`` document: rebuild its scenario, check the document, then verify.

    The document's own claims are checked against what its scenario and controls give: the stored
    target set (points, pad, vertices, nominal endpoint), the nominal trajectory, the cost and,
    for linear dynamics, ``certified`` against the exact worst cases of the limits; any
    disagreement is a failed check that names the field.
    """
    from .results import FORMAT, load_solution
    from .scenario import target_body

    scenario, tube, problem, result = load_solution(document)
    body, orientation = target_body(scenario)
    stated = document.get("format")
    claims = [
        Check(f"field `format` is {FORMAT!r}", float(stated == FORMAT), 1.0, stated == FORMAT)
    ]
    claims += _document_checks(document, problem, result)
    checked = verify(tube, body, orientation, problem, result, **options)
    claims.extend(_certificate_checks(document, result, checked))
    claims.extend(_recorded_checks(document, tube, problem, result))
    if getattr(problem.dynamics, "is_linear", False):
        holds = all(c.ok for c in checked.checks)
        claimed = bool(document.get("certified"))
        claims.append(
            Check(
                "field `certified` matches the checks",
                float(claimed),
                float(holds),
                claimed == holds or not claimed,
                "a certified claim needs every check to hold",
            )
        )
    return Verification((*claims, *checked.checks))


#: How far verify's own worst relative slack may lie above the document's
#: ``certificate.recheck_slack``: the re-check bounds each family from above (its sub-grid
#: bound between samples, the RTC ellipsoids, the pad's triangle inequality), verify's own
#: values are attained by controls of the set, so only rounding separates them the other way.
SLACK_TOLERANCE = 1e-9


def _certificate_checks(
    document: Mapping[str, Any], result: RGOCPResult, checked: Verification
) -> list[Check]:
    """``solver.backend``, ``certificate`` and ``notes`` against what verify can establish."""
    from .ocp.containment import CERTIFICATE_MARGIN
    from .ocp.registry import BACKENDS

    checks = []
    solver = document.get("solver", {})
    backend = solver.get("backend") if isinstance(solver, Mapping) else None
    known = isinstance(backend, str) and backend in BACKENDS
    checks.append(
        Check(
            "field `solver.backend` is a backend of the registry",
            float(known),
            1.0,
            known,
            f"{backend!r}" + ("" if known else f" is not one of {', '.join(BACKENDS)}"),
        )
    )
    certificate = document.get("certificate", {})
    certificate = certificate if isinstance(certificate, Mapping) else {}
    try:
        stored = float(certificate["recheck_slack"])
    except (KeyError, TypeError, ValueError):
        stored = float("nan")
    again = float(result.recheck_slack)
    gap = abs(stored - again)
    checks.append(
        Check(
            "field `certificate.recheck_slack` matches the gate's re-check",
            gap,
            1e-9,
            bool(gap <= 1e-9 * max(1.0, abs(again))),
            f"stored {stored:.6g}, re-checked {again:.6g}",
        )
    )
    if checked.slacks:
        family, worst = max(checked.slacks, key=lambda item: item[1])
        holds = bool(stored >= worst - SLACK_TOLERANCE)
        checks.append(
            Check(
                "field `certificate.recheck_slack` is no lower than verify's own worst slack",
                stored,
                worst,
                holds,
                f"verify's own worst: {family}, {worst:.6g} (relative; tolerance "
                f"{SLACK_TOLERANCE:g})",
            )
        )
    else:
        checks.append(
            unchecked(
                "field `certificate.recheck_slack` against verify's own slack",
                "nonlinear dynamics: verify has no exact worst case to compare",
            )
        )
    try:
        margin = float(certificate["margin"])
    except (KeyError, TypeError, ValueError):
        margin = float("nan")
    checks.append(
        Check(
            "field `certificate.margin` is the margin rgocp poses",
            margin,
            CERTIFICATE_MARGIN,
            margin == CERTIFICATE_MARGIN,
            "rgocp's declared constant",
        )
    )
    checks.append(
        unchecked(
            "field `certificate.margin`: the solver's rows were tightened by it",
            "how the program was posed is not observable from (u*, R)",
        )
    )
    checks.extend(_notes_checks(document))
    return checks


def _recorded_checks(
    document: Mapping[str, Any], tube: TargetTube, problem: RGOCP, result: RGOCPResult
) -> list[Check]:
    """The recorded fields that follow from the scenario and ``(u*, R)``: the sample times, the
    witnesses and coefficients the gate finds again, the enclosure's certificate; the solver's
    own account (its method, iterations, timings, words) is listed as unchecked."""
    checks = []
    recomputed = {
        "times": (document.get("times"), problem.times),
        "witnesses": (document.get("witnesses"), result.witnesses),
    }
    if result.Lambda is not None:
        recomputed["lambda"] = (document.get("lambda"), result.Lambda)
    for field, (value, expected) in recomputed.items():
        try:
            value = np.asarray(value, dtype=float)
            same = value.shape == np.shape(expected)
            gap = float(np.abs(value - expected).max(initial=0.0)) if same else np.inf
        except (TypeError, ValueError):
            gap = np.inf
        checks.append(
            Check(f"field `{field}` matches the re-derived one", gap, 1e-9, bool(gap <= 1e-9))
        )
    enclosure = document.get("target", {}).get("enclosure")
    same = _plain_equal(enclosure, tube.certificate())
    checks.append(
        Check(
            "field `target.enclosure` matches the rebuilt tube's certificate",
            float(same),
            1.0,
            same,
        )
    )
    rows, fresh = document.get("target", {}).get("rows"), problem.target.certificate()
    same = (rows is None and fresh is None) or (fresh is not None and _plain_equal(rows, fresh))
    checks.append(
        Check("field `target.rows` matches the rebuilt target set's", float(same), 1.0, same)
    )
    checks.append(
        unchecked(
            "fields `solver.method`, `solver.iterations`, `timings_ms`, `reason`",
            "the solver's own account of its run, not observable from the answer",
        )
    )
    return checks


def _plain_equal(stored: Any, fresh: Any) -> bool:
    """Whether a JSON value equals a freshly computed one (numbers to 1e-12 relative)."""
    if isinstance(fresh, Mapping):
        return (
            isinstance(stored, Mapping)
            and set(stored) == {str(k) for k in fresh}
            and all(_plain_equal(stored[str(k)], v) for k, v in fresh.items())
        )
    if isinstance(fresh, (list, tuple, np.ndarray)):
        fresh = np.asarray(fresh)
        if fresh.dtype.kind in "fiub":
            try:
                stored = np.asarray(stored, dtype=float)
            except (TypeError, ValueError):
                return False
            finite = np.where(np.isfinite(fresh), fresh, np.nan)
            return stored.shape == fresh.shape and bool(
                np.allclose(stored, finite, rtol=1e-12, atol=0.0, equal_nan=True)
            )
        return (
            isinstance(stored, list)
            and len(stored) == len(fresh)
            and all(_plain_equal(a, b) for a, b in zip(stored, fresh.tolist(), strict=True))
        )
    if isinstance(fresh, (bool, np.bool_)) or fresh is None or isinstance(fresh, str):
        return stored == fresh
    if isinstance(fresh, (int, float, np.integer, np.floating)):
        if not np.isfinite(fresh):
            return stored is None
        return isinstance(stored, (int, float)) and bool(
            np.isclose(stored, fresh, rtol=1e-12, atol=0.0)
        )
    return stored == fresh


def _notes_checks(document: Mapping[str, Any]) -> list[Check]:
    """``notes`` against the document: each form it solved that the scenario does not name
    has its note, and each note's claims agree with the fields; a note of no known form is
    unchecked."""
    import re

    notes = document.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        return [Check("field `notes` is a list of notes", 0.0, 1.0, False, f"got {notes!r}")]
    chaser = document.get("scenario", {}).get("chaser", {})
    checks, known = [], set()
    for key in ("offsets", "containment"):
        pattern = rf"^chaser\.{key} = '([^']*)' \(the scenario asks '([^']*)'\)"
        said = [m for m in (re.match(pattern, n) for n in notes) if m]
        known.update(m.string for m in said)
        solved = document.get(key)
        asked = chaser.get(key)
        asked = "facets" if asked == "auto" else asked  # the form "auto" poses
        agrees = solved == asked and all(m.group(1) == solved for m in said)
        checks.append(
            Check(
                f"field `{key}` is the scenario's, and its notes agree",
                float(agrees),
                1.0,
                agrees,
                f"solved {solved!r}, scenario {chaser.get(key)!r}, {len(said)} note(s)",
            )
        )
    backend = document.get("solver", {}).get("backend")
    for note in notes:
        if note.startswith("solver.solver = "):
            known.add(note)
            agrees = f"solved with {backend!r}" in note
            checks.append(
                Check(
                    "note on `solver.solver` names the backend that solved",
                    float(agrees),
                    1.0,
                    agrees,
                    note,
                )
            )
    checks.extend(
        unchecked("field `notes`: a note of no known form", note)
        for note in notes
        if note not in known
    )
    return checks


def _document_checks(
    document: Mapping[str, Any], problem: RGOCP, result: RGOCPResult
) -> list[Check]:
    """The stored fields against the values re-derived from the scenario and the controls."""
    checks = []
    target = document.get("target", {})
    stored = {
        "target.points": (target.get("points"), problem.target.vertices),
        "target.vertices": (target.get("vertices"), problem.target_vertices),
        "target.nominal_endpoint": (target.get("nominal_endpoint"), problem.nominal_endpoint),
        "target.pad": (target.get("pad"), problem.target.pad),
    }
    for field, (value, expected) in stored.items():
        try:
            value = np.asarray(value, dtype=float)
            gap = (
                float(np.abs(value - expected).max())
                if value.shape == np.shape(expected)
                else np.inf
            )
        except (TypeError, ValueError):
            gap = np.inf
        checks.append(Check(f"field `{field}` matches the scenario (m)", gap, 1e-9, gap <= 1e-9))
    # The document's own fields (the loaded result recomputes them from the controls).
    _, nominal = simulate(problem.dynamics, problem.x0, result.u_nominal[None], problem.dt, 1)
    stored_x = np.asarray(document["x_nominal"], dtype=float)
    gap = (
        float(np.abs(nominal[0] - stored_x).max()) if stored_x.shape == nominal[0].shape else np.inf
    )
    checks.append(Check("field `x_nominal` matches the controls", gap, 1e-6, gap <= 1e-6))
    cost = problem.cost(result.u_nominal, result.R_delta)
    gap = abs(cost - float(document["cost"])) / max(abs(cost), 1e-12)
    checks.append(Check("field `cost` matches the controls (relative)", gap, 1e-9, gap <= 1e-9))
    R = result.R_delta
    checks.append(Check("field `R_delta` is a radius", R, 0.0, bool(np.isfinite(R) and R >= 0)))
    claimed = bool(document.get("certified"))
    checks.append(
        Check(
            "field `certified` matches the gate's re-check",
            float(claimed),
            float(result.certified),
            result.certified or not claimed,
            result.reason if claimed and not result.certified else "",
        )
    )
    return checks

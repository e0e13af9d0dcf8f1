"""The cases of a campaign: a grid of scenario overrides, a list file, or Monte Carlo draws.

A case is a tuple of overrides ``(key, value)`` of a resolved scenario, with ``key`` a dotted
scenario key (``chaser.u_max``) or one component of a vector key (``target.grasp_point[0]``).
Three sources, combinable:

- ``--grid "target.orientation_radius=0.05:0.35:13,chaser.u_max=0.3,0.5,0.8"``: the Cartesian
  product of the axes, the first axis outermost. ``lo:hi:n`` is ``n`` evenly spaced values from
  ``lo`` to ``hi`` inclusive; ``a,b,c`` a list. A token holding ``=`` starts a new axis.
- a list file (``--cases FILE``): a CSV whose header names the keys, one case a row, or a JSON
  array of objects ``{key: value}`` (values may be vectors there).
- Monte Carlo (``--samples K --seed S``): ``K`` independent draws of the target's uncertain
  parameters (:data:`MONTE_CARLO`), crossed with the grid or the list if there is one.

Everything is checked before any case runs (:func:`validate`): every key against the scenario's
keys, with the closest valid key suggested; every value by resolving and building the scenario
with it alone (on a one-step horizon, so that the check is cheap), which applies the library's
own range checks and names the key and the value that fail.
"""

from __future__ import annotations

import copy
import csv
import difflib
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError

__all__ = [
    "MONTE_CARLO",
    "Axis",
    "Case",
    "apply_overrides",
    "cases",
    "monte_carlo",
    "parameter_columns",
    "parse_grid",
    "read_case_file",
    "scenario_keys",
    "validate",
]

#: The Monte Carlo draws, documented: the orientation radius uniform in this interval (rad); the
#: rate direction uniform on the unit sphere, at the scenario's rate magnitude (``target.omega``);
#: the grasp point uniform on the sphere of the scenario's grasp radius (``target.grasp_point``).
MONTE_CARLO: dict[str, Any] = {
    "target.orientation_radius": (0.05, 0.35),
    "target.omega": "direction",
    "target.grasp_point": "direction",
}

_KEY = re.compile(r"^([A-Za-z_]\w*)\.([A-Za-z_]\w*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class Axis:
    """One swept key and its values, in order."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Case:
    """One case: its index in the campaign and its overrides, in column order."""

    index: int
    overrides: tuple[tuple[str, Any], ...]

    def parameters(self) -> dict[str, Any]:
        """The overrides as flat table columns (a vector value one column per component)."""
        flat: dict[str, Any] = {}
        for key, value in self.overrides:
            if isinstance(value, (list, tuple)):
                for i, item in enumerate(value):
                    flat[f"{key}[{i}]"] = item
            else:
                flat[key] = value
        return flat


def scenario_keys(base: Mapping[str, Any]) -> list[str]:
    """Every dotted key of a resolved scenario that a campaign may override."""
    return [
        f"{table}.{key}"
        for table in ("target", "chaser", "solver")
        for key in base[table]
        if key != "obstacles"  # a list of tables: not a scalar or a vector to sweep
    ]


def _check_key(key: str, base: Mapping[str, Any]) -> None:
    """Raise for a key that is not a scenario key, suggesting the closest valid one."""
    valid = scenario_keys(base)
    match = _KEY.match(key)
    if match is None or f"{match[1]}.{match[2]}" not in valid:
        stem = key.split("[", 1)[0]
        close = difflib.get_close_matches(stem, valid, n=1, cutoff=0.5)
        if not close:  # a bare name: `u_max` for `chaser.u_max`
            by_name = {k.split(".", 1)[1]: k for k in valid}
            name = difflib.get_close_matches(stem.rsplit(".", 1)[-1], list(by_name), n=1)
            close = [by_name[name[0]]] if name else []
        hint = f"; did you mean `{close[0]}`?" if close else ""
        raise InvalidInputError(f"Unknown scenario key `{key}` in the campaign{hint}")
    table, name, index = match[1], match[2], match[3]
    current = base[table][name]
    if index is not None:
        if not isinstance(current, list):
            raise InvalidInputError(
                f"Expected `{table}.{name}` to be a vector for the component `{key}`, got "
                f"the value {current!r}."
            )
        if int(index) >= len(current):
            raise InvalidInputError(
                f"Expected a component index below {len(current)} for `{table}.{name}`, "
                f"got `{key}`."
            )


def _parse_value(text: str, key: str) -> Any:
    text = text.strip()
    if not text:
        raise InvalidInputError(f"Expected a value for `{key}` in the grid, got an empty one.")
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)  # also "inf"
    except ValueError:
        return text


def _parse_range(text: str, key: str) -> tuple[Any, ...]:
    parts = text.split(":")
    if len(parts) != 3:
        raise InvalidInputError(f"Expected a range `lo:hi:n` for `{key}`, got {text!r}.")
    lo, hi = (_parse_value(p, key) for p in parts[:2])
    count = _parse_value(parts[2], key)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (lo, hi)):
        raise InvalidInputError(f"Expected numbers as the ends of the range `{key}={text}`.")
    if not all(math.isfinite(v) for v in (lo, hi)):
        raise InvalidInputError(f"Expected finite ends of the range `{key}={text}`.")
    if not isinstance(count, int) or isinstance(count, bool):
        raise InvalidInputError(
            f"Expected an integer count n in the range `{key}={text}`, got {parts[2]!r}."
        )
    if count < 1 or lo > hi or (count == 1 and lo != hi):
        raise InvalidInputError(
            f"Empty range `{key}={text}`: expected lo <= hi and n >= 1 (n = 1 only for lo = hi)."
        )
    values = np.linspace(float(lo), float(hi), count)
    if all(isinstance(v, int) for v in (lo, hi)) and np.all(values == np.round(values)):
        return tuple(int(v) for v in values)
    return tuple(float(v) for v in values)


def parse_grid(spec: str) -> list[Axis]:
    """Parse ``"key=lo:hi:n,key=a,b,c"`` into axes (keys are checked by :func:`validate`).

    Raises
    ------
    InvalidInputError
        For an empty spec, a value before any key, an empty or malformed range, a range mixed
        with listed values, or a key given twice.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InvalidInputError("Expected `--grid` to name at least one `key=values`, got nothing.")
    axes: list[tuple[str, list[str]]] = []
    for token in spec.split(","):
        if "=" in token:
            key, _, value = token.partition("=")
            axes.append((key.strip(), [value]))
        elif not axes:
            raise InvalidInputError(
                f"Expected the grid to start with `key=`, got {token.strip()!r}."
            )
        else:
            axes[-1][1].append(token)
    parsed: list[Axis] = []
    for key, texts in axes:
        if not key:
            raise InvalidInputError(f"Expected a key before `=` in the grid {spec!r}.")
        if any(":" in t for t in texts):
            if len(texts) != 1:
                raise InvalidInputError(
                    f"Expected either one range `lo:hi:n` or a list of values for `{key}`, "
                    f"got both: {','.join(texts)!r}."
                )
            values = _parse_range(texts[0], key)
        else:
            values = tuple(_parse_value(t, key) for t in texts)
        parsed.append(Axis(key, values))
    keys = [a.key for a in parsed]
    for key in keys:
        if keys.count(key) > 1:
            raise InvalidInputError(f"Expected each grid key once, got `{key}` twice.")
    return parsed


def read_case_file(path: str | Path) -> list[dict[str, Any]]:
    """Read a list of cases: CSV with the keys as header, or a JSON array of objects."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidInputError(
            f"Cannot read the case list {str(path)!r}: {exc.strerror}."
        ) from exc
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"Expected the case list {str(path)!r} to be UTF-8.") from exc
    if path.suffix.lower() == ".json":
        try:
            rows = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"{str(path)!r} is not JSON: {exc}.") from exc
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise InvalidInputError(f"Expected {str(path)!r} to be a JSON array of objects.")
    else:
        reader = csv.DictReader(text.splitlines())
        rows = [{k.strip(): _parse_value(v, k.strip()) for k, v in row.items()} for row in reader]
        if reader.fieldnames is None:
            raise InvalidInputError(f"Expected a header row of keys in {str(path)!r}.")
    if not rows:
        raise InvalidInputError(f"Expected at least one case in {str(path)!r}, got none.")
    keys = list(rows[0])
    for k, row in enumerate(rows):
        if list(row) != keys:
            raise InvalidInputError(
                f"Expected every case of {str(path)!r} to set the keys {keys}, got {list(row)} "
                f"in case {k}."
            )
    return rows


def monte_carlo(
    base: Mapping[str, Any], samples: int, seed: int
) -> list[tuple[tuple[str, Any], ...]]:
    """``samples`` draws of :data:`MONTE_CARLO`, the same for the same seed.

    The draws are made all at once, before any case runs, so they do not depend on the order in
    which the executor runs the cases.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise InvalidInputError(f"Expected `--samples` to be a positive integer, got {samples!r}.")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InvalidInputError(f"Expected `--seed` to be a non-negative integer, got {seed!r}.")
    rng = np.random.default_rng(seed)
    columns: list[list[tuple[str, Any]]] = []
    for key, law in MONTE_CARLO.items():
        table, name = key.split(".")
        if law == "direction":
            scale = float(np.linalg.norm(base[table][name]))
            v = rng.normal(size=(samples, 3))
            v *= scale / np.linalg.norm(v, axis=1, keepdims=True)
            columns.append([(key, [float(c) for c in row]) for row in v])
        else:
            lo, hi = law
            columns.append([(key, float(x)) for x in rng.uniform(lo, hi, samples)])
    return [tuple(draw) for draw in zip(*columns, strict=True)]


def cases(
    base: Mapping[str, Any],
    axes: Sequence[Axis] = (),
    listed: Sequence[Mapping[str, Any]] | None = None,
    samples: int | None = None,
    seed: int = 0,
) -> list[Case]:
    """Every case of a campaign, in a fixed order (grid or list outer, Monte Carlo inner)."""
    if axes and listed:
        raise InvalidInputError("Expected either `--grid` or `--cases`, got both.")
    if listed:
        outer = [tuple(row.items()) for row in listed]
    elif axes:
        outer = [
            tuple(zip([a.key for a in axes], combo, strict=True))
            for combo in itertools.product(*(a.values for a in axes))
        ]
    else:
        outer = [()]
    inner: list[tuple[tuple[str, Any], ...]] = [()]
    if samples is not None:
        inner = monte_carlo(base, samples, seed)
        swept = {k.split("[", 1)[0] for k, _ in outer[0]}
        both = sorted(swept & set(MONTE_CARLO))
        if both:
            raise InvalidInputError(
                f"Expected `{both[0]}` to be either swept or drawn by Monte Carlo, got both."
            )
    if outer == [()] and inner == [()]:
        raise InvalidInputError("Expected `--grid`, `--cases` or `--samples`: no case to run.")
    return [Case(index, o + i) for index, (o, i) in enumerate(itertools.product(outer, inner))]


def apply_overrides(base: Mapping[str, Any], overrides: Iterable[tuple[str, Any]]) -> dict:
    """The scenario with the overrides applied, resolved (every key and choice checked)."""
    from ..scenario import resolve

    scenario = copy.deepcopy(dict(base))
    for key, value in overrides:
        _check_key(key, scenario)
        match = _KEY.match(key)
        assert match is not None  # checked above
        table, name, index = match[1], match[2], match[3]
        current = scenario[table][name]
        if index is not None:
            current[int(index)] = value
        else:
            if isinstance(current, bool) != isinstance(value, bool):
                kind = "a boolean" if isinstance(current, bool) else "a value other than a boolean"
                raise InvalidInputError(f"Expected `{key}` to be {kind}, got {value!r}.")
            if isinstance(current, float) and isinstance(value, int):
                value = float(value)  # u_max=1 means 1.0: one column type
            if isinstance(current, int) and not isinstance(current, bool):
                if isinstance(value, float) and value == int(value):
                    value = int(value)
                if not isinstance(value, int):
                    raise InvalidInputError(f"Expected `{key}` to be an integer, got {value!r}.")
            scenario[table][name] = value
    return resolve(scenario)


def validate(base: Mapping[str, Any], campaign: Sequence[Case], sampled: bool = False) -> None:
    """Check every key and every distinct value of a campaign before any case runs.

    Each distinct ``(key, value)`` is applied alone to the base scenario, which is resolved and
    built on a one-step horizon (unless the key is the horizon itself): the library's own checks
    then reject a value out of range, naming it. A value valid alone but not in some
    combination is left to its case, which then ends as a row with status ``invalid_input``.
    With ``sampled`` the Monte Carlo keys are checked through their laws instead: both ends of
    the radius interval, and one drawn direction of each vector (every draw has its magnitude).
    """
    if sampled:
        lo, hi = MONTE_CARLO["target.orientation_radius"]
        checks: list[tuple[str, Any]] = [
            ("target.orientation_radius", lo),
            ("target.orientation_radius", hi),
        ]
        checks += [
            (k, v) for k, v in campaign[0].overrides if k in MONTE_CARLO and k not in dict(checks)
        ]
        for key, value in checks:
            _check_value(base, key, value)
    seen: dict[str, set[str]] = {}
    for case in campaign:
        for key, value in case.overrides:
            if sampled and key in MONTE_CARLO:
                continue
            marker = json.dumps(value)
            if marker not in seen.setdefault(key, set()):
                seen[key].add(marker)
                _check_value(base, key, value)


def _check_value(base: Mapping[str, Any], key: str, value: Any) -> None:
    from ..scenario import build

    _check_key(key, base)
    try:
        scenario = apply_overrides(base, [(key, value)])
        if key != "chaser.N":
            scenario["chaser"]["N"] = 1
        build(scenario)
    except InvalidInputError as exc:
        raise InvalidInputError(f"Campaign value `{key}={value}`: {exc}") from exc


def parameter_columns(campaign: Sequence[Case]) -> list[str]:
    """The parameter columns of the table, in the order of the first case."""
    return list(campaign[0].parameters()) if campaign else []

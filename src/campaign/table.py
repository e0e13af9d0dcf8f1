"""The campaign table: rows streamed to disk as they come, resumable, written sorted at the end.

Layout of a campaign folder:

- ``campaign.json``: what the campaign is (scenario, cases, options, columns and their types).
  A rerun into the same folder resumes only if it describes the same campaign; otherwise it is an
  error, so that rows of two campaigns never mix.
- rows in progress, streamed: with pyarrow, ``rows/part-NNNNNN.parquet``, one file per batch
  (a batch is closed after :data:`BATCH_ROWS` rows or :data:`BATCH_SECONDS` seconds), each
  written to a temporary name and renamed, so a killed run leaves only whole files; without
  pyarrow (or with ``fmt="csv"``), ``rows.csv``, one line per row, flushed at once, a torn last
  line dropped on resume.
- ``table.parquet`` or ``table.csv``: every row sorted by case, written (atomically) when the
  campaign ends; the streamed rows are then removed.

A case is finished when its row is in the folder; a rerun skips it. Values round-trip exactly
(floats written with ``repr`` in CSV), so the final table does not depend on the order in which
the rows came, nor on how many runs wrote them. Only the timing columns (``*_ms``) are
measurements that differ between runs.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError

__all__ = [
    "BATCH_ROWS",
    "BATCH_SECONDS",
    "FORMATS",
    "TableWriter",
    "column_types",
    "default_format",
    "read_table",
]

#: Table formats; "auto" is Parquet when pyarrow imports, CSV otherwise.
FORMATS = ("auto", "parquet", "csv")
#: A streamed Parquet batch is closed after this many rows ...
BATCH_ROWS = 32
#: ... or this many seconds, whichever comes first: a kill loses at most that much work.
BATCH_SECONDS = 2.0

_TYPES = ("int", "float", "bool", "str")


def default_format(fmt: str = "auto") -> str:
    """Resolve ``"auto"`` to ``"parquet"`` or ``"csv"``; check that Parquet is available."""
    if fmt not in FORMATS:
        raise InvalidInputError(f"Expected `--format` to be one of {FORMATS}, got {fmt!r}.")
    if fmt == "csv":
        return fmt
    try:
        import pyarrow  # noqa: F401
    except ImportError as exc:
        if fmt == "parquet":
            from ..errors import SolverNotAvailableError

            raise SolverNotAvailableError(
                "Parquet tables need pyarrow: pip install rgocp[table] (or use --format csv)."
            ) from exc
        return "csv"
    return "parquet"


def column_types(rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> dict[str, str]:
    """The narrowest of int, float, bool, str holding every value of each column."""
    kinds: dict[str, set[str]] = {c: set() for c in columns}
    for row in rows:
        for c in columns:
            value = row.get(c)
            if value is None:
                continue
            if isinstance(value, bool):
                kinds[c].add("bool")
            elif isinstance(value, int):
                kinds[c].add("int")
            elif isinstance(value, float):
                kinds[c].add("float")
            else:
                kinds[c].add("str")
    types = {}
    for c, found in kinds.items():
        if found <= {"bool"} and found:
            types[c] = "bool"
        elif found <= {"int"} and found:
            types[c] = "int"
        elif found <= {"int", "float"} and found:
            types[c] = "float"
        else:
            types[c] = "str"
    return types


class TableWriter:
    """Stream the rows of one campaign into ``directory`` (see the module docstring).

    Parameters
    ----------
    directory : path
    description : dict
        What the campaign is (JSON-ready); compared with an existing ``campaign.json``.
    types : dict
        Column name -> "int" | "float" | "bool" | "str", in column order; must include "case".
    fmt : {"parquet", "csv"}
    """

    def __init__(
        self,
        directory: str | Path,
        description: Mapping[str, Any],
        types: Mapping[str, str],
        fmt: str,
    ) -> None:
        if fmt not in ("parquet", "csv"):
            raise InvalidInputError(f"Expected a table format parquet or csv, got {fmt!r}.")
        if "case" not in types or any(t not in _TYPES for t in types.values()):
            raise InvalidInputError(f"Expected column types of {_TYPES} with `case`, got {types}.")
        self.directory = Path(directory)
        self.types = dict(types)
        self.fmt = fmt
        self._buffer: list[dict[str, Any]] = []
        self._opened = time.monotonic()
        document = {"format": "rgocp.campaign/1", "table": fmt, "columns": list(self.types.items())}
        document.update(description)
        meta = self.directory / "campaign.json"
        text = json.dumps(document, indent=1, sort_keys=True) + "\n"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            if meta.exists():
                if meta.read_text(encoding="utf-8") != text:
                    raise InvalidInputError(
                        f"{str(self.directory)!r} holds another campaign (its campaign.json "
                        "differs): resume only with the same scenario, cases and options, or "
                        "choose another --out."
                    )
            else:
                _atomic_write(meta, text.encode())
        except OSError as exc:
            raise InvalidInputError(
                f"Cannot write the campaign folder {str(self.directory)!r}: {exc.strerror}."
            ) from exc
        self._parts = self.directory / "rows"
        self._stream = self.directory / "rows.csv"
        if fmt == "csv":
            self._repair_stream()
        self._next_part = 1 + max(
            (int(p.stem.split("-")[1]) for p in self._part_files()), default=0
        )

    # -- reading ------------------------------------------------------------------------------

    def rows(self) -> list[dict[str, Any]]:
        """Every row on disk (final table and streamed rows), one per case, sorted by case."""
        found: dict[int, dict[str, Any]] = {}
        final = self.directory / f"table.{self.fmt}"
        sources: list[list[dict[str, Any]]] = []
        if final.exists():
            sources.append(_read(final, self.types))
        if self.fmt == "parquet":
            sources += [_read(p, self.types) for p in self._part_files()]
        elif self._stream.exists():
            sources.append(_read(self._stream, self.types))
        for rows in sources:
            for row in rows:
                found.setdefault(row["case"], row)
        return [found[k] for k in sorted(found)]

    def finished(self) -> set[int]:
        """The cases whose rows are on disk."""
        return {row["case"] for row in self.rows()}

    # -- writing ------------------------------------------------------------------------------

    def append(self, row: Mapping[str, Any]) -> None:
        """Add one row (its keys are the columns); written at once (CSV) or by batch (Parquet)."""
        missing = set(self.types) - set(row)
        if missing:
            raise InvalidInputError(f"Expected a row with every column, missing {sorted(missing)}.")
        clean = {c: row[c] for c in self.types}
        if self.fmt == "csv":
            new = not self._stream.exists()
            with self._stream.open("a", encoding="utf-8", newline="") as handle:
                writer = csv.writer(handle)
                if new:
                    writer.writerow(self.types)
                writer.writerow([_csv_cell(clean[c]) for c in self.types])
            return
        self._buffer.append(clean)
        age = time.monotonic() - self._opened
        if len(self._buffer) >= BATCH_ROWS or age >= BATCH_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one Parquet part (nothing to do for CSV)."""
        if self.fmt != "parquet" or not self._buffer:
            self._opened = time.monotonic()
            return
        self._parts.mkdir(exist_ok=True)
        path = self._parts / f"part-{self._next_part:06d}.parquet"
        _write_parquet(path, self._buffer, self.types)
        self._next_part += 1
        self._buffer = []
        self._opened = time.monotonic()

    def close(self) -> Path:
        """Flush, write the sorted final table, remove the streamed rows; return the table path."""
        self.flush()
        rows = self.rows()
        final = self.directory / f"table.{self.fmt}"
        if self.fmt == "parquet":
            _write_parquet(final, rows, self.types)
            for part in self._part_files():
                part.unlink()
            if self._parts.exists() and not any(self._parts.iterdir()):
                self._parts.rmdir()
        else:
            buffer = io.StringIO()
            writer = csv.writer(buffer)
            writer.writerow(self.types)
            for row in rows:
                writer.writerow([_csv_cell(row[c]) for c in self.types])
            _atomic_write(final, buffer.getvalue().encode())
            if self._stream.exists():
                self._stream.unlink()
        return final

    # -- helpers ------------------------------------------------------------------------------

    def _part_files(self) -> list[Path]:
        return sorted(self._parts.glob("part-*.parquet")) if self._parts.exists() else []

    def _repair_stream(self) -> None:
        """Drop a torn last line (a run killed while writing a row)."""
        if not self._stream.exists():
            return
        data = self._stream.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data[: data.rfind(b"\n") + 1]
            with self._stream.open("wb") as handle:
                handle.write(keep)


def read_table(directory: str | Path) -> list[dict[str, Any]]:
    """Read the rows of a campaign folder (finished or not), sorted by case."""
    directory = Path(directory)
    try:
        meta = json.loads((directory / "campaign.json").read_text(encoding="utf-8"))
        types, fmt = dict(meta["columns"]), meta["table"]  # pairs: the column order
    except (OSError, ValueError, KeyError) as exc:
        raise InvalidInputError(
            f"Expected a campaign folder with campaign.json, got {str(directory)!r}."
        ) from exc
    found: dict[int, dict[str, Any]] = {}
    paths = [directory / f"table.{fmt}", directory / "rows.csv"]
    paths += sorted((directory / "rows").glob("part-*.parquet"))
    for path in paths:
        if path.exists():
            for row in _read(path, types):
                found.setdefault(row["case"], row)
    return [found[k] for k in sorted(found)]


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly, nan and inf included
    return str(value)


def _from_cell(text: str, kind: str) -> Any:
    if text == "" and kind != "str":
        return None
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    if kind == "bool":
        return text == "true"
    return text


def _read(path: Path, types: Mapping[str, str]) -> list[dict[str, Any]]:
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        rows = pq.read_table(path).to_pylist()
        for row in rows:  # Parquet keeps NaN; None stands for a missing value
            for c, kind in types.items():
                if kind == "float" and row[c] is not None:
                    row[c] = float(row[c])
        return rows
    text = path.read_bytes().decode("utf-8")  # the CSV's own line ends, untranslated
    text = text[: text.rfind("\n") + 1]  # a torn last line is not a row
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if header is None:
        return []
    if header != list(types):
        raise InvalidInputError(
            f"Expected the columns {list(types)} in {str(path)!r}, got {header}."
        )
    return [
        {c: _from_cell(cell, types[c]) for c, cell in zip(header, line, strict=True)}
        for line in reader
        if len(line) == len(header)
    ]


def _write_parquet(path: Path, rows: Sequence[Mapping[str, Any]], types: Mapping[str, str]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    kinds = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    schema = pa.schema([(c, kinds[k]) for c, k in types.items()])
    columns = {}
    for c, kind in types.items():
        values = [row[c] for row in rows]
        if kind == "float":
            values = [None if v is None else float(v) for v in values]
        elif kind == "str":
            values = [None if v is None else str(v) for v in values]
        columns[c] = values
    table = pa.table(columns, schema=schema)
    temporary = path.with_name(path.name + ".tmp")
    pq.write_table(table, temporary)
    os.replace(temporary, path)


def _atomic_write(path: Path, data: bytes) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_bytes(data)
    os.replace(temporary, path)

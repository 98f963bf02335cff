"""Tables in files: the CSV and JSON that `boxfish run`, `sweep`, `sysid` and `estimate` read and write.

A table is columns (name -> sequence) or rows (list of dicts). CSV numbers are written with repr(), so
a float read back is the float written; JSON has no NaN/inf, so those become null.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

Cell = float | str  # a table's value: a number (ints and flags too) or text
Columns = Mapping[str, Sequence[Cell] | np.ndarray]
Table = Columns | list[dict[str, Cell]]


def jsonable(value: object) -> object:
    """A value strict JSON can hold: non-finite floats -> None, numpy scalars and arrays -> Python."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        if all(type(v) is float for v in value):  # a column of numbers: the common case, done in one pass
            return [v if math.isfinite(v) else None for v in value]
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def finite_number(text: str, what: str) -> float:
    """`text` as a finite float; ValueError "<what>: ..." saying what is wrong with it."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what} is {text.strip()}: NaN or infinite values are not allowed")
    return value


def _cell(v: Cell | np.generic) -> float | str:
    """Numbers as floats, flags as 0/1, text as text."""
    return v if isinstance(v, str) else float(v)


def to_columns(table: Table) -> dict[str, list[float | str]]:
    """Normalise a table (columns or rows) to ordered column lists."""
    if isinstance(table, list):
        names = list(table[0].keys()) if table else []
        return {n: [_cell(r[n]) for r in table] for n in names}
    return {n: list(col) if isinstance(col, list) and all(type(v) is float for v in col) else [_cell(v) for v in col]
            for n, col in table.items()}


def write_table(table: Table, out: str | Path | None, meta: Mapping[str, object] | None = None,
                units: Mapping[str, str] | None = None) -> None:
    """CSV (default; stdout when out is None or '-') or JSON when out ends in .json (meta and units beside
    the columns)."""
    cols = to_columns(table)
    names = list(cols)
    if out and str(out) != "-" and Path(out).suffix.lower() == ".json":
        doc = {**(meta or {}), "units": {n: (units or {}).get(n, "") for n in names}, "columns": cols}
        Path(out).write_text(json.dumps(jsonable(doc), indent=1) + "\n")
        return
    n = len(cols[names[0]]) if names else 0
    fh = sys.stdout if not out or str(out) == "-" else open(out, "w", newline="")  # noqa: SIM115
    try:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows(zip(*(cols[name][:n] for name in names), strict=True))  # a float's str() is its repr()
    finally:
        if fh is not sys.stdout:
            fh.close()


def read_columns(path: str | Path) -> dict[str, Any]:  # JSON: whatever the file holds, untyped
    """Columns of a CSV with a header (numbers as floats) or a JSON object / list of records.

    Cells that are not numbers stay text (a `mode` column); `numeric` checks the columns a caller needs.
    ValueError with the file, line and column for anything unreadable: a row with a missing value or too
    few values, no data rows, JSON that is neither an object nor a list of records.
    """
    path = Path(path)
    text = path.read_text(errors="replace")
    if path.suffix.lower() == ".json" or text.lstrip()[:1] in "[{":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e.msg} at line {e.lineno})") from None
        if isinstance(data, list) and data and all(isinstance(r, dict) for r in data):
            return {key: [row.get(key) for row in data] for key in data[0]}
        if isinstance(data, dict):
            return dict(data)
        raise ValueError(f"{path}: JSON must be an object of columns or a list of records")
    reader = csv.reader(text.splitlines())
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError(f"{path}: empty file") from None
    if not header or not any(header):
        raise ValueError(f"{path}: no header row")
    cols: dict[str, list[float | str]] = {h: [] for h in header}
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}:{lineno}: {len(row)} values, the header has {len(header)}")
        for name, cell in zip(header, row, strict=True):
            cell = cell.strip()
            if not cell:
                raise ValueError(f"{path}:{lineno}: column {name!r} has no value")
            try:
                cols[name].append(float(cell))
            except ValueError:
                cols[name].append(cell)
    if not cols[header[0]]:
        raise ValueError(f"{path}: no data rows")
    return cols


def numeric(cols: Mapping[str, object], name: str, source: str | Path = "") -> np.ndarray:
    """Column `name` as a float array; ValueError naming the column and the first bad value."""
    if name not in cols:
        raise ValueError(f"{source}: no {name!r} column (have {', '.join(cols)})")
    values = cols[name]
    try:
        out = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        items = values if isinstance(values, Iterable) else [values]
        bad = next(v for v in items if not isinstance(v, int | float))
        raise ValueError(f"{source}: column {name!r}: {bad!r} is not a number") from None
    if out.ndim != 1:
        raise ValueError(f"{source}: column {name!r} is not a list of numbers")
    return out

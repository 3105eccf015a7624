"""Validated CSV reading: every reader in spinal goes through :func:`read_table`.

A table file is UTF-8 CSV with one header line. Lines starting with ``#`` are
comments (documentation of the columns and their sources) and are skipped, but
line numbers in error messages count them, so they point at the real line.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spinal.errors import InputError


@dataclass(frozen=True)
class Column:
    """Schema of one column.

    kind : 'str', 'float', 'int' or 'bool'
    minimum : smallest allowed value (numbers), or None
    strict : the minimum itself is not allowed (value > minimum)
    maximum : largest plausible value (numbers), or None; a value beyond it is an error naming the bound
    magnitude : largest plausible absolute value (numbers), or None
    optional : the column may be absent from the header
    empty_ok : a cell may be empty (read as '' for str, NaN for float)
    choices : allowed values for a 'str' column
    """

    name: str
    kind: str = "float"
    minimum: float | None = None
    strict: bool = False
    optional: bool = False
    empty_ok: bool = False
    choices: tuple[str, ...] | None = None
    maximum: float | None = None
    magnitude: float | None = None


MAX_PATH_CHARS = 4096     # PATH_MAX on Linux; a longer path is refused before the system sees it


def check_path(path: str | Path, key: str | None = None) -> Path:
    """``path`` as a Path; InputError naming it (shortened) for a NUL byte or more than MAX_PATH_CHARS characters."""
    text = str(path)
    if "\0" in text:
        raise InputError(text.replace("\0", "\\0")[:200], "path holds a NUL byte", key=key,
                         expected="a file name without NUL characters")
    if len(text) > MAX_PATH_CHARS:
        raise InputError(text[:80] + "...", "path too long", key=key,
                         expected=f"at most {MAX_PATH_CHARS} characters", found=f"{len(text)} characters")
    return Path(path)


def not_utf8(path: Path, exc: UnicodeDecodeError) -> InputError:
    """The one-line error for a file that is not UTF-8, at the line of the first bad byte."""
    line = exc.object[:exc.start].count(b"\n") + 1
    return InputError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})", line=line,
                      expected="a UTF-8 text file")


def physical_lines(text: str) -> list[str]:
    """Lines split at line ends only (LF, CRLF or CR), not at form feeds or other separators str.splitlines knows."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


_BOOL = {"true": True, "false": False, "1": True, "0": False, "yes": True, "no": False}


def existing_file(path: str | Path, expected: str, what: str = "") -> Path:
    """``path`` when it is a file; a folder there (or nothing) is a one-line InputError naming it.

    expected : what the file should be, e.g. "a CSV file"; what : a note for a missing file.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, f"is a folder; expected {expected}")
    if not path.is_file():
        raise InputError(path, "file not found" + (f" ({what})" if what else ""))
    return path


def read_rows(path: Path) -> tuple[list[str], int, list[tuple[int, list[str]]]]:
    """Header, its line number, and data rows of a CSV file with their physical line numbers."""
    path = existing_file(check_path(path), "a CSV file")
    try:
        text = path.read_text(encoding="utf-8-sig")   # a spreadsheet's byte-order mark is not a column name
    except UnicodeDecodeError as exc:
        raise not_utf8(path, exc) from None
    rows = []
    header: list[str] | None = None
    header_line = 0
    for line_no, line in enumerate(physical_lines(text), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            cells = next(csv.reader([line]))
        except csv.Error as exc:          # a cell beyond the csv module's field limit (131072 characters)
            raise InputError(path, f"not a CSV line ({exc})", line=line_no,
                             expected="cells of a table (a number or a name each)",
                             found=f"a line of {len(line)} characters") from None
        cells = [c.strip() for c in cells]
        if header is None:
            header, header_line = cells, line_no
        else:
            rows.append((line_no, cells))
    if header is None:
        raise InputError(path, "no header line", line=max(1, len(text.splitlines())), expected="a CSV header")
    return header, header_line, rows


def _convert(path: Path, row: int, line: int, col: Column, cell: str):
    where = dict(row=row, line=line, column=col.name)
    if cell == "":
        if col.empty_ok:
            return "" if col.kind == "str" else math.nan
        raise InputError(path, "empty cell", expected=f"a {col.kind} value", found="", **where)
    if col.kind == "str":
        if any(ord(ch) < 32 or ch == "\x7f" for ch in cell):    # a tab in an id breaks the .sto and CSV outputs
            raise InputError(path, "control character in a text cell", expected="printable text (no tab or "
                             "line break)", found=cell, **where)
        if col.choices is not None and cell not in col.choices:
            raise InputError(path, "unknown value", expected="one of " + ", ".join(col.choices), found=cell, **where)
        return cell
    if col.kind == "bool":
        if cell.lower() not in _BOOL:
            raise InputError(path, "not a boolean", expected="true or false", found=cell, **where)
        return _BOOL[cell.lower()]
    try:
        if "_" in cell:                              # Python accepts 1_000; a table should not ("0_5")
            raise ValueError(cell)
        value = int(cell) if col.kind == "int" else float(cell)
    except ValueError:
        raise InputError(path, "not a number", expected=f"a {col.kind}", found=cell, **where) from None
    if not math.isfinite(value):
        raise InputError(path, "not finite", expected="a finite number", found=cell, **where)
    if col.minimum is not None and (value < col.minimum or (col.strict and value == col.minimum)):
        bound = f"> {col.minimum:g}" if col.strict else f">= {col.minimum:g}"
        raise InputError(path, "out of range", expected=f"a value {bound}", found=cell, **where)
    if col.maximum is not None and value > col.maximum:
        raise InputError(path, "beyond the physical bound", expected=f"a value <= {col.maximum:g} (plausibility bound "
                         f"of {col.name}, docs/reliability.md)", found=cell, **where)
    if col.magnitude is not None and abs(value) > col.magnitude:
        raise InputError(path, "beyond the physical bound", expected=f"|value| <= {col.magnitude:g} (plausibility "
                         f"bound of {col.name}, docs/reliability.md)", found=cell, **where)
    return value


def check_header(path: Path, header: Sequence[str], columns: Sequence[Column], allow_extra: bool = False,
                 line: int | None = None) -> None:
    """Raise InputError for a missing, unknown or repeated column (``line``: the header's line number)."""
    known = {c.name for c in columns}
    seen = set()
    for name in header:
        if name in seen:
            raise InputError(path, "column given twice", line=line, column=name)
        seen.add(name)
        if name not in known and not allow_extra:
            raise InputError(path, "unknown column", line=line, column=name,
                             expected="one of " + ", ".join(c.name for c in columns), found=name)
    for c in columns:
        if not c.optional and c.name not in seen:
            raise InputError(path, "missing column", line=line, column=c.name,
                             expected="header with " + ", ".join(x.name for x in columns if not x.optional))


def read_table(path: str | Path, columns: Sequence[Column], *, key: Sequence[str] = (),
               allow_extra: bool = False, min_rows: int = 1) -> pd.DataFrame:
    """Read and validate a CSV table.

    Parameters
    ----------
    path : file to read
    columns : the schema; absent optional columns are not added
    key : columns whose combined values must be unique
    allow_extra : keep unknown columns (as strings) instead of failing
    min_rows : fewest data rows accepted

    Returns
    -------
    DataFrame with one row per data row, typed per the schema, and an extra
    attribute ``df.attrs['lines']`` (list of physical line numbers) so later
    checks can still name the line of a row.
    """
    path = Path(path)
    header, header_line, rows = read_rows(path)
    check_header(path, header, columns, allow_extra, header_line)
    records = _typed_records(path, header, rows, {c.name: c for c in columns})
    if len(records) < min_rows:
        raise InputError(path, "too few data rows", expected=f"at least {min_rows}", found=len(records))
    frame = pd.DataFrame.from_records(records, columns=list(header))
    frame.attrs["path"] = str(path)
    frame.attrs["lines"] = [line for line, _ in rows]
    if key:
        _check_unique(frame, list(key))
    return frame


def _typed_records(path: Path, header: list[str], rows, spec: dict[str, Column]) -> list[dict]:
    """Every data row converted per its column's schema (unknown columns kept as text)."""
    records = []
    for row_no, (line, cells) in enumerate(rows, start=1):
        if len(cells) != len(header):
            raise InputError(path, "wrong number of cells", row=row_no, line=line,
                             expected=f"{len(header)} cells", found=len(cells))
        records.append({name: _convert(path, row_no, line, spec[name], cell) if name in spec else cell
                        for name, cell in zip(header, cells)})
    return records


def _check_unique(frame: pd.DataFrame, key: list[str]) -> None:
    """The first repeated combination of the key columns, as a one-line InputError."""
    dup = frame.duplicated(subset=key, keep="first")
    if dup.any():
        i = int(dup.to_numpy().nonzero()[0][0])
        value = ", ".join(str(frame.iloc[i][k]) for k in key)
        raise row_error(frame, i, ",".join(key), "duplicate id", expected="unique values", found=value)


def row_error(frame: pd.DataFrame, index: int, column: str, message: str, *, expected: str | None = None,
              found: object = None) -> InputError:
    """An InputError for positional row ``index`` of a frame read by :func:`read_table`."""
    lines = frame.attrs.get("lines")
    return InputError(frame.attrs.get("path"), message, row=index + 1,
                      line=None if lines is None else lines[index], column=column,
                      expected=expected, found=found)


def unit_quaternions(frame: pd.DataFrame, columns: Sequence[str] = ("qw", "qx", "qy", "qz"),
                     tolerance: float = 1e-6) -> pd.DataFrame:
    """``frame`` (read by :func:`read_table`) when its quaternion columns have unit length within
    ``tolerance``; else an InputError naming the first row that has not."""
    norm = np.linalg.norm(frame[list(columns)].to_numpy(float), axis=1)          # NaN stays NaN: flagged
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= tolerance))
    if bad.size:
        raise row_error(frame, int(bad[0]), columns[0], "quaternion not of unit length",
                        expected=f"|q| = 1 within {tolerance:g}", found=round(float(norm[bad[0]]), 9))
    return frame


def read_toml(path: str | Path, what: str = "") -> dict:
    """Parse a TOML file; a missing file or a syntax error is one InputError line naming the file."""
    path = existing_file(check_path(path), "a TOML file", what)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise not_utf8(path, exc) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None

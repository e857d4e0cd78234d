"""CSV trial files (``.csv``): reading, with the dialects of spreadsheets, and writing.

Layout: a header line naming the columns, then one row per observation. Required columns ``trial,t,x,y,z``
(case-insensitive, any order); further columns are numeric *extras* (e.g. racket position ``rx,ry,rz``,
velocity ``rvx,rvy,rvz``, normal ``rnx,rny,rnz``, joint angles ``q1..q7``); an empty cell or ``nan`` in an
extra column means "missing". A further column holding text (a note, a label) is ignored with a warning. Rows
of one trial are contiguous and in time order. Blank lines and lines starting with ``#`` are skipped. ``row``
in errors is the 1-based line number. The delimiter is the one of ``,``, ``;`` and tab that splits the header
into the required columns (a spreadsheet's "CSV" in many locales is ``;``-separated with decimal commas, which
are then read too). The text is UTF-8, with or without the byte-order mark of Excel's "CSV UTF-8", or UTF-16
with its byte-order mark.
"""

from __future__ import annotations

import codecs
import csv
import math
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.formats.common import column_names, flat_defaults, flatten
from ttjax.data.layout import Layout
from ttjax.data.trials import RawTrial, Trial

__all__ = ["read", "write"]


def read(path: Path, layout: Layout | None = None) -> list[RawTrial]:
    """The trials of a CSV file; ``layout`` renames the columns (``trial``, ``t``, ``x, y, z``)."""
    names, optional = column_names(path, layout)
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
        utf16 = head.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE))  # Excel's "Unicode text"
        if b"\0" in head and not utf16:
            raise DataError(path, _BINARY)
        with open(path, newline="", encoding="utf-16" if utf16 else "utf-8-sig") as f:
            delimiter = _csv_delimiter(f, list(names.values()))
            f.seek(0)
            header, header_line, lines, cells = None, 0, [], []
            reader = csv.reader(f, delimiter=delimiter)
            for fields in reader:
                if not any(c.strip() for c in fields) or fields[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header = _csv_header(path, fields, reader.line_num, names, optional)
                    header_line = reader.line_num
                    continue
                if len(fields) != len(header):
                    raise DataError(
                        path,
                        f"expected {len(header)} fields ({','.join(header)}), got {len(fields)}",
                        row=reader.line_num,
                        trial=fields[0].strip() or None,
                    )
                lines.append(reader.line_num)
                cells.append(fields)
    except OSError as e:
        raise DataError(path, f"cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise _not_utf8(path, path.read_bytes()) from None
    if header is None:
        raise DataError(path, "empty file (expected a header line trial,t,x,y,z and data rows)")
    if not cells:
        raise DataError(path, "no data rows after the header", row=header_line)
    rows = np.asarray(lines)
    columns = {name: [c[j].strip() for c in cells] for j, name in enumerate(header)}
    ids = np.asarray(columns.pop("trial")) if "trial" in columns else None
    for k in np.flatnonzero(ids == "") if ids is not None else ():
        raise DataError(path, "missing trial id", row=int(rows[k]), field=names["trial"])
    decimal_comma = delimiter != ","  # then a comma in a number can only be a decimal comma
    values = {}
    for name, col in columns.items():
        required = name in names
        numbers = [c.replace(",", ".") for c in col] if decimal_comma else col
        text = None if required else next((k for k, c in enumerate(numbers) if c and not _is_number(c)), None)
        if text is None:
            trial_ids = ids if ids is not None else np.full(len(rows), path.stem)
            values[name] = _parse_floats(path, numbers, col, trial_ids, rows, names.get(name, name), required)
        else:
            warnings.warn(
                f"{path}: column {name!r} is not numeric (row {rows[text]}: {col[text]!r}); ignored", stacklevel=3
            )
    return flat_defaults(path, ids, rows, values, names)


_BINARY = "a binary file, not CSV text (a spreadsheet workbook? save it as CSV UTF-8)"


def _not_utf8(path: Path, data: bytes) -> DataError:
    """The error for a file ``data`` that is not UTF-8 text, naming the line of the first bad byte."""
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        return DataError(path, f"not UTF-8 text (byte 0x{data[e.start]:02x}); save it as CSV UTF-8", row=line)
    return DataError(path, "not UTF-8 text; save it as CSV UTF-8")


def _csv_delimiter(lines: Iterable[str], required: list[str]) -> str:
    """The delimiter of the header (the first line with content that is not a ``#`` comment): the one of
    ``,``, ``;`` and tab that splits it into the most ``required`` columns, then the most columns."""
    header = next((line for line in lines if line.strip() and not line.lstrip().startswith("#")), "")

    def score(delimiter: str) -> tuple[int, int]:
        names = [c.strip().lower() for c in next(csv.reader([header], delimiter=delimiter), [])]
        return sum(c in names for c in required), len(names)

    return max(",;\t", key=score)


def _csv_header(path: Path, fields: list[str], line: int, names: dict[str, str], optional: set[str]) -> list[str]:
    """The column names of the header line ``fields``, the file's names of ``names`` (column → file name)
    replaced by the columns they stand for."""
    header = [c.strip().lower() for c in fields]
    required = [v for k, v in names.items() if k not in optional]
    missing = [c for c in required if c not in header]
    if missing:
        if all(_is_number(c) for c in header):
            raise DataError(
                path,
                f"no header line: the first line must name the columns, e.g. {','.join(required)}",
                row=line,
            )
        raise DataError(
            path,
            f"missing column {missing[0]!r} (header is {','.join(header)}; required {','.join(required)})",
            row=line,
            field=missing[0],
        )
    rename = {v: k for k, v in names.items()}
    header = [rename.get(c, c) for c in header]
    for j, name in enumerate(header):
        if not name:
            raise DataError(path, f"column {j + 1} has no name", row=line)
        if header.index(name) != j:
            raise DataError(path, "column named twice", row=line, field=name)
    return header


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse_floats(
    path: Path,
    cells: list[str],
    text: list[str],
    ids: np.ndarray,
    rows: np.ndarray,
    field: str,
    required: bool,
) -> np.ndarray:
    """Cells → floats (``text``: the cells as in the file, for errors); an empty cell is NaN in an extra
    column and an error in a required one."""
    if not required:
        cells = [c if c else "nan" for c in cells]
    try:
        return np.asarray(cells, dtype=float)
    except ValueError:
        pass
    for k, cell in enumerate(cells):
        if not _is_number(cell):
            reason = "missing value" if not cell else f"not a number: {text[k]!r}"
            raise DataError(path, reason, trial=str(ids[k]), row=int(rows[k]), field=field)
    raise AssertionError("unreachable")


def write(path: Path, trials: list[Trial]) -> None:
    """Write ``trials`` as CSV text that :func:`read` reads back exactly (missing extra values: empty cells)."""
    flat = flatten(trials)
    cell = lambda v: str(v) if isinstance(v, str) else ("" if math.isnan(v) else repr(float(v)))
    columns = list(flat)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in zip(*(flat[c].tolist() for c in columns), strict=True):
            writer.writerow([cell(v) for v in row])

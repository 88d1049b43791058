"""CSV tables with named columns: a time column and a value column.

The header row names the columns; recognised names (case-insensitive, units in brackets or after
an underscore ignored, e.g. ``time [s]``, ``time_s``) are in :data:`TIME_NAMES` and
:data:`VALUE_NAMES`. The value column's name sets the units (``volts`` -> V, ``accel`` -> m/s^2,
``velocity`` -> m/s, ``displacement`` -> m). A table without a time column takes ``fs``
(default 32 000 Hz). A headerless numeric CSV is read as a CTRAN table by :func:`trackaccel.io.read`.

References
----------
Thesis 4.9.1 (records as time/voltage columns).
"""

from __future__ import annotations

import os
import re

from trackaccel.errors import InputError
from trackaccel.io._common import (
    TIME_REL_TOL,
    check_file,
    is_data_line,
    make_record,
    numeric_row,
    reader_boundary,
    resolve_fs,
    sniff_head,
)
from trackaccel.io._text import TextLines, parse_columns
from trackaccel.record import ChannelMeta, Record

SUFFIXES = (".csv", ".tsv")
TIME_NAMES = ("time", "t", "time_s", "seconds")
VALUE_NAMES = {
    "volts": "V",
    "voltage": "V",
    "volt": "V",
    "v": "V",
    "accel": "m/s^2",
    "acceleration": "m/s^2",
    "acc": "m/s^2",
    "velocity": "m/s",
    "vel": "m/s",
    "displacement": "m",
    "disp": "m",
}


def _norm(name: str) -> str:
    s = name.strip().strip('"').strip("'").lower()
    s = re.sub(r"\s*[\[(].*?[\])]\s*", "", s)  # drop "[s]" / "(V)"
    return s.strip()


def _header(line: str) -> list[str]:
    sep = "\t" if "\t" in line and "," not in line else ("," if "," in line else (";" if ";" in line else None))
    return [c for c in (line.split(sep) if sep else line.split())]


def _find(names: list[str], wanted) -> int | None:
    for w in wanted:
        for i, n in enumerate(names):
            if n == w:
                return i
    return None


def is_csv(path: str | os.PathLike[str]) -> bool:
    """Cheap sniff: the first non-empty line is a header naming a known value column."""
    head = sniff_head(path)
    if not head or b"\x00" in head:
        return False
    for ln in head.decode("latin-1").splitlines():
        if is_data_line(ln):
            if numeric_row(ln):
                return False
            names = [_norm(c) for c in _header(ln)]
            return any(n in VALUE_NAMES for n in names)
    return False


@reader_boundary
def read_csv(
    path: str | os.PathLike[str],
    fs: float | None = None,
    *,
    column: str | None = None,
    time_column: str | None = None,
    time_rel_tol: float = TIME_REL_TOL,
    meta: ChannelMeta | None = None,
) -> Record:
    """Read a CSV record with named columns.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    fs : float, optional
        Sample rate [Hz]; must agree with the time column if there is one; default 32 000 Hz
        when there is none.
    column : str, optional
        Value column to read (default: the first recognised one).
    time_column : str, optional
        Time column [s] (default: the first recognised one, if any).
    time_rel_tol : float
        Allowed non-uniformity of the time column beyond its resolution (fraction of a step).
    meta : ChannelMeta, optional
        Metadata to attach.

    Returns
    -------
    Record

    Raises
    ------
    InputError
        Missing or empty file, no header, no value column, a non-numeric field (with its line), a
        truncated line, NaN or infinite values, decreasing or non-uniform time.
    """
    p = check_file(path)
    lines = TextLines(p)  # the header only; the table is streamed by parse_columns
    first = lines.next_data(0)
    if lines.get(first) is None:
        raise InputError(p, "no header or data rows")
    head = str(lines.get(first))  # not None: checked above
    if numeric_row(head):
        raise InputError(p, "no header row naming the columns", line=first + 1)
    raw_names = _header(head)
    names = [_norm(c) for c in raw_names]
    if column is not None:
        vi = _find(names, [_norm(column)])
        if vi is None:
            raise InputError(p, f"no column {column!r}; columns: {', '.join(raw_names)}", line=first + 1)
    else:
        vi = _find(names, list(VALUE_NAMES))
        if vi is None:
            raise InputError(
                p,
                f"no value column: expected one of {', '.join(VALUE_NAMES)}; found {', '.join(raw_names)}",
                line=first + 1,
            )
    units = VALUE_NAMES.get(names[vi], "V")
    if time_column is not None:
        ti = _find(names, [_norm(time_column)])
        if ti is None:
            raise InputError(p, f"no column {time_column!r}; columns: {', '.join(raw_names)}", line=first + 1)
    else:
        ti = _find(names, TIME_NAMES)
    keep = [vi] if ti is None else [vi, ti]
    cols, rows = parse_columns(p, first + 1, len(names), keep=keep)
    v, t = cols[0], (cols[1] if ti is not None else None)
    fs_, t0 = resolve_fs(t, fs, p, rel_tol=time_rel_tol, line_of=rows.__getitem__)
    del t, cols  # free the time column before the Record is built
    return make_record(p, v, fs_, units, meta, t0=t0)

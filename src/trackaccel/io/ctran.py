"""CTRAN-style text exports: two columns, time [s] and volts.

The thesis's records were digitised with CTRAN and exported for MATLAB as a two-column matrix
(thesis 4.7, 4.9.1). Accepted here: whitespace, comma or semicolon separated fields; an optional
header line of column names; comment lines starting with ``%`` or ``#`` (MATLAB's ``load`` skips
``%`` lines, so files written by :func:`write_ctran` still load in MATLAB as the thesis's did).

:func:`write_ctran` writes its metadata as ``% key: value`` comment lines (``fs_hz``, ``units``,
``t0_s``, ``meta`` and ``history`` as JSON), which :func:`read_ctran` reads back.

References
----------
Thesis sections 4.7 (digitisation, 32 000 Hz) and 4.9.1 (two-column time/voltage matrix).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from trackaccel.errors import InputError
from trackaccel.fsutil import atomic_path
from trackaccel.io._common import (
    COMMENT_PREFIXES,
    TIME_REL_TOL,
    check_file,
    make_record,
    numeric_row,
    reader_boundary,
    resolve_fs,
    sniff_head,
    split_fields,
)
from trackaccel.io._text import TextLines, parse_columns
from trackaccel.record import ChannelMeta, Record, Step

SUFFIXES = (".txt", ".dat", ".asc", ".ctran", ".prn")
MAGIC = "% trackaccel ctran"


def is_ctran(path: str | os.PathLike[str]) -> bool:
    """Cheap sniff: the first data line of the file has two or more numeric fields."""
    head = sniff_head(path)
    if not head or b"\x00" in head or head.startswith(b"PAR1"):
        return False
    text = head.decode("latin-1")
    if text.startswith(MAGIC):
        return True
    lines = text.splitlines()
    if len(head) == 2048 and lines:
        lines = lines[:-1]  # the last line may be cut by the sniff
    seen = 0
    for ln in lines:
        s = ln.strip()
        if not s or s.startswith(COMMENT_PREFIXES):
            continue
        if numeric_row(s):
            return len(split_fields(s)) >= 2
        seen += 1
        if seen > 1:  # at most one header line
            return False
    return False


def _header_meta(lines: TextLines) -> tuple[dict[str, Any], int]:
    """Metadata from ``% key: value`` comments and the index of the first non-comment line."""
    meta: dict[str, Any] = {}
    i = 0
    while (ln := lines.get(i)) is not None:
        s = ln.strip()
        if s and not s.startswith(COMMENT_PREFIXES):
            break
        body = s.lstrip("%#").strip()
        if ":" in body:
            k, v = body.split(":", 1)
            meta[k.strip()] = v.strip()
        i += 1
    return meta, i


@reader_boundary
def read_ctran(
    path: str | os.PathLike[str],
    fs: float | None = None,
    *,
    time_rel_tol: float = TIME_REL_TOL,
    meta: ChannelMeta | None = None,
) -> Record:
    """Read a two-column CTRAN text export (time [s], voltage [V]).

    Parameters
    ----------
    path : str or Path
        The text file.
    fs : float, optional
        Sample rate [Hz]. If given it must agree with the time column (0.1 %).
    time_rel_tol : float
        Allowed deviation of the time column from a uniform grid beyond its print resolution,
        as a fraction of the sample interval.
    meta : ChannelMeta, optional
        Metadata to attach (overrides what the file's comment lines carry).

    Returns
    -------
    Record
        Samples in the file's units (volts unless a ``% units:`` line says otherwise).

    Raises
    ------
    InputError
        Missing or empty file, no data, a single column, a non-numeric field (with its line), a
        truncated line, NaN or infinite values, a decreasing or non-uniform time column.

    References
    ----------
    Thesis 4.7 and 4.9.1.
    """
    p = check_file(path)
    lines = TextLines(p)  # the header only; the table is streamed by parse_columns
    hmeta, first = _header_meta(lines)
    if lines.get(first) is None:
        raise InputError(p, "no data rows (only comments)")
    if not numeric_row(str(lines.get(first))):
        first = lines.next_data(first + 1)  # past a header line of column names
        if lines.get(first) is None:
            raise InputError(p, "no data rows after the header line")
    ncols = len(split_fields(str(lines.get(first))))  # not None: checked above
    if ncols < 2:
        raise InputError(
            p, "single column: expected two columns (time [s], voltage [V])", line=first + 1
        )
    (t, v), rows = parse_columns(p, first, ncols, keep=[0, 1])
    if hmeta.get("fs_hz") and fs is None:
        try:
            fs_file = float(hmeta["fs_hz"])
        except ValueError:
            raise InputError(p, f"fs_hz comment {hmeta['fs_hz'][:40]!r} is not a number", field="fs_hz") from None
        if not (math.isfinite(fs_file) and fs_file > 0):
            raise InputError(p, f"fs_hz comment {hmeta['fs_hz'][:40]!r} is not a positive sample rate", field="fs_hz")
    else:
        fs_file = None
    fs_, t0 = resolve_fs(t, fs if fs is not None else fs_file, p, rel_tol=time_rel_tol, line_of=rows.__getitem__)
    del t  # the time column has done its work: free it before the Record is built
    units = hmeta.get("units", "V")
    history: tuple[Step, ...] = ()
    file_meta = None
    key = ""
    try:
        for key in ("meta", "history", "t0_s"):
            if key not in hmeta:
                continue
            if key == "meta":
                file_meta = ChannelMeta.from_dict(json.loads(hmeta["meta"]))
            elif key == "history":
                steps = json.loads(hmeta["history"])
                if not isinstance(steps, list):
                    raise ValueError(f"a {type(steps).__name__}, not a list of steps")
                history = tuple(Step.from_dict(d) for d in steps)
            else:
                t0 = float(hmeta["t0_s"])
    except RecursionError:
        raise InputError(p, "metadata comment nested too deeply to read", field=key) from None
    except (ValueError, TypeError, KeyError) as exc:
        raise InputError(p, f"unreadable metadata comment: {str(exc)[:200]}", field=key) from None
    return make_record(p, v, fs_, units, meta if meta is not None else file_meta, t0=t0,
                       history=history)


def write_ctran(
    record: Record,
    path: str | os.PathLike[str],
    *,
    time_decimals: int = 8,
    value_digits: int = 7,
    header: bool = True,
) -> Path:
    """Write a Record as a CTRAN-style two-column text file (atomically).

    Parameters
    ----------
    record : Record
        The channel to write.
    path : str or Path
        Target file.
    time_decimals : int
        Decimals of the time column [s] (8 is exact for 32 000 Hz).
    value_digits : int
        Significant digits of the value column (17 gives an exact round trip).
    header : bool
        Write ``%`` comment lines with sample rate, units, metadata and history. Without them
        the file is a bare two-column table.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    t = record.time
    out = np.column_stack([t, record.samples])
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            if header:
                fh.write(f"{MAGIC} export (time [s], value [{record.units}])\n")
                fh.write(f"% fs_hz: {record.fs!r}\n")
                fh.write(f"% t0_s: {record.t0!r}\n")
                fh.write(f"% units: {record.units}\n")
                fh.write(f"% meta: {json.dumps(record.meta.to_dict(), sort_keys=True)}\n")
                fh.write(f"% history: {json.dumps(record.history_dicts())}\n")
            np.savetxt(fh, out, fmt=[f"%.{time_decimals}f", f"%.{value_digits}g"], delimiter=" ")
    return path

"""The record formats: the registry, detection by suffix and content, and :func:`read`.

The package :mod:`trackaccel.io` re-exports every name here (see its docstring).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

from trackaccel.errors import InputError
from trackaccel.io import csv as _csv
from trackaccel.io import ctran as _ctran
from trackaccel.io import matlab as _matlab
from trackaccel.io import parquet as _parquet
from trackaccel.io._common import (
    DEFAULT_FS,
    TIME_REL_TOL,
    check_file,
    fs_from_time,
    reader_boundary,
)
from trackaccel.io.csv import is_csv, read_csv
from trackaccel.io.ctran import is_ctran, read_ctran, write_ctran
from trackaccel.io.matlab import is_matlab, read_matlab, write_matlab
from trackaccel.io.parquet import is_parquet, read_parquet, write_parquet
from trackaccel.record import Record


@dataclass(frozen=True)
class Format:
    """A registered record format."""

    name: str
    suffixes: tuple[str, ...]
    sniff: Callable[[str | os.PathLike[str]], bool]
    reader: Callable[..., Record]


#: Registered formats, in sniffing order (most specific content test first).
FORMATS: dict[str, Format] = {
    "parquet": Format("parquet", _parquet.SUFFIXES, is_parquet, read_parquet),
    "matlab": Format("matlab", _matlab.SUFFIXES, is_matlab, read_matlab),
    "csv": Format("csv", _csv.SUFFIXES, is_csv, read_csv),
    "ctran": Format("ctran", _ctran.SUFFIXES, is_ctran, read_ctran),
}


def register_format(fmt: Format) -> None:
    """Add (or replace) a format in :data:`FORMATS`."""
    FORMATS[fmt.name] = fmt


@reader_boundary
def detect_format(path: str | os.PathLike[str]) -> str:
    """Name of the format of ``path``: by suffix (confirmed by the sniff), then by content.

    When no sniff recognises the content but the suffix belongs to a format, that format is
    returned so that its reader reports exactly what is wrong (a single column, a bad line ...).

    Raises
    ------
    InputError
        Missing or empty file, or no registered format recognises it (the message lists them).
    """
    p = check_file(path)
    suffix = p.suffix.lower()
    by_suffix = [f for f in FORMATS.values() if suffix in f.suffixes]
    for f in by_suffix:
        if f.sniff(p):
            return f.name
    for f in FORMATS.values():
        if f not in by_suffix and f.sniff(p):
            return f.name
    if by_suffix:
        # the content fits no format: let the suffix's reader say precisely what is wrong
        return by_suffix[0].name
    known = "; ".join(f"{f.name} ({' '.join(f.suffixes)})" for f in FORMATS.values())
    raise InputError(p, f"unknown or unreadable record format; known formats: {known}")


@reader_boundary
def read(path: str | os.PathLike[str], fs: float | None = None, *, format: str | None = None, **kw) -> Record:
    """Read a record in any registered format.

    Parameters
    ----------
    path : str or Path
        The record file.
    fs : float, optional
        Sample rate [Hz]. Used when the file has no time column (default 32 000 Hz); must agree
        with the time column when there is one.
    format : str, optional
        Force a format (one of :data:`FORMATS`) instead of detecting it.
    **kw
        Passed to the format's reader (e.g. ``time_rel_tol``, ``variable``, ``column``, ``meta``).

    Returns
    -------
    Record

    Raises
    ------
    InputError
        Any problem with the file, as one line naming the file given (and line or field): also an
        unreadable file (permission, a folder), a file too big for the memory, a run number in the
        file name (``R97...``) that disagrees with the header's run, or any unexpected exception
        inside a reader (see :func:`trackaccel.io._common.reader_boundary`).
    ParameterError
        A bad ``fs`` argument.
    """
    if format is not None:
        if format not in FORMATS:
            raise InputError(path, f"unknown format {format!r}; known formats: {', '.join(FORMATS)}")
        name = format
    else:
        name = detect_format(path)
    return FORMATS[name].reader(path, fs=fs, **kw)


__all__ = [
    "DEFAULT_FS",
    "FORMATS",
    "TIME_REL_TOL",
    "Format",
    "detect_format",
    "fs_from_time",
    "is_csv",
    "is_ctran",
    "is_matlab",
    "is_parquet",
    "read",
    "read_csv",
    "read_ctran",
    "read_matlab",
    "read_parquet",
    "register_format",
    "write_ctran",
    "write_matlab",
    "write_parquet",
]

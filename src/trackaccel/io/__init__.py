"""Readers and writers of accelerometer records.

One module per format, each with a cheap ``is_<fmt>(path)`` sniff and ``read_<fmt>(path, fs=None,
...) -> Record``; :func:`read` picks the reader by suffix, then by content. Every output goes
through an atomic write (:mod:`trackaccel.fsutil`).

==========  =======================  ==========================================================
format      suffixes                 content
==========  =======================  ==========================================================
parquet     .parquet .pq             canonical store: ``samples`` column + JSON schema metadata
matlab      .mat                     v4/v5 MAT-file: N x 2 ``accel`` (time, volts) or vectors
csv         .csv .tsv                header row naming a time and a value column
ctran       .txt .dat .asc ...       two numeric columns (time [s], volts), optional header
==========  =======================  ==========================================================
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# The record formats load pyarrow (Parquet, and the text reader's fast parse) and scipy.io: the
# names below are imported from `trackaccel.io.records` on first use, so that a command that only
# reads parameter TOML or a defect CSV (`trackaccel simulate`, through `io.params` and
# `io.defects`) does not pay for them (57 ms of its 0.6 s). `from trackaccel.io import read` works
# as before; the names are bound in this module on first access.
_RECORDS = (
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
)

if TYPE_CHECKING:
    from trackaccel.io.records import (  # noqa: F401
        DEFAULT_FS,
        FORMATS,
        TIME_REL_TOL,
        Format,
        detect_format,
        fs_from_time,
        is_csv,
        is_ctran,
        is_matlab,
        is_parquet,
        read,
        read_csv,
        read_ctran,
        read_matlab,
        read_parquet,
        register_format,
        write_ctran,
        write_matlab,
        write_parquet,
    )


def __getattr__(name: str) -> Any:
    if name in _RECORDS:
        value = getattr(importlib.import_module("trackaccel.io.records"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'trackaccel.io' has no attribute {name!r}")


__all__ = list(_RECORDS)

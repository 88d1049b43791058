"""The canonical store: one record per Parquet file, written by ``trackaccel ingest``.

Layout: one float64 column ``samples`` (the values, in ``units``), and the schema metadata key
``trackaccel`` holding JSON with ``format`` (``"trackaccel-record"``), ``version`` (1), ``fs_hz``,
``t0_s``, ``units``, ``meta`` (:class:`~trackaccel.record.ChannelMeta` as a dict) and ``history``
(list of ``{"name", "params"}``). Floats are stored as IEEE doubles, so a read returns a Record
equal to the one written (``==`` compares samples bit for bit). ``fs_hz`` and ``t0_s`` are
written with ``repr`` so they round-trip exactly too.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from trackaccel.errors import InputError, ParameterError
from trackaccel.fsutil import atomic_path
from trackaccel.io._common import check_file, reader_boundary, sniff_head, strip_source
from trackaccel.record import ChannelMeta, Record, Step

SUFFIXES = (".parquet", ".pq")
META_KEY = b"trackaccel"
FORMAT = "trackaccel-record"
VERSION = 1


def is_parquet(path: str | os.PathLike[str]) -> bool:
    """Cheap sniff: the Parquet magic ``PAR1`` at the start of the file."""
    return sniff_head(path, 4) == b"PAR1"


def write_parquet(record: Record, path: str | os.PathLike[str]) -> Path:
    """Write a Record to the canonical Parquet store (atomically: temp file, then rename).

    Parameters
    ----------
    record : Record
    path : str or Path
        Target ``.parquet`` file; parent folders are created.

    Returns
    -------
    Path
    """
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "fs_hz": record.fs,
        "t0_s": record.t0,
        "units": record.units,
        "n_samples": record.n,
        "meta": record.meta.to_dict(),
        "history": record.history_dicts(),
    }
    try:
        blob = json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{path}: record metadata is not JSON-serialisable: {exc}") from None
    table = pa.table({"samples": pa.array(record.samples, type=pa.float64())})
    table = table.replace_schema_metadata({META_KEY: blob.encode()})
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def _float64_samples(col: pa.ChunkedArray) -> np.ndarray:
    """The samples column (no nulls: checked) as a new float64 array. A float64 column (what
    :func:`write_parquet` writes) is read from its buffers: ``to_numpy`` imports pandas (~41 MB
    resident), which ``process`` of a store needs nowhere else. Any other type goes through
    ``to_numpy`` as before."""
    if col.type != pa.float64():
        return np.asarray(col.to_numpy(), dtype=np.float64)
    out = np.empty(len(col))
    at = 0
    for chunk in col.chunks:
        k = len(chunk)
        out[at : at + k] = np.frombuffer(chunk.buffers()[1], dtype=np.float64, count=k, offset=8 * chunk.offset)
        at += k
    return out


@reader_boundary
def read_parquet(path: str | os.PathLike[str], fs: float | None = None) -> Record:
    """Read a record from the canonical Parquet store.

    Parameters
    ----------
    path : str or Path
    fs : float, optional
        Must equal the stored sample rate if given (the store is authoritative).

    Returns
    -------
    Record
        Exactly as written, history included.

    Raises
    ------
    InputError
        Missing, empty, truncated or corrupt file; a Parquet file that is not a trackaccel record.
    """
    p = check_file(path)
    try:
        # one file, read without the dataset API (``read_table`` imports pyarrow.dataset, which
        # imports pandas: ~41 MB resident for nothing; docs/architecture.md, "Imports")
        with pq.ParquetFile(p) as pf:
            table = pf.read()
    except (pa.ArrowException, OSError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(p, f"not a readable Parquet file (truncated or corrupt?): {msg}") from None
    md = table.schema.metadata or {}
    if META_KEY not in md:
        raise InputError(p, "Parquet file is not a trackaccel record (no 'trackaccel' schema metadata)")
    try:
        m = json.loads(md[META_KEY])
        if not isinstance(m, dict):
            raise ValueError(f"the metadata JSON is a {type(m).__name__}, not an object")
        if m.get("format") != FORMAT:
            raise ValueError(f"format {m.get('format')!r}")
        if int(m.get("version", 0)) > VERSION:
            raise ValueError(f"version {m.get('version')} is newer than this trackaccel reads ({VERSION})")
        fs_ = float(m["fs_hz"])
        t0 = float(m.get("t0_s", 0.0))
        units = str(m["units"])
        meta = ChannelMeta.from_dict(m.get("meta") or {})
        hist = m.get("history") or []
        if not isinstance(hist, list):
            raise ValueError(f"'history' is a {type(hist).__name__}, not a list")
        history = tuple(Step.from_dict(d) for d in hist)
        n_expected = m.get("n_samples")
        if n_expected is not None:
            if isinstance(n_expected, bool) or not isinstance(n_expected, int):
                raise ValueError(f"'n_samples' {str(n_expected)[:40]!r} is not a whole number")
    except RecursionError:
        raise InputError(p, "bad trackaccel metadata: nested too deeply", field="trackaccel") from None
    except (ValueError, TypeError, KeyError) as exc:
        raise InputError(p, f"bad trackaccel metadata: {exc}", field="trackaccel") from None
    if "samples" not in table.column_names:
        raise InputError(p, "no 'samples' column", field="samples")
    col = table.column("samples")
    if col.null_count:
        raise InputError(p, f"{col.null_count} missing values", field="samples")
    try:
        samples = _float64_samples(col)
    except (pa.ArrowException, TypeError, ValueError) as exc:
        raise InputError(p, f"samples are not numbers: {exc}", field="samples") from None
    # lean: drop the Arrow table now and hand its memory back before processing starts
    del col, table
    pa.default_memory_pool().release_unused()
    if n_expected is not None and n_expected != samples.size:
        raise InputError(p, f"holds {samples.size} samples but its metadata says {n_expected} (truncated?)", field="samples")
    if fs is not None and float(fs) != fs_:
        raise InputError(p, f"stored sample rate is {fs_:g} Hz but {fs:g} Hz was given")
    try:
        return Record(samples=samples, fs=fs_, units=units, meta=meta, history=history, t0=t0)
    except InputError as exc:  # names meta.source, the file the store was made from
        raise InputError(p, exc.problem, line=exc.line, field=exc.field) from None
    except ParameterError as exc:
        raise InputError(p, strip_source(str(exc), meta.source or "<record>")) from None

"""The batch's results table on disk: its columns and Parquet schema, one partition per run (with its
provenance metadata and window traces), the flat CSV copy, and reading it all back.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

from trackaccel import __version__
from trackaccel.batch.method import _jsonable
from trackaccel.errors import InputError
from trackaccel.fsutil import atomic_path, atomic_write_text
from trackaccel.provenance import unrooted

if TYPE_CHECKING:  # only for annotations: process imports this module
    from trackaccel.batch.process import RunTask

log = logging.getLogger("trackaccel")


#: Bumped whenever the table's columns or their meaning change (part of every partition key).
SCHEMA_VERSION = 2


#: Parquet schema-metadata key of a partition.
META_KEY = b"trackaccel.batch"


#: File names in the output folder.
MANIFEST = "_manifest.json"


CSV_NAME = "_results.csv"


PARTITION_FILE = "part.parquet"


#: Beside each partition: every window's displacement trace (what the reports plot), decimated
#: (Arrow IPC, and "_" first, so that ``*.parquet`` globs and dataset readers of the results folder
#: still see the partitions only).
TRACES_FILE = "_traces.arrow"


#: Most points kept per window trace (enough for a plot, a small file).
TRACE_POINTS = 4000


CALIBRATION_DIR = "_calibrations"


#: Receipt beside each partition: the key of its inputs and the SHA-256 of what was written.
RECEIPT = "_receipt.json"


#: Columns of the results table, in order (see docs/batch.md for their meaning and units).
COLUMNS = (
    "run", "window", "vehicle", "vehicles", "vehicle_class", "bogie", "kind", "speed_kmh", "site",
    "test", "date", "start_sample", "end_sample", "segment_start", "segment_end",
    "calibration_factor", "calibration_source", "calibration_sha256", "calibration_quality",
    "peak_down_mm", "peak_up_mm", "peak_displacement_mm", "peak_low_mm", "peak_high_mm",
    "window_peak_mm", "clipped_samples", "method", "preset", "params_json", "input_file", "input_sha256",
    "true_peak_mm", "error_mm", "rel_error", "truth_file",
)


def _schema():
    f64, i64, s = pa.float64(), pa.int64(), pa.string()
    types = {
        "run": i64, "window": s, "vehicle": s, "vehicles": s, "vehicle_class": s, "bogie": s, "kind": s,
        "speed_kmh": f64, "site": i64, "test": i64, "date": s, "start_sample": i64, "end_sample": i64,
        "segment_start": i64, "segment_end": i64, "calibration_factor": f64, "calibration_source": s,
        "calibration_sha256": s, "calibration_quality": s, "peak_down_mm": f64, "peak_up_mm": f64,
        "peak_displacement_mm": f64, "peak_low_mm": f64, "peak_high_mm": f64, "window_peak_mm": f64,
        "clipped_samples": i64,
        "method": s, "preset": s, "params_json": s, "input_file": s, "input_sha256": s,
        "true_peak_mm": f64, "error_mm": f64, "rel_error": f64, "truth_file": s,
    }
    return pa.schema([(c, types[c]) for c in COLUMNS])


def _write_partition(task: RunTask, rows: list[dict[str, Any]], steps: list[dict[str, Any]]) -> None:
    schema = _schema()
    rows = unrooted(rows, task.base)  # paths relative to the project, so copies agree byte for byte
    table = pa.Table.from_pylist(rows, schema=schema)
    meta = {"key": task.key, "version": SCHEMA_VERSION, "run": task.run, "site": task.site,
            "input": task.path, "sha256": task.sha256, "calibration": task.calibration,
            "method": task.method, "preset": task.preset, "params": _jsonable(task.params),
            "truth": task.truth_path, "truth_sha256": task.truth_sha256,
            "steps": _jsonable(steps), "trackaccel_version": _version()}
    meta = unrooted(meta, task.base)
    table = table.replace_schema_metadata({META_KEY: json.dumps(meta, sort_keys=True).encode()})
    with atomic_path(task.partition) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def _write_traces(task: RunTask, traces: list[tuple[str, np.ndarray, np.ndarray]]) -> None:
    """Write each window's displacement [mm] against time [s] beside the partition (long format:
    ``window``, ``time_s``, ``displacement_mm``), so a report plots what the table measured."""
    table = pa.table({
        "window": pa.array([w for w, t, _ in traces for _ in range(len(t))], pa.string()),
        "time_s": pa.array(np.concatenate([t for _, t, _ in traces]) if traces else [], pa.float64()),
        "displacement_mm": pa.array(np.concatenate([d for _, _, d in traces]) if traces else [], pa.float64()),
    })
    meta = {"key": task.key, "run": task.run, "site": task.site, "input": task.path, "method": task.method,
            "preset": task.preset, "max_points_per_window": TRACE_POINTS}
    meta = unrooted(meta, task.base)  # paths relative to the project, so copies agree byte for byte
    table = table.replace_schema_metadata({META_KEY: json.dumps(meta, sort_keys=True).encode()})
    with atomic_path(Path(task.partition).with_name(TRACES_FILE)) as tmp:
        feather.write_feather(table, tmp, compression="zstd")


def _version() -> str:
    return str(__version__)


def partition_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The provenance a partition carries: key, input and hash, calibration, method, parameters,
    truth, processing steps (of the first window; the others differ only in the window) and the
    trackaccel version."""
    md = pq.read_schema(path).metadata or {}
    if META_KEY not in md:
        raise InputError(path, "not a trackaccel batch partition (no trackaccel.batch metadata)")
    return json.loads(md[META_KEY])


def partition_key(path: str | os.PathLike[str]) -> str | None:
    """The key stored in a partition's metadata (None if missing or unreadable)."""
    try:
        md = pq.read_schema(path).metadata or {}
        return json.loads(md[META_KEY]).get("key")
    except (OSError, KeyError, ValueError, TypeError, Exception):  # noqa: BLE001 - any unreadable file
        return None


def _count_rows(parts: Iterable[str]) -> int:
    return sum(pq.read_metadata(p).num_rows for p in parts)


def _write_csv(out: Path, parts: list[str], changed: bool) -> tuple[int, Path | None]:
    """Concatenate the partitions into ``_results.csv`` (only if something changed or it is missing)."""
    path = out / CSV_NAME
    if not parts:
        if path.is_file():
            path.unlink()
        return 0, None
    df = read_results(parts)
    text = df.write_csv()
    if changed or not path.is_file() or path.read_text(encoding="utf-8") != text:
        atomic_write_text(path, text)
    return df.height, path


def recorded_path(results: str | os.PathLike[str], recorded: str | os.PathLike[str]) -> Path:
    """A path the batch recorded (``input_file``, ``truth_file``, ``calibration_source``, a
    calibration's ``source``) as a file to open.

    Relative paths were recorded against the project folder the batch was given (``base``); the
    manifest keeps that folder relative to the results folder, so a copy of the project still
    finds its recordings. Without it (an older batch, or none given), the path is taken as it is.
    """
    p = Path(recorded)
    if p.is_absolute():
        return p
    try:
        base = json.loads((Path(results) / MANIFEST).read_text(encoding="utf-8")).get("base")
    except (OSError, ValueError, AttributeError):
        base = None
    return Path(results) / base / p if isinstance(base, str) else p


def read_results(source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]):
    """The results table as one polars DataFrame, sorted by site, run, window and segment.

    Parameters
    ----------
    source : path or iterable of paths
        A results folder (every ``site=*/run=*/part.parquet``) or partition files.

    Returns
    -------
    polars.DataFrame
        The columns of :data:`COLUMNS`.
    """
    if isinstance(source, (str, os.PathLike)):
        root = Path(source)
        if not root.is_dir():
            raise InputError(root, "results folder not found")
        parts = sorted(root.glob(f"site=*/run=*/{PARTITION_FILE}"))
    else:
        parts = [Path(p) for p in source]
    if not parts:
        empty = pl.DataFrame(pl.from_arrow(_schema().empty_table()))
        return pl.DataFrame(schema={c: empty.schema[c] for c in COLUMNS})
    df = pl.concat([pl.read_parquet(p) for p in parts], how="vertical")
    return df.sort("site", "run", "start_sample", "segment_start")

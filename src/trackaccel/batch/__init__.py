"""Batch processing of the field runs: tone calibration per day, bogie windows, one results table.

A recordings folder holds one file per digitised run (``R<run>.<ext>``: CTRAN text, Parquet,
MAT or CSV, anything :func:`trackaccel.io.read` reads) and one calibration tone per test day
(``R<calibration run>_tone.<ext>``, or ``R<calibration run>.<ext>`` for a calibration run of the
catalog), optionally with the synthetic ground truth ``R<run>.truth.parquet`` beside a run
(:mod:`trackaccel.synth.recording`). :func:`run_batch`

1. calibrates each test day from its tone (:func:`trackaccel.signal.calibrate.calibrate`);
2. cuts each run into its bogie windows from the catalog (:meth:`Catalog.run_windows`);
3. integrates through the one record path, :func:`trackaccel.estimate.process_record`.
   The default (no method or preset named) is ``model-fit``, fitted ONCE to the whole run
   record with every bogie of the day's consist placed in time from the catalog
   (:func:`run_bogies`), the run's speed and site, so one ballast stiffness serves the whole
   train; each window's peaks are read off the fitted displacement. Every other method (e.g.
   ``--preset thesis``) runs window by window, as the thesis did. Each peak gets the interval
   :func:`~trackaccel.estimate.process_record` gives (the model fit: its own uncertainty and the
   model error; other methods: their study quantiles);
4. writes one Parquet partition per run, ``<out>/site=<N>/run=<M>/part.parquet``, atomically
   (:func:`trackaccel.fsutil.atomic_path`), and a manifest and a flat CSV copy of the whole
   table beside them.

Idempotence and resume
----------------------
Every run has a *key*: the hash of the recording's SHA-256, the day's calibration key (tone
SHA-256 and calibration parameters), the method and its parameters (and the interval
quantiles), the catalog rows of the run and its day, the truth file's SHA-256,
:data:`SCHEMA_VERSION`, the trackaccel version and the caller's code fingerprint (``code_key``).
Beside each partition a receipt (:data:`RECEIPT`) records that key and the SHA-256 of every file
written for the run (the partition, its figures), as the pipeline's stage manifests do. A run is
reused only when its receipt holds the same key and every file still has the recorded SHA-256;
a partition edited or corrupted after it was written (even with its footer intact) is rebuilt,
with a warning saying why. The key stored in the partition's own metadata is provenance, never
trusted for reuse. Because each partition is renamed into place whole and its receipt written
after it, a killed batch leaves only complete partitions (and perhaps a hidden ``.*.part``
temporary, removed by the next run), and the next run completes the missing ones.

One row per vehicle of a window
-------------------------------
A listing window runs from mid vehicle to mid vehicle, so a ``pair`` window holds the trailing
bogie of one vehicle and the leading bogie of the next, as the thesis's result tables do
(R76V: 4247, 4228). The window is integrated as one section, and each vehicle's peak is measured
in its part of the section, split midway between the two bogies' expected passing times (the
window boundaries are vehicle centres; each bogie passes half the bogie centres of Table 4.8
from its vehicle's centre: :func:`bogie_times`).
The window's own peak is kept in ``window_peak_mm``.

The package
-----------
:mod:`~trackaccel.batch.discover` (the recordings folder), :mod:`~trackaccel.batch.calibration`
(each day's tone), :mod:`~trackaccel.batch.method` (method, preset, overrides, quantiles),
:mod:`~trackaccel.batch.process` (one run: windows, segments, peaks), :mod:`~trackaccel.batch.table`
(partitions, traces, the CSV, reading them back), :mod:`~trackaccel.batch.figure` (a window's
figure), :mod:`~trackaccel.batch.reuse` (receipts and stale partitions) and
:mod:`~trackaccel.batch.run` (:func:`run_batch`, the manifest). Every name (and the private
helpers the tests and benchmarks use) stays importable from ``trackaccel.batch``.

References
----------
Thesis 4.7 (digitised windows), 4.8 (tone calibration, Table 4.2), 4.9 (double integration),
4.10 and Appendix 3 (peak displacements per run and bogie).
"""

from __future__ import annotations

from trackaccel.batch.calibration import (  # noqa: F401
    ACCELEROMETER_FACTOR,
    DayCalibration,
    _cached_calibration,
    _calibration_receipt,
    calibrate_day,
    calibration_params,
)
from trackaccel.batch.discover import _RUN_RE, RECORD_SUFFIXES, Inventory, discover  # noqa: F401
from trackaccel.batch.figure import _plot_path, _save_window_plot, window_figure  # noqa: F401
from trackaccel.batch.method import (  # noqa: F401
    WHOLE_RUN_METHODS,
    _jsonable,
    error_quantiles,
    resolve_method,
    user_overrides,
)
from trackaccel.batch.process import (  # noqa: F401
    CLIP_RUN,
    RunTask,
    _read_truth,
    _segments,
    bogie_times,
    clipped_mask,
    process_run,
)
from trackaccel.batch.reuse import (  # noqa: F401
    _drop_partition,
    _plots_label,
    _remove_temporaries,
    _stale,
    process_and_receipt,
)
from trackaccel.batch.run import BatchResult, _clean_dict, _consist_info, run_batch  # noqa: F401
from trackaccel.batch.table import (  # noqa: F401
    CALIBRATION_DIR,
    COLUMNS,
    CSV_NAME,
    MANIFEST,
    META_KEY,
    PARTITION_FILE,
    RECEIPT,
    SCHEMA_VERSION,
    TRACE_POINTS,
    TRACES_FILE,
    _count_rows,
    _schema,
    _version,
    _write_csv,
    _write_partition,
    _write_traces,
    partition_key,
    partition_metadata,
    read_results,
    recorded_path,
)
from trackaccel.estimate.catalog_context import run_bogies, run_record_context, whole_run_context  # noqa: F401

__all__ = [
    "COLUMNS", "SCHEMA_VERSION", "TRACES_FILE", "BatchResult", "DayCalibration", "Inventory",
    "RunTask", "RECEIPT", "WHOLE_RUN_METHODS", "bogie_times", "calibrate_day",
    "process_and_receipt", "run_bogies", "whole_run_context", "clipped_mask", "calibration_params",
    "discover", "error_quantiles", "partition_key", "partition_metadata", "process_run",
    "read_results", "recorded_path", "resolve_method", "run_batch", "window_figure",
]

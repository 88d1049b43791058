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

References
----------
Thesis 4.7 (digitised windows), 4.8 (tone calibration, Table 4.2), 4.9 (double integration),
4.10 and Appendix 3 (peak displacements per run and bogie).
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from trackaccel import __version__
from trackaccel.bogie_plan import BOGIE_CENTRES_M, vehicle_model
from trackaccel.catalog import Catalog, VehiclePart, Window, load_catalog, vehicle_class
from trackaccel.errors import Failure, InputError, ParameterError, TrackaccelError
from trackaccel.estimate.catalog_context import run_bogies, run_record_context, whole_run_context
from trackaccel.estimate.interval import ERROR_STATS
from trackaccel.estimate.methods import CONTEXT_KEYS, resolve_params
from trackaccel.estimate.process import process_record
from trackaccel.executor import check_spec, get_executor, is_failure
from trackaccel.fsutil import atomic_path, atomic_write_text
from trackaccel.io import read
from trackaccel.jsonable import to_jsonable
from trackaccel.provenance import file_sha256, params_hash, path_label, unrooted
from trackaccel.receipts import read_receipt, receipt_problem, write_receipt
from trackaccel.signal.calibrate import GAIN, calibrate
from trackaccel.signal.peaks import excursions
from trackaccel.synth.recording import read_truth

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
#: Suffixes of recordings (as :mod:`trackaccel.io` reads them).
RECORD_SUFFIXES = (".txt", ".dat", ".asc", ".csv", ".tsv", ".mat", ".parquet", ".pq")
#: Default accelerometer factor (Table 4.2, every day) when the catalog has none for the day.
ACCELEROMETER_FACTOR = 0.9987

_RUN_RE = re.compile(r"^R(\d+)(_tone)?$", re.IGNORECASE)

#: Columns of the results table, in order (see docs/batch.md for their meaning and units).
COLUMNS = (
    "run", "window", "vehicle", "vehicles", "vehicle_class", "bogie", "kind", "speed_kmh", "site",
    "test", "date", "start_sample", "end_sample", "segment_start", "segment_end",
    "calibration_factor", "calibration_source", "calibration_sha256", "calibration_quality",
    "peak_down_mm", "peak_up_mm", "peak_displacement_mm", "peak_low_mm", "peak_high_mm",
    "window_peak_mm", "clipped_samples", "method", "preset", "params_json", "input_file", "input_sha256",
    "true_peak_mm", "error_mm", "rel_error", "truth_file",
)


# ----------------------------------------------------------------------------------------------
# inventory
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Inventory:
    """What a recordings folder holds, matched against the catalog.

    Attributes
    ----------
    runs : dict[int, Path]
        Digitised run -> its recording.
    tones : dict[int, Path]
        Test day -> its calibration tone.
    truths : dict[int, Path]
        Run -> its ``.truth.parquet``.
    failed : list of (Path, str)
        Files that look like recordings but cannot be used (unknown run, duplicate).
    ignored : list of Path
        Files that are not named like recordings (README, plots, ...).
    """

    runs: dict[int, Path]
    tones: dict[int, Path]
    truths: dict[int, Path]
    failed: list[tuple[Path, str]] = field(default_factory=list)
    ignored: list[Path] = field(default_factory=list)


def discover(recordings_dir: str | os.PathLike[str], catalog) -> Inventory:
    """Match the files of a recordings folder to the catalog's runs and test days.

    Parameters
    ----------
    recordings_dir : path
        Folder of ``R<run>.<ext>``, ``R<run>_tone.<ext>`` and ``R<run>.truth.parquet`` files.
    catalog : trackaccel.catalog.Catalog

    Returns
    -------
    Inventory

    Raises
    ------
    InputError
        The folder does not exist or holds no recording.
    """
    d = Path(recordings_dir)
    if not d.is_dir():
        raise InputError(d, "recordings folder not found")
    runs: dict[int, Path] = {}
    tones: dict[int, Path] = {}
    truths: dict[int, Path] = {}
    failed: list[tuple[Path, str]] = []
    ignored: list[Path] = []
    cal_runs = {int(r["calibration_run"]): int(r["test"]) for r in catalog.test_days.iter_rows(named=True)}
    digitised = set(int(r) for r in catalog.windows["run"].unique().to_list())
    # parquet before text: a folder holding both keeps the exact store
    order = {s: i for i, s in enumerate((".parquet", ".pq", ".mat", ".txt", ".dat", ".asc", ".csv", ".tsv"))}
    files = sorted((p for p in d.iterdir() if p.is_file() and not p.name.startswith(".")),
                   key=lambda p: (p.name.split(".")[0].lower(), order.get(p.suffix.lower(), 99), p.name))
    for p in files:
        name = p.name
        if name.lower().endswith(".truth.parquet"):
            m = _RUN_RE.match(name[: -len(".truth.parquet")])
            if m and not m.group(2):
                truths[int(m.group(1))] = p
            else:
                ignored.append(p)
            continue
        if p.suffix.lower() not in RECORD_SUFFIXES:
            ignored.append(p)
            continue
        m = _RUN_RE.match(p.stem)
        if not m:
            ignored.append(p)
            log.warning("%s: not named R<run> or R<run>_tone; ignored", p)
            continue
        run = int(m.group(1))
        is_tone = bool(m.group(2)) or run in cal_runs
        if is_tone:
            if run not in cal_runs:
                failed.append((p, f"run {run} is not a calibration run of the catalog (calibration runs: "
                                  f"{', '.join(str(r) for r in sorted(cal_runs))})"))
                continue
            test = cal_runs[run]
            if test in tones:
                failed.append((p, f"second calibration tone for test {test} (using {tones[test].name})"))
                continue
            tones[test] = p
        else:
            if run not in digitised:
                failed.append((p, f"run {run} has no bogie windows in the catalog (digitised runs: "
                                  f"{', '.join(str(r) for r in sorted(digitised))})"))
                continue
            if run in runs:
                failed.append((p, f"second recording of run {run} (using {runs[run].name})"))
                continue
            runs[run] = p
    if not runs and not tones and not failed:
        raise InputError(d, "no recordings (R<run>.<ext>) in this folder")
    return Inventory(runs=runs, tones=tones, truths=truths, failed=failed, ignored=ignored)


# ----------------------------------------------------------------------------------------------
# calibration
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DayCalibration:
    """The calibration of one test day from its tone.

    Attributes
    ----------
    test : int
    factor : float [m/s^2 per V]
    source : str
        The tone file.
    sha256 : str
        Of the tone file.
    quality : str
        ``good`` or ``poor`` (a ``failed`` tone raises).
    key : str
        Hash of the tone's SHA-256 and the calibration parameters.
    result : dict
        :meth:`CalibrationResult.to_dict` (peaks, diagnostics, parameters).
    """

    test: int
    factor: float
    source: str
    sha256: str
    quality: str
    key: str
    result: dict[str, Any]


def calibration_params(catalog, test: int, gain: float | None = None,
                       accelerometer_factor: float | None = None) -> dict[str, float]:
    """Gain and accelerometer factor used for a day's tone (the catalog's, else Table 4.2's)."""
    if accelerometer_factor is None:
        try:
            accelerometer_factor = float(catalog.calibration_for_test(test).accelerometer_factor)
        except TrackaccelError:  # test 4 has no Table 4.2 row
            accelerometer_factor = ACCELEROMETER_FACTOR
    return {"gain": float(GAIN if gain is None else gain), "accelerometer_factor": float(accelerometer_factor)}


def calibrate_day(tone_path: str | os.PathLike[str], test: int, params: dict[str, float],
                  sha256: str | None = None) -> DayCalibration:
    """Calibrate a test day from its tone file.

    Parameters
    ----------
    tone_path : path
        The recorded 1 V RMS tone (volts).
    test : int
        Test day (1-4).
    params : dict
        ``gain`` and ``accelerometer_factor`` (:func:`calibration_params`).
    sha256 : str, optional
        The file's SHA-256 if already known.

    Returns
    -------
    DayCalibration

    Raises
    ------
    InputError
        Unreadable file, or a tone that is missing, clipped or too short (quality ``failed``).

    References
    ----------
    Thesis 4.8, Table 4.2.
    """
    p = Path(tone_path)
    sha = sha256 or file_sha256(p)
    rec = read(p)
    try:
        res = calibrate(rec, gain=params["gain"], accelerometer_factor=params["accelerometer_factor"])
    except ParameterError as err:
        raise InputError(p, str(err)) from None
    if not res.ok:
        raise InputError(p, f"calibration tone of test {test} unusable: {'; '.join(res.reasons)}")
    if res.quality != "good":
        log.warning("%s: tone quality %s (%s)", p, res.quality, "; ".join(res.reasons))
    key = params_hash({"sha256": sha, "params": params, "version": SCHEMA_VERSION})
    return DayCalibration(test=int(test), factor=float(res.calibration_factor), source=str(p), sha256=sha,
                          quality=res.quality, key=key, result=res.to_dict())


def _cached_calibration(path: Path, key: str) -> DayCalibration | None:
    """The day's calibration written by an earlier batch, when its receipt vouches for it."""
    if receipt_problem(_calibration_receipt(path), key) is not None:
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        if d.get("key") == key:
            return DayCalibration(**d)
    except (OSError, ValueError, TypeError):
        pass
    return None


def _calibration_receipt(path: Path) -> Path:
    return path.with_name(path.stem + ".receipt.json")


# ----------------------------------------------------------------------------------------------
# method
# ----------------------------------------------------------------------------------------------


def resolve_method(method: str | None = None, preset: str | None = None,
                   **overrides: Any) -> tuple[str, str | None, dict[str, Any]]:
    """Method name, preset name and parameters a batch runs with (the registry's default if none).

    See :func:`trackaccel.estimate.methods.resolve_params`. Parameters the batch fills in from
    the catalog (``bogies``, ``speed_kmh``, ``site``, ``t_guess_s``) are left out.
    """
    if method is not None and preset is not None:
        raise ParameterError("give a method or a preset, not both")
    m, p, params = resolve_params(method, preset, **overrides)
    for k in CONTEXT_KEYS:
        params.pop(k, None)
    return m, p, params


def user_overrides(method: str, preset: str | None, params: dict[str, Any]) -> dict[str, Any]:
    """The parameters of ``params`` that differ from the method/preset's own (what the caller
    changed): :func:`trackaccel.estimate.process_record` gets only these, so a preset run as it
    is keeps its study interval and the model fit takes its stiffness prior from the site."""
    _, _, base = resolve_params(method if preset is None else None, preset)
    return {k: v for k, v in params.items() if k not in base or _jsonable(base[k]) != _jsonable(v)}


def error_quantiles(method: str, preset: str | None) -> tuple[float, float] | None:
    """The method's 2.5/97.5 % relative peak error quantiles from the accuracy study, if known
    (recorded in the manifest and the partition key; the rows' intervals come from
    :func:`trackaccel.estimate.process_record`, which for the model fit also folds in the fit's
    own uncertainty)."""
    for name in (preset, method):
        if name is not None and name in ERROR_STATS:
            return float(ERROR_STATS[name]["q025"]), float(ERROR_STATS[name]["q975"])
    return None


def _jsonable(v: Any) -> Any:
    return to_jsonable(v, unknown_as_str=True)


# ----------------------------------------------------------------------------------------------
# one run
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs to process one run (picklable, no catalog object)."""

    run: int
    test: int
    site: int
    speed_kmh: float
    date: str
    path: str
    sha256: str
    windows: tuple[Window, ...]
    owners: dict[str, dict[str, Any]]  # owner id -> vehicle_id, vehicle_class, kind, preset, axle load
    calibration: dict[str, Any]  # factor, source, sha256, quality, key
    method: str
    preset: str | None
    params: dict[str, Any]
    quantiles: tuple[float, float] | None
    polarity: int
    truth_path: str | None
    truth_sha256: str | None
    partition: str
    key: str
    plots_dir: str | None = None
    #: Every bogie of the run's consist placed in time (``preset``, ``axle_load_t``,
    #: ``t_centre_s`` from the record start, ``owner``): the whole-run model fit's context.
    bogies: tuple[dict[str, Any], ...] = ()
    #: Folder that recorded paths are made relative to (the project root), or None.
    base: str | None = None


#: Methods fitted once to the whole run record (one ballast stiffness for every bogie of the
#: train) instead of window by window: the accuracy study halves the error that way.
WHOLE_RUN_METHODS = ("model-fit",)


def _segments(win: Window, info: dict[str, dict[str, Any]], start: int, stop: int, fs: float,
              speed_kmh: float) -> list[tuple[VehiclePart, str, int, int]]:
    """(vehicle, bogie role, segment start, segment stop) of each vehicle of a window [samples].

    A pair window is split midway between its two bogies' expected passing times
    (:func:`bogie_times`).
    """
    parts = win.parts
    if len(parts) == 1:
        role = win.kind if parts[0].articulated is None else f"articulated {parts[0].articulated}"
        return [(parts[0], role, start, stop)]
    if len(parts) != 2:
        raise ParameterError(f"window {win.letter}: cannot split a window of {len(parts)} vehicles")
    ta, tb = bogie_times(win, info, speed_kmh)
    cut = start + int(round(0.5 * (ta + tb) * fs))
    cut = min(max(cut, start + 1), stop - 1)
    return [(parts[0], "trail", start, cut), (parts[1], "lead", cut, stop)]


def bogie_times(win: Window, info: dict[str, dict[str, Any]], speed_kmh: float) -> tuple[float, ...]:
    """Expected passing time of each bogie of a window, from the window start [s].

    The listing's window boundaries are vehicle centres (as :mod:`trackaccel.synth.recording`
    places the bogies): a vehicle's bogies pass half the bogie centres (Table 4.8) before and after
    its centre. A lead window ends at the first vehicle's centre, a trail window starts at the last
    one's; an articulated bogie sits at its window's middle.
    """
    v = float(speed_kmh) / 3.6
    dur = float(win.end_s) - float(win.start_s)
    parts = win.parts

    def half(p: VehiclePart) -> float:
        return BOGIE_CENTRES_M[info[p.short_id]["kind"]] / 2 / v

    if len(parts) == 2:
        return (half(parts[0]), dur - half(parts[1]))
    if win.kind == "lead":
        return (max(0.0, dur - half(parts[0])),)
    if win.kind == "trail":
        return (min(dur, half(parts[0])),)
    return (dur / 2,)


#: Identical samples in a row at the record's extreme value that mark clipping.
CLIP_RUN = 8


def clipped_mask(x: np.ndarray, min_run: int = CLIP_RUN, excess: float = 4.0) -> np.ndarray:
    """Samples where the record sits at its maximum or minimum code because it saturated.

    A saturated digitiser returns its limit code again and again: the extreme value is held for
    ``min_run`` samples or more (8 samples = 0.25 ms at 32 kHz) *and* occurs at least ``excess``
    times as often as the next value inward. The second test keeps a clean slow signal out: a
    quantised sine holds its peak code for a few samples too, but only about 1.4 times as often as
    the code below it (the arcsine distribution), while a clipped one piles everything beyond the
    limit onto the limit code.

    Parameters
    ----------
    x : ndarray [V]
    min_run : int
    excess : float

    Returns
    -------
    ndarray of bool
    """
    x = np.asarray(x)
    out = np.zeros(x.size, dtype=bool)
    if x.size == 0:
        return out
    for level, inward in ((x.max(), x[x < x.max()]), (x.min(), x[x > x.min()])):
        at = x == level
        n_at = int(at.sum())
        if n_at < min_run or inward.size == 0:
            continue
        nxt = inward.max() if level == x.max() else inward.min()
        if n_at < excess * max(int((x == nxt).sum()), 1):
            continue
        edges = np.diff(np.r_[0, at.astype(np.int8), 0])
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        for a, b in zip(starts, stops, strict=True):
            if b - a >= min_run:
                out[a:b] = True
    return out


def _read_truth(path: str, n: int) -> np.ndarray:
    _, disp, meta = read_truth(path)
    if disp.size != n:
        raise InputError(path, f"truth has {disp.size} samples, the recording {n}")
    units = str((meta.get("units") or {}).get("disp_m", ""))
    # early truth files stored the deflection positive down; trackaccel's convention is up
    return -np.asarray(disp, dtype=float) if "positive down" in units else np.asarray(disp, dtype=float)


def process_run(task: RunTask) -> dict[str, Any]:
    """Process every window of one run and write its partition (atomically).

    Parameters
    ----------
    task : RunTask

    Returns
    -------
    dict
        ``run``, ``file``, ``partition``, ``rows``, ``windows`` (processed), ``failed_windows``
        (one line per window that could not be used: outside the record, or the method refused
        it), ``seconds``.

    Raises
    ------
    InputError
        Unreadable recording or truth, a record not in volts, or no usable window (the message
        names the file).
    """
    t_start = time.perf_counter()
    path = task.path
    rec = read(path)
    if rec.units != "V":
        raise InputError(path, f"recording is in {rec.units}; the batch calibrates volts from the day's tone")
    bad_windows: list[str] = []  # a bad window costs that window, not the run
    windows = []
    for win in task.windows:  # every window inside the record before any work
        s, e = int(round(float(win.start_s) * rec.fs)), int(round(float(win.end_s) * rec.fs))
        if not 0 <= s < e <= rec.n:
            bad_windows.append(f"window {win.letter} ({s}:{e} samples) lies outside the record "
                               f"({rec.n} samples, {rec.n / rec.fs:.3f} s)")
        else:
            windows.append(win)
    if not windows:
        raise InputError(path, "; ".join(bad_windows))
    truth = _read_truth(task.truth_path, rec.n) if task.truth_path else None
    clipped = clipped_mask(rec.samples)
    rows: list[dict[str, Any]] = []
    plots: list[tuple[str, Any, Any, list]] = []
    traces: list[tuple[str, np.ndarray, np.ndarray]] = []
    steps: list[dict[str, Any]] = []
    factor = float(task.calibration["factor"])
    overrides = user_overrides(task.method, task.preset, task.params)
    whole = None
    if task.method in WHOLE_RUN_METHODS:  # one fit for the whole run, each window read off it
        try:
            ctx = run_record_context(task.bogies, rec.n, rec.fs, task.speed_kmh, task.site, f"catalog run {task.run}")
            whole = process_record(rec, context=ctx, method=task.method, preset=task.preset, factor=factor,
                                   polarity=task.polarity, **overrides)
        except ParameterError as err:
            raise InputError(path, f"whole-run {task.method}: {err}") from None
    for win in windows:
        s = int(round(float(win.start_s) * rec.fs))
        e = int(round(float(win.end_s) * rec.fs))
        if whole is not None:
            pres = whole
        else:
            try:
                pres = process_record(rec, method=task.method, preset=task.preset, factor=factor, window=(s, e),
                                      polarity=task.polarity, **overrides)
            except ParameterError as err:
                bad_windows.append(f"window {win.letter}: {err}")
                continue
        res = pres.result
        if not steps:  # the steps (read, scale, integrate) are the same for every window
            steps.extend(res.record.history_dicts())
            if res.fit:
                steps.append({"name": "fit_result", "params": _jsonable(res.fit)})
        d = res.record.samples
        step = max(1, (e - s) // TRACE_POINTS)
        traces.append((win.letter, res.record.time[s:e:step], 1e3 * np.asarray(d[s:e:step])))
        a, b = res.peak_region
        a, b = max(a, s), min(b, e)
        wpk = excursions(d, a, b)
        n_clip = int(clipped[s:e].sum())
        if n_clip:
            log.warning("%s: window %s has %d samples clipped at the digitiser's limits", path, win.letter, n_clip)
        segs = _segments(win, task.owners, s, e, rec.fs, task.speed_kmh)
        seg_rows = []
        for part, role, s0, s1 in segs:
            lo, hi = max(a, s0), min(b, s1)
            if hi <= lo:  # the peak region does not reach this vehicle's part
                lo, hi = s0, s1
            ex = excursions(d, lo, hi)
            v = task.owners[part.short_id]
            peak = 1e3 * ex.peak_m
            low, high = pres.interval_for(peak) or (None, None)
            true_pk = err_mm = rel = None
            if truth is not None:
                tx = excursions(truth, lo, hi)
                true_pk = 1e3 * tx.peak_m
                err_mm = peak - true_pk
                rel = err_mm / true_pk if true_pk > 0 else None
            row = {
                "run": task.run, "window": win.letter, "vehicle": part.label,
                "vehicles": win.vehicles, "vehicle_class": v["vehicle_class"], "bogie": role,
                "kind": win.kind, "speed_kmh": float(task.speed_kmh), "site": task.site,
                "test": task.test, "date": task.date, "start_sample": s, "end_sample": e,
                "segment_start": lo, "segment_end": hi,
                "calibration_factor": factor, "calibration_source": task.calibration["source"],
                "calibration_sha256": task.calibration["sha256"],
                "calibration_quality": task.calibration["quality"],
                "peak_down_mm": 1e3 * ex.down_m, "peak_up_mm": 1e3 * ex.up_m, "peak_displacement_mm": peak,
                "peak_low_mm": low, "peak_high_mm": high, "window_peak_mm": 1e3 * wpk.peak_m,
                "clipped_samples": n_clip,
                "method": task.method, "preset": task.preset,
                "params_json": json.dumps(_jsonable(task.params), sort_keys=True),
                "input_file": path, "input_sha256": task.sha256,
                "true_peak_mm": true_pk, "error_mm": err_mm, "rel_error": rel,
                "truth_file": task.truth_path,
            }
            rows.append(row)
            seg_rows.append(row)
        if task.plots_dir:
            plots.append((win.letter, res, (s, e), seg_rows))
    if not rows:
        raise InputError(path, "; ".join(bad_windows))
    _write_partition(task, rows, steps)
    _write_traces(task, traces)
    if task.plots_dir:
        for letter, res, (s, e), seg_rows in plots:
            _save_window_plot(task, letter, res, (s, e), seg_rows, truth)
    return {"run": task.run, "file": path, "partition": task.partition, "rows": len(rows),
            "windows": len(task.windows) - len(bad_windows), "failed_windows": bad_windows,
            "seconds": time.perf_counter() - t_start}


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
    import pyarrow as pa
    import pyarrow.feather as feather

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


def _plot_path(task: RunTask, letter: str) -> Path:
    return Path(task.plots_dir) / f"site={task.site}" / f"R{task.run}{letter}.png"


def window_figure(res, window: tuple[int, int], rows: list[dict[str, Any]], truth: np.ndarray | None = None,
                  title: str | None = None):
    """Displacement of one window [mm] against time [s], with each vehicle's peak and the truth.

    Parameters
    ----------
    res : DisplacementResult
    window : (int, int) [samples]
    rows : list of dict
        The window's table rows (segments and peaks).
    truth : ndarray [m], optional
        True displacement of the whole record.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure  # deferred: matplotlib only when a figure is asked for

    r = res.record
    s, e = window
    t = np.arange(s, e) / r.fs
    fig = Figure(figsize=(8.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, 1e3 * r.samples[s:e], lw=0.9, color="C0", label=f"{res.method} ({res.preset or 'custom'})")
    if truth is not None:
        ax.plot(t, 1e3 * truth[s:e], lw=0.8, color="k", ls="--", label="truth (synthetic)")
    for i, row in enumerate(rows):
        a, b = row["segment_start"], row["segment_end"]
        ax.axvspan(a / r.fs, (b - 1) / r.fs, color=("0.93" if i % 2 == 0 else "0.86"), zorder=0)
        ax.text((a + b) / 2 / r.fs, 0.02, f"{row['vehicle']} {row['peak_displacement_mm']:.2f} mm",
                transform=ax.get_xaxis_transform(), ha="center", fontsize=8)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Sleeper displacement [mm] (up +)")
    ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _save_window_plot(task, letter, res, window, rows, truth) -> None:
    fig = window_figure(res, window, rows, truth,
                        title=f"R{task.run}{letter}  site {task.site}  {task.speed_kmh:g} km/h  "
                              f"{rows[0]['vehicles'] if rows else ''}")
    with atomic_path(_plot_path(task, letter)) as tmp:
        fig.savefig(tmp, format="png", dpi=100)


# ----------------------------------------------------------------------------------------------
# the batch
# ----------------------------------------------------------------------------------------------


@dataclass
class BatchResult:
    """Summary of a batch.

    Attributes
    ----------
    processed : int
        Runs computed (and partitions written) by this call.
    skipped : int
        Runs whose partition was up to date (cached).
    failed : list of Failure
        One per file that could not be used (``item`` the file, ``reason`` the one-line error);
        :meth:`to_dict` writes each as ``{"file", "error"}``.
    results : str
        The partitioned results folder.
    csv : str or None
        The flat CSV copy.
    manifest : str
    rows : int
        Rows in the table (all partitions of this batch).
    wall_time_s : float [s]
    method, preset : str
    params : dict
    executor : str
    runs : list of int
        The runs in the table.
    reprocessed : list of dict
        ``{"run", "reason"}`` of every run computed now and why it was not reused (no partition
        yet, inputs changed, a partition changed since it was written, forced).
    """

    processed: int
    skipped: int
    failed: list[Failure]
    results: str
    csv: str | None
    manifest: str
    rows: int
    wall_time_s: float
    method: str
    preset: str | None
    params: dict[str, Any]
    executor: str
    runs: list[int] = field(default_factory=list)
    reprocessed: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["failed"] = [f.as_file_error() for f in self.failed]
        return _jsonable(d)


def _consist_info(catalog: Catalog, test: int) -> dict[str, dict[str, Any]]:
    """Short id -> what the batch records of each vehicle of the day's consist (the JSON form
    that goes into the run's key): ``vehicle_id``, ``vehicle_class``, ``kind``, ``preset``,
    ``axle_load_t``."""
    out = {}
    for row in catalog.consist(test).vehicles:
        preset, load, kind = vehicle_model(row)
        out[str(row.short_id)] = {"vehicle_id": str(row.vehicle_id),
                                  "vehicle_class": vehicle_class(str(row.vehicle_id)),
                                  "kind": kind, "preset": preset, "axle_load_t": load}
    return out


def _clean_dict(d: dict[str, Any]) -> dict[str, Any]:
    return {k: _jsonable(v) for k, v in d.items() if not k.startswith("_")}


def run_batch(
    recordings_dir: str | os.PathLike[str] = "raw/recordings",
    *,
    catalog: str | os.PathLike[str] | None = None,
    out: str | os.PathLike[str] = "results",
    method: str | None = None,
    preset: str | None = None,
    params: dict[str, Any] | None = None,
    executor: Any = "local",
    force: bool = False,
    plots: str | os.PathLike[str] | None = None,
    csv: bool = True,
    polarity: int = 1,
    gain: float | None = None,
    accelerometer_factor: float | None = None,
    windows: Iterable[str] | None = None,
    code_key: str | None = None,
    base: str | os.PathLike[str] | None = None,
) -> BatchResult:
    """Calibrate, cut and integrate every run of a recordings folder into one results table.

    Parameters
    ----------
    recordings_dir : path
        Folder of recordings (``R<run>.<ext>``), tones (``R<cal run>_tone.<ext>``) and truths.
    catalog : path, optional
        Catalog folder (default ``raw/catalog``, see :func:`trackaccel.catalog.load_catalog`).
    out : path
        Results folder: ``site=N/run=M/part.parquet``, ``_manifest.json``, ``_results.csv``,
        ``_calibrations/test=N.json``.
    method, preset : str, optional
        Integration method or preset (not both); default the registry's default preset.
    params : dict, optional
        Overrides of the method's parameters.
    executor : str or Executor
        ``local`` (process pool), ``serial``, ``dask-local`` or ``dask://HOST:PORT``.
    force : bool
        Recompute every run and calibration even when up to date.
    plots : path, optional
        Folder for one displacement figure per window (``site=N/R<run><letter>.png``).
    csv : bool
        Write the flat CSV copy ``_results.csv``.
    polarity : {1, -1}
        Sign applied to the acceleration (1: sensitive axis up, as the synthetic recordings).
    gain, accelerometer_factor : float, optional
        Calibration constants (default 1000 and the catalog's factor, 0.9987).
    windows : iterable of str, optional
        Only these window letters of every run (e.g. ``("B", "D")`` for a quick look); default
        all. A run with none of them fails.
    code_key : str, optional
        Fingerprint of the code that computes a run (the pipeline passes its stage's, the command
        that of :func:`process_run`'s modules); part of every run's key, so changed code
        recomputes the runs. Default: the trackaccel version only.
    base : path, optional
        Folder that paths in the table, the partitions' metadata, the manifest and the
        calibrations are written relative to (the project root; the pipeline passes its root),
        so that two copies of a project give byte-identical results. Default: the paths as given.

    Returns
    -------
    BatchResult
        Failures are listed, not raised: the batch goes on past a bad file.

    Raises
    ------
    InputError, ParameterError
        Only for what stops the whole batch: no recordings folder, a bad catalog, an unknown
        method or preset, a bad executor spec.

    References
    ----------
    Thesis 4.7-4.10 and Appendix 3.
    """
    t0 = time.perf_counter()
    check_spec(executor)  # every part of the request is checked before anything is written
    if polarity not in (1, -1):
        raise ParameterError(f"polarity must be 1 or -1, got {polarity!r}")
    letters = None if windows is None else tuple(sorted({str(w).strip().upper() for w in windows}))
    if letters is not None and not letters:
        raise ParameterError("windows: give at least one window letter")
    cat = load_catalog(catalog) if catalog is not None else load_catalog()
    mname, pname, mparams = resolve_method(method, preset, **(params or {}))
    quant = error_quantiles(mname, pname)
    inv = discover(recordings_dir, cat)
    out = Path(out)
    label = path_label(base)
    salt = {"trackaccel": _version(), "code": code_key}
    out.mkdir(parents=True, exist_ok=True)
    _remove_temporaries(out)
    failed: list[Failure] = [Failure(str(p), msg) for p, msg in inv.failed]
    for p, msg in inv.failed:
        log.error("%s: %s", p, msg)

    # 1. calibrate each day that has runs (cached by tone hash + parameters)
    days: dict[int, DayCalibration | str] = {}
    tests_needed = sorted({cat.test_for_run(r) for r in inv.runs})
    for test in sorted(set(tests_needed) | set(inv.tones)):
        if test not in inv.tones:
            cal_run = int(cat.test_days.filter(cat.test_days["test"] == test)["calibration_run"][0])
            days[test] = f"no calibration tone for test {test} (expected R{cal_run}_tone.<ext> in {recordings_dir})"
            continue
        tp = inv.tones[test]
        cpath = out / CALIBRATION_DIR / f"test={test}.json"
        try:
            sha = file_sha256(tp)
            cparams = calibration_params(cat, test, gain, accelerometer_factor)
            key = params_hash({"sha256": sha, "params": cparams, "version": SCHEMA_VERSION, **salt})
            dc = None if force else _cached_calibration(cpath, key)
            if dc is None or dc.source != label(tp):
                dc = calibrate_day(tp, test, cparams, sha256=sha)
                dc = DayCalibration(**{**asdict(dc), "key": key, "source": label(tp),
                                       "result": unrooted(dc.result, base)})
                atomic_write_text(cpath, json.dumps(_jsonable(asdict(dc)), indent=2, sort_keys=True) + "\n")
                write_receipt(_calibration_receipt(cpath), key, [cpath])
            days[test] = dc
        except TrackaccelError as err:
            failed.append(Failure(str(tp), str(err)))
            log.error("%s", err)
            days[test] = f"calibration of test {test} failed ({tp.name})"

    # 2. one task per run
    tasks: list[RunTask] = []
    cached: list[dict[str, Any]] = []
    reprocessed: list[dict[str, Any]] = []
    for run, path in sorted(inv.runs.items()):
        info = cat.run_info(run)
        test, site = info.test, info.site
        part = out / f"site={site}" / f"run={run}" / PARTITION_FILE
        day = days.get(test)
        if not isinstance(day, DayCalibration):
            failed.append(Failure(str(path), f"{path}: {day}"))
            log.error("%s: %s", path, day)
            _drop_partition(part)
            continue
        try:
            sha = file_sha256(path)
            tpath = inv.truths.get(run)
            tsha = file_sha256(tpath) if tpath else None
        except OSError as err:
            failed.append(Failure(str(path), f"{path}: cannot read: {err.strerror or err}"))
            continue
        wins = tuple(w for w in cat.run_windows(run) if letters is None or w.letter in letters)
        if not wins:
            msg = f"{path}: run {run} has none of the windows {', '.join(letters or ())} in the catalog"
            failed.append(Failure(str(path), msg))
            log.error("%s", msg)
            continue
        owners = _consist_info(cat, test)
        bogies: tuple[dict[str, Any], ...] = ()
        if mname in WHOLE_RUN_METHODS:
            try:
                bogies = run_bogies(cat, run)
            except TrackaccelError as err:
                failed.append(Failure(str(path), f"{path}: {err}"))
                log.error("%s: %s", path, err)
                continue
        calib = {"factor": day.factor, "source": day.source, "sha256": day.sha256, "quality": day.quality,
                 "key": day.key}
        key = params_hash({
            "version": SCHEMA_VERSION, **salt, "input": sha, "calibration": day.key, "method": mname,
            "params": _jsonable(mparams), "quantiles": quant, "polarity": polarity,
            "catalog": {"run": _clean_dict(info.to_dict()), "windows": [_clean_dict(w.to_dict()) for w in wins],
                        "owners": owners}, "truth": tsha,
            "whole_run": _jsonable(bogies) if bogies else None,
        })
        speed = info.speed_kmh
        assert speed is not None  # the catalog's checks: a run with windows is a test run, with a speed
        task = RunTask(run=run, test=test, site=site, speed_kmh=float(speed), date=str(info.date),
                       path=str(path), sha256=sha, windows=wins, owners=owners, calibration=calib,
                       method=mname, preset=pname, params=mparams, quantiles=quant, polarity=polarity,
                       truth_path=str(tpath) if tpath else None, truth_sha256=tsha, partition=str(part),
                       key=key, plots_dir=str(plots) if plots else None, bogies=bogies,
                       base=None if base is None else str(base))
        why = "forced (--force)" if force else _stale(task)
        if why is None:
            rec = read_receipt(part.parent / RECEIPT) or {}
            cached.append({"run": run, "file": str(path), "partition": str(part), "key": key,
                           "sha256": rec.get("files", {}).get(PARTITION_FILE)})
            for w in rec.get("failed_windows", []):  # a reused run still reports its bad windows
                failed.append(Failure(str(path), f"{path}: {w}"))
        else:
            if part.is_file() and "changed since" in why:
                log.warning("%s: %s; reprocessing run %d", part, why, run)
            else:
                log.info("run %d: processing (%s)", run, why)
            reprocessed.append({"run": run, "reason": why})
            tasks.append(task)

    # 3. process (in parallel), each worker writing its own partition
    done: list[dict[str, Any]] = []
    if tasks:
        with get_executor(executor) as ex:
            spec = ex.spec
            outcomes = ex.map(process_and_receipt, tasks, desc="runs", return_exceptions=True)
        for task, res in zip(tasks, outcomes, strict=True):
            if is_failure(res):
                msg = res.message if isinstance(res.error, TrackaccelError) else f"{task.path}: {res.kind}: {res.message}"
                failed.append(Failure(task.path, msg))
                log.error("%s", msg)
                _drop_partition(Path(task.partition))  # its old results no longer describe the file
            else:
                done.append({**res, "key": task.key})
                for w in res.get("failed_windows", []):  # the run's other windows are in the table
                    failed.append(Failure(task.path, f"{task.path}: {w}"))
                    log.error("%s: %s", task.path, w)
    else:
        spec = executor if isinstance(executor, str) else getattr(executor, "spec", str(executor))

    # the results folder mirrors the recordings folder: drop partitions of runs it no longer holds
    for part in sorted(out.glob(f"site=*/run=*/{PARTITION_FILE}")):
        try:
            prun = int(part.parent.name.split("=", 1)[1])
        except ValueError:
            continue
        if prun not in inv.runs:
            log.warning("%s: removed (run %d has no recording in %s)", part, prun, recordings_dir)
            part.unlink()
            (part.parent / RECEIPT).unlink(missing_ok=True)
            part.with_name(TRACES_FILE).unlink(missing_ok=True)

    # 4. manifest and flat copy (rewritten only when they change, so a rerun touches nothing)
    entries = sorted(cached + [{"run": d["run"], "file": d["file"], "partition": d["partition"], "key": d["key"],
                                "sha256": d.get("sha256")} for d in done], key=lambda d: d["run"])
    manifest = {
        "format": "trackaccel-batch", "version": SCHEMA_VERSION, "recordings": label(recordings_dir),
        "catalog": label(cat.path), "method": mname, "preset": pname, "params": _jsonable(mparams),
        "quantiles": quant, "windows": list(letters) if letters else None,
        "calibrations": {str(t): {"file": d.source, "sha256": d.sha256, "factor": d.factor, "key": d.key,
                                  "quality": d.quality}
                         for t, d in sorted(days.items()) if isinstance(d, DayCalibration)},
        "partitions": {f"site={cat.run_info(e['run']).site}/run={e['run']}": {
            "file": label(e["file"]), "key": e["key"], "sha256": e["sha256"]} for e in entries},
        "failed": [{"file": label(f.item), "error": unrooted(f.reason, base)} for f in failed],
        # the folder relative paths above (and in the table) mean, relative to this folder
        "base": None if base is None else Path(os.path.relpath(Path(base).resolve(), out.resolve())).as_posix(),
    }
    mpath = out / MANIFEST
    text = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    if not mpath.is_file() or mpath.read_text(encoding="utf-8") != text:
        atomic_write_text(mpath, text)
    nrows, csv_path = _write_csv(out, [e["partition"] for e in entries], changed=bool(done) or force) if csv else (
        _count_rows([e["partition"] for e in entries]), None)
    return BatchResult(processed=len(done), skipped=len(cached), failed=failed, results=str(out),
                       csv=str(csv_path) if csv_path else None, manifest=str(mpath), rows=nrows,
                       wall_time_s=time.perf_counter() - t0, method=mname, preset=pname,
                       params=_jsonable(mparams), executor=str(spec), runs=[e["run"] for e in entries],
                       reprocessed=reprocessed)


def _remove_temporaries(out: Path) -> None:
    """Remove the hidden temporaries a killed batch may leave (``.<name>.*.part``)."""
    for p in out.rglob(".*.part"):
        try:
            p.unlink()
            log.info("removed temporary %s left by an interrupted batch", p)
        except OSError:
            pass


def _drop_partition(part: Path) -> None:
    (part.parent / RECEIPT).unlink(missing_ok=True)
    if part.is_file():
        part.unlink()
        part.with_name(TRACES_FILE).unlink(missing_ok=True)
        log.warning("%s: removed (its input failed)", part)


def _stale(task: RunTask) -> str | None:
    """Why a run's existing partition cannot be reused (None: it can).

    Reuse needs the run's receipt to hold the run's key and every file it lists (the partition,
    its figures) to have the SHA-256 recorded when it was written. The key inside the partition's
    own metadata is not consulted: an edited partition keeps it.
    """
    part = Path(task.partition)
    if not part.is_file():
        return "no partition yet"
    receipt = part.parent / RECEIPT
    why = receipt_problem(receipt, task.key, [part, part.with_name(TRACES_FILE)])
    if why is None and task.plots_dir and (read_receipt(receipt) or {}).get("plots") != _plots_label(task):
        return "its figures were not written"
    return why


def _plots_label(task: RunTask) -> str | None:
    """The figures folder of a run as its receipt records it (relative to the partition)."""
    if not task.plots_dir:
        return None
    return Path(os.path.relpath(task.plots_dir, Path(task.partition).parent)).as_posix()


def process_and_receipt(task: RunTask) -> dict[str, Any]:
    """:func:`process_run`, then the run's receipt: its key and the SHA-256 of the partition and
    figures just written (what a later batch checks before reusing them)."""
    res = process_run(task)
    part = Path(task.partition)
    files = [part, part.with_name(TRACES_FILE)]
    if task.plots_dir:
        files += [q for q in (_plot_path(task, w.letter) for w in task.windows) if q.is_file()]
    write_receipt(part.parent / RECEIPT, task.key, files, run=task.run, plots=_plots_label(task),
                   failed_windows=list(res.get("failed_windows", [])))
    return {**res, "sha256": file_sha256(part)}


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
    _ = pl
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
        return pl.DataFrame(schema={c: pl.from_arrow(_schema().empty_table())[c].dtype for c in COLUMNS})
    df = pl.concat([pl.read_parquet(p) for p in parts], how="vertical")
    return df.sort("site", "run", "start_sample", "segment_start")


__all__ = [
    "COLUMNS", "SCHEMA_VERSION", "TRACES_FILE", "BatchResult", "DayCalibration", "Inventory", "RunTask",
    "RECEIPT", "WHOLE_RUN_METHODS", "bogie_times", "calibrate_day", "process_and_receipt", "run_bogies", "whole_run_context", "clipped_mask", "calibration_params", "discover", "error_quantiles", "partition_key",
    "partition_metadata",
    "process_run", "read_results", "recorded_path", "resolve_method", "run_batch", "window_figure",
]

"""One run of the batch: every bogie window integrated through :func:`trackaccel.estimate.process_record`,
one row per vehicle of a window, written as the run's partition.

A pair window is split between its two vehicles midway between their bogies' expected passing
times (:func:`bogie_times`); clipped samples are counted (:func:`clipped_mask`).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from trackaccel.batch.figure import _save_window_plot
from trackaccel.batch.method import WHOLE_RUN_METHODS, _jsonable, user_overrides
from trackaccel.batch.table import TRACE_POINTS, _write_partition, _write_traces
from trackaccel.bogie_plan import BOGIE_CENTRES_M
from trackaccel.catalog import VehiclePart, Window
from trackaccel.errors import InputError, ParameterError
from trackaccel.estimate.catalog_context import run_record_context
from trackaccel.estimate.process import process_record
from trackaccel.io import read
from trackaccel.signal.peaks import excursions
from trackaccel.synth.recording import read_truth

log = logging.getLogger("trackaccel")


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

"""The batch itself: :func:`run_batch` calibrates, cuts and integrates every run of a recordings
folder (in parallel), then writes the manifest and the flat CSV.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from trackaccel.batch.calibration import (
    DayCalibration,
    _cached_calibration,
    _calibration_receipt,
    calibrate_day,
    calibration_params,
)
from trackaccel.batch.discover import discover
from trackaccel.batch.method import WHOLE_RUN_METHODS, _jsonable, error_quantiles, resolve_method
from trackaccel.batch.process import RunTask
from trackaccel.batch.reuse import _drop_partition, _remove_temporaries, _stale, process_and_receipt
from trackaccel.batch.table import (
    CALIBRATION_DIR,
    MANIFEST,
    PARTITION_FILE,
    RECEIPT,
    SCHEMA_VERSION,
    TRACES_FILE,
    _count_rows,
    _version,
    _write_csv,
)
from trackaccel.bogie_plan import vehicle_model
from trackaccel.catalog import Catalog, load_catalog, vehicle_class
from trackaccel.errors import Failure, ParameterError, TrackaccelError
from trackaccel.estimate.catalog_context import run_bogies
from trackaccel.executor import check_spec, get_executor, is_failure
from trackaccel.fsutil import atomic_write_text
from trackaccel.provenance import file_sha256, params_hash, path_label, unrooted
from trackaccel.receipts import read_receipt, write_receipt

log = logging.getLogger("trackaccel")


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

"""Gather a site report's inputs from the files the pipeline's stages wrote: read, never recompute.

:func:`gather_site_inputs` returns the keyword arguments of
:func:`~trackaccel.report.build.build_site_report`. Every number and figure comes from a stage
output (:class:`StageFiles` says which file) or a file the user names; the catalog supplies only
what the thesis printed (site, log, Table 4.2, the measured tables). Nothing here reads a recording,
calibrates a tone, integrates, fits or reruns a damping analysis:

* ``calibrations``: each calibrate-stage JSON (:meth:`CalibrationResult.save_json`, its gain and
  accelerometer factor from its recorded ``parameters``) and each day calibration a batch wrote
  (``<batch>/_calibrations/test=N.json``); the tone figure is the PNG the stage wrote beside it.
  Table 4.2's printed row for a test day with neither;
* ``runs``: the process stage's results table (one row per record) with the displacement record it
  wrote (``displacement/<record>.parquet``) as the trace, and the batch's results table with the
  traces it wrote beside each partition (``site=N/run=M/_traces.arrow``);
* ``damping``: the damping stage's estimates (``damping.json``: series, k, m, c);
* ``stats``: the stats stage's table (``site_statistics.parquet``), with the observations and the
  Table 4.3 comparison it wrote beside it;
* ``fit``: ``trackaccel fit`` TOML or JSON (the fit stage's ``siteN.json``);
* ``settlement``: ``trackaccel settlement --json`` output (the settlement stage's JSON).

An output a section needs that is not given is named in ``missing`` (section key -> one line) and
the section says so; a given file that cannot be read is an :class:`~trackaccel.errors.InputError`
naming it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from trackaccel.errors import InputError, TrackaccelError
from trackaccel.report.document import display_path
from trackaccel.report.inputs import DampingEstimate, RunResult, SiteStats, ToneCalibration
from trackaccel.report.outputs import StageFiles, find_stage_outputs, stage_files_from_values
from trackaccel.signal.damping import DampingFit, DampingResult, SeriesDecrement

log = logging.getLogger("trackaccel")

_RUN_RE = re.compile(r"^[Rr](\d{2,3})(?!\d)")
RECORD_SUFFIXES = (".txt", ".dat", ".asc", ".csv", ".tsv", ".mat", ".parquet", ".pq")
#: Files of a batch results folder the report reads (see trackaccel.batch).
BATCH_CALIBRATIONS, BATCH_PARTITION, BATCH_TRACES = "_calibrations", "part.parquet", "_traces.arrow"
#: Most points of a displacement trace drawn (enough for a plot, a small PNG).
TRACE_POINTS = 4000


def _run_of(path: Path | str) -> int | None:
    m = _RUN_RE.match(Path(path).name)
    return int(m.group(1)) if m else None


# ----------------------------------------------------------------------------------------------
# small readers
# ----------------------------------------------------------------------------------------------
def _json(path: Path, what: str) -> Any:
    if not path.is_file():
        raise InputError(path, f"{what} not found")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(path, f"not a readable {what} (JSON): {exc}") from None


def _table(path: Path, what: str) -> pl.DataFrame:
    if not path.is_file():
        raise InputError(path, f"{what} not found")
    try:
        if path.suffix.lower() == ".csv":
            return pl.read_csv(path, infer_schema_length=None)
        return pl.read_ipc(path) if path.suffix.lower() == ".arrow" else pl.read_parquet(path)
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise InputError(path, f"not a readable {what}: {exc}") from None


def table_provenance(path: Path) -> dict[str, Any]:
    """The provenance a stage wrote into a Parquet table's metadata (``trackaccel`` key), or {}."""
    import pyarrow.parquet as pq

    if path.suffix.lower() not in (".parquet", ".pq") or not path.is_file():
        return {}
    try:
        md = pq.read_schema(path).metadata or {}
        return json.loads(md.get(b"trackaccel", b"{}"))
    except (OSError, ValueError, Exception):  # noqa: BLE001 - any unreadable metadata: no provenance
        return {}


def _float_or_none(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _quality(q: Any) -> str:
    return {"good": "ok", "poor": "warning"}.get(str(q), str(q))


def _beside_png(path: Path) -> str:
    png = path.with_suffix(".png")
    return str(png) if png.is_file() else ""


# ----------------------------------------------------------------------------------------------
# calibration
# ----------------------------------------------------------------------------------------------
def _tone_calibration(result: Mapping[str, Any], *, test: int, run: int, date: str, factor: float, quality: Any,
                      source: str, origin: str, tone: Mapping[str, Any], figure: str) -> ToneCalibration:
    """A ToneCalibration from a saved calibration result (``CalibrationResult.to_dict``): its peak
    voltages, reasons and tone frequency, its gain and accelerometer factor from the ``parameters``
    it recorded (with ``tone``, what the file says of the tone record, added to them)."""
    params = dict(result.get("parameters") or {})
    return ToneCalibration(
        test=test, run=run, date=date, channel=None,
        factor=factor, positive_peak_v=float(result["positive_peak_v"]),
        negative_peak_v=float(result["negative_peak_v"]),
        accelerometer_factor=_float_or_none(params.get("accelerometer_factor")),
        gain=_float_or_none(params.get("gain")), quality=_quality(quality),
        reasons=tuple(result.get("reasons") or ()), tone_frequency_hz=_float_or_none(result.get("tone_frequency_hz")),
        source=source, origin=origin, params={**params, **tone}, figure=figure,
    )


def stage_calibrations(files: tuple[Path, ...], catalog: Any, site: int) -> list[ToneCalibration]:
    """The calibrate-stage JSONs whose tone is a calibration run of ``site``, as ToneCalibrations.

    The run is read from the tone's file name (``R85_tone.txt`` -> run 85); gain, accelerometer
    factor and tone peak are the ``parameters`` the stage recorded.
    """
    out = []
    for f in files:
        d = _json(Path(f), "calibration file")
        if not isinstance(d, dict) or "calibration_factor" not in d:
            raise InputError(f, "no 'calibration_factor' key (not written by the calibrate stage?)")
        run = _run_of(Path(str(d.get("source") or "")).name) or _run_of(Path(f).name)
        if run is None:
            raise InputError(f, f"cannot tell the run of the tone {d.get('source')!r} (expected R<run>...)")
        try:
            info = catalog.run_info(run)
        except TrackaccelError:
            raise InputError(f, f"run {run} of the tone is not in the catalog's log") from None
        if info.site != site:
            continue
        out.append(_tone_calibration(
            d, test=info.test, run=run, date=str(info.date), factor=float(d["calibration_factor"]),
            quality=d.get("quality"), source=display_path(f), origin="calibrate stage",
            tone={"tone": d.get("source")}, figure=_beside_png(Path(f)),
        ))
    return out


def batch_calibrations(batch: str | os.PathLike[str], catalog: Any, site: int) -> list[ToneCalibration]:
    """The day calibrations a batch wrote (``<batch>/_calibrations/test=N.json``) for ``site``'s
    test days, with the tone figure beside each (``test=N.png``) when the stage drew one."""
    from trackaccel.report.sections import tests_for_site

    out = []
    for t in tests_for_site(catalog, site):
        p = Path(batch) / BATCH_CALIBRATIONS / f"test={t}.json"
        if not p.is_file():
            continue
        d = _json(p, "batch calibration file")
        try:
            r = d["result"]
            day = catalog.test_days.filter(pl.col("test") == t).row(0, named=True)
            out.append(_tone_calibration(
                r, test=t, run=int(day["calibration_run"]), date=str(day["date"]), factor=float(d["factor"]),
                quality=d.get("quality"), source=display_path(p), origin="batch (tone record)",
                tone={"tone": display_path(str(d.get("source") or "")), "tone_sha256": d.get("sha256")},
                figure=_beside_png(p),
            ))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(p, f"not a batch calibration file: {exc}") from None
    return out


# ----------------------------------------------------------------------------------------------
# runs
# ----------------------------------------------------------------------------------------------
def _decimate(t: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, d.size // TRACE_POINTS)
    return t[::step], d[::step]


def process_runs(table: Path, displacement: Path | None, catalog: Any, site: int) -> tuple[list[RunResult], list[str]]:
    """The process stage's rows of ``site`` as RunResults, each with the displacement record the
    stage wrote as its trace; and one-line notes (a row whose record is missing)."""
    from trackaccel.io import read

    df = _table(table, "process results table")
    for col in ("record", "run", "peak_down_mm", "peak_up_mm", "peak_displacement_mm"):
        if col not in df.columns:
            raise InputError(table, f"no column {col!r} (not the process stage's results table?)", field=col)
    out, notes = [], []
    for r in df.iter_rows(named=True):
        run = r["run"] if r["run"] is not None else _run_of(str(r["record"]))  # a .mat record names no run
        if run is None:
            notes.append(f"{display_path(table)}: record {r['record']}: no run (in the table or the name)")
            continue
        try:
            info = catalog.run_info(int(run))
        except TrackaccelError:
            notes.append(f"{display_path(table)}: record {r['record']} of run {run}: run not in the catalog's log")
            continue
        if int(r.get("site") or info.site) != site:
            continue
        t = d = None
        letter, truth, synthetic, vehicles = None, None, False, str(r.get("vehicle") or "")
        rec_path = displacement / f"{r['record']}.parquet" if displacement is not None else None
        if rec_path is not None and rec_path.is_file():
            rec = read(rec_path)
            t, d = _decimate(np.asarray(rec.time), 1e3 * np.asarray(rec.samples))
            extra = rec.meta.extra or {}
            letter = extra.get("letter")
            truth = _float_or_none(extra.get("truth_peak_down_mm"))
            synthetic = bool(extra.get("synthetic", False))
        else:
            notes.append(f"R{run} {r['record']}: no displacement record "
                         f"{display_path(rec_path) if rec_path else '(no displacement folder given)'}: not plotted")
        if letter:
            try:
                w = [x for x in catalog.run_windows(int(run)) if x.letter == letter]
                vehicles = w[0].vehicles if w else vehicles
            except TrackaccelError:
                pass
        ch = r.get("channel")
        position = str((getattr(info, f"channel{ch}_position") if ch in (15, 16) else None) or r.get("position") or "")
        try:
            params = json.loads(r.get("parameters") or "{}")
        except ValueError:
            params = {}
        out.append(RunResult(
            run=int(run), window=letter, vehicles=vehicles, speed_kmh=_float_or_none(r.get("speed_kmh"))
            if r.get("speed_kmh") is not None else info.speed_kmh,
            channel=ch, position=position, peak_down_mm=float(r["peak_down_mm"]), peak_up_mm=float(r["peak_up_mm"]),
            peak_displacement_mm=float(r["peak_displacement_mm"]),
            calibration_factor=_float_or_none(r.get("calibration_factor")),
            method=f"{r.get('method')} ({r.get('preset') or 'custom'})",
            params={"method": r.get("method"), "preset": r.get("preset"),
                    "factor_from": r.get("calibration_source"), "record": r.get("source"), **params},
            time_s=t, displacement_mm=d, source=display_path(table), synthetic=synthetic, truth_peak_mm=truth,
        ))
    return out, notes


def _batch_traces(part: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    tp = part.with_name(BATCH_TRACES)
    if not tp.is_file():
        return {}
    df = _table(tp, "batch traces file")
    return {str(w): (g["time_s"].to_numpy(), g["displacement_mm"].to_numpy())
            for (w,), g in df.group_by(["window"], maintain_order=True)}


def batch_runs(batch: str | os.PathLike[str], catalog: Any, site: int) -> tuple[list[RunResult], list[str]]:
    """The batch results table's rows of ``site`` (one per vehicle of a window) as RunResults; the
    first row of each window gets the window's trace the batch wrote (``_traces.arrow``)."""
    root = Path(batch)
    out: list[RunResult] = []
    notes: list[str] = []
    for part in sorted(root.glob(f"site={site}/run=*/{BATCH_PARTITION}")):
        df = _table(part, "batch partition").sort("start_sample", "segment_start")
        traces = _batch_traces(part)
        if not traces:
            notes.append(f"{display_path(part)}: no _traces.arrow beside it (a batch older than the traces): "
                         "its windows are not plotted")
        traced: set[str] = set()
        for r in df.iter_rows(named=True):
            info = catalog.run_info(int(r["run"]))
            try:
                params = json.loads(r.get("params_json") or "{}")
            except ValueError:
                params = {}
            w = str(r["window"])
            t = d = None
            if w not in traced and w in traces:
                traced.add(w)
                t, d = traces[w]
            lo, hi = r.get("peak_low_mm"), r.get("peak_high_mm")
            out.append(RunResult(
                run=int(r["run"]), window=w, vehicles=str(r.get("vehicle") or r.get("vehicles") or ""),
                speed_kmh=r.get("speed_kmh"), channel=16, position=str(info.channel16_position or ""),
                peak_down_mm=float(r["peak_down_mm"]), peak_up_mm=float(r["peak_up_mm"]),
                peak_displacement_mm=float(r["peak_displacement_mm"]),
                calibration_factor=_float_or_none(r.get("calibration_factor")),
                method=f"{r.get('method')} ({r.get('preset') or 'custom'})",
                params={"method": r.get("method"), "preset": r.get("preset"),
                        "recording": display_path(str(r.get("input_file") or "")), **params},
                time_s=t, displacement_mm=d,
                ci95_mm=(float(lo), float(hi)) if lo is not None and hi is not None else None,
                source=display_path(part),
                synthetic=r.get("true_peak_mm") is not None, truth_peak_mm=_float_or_none(r.get("true_peak_mm")),
            ))
    return out, notes


def site_record_files(records: str | os.PathLike[str], catalog: Any, site: int) -> list[Path]:
    """Record files in ``records`` (not recursive) whose name starts with a run of ``site`` (``R97Z.txt``).

    Synthetic truth files (``R97Z.truth.parquet``) beside the records are not records: left out.
    """
    folder = Path(records)
    if not folder.is_dir():
        return []
    site_runs = set(catalog.runs.filter(pl.col("site") == site)["run"].to_list())
    return [p for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.lower().endswith(".truth.parquet")
            and p.suffix.lower() in RECORD_SUFFIXES and _run_of(p) in site_runs]


# ----------------------------------------------------------------------------------------------
# damping, statistics, fit, settlement
# ----------------------------------------------------------------------------------------------
def damping_result_from_dict(d: Mapping[str, Any]) -> DampingResult:
    """A :class:`DampingResult` from its ``to_dict()`` (the damping stage's JSON); the peak
    positions of a record analysis are not carried (the report draws no record)."""
    series = tuple(SeriesDecrement(sign=s["series"], x0=float(s["x0"]), xn=float(s["xn"]), n_cycles=int(s["n_cycles"]),
                                   log_decrement=float(s["log_decrement"]), damping_ratio=float(s["damping_ratio"]),
                                   thesis_decrement=float(s["thesis_decrement"])) for s in d.get("series") or ())
    f = d.get("fit")
    fit = None if not f else DampingFit(
        amplitude=f["amplitude"], decay_rate=f["decay_rate_per_s"], frequency_hz=f["frequency_hz"], phase=f["phase_rad"],
        offset=f["offset"], damping_ratio=f["damping_ratio"], damping_ratio_sd=f["damping_ratio_sd"],
        frequency_sd_hz=f["frequency_sd_hz"], decay_rate_sd=f["decay_rate_sd_per_s"], rms_residual=f["rms_residual"],
        n_samples=int(f["n_samples"]))
    return DampingResult(
        log_decrement=float(d["log_decrement"]), damping_ratio=float(d["damping_ratio"]),
        thesis_decrement=float(d["thesis_decrement"]), frequency_hz=_float_or_none(d.get("frequency_hz")),
        n_cycles=int(d["n_cycles"]), frequency_from_peaks_hz=_float_or_none(d.get("frequency_from_peaks_hz")),
        series=series, fit=fit, equivalent_damping_n_s_per_m=_float_or_none(d.get("equivalent_damping_n_s_per_m")),
        k_n_per_m=_float_or_none(d.get("k_n_per_m")), m_kg=_float_or_none(d.get("m_kg")),
        method=str(d.get("method") or "peaks"), params=dict(d.get("params") or {}),
    )


def stage_damping(path: Path, site: int) -> list[DampingEstimate]:
    """The damping stage's estimates of ``site`` (``damping.json``; a table path finds the JSON beside it)."""
    p = Path(path)
    if p.suffix.lower() != ".json":
        p = p.with_suffix(".json")
    d = _json(p, "damping estimates file (the damping stage's JSON)")
    try:
        return [DampingEstimate(label=str(e["source"]), run=int(e["run"]), result=damping_result_from_dict(e["result"]),
                                source=display_path(p))
                for e in d["estimates"] if int(e["site"]) == site]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(p, f"not the damping stage's JSON: {exc}") from None


def stage_stats(path: Path, catalog: Any, site: int) -> SiteStats:
    """The stats stage's rows of ``site`` with the observations and the Table 4.3 comparison it
    wrote beside them (``observations``, ``table_4_3_comparison``; each optional)."""
    from trackaccel.stats import cork_block_maxima

    p = Path(path)
    if p.is_dir():
        p = p / "site_statistics.parquet"
    df = _table(p, "site statistics table (the stats stage's)")
    for col in ("site", "vehicle_class", "at_speed_mm"):
        if col not in df.columns:
            raise InputError(p, f"no column {col!r}: not a site statistics table (make one with the stats stage or "
                             "'trackaccel stats --out'; the report reads statistics, it does not compute them)",
                             field=col)
    suffix = p.suffix

    def beside(name: str) -> pl.DataFrame | None:
        q = p.with_name(name + suffix)
        return _table(q, name) if q.is_file() else None

    obs = beside("observations")
    comp = beside("table_4_3_comparison")
    meta = table_provenance(p)
    prm = meta.get("parameters") or {}
    how = ", ".join(f"{k} {prm[k]}" for k in ("source", "model", "unit", "reference_speed_kmh") if k in prm)
    return SiteStats(
        rows=df.filter(pl.col("site") == site),
        observations=None if obs is None else obs.filter(pl.col("site") == site),
        comparison=comp, cork=cork_block_maxima(catalog, site),
        source=f"{display_path(p)} (stats stage: {meta.get('source') or 'source not recorded'}"
               + (f"; {how}" if how else "") + ")",
    )


def _load_optional(path: str | os.PathLike[str] | None, what: str) -> tuple[dict[str, Any] | None, str]:
    if path is None:
        return None, ""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, f"{what} file not found")
    try:
        if p.suffix.lower() == ".toml":
            d = tomllib.loads(p.read_text(encoding="utf-8"))
            d = d.get("fit", d) if what == "fit" else d
        else:
            d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(p, f"not a readable {what} file: {exc}") from None
    if not isinstance(d, dict):
        raise InputError(p, f"{what} file does not hold a table/object")
    return d, display_path(p)


# ----------------------------------------------------------------------------------------------
# the whole site
# ----------------------------------------------------------------------------------------------
@dataclass
class _Gathered:
    skipped: list[str] = field(default_factory=list)
    missing: dict[str, str] = field(default_factory=dict)


def gather_site_inputs(
    site: int,
    *,
    catalog: str | os.PathLike[str] | Any = "raw/catalog",
    records: str | os.PathLike[str] | None = "raw/records",
    results_table: str | os.PathLike[str] | None = None,
    fit: str | os.PathLike[str] | None = None,
    settlement: str | os.PathLike[str] | None = None,
    with_stats: bool = True,
    batch: str | os.PathLike[str] | None = None,
    outputs: str | os.PathLike[str] | StageFiles | None = None,
    calibration: tuple[str | os.PathLike[str], ...] | list[Any] = (),
    process: str | os.PathLike[str] | None = None,
    displacement: str | os.PathLike[str] | None = None,
    damping: str | os.PathLike[str] | None = None,
    stats: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """The inputs of :func:`~trackaccel.report.build.build_site_report` for ``site``, read from
    stage outputs (never recomputed).

    Parameters
    ----------
    site : int
    catalog : path or Catalog
        The catalog folder (default ``raw/catalog``) or a loaded catalog.
    records : path, optional
        Folder of records: only to name the site's records that no given output covers (the
        report does not process them).
    results_table : path, optional
        Kept for old callers: a site statistics table, as ``stats``.
    fit, settlement : path, optional
        ``trackaccel fit`` TOML/JSON and ``trackaccel settlement --json`` output of this site.
    with_stats : bool
        Include the statistics section.
    batch : path, optional
        A ``trackaccel batch`` output folder (results, day calibrations, traces).
    outputs : path or StageFiles, optional
        A pipeline output folder (:func:`find_stage_outputs`) or the files themselves; the other
        arguments override what it holds.
    calibration : sequence of path
        Calibrate-stage JSONs.
    process, displacement : path, optional
        The process stage's results table and its displacement folder (default: ``displacement/``
        beside the table).
    damping, stats : path, optional
        The damping stage's JSON (or table) and the stats stage's table (or folder).

    Returns
    -------
    dict
        ``catalog``, ``calibrations``, ``runs``, ``damping``, ``stats``, ``fit``, ``settlement``,
        ``fit_source``, ``settlement_source``, ``skipped`` (one-line notes), ``missing`` (section
        key -> the output it lacks), ``stage_files`` (the :class:`StageFiles` read).
    """
    from trackaccel.catalog import Catalog, load_catalog
    from trackaccel.report.sections import thesis_calibrations

    cat = catalog if isinstance(catalog, Catalog) else load_catalog(catalog)
    if isinstance(outputs, StageFiles):
        base = outputs
    elif outputs is not None:
        base = find_stage_outputs(outputs)
    else:
        base = StageFiles(origin="command line")
    proc = Path(process) if process is not None else None
    files = base.merged(
        calibration=tuple(Path(c) for c in calibration), process=proc,
        displacement=Path(displacement) if displacement is not None else (proc.parent / "displacement" if proc else None),
        batch=Path(batch) if batch is not None else None, damping=Path(damping) if damping is not None else None,
        stats=Path(stats) if stats is not None else (Path(results_table) if results_table is not None else None),
        fit=str(fit) if fit is not None else None, settlement=str(settlement) if settlement is not None else None,
    )
    g = _Gathered()
    if files.batch is not None and not files.batch.is_dir():
        raise InputError(files.batch, "batch results folder not found")

    # calibration: the stages' own results, Table 4.2 for the days they do not cover
    tones = stage_calibrations(files.calibration, cat, site)
    if files.batch is not None:  # both shown when both calibrated a day: each stage's runs used its own
        tones += batch_calibrations(files.batch, cat, site)
    if not files.calibration and files.batch is None:
        g.missing["calibration"] = ("no calibration output given (a calibrate stage's JSON or a batch's "
                                    "_calibrations/): only Table 4.2's printed factors are shown")
    covered = {c.test for c in tones}
    calibrations = tones + [c for c in thesis_calibrations(site, cat) if c.test not in covered]

    # runs: the process stage's table and the batch's
    runs: list[RunResult] = []
    if files.process is not None:
        rs, notes = process_runs(files.process, files.displacement, cat, site)
        runs += rs
        g.skipped += notes
    if files.batch is not None:
        rs, notes = batch_runs(files.batch, cat, site)
        runs += rs
        g.skipped += notes
    if files.process is None and files.batch is None:
        g.missing["runs"] = "no processing output given (the process stage's results table or a batch folder)"
    if records is not None:
        shown = {Path(str(r.params.get("record") or "")).name for r in runs}
        shown |= {Path(str(r.params.get("recording") or "")).name for r in runs}
        for p in site_record_files(records, cat, site):
            if p.name not in shown and _run_of(p) not in {c.run for c in tones}:
                g.skipped.append(f"{display_path(p)}: no processing output of this record was given "
                                 "(the report reads the process or batch stage's results; it does not process records)")

    # damping, statistics, fit, settlement
    damping_est: list[DampingEstimate] = []
    if files.damping is not None:
        damping_est = stage_damping(files.damping, site)
    else:
        g.missing["damping"] = "no damping output given (the damping stage's damping.json)"
    site_stats = None
    if with_stats:
        if files.stats is not None:
            site_stats = stage_stats(files.stats, cat, site)
        else:
            g.missing["stats"] = "no statistics output given (the stats stage's site_statistics.parquet)"
    fit_d, fit_src = _load_optional(files.for_site("fit", site), "fit")
    st_d, st_src = _load_optional(files.for_site("settlement", site), "settlement")
    if files.fit is not None and fit_d is None:
        g.missing["fit"] = f"the fit output holds no fit of site {site}"
    if files.settlement is not None and st_d is None:
        g.missing["settlement"] = f"the settlement output holds no study of site {site}"
    return {
        "catalog": cat,
        "calibrations": calibrations,
        "runs": runs,
        "damping": damping_est,
        "stats": site_stats,
        "fit": fit_d,
        "settlement": st_d,
        "fit_source": fit_src,
        "settlement_source": st_src,
        "skipped": g.skipped,
        "missing": g.missing,
        "stage_files": files,
    }


def site_stats(cat: Any, site: int, results_table: str | os.PathLike[str] | None = None) -> SiteStats:
    """Site statistics of ``site`` computed now, from the measured table (or a results table).

    A convenience for callers without a stats stage output (e.g. to try the statistics section);
    :func:`gather_site_inputs` never calls it: a report reads the stats stage's table
    (:func:`stage_stats`).
    """
    from trackaccel.stats import (
        compare_with_table_4_3,
        cork_block_maxima,
        load_observations,
        site_statistics,
    )

    source: Any = cat if results_table is None else results_table
    rows = site_statistics(source)
    obs, src = load_observations(source)
    return SiteStats(
        rows=rows.filter(pl.col("site") == site),
        observations=obs.filter(pl.col("site") == site),
        comparison=compare_with_table_4_3(rows, cat),
        cork=cork_block_maxima(cat, site),
        source=f"{src} (unit of observation: per-run maximum of each class)",
    )


__all__ = [
    "StageFiles", "batch_calibrations", "batch_runs", "damping_result_from_dict", "find_stage_outputs",
    "gather_site_inputs", "process_runs", "site_record_files", "site_stats", "stage_calibrations", "stage_damping",
    "stage_files_from_values", "stage_stats", "table_provenance",
]

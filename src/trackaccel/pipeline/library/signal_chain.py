"""Stages ingest, calibrate and process: the signal chain of thesis 4.7-4.9."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

from trackaccel.errors import Failure
from trackaccel.estimate import process_record, user_context
from trackaccel.pipeline.library._common import _stage_meta, write_table
from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# ingest (thesis 4.7): records in any format -> the canonical Parquet store
# ----------------------------------------------------------------------------------------------
_INGEST_PARAMS = {
    "inputs": Param("glob", ["raw/records/*.txt", "raw/records/*.mat"], "record files (CTRAN text, .mat, CSV, Parquet)"),
    "fs": Param("float", None, "sample rate [Hz] for files without a time column (default 32000)", min=1e-9),
    "store": Param("str", "store", "folder for the Parquet records, under the output folder"),
}


def _ingest_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    return ctx.glob(params["inputs"], what="record files")


def ingest_one(job: dict[str, Any]) -> dict[str, Any]:
    """Read one record file and write it as canonical Parquet (a worker of the ingest stage).

    Parameters
    ----------
    job : dict
        ``path`` (input file), ``target`` (Parquet path), ``fs`` (Hz or None), ``name`` (how the
        input is named in the history: relative to the pipeline root).

    Returns
    -------
    dict
        ``source``, ``parquet``, ``format``, ``n_samples``, ``fs_hz``, ``units``, ``run``, ``site``.
    """
    from trackaccel.io import detect_format, read, write_parquet

    fmt = detect_format(job["path"])
    rec = read(job["path"], fs=job["fs"], format=fmt)
    rec = rec.with_step(rec.samples, "ingest", {"source": job["name"], "format": fmt})
    if rec.meta.source == str(job["path"]):
        # the reader named the file it was given (the checkout's absolute path): the store records
        # it as the project names it, relative to the root, so two copies of a project agree; a
        # source the file's own header stores is kept
        rec = dataclasses.replace(rec, meta=rec.meta.replace(source=job["name"]))
    write_parquet(rec, job["target"])
    return {"source": job["name"], "parquet": job["target"], "format": fmt, "n_samples": rec.n,
            "fs_hz": rec.fs, "units": rec.units, "run": rec.meta.run, "site": rec.meta.site}


def _ingest_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.errors import InputError

    files = _ingest_inputs(params, ctx)
    store = ctx.output(params["store"])
    jobs: list[Any] = []
    failures: list[Failure] = []
    seen: dict[Path, str] = {}
    for f in files:
        target = store / (f.stem + ".parquet")
        if target in seen:
            failures.append(Failure(ctx.rel(f), str(InputError(ctx.rel(f), f"same store name as {seen[target]} ({target.name})"))))
            continue
        seen[target] = ctx.rel(f)
        jobs.append({"path": str(f), "target": str(target), "fs": params["fs"], "name": ctx.rel(f)})
    outs = ctx.map(ingest_one, jobs, desc="records")
    records, written = [], []
    for job, out in zip(jobs, outs, strict=True):
        if not out and not isinstance(out, dict):
            failures.append(Failure(job["name"], out.message))
            continue
        written.append(Path(out["parquet"]))
        records.append({**out, "parquet": ctx.rel(out["parquet"])})
    if not records:
        raise ctx.all_failed("no record could be read", failures)
    return StageOutput(files=written, values={"records": records}, failures=failures)


register(
    Stage(
        name="ingest",
        summary="Read records (CTRAN text, .mat v4/v5, CSV, Parquet) into the canonical Parquet store (thesis 4.7)",
        params=_INGEST_PARAMS,
        run=_ingest_run,
        inputs=_ingest_inputs,
    )
)


# ----------------------------------------------------------------------------------------------
# calibrate (thesis 4.8, Table 4.2): the factor from the 1 V RMS tone
# ----------------------------------------------------------------------------------------------
_CALIBRATE_PARAMS = {
    "tone": Param("str", "*_tone*", "file-name pattern (fnmatch) picking the tone record among the ingested ones"),
    "gain": Param("float", 1000.0, "amplifier gain [-] (thesis 1000)", min=1e-12),
    "accelerometer_factor": Param("float", 0.9987, "manufacturer's accelerometer factor [-] (thesis 0.9987, Table 4.2)", min=1e-12),
    "tone_peak_v": Param("float", 1.414, "peak of the transmitted tone [V] (1 V RMS)", min=1e-12),
    "expected_hz": Param("float", None, "expected tone frequency [Hz]; >5 % off makes the quality poor", min=1e-9),
    "plot": Param("bool", True, "write the tone figure (PNG) beside the calibration JSON"),
    "folder": Param("str", "calibration", "folder under the output folder"),
}


def _tone_matches(records: list[dict[str, Any]], pattern: str) -> list[dict[str, Any]]:
    import fnmatch

    return [r for r in records if fnmatch.fnmatch(Path(r["source"]).name, pattern)]


def _calibrate_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.errors import InputError, QualityError
    from trackaccel.io import read
    from trackaccel.io.calibration import save_calibration
    from trackaccel.signal.calibrate import calibrate

    records = ctx.need("ingest").values["records"]
    tones = _tone_matches(records, params["tone"])
    if len(tones) != 1:
        names = ", ".join(Path(r["source"]).name for r in records)
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': tone pattern {params['tone']!r} matches "
                         f"{len(tones)} of the ingested records ({names}); it must match exactly one")
    tone = tones[0]
    rec = read(ctx.path(tone["parquet"]))
    res = calibrate(rec, gain=params["gain"], accelerometer_factor=params["accelerometer_factor"],
                    tone_peak_v=params["tone_peak_v"], expected_hz=params["expected_hz"])
    if res.quality == "failed":
        raise QualityError(f"{tone['source']}: calibration tone {'; '.join(res.reasons)}")
    folder = ctx.output(params["folder"])
    stem = Path(tone["source"]).stem
    files = [save_calibration(res, folder / f"{stem}.json")]
    if params["plot"]:
        import matplotlib.pyplot as plt

        from trackaccel.plots.signal import calibration_figure, save_figure

        fig = calibration_figure(rec, res)
        files.append(save_figure(fig, folder / f"{stem}.png"))
        plt.close(fig)
    return StageOutput(
        files=files,
        values={"factor": res.calibration_factor, "tone": tone["source"], "quality": res.quality,
                "reasons": list(res.reasons), "calibration_json": ctx.rel(files[0]),
                "positive_peak_v": res.positive_peak_v, "negative_peak_v": res.negative_peak_v,
                "tone_frequency_hz": res.tone_frequency_hz},
    )


register(
    Stage(
        name="calibrate",
        summary="Calibration factor [m/s^2 per V] from the 1 V RMS tone record (thesis 4.8, Table 4.2)",
        params=_CALIBRATE_PARAMS,
        run=_calibrate_run,
        needs=("ingest",),
    )
)


# ----------------------------------------------------------------------------------------------
# process (thesis 4.9): displacement by FFT double integration, plot, results table
# ----------------------------------------------------------------------------------------------
_PROCESS_PARAMS = {
    "records": Param("str", "*", "file-name pattern (fnmatch) of the ingested records to process (tones are skipped)"),
    "factor": Param("float", None, "calibration factor [m/s^2 per V]; default: the calibrate stage's", min=1e-12),
    "preset": Param("str", None, "parameter preset (thesis, time-domain, fft-5hz, model-fit ...); default: as trackaccel.estimate.process_record chooses (the context-free route without context)"),
    "method": Param("str", None, "integration method (fft, time, ...); default the preset's"),
    "highpass_hz": Param("float", None, "high-pass corner [Hz]; 0 = off (thesis 15)", min=0),
    "taper": Param("int", None, "Hann taper length [samples] split over both ends (thesis 2000)", min=0),
    "pad": Param("int", None, "minimum zeros each side [samples] before the power-of-two FFT (default 2000)", min=0),
    "polarity": Param("int", 1, "-1 if the accelerometer's positive axis points down", choices=(1, -1)),
    "sensor_highpass": Param("str", None, "the sensor/amplifier's own roll-off HZ[:ORDER] (default 1:2; 0 = none)"),
    "plots": Param("bool", True, "write the displacement graph (thesis Fig 4.19) per record"),
    "stage_plots": Param("bool", False, "also write the stage figure (raw, acceleration, window, spectrum, displacement)"),
    "output": Param("str", "results", "base name of the results table (.parquet and .csv) under the output folder"),
    "figures": Param("str", "figures", "folder for the figures, under the output folder"),
    "displacement": Param("str", "displacement", "folder for the displacement records [m] (Parquet, with history)"),
}


def process_one(job: dict[str, Any]) -> dict[str, Any]:
    """Displacement of one ingested record: Parquet record [m], figures, one results row.

    A worker of the process stage (module level, so process pools and Dask can run it).

    Parameters
    ----------
    job : dict
        ``parquet`` (the ingested record), ``source`` (its original file), ``factor``
        [m/s^2 per V] or None, ``method``, ``preset``, ``overrides`` (method parameters),
        ``polarity``, ``plot``/``stages_plot``/``out`` paths (or None).

    Returns
    -------
    dict
        ``row`` (the results-table row) and ``files`` (paths written).

    References
    ----------
    Thesis 4.9 (FFTINT listing) and Figure 4.19.
    """
    import matplotlib.pyplot as plt

    from trackaccel.io import read, write_parquet

    rec = read(job["parquet"])
    factor = job["factor"] if rec.units == "V" else None
    ctx = user_context(sensor_highpass=job.get("sensor_highpass"))
    pres = process_record(rec, context=ctx, method=job["method"], preset=job["preset"], factor=factor,
                          polarity=job["polarity"], keep_stages=bool(job["stages_plot"]), **job["overrides"])
    res = pres.result
    files = []
    if job["out"]:
        files.append(str(write_parquet(res.record, job["out"])))
    if job["plot"]:
        from trackaccel.plots.signal import displacement_figure, save_figure

        fig = displacement_figure(res)
        files.append(str(save_figure(fig, job["plot"])))
        plt.close(fig)
    if job["stages_plot"]:
        from trackaccel.plots.signal import save_figure, stages_figure

        fig = stages_figure(res)
        files.append(str(save_figure(fig, job["stages_plot"])))
        plt.close(fig)
    d = res.to_dict()
    m = rec.meta
    row = {
        "record": Path(job["source"]).stem,
        "source": job["source"],
        "run": m.run,
        "site": m.site,
        "channel": m.channel,
        "position": m.position or None,
        "date": m.date or None,
        "vehicle": m.extra.get("vehicle"),
        "speed_kmh": m.extra.get("speed_kmh"),
        "peak_down_mm": d["peak_down_mm"],
        "peak_up_mm": d["peak_up_mm"],
        "peak_displacement_mm": d["peak_displacement_mm"],
        "peak_direction": d["peak_direction"],
        "t_peak_down_s": d["t_peak_down_s"],
        "t_peak_up_s": d["t_peak_up_s"],
        "fs_hz": d["fs_hz"],
        "n_samples": d["n_samples"],
        "method": d["method"],
        "preset": d["preset"],
        "calibration_factor": d["calibration_factor"],
        "highpass_hz": d["parameters"].get("highpass_hz"),
        "taper": d["parameters"].get("taper"),
        "pad": d["parameters"].get("pad"),
        "nfft": d["nfft"],
        "parameters": json.dumps(d["parameters"], sort_keys=True, default=str),
        "peak_low_mm": None if pres.peak_interval_mm is None else float(pres.peak_interval_mm[0]),
        "peak_high_mm": None if pres.peak_interval_mm is None else float(pres.peak_interval_mm[1]),
        "caveat": pres.caveat,
    }
    return {"row": row, "files": files}


def _process_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    import fnmatch

    import polars as pl

    from trackaccel.errors import InputError, ParameterError

    records = ctx.need("ingest").values["records"]
    cal = ctx.upstream("calibrate")
    tone_src = cal.values.get("tone") if cal is not None else None
    factor = params["factor"]
    factor_src = "parameter 'factor'"
    if factor is None and cal is not None:
        factor, factor_src = float(cal.values["factor"]), f"tone {tone_src}"
    todo = [r for r in records if r["source"] != tone_src and fnmatch.fnmatch(Path(r["source"]).name, params["records"])]
    if cal is not None:
        todo = [r for r in todo if not fnmatch.fnmatch(Path(r["source"]).name, ctx.pipeline.stage(cal.id).params["tone"])]
    if not todo:
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no ingested record matches {params['records']!r}")
    if factor is None and any(r["units"] == "V" for r in todo):
        raise ParameterError(f"{ctx.pipeline.path}: stage '{ctx.stage_id}': records are in volts; give 'factor' "
                             "or put a calibrate stage before this one")
    overrides = {k: params[k] for k in ("highpass_hz", "taper", "pad") if params[k] is not None}
    figs, disp = ctx.output(params["figures"]), ctx.output(params["displacement"])
    jobs = []
    for r in todo:
        stem = Path(r["source"]).stem
        jobs.append({
            "parquet": str(ctx.path(r["parquet"])), "source": r["source"], "factor": factor,
            "method": params["method"], "preset": params["preset"], "overrides": overrides,
            "polarity": params["polarity"], "out": str(disp / f"{stem}.parquet"),
            "sensor_highpass": params["sensor_highpass"],
            "plot": str(figs / f"{stem}_displacement.png") if params["plots"] else None,
            "stages_plot": str(figs / f"{stem}_stages.png") if params["stage_plots"] else None,
        })
    outs = ctx.map(process_one, jobs, desc="records")
    rows: list[Any] = []
    files: list[Path] = []
    failures: list[Failure] = []
    for job, out in zip(jobs, outs, strict=True):
        if not out and not isinstance(out, dict):
            failures.append(Failure(job["source"], out.message))
            continue
        rows.append({**out["row"], "calibration_source": factor_src})
        files.extend(Path(f) for f in out["files"])
    if not rows:
        raise ctx.all_failed("every record failed", failures)
    df = pl.DataFrame(rows, infer_schema_length=None)
    inputs = [ctx.path(r["parquet"]) for r in todo]
    table = write_table(df, ctx.output(params["output"]), _stage_meta(ctx, "process", params, inputs))
    return StageOutput(
        files=table + files,
        values={
            "table": ctx.rel(table[0]),
            "csv": ctx.rel(table[1]),
            "displacement": [ctx.rel(f) for f in files if f.suffix == ".parquet"],
            "figures": [ctx.rel(f) for f in files if f.suffix == ".png"],
            "peak_displacement_mm": {r["record"]: round(r["peak_displacement_mm"], 4) for r in rows},
            "factor": factor,
        },
        failures=failures,
    )


register(
    Stage(
        name="process",
        summary="Displacement by FFT double integration per record, its graph (Fig 4.19) and a results table (thesis 4.9)",
        params=_PROCESS_PARAMS,
        run=_process_run,
        needs=("ingest",),
        uses=("calibrate",),
    )
)

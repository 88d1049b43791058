"""The built-in stages: thin wrappers over the trackaccel library, registered in STAGES.

Each stage reads what earlier stages wrote (``ctx.need(name).values``), calls library functions,
writes its files under the output folder with atomic writes, and returns a StageOutput. A stage is
added here only once the library functions it wraps exist (never a placeholder).

Result tables are written twice, as Parquet (with the stage's provenance as JSON in the schema
metadata under the key ``trackaccel``) and as CSV, both atomically.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def write_table(df: Any, base: Path, meta: dict[str, Any]) -> list[Path]:
    """Write a polars DataFrame as ``base.parquet`` (provenance in its metadata) and ``base.csv``.

    Parameters
    ----------
    df : polars.DataFrame
    base : Path
        Output path without suffix.
    meta : dict
        JSON-serialisable provenance, stored under the ``trackaccel`` schema-metadata key.

    Returns
    -------
    list of Path
        The two files written.
    """
    import pyarrow.parquet as pq

    from trackaccel.cli._common import to_jsonable
    from trackaccel.fsutil import atomic_path

    base.parent.mkdir(parents=True, exist_ok=True)
    pq_path, csv_path = base.with_suffix(".parquet"), base.with_suffix(".csv")
    table = df.to_arrow()
    md = dict(table.schema.metadata or {})
    md[b"trackaccel"] = json.dumps(to_jsonable(meta), sort_keys=True).encode()
    table = table.replace_schema_metadata(md)
    with atomic_path(pq_path) as tmp:
        pq.write_table(table, tmp)
    with atomic_path(csv_path) as tmp:
        df.write_csv(tmp)
    return [pq_path, csv_path]


def _stage_meta(ctx: StageContext, stage: str, params: dict[str, Any], inputs: list[Path]) -> dict[str, Any]:
    from trackaccel.provenance import provenance

    prov = provenance([], params, [{"name": stage, "params": params}])
    from trackaccel.provenance import file_sha256

    prov["inputs"] = [{"path": ctx.rel(p), "sha256": file_sha256(p)} for p in inputs]
    prov["pipeline"] = ctx.rel(ctx.pipeline.path)
    return prov


# ----------------------------------------------------------------------------------------------
# damping (thesis 4.11.5): the peak tables 4.5 and 4.6
# ----------------------------------------------------------------------------------------------
_DAMPING_PARAMS = {
    "catalog": Param("path", "raw/catalog", "field-test catalog folder holding damping_peaks.csv (Tables 4.5, 4.6)"),
    "output": Param("str", "damping", "base name of the result table under the output folder (.parquet and .csv)"),
}


def _damping_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    return [ctx.path(params["catalog"]) / "damping_peaks.csv"]


def _damping_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    import polars as pl

    from trackaccel.catalog import SCHEMAS, read_table
    from trackaccel.signal.damping import damping_from_peaks

    src = _damping_inputs(params, ctx)[0]
    peaks = read_table(src, SCHEMAS["damping_peaks"])
    rows = []
    for (table, run, site, n), grp in peaks.group_by(["table", "run", "site", "n_cycles"], maintain_order=True):
        pairs = [(float(a), float(b)) for a, b in zip(grp["peak_1st_x0_v"], grp["peak_3rd_x2_v"], strict=True)]
        res = damping_from_peaks(pairs, int(n))
        by = {s.sign: s for s in res.series}
        rows.append(
            {
                "source": table,
                "run": int(run),
                "site": int(site),
                "n_cycles": int(n),
                "log_decrement": res.log_decrement,
                "damping_ratio": res.damping_ratio,
                "damping_percent_of_critical": 100.0 * res.damping_ratio,
                "thesis_decrement_percent": res.thesis_decrement_percent,
                "upper_log_decrement": by["upper"].log_decrement if "upper" in by else None,
                "lower_log_decrement": by["lower"].log_decrement if "lower" in by else None,
            }
        )
    df = pl.DataFrame(rows, schema_overrides={"upper_log_decrement": pl.Float64, "lower_log_decrement": pl.Float64})
    files = write_table(df, ctx.output(params["output"]), _stage_meta(ctx, "damping", params, [src]))
    return StageOutput(
        files=files,
        values={
            "table": ctx.rel(files[0]),
            "rows": df.height,
            "damping_percent_of_critical": {f"R{r['run']}": round(r["damping_percent_of_critical"], 3) for r in rows},
        },
    )


register(
    Stage(
        name="damping",
        summary="Track damping by the logarithmic decrement from the peak tables (thesis 4.11.5, Tables 4.5-4.6)",
        params=_DAMPING_PARAMS,
        run=_damping_run,
        inputs=_damping_inputs,
    )
)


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
    write_parquet(rec, job["target"])
    return {"source": job["name"], "parquet": job["target"], "format": fmt, "n_samples": rec.n,
            "fs_hz": rec.fs, "units": rec.units, "run": rec.meta.run, "site": rec.meta.site}


def _ingest_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.errors import InputError

    files = _ingest_inputs(params, ctx)
    store = ctx.output(params["store"])
    jobs, failures, seen = [], [], {}
    for f in files:
        target = store / (f.stem + ".parquet")
        if target in seen:
            failures.append({"item": ctx.rel(f), "reason": str(InputError(ctx.rel(f), f"same store name as {seen[target]} ({target.name})"))})
            continue
        seen[target] = ctx.rel(f)
        jobs.append({"path": str(f), "target": str(target), "fs": params["fs"], "name": ctx.rel(f)})
    outs = ctx.map(ingest_one, jobs, desc="records")
    records, written = [], []
    for job, out in zip(jobs, outs, strict=True):
        if not out and not isinstance(out, dict):
            failures.append({"item": job["name"], "reason": out.message})
            continue
        written.append(Path(out["parquet"]))
        records.append({**out, "parquet": ctx.rel(out["parquet"])})
    if not records:
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no record could be read "
                         f"({'; '.join(f['reason'] for f in failures)})")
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
    files = [res.save_json(folder / f"{stem}.json")]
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
    "preset": Param("str", None, "parameter preset of trackaccel.signal.integrate (default 'thesis')"),
    "method": Param("str", None, "integration method (fft, time, ...); default the preset's"),
    "highpass_hz": Param("float", None, "high-pass corner [Hz]; 0 = off (thesis 15)", min=0),
    "taper": Param("int", None, "Hann taper length [samples] split over both ends (thesis 2000)", min=0),
    "pad": Param("int", None, "minimum zeros each side [samples] before the power-of-two FFT (default 2000)", min=0),
    "polarity": Param("int", 1, "-1 if the accelerometer's positive axis points down", choices=(1, -1)),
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
    from trackaccel.signal.integrate import displacement

    rec = read(job["parquet"])
    factor = job["factor"] if rec.units == "V" else None
    res = displacement(rec, job["method"], preset=job["preset"], factor=factor, polarity=job["polarity"],
                       keep_stages=bool(job["stages_plot"]), **job["overrides"])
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
            "plot": str(figs / f"{stem}_displacement.png") if params["plots"] else None,
            "stages_plot": str(figs / f"{stem}_stages.png") if params["stage_plots"] else None,
        })
    outs = ctx.map(process_one, jobs, desc="records")
    rows, files, failures = [], [], []
    for job, out in zip(jobs, outs, strict=True):
        if not out and not isinstance(out, dict):
            failures.append({"item": job["source"], "reason": out.message})
            continue
        rows.append({**out["row"], "calibration_source": factor_src})
        files.extend(Path(f) for f in out["files"])
    if not rows:
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': every record failed "
                         f"({'; '.join(f['reason'] for f in failures)})")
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


# ----------------------------------------------------------------------------------------------
# stats (thesis 4.10, Table 4.3): site statistics of the peak displacements
# ----------------------------------------------------------------------------------------------
_STATS_PARAMS = {
    "catalog": Param("path", "raw/catalog", "field-test catalog folder (the measured table, Tables 4.1 and 4.3)"),
    "reference_speed_kmh": Param("float", 110.0, "speed of the estimate [km/h] (Table 4.3: 110)", min=0, max=200),
    "unit": Param("str", "run", "unit of observation", choices=("run", "bogie", "value")),
    "source": Param("str", "auto", "peak displacements to use: the thesis's measured table (catalog), the batch "
                    "stage's results, or auto (batch when there is a batch stage, else measured)",
                    choices=("auto", "measured", "batch")),
    "plots": Param("bool", True, "write the speed/displacement figures (one per site and class, and a grid)"),
    "folder": Param("str", "stats", "folder under the output folder"),
}


def _catalog_files(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    folder = ctx.path(params["catalog"])
    files = sorted(folder.glob("*.csv"))
    if not files:
        from trackaccel.errors import InputError

        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no catalog tables (*.csv) in {folder}")
    return files


def _stats_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel import stats as st
    from trackaccel.catalog import load_catalog

    cat = load_catalog(ctx.path(params["catalog"]))
    batch = ctx.upstream("batch") if params["source"] in ("auto", "batch") else None
    if params["source"] == "batch" and batch is None:
        from trackaccel.errors import ParameterError

        raise ParameterError(f"{ctx.pipeline.path}: stage '{ctx.stage_id}': source = 'batch' needs a batch stage earlier")
    if batch is not None:
        source: Any = ctx.path(batch.values["results"])
        source_name = f"batch results {batch.values['results']}"
    else:
        source, source_name = cat, f"measured table {ctx.rel(cat.file('peak_displacements'))}"
    result = st.site_statistics(source, reference_speed_kmh=params["reference_speed_kmh"], unit=params["unit"])
    folder = ctx.output(params["folder"])
    meta = _stage_meta(ctx, "stats", params, _catalog_files(params, ctx))
    meta["source"] = source_name
    files = write_table(result, folder / "site_statistics", meta)
    values: dict[str, Any] = {"table": ctx.rel(files[0]), "source": source_name, "rows": result.height}
    if batch is None and params["reference_speed_kmh"] == 110.0:
        comp = st.compare_with_table_4_3(result, cat)
        files += write_table(comp, folder / "table_4_3_comparison", meta)
        values["table_4_3_comparison"] = ctx.rel(files[-2])
    if params["plots"]:
        import matplotlib.pyplot as plt

        from trackaccel.cli.stats import _plots

        _plots(folder / "figures", source, cat, result, params["reference_speed_kmh"], params["unit"], None, None)
        plt.close("all")
        figs = sorted((folder / "figures").glob("*.png"))
        files += figs
        values["figures"] = [ctx.rel(f) for f in figs]
    values["at_speed_mm"] = {f"site{r['site']} {r['vehicle_class']}": r.get("at_speed_mm") for r in result.iter_rows(named=True)}
    return StageOutput(files=files, values=values)


register(
    Stage(
        name="stats",
        summary="Site statistics: mean, SD, speed regression and the estimate at 110 km/h with a 95 % interval (thesis 4.10, Table 4.3)",
        params=_STATS_PARAMS,
        run=_stats_run,
        uses=("batch",),
        reads=lambda p: ("batch",) if p["source"] in ("auto", "batch") else (),
        inputs=_catalog_files,
    )
)


# ----------------------------------------------------------------------------------------------
# report: one HTML page and a PDF per site, and the summary index
# ----------------------------------------------------------------------------------------------
_REPORT_PARAMS = {
    "sites": Param("list[int]", [1, 2, 3, 4], "test sites to report", choices=(1, 2, 3, 4)),
    "catalog": Param("path", "raw/catalog", "field-test catalog folder"),
    "records": Param("path", "raw/records", "folder of records (tones and runs named R<run>...) shown in the reports"),
    "stats": Param("bool", True, "include the site statistics"),
}


def _report_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    files = _catalog_files(params, ctx)
    rec = ctx.path(params["records"])
    if rec.is_dir():
        files += sorted(p for p in rec.iterdir() if p.is_file())
    return files


def _report_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.catalog import load_catalog
    from trackaccel.errors import TrackaccelError
    from trackaccel.report import build_site_report, gather_site_inputs

    cat = load_catalog(ctx.path(params["catalog"]))
    rec_dir = ctx.path(params["records"])
    batch = ctx.upstream("batch")
    fit = ctx.upstream("fit")
    settle = ctx.upstream("settlement")
    files: list[Path] = []
    failures, reports = [], []
    for site in sorted(set(params["sites"])):
        key = str(site)
        try:
            kw = gather_site_inputs(
                site, catalog=cat, records=rec_dir if rec_dir.is_dir() else None,
                batch=ctx.path(batch.values["results"]) if batch is not None else None,
                fit=ctx.path(fit.values["sites"][key]["json"]) if fit is not None and key in fit.values.get("sites", {}) else None,
                settlement=ctx.path(settle.values["sites"][key]["json"]) if settle is not None and key in settle.values.get("sites", {}) else None,
                with_stats=params["stats"],
            )
            rep = build_site_report(site, out_dir=ctx.out_dir, params={"pipeline": ctx.rel(ctx.pipeline.path), **params}, **kw)
        except TrackaccelError as err:
            failures.append({"item": f"site {site}", "reason": str(err)})
            continue
        reports.append(rep)
        files += [rep.html, rep.pdf]
        summary = rep.html.parent / "summary.json"
        if summary.is_file():
            files.append(summary)
    if not reports:
        from trackaccel.errors import InputError

        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no site report could be built "
                         f"({'; '.join(f['item'] + ': ' + f['reason'] for f in failures)})")
    files.append(reports[-1].index)
    return StageOutput(
        files=files,
        values={"index": ctx.rel(reports[-1].index),
                "sites": {str(r.site): {"html": ctx.rel(r.html), "pdf": ctx.rel(r.pdf), "pdf_pages": r.pdf_pages,
                                        "figures": r.figures} for r in reports}},
        failures=failures,
    )


register(
    Stage(
        name="report",
        summary="Per-site HTML and PDF reports (calibration, runs, damping, statistics, fit, settlement) and an index",
        params=_REPORT_PARAMS,
        run=_report_run,
        uses=("batch", "fit", "settlement"),  # the files it reads (it computes the rest from raw/)
        inputs=_report_inputs,
    )
)


# ----------------------------------------------------------------------------------------------
# fit (thesis 4.11.6): ballast stiffness per site, back-fitted to the measured displacements
# ----------------------------------------------------------------------------------------------
_FIT_PARAMS = {
    "sites": Param("list[int]", [1, 2, 3, 4], "test sites to fit", choices=(1, 2, 3, 4)),
    "vehicles": Param("list[str]", ["gm", "aqmh4228"], "vehicles whose displacement is matched", choices=("gm", "aqmh4228")),
    "source": Param("str", "measured", "targets: site statistics of the thesis's measured peaks, Table 4.3's "
                    "read-off values, or the batch stage's results table", choices=("measured", "table4.3", "batch")),
    "reference_speed_kmh": Param("float", 110.0, "speed of the targets and of the model runs [km/h]", min=1, max=200),
    "kb_range": Param("list[float]", [5.0e6, 200.0e6], "ballast stiffness range searched [N/m per sleeper end]", min=0),
    "xtol": Param("float", 1.0e-3, "root-finder tolerance, absolute on ln(kb) (1e-3 = 0.1 %)", min=1e-9, max=1),
    "grid": Param("int", 5, "log-spaced grid points per vehicle (monotonicity check and bracket)", min=2, max=50),
    "base": Param("path", None, "model parameters TOML to start from (default: the thesis's model)"),
    "catalog": Param("path", "raw/catalog", "field-test catalog folder"),
    "folder": Param("str", "fit", "folder under the output folder (siteN.toml, siteN.json)"),
}


def _fit_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    files = _catalog_files(params, ctx)
    if params["base"]:
        files.append(ctx.path(params["base"]))
    return files


def _fit_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.errors import ParameterError, TrackaccelError
    from trackaccel.fit import fit_and_write

    lo, hi = (params["kb_range"] + [None, None])[:2] if len(params["kb_range"]) == 2 else (None, None)
    if lo is None or not 0 < lo < hi:
        raise ParameterError(f"{ctx.pipeline.path}: stage '{ctx.stage_id}': key 'kb_range' must be [low, high] "
                             f"with 0 < low < high [N/m], got {params['kb_range']!r}")
    source = params["source"]
    if source == "batch":
        batch = ctx.upstream("batch")
        if batch is None:
            raise ParameterError(f"{ctx.pipeline.path}: stage '{ctx.stage_id}': source = 'batch' needs a batch stage earlier")
        source = str(ctx.path(batch.values["results"]))
    base = None
    if params["base"]:
        from trackaccel.model.params import load_params

        base = load_params(ctx.path(params["base"]))
    folder = ctx.output(params["folder"])
    files: list[Path] = []
    sites: dict[str, Any] = {}
    failures = []
    for site in sorted(set(params["sites"])):
        try:
            res, written = fit_and_write(
                site, folder, vehicles=tuple(params["vehicles"]), source=source,
                reference_speed_kmh=params["reference_speed_kmh"], kb_range=(lo, hi), xtol=params["xtol"],
                n_grid=params["grid"], base_params=base, executor=ctx.executor.borrowed(),
                catalog=str(ctx.path(params["catalog"])),
            )
        except TrackaccelError as err:
            failures.append({"item": f"site {site}", "reason": str(err)})
            continue
        files += [Path(p) for p in written]
        sites[str(site)] = {"toml": ctx.rel(written[0]), "json": ctx.rel(written[1]), "kb_n_per_m": res.kb_n_per_m,
                            "thesis_kb_n_per_m": res.thesis_kb_n_per_m, "model_runs": res.model_runs}
    if not sites:
        from trackaccel.errors import InputError

        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no site could be fitted "
                         f"({'; '.join(f['item'] + ': ' + f['reason'] for f in failures)})")
    return StageOutput(files=files, values={"sites": sites}, failures=failures)


register(
    Stage(
        name="fit",
        summary="Ballast stiffness per site back-fitted through the model to the measured displacements (thesis 4.11.6)",
        params=_FIT_PARAMS,
        run=_fit_run,
        uses=("batch",),
        reads=lambda p: ("batch",) if p["source"] == "batch" else (),
        inputs=_fit_inputs,
    )
)


# ----------------------------------------------------------------------------------------------
# settlement (thesis 6.3): ballast energy over the traffic spectrum -> settlement per sleeper
# ----------------------------------------------------------------------------------------------
_SETTLEMENT_PARAMS = {
    "sites": Param("list[int]", [1, 2, 4], "test sites to study (site 3 is the defect-free control)", choices=(1, 2, 3, 4)),
    "traffic": Param("path", "raw/catalog/traffic_spectrum.csv", "traffic spectrum CSV (Table 6.1)"),
    "survey": Param("path", None, "survey CSV (sleeper, date, settlement_mm): regression instead of the rate"),
    "rate_mm_per_mj": Param("float", 23.8, "settlement rate [mm per MJ of ballast energy] (thesis 6.3)", min=0),
    "period_days": Param("float", 28.0, "days of traffic the spectrum covers (Table 6.1: four weeks)", min=1e-9),
    "figures": Param("bool", True, "write the energy and settlement figures (Figs 6.6-6.13)"),
    "folder": Param("str", "settlement", "folder under the output folder (one sub-folder per site)"),
}


def _settlement_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    files = [ctx.path(params["traffic"])]
    if params["survey"]:
        files.append(ctx.path(params["survey"]))
    return files


def _settlement_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.errors import InputError, TrackaccelError
    from trackaccel.settlement import settlement_and_write

    fit = ctx.upstream("fit")
    files: list[Path] = []
    sites: dict[str, Any] = {}
    failures = []
    for site in sorted(set(params["sites"])):
        params_file = None
        if fit is not None:
            entry = fit.values.get("sites", {}).get(str(site))
            if entry is None:
                failures.append({"item": f"site {site}", "reason": f"the fit stage '{fit.id}' has no fit for site {site}"})
                continue
            params_file = ctx.path(entry["toml"])
        try:
            res, written = settlement_and_write(
                site, ctx.output(params["folder"]) / f"site-{site}", params_file=params_file,
                traffic_file=ctx.path(params["traffic"]),
                survey_file=ctx.path(params["survey"]) if params["survey"] else None,
                rate_mm_per_mj=params["rate_mm_per_mj"], period_days=params["period_days"],
                executor=ctx.executor.borrowed(), figures=params["figures"],
            )
        except TrackaccelError as err:
            failures.append({"item": f"site {site}", "reason": str(err)})
            continue
        files += [Path(p) for p in written]
        d = res.to_dict()
        sites[str(site)] = {"json": ctx.rel(written[0]), "csv": ctx.rel(written[1]), "model_runs": d.get("model_runs"),
                            "max_settlement_mm": max(d.get("settlement_mm_per_sleeper") or [0.0])}
    if not sites:
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': no site study could be run "
                         f"({'; '.join(f['item'] + ': ' + f['reason'] for f in failures)})")
    return StageOutput(files=files, values={"sites": sites}, failures=failures)


register(
    Stage(
        name="settlement",
        summary="Ballast energy per sleeper over the traffic spectrum and the predicted settlement (thesis 6.3, Table 6.1)",
        params=_SETTLEMENT_PARAMS,
        run=_settlement_run,
        uses=("fit",),
        inputs=_settlement_inputs,
    )
)


# ----------------------------------------------------------------------------------------------
# batch (thesis 4.7-4.10): every run of a recordings folder -> one partitioned results table
# ----------------------------------------------------------------------------------------------
_BATCH_PARAMS = {
    "recordings": Param("path", "raw/recordings", "folder of R<run>.<ext> recordings, R<cal run>_tone.<ext> tones, truths"),
    "catalog": Param("path", "raw/catalog", "field-test catalog folder (runs, windows, consists, Table 4.2)"),
    "method": Param("str", None, "integration method (fft, time, quiet, ...); default: the default preset's"),
    "preset": Param("str", None, "named parameter set (thesis, time-domain, ...); not with 'method'"),
    "params": Param("table", {}, "overrides of the method's parameters, e.g. { highpass_hz = 5.0 }"),
    "polarity": Param("int", 1, "-1 if the accelerometers' positive axis points down", choices=(1, -1)),
    "gain": Param("float", None, "amplifier gain (default 1000)", min=1e-12),
    "accelerometer_factor": Param("float", None, "accelerometer factor (default: the catalog's, 0.9987)", min=1e-12),
    "windows": Param("list[str]", None, "only these window letters of each run (default all)"),
    "plots": Param("bool", False, "one displacement figure per window (many files)"),
    "folder": Param("str", "batch", "results folder under the output folder"),
}


def _batch_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    from trackaccel.errors import InputError

    rec = ctx.path(params["recordings"])
    if not rec.is_dir():
        raise InputError(ctx.pipeline.path, f"stage '{ctx.stage_id}': recordings folder {rec} not found")
    files = sorted(p for p in rec.rglob("*") if p.is_file() and not p.name.startswith("."))
    return files + _catalog_files(params, ctx)


def _batch_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.batch import run_batch

    out = ctx.output(params["folder"])
    res = run_batch(
        ctx.path(params["recordings"]), catalog=ctx.path(params["catalog"]), out=out, method=params["method"],
        preset=params["preset"], params=dict(params["params"]) or None, executor=ctx.executor.borrowed(),
        plots=out / "plots" if params["plots"] else None, polarity=params["polarity"], gain=params["gain"],
        accelerometer_factor=params["accelerometer_factor"], windows=params["windows"],
    )
    files = sorted(p for p in out.rglob("*") if p.is_file() and not p.name.startswith("."))
    return StageOutput(
        files=files,
        values={"results": ctx.rel(out), "csv": ctx.rel(res.csv) if res.csv else None, "manifest": ctx.rel(res.manifest),
                "rows": res.rows, "runs": res.runs, "processed": res.processed, "up_to_date": res.skipped,
                "method": res.method, "preset": res.preset},
        failures=[{"item": ctx.rel(f["file"]), "reason": f["error"]} for f in res.failed],
    )


register(
    Stage(
        name="batch",
        summary="Every run of a recordings folder: day calibration, bogie windows, double integration, one results table (thesis 4.7-4.10)",
        params=_BATCH_PARAMS,
        run=_batch_run,
        inputs=_batch_inputs,
    )
)

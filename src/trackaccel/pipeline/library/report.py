"""Stage report: the per-site HTML and PDF reports and the index, read from the earlier stages'
outputs (calibrate, process, batch, damping, stats, fit, settlement): never recomputed."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from trackaccel.pipeline.library._common import _catalog_files, per_site
from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# report: one HTML page and a PDF per site, and the summary index
# ----------------------------------------------------------------------------------------------
_REPORT_PARAMS = {
    "sites": Param("list[int]", [1, 2, 3, 4], "test sites to report", choices=(1, 2, 3, 4)),
    "catalog": Param("path", "raw/catalog", "field-test catalog folder"),
    "records": Param("path", "raw/records", "folder of records: the reports name the site's records no stage "
                     "output covers (they are not processed here)"),
    "stats": Param("bool", True, "include the site statistics (the latest stats stage's table)"),
}

#: The stages whose outputs the reports read (the latest of each name earlier in the pipeline).
_READS = ("calibrate", "process", "batch", "damping", "stats", "fit", "settlement")


def _report_inputs(params: dict[str, Any], ctx: StageContext) -> list[Path]:
    return _catalog_files(params, ctx)


def _report_run(params: dict[str, Any], ctx: StageContext) -> StageOutput:
    from trackaccel.catalog import load_catalog
    from trackaccel.report import build_site_report, gather_site_inputs
    from trackaccel.report.gather import stage_files_from_values

    cat = load_catalog(ctx.path(params["catalog"]))
    rec_dir = ctx.path(params["records"])
    values = {name: res.values for name in _READS if (res := ctx.upstream(name)) is not None}
    proc = ctx.upstream("process")
    disp = ctx.pipeline.stage(proc.id).params.get("displacement") if proc is not None else None
    stage_files = stage_files_from_values(values, ctx.path, process_displacement=str(ctx.output(disp)) if disp else None,
                                          origin=f"pipeline {ctx.rel(ctx.pipeline.path)} (stages "
                                                 + ", ".join(ctx.need(n).id for n in values) + ")")
    reports: list[Any] = []

    def one(site: int) -> tuple[list[Path], dict[str, Any]]:
        kw = gather_site_inputs(site, catalog=cat, records=rec_dir if rec_dir.is_dir() else None,
                                outputs=stage_files, with_stats=params["stats"])
        rep = build_site_report(site, out_dir=ctx.out_dir, params={"pipeline": ctx.rel(ctx.pipeline.path), **params}, **kw)
        reports.append(rep)
        summary = rep.html.parent / "summary.json"
        written = [rep.html, rep.pdf, *([summary] if summary.is_file() else [])]
        return written, {"html": ctx.rel(rep.html), "pdf": ctx.rel(rep.pdf), "pdf_pages": rep.pdf_pages,
                         "figures": rep.figures}

    files, sites, failures = per_site(ctx, params["sites"], one, "no site report could be built")
    files.append(reports[-1].index)
    return StageOutput(files=files, values={"index": ctx.rel(reports[-1].index), "sites": sites}, failures=failures)


register(
    Stage(
        name="report",
        summary="Per-site HTML and PDF reports (calibration, runs, damping, statistics, fit, settlement) and an index",
        params=_REPORT_PARAMS,
        run=_report_run,
        uses=_READS,  # every number it shows is read from these stages' files (it recomputes nothing)
        inputs=_report_inputs,
    )
)

"""Stage report: the per-site HTML and PDF reports and the index."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from trackaccel.pipeline.library._common import _catalog_files
from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register

log = logging.getLogger("trackaccel")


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

        raise ctx.all_failed("no site report could be built", failures)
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

"""Stages fit and settlement: ballast stiffness per site and settlement under traffic
(thesis 4.11.6 and 6.3), through the track model."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from trackaccel.errors import Failure, ParameterError, TrackaccelError
from trackaccel.fit import fit_and_write
from trackaccel.io.params import load_params
from trackaccel.pipeline.library._common import _catalog_files
from trackaccel.pipeline.params import Param
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, register
from trackaccel.plots.settlement import save_figures
from trackaccel.settlement import settlement_and_write

log = logging.getLogger("trackaccel")


# ----------------------------------------------------------------------------------------------
# fit (thesis 4.11.6): ballast stiffness per site, back-fitted to the measured displacements
# ----------------------------------------------------------------------------------------------
_FIT_PARAMS = {
    "sites": Param("list[int]", [1, 2, 3, 4], "test sites to fit", choices=(1, 2, 3, 4)),
    "vehicles": Param("list[str]", ["gm", "aqmh4228"], "vehicles whose displacement is matched", choices=("gm", "aqmh4228")),
    "source": Param("str", "measured", "targets: site statistics of the thesis's measured peaks, Table 4.3's "
                    "read-off values, or the batch stage's results table", choices=("measured", "table4.3", "batch")),
    "stats_model": Param("str", "pooled", "model of the site statistics behind the targets: pooled over all sites "
                         "or a line per site", choices=("pooled", "per-site")),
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
                catalog=str(ctx.path(params["catalog"])), stats_model=params.get("stats_model", "pooled"),
            )
        except TrackaccelError as err:
            failures.append(Failure(f"site {site}", str(err)))
            continue
        files += [Path(p) for p in written]
        sites[str(site)] = {"toml": ctx.rel(written[0]), "json": ctx.rel(written[1]), "kb_n_per_m": res.kb_n_per_m,
                            "thesis_kb_n_per_m": res.thesis_kb_n_per_m, "model_runs": res.model_runs}
    if not sites:
        raise ctx.all_failed("no site could be fitted", failures)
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
    fit = ctx.upstream("fit")
    files: list[Path] = []
    sites: dict[str, Any] = {}
    failures = []
    for site in sorted(set(params["sites"])):
        params_file = None
        if fit is not None:
            entry = fit.values.get("sites", {}).get(str(site))
            if entry is None:
                failures.append(Failure(f"site {site}", f"the fit stage '{fit.id}' has no fit for site {site}"))
                continue
            params_file = ctx.path(entry["toml"])
        try:
            res, written = settlement_and_write(
                site, ctx.output(params["folder"]) / f"site-{site}", params_file=params_file,
                traffic_file=ctx.path(params["traffic"]),
                survey_file=ctx.path(params["survey"]) if params["survey"] else None,
                rate_mm_per_mj=params["rate_mm_per_mj"], period_days=params["period_days"],
                executor=ctx.executor.borrowed(),
            )
            if params["figures"]:
                written = [*written, *save_figures(res, ctx.output(params["folder"]) / f"site-{site}")]
        except TrackaccelError as err:
            failures.append(Failure(f"site {site}", str(err)))
            continue
        files += [Path(p) for p in written]
        d = res.to_dict()
        sites[str(site)] = {"json": ctx.rel(written[0]), "csv": ctx.rel(written[1]), "model_runs": d.get("model_runs"),
                            "max_settlement_mm": max(d.get("settlement_mm_per_sleeper") or [0.0])}
    if not sites:
        raise ctx.all_failed("no site study could be run", failures)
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

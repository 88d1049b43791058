"""``trackaccel stats``: site statistics of peak displacement (thin wrapper over trackaccel.stats)."""

from __future__ import annotations

import math
from pathlib import Path

import click

from trackaccel import stats as st
from trackaccel.catalog import load_catalog, normalise_class
from trackaccel.cli._common import dumps, emit, json_option
from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path, atomic_write_text
from trackaccel.plots.stats import write_stats_figures
from trackaccel.provenance import provenance


def _fmt(v, spec=".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _p(v) -> str:
    return "-" if v is None else (f"{v:.3f}" if v >= 0.001 else f"{v:.1e}")


def _check_text(check) -> str:
    """The pooling check in words: equal-slopes F tests and residuals by site."""
    d = check.to_dict()
    lines = [f"Check of the pooling ({d['nobs']} observations, {d['n_params']} parameters, "
             f"{d['df_resid']} residual dof, residual SD {_fmt(d['residual_sd_mm'])} mm):"]
    t = d["equal_slopes"]
    if t is None:
        lines.append("  equal slopes across sites: not estimable (no class has two sites with two speeds)")
    else:
        lines.append(f"  equal slopes across sites, all classes: F({t['df_num']}, {t['df_den']}) = "
                     f"{t['f']:.3f}, p = {_p(t['p_value'])}")
    for cls, t in d["equal_slopes_by_class"].items():
        if t is not None:
            lines.append(f"    {cls:<10} F({t['df_num']}, {t['df_den']}) = {t['f']:.3f}, p = {_p(t['p_value'])}, "
                         f"pooled slope {_fmt(d['slopes_mm_per_kmh'].get(cls, math.nan) * 10, '+.3f')} mm per 10 km/h")
    lines.append("  residuals by site:  site    n  rms [mm]  sd [mm]  rms studentized  max |studentized|")
    for r in d["residuals_by_site"]:
        lines.append(f"                     {r['site']:>4} {r['n']:>4}  {_fmt(r['rms_mm'], '8.3f')}  "
                     f"{_fmt(r['sd_mm'], '7.3f')}  {_fmt(r['rms_studentized'], '15.2f')}  "
                     f"{_fmt(r['max_abs_studentized'], '17.2f')}")
    for key, name in (("equal_variance", "sites"), ("equal_variance_by_class", "classes")):
        ev = d[key]
        if ev.get("p_value") is not None:
            lines.append(f"  equal residual spread across {name} (Brown-Forsythe, studentized residuals): "
                         f"W = {ev['statistic']:.2f}, p = {_p(ev['p_value'])}")
    lines.append("  residual SD by class [mm]: " + ", ".join(
        f"{r['vehicle_class']} {_fmt(r['sd_mm'], '.3f')}" for r in d["residuals_by_class"]))
    return "\n".join(lines)


def _text(stats, comparison, check=None) -> str:
    lines = [f"{'site':>4}  {'vehicle':<10} {'n':>3} {'mean':>6} {'sd':>6} {'slope/10':>9} "
             f"{'@ref':>6} {'95% CI':>15}  method"]
    for r in stats.iter_rows(named=True):
        ci = f"[{_fmt(r['ci95_low_mm'])}, {_fmt(r['ci95_high_mm'])}]"
        slope = None if r["slope_mm_per_kmh"] is None else r["slope_mm_per_kmh"] * 10
        lines.append(f"{r['site']:>4}  {r['vehicle_class']:<10} {r['n']:>3} {_fmt(r['mean_mm']):>6} "
                     f"{_fmt(r['sd_mm']):>6} {_fmt(slope, '+.3f'):>9} {_fmt(r['at_speed_mm']):>6} {ci:>15}  "
                     f"{r['method']}{' (extrapolated)' if r['extrapolated'] else ''}")
    if stats.height:
        r0 = stats.row(0, named=True)
        model = ("pooled model: site-by-class intercepts, one slope per class, shared residual SD "
                 f"{_fmt(r0['residual_sd_mm'])} mm, {r0['df_resid']} residual dof"
                 if r0["model"] == "pooled" else "per-site regression")
        lines.append(f"[mm; slope in mm per 10 km/h; estimate at {r0['reference_speed_kmh']:g} km/h; "
                     f"unit of observation: {r0['unit']}; {model}; source: {r0['source']}]")
    if comparison is not None and comparison.height:
        lines.append("")
        lines.append("Table 4.3 (thesis, read off Figs 4.20-4.27) beside this estimate:")
        for r in comparison.iter_rows(named=True):
            mark = " *" if r["exceeds_threshold"] else ""
            lines.append(f"  site {r['site']} {r['vehicle_class']:<10} ours {_fmt(r['at_speed_mm'])}  "
                         f"thesis {_fmt(r['table_mm'], '.1f')}  diff {_fmt(r['diff_mm'], '+.2f')}{mark}  "
                         f"cork block {_fmt(r['cork_mm'], '.1f')}")
        lines.append("  (* = differs by more than 0.3 mm; see docs/stats.md)")
    if check is not None:
        lines.append("")
        lines.append(_check_text(check))
    return "\n".join(lines)


@click.command("stats")
@click.argument("table", required=False, type=click.Path(path_type=Path))
@click.option("--catalog", "catalog_dir", default="raw/catalog", show_default=True, type=click.Path(path_type=Path),
              help="Catalog folder (Table 4.1 and 4.3 for the comparison; the measured table without TABLE).")
@click.option("--site", type=click.IntRange(1, 4), default=None, help="Only this site (1-4).")
@click.option("--vehicle", "vehicle", default=None, metavar="CLASS",
              help="Only this vehicle class: GM, 4228 (AQMH 4228), 4247 (AQMH 4247) or other.")
@click.option("--reference-speed", "reference_speed", type=click.FloatRange(0, 200), default=110.0,
              show_default=True, metavar="KMH", help="Speed of the estimate [km/h] (Table 4.3 uses 110).")
@click.option("--unit", type=click.Choice(["run", "bogie", "value"]), default="run", show_default=True,
              help="Unit of observation: per-run maximum of the class, per-bogie maximum, or each value.")
@click.option("--model", type=click.Choice(["pooled", "per-site"]), default="pooled", show_default=True,
              help="pooled: one linear model over all sites (an intercept per site and class, one speed slope "
                   "per class, one residual variance), so a site with few runs borrows strength; per-site: a "
                   "separate line per site and class (the thesis's method).")
@click.option("--check-pooling", is_flag=True, default=False,
              help="Print the check of the pooled model instead of the table: F tests of equal slopes across "
                   "sites (all classes, and per class) and the residuals by site.")
@click.option("--plot-dir", type=click.Path(path_type=Path), default=None,
              help="Write speed/displacement figures (PNG) here: one per site and class, and a grid.")
@click.option("--out", type=click.Path(path_type=Path), default=None, metavar="FILE.parquet|.csv",
              help="Write the statistics table (a FILE.provenance.json is written beside it).")
@json_option
def stats(table, catalog_dir, site, vehicle, reference_speed, unit, model, check_pooling, plot_dir, out, as_json):
    """Per site and vehicle class: count, mean, SD of peak displacement, its regression on speed
    and the estimate at a reference speed with a 95% confidence interval (thesis sec. 4.10).

    TABLE is a results table (CSV, Parquet, or a folder of partitioned Parquet, e.g. the batch
    output) with columns site, speed_kmh, displacement_mm or peak_displacement_mm, and vehicle,
    vehicles or vehicle_class (plus run for --unit run/bogie). Without TABLE the thesis's measured
    table (catalog peak_displacements.csv) is used and the estimates are set beside Table 4.3.

    By default the estimate comes from a pooled linear model fitted to all sites at once
    (statsmodels OLS): an intercept per site and class, one speed slope per vehicle class and one
    residual variance, so site 4 (three runs at 90-100 km/h) borrows the slope and the scatter of
    the other sites instead of extrapolating a line with one degree of freedom. --model per-site
    gives the separate per-site lines. The check of the pooling (equal slopes across sites by an F
    test; residuals by site) is printed below the table, and alone with --check-pooling.

    --json prints a list of rows with the keys site, vehicle, n, mean_mm, sd_mm, at_speed_mm,
    ci95_mm ([low, high]), slope_mm_per_kmh, reference_speed_kmh and source, and then the
    remaining columns (n_runs, method, extrapolated, unit, model, df_resid, the equal-slopes test
    of the row's class equal_slopes_f/df_num/df_den/p and of all classes pooling_f/.../p, ...).
    With --check-pooling --json: one object (equal_slopes, equal_slopes_by_class,
    residuals_by_site, equal_variance, slopes_mm_per_kmh, df_resid). A folder of Parquet files is
    read file by file; an unreadable file is skipped with a warning naming it.

    \b
    Examples:
      trackaccel stats                                  # thesis table vs Table 4.3
      trackaccel stats --site 2 --vehicle GM --json
      trackaccel stats --model per-site                 # the thesis's per-site lines
      trackaccel stats --check-pooling --json           # equal-slopes F test, residuals by site
      trackaccel stats --unit value --reference-speed 100
      trackaccel stats results/ --plot-dir figs/ --out site_stats.parquet
    """
    if out is not None and out.suffix.lower() not in (".parquet", ".csv"):
        raise ParameterError(f"--out {out}: the file must end in .parquet or .csv")
    if vehicle is not None:
        vehicle = normalise_class(vehicle)
    cat = load_catalog(catalog_dir)
    source = cat if table is None else table
    result = st.site_statistics(source, reference_speed_kmh=reference_speed, unit=unit, model=model)
    result = st.filter_statistics(result, site=site, vehicle=vehicle)
    check = None
    if model == "pooled" or check_pooling:
        # the check is of the pooled model (with --model per-site too, when asked for)
        check = st.pooling_check(source, reference_speed_kmh=reference_speed, unit=unit)
    comparison = None
    if table is None and reference_speed == 110.0:
        comparison = st.compare_with_table_4_3(result, cat)

    params = {"reference_speed_kmh": reference_speed, "unit": unit, "model": model, "site": site,
              "vehicle": vehicle, "confidence": 0.95}
    inputs = [cat.file("peak_displacements") if table is None else table, cat.file("cork_blocks"),
              cat.file("site_displacements_110")]
    steps = [{"name": "observations", "unit": unit}]
    if model == "pooled" and check is not None:  # the pooled model always has its check (above)
        steps.append({"name": "pooled_regression", "method": "statsmodels OLS: site-by-class intercepts, one speed "
                      "slope per class, shared residual variance; t mean-response interval",
                      "df_resid": check.fit.df_resid,
                      "equal_slopes": None if check.equal_slopes is None else check.equal_slopes.to_dict()})
    else:
        steps.append({"name": "speed_regression", "method": "ordinary least squares; t mean-response interval"})

    if out is not None:
        with atomic_path(out) as tmp:
            if out.suffix.lower() == ".csv":
                result.write_csv(tmp)
            else:
                result.write_parquet(tmp)
        atomic_write_text(out.with_name(out.name + ".provenance.json"),
                          dumps(provenance(inputs=[p for p in inputs if Path(p).is_file()], params=params, steps=steps)))

    if plot_dir is not None:
        write_stats_figures(plot_dir, source, cat, result, reference_speed, unit, site, vehicle,
               check if model == "pooled" else None)

    if check_pooling and check is not None:  # --check-pooling computes the check (above)
        pooling = check
        emit(pooling.to_dict(), as_json, lambda: _check_text(pooling))
        return
    rows = st.stats_rows_for_json(result)
    emit(rows, as_json, lambda: _text(result, comparison, check))

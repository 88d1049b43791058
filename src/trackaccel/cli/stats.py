"""``trackaccel stats``: site statistics of peak displacement (thin wrapper over trackaccel.stats)."""

from __future__ import annotations

import math
from pathlib import Path

import click

from trackaccel.cli._common import dumps, emit, json_option, progress
from trackaccel.errors import ParameterError


def _fmt(v, spec=".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _text(stats, comparison) -> str:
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
        lines.append(f"[mm; slope in mm per 10 km/h; estimate at {r0['reference_speed_kmh']:g} km/h; "
                     f"unit of observation: {r0['unit']}; source: {r0['source']}]")
    if comparison is not None and comparison.height:
        lines.append("")
        lines.append("Table 4.3 (thesis, read off Figs 4.20-4.27) beside this estimate:")
        for r in comparison.iter_rows(named=True):
            mark = " *" if r["exceeds_threshold"] else ""
            lines.append(f"  site {r['site']} {r['vehicle_class']:<10} ours {_fmt(r['at_speed_mm'])}  "
                         f"thesis {_fmt(r['table_mm'], '.1f')}  diff {_fmt(r['diff_mm'], '+.2f')}{mark}  "
                         f"cork block {_fmt(r['cork_mm'], '.1f')}")
        lines.append("  (* = differs by more than 0.3 mm; see docs/stats.md)")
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
@click.option("--plot-dir", type=click.Path(path_type=Path), default=None,
              help="Write speed/displacement figures (PNG) here: one per site and class, and a grid.")
@click.option("--out", type=click.Path(path_type=Path), default=None, metavar="FILE.parquet|.csv",
              help="Write the statistics table (a FILE.provenance.json is written beside it).")
@json_option
def stats(table, catalog_dir, site, vehicle, reference_speed, unit, plot_dir, out, as_json):
    """Per site and vehicle class: count, mean, SD of peak displacement, its regression on speed
    and the estimate at a reference speed with a 95% confidence interval (thesis sec. 4.10).

    TABLE is a results table (CSV, Parquet, or a folder of partitioned Parquet, e.g. the batch
    output) with columns site, speed_kmh, displacement_mm or peak_displacement_mm, and vehicle,
    vehicles or vehicle_class (plus run for --unit run/bogie). Without TABLE the thesis's measured
    table (catalog peak_displacements.csv) is used and the estimates are set beside Table 4.3.

    --json prints a list of rows with the keys site, vehicle, n, mean_mm, sd_mm, at_speed_mm,
    ci95_mm ([low, high]), slope_mm_per_kmh, reference_speed_kmh and source, and then the
    remaining columns (n_runs, method, extrapolated, unit, ...). A folder of Parquet files is
    read file by file; an unreadable file is skipped with a warning naming it.

    \b
    Examples:
      trackaccel stats                                  # thesis table vs Table 4.3
      trackaccel stats --site 2 --vehicle GM --json
      trackaccel stats --unit value --reference-speed 100
      trackaccel stats results/ --plot-dir figs/ --out site_stats.parquet
    """
    from trackaccel import stats as st
    from trackaccel.catalog import load_catalog, normalise_class
    from trackaccel.fsutil import atomic_path, atomic_write_text
    from trackaccel.provenance import provenance

    if out is not None and out.suffix.lower() not in (".parquet", ".csv"):
        raise ParameterError(f"--out {out}: the file must end in .parquet or .csv")
    if vehicle is not None:
        vehicle = normalise_class(vehicle)
    cat = load_catalog(catalog_dir)
    source = cat if table is None else table
    result = st.site_statistics(source, reference_speed_kmh=reference_speed, unit=unit)
    result = st.filter_statistics(result, site=site, vehicle=vehicle)
    comparison = None
    if table is None and reference_speed == 110.0:
        comparison = st.compare_with_table_4_3(result, cat)

    params = {"reference_speed_kmh": reference_speed, "unit": unit, "site": site, "vehicle": vehicle,
              "confidence": 0.95}
    inputs = [cat.file("peak_displacements") if table is None else table, cat.file("cork_blocks"),
              cat.file("site_displacements_110")]
    steps = [{"name": "observations", "unit": unit},
             {"name": "speed_regression", "method": "ordinary least squares; t mean-response interval"}]

    if out is not None:
        with atomic_path(out) as tmp:
            if out.suffix.lower() == ".csv":
                result.write_csv(tmp)
            else:
                result.write_parquet(tmp)
        atomic_write_text(out.with_name(out.name + ".provenance.json"),
                          dumps(provenance(inputs=[p for p in inputs if Path(p).is_file()], params=params, steps=steps)))

    if plot_dir is not None:
        _plots(plot_dir, source, cat, result, reference_speed, unit, site, vehicle)

    rows = st.stats_rows_for_json(result)
    emit(rows, as_json, lambda: _text(result, comparison))


def _plots(plot_dir: Path, source, cat, result, reference_speed, unit, site, vehicle) -> None:
    import polars as pl

    from trackaccel import stats as st
    from trackaccel.fsutil import atomic_path
    from trackaccel.plots.stats import speed_displacement_figure, speed_displacement_grid

    obs, _src = st.load_observations(source, unit=unit, source=None)
    values = None
    if unit != "value":
        values, _ = st.load_observations(source, unit="value", source=None)
    t43 = {}
    for cls, src in st.TABLE_4_3_SOURCE.items():
        for r in cat.site_displacements_110.filter(pl.col("source") == src).iter_rows(named=True):
            t43[(r["site"], cls)] = r["displacement_mm"]
    if reference_speed != 110.0:
        t43 = {}
    cork = st.cork_block_maxima(cat)
    plot_dir.mkdir(parents=True, exist_ok=True)
    cells = [(r["site"], r["vehicle_class"]) for r in result.iter_rows(named=True)]
    for s, cls in progress(cells, desc="figures", total=len(cells)):
        sel = (pl.col("site") == s) & (pl.col("vehicle_class") == cls)
        fig = speed_displacement_figure(
            obs.filter(sel), site=s, vehicle_class=cls, reference_speed_kmh=reference_speed,
            table_4_3_mm=t43.get((s, cls)), cork=cork.filter(pl.col("site") == s),
            values=None if values is None else values.filter(sel), unit=unit)
        name = f"site{s}_{cls.replace(' ', '_')}.png"
        with atomic_path(plot_dir / name) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    if site is None and vehicle is None:
        fig = speed_displacement_grid(obs, reference_speed_kmh=reference_speed, table_4_3=t43, cork=cork,
                                      values=values, unit=unit)
        with atomic_path(plot_dir / "speed_displacement_grid.png") as tmp:
            fig.savefig(tmp, format="png", dpi=100)

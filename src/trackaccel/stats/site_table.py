"""The site statistics table: per site and vehicle class the count, mean, scatter, the speed line
and the estimate at 110 km/h, with the pooling tests; filtering it and its JSON rows.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence

import numpy as np
import polars as pl

from trackaccel.catalog import VEHICLE_CLASSES, Catalog, normalise_class
from trackaccel.errors import ParameterError
from trackaccel.stats.observations import load_observations
from trackaccel.stats.pooled import MODELS
from trackaccel.stats.pooling import FTest, pooling_check_from_observations
from trackaccel.stats.regression import REFERENCE_SPEED_KMH, speed_regression

log = logging.getLogger("trackaccel")


_STAT_SCHEMA = {
    "n": pl.Int64, "n_runs": pl.Int64, "n_speeds": pl.Int64, "speed_min_kmh": pl.Float64,
    "speed_max_kmh": pl.Float64, "mean_mm": pl.Float64, "sd_mm": pl.Float64,
    "slope_mm_per_kmh": pl.Float64, "intercept_mm": pl.Float64, "residual_sd_mm": pl.Float64,
    "reference_speed_kmh": pl.Float64, "at_speed_mm": pl.Float64, "ci95_low_mm": pl.Float64,
    "ci95_high_mm": pl.Float64, "method": pl.String, "extrapolated": pl.Boolean,
    "unit": pl.String, "source": pl.String, "model": pl.String, "df_resid": pl.Int64,
    "confidence": pl.Float64, "at_speed_se_mm": pl.Float64, "slope_se_mm_per_kmh": pl.Float64,
    "cov_at_speed_slope": pl.Float64, "equal_slopes_f": pl.Float64, "equal_slopes_df_num": pl.Int64,
    "equal_slopes_df_den": pl.Int64, "equal_slopes_p": pl.Float64, "pooling_f": pl.Float64,
    "pooling_df_num": pl.Int64, "pooling_df_den": pl.Int64, "pooling_p": pl.Float64,
}


def _test_cols(prefix: str, t: FTest | None) -> dict:
    if t is None:
        return {f"{prefix}_f": None, f"{prefix}_df_num": None, f"{prefix}_df_den": None, f"{prefix}_p": None}
    return {f"{prefix}_f": t.f, f"{prefix}_df_num": t.df_num, f"{prefix}_df_den": t.df_den, f"{prefix}_p": t.p_value}


def site_statistics(
    table: pl.DataFrame | str | os.PathLike[str] | Catalog,
    *,
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    by: Sequence[str] = ("site", "vehicle_class"),
    unit: str = "run",
    confidence: float = 0.95,
    source: str | None = None,
    model: str = "pooled",
) -> pl.DataFrame:
    """Per-group count, mean, SD, speed regression and estimate at a reference speed.

    Parameters
    ----------
    table : polars.DataFrame, path or Catalog
        A results table (see the module docstring), a CSV/Parquet path or folder, or a
        :class:`~trackaccel.catalog.Catalog` (its measured table, ``peak_displacements``).
    reference_speed_kmh : float [km/h], default 110
    by : sequence of str, default ("site", "vehicle_class")
        Grouping columns (any of ``site``, ``vehicle_class``).
    unit : {"run", "bogie", "value"}, default "run"
        Unit of observation (see ``docs/stats.md``).
    confidence : float, default 0.95
        Confidence level of the interval (the column names keep ``ci95`` for the contract).
    source : str, optional
        Recorded in the ``source`` column (default: the file name, or ``"table"``).
    model : {"pooled", "per-site"}, default "pooled"
        ``"pooled"``: one linear model over all groups (:func:`pooled_regression`: an intercept
        per group, one speed slope per vehicle class, one residual variance), so a site with few
        runs borrows the slope and the variance from the others; the equal-slopes F tests of
        :func:`pooling_check` are in the ``equal_slopes_*`` (the row's class) and ``pooling_*``
        (all classes) columns. ``"per-site"``: a separate least-squares line per group
        (:func:`speed_regression`), the thesis's method.

    Returns
    -------
    polars.DataFrame
        One row per group: the ``by`` columns, then ``n`` (observations), ``n_runs``,
        ``n_speeds``, ``speed_min_kmh``, ``speed_max_kmh``, ``mean_mm``, ``sd_mm`` (ddof = 1),
        ``slope_mm_per_kmh``, ``intercept_mm`` (line value at 0 km/h), ``residual_sd_mm``,
        ``reference_speed_kmh``, ``at_speed_mm``, ``ci95_low_mm``, ``ci95_high_mm``, ``method``,
        ``extrapolated`` (v0 outside the group's speeds), ``unit``, ``source``, ``model``,
        ``df_resid`` (degrees of freedom of the interval), ``confidence``, ``at_speed_se_mm``,
        ``slope_se_mm_per_kmh``, ``cov_at_speed_slope`` (for the band, :func:`row_band`),
        ``equal_slopes_f/df_num/df_den/p`` and ``pooling_f/df_num/df_den/p``. Groups are ordered
        by site and by class in the order of :data:`~trackaccel.catalog.VEHICLE_CLASSES`.

    References
    ----------
    Thesis sec. 4.10, Figs 4.20-4.27 and Table 4.3.
    """
    by = tuple(by)
    for b in by:
        if b not in ("site", "vehicle_class"):
            raise ParameterError(f"cannot group by {b!r} (choose from site, vehicle_class)")
    if model not in MODELS:
        raise ParameterError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    obs, src = load_observations(table, unit=unit, source=source)
    groups = obs.group_by(list(by), maintain_order=True).agg(pl.all()) if by else obs.select(pl.all().implode())
    check = None
    if model == "pooled":
        check = pooling_check_from_observations(obs, by=by, reference_speed_kmh=reference_speed_kmh,
                                                confidence=confidence)
    rows = []
    for g in groups.iter_rows(named=True):
        x = np.asarray(g["speed_kmh"], dtype=float)
        y = np.asarray(g["displacement_mm"], dtype=float)
        runs = {r for r in g["run"] if r is not None}
        common = {
            **{b: g[b] for b in by},
            "n": int(x.size),
            "n_runs": len(runs) if runs else None,
            "n_speeds": int(np.unique(x).size),
            "speed_min_kmh": float(x.min()),
            "speed_max_kmh": float(x.max()),
            "mean_mm": float(y.mean()),
            "sd_mm": float(y.std(ddof=1)) if y.size > 1 else math.nan,
            "reference_speed_kmh": float(reference_speed_kmh),
            "unit": unit,
            "source": src,
            "model": model,
            "confidence": float(confidence),
        }
        if check is None:
            reg = speed_regression(x, y, reference_speed_kmh=reference_speed_kmh, confidence=confidence)
            fields = {
                "slope_mm_per_kmh": reg.slope, "intercept_mm": reg.intercept, "residual_sd_mm": reg.residual_sd,
                "at_speed_mm": reg.at_speed, "ci95_low_mm": reg.ci_low, "ci95_high_mm": reg.ci_high,
                "method": reg.method, "extrapolated": reg.extrapolated, "df_resid": reg.dof,
                "at_speed_se_mm": reg.at_speed_se, "slope_se_mm_per_kmh": reg.slope_se,
                "cov_at_speed_slope": reg.cov_at_slope, **_test_cols("equal_slopes", None),
                **_test_cols("pooling", None),
            }
        else:
            fit = check.fit
            ln = fit.lines[tuple(g[b] for b in by)]
            cls_test = check.by_class.get(g["vehicle_class"]) if "vehicle_class" in by else check.equal_slopes
            fields = {
                "slope_mm_per_kmh": ln.slope, "intercept_mm": ln.at_speed - ln.slope * float(reference_speed_kmh),
                "residual_sd_mm": fit.residual_sd, "at_speed_mm": ln.at_speed, "ci95_low_mm": ln.ci_low,
                "ci95_high_mm": ln.ci_high, "method": ln.method, "extrapolated": ln.extrapolated,
                "df_resid": fit.df_resid, "at_speed_se_mm": ln.at_speed_se, "slope_se_mm_per_kmh": ln.slope_se,
                "cov_at_speed_slope": ln.cov_at_slope, **_test_cols("equal_slopes", cls_test),
                **_test_cols("pooling", check.equal_slopes),
            }
        rows.append({**common, **fields})
    schema = {**{b: (pl.Int64 if b == "site" else pl.String) for b in by}, **_STAT_SCHEMA}
    out = pl.DataFrame([{k: r[k] for k in schema} for r in rows], schema=schema, orient="row")
    # NaN -> null for the undefined cells, so Parquet/CSV/JSON all show "missing"
    out = out.with_columns([pl.col(c).fill_nan(None) for c, t in schema.items() if t == pl.Float64])
    order = {c: i for i, c in enumerate(VEHICLE_CLASSES)}
    sort_cols = []
    if "site" in by:
        sort_cols.append(pl.col("site"))
    if "vehicle_class" in by:
        sort_cols.append(pl.col("vehicle_class").replace_strict(order, default=len(order), return_dtype=pl.Int64))
    return out.sort(sort_cols) if sort_cols else out


def filter_statistics(stats: pl.DataFrame, *, site: int | None = None, vehicle: str | None = None) -> pl.DataFrame:
    """Rows of a :func:`site_statistics` result for one site and/or vehicle class."""
    out = stats
    if site is not None:
        if site not in (1, 2, 3, 4):
            raise ParameterError(f"site must be 1, 2, 3 or 4, got {site}")
        out = out.filter(pl.col("site") == site)
    if vehicle is not None:
        out = out.filter(pl.col("vehicle_class") == normalise_class(vehicle))
    return out


def stats_rows_for_json(stats: pl.DataFrame) -> list[dict]:
    """The ``--json`` rows: contract keys first (``site``, ``vehicle``, ``n``, ``mean_mm``,
    ``sd_mm``, ``at_speed_mm``, ``ci95_mm`` = [low, high], ``slope_mm_per_kmh``,
    ``reference_speed_kmh``, ``source``), then the remaining columns."""
    out = []
    for r in stats.iter_rows(named=True):
        row = {
            "site": r.get("site"), "vehicle": r.get("vehicle_class"), "n": r["n"], "mean_mm": r["mean_mm"],
            "sd_mm": r["sd_mm"], "at_speed_mm": r["at_speed_mm"], "ci95_mm": [r["ci95_low_mm"], r["ci95_high_mm"]],
            "slope_mm_per_kmh": r["slope_mm_per_kmh"], "reference_speed_kmh": r["reference_speed_kmh"],
            "source": r["source"],
        }
        for k, v in r.items():
            if k not in row and k not in ("vehicle_class", "ci95_low_mm", "ci95_high_mm"):
                row[k] = v
        out.append(row)
    return out

"""Site statistics of peak sleeper displacement: per site and vehicle class, against speed.

From the thesis's measured table (``peak_displacements.csv``) or any results table with the same
key columns, this module gives per site and vehicle class the count, mean and standard deviation
of the peak displacement, a least-squares regression of peak displacement on speed with its 95 %
confidence band, and the estimate at a reference speed (110 km/h, as Table 4.3) with a 95 %
confidence interval of the mean response (Student t).

Input columns (see ``docs/stats.md``)
-------------------------------------
required
    ``site`` (1-4), ``speed_kmh`` [km/h, 0-200], and a displacement column: ``displacement_mm``
    or ``peak_displacement_mm`` [mm].
vehicle (one of, in this order of preference)
    ``vehicle_class`` (a class label), ``vehicle`` (one vehicle id per row, e.g. ``GM46``,
    ``4228``) or ``vehicles`` (the window's bogie owners, ``|``-separated, e.g. ``GM46|GM47``; a
    window whose vehicles fall in several classes counts once for each class it contains).
optional
    ``run`` (needed for the ``"bogie"`` and ``"run"`` units), ``letter`` or ``window`` (bogie key).

Unit of observation
-------------------
``"run"`` (default)
    the largest value of the class in each run (the train maximum per class). This is the unit
    whose regression reproduces Table 4.3 (see ``docs/stats.md``: within 0.2 mm in 6 of 8 cells).
``"bogie"``
    the largest value per bogie window and vehicle (``run``, ``letter``/``window``, ``vehicle``).
``"value"``
    every row (each axle column of the result tables).

References
----------
Thesis sec. 4.10 (Figs 4.20-4.27, Table 4.3), sec. 4.6 (Table 4.1), Appendix 3 result tables.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from scipy import stats as sps

from trackaccel.catalog import VEHICLE_CLASSES, Catalog, normalise_class, vehicle_class
from trackaccel.errors import InputError, ParameterError

log = logging.getLogger("trackaccel")

#: Table 4.3's reference speed [km/h].
REFERENCE_SPEED_KMH = 110.0
UNITS = ("run", "bogie", "value")
DISPLACEMENT_COLUMNS = ("displacement_mm", "peak_displacement_mm")
#: Table 4.3 row (``site_displacements_110.source``) of each class that Table 4.3 reports.
TABLE_4_3_SOURCE = {
    "GM": "GM locomotive (double-integrated accelerometer)",
    "AQMH 4228": "AQMH 4228 (double-integrated accelerometer)",
}
CORK_SOURCE = "cork block (whole train, maximum)"


# ----------------------------------------------------------------------------------------------
# regression
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Regression:
    """Least-squares line ``d = intercept + slope * v`` of displacement on speed.

    Attributes
    ----------
    n : int  number of observations
    n_speeds : int  number of distinct speeds
    slope : float [mm per km/h]
    intercept : float [mm]
    residual_sd : float [mm]  ``s = sqrt(SSE / (n - 2))``
    dof : int  degrees of freedom of the interval (``n - 2``; ``n - 1`` for the one-speed mean)
    x_mean : float [km/h]
    sxx : float [(km/h)^2]  ``sum((v - x_mean)^2)``
    confidence : float  e.g. 0.95
    reference_speed_kmh : float [km/h]
    at_speed : float [mm]  estimate at the reference speed
    ci_low, ci_high : float [mm]  confidence interval of the mean response at the reference speed
    method : str  ``"regression"``, ``"line through two points (no interval)"``,
        ``"mean at the reference speed (one speed)"``, ``"one speed only (no estimate)"`` or
        ``"no data"``
    extrapolated : bool  reference speed outside the measured speed range
    speed_min, speed_max : float [km/h]
    """

    n: int
    n_speeds: int
    slope: float
    intercept: float
    residual_sd: float
    dof: int
    x_mean: float
    sxx: float
    confidence: float
    reference_speed_kmh: float
    at_speed: float
    ci_low: float
    ci_high: float
    method: str
    extrapolated: bool
    speed_min: float
    speed_max: float

    @property
    def has_line(self) -> bool:
        return math.isfinite(self.slope)

    def predict(self, speed_kmh: np.ndarray | float) -> np.ndarray:
        """Line value [mm] at ``speed_kmh`` [km/h] (NaN without a line)."""
        v = np.asarray(speed_kmh, dtype=float)
        return self.intercept + self.slope * v

    def band(self, speed_kmh: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Line and confidence band of the mean response at ``speed_kmh``.

        ``yhat -/+ t_{1-a/2, n-2} * s * sqrt(1/n + (v - vbar)^2 / Sxx)``; NaN where undefined.
        """
        v = np.asarray(speed_kmh, dtype=float)
        yhat = self.predict(v)
        if self.method != "regression":
            nan = np.full_like(yhat, np.nan)
            return yhat, nan, nan
        t = sps.t.ppf(0.5 + self.confidence / 2, self.dof)
        half = t * self.residual_sd * np.sqrt(1.0 / self.n + (v - self.x_mean) ** 2 / self.sxx)
        return yhat, yhat - half, yhat + half


def speed_regression(
    speed_kmh: Sequence[float] | np.ndarray,
    displacement_mm: Sequence[float] | np.ndarray,
    *,
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    confidence: float = 0.95,
) -> Regression:
    """Regress peak displacement on speed and estimate it at a reference speed.

    Parameters
    ----------
    speed_kmh : array_like [km/h]
    displacement_mm : array_like [mm]
    reference_speed_kmh : float [km/h], default 110 (Table 4.3)
    confidence : float, default 0.95

    Returns
    -------
    Regression
        With ``n >= 3`` observations at two or more speeds: ordinary least squares, and the
        mean-response interval ``yhat(v0) -/+ t_{n-2} s sqrt(1/n + (v0 - vbar)^2 / Sxx)``.
        Fallbacks: two points at two speeds give the line but no interval (no degrees of freedom
        left); a single speed gives no line, and the estimate is the mean with
        ``mean -/+ t_{n-1} sd / sqrt(n)`` only if that speed *is* the reference speed (never a
        flat extrapolation); no data gives NaN.

    References
    ----------
    Thesis sec. 4.10: Table 4.3 gives values "estimated from the above graphs" (Figs 4.20-4.27)
    for 110 km/h. The interval is the textbook mean-response interval (e.g. Montgomery & Runger,
    *Applied Statistics and Probability for Engineers*, sec. 11-5).
    """
    x = np.asarray(speed_kmh, dtype=float).ravel()
    y = np.asarray(displacement_mm, dtype=float).ravel()
    if x.shape != y.shape:
        raise ParameterError(f"speed and displacement differ in length ({x.size} vs {y.size})")
    if not 0 < confidence < 1:
        raise ParameterError(f"confidence must lie in (0, 1), got {confidence}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ParameterError("speed and displacement must be finite (drop NaN rows first)")
    v0 = float(reference_speed_kmh)
    if not 0 <= v0 <= 200:
        raise ParameterError(f"reference speed must lie in 0-200 km/h, got {v0}")
    n = x.size
    nan = math.nan
    if n == 0:
        return Regression(0, 0, nan, nan, nan, 0, nan, nan, confidence, v0, nan, nan, nan, "no data", False, nan, nan)
    speeds = np.unique(x)
    xm, ym = float(x.mean()), float(y.mean())
    sxx = float(np.sum((x - xm) ** 2))
    lo, hi = float(x.min()), float(x.max())
    extrap = bool(v0 < lo or v0 > hi)
    if speeds.size == 1:
        if speeds[0] == v0:
            if n >= 2:
                sd = float(y.std(ddof=1))
                t = sps.t.ppf(0.5 + confidence / 2, n - 1)
                half = t * sd / math.sqrt(n)
                return Regression(n, 1, nan, nan, sd, n - 1, xm, sxx, confidence, v0, ym, ym - half, ym + half,
                                  "mean at the reference speed (one speed)", False, lo, hi)
            return Regression(n, 1, nan, nan, nan, 0, xm, sxx, confidence, v0, ym, nan, nan,
                              "mean at the reference speed (one speed)", False, lo, hi)
        return Regression(n, 1, nan, nan, nan, 0, xm, sxx, confidence, v0, nan, nan, nan,
                          "one speed only (no estimate)", True, lo, hi)
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = ym - slope * xm
    at = intercept + slope * v0
    if n == 2:
        return Regression(n, 2, slope, intercept, nan, 0, xm, sxx, confidence, v0, at, nan, nan,
                          "line through two points (no interval)", extrap, lo, hi)
    resid = y - (intercept + slope * x)
    s = math.sqrt(float(np.sum(resid**2)) / (n - 2))
    t = sps.t.ppf(0.5 + confidence / 2, n - 2)
    half = t * s * math.sqrt(1.0 / n + (v0 - xm) ** 2 / sxx)
    return Regression(n, int(speeds.size), slope, intercept, s, n - 2, xm, sxx, confidence, v0, at,
                      at - half, at + half, "regression", extrap, lo, hi)


# ----------------------------------------------------------------------------------------------
# input tables
# ----------------------------------------------------------------------------------------------


def read_results_table(path: str | os.PathLike[str]) -> pl.DataFrame:
    """Read a results table from CSV, Parquet, or a (hive-partitioned) folder of Parquet files."""
    p = Path(path)
    if not p.exists():
        raise InputError(p, "results table not found")
    try:
        if p.is_dir():
            df = _read_parquet_folder(p)
        elif p.suffix.lower() == ".csv":
            df = pl.read_csv(p, infer_schema_length=None)
        elif p.suffix.lower() in (".parquet", ".pq"):
            df = pl.read_parquet(p)
        else:
            raise InputError(p, "unknown table format (expected .csv, .parquet or a folder of .parquet)")
    except InputError:
        raise
    except Exception as err:  # polars/pyarrow parse errors: one line, file named
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise InputError(p, f"cannot read table: {msg}") from None
    if df.height == 0:
        raise InputError(p, "empty table (no rows)")
    return df


def _read_parquet_folder(folder: Path) -> pl.DataFrame:
    """Read every ``*.parquet`` under ``folder`` (hive ``key=value`` folders become columns).

    A file that cannot be read is skipped with a warning naming it (a batch continues past a bad
    file); the folder is an error only if no file can be read.
    """
    files = sorted(folder.rglob("*.parquet"))
    if not files:
        raise InputError(folder, "no .parquet files in this folder")
    parts, bad = [], []
    for f in files:
        try:
            df = pl.read_parquet(f)
        except Exception as err:  # a corrupt or truncated part
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            log.warning("%s: skipped, cannot read Parquet: %s", f, msg)
            bad.append(f)
            continue
        for seg in f.relative_to(folder).parent.parts:
            key, eq, val = seg.partition("=")
            if eq and key not in df.columns:
                lit = int(val) if val.lstrip("-").isdigit() else val
                df = df.with_columns(pl.lit(lit).alias(key))
        parts.append(df)
    if not parts:
        raise InputError(folder, f"none of the {len(files)} .parquet files could be read")
    if bad:
        log.warning("%s: %d of %d Parquet files skipped", folder, len(bad), len(files))
    return pl.concat(parts, how="diagonal_relaxed")


def observations(
    table: pl.DataFrame,
    *,
    unit: str = "run",
    source: str = "table",
    line_offset: int = 2,
) -> pl.DataFrame:
    """Validate a results table and reduce it to one row per observation.

    Parameters
    ----------
    table : polars.DataFrame
        See the module docstring for the columns.
    unit : {"run", "bogie", "value"}
        Unit of observation.
    source : str
        Name used in error messages (the file).
    line_offset : int
        Added to the 0-based row index to give the line named in errors (2 for a CSV with a
        header; 1 gives 1-based row numbers).

    Returns
    -------
    polars.DataFrame
        ``site``, ``vehicle_class``, ``speed_kmh``, ``displacement_mm``, ``run`` (null if absent),
        ``n_values`` (rows reduced into this observation).
    """
    if unit not in UNITS:
        raise ParameterError(f"unit must be one of {', '.join(UNITS)}, got {unit!r}")
    cols = set(table.columns)
    for c in ("site", "speed_kmh"):
        if c not in cols:
            raise InputError(source, "missing required column", field=c)
    disp = next((c for c in DISPLACEMENT_COLUMNS if c in cols), None)
    if disp is None:
        raise InputError(source, "missing displacement column (displacement_mm or peak_displacement_mm)",
                         field="displacement_mm")
    vcol = next((c for c in ("vehicle_class", "vehicle", "vehicles") if c in cols), None)
    if vcol is None:
        raise InputError(source, "missing vehicle column (vehicle_class, vehicle or vehicles)", field="vehicle")
    if unit != "value" and "run" not in cols:
        raise InputError(source, f"unit {unit!r} needs a 'run' column (or use unit='value')", field="run")

    df = table.with_row_index("_row")
    num = {}
    for c in ("site", "speed_kmh", disp):
        s = df[c]
        cast = s.cast(pl.Float64, strict=False)
        bad = (cast.is_null() | cast.is_nan()) if cast.dtype == pl.Float64 else cast.is_null()
        if bad.any():
            i = int(bad.arg_max())
            raise InputError(source, f"missing or non-numeric value {s[i]!r}", line=i + line_offset, field=c)
        num[c] = cast
    checks = [
        ("site", num["site"].is_in([1.0, 2.0, 3.0, 4.0]).not_(), "site must be 1, 2, 3 or 4"),
        ("speed_kmh", (num["speed_kmh"] < 0) | (num["speed_kmh"] > 200), "speed out of range 0-200 km/h"),
        (disp, (num[disp] < 0) | (num[disp] > 100), "peak displacement out of range 0-100 mm"),
    ]
    for c, bad, what in checks:
        if bad.any():
            i = int(bad.arg_max())
            raise InputError(source, f"{what}: {df[c][i]!r}", line=i + line_offset, field=c)
    vs = df[vcol].cast(pl.String, strict=False)
    if vs.is_null().any() or (vs.str.strip_chars() == "").any():
        i = int((vs.is_null() | (vs.str.strip_chars() == "")).arg_max())
        raise InputError(source, "missing vehicle", line=i + line_offset, field=vcol)

    if vcol == "vehicle_class":
        classes = []
        for i, v in enumerate(vs.to_list()):
            try:
                classes.append([normalise_class(v)])
            except ParameterError as err:
                raise InputError(source, str(err), line=i + line_offset, field=vcol) from None
    elif vcol == "vehicle":
        classes = [[vehicle_class(v)] for v in vs.to_list()]
    else:
        classes = [sorted({vehicle_class(x) for x in v.split("|") if x.strip()}) for v in vs.to_list()]

    out = pl.DataFrame({
        "_row": df["_row"],
        "site": num["site"].cast(pl.Int64),
        "speed_kmh": num["speed_kmh"],
        "displacement_mm": num[disp],
        "run": df["run"].cast(pl.Int64, strict=False) if "run" in cols else pl.Series("run", [None] * df.height, dtype=pl.Int64),
        "vehicle_class": pl.Series("vehicle_class", classes, dtype=pl.List(pl.String)),
        "_bogie": _bogie_key(df, vcol),
    }).explode("vehicle_class")
    if unit != "value" and out["run"].is_null().any():
        i = int(out["run"].is_null().arg_max())
        raise InputError(source, "missing or non-integer run", line=int(out["_row"][i]) + line_offset, field="run")
    if unit == "value":
        res = out.with_columns(n_values=pl.lit(1, dtype=pl.UInt32))
    else:
        keys = ["site", "vehicle_class", "run"] + (["_bogie"] if unit == "bogie" else [])
        # each run has one speed; a run logged at two speeds is an error in the table
        nspeed = out.group_by("run").agg(pl.col("speed_kmh").n_unique().alias("k"), pl.col("_row").min())
        if (nspeed["k"] > 1).any():
            r = nspeed.filter(pl.col("k") > 1).row(0, named=True)
            raise InputError(source, f"run {r['run']} appears with more than one speed", line=r["_row"] + line_offset, field="speed_kmh")
        res = out.group_by(keys, maintain_order=True).agg(
            pl.col("speed_kmh").first(), pl.col("displacement_mm").max(), pl.len().alias("n_values"),
        )
    return res.select("site", "vehicle_class", "speed_kmh", "displacement_mm", "run", "n_values").sort(
        "site", "vehicle_class", "speed_kmh", "run", maintain_order=True
    )


def _bogie_key(df: pl.DataFrame, vcol: str) -> pl.Series:
    parts = [c for c in ("letter", "window") if c in df.columns]
    if vcol == "vehicle":
        parts.append("vehicle")
    if not parts:
        return pl.Series("_bogie", [str(i) for i in range(df.height)])
    return df.select(pl.concat_str([pl.col(c).cast(pl.String) for c in parts], separator="/").alias("_bogie"))["_bogie"]


# ----------------------------------------------------------------------------------------------
# site statistics
# ----------------------------------------------------------------------------------------------

STAT_COLUMNS = (
    "n", "n_runs", "n_speeds", "speed_min_kmh", "speed_max_kmh", "mean_mm", "sd_mm",
    "slope_mm_per_kmh", "intercept_mm", "residual_sd_mm", "reference_speed_kmh", "at_speed_mm",
    "ci95_low_mm", "ci95_high_mm", "method", "extrapolated", "unit", "source",
)


def site_statistics(
    table: pl.DataFrame | str | os.PathLike[str] | Catalog,
    *,
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    by: Sequence[str] = ("site", "vehicle_class"),
    unit: str = "run",
    confidence: float = 0.95,
    source: str | None = None,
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

    Returns
    -------
    polars.DataFrame
        One row per group: the ``by`` columns, then ``n`` (observations), ``n_runs``,
        ``n_speeds``, ``speed_min_kmh``, ``speed_max_kmh``, ``mean_mm``, ``sd_mm`` (ddof = 1),
        ``slope_mm_per_kmh``, ``intercept_mm``, ``residual_sd_mm``, ``reference_speed_kmh``,
        ``at_speed_mm``, ``ci95_low_mm``, ``ci95_high_mm``, ``method``, ``extrapolated``, ``unit``,
        ``source``. Groups are ordered by site and by class in the order of
        :data:`~trackaccel.catalog.VEHICLE_CLASSES`.

    References
    ----------
    Thesis sec. 4.10, Figs 4.20-4.27 and Table 4.3.
    """
    by = tuple(by)
    for b in by:
        if b not in ("site", "vehicle_class"):
            raise ParameterError(f"cannot group by {b!r} (choose from site, vehicle_class)")
    obs, src = load_observations(table, unit=unit, source=source)
    groups = obs.group_by(list(by), maintain_order=True).agg(pl.all()) if by else obs.select(pl.all().implode())
    rows = []
    for g in groups.iter_rows(named=True):
        x = np.asarray(g["speed_kmh"], dtype=float)
        y = np.asarray(g["displacement_mm"], dtype=float)
        reg = speed_regression(x, y, reference_speed_kmh=reference_speed_kmh, confidence=confidence)
        runs = {r for r in g["run"] if r is not None}
        rows.append({
            **{b: g[b] for b in by},
            "n": int(x.size),
            "n_runs": len(runs) if runs else None,
            "n_speeds": reg.n_speeds,
            "speed_min_kmh": reg.speed_min,
            "speed_max_kmh": reg.speed_max,
            "mean_mm": float(y.mean()),
            "sd_mm": float(y.std(ddof=1)) if y.size > 1 else math.nan,
            "slope_mm_per_kmh": reg.slope,
            "intercept_mm": reg.intercept,
            "residual_sd_mm": reg.residual_sd,
            "reference_speed_kmh": float(reference_speed_kmh),
            "at_speed_mm": reg.at_speed,
            "ci95_low_mm": reg.ci_low,
            "ci95_high_mm": reg.ci_high,
            "method": reg.method,
            "extrapolated": reg.extrapolated,
            "unit": unit,
            "source": src,
        })
    schema = {**{b: (pl.Int64 if b == "site" else pl.String) for b in by},
              "n": pl.Int64, "n_runs": pl.Int64, "n_speeds": pl.Int64, "speed_min_kmh": pl.Float64,
              "speed_max_kmh": pl.Float64, "mean_mm": pl.Float64, "sd_mm": pl.Float64,
              "slope_mm_per_kmh": pl.Float64, "intercept_mm": pl.Float64, "residual_sd_mm": pl.Float64,
              "reference_speed_kmh": pl.Float64, "at_speed_mm": pl.Float64, "ci95_low_mm": pl.Float64,
              "ci95_high_mm": pl.Float64, "method": pl.String, "extrapolated": pl.Boolean,
              "unit": pl.String, "source": pl.String}
    out = pl.DataFrame(rows, schema=schema, orient="row")
    # NaN -> null for the undefined cells, so Parquet/CSV/JSON all show "missing"
    out = out.with_columns([pl.col(c).fill_nan(None) for c, t in schema.items() if t == pl.Float64])
    order = {c: i for i, c in enumerate(VEHICLE_CLASSES)}
    sort_cols = []
    if "site" in by:
        sort_cols.append(pl.col("site"))
    if "vehicle_class" in by:
        sort_cols.append(pl.col("vehicle_class").replace_strict(order, default=len(order), return_dtype=pl.Int64))
    return out.sort(sort_cols) if sort_cols else out


def load_observations(table, *, unit: str = "run", source: str | None = None) -> tuple[pl.DataFrame, str]:
    """Observations (see :func:`observations`) from a DataFrame, a path or a Catalog, and the source name."""
    if isinstance(table, Catalog):
        src = source or str(table.file("peak_displacements"))
        return observations(table.peak_displacements.drop("_line"), unit=unit, source=src), src
    if isinstance(table, (str, os.PathLike)):
        p = Path(table)
        df = read_results_table(p)
        offset = 2 if p.suffix.lower() == ".csv" else 1
        return observations(df, unit=unit, source=str(p), line_offset=offset), source or str(p)
    if isinstance(table, pl.DataFrame):
        src = source or "table"
        return observations(table, unit=unit, source=src, line_offset=1), src
    raise ParameterError(f"table must be a polars DataFrame, a path or a Catalog, not {type(table).__name__}")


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


# ----------------------------------------------------------------------------------------------
# comparison with the thesis
# ----------------------------------------------------------------------------------------------


def compare_with_table_4_3(stats: pl.DataFrame, catalog: Catalog, *, threshold_mm: float = 0.3) -> pl.DataFrame:
    """Set :func:`site_statistics` estimates beside Table 4.3 (GM and AQMH 4228 rows).

    Returns
    -------
    polars.DataFrame
        ``site``, ``vehicle_class``, ``at_speed_mm``, ``ci95_low_mm``, ``ci95_high_mm``,
        ``table_mm`` (Table 4.3), ``diff_mm`` (ours - thesis), ``table_in_ci``,
        ``exceeds_threshold`` (``|diff| > threshold_mm``), ``cork_mm`` (Table 4.3's cork row).
    """
    t = catalog.site_displacements_110
    cork = {r["site"]: r["displacement_mm"] for r in t.filter(pl.col("source") == CORK_SOURCE).iter_rows(named=True)}
    rows = []
    for cls, src in TABLE_4_3_SOURCE.items():
        for r in t.filter(pl.col("source") == src).iter_rows(named=True):
            s = stats.filter((pl.col("site") == r["site"]) & (pl.col("vehicle_class") == cls))
            ours = s.row(0, named=True) if s.height else {}
            at = ours.get("at_speed_mm")
            lo, hi = ours.get("ci95_low_mm"), ours.get("ci95_high_mm")
            diff = None if at is None else at - r["displacement_mm"]
            rows.append({
                "site": r["site"], "vehicle_class": cls, "at_speed_mm": at, "ci95_low_mm": lo,
                "ci95_high_mm": hi, "table_mm": r["displacement_mm"], "diff_mm": diff,
                "table_in_ci": None if lo is None or hi is None else bool(lo <= r["displacement_mm"] <= hi),
                "exceeds_threshold": None if diff is None else bool(abs(diff) > threshold_mm),
                "cork_mm": cork.get(r["site"]),
            })
    return pl.DataFrame(rows, schema={"site": pl.Int64, "vehicle_class": pl.String, "at_speed_mm": pl.Float64,
                                      "ci95_low_mm": pl.Float64, "ci95_high_mm": pl.Float64, "table_mm": pl.Float64,
                                      "diff_mm": pl.Float64, "table_in_ci": pl.Boolean,
                                      "exceeds_threshold": pl.Boolean, "cork_mm": pl.Float64}).sort("vehicle_class", "site")


def cork_block_maxima(catalog: Catalog, site: int | None = None) -> pl.DataFrame:
    """Table 4.1's cork-block maxima (whole train) [mm], optionally for one site."""
    df = catalog.cork_blocks.drop("_line")
    return df if site is None else df.filter(pl.col("site") == site)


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


__all__ = [
    "REFERENCE_SPEED_KMH", "UNITS", "Regression", "speed_regression", "observations", "read_results_table",
    "site_statistics", "load_observations", "filter_statistics", "compare_with_table_4_3", "cork_block_maxima", "stats_rows_for_json",
]

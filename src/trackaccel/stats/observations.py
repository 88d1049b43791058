"""The statistics' input: a results table (CSV, Parquet or a partitioned folder) or the thesis's
measured table, validated and reduced to one observation per unit (run, bogie or value).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import polars as pl

from trackaccel.catalog import Catalog, normalise_class, vehicle_class
from trackaccel.errors import InputError, ParameterError

log = logging.getLogger("trackaccel")


UNITS = ("run", "bogie", "value")


DISPLACEMENT_COLUMNS = ("displacement_mm", "peak_displacement_mm")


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
            i = int(bad.arg_max() or 0)
            raise InputError(source, f"missing or non-numeric value {s[i]!r}", line=i + line_offset, field=c)
        num[c] = cast
    checks = [
        ("site", num["site"].is_in([1.0, 2.0, 3.0, 4.0]).not_(), "site must be 1, 2, 3 or 4"),
        ("speed_kmh", (num["speed_kmh"] < 0) | (num["speed_kmh"] > 200), "speed out of range 0-200 km/h"),
        (disp, (num[disp] < 0) | (num[disp] > 100), "peak displacement out of range 0-100 mm"),
    ]
    for c, bad, what in checks:
        if bad.any():
            i = int(bad.arg_max() or 0)
            raise InputError(source, f"{what}: {df[c][i]!r}", line=i + line_offset, field=c)
    vs = df[vcol].cast(pl.String, strict=False)
    if vs.is_null().any() or (vs.str.strip_chars() == "").any():
        i = int((vs.is_null() | (vs.str.strip_chars() == "")).arg_max() or 0)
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
        i = int(out["run"].is_null().arg_max() or 0)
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
    parts: list[str] = [c for c in ("letter", "window") if c in df.columns]
    if vcol == "vehicle":
        parts.append("vehicle")
    if not parts:
        return pl.Series("_bogie", [str(i) for i in range(df.height)])
    return df.select(pl.concat_str([pl.col(c).cast(pl.String) for c in parts], separator="/").alias("_bogie"))["_bogie"]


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

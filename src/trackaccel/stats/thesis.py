"""Comparison of the site statistics with the thesis: Table 4.3's 110 km/h estimates and the cork
block maxima (Table 4.1).
"""

from __future__ import annotations

import logging

import polars as pl

from trackaccel.catalog import Catalog

log = logging.getLogger("trackaccel")


#: Table 4.3 row (``site_displacements_110.source``) of each class that Table 4.3 reports.
TABLE_4_3_SOURCE = {
    "GM": "GM locomotive (double-integrated accelerometer)",
    "AQMH 4228": "AQMH 4228 (double-integrated accelerometer)",
}


CORK_SOURCE = "cork block (whole train, maximum)"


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

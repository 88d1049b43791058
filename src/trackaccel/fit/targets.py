"""The targets of a fit: each vehicle's site statistic at the reference speed (measured table or
Table 4.3), with its confidence interval.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from trackaccel import stats
from trackaccel.catalog import load_catalog, resolve_catalog_path
from trackaccel.errors import ParameterError
from trackaccel.fit.result import FIT_VEHICLES, STATS_VEHICLE_LABELS, Target

log = logging.getLogger("trackaccel")


#: Target sources besides a path to a results table.
SOURCES = ("measured", "table4.3")


#: Models of the site statistics behind the targets (:data:`trackaccel.stats.MODELS`).
STATS_MODELS = ("pooled", "per-site")


def _vehicle_key(label: str) -> str | None:
    s = str(label).strip().lower()
    for key, names in STATS_VEHICLE_LABELS.items():
        if s in names or s.replace(" ", "") in {n.replace(" ", "") for n in names}:
            return key
    return None


def load_targets(
    site: int,
    vehicles: Sequence[str] = ("gm", "aqmh4228"),
    source: str = "measured",
    reference_speed_kmh: float = 110.0,
    catalog: str | None = None,
    stats_model: str = "pooled",
) -> list[Target]:
    """The displacements to match for a site, one per vehicle.

    Parameters
    ----------
    site : int
        1-4.
    vehicles : sequence of str
        Fit vehicle keys (``"gm"``, ``"aqmh4228"``).
    source : str
        ``"measured"``: the site statistics (:func:`trackaccel.stats.site_statistics`) of the
        thesis's measured peak-displacement table, estimate and 95% interval at the reference
        speed. ``"table4.3"``: the thesis's own read-off values (Table 4.3, 110 km/h only, no
        interval). Any other value is a path to a results table (Parquet or CSV, as written by
        ``trackaccel batch``), whose site statistics are used.
    reference_speed_kmh : float [km/h]
    catalog : str, optional
        Catalog folder (default ``raw/catalog``).
    stats_model : {"pooled", "per-site"}
        Model of the site statistics (:func:`trackaccel.stats.site_statistics`): the pooled
        linear model over all sites (default; a finite interval at site 4) or the per-site line.

    Returns
    -------
    list of Target

    References
    ----------
    Thesis section 4.10, Table 4.3.
    """
    if site not in (1, 2, 3, 4):
        raise ParameterError(f"site must be 1, 2, 3 or 4, got {site!r}")
    for v in vehicles:
        if v not in FIT_VEHICLES:
            raise ParameterError(f"cannot fit vehicle {v!r}; choose from {', '.join(FIT_VEHICLES)}")
    if source == "table4.3":
        if abs(reference_speed_kmh - 110.0) > 1e-9:
            raise ParameterError("source table4.3 gives displacements at 110 km/h only; use reference_speed_kmh=110")
        cat = load_catalog(catalog) if catalog else load_catalog()
        df = cat.site_displacements_110
        out = []
        for v in vehicles:
            needle = "gm" if v == "gm" else "4228"
            rows = [r for r in df.iter_rows(named=True) if r["site"] == site and needle in str(r["source"]).lower()]
            if not rows:
                raise ParameterError(f"Table 4.3 has no {v} value for site {site} ({cat.file('site_displacements_110')})")
            out.append(Target(v, float(rows[0]["displacement_mm"]), None, None, f"Table 4.3 ({cat.file('site_displacements_110')})"))
        return out
    rows = _site_statistics_rows(source, site, reference_speed_kmh, catalog, stats_model)
    out = []
    for v in vehicles:
        match = [r for r in rows if _vehicle_key(r.get("vehicle", "")) == v and int(r.get("site", -1)) == site]
        if not match:
            raise ParameterError(f"site statistics ({source}) have no {v} row for site {site}")
        r = match[0]
        mm = r.get("at_speed_mm")
        if mm is None or not math.isfinite(float(mm)):
            raise ParameterError(f"site statistics ({source}): no estimate at {reference_speed_kmh:g} km/h for site {site}, {v}")
        ci = _ci_pair(r.get("ci95_mm"), float(mm))
        out.append(Target(v, float(mm), ci, r.get("n"),
                          f"site statistics ({stats_model} model) of {source} at {reference_speed_kmh:g} km/h"))
    return out


def _ci_pair(ci: Any, centre: float) -> tuple[float, float] | None:
    """Accept a (lo, hi) pair or a half-width and return (lo, hi) [mm]."""
    if ci is None:
        return None
    if isinstance(ci, (list, tuple, np.ndarray)):
        if len(ci) != 2:
            return None
        lo, hi = float(ci[0]), float(ci[1])
    else:
        h = float(ci)
        if not math.isfinite(h):
            return None
        lo, hi = centre - abs(h), centre + abs(h)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    return (min(lo, hi), max(lo, hi))


def _site_statistics_rows(source: str, site: int, speed: float, catalog: str | None,
                          stats_model: str = "pooled") -> list[dict[str, Any]]:
    """Rows of the site statistics (dicts with site, vehicle, n, at_speed_mm, ci95_mm)."""
    if source == "measured":
        table: Any = load_catalog(catalog) if catalog else load_catalog()
    else:
        table = source  # a results table path; stats reads and validates it
    df = stats.site_statistics(table, reference_speed_kmh=speed, model=stats_model)
    rows = []
    for r in df.iter_rows(named=True):
        rows.append({
            "site": r["site"],
            "vehicle": r["vehicle_class"],
            "n": r["n"],
            "at_speed_mm": r["at_speed_mm"],
            "ci95_mm": None if r["ci95_low_mm"] is None or r["ci95_high_mm"] is None
            else (r["ci95_low_mm"], r["ci95_high_mm"]),
        })
    return rows


def _target_files(source: str, catalog: str | None) -> list[Any]:
    """The files the targets were read from (for provenance)."""
    folder = resolve_catalog_path(catalog) if catalog else resolve_catalog_path()
    if source == "measured":
        return [folder / "peak_displacements.csv"]
    if source == "table4.3":
        return [folder / "site_displacements_110.csv"]
    return [source]

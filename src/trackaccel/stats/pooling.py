"""The check of the pooling: F tests of equal slopes across sites, residuals by site.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import polars as pl
from scipy import stats as sps

from trackaccel.catalog import VEHICLE_CLASSES, Catalog
from trackaccel.stats.observations import load_observations
from trackaccel.stats.pooled import PooledFit, pooled_regression
from trackaccel.stats.regression import REFERENCE_SPEED_KMH

log = logging.getLogger("trackaccel")


@dataclass(frozen=True)
class FTest:
    """Extra-sum-of-squares F test of a restricted model against a fuller one.

    ``F = ((SSR_r - SSR_f) / df_num) / (SSR_f / df_den)``, ``p = P(F(df_num, df_den) > F)``.
    """

    what: str
    f: float
    df_num: int
    df_den: int
    p_value: float

    def to_dict(self) -> dict:
        return {"test": self.what, "f": self.f, "df_num": self.df_num, "df_den": self.df_den,
                "p_value": self.p_value}


@dataclass(frozen=True, eq=False)
class PoolingCheck:
    """Does one slope per class across sites fit? (:func:`pooling_check`).

    Attributes
    ----------
    fit : PooledFit
    equal_slopes : FTest or None
        Pooled model against every group with two or more speeds having its own slope
        (None when no such test is estimable).
    by_class : dict  class -> FTest or None (only that class's groups get their own slopes)
    residuals : polars.DataFrame
        The observations with ``fitted_mm``, ``residual_mm``, ``studentized``.
    residuals_by_site : polars.DataFrame
        ``site``, ``n``, ``mean_mm``, ``sd_mm``, ``rms_mm``, ``rms_studentized``, ``max_abs_studentized``.
    equal_variance : dict
        Brown-Forsythe test (Levene, median-centred) of equal spread of the studentized residuals
        across sites: ``test``, ``statistic``, ``p_value``, ``groups``.
    residuals_by_class, equal_variance_by_class
        The same per vehicle class (the shared variance is assumed across classes too).
    """

    fit: PooledFit
    equal_slopes: FTest | None
    by_class: dict
    residuals: pl.DataFrame
    residuals_by_site: pl.DataFrame
    equal_variance: dict
    residuals_by_class: pl.DataFrame = field(default_factory=pl.DataFrame)
    equal_variance_by_class: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary (``trackaccel stats --check-pooling --json``)."""
        f = self.fit
        return {
            "model": "pooled",
            "formula": "displacement_mm ~ 0 + C(site:vehicle_class) + C(vehicle_class):(speed_kmh - v0)",
            "reference_speed_kmh": f.reference_speed_kmh,
            "nobs": f.nobs,
            "n_params": f.n_params,
            "df_resid": f.df_resid,
            "residual_sd_mm": f.residual_sd,
            "slopes_mm_per_kmh": dict(f.slopes),
            "equal_slopes": None if self.equal_slopes is None else self.equal_slopes.to_dict(),
            "equal_slopes_by_class": {c: (None if t is None else t.to_dict()) for c, t in self.by_class.items()},
            "residuals_by_site": list(self.residuals_by_site.iter_rows(named=True)),
            "equal_variance": dict(self.equal_variance),
            "residuals_by_class": list(self.residuals_by_class.iter_rows(named=True)),
            "equal_variance_by_class": dict(self.equal_variance_by_class),
        }


def _f_test(restricted: PooledFit, full: PooledFit, what: str) -> FTest | None:
    df_num = restricted.df_resid - full.df_resid
    if df_num <= 0 or full.df_resid <= 0:
        return None
    f, p, _ = full.result.compare_f_test(restricted.result)
    return FTest(what, float(f), int(df_num), int(full.df_resid), float(p))


def pooling_check_from_observations(
    obs: pl.DataFrame,
    *,
    by: Sequence[str] = ("site", "vehicle_class"),
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    confidence: float = 0.95,
) -> PoolingCheck:
    """:func:`pooling_check` on observations already reduced (see :func:`observations`)."""
    by = tuple(by)
    def fit(own_slope: Sequence[tuple] = ()) -> PooledFit:
        return pooled_regression(obs, by=by, reference_speed_kmh=reference_speed_kmh, confidence=confidence,
                                 own_slope=own_slope)

    base = fit()
    groups = list(base.lines)
    everyone = fit(groups)
    overall = _f_test(base, everyone, "equal slopes across sites, all classes (F)")
    by_class: dict = {}
    if "vehicle_class" in by:
        ci = by.index("vehicle_class")
        for cls in dict.fromkeys(g[ci] for g in groups):
            alt = fit([g for g in groups if g[ci] == cls])
            by_class[cls] = _f_test(base, alt, f"equal slopes across sites, {cls} (F)")
    resid = obs.with_columns(
        pl.Series("fitted_mm", base.fitted), pl.Series("residual_mm", base.residuals),
        pl.Series("studentized", base.studentized).fill_nan(None),
    )
    by_site, eqv = _residual_summary(resid, "site")
    by_cls, eqv_cls = _residual_summary(resid, "vehicle_class")
    return PoolingCheck(base, overall, by_class, resid, by_site, eqv, by_cls, eqv_cls)


def _residual_summary(resid: pl.DataFrame, col: str) -> tuple[pl.DataFrame, dict]:
    """Residuals summarised per value of ``col``, and a Brown-Forsythe test of equal spread."""
    none = {"test": "Brown-Forsythe", "statistic": None, "p_value": None, "groups": 0}
    if col not in resid.columns:
        return pl.DataFrame(), none
    summary = resid.group_by(col).agg(
        pl.len().alias("n"), pl.col("residual_mm").mean().alias("mean_mm"),
        pl.col("residual_mm").std().alias("sd_mm"),
        (pl.col("residual_mm") ** 2).mean().sqrt().alias("rms_mm"),
        (pl.col("studentized") ** 2).mean().sqrt().alias("rms_studentized"),
        pl.col("studentized").abs().max().alias("max_abs_studentized"),
    )
    if col == "vehicle_class":
        order = {c: i for i, c in enumerate(VEHICLE_CLASSES)}
        summary = summary.sort(pl.col(col).replace_strict(order, default=len(order), return_dtype=pl.Int64))
    else:
        summary = summary.sort(col)
    samples = [g["studentized"].drop_nulls().to_numpy() for _, g in resid.group_by(col, maintain_order=True)]
    samples = [a for a in samples if a.size >= 2]
    if len(samples) < 2:
        return summary, {**none, "groups": len(samples)}
    with np.errstate(divide="ignore", invalid="ignore"):  # no spread at all within groups: undefined
        lev = sps.levene(*samples, center="median")
    ok = math.isfinite(float(lev.statistic)) and math.isfinite(float(lev.pvalue))
    return summary, {"test": f"Brown-Forsythe (Levene, median-centred) on studentized residuals across {col}",
                     "statistic": float(lev.statistic) if ok else None,
                     "p_value": float(lev.pvalue) if ok else None, "groups": len(samples)}


def pooling_check(
    table: pl.DataFrame | str | os.PathLike[str] | Catalog,
    *,
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    unit: str = "run",
    confidence: float = 0.95,
    source: str | None = None,
) -> PoolingCheck:
    """Check the pooled model of :func:`site_statistics` on a table (``trackaccel stats --check-pooling``).

    1. **Equal slopes across sites**: the pooled model (one slope per class) against the model in
       which every site-and-class group with two or more speeds has a slope of its own, by the
       extra-sum-of-squares F test; and the same for each class alone. A small p-value says the
       sites of a class do not share a slope, and the pooled estimate at a site far from the
       reference speed is then in doubt.
    2. **Residuals by site**: mean, SD and RMS of the residuals per site, and the RMS of the
       studentized residuals (about 1 at every site when the shared residual variance holds), with
       a Brown-Forsythe test of equal spread across sites.

    Parameters
    ----------
    table, reference_speed_kmh, unit, confidence, source
        As :func:`site_statistics`.

    Returns
    -------
    PoolingCheck
    """
    obs, _src = load_observations(table, unit=unit, source=source)
    return pooling_check_from_observations(obs, reference_speed_kmh=reference_speed_kmh, confidence=confidence)

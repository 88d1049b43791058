"""Site statistics of peak sleeper displacement: per site and vehicle class, against speed.

From the thesis's measured table (``peak_displacements.csv``) or any results table with the same
key columns, this module gives per site and vehicle class the count, mean and standard deviation
of the peak displacement, a regression of peak displacement on speed with its 95 % confidence
band, and the estimate at a reference speed (110 km/h, as Table 4.3) with a 95 % confidence
interval of the mean response (Student t).

Models
------
``"pooled"`` (default, :func:`pooled_regression`)
    one linear model over all groups, fitted with statsmodels OLS: an intercept per site and
    class, one speed slope per vehicle class, one residual variance; a site with few runs (site 4:
    three) borrows the slope and the scatter of the others. :func:`pooling_check` tests the
    pooling (F test of equal slopes across sites; residuals by site).
``"per-site"`` (:func:`speed_regression`)
    a separate least-squares line per site and class, the thesis's method.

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl
from scipy import stats as sps
from statsmodels.regression.linear_model import OLS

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


@dataclass(frozen=True, kw_only=True)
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

    @property
    def at_speed_se(self) -> float:
        """Standard error [mm] of the estimate at the reference speed (NaN without an interval)."""
        if self.method == "regression":
            v0 = self.reference_speed_kmh
            return self.residual_sd * math.sqrt(1.0 / self.n + (v0 - self.x_mean) ** 2 / self.sxx)
        if self.method.startswith("mean at the reference speed") and self.n >= 2:
            return self.residual_sd / math.sqrt(self.n)
        return math.nan

    @property
    def slope_se(self) -> float:
        """Standard error of the slope [mm per km/h], ``s / sqrt(Sxx)`` (NaN without an interval)."""
        return self.residual_sd / math.sqrt(self.sxx) if self.method == "regression" else math.nan

    @property
    def cov_at_slope(self) -> float:
        """Covariance of the estimate at v0 and the slope, ``(v0 - vbar) s^2 / Sxx`` [mm^2 per km/h]."""
        if self.method != "regression":
            return math.nan
        return (self.reference_speed_kmh - self.x_mean) * self.residual_sd**2 / self.sxx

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
        return Regression(n=0, n_speeds=0, slope=nan, intercept=nan, residual_sd=nan, dof=0, x_mean=nan,
                          sxx=nan, confidence=confidence, reference_speed_kmh=v0, at_speed=nan, ci_low=nan,
                          ci_high=nan, method="no data", extrapolated=False, speed_min=nan, speed_max=nan)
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
                return Regression(
                    n=n, n_speeds=1, slope=nan, intercept=nan, residual_sd=sd, dof=n - 1, x_mean=xm, sxx=sxx,
                    confidence=confidence, reference_speed_kmh=v0, at_speed=ym, ci_low=ym - half,
                    ci_high=ym + half, method="mean at the reference speed (one speed)", extrapolated=False,
                    speed_min=lo, speed_max=hi)
            return Regression(
                n=n, n_speeds=1, slope=nan, intercept=nan, residual_sd=nan, dof=0, x_mean=xm, sxx=sxx,
                confidence=confidence, reference_speed_kmh=v0, at_speed=ym, ci_low=nan, ci_high=nan,
                method="mean at the reference speed (one speed)", extrapolated=False, speed_min=lo, speed_max=hi)
        return Regression(
            n=n, n_speeds=1, slope=nan, intercept=nan, residual_sd=nan, dof=0, x_mean=xm, sxx=sxx,
            confidence=confidence, reference_speed_kmh=v0, at_speed=nan, ci_low=nan, ci_high=nan,
            method="one speed only (no estimate)", extrapolated=True, speed_min=lo, speed_max=hi)
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = ym - slope * xm
    at = intercept + slope * v0
    if n == 2:
        return Regression(
            n=n, n_speeds=2, slope=slope, intercept=intercept, residual_sd=nan, dof=0, x_mean=xm, sxx=sxx,
            confidence=confidence, reference_speed_kmh=v0, at_speed=at, ci_low=nan, ci_high=nan,
            method="line through two points (no interval)", extrapolated=extrap, speed_min=lo, speed_max=hi)
    resid = y - (intercept + slope * x)
    s = math.sqrt(float(np.sum(resid**2)) / (n - 2))
    t = sps.t.ppf(0.5 + confidence / 2, n - 2)
    half = t * s * math.sqrt(1.0 / n + (v0 - xm) ** 2 / sxx)
    return Regression(
        n=n, n_speeds=int(speeds.size), slope=slope, intercept=intercept, residual_sd=s, dof=n - 2, x_mean=xm,
        sxx=sxx, confidence=confidence, reference_speed_kmh=v0, at_speed=at, ci_low=at - half,
        ci_high=at + half, method="regression", extrapolated=extrap, speed_min=lo, speed_max=hi)


# ----------------------------------------------------------------------------------------------
# pooled model: group intercepts, one speed slope per vehicle class, shared residual variance
# ----------------------------------------------------------------------------------------------

#: Models of :func:`site_statistics`.
MODELS = ("pooled", "per-site")
POOLED_METHOD = "pooled regression"


@dataclass(frozen=True)
class GroupLine:
    """One group's line under the pooled model, ``d(v) = at_speed + slope * (v - v0)``.

    Attributes
    ----------
    key : tuple  the group's ``by`` values (e.g. ``(4, "GM")``)
    at_speed, at_speed_se : float [mm]  estimate at the reference speed v0 and its standard error
    slope, slope_se : float [mm per km/h]  the group's slope (its class's, shared across sites)
    cov_at_slope : float [mm^2 per km/h]  covariance of the two
    ci_low, ci_high : float [mm]  confidence interval of the mean response at v0 (t, ``df_resid``)
    method : str
    extrapolated : bool  v0 outside the group's measured speeds
    n, n_speeds : int ; speed_min, speed_max : float [km/h]
    """

    key: tuple
    at_speed: float
    at_speed_se: float
    slope: float
    slope_se: float
    cov_at_slope: float
    ci_low: float
    ci_high: float
    method: str
    extrapolated: bool
    n: int
    n_speeds: int
    speed_min: float
    speed_max: float


@dataclass(frozen=True, eq=False)
class PooledFit:
    """Ordinary least squares (statsmodels ``OLS``) of displacement on speed over all groups.

    ``d_ij = a_g(i) + b_c(i) (v_i - v0) + e_i``, ``e_i ~ N(0, sigma^2)`` independent, with one
    intercept ``a_g`` per group (site and class), one slope ``b_c`` per vehicle class (shared by
    that class's sites; one slope for all when the groups are not split by class) and one residual
    variance. Speeds are centred at the reference speed, so ``a_g`` *is* the estimate at v0.

    Attributes
    ----------
    by : tuple of str  grouping columns
    lines : dict  group key -> :class:`GroupLine`
    slopes : dict  slope label (class, or ``"all"``) -> slope [mm per km/h] (absent if no group of
        the class has two speeds)
    nobs, n_params, df_resid : int
    residual_sd : float [mm]  ``sqrt(SSR / df_resid)`` (NaN with no residual degrees of freedom)
    ssr : float [mm^2]
    confidence, reference_speed_kmh : float
    fitted, residuals, studentized : numpy arrays aligned with ``observations``
        (studentized = internally studentized residuals ``e_i / (s sqrt(1 - h_ii))``)
    observations : polars.DataFrame  the observations fitted
    result : statsmodels ``RegressionResults``
    """

    by: tuple[str, ...]
    lines: dict
    slopes: dict
    nobs: int
    n_params: int
    df_resid: int
    residual_sd: float
    ssr: float
    confidence: float
    reference_speed_kmh: float
    fitted: np.ndarray
    residuals: np.ndarray
    studentized: np.ndarray
    observations: pl.DataFrame
    result: object = field(repr=False, default=None)


def _group_keys(obs: pl.DataFrame, by: Sequence[str]) -> list[tuple]:
    if not by:
        return [()] * obs.height
    return list(zip(*[obs[b].to_list() for b in by], strict=True))


def pooled_regression(
    obs: pl.DataFrame,
    *,
    by: Sequence[str] = ("site", "vehicle_class"),
    reference_speed_kmh: float = REFERENCE_SPEED_KMH,
    confidence: float = 0.95,
    own_slope: Sequence[tuple] = (),
) -> PooledFit:
    """Fit the pooled model to observations (``speed_kmh``, ``displacement_mm`` and the ``by`` columns).

    Parameters
    ----------
    obs : polars.DataFrame
        As from :func:`observations`.
    by : sequence of str
        Groups with their own intercept (default site and class). The slope is shared by the
        groups of one vehicle class when ``vehicle_class`` is in ``by``, else by all groups.
    reference_speed_kmh : float [km/h]
    confidence : float
    own_slope : sequence of group keys
        Groups given a slope of their own instead of their class's (the alternative of the
        equal-slopes test, :func:`pooling_check`). A group needs two distinct speeds for one.

    Returns
    -------
    PooledFit
        A group with one speed borrows its class's slope and gets an estimate at v0 (flagged
        ``extrapolated`` when v0 is not that speed); if no group of the class has two speeds the
        slope is not identified and such a group has an estimate only when its speed is v0.
        With no residual degrees of freedom the estimates stand but the intervals are NaN.

    References
    ----------
    Weisberg, *Applied Linear Regression*, 4th ed., sec. 5.1-5.3 (factors, interactions, tests of
    equal slopes); the intervals are the usual OLS mean-response intervals.
    """
    by = tuple(by)
    if not 0 < confidence < 1:
        raise ParameterError(f"confidence must lie in (0, 1), got {confidence}")
    v0 = float(reference_speed_kmh)
    if not 0 <= v0 <= 200:
        raise ParameterError(f"reference speed must lie in 0-200 km/h, got {v0}")
    if obs.height == 0:
        raise ParameterError("no observations to fit")
    keys = _group_keys(obs, by)
    groups = list(dict.fromkeys(keys))
    index = {g: j for j, g in enumerate(groups)}
    gi = np.array([index[k] for k in keys])
    v = obs["speed_kmh"].to_numpy().astype(float)
    y = obs["displacement_mm"].to_numpy().astype(float)
    x = v - v0
    ci = by.index("vehicle_class") if "vehicle_class" in by else None
    label = {g: (g[ci] if ci is not None else "all") for g in groups}
    speeds = {g: np.unique(v[gi == j]) for g, j in index.items()}
    own = {tuple(g) for g in own_slope if tuple(g) in index and speeds[tuple(g)].size >= 2}

    cols = [(gi == j).astype(float) for j in range(len(groups))]
    slope_col: dict[tuple, int] = {}
    slope_label_col: dict[str, int] = {}
    for lab in dict.fromkeys(label[g] for g in groups):
        members = [g for g in groups if label[g] == lab and g not in own]
        if any(speeds[g].size >= 2 for g in members):
            slope_label_col[lab] = len(cols)
            cols.append(x * np.isin(gi, [index[g] for g in members]))
            for g in members:
                slope_col[g] = slope_label_col[lab]
    for g in groups:
        if g in own:
            slope_col[g] = len(cols)
            cols.append(x * (gi == index[g]))
    X = np.column_stack(cols)
    p = X.shape[1]
    if np.linalg.matrix_rank(X) < p:  # cannot happen by construction; guard the inference
        raise ParameterError("pooled model: the design is rank deficient (a group without a usable speed)")
    res = OLS(y, X).fit()
    n = y.size
    dof = n - p
    params = np.asarray(res.params)
    fitted = X @ params
    resid = y - fitted
    ssr = float(resid @ resid)
    if dof > 0:
        cov = np.asarray(res.cov_params())
        s = math.sqrt(ssr / dof)
        t = float(sps.t.ppf(0.5 + confidence / 2, dof))
        hat = np.asarray(res.get_influence().hat_matrix_diag)
        with np.errstate(divide="ignore", invalid="ignore"):
            stud = np.where(hat < 1 - 1e-10, resid / (s * np.sqrt(np.clip(1 - hat, 0, None))), np.nan)
    else:
        cov = np.full((p, p), np.nan)
        s = t = math.nan
        stud = np.full(n, np.nan)
    lines = {}
    for g, j in index.items():
        sp = speeds[g]
        lo, hi = float(sp.min()), float(sp.max())
        extrap = bool(v0 < lo or v0 > hi)
        k = slope_col.get(g)
        ng = int(np.sum(gi == j))
        if k is None and not (sp.size == 1 and sp[0] == v0):
            nan = math.nan
            lines[g] = GroupLine(g, nan, nan, nan, nan, nan, nan, nan, "one speed only (no estimate)", True,
                                 ng, int(sp.size), lo, hi)
            continue
        at = float(params[j])
        se = math.sqrt(cov[j, j]) if dof > 0 else math.nan
        if k is None:
            slope = slope_se = cab = math.nan
            method = "pooled: mean at the reference speed (one speed)"
        else:
            slope = float(params[k])
            slope_se = math.sqrt(cov[k, k]) if dof > 0 else math.nan
            cab = float(cov[j, k])
            method = POOLED_METHOD if g not in own else "pooled, own slope"
        if dof == 0:
            method += " (no residual degrees of freedom)"
        lines[g] = GroupLine(g, at, se, slope, slope_se, cab, at - t * se, at + t * se, method, extrap,
                             ng, int(sp.size), lo, hi)
    slopes = {lab: float(params[k]) for lab, k in slope_label_col.items()}
    return PooledFit(by, lines, slopes, n, p, dof, s, ssr, confidence, v0, fitted, resid, stud, obs, res)


def line_band(
    at_speed: float,
    slope: float,
    at_speed_se: float,
    slope_se: float,
    cov_at_slope: float,
    dof: int,
    reference_speed_kmh: float,
    speed_kmh: np.ndarray | float,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A group's line and mean-response band from its estimate, slope and their covariance.

    ``yhat(v) = at + b (v - v0)``, ``var = se_at^2 + (v - v0)^2 se_b^2 + 2 (v - v0) cov``,
    band ``yhat -/+ t(dof) sqrt(var)``. For the per-site regression this is exactly
    ``t s sqrt(1/n + (v - vbar)^2 / Sxx)``; for the pooled model it is the OLS mean-response
    band of that group. NaN where undefined (no slope, no degrees of freedom).
    """
    v = np.asarray(speed_kmh, dtype=float)
    d = v - float(reference_speed_kmh)
    yhat = at_speed + slope * d
    if not (dof and dof > 0 and math.isfinite(at_speed_se) and math.isfinite(slope_se)):
        nan = np.full_like(yhat, np.nan)
        return yhat, nan, nan
    var = at_speed_se**2 + d**2 * slope_se**2 + 2 * d * cov_at_slope
    half = float(sps.t.ppf(0.5 + confidence / 2, dof)) * np.sqrt(np.clip(var, 0, None))
    return yhat, yhat - half, yhat + half


def row_band(row: dict, speed_kmh: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`line_band` of one :func:`site_statistics` row (either model)."""
    def f(k):
        val = row.get(k)
        return math.nan if val is None else float(val)

    return line_band(f("at_speed_mm"), f("slope_mm_per_kmh"), f("at_speed_se_mm"), f("slope_se_mm_per_kmh"),
                     f("cov_at_speed_slope"), int(row.get("df_resid") or 0), f("reference_speed_kmh"),
                     speed_kmh, f("confidence") if row.get("confidence") is not None else 0.95)


# ----------------------------------------------------------------------------------------------
# the check of the pooling: equal slopes across sites, residuals by site
# ----------------------------------------------------------------------------------------------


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
    kw = {"by": by, "reference_speed_kmh": reference_speed_kmh, "confidence": confidence}
    base = pooled_regression(obs, **kw)
    groups = list(base.lines)
    everyone = pooled_regression(obs, own_slope=groups, **kw)
    overall = _f_test(base, everyone, "equal slopes across sites, all classes (F)")
    by_class: dict = {}
    if "vehicle_class" in by:
        ci = by.index("vehicle_class")
        for cls in dict.fromkeys(g[ci] for g in groups):
            alt = pooled_regression(obs, own_slope=[g for g in groups if g[ci] == cls], **kw)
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
    "REFERENCE_SPEED_KMH", "UNITS", "MODELS", "Regression", "speed_regression", "GroupLine", "PooledFit",
    "pooled_regression", "line_band", "row_band", "FTest", "PoolingCheck", "pooling_check",
    "pooling_check_from_observations", "observations", "read_results_table",
    "site_statistics", "load_observations", "filter_statistics", "compare_with_table_4_3", "cork_block_maxima", "stats_rows_for_json",
]

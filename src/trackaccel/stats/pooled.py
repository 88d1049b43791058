"""The pooled model: an intercept per site and class, one speed slope per vehicle class, one residual
variance (statsmodels OLS), and its confidence bands.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl
from scipy import stats as sps
from statsmodels.regression.linear_model import OLS

from trackaccel.errors import ParameterError
from trackaccel.stats.regression import REFERENCE_SPEED_KMH

log = logging.getLogger("trackaccel")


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
    result: Any = field(repr=False, default=None)  # statsmodels RegressionResults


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

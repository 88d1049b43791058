"""Least-squares line of peak displacement on speed per site and class, with the estimate and its
confidence interval at a reference speed (thesis sec. 4.10, Table 4.3; the ``per-site`` model).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

from trackaccel.errors import ParameterError

log = logging.getLogger("trackaccel")


#: Table 4.3's reference speed [km/h].
REFERENCE_SPEED_KMH = 110.0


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

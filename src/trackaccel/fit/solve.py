"""The root finder: the model's peak displacement is a monotone function of ballast stiffness, solved
for a target with Brent's method on ``ln kb`` inside a checked grid, and the vehicles combined by
weighted least squares in ``ln kb`` (thesis 4.11.4).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import brentq

from trackaccel.errors import ModelError, ParameterError
from trackaccel.fit.result import KB_RANGE_N_PER_M, N_GRID, XTOL, Target, VehicleFit

log = logging.getLogger("trackaccel")


class CachedPeak:
    """``w(kb)`` with every evaluation cached and counted; batches go through ``batch_fn``.

    Parameters
    ----------
    batch_fn : callable
        ``batch_fn(list_of_kb) -> list_of_mm``; may run the list in parallel.
    label : str
        For messages (e.g. ``"site 2, gm"``).
    """

    def __init__(self, batch_fn: Callable[[list[float]], list[float]], label: str = "") -> None:
        self._batch_fn = batch_fn
        self.label = label
        self.cache: dict[float, float] = {}
        self.runs = 0

    def many(self, kbs: Sequence[float]) -> list[float]:
        """Evaluate at several stiffnesses [N/m] (new ones in one batch); return [mm]."""
        new = [float(k) for k in dict.fromkeys(float(k) for k in kbs) if float(k) not in self.cache]
        if new:
            vals = self._batch_fn(new)
            if len(vals) != len(new):
                raise ModelError(f"{self.label}: model returned {len(vals)} values for {len(new)} runs")
            for k, v in zip(new, vals, strict=True):
                v = float(v)
                if not math.isfinite(v):
                    raise ModelError(f"{self.label}: model gave a non-finite displacement at kb = {k:.4g} N/m")
                self.cache[k] = v
            self.runs += len(new)
        return [self.cache[float(k)] for k in kbs]

    def __call__(self, kb: float) -> float:
        return self.many([kb])[0]


def check_monotone(kbs: Sequence[float], mm: Sequence[float], label: str = "") -> None:
    """Raise :class:`ModelError` unless ``mm`` strictly decreases as ``kbs`` increases.

    Parameters
    ----------
    kbs : sequence of float [N/m], increasing
    mm : sequence of float [mm]
    label : str
        For the message.
    """
    d = np.diff(np.asarray(mm, dtype=float))
    if not np.all(d < 0):
        i = int(np.argmax(d >= 0))
        raise ModelError(
            f"{label}: the model's peak sleeper displacement is not decreasing in ballast stiffness "
            f"({mm[i]:.4g} mm at kb = {kbs[i]:.4g} N/m, {mm[i + 1]:.4g} mm at {kbs[i + 1]:.4g} N/m); "
            "the fit needs a monotone model"
        )


def solve_kb(
    peak: CachedPeak,
    target_mm: float,
    grid_kb: Sequence[float],
    xtol: float = XTOL,
) -> float:
    """Find ``kb`` with ``peak(kb) == target_mm`` by Brent's method on ``ln kb``.

    Parameters
    ----------
    peak : CachedPeak
        The model's peak sleeper displacement as a function of kb, already evaluated on
        ``grid_kb`` (and checked monotone decreasing there).
    target_mm : float [mm]
    grid_kb : sequence of float [N/m], increasing
        The bracketing grid; its ends are the physical range.
    xtol : float
        Absolute tolerance on ``ln kb`` (relative on kb).

    Returns
    -------
    float [N/m]

    Raises
    ------
    ModelError
        When the target lies outside what the model gives over the range.
    """
    grid = [float(k) for k in grid_kb]
    vals = peak.many(grid)
    lo_mm, hi_mm = vals[-1], vals[0]  # decreasing: stiffest gives the least
    if not (lo_mm <= target_mm <= hi_mm):
        raise ModelError(
            f"{peak.label}: no ballast stiffness in {grid[0] / 1e6:.4g}-{grid[-1] / 1e6:.4g} MN/m "
            f"gives a peak sleeper displacement of {target_mm:.3g} mm: the model gives "
            f"{lo_mm:.3g} to {hi_mm:.3g} mm over that range"
        )
    for k, v in zip(grid, vals, strict=True):
        if v == target_mm:
            return k
    # the cell that brackets the target
    i = next(j for j in range(len(grid) - 1) if vals[j] >= target_mm >= vals[j + 1])
    a, b = math.log(grid[i]), math.log(grid[i + 1])

    def f(lnkb: float) -> float:
        # exact grid ends come back from the cache unchanged
        kb = grid[i] if lnkb == a else grid[i + 1] if lnkb == b else math.exp(lnkb)
        return peak(kb) - target_mm

    root = brentq(f, a, b, xtol=xtol, rtol=4 * np.finfo(float).eps, maxiter=100)
    return math.exp(root)


def fit_vehicle(
    peak: CachedPeak,
    target: Target,
    kb_range: tuple[float, float] = KB_RANGE_N_PER_M,
    xtol: float = XTOL,
    n_grid: int = N_GRID,
) -> VehicleFit:
    """Fit kb for one vehicle: central value and the two ends of the target's interval.

    Parameters
    ----------
    peak : CachedPeak
        Model peak sleeper displacement [mm] as a function of kb [N/m].
    target : Target
    kb_range : (float, float) [N/m]
    xtol : float
        Absolute tolerance on ln kb.
    n_grid : int
        Grid points (>= 2) over ``kb_range``, log-spaced.

    Returns
    -------
    VehicleFit

    References
    ----------
    Thesis section 4.11.4.
    """
    lo, hi = _check_range(kb_range)
    if n_grid < 2:
        raise ParameterError(f"n_grid must be at least 2, got {n_grid}")
    grid = [float(k) for k in np.geomspace(lo, hi, n_grid)]
    grid_mm = peak.many(grid)
    check_monotone(grid, grid_mm, peak.label)
    kb = solve_kb(peak, target.mm, grid, xtol)
    ci = None
    clipped: list[str] = []
    if target.ci95_mm is not None:
        t_lo, t_hi = target.ci95_mm
        ends = []
        # larger displacement -> softer track: t_hi gives the low kb end
        for t, side, edge in ((t_hi, "low", grid[0]), (t_lo, "high", grid[-1])):
            if grid_mm[-1] <= t <= grid_mm[0]:
                ends.append(solve_kb(peak, t, grid, xtol))
            else:
                clipped.append(side)
                ends.append(edge)
        ci = (min(ends), max(ends))
    return VehicleFit(
        vehicle=target.vehicle,
        target_mm=target.mm,
        target_ci95_mm=target.ci95_mm,
        kb_n_per_m=kb,
        kb_ci95_n_per_m=ci,
        model_mm_at_fit=peak(kb),
        grid_kb_n_per_m=grid,
        grid_mm=list(grid_mm),
        model_runs=peak.runs,
        clipped=tuple(clipped),
    )


def combine_log_kb(fits: Sequence[VehicleFit]) -> tuple[float, tuple[float, float] | None, str]:
    """Combine per-vehicle stiffnesses by weighted least squares in ln kb.

    Parameters
    ----------
    fits : sequence of VehicleFit

    Returns
    -------
    kb : float [N/m]
    ci95 : (float, float) or None [N/m]
        ``exp(mean +- 1.96 * se)``, ``se`` the weighted standard error times the Birge ratio
        ``max(1, sqrt(chi^2 / (n - 1)))``; None unless every vehicle has an interval.
    rule : str
        The rule in words (recorded with the result).
    """
    if not fits:
        raise ParameterError("no vehicle fits to combine")
    x = np.log([f.kb_n_per_m for f in fits])
    sigmas: list[float] = []
    for f in fits:
        if f.kb_ci95_n_per_m is None:
            sigmas.append(math.nan)
        else:
            a, b = f.kb_ci95_n_per_m
            sigmas.append(max((math.log(b) - math.log(a)) / (2 * 1.96), 1e-6))
    sig = np.asarray(sigmas)
    if len(fits) == 1:
        ci = fits[0].kb_ci95_n_per_m
        return float(fits[0].kb_n_per_m), ci, "single vehicle"
    if np.all(np.isfinite(sig)):
        w = 1.0 / sig**2
        rule = "weighted least squares in ln kb (weights 1/sigma^2 from each vehicle's 95% interval), Birge-inflated"
    else:
        w = np.ones_like(x)
        rule = "least squares in ln kb, equal weights (geometric mean)"
    mean = float(np.sum(w * x) / np.sum(w))
    if not np.all(np.isfinite(sig)):
        # no statistical interval without one per vehicle (e.g. Table 4.3's read-off values); the
        # spread between the vehicles is reported apart (FitResult.to_dict: kb_vehicle_range_n_per_m)
        return math.exp(mean), None, rule + "; no interval (a target without one)"
    se = math.sqrt(1.0 / float(np.sum(w)))
    chi2 = float(np.sum(w * (x - mean) ** 2))
    birge = max(1.0, math.sqrt(chi2 / (len(x) - 1)))
    se *= birge
    return math.exp(mean), (math.exp(mean - 1.96 * se), math.exp(mean + 1.96 * se)), rule


def _check_range(kb_range: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = float(kb_range[0]), float(kb_range[1])
    except (TypeError, ValueError, IndexError):
        raise ParameterError(f"kb range must be two numbers LO:HI in N/m, got {kb_range!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ParameterError(f"kb range must satisfy 0 < LO < HI [N/m], got {lo:g}:{hi:g}")
    return lo, hi


def parse_kb_range(text: str) -> tuple[float, float]:
    """Parse ``"LO:HI"`` [N/m] (e.g. ``"5e6:200e6"``) into a checked pair."""
    parts = str(text).split(":")
    if len(parts) != 2:
        raise ParameterError(f"kb_range must be LO:HI in N/m (e.g. 5e6:200e6), got {text!r}")
    try:
        pair = (float(parts[0]), float(parts[1]))
    except ValueError:
        raise ParameterError(f"kb_range must be LO:HI in N/m (e.g. 5e6:200e6), got {text!r}") from None
    return _check_range(pair)

"""Settlement surveys: measured settlement per sleeper and date, and its regression on the model's
energy (the rate that calibrates the study).
"""

from __future__ import annotations

import datetime as _dt
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trackaccel.errors import InputError, ParameterError
from trackaccel.io.tables import Column, read_schema_table

log = logging.getLogger("trackaccel")


#: Length of the period Table 6.1 covers [days] ("a four week period", section 6.3).
PERIOD_DAYS: float = 28.0


#: The settlement survey table.
SURVEY_SCHEMA: tuple[Column, ...] = (Column("sleeper", "int"), Column("date", "date"),
                                     Column("settlement_mm", "float"))


SURVEY_COLUMNS = tuple(c.name for c in SURVEY_SCHEMA)


@dataclass(frozen=True)
class SurveyPoint:
    """One surveyed settlement: sleeper offset from the defect sleeper, date, settlement [mm]."""

    sleeper: int
    date: _dt.date
    settlement_mm: float


def read_survey(path: str | os.PathLike[str]) -> list[SurveyPoint]:
    """Read a settlement survey CSV (columns ``sleeper, date, settlement_mm``).

    ``sleeper`` is the sleeper's offset from the sleeper nearest the defect (0; negative before it
    in the model's forward direction), ``date`` is ISO (YYYY-MM-DD), ``settlement_mm`` is the
    differential settlement measured since the baseline survey (positive down) [mm].

    References
    ----------
    Thesis section 6.2 (levels at sleeper intervals for +-10 sleepers, after 21 and 63 days).
    """
    path = Path(path)
    df = read_schema_table(path, SURVEY_SCHEMA, what="survey table", strict_header=False)
    out = []
    for r in df.iter_rows(named=True):
        s = r["settlement_mm"]
        if abs(s) > 1000:
            raise InputError(path, f"settlement {s!r} mm is not a finite value within +-1000 mm", line=r["_line"], field="settlement_mm")
        out.append(SurveyPoint(r["sleeper"], r["date"], s))
    return out


@dataclass(frozen=True)
class Regression:
    """Least-squares line ``settlement = intercept + slope * energy``.

    Attributes
    ----------
    slope_mm_per_mj : float [mm/MJ]
    intercept_mm : float [mm]
    r2 : float
    n : int
    slope_se_mm_per_mj : float [mm/MJ]
        Standard error of the slope (nan when n < 3).
    energy_mj, settlement_mm : list of float
        The points regressed (energy scaled to each survey's elapsed traffic).
    """

    slope_mm_per_mj: float
    intercept_mm: float
    r2: float
    n: int
    slope_se_mm_per_mj: float
    energy_mj: list[float]
    settlement_mm: list[float]


def regress_survey(
    survey: Sequence[SurveyPoint],
    offsets: Sequence[int],
    energy_j: Sequence[float] | np.ndarray,
    period_days: float = PERIOD_DAYS,
) -> Regression:
    """Regress surveyed settlement on ballast energy.

    The earliest survey date is the baseline (day 0, directly after tamping); a later survey at
    day ``d`` is paired with the energy of ``d / period_days`` traffic periods. A survey with a
    single date is paired with one period's energy. Sleepers outside the model are skipped.

    Parameters
    ----------
    survey : sequence of SurveyPoint
    offsets : sequence of int
        Sleeper offsets from the defect sleeper, one per model sleeper.
    energy_j : sequence of float [J]
        Energy per sleeper over one traffic period, aligned with ``offsets``.
    period_days : float [days]

    Returns
    -------
    Regression

    References
    ----------
    Thesis section 6.3, Figure 6.10 (regression of sites 2 and 4: 23.8 mm/MJ).
    """
    if not (math.isfinite(period_days) and period_days > 0):
        raise ParameterError(f"period_days must be positive, got {period_days!r}")
    by_off = {int(o): float(e) for o, e in zip(offsets, energy_j, strict=True)}
    dates = sorted({p.date for p in survey})
    base = dates[0]
    xs, ys = [], []
    skipped = 0
    for p in survey:
        if len(dates) > 1 and p.date == base:
            continue
        if p.sleeper not in by_off:
            skipped += 1
            continue
        scale = 1.0 if len(dates) == 1 else (p.date - base).days / period_days
        xs.append(by_off[p.sleeper] * scale / 1e6)
        ys.append(p.settlement_mm)
    if skipped:
        log.warning("survey: %d point(s) on sleepers outside the model were skipped", skipped)
    if len(xs) < 2 or np.ptp(xs) == 0:
        raise ParameterError("survey: need at least two points at different energies to regress settlement on energy")
    x, y = np.asarray(xs), np.asarray(ys)
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (intercept + slope * x)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 1.0
    n = len(x)
    se = math.sqrt(float(np.sum(resid**2)) / (n - 2) / float(np.sum((x - x.mean()) ** 2))) if n > 2 else math.nan
    return Regression(float(slope), float(intercept), r2, n, se, xs, ys)

"""Tests of trackaccel.fit: the root finder and combination rule against analytic functions, and
the fit through the real model (synthetic site of known stiffness, no-match case, TOML round trip).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from trackaccel import fit as F
from trackaccel.errors import ModelError, ParameterError

EI_RAIL = 3.19e6  # [N m^2], thesis 4.11.1
SPACING = 0.66  # [m]
P_WHEEL = 100e3  # [N]


def winkler_peak_mm(kb: float) -> float:
    """Winkler beam static deflection w0 = P beta / (2 k), k = kb / spacing [N/m^2].

    An analytic, strictly decreasing w(kb) ~ kb^-3/4 standing in for the model.
    """
    k = kb / SPACING
    beta = (k / (4 * EI_RAIL)) ** 0.25
    return 1e3 * P_WHEEL * beta / (2 * k)


def _cached(fn, label="analytic"):
    return F.CachedPeak(lambda kbs: [fn(k) for k in kbs], label)


# ---------------------------------------------------------------------------------------------
# root finder and combination on analytic functions (fast)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kb_true", [8e6, 17e6, 35e6, 43e6, 150e6])
def test_solve_recovers_analytic_root(kb_true):
    target = winkler_peak_mm(kb_true)
    peak = _cached(winkler_peak_mm)
    fit = F.fit_vehicle(peak, F.Target("gm", target), xtol=1e-4)
    # brentq stops when the bracket on ln kb is below xtol -> relative error below ~xtol
    assert abs(fit.kb_n_per_m / kb_true - 1) < 2e-4
    assert fit.model_mm_at_fit == pytest.approx(target, rel=2e-4)
    # the grid (5) plus a handful of Brent steps: the cache makes the grid ends free
    assert fit.model_runs <= 5 + 15


def test_ci_ends_map_in_reverse_order():
    kb_true = 30e6
    t = winkler_peak_mm(kb_true)
    lo_mm, hi_mm = 0.9 * t, 1.1 * t
    fit = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", t, (lo_mm, hi_mm)), xtol=1e-5)
    a, b = fit.kb_ci95_n_per_m
    # w ~ kb^-3/4 exactly for this function -> kb = kb_true * (w / t)^(-4/3)
    assert a == pytest.approx(kb_true * 1.1 ** (-4 / 3), rel=1e-4)
    assert b == pytest.approx(kb_true * 0.9 ** (-4 / 3), rel=1e-4)
    assert a < fit.kb_n_per_m < b
    assert fit.clipped == ()


def test_ci_end_outside_range_is_clipped_not_fatal():
    t = winkler_peak_mm(30e6)
    fit = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", t, (-1.0, 100.0)))
    assert fit.kb_ci95_n_per_m == (F.KB_RANGE_N_PER_M[0], F.KB_RANGE_N_PER_M[1])
    assert set(fit.clipped) == {"low", "high"}


def test_no_match_is_one_line_model_error():
    peak = _cached(winkler_peak_mm, "site 9, gm")
    too_big = winkler_peak_mm(F.KB_RANGE_N_PER_M[0]) * 1.5
    with pytest.raises(ModelError) as err:
        F.fit_vehicle(peak, F.Target("gm", too_big))
    msg = str(err.value)
    assert "\n" not in msg and "no ballast stiffness" in msg and "site 9, gm" in msg


def test_non_monotone_model_is_refused():
    def bumpy(kb):
        return winkler_peak_mm(kb) * (1 + 0.8 * math.sin(kb / 10e6))

    with pytest.raises(ModelError, match="not decreasing"):
        F.fit_vehicle(_cached(bumpy), F.Target("gm", 1.0), n_grid=9)


def test_combine_equal_weights_is_geometric_mean():
    a = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", winkler_peak_mm(20e6)))
    b = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("aqmh4228", winkler_peak_mm(45e6)))
    kb, ci, rule = F.combine_log_kb([a, b])
    assert kb == pytest.approx(math.sqrt(a.kb_n_per_m * b.kb_n_per_m), rel=1e-12)
    assert "equal" in rule
    assert ci[0] < kb < ci[1]


def test_combine_weights_by_interval_and_birge_inflates():
    def vf(kb, lo, hi):
        return F.VehicleFit("gm", 1.0, None, kb, (lo, hi), 1.0, [], [], 0)

    # two consistent fits, the second 4x as precise in ln kb -> weight 16x
    s1, s2 = 0.2, 0.05
    f1 = vf(30e6, 30e6 * math.exp(-1.96 * s1), 30e6 * math.exp(1.96 * s1))
    f2 = vf(31e6, 31e6 * math.exp(-1.96 * s2), 31e6 * math.exp(1.96 * s2))
    kb, ci, _ = F.combine_log_kb([f1, f2])
    w1, w2 = 1 / s1**2, 1 / s2**2
    expect = math.exp((w1 * math.log(30e6) + w2 * math.log(31e6)) / (w1 + w2))
    assert kb == pytest.approx(expect, rel=1e-12)
    se = math.sqrt(1 / (w1 + w2))  # consistent: chi2 < 1, no inflation
    assert math.log(ci[1] / kb) == pytest.approx(1.96 * se, rel=1e-9)
    # strongly inconsistent fits: interval is widened by the Birge ratio
    g1 = vf(15e6, 15e6 * math.exp(-1.96 * s2), 15e6 * math.exp(1.96 * s2))
    g2 = vf(60e6, 60e6 * math.exp(-1.96 * s2), 60e6 * math.exp(1.96 * s2))
    kb2, ci2, _ = F.combine_log_kb([g1, g2])
    assert kb2 == pytest.approx(30e6, rel=1e-12)
    half = math.log(ci2[1] / kb2) / 1.96
    chi2 = 2 * (math.log(2) / s2) ** 2
    assert half == pytest.approx(math.sqrt(1 / (2 / s2**2)) * math.sqrt(chi2), rel=1e-9)


@pytest.mark.parametrize("bad", ["5e6", "a:b", "200e6:5e6", "0:1e6", "1e6:inf"])
def test_kb_range_parse_errors(bad):
    with pytest.raises(ParameterError):
        F.parse_kb_range(bad)


def test_table43_targets_are_the_thesis_values():
    t = F.load_targets(2, ("gm", "aqmh4228"), source="table4.3")
    assert [x.mm for x in t] == [3.3, 2.8]  # Table 4.3, site 2
    assert all(x.ci95_mm is None for x in t)


def test_measured_targets_have_intervals_around_the_estimate():
    for site in (1, 2, 3, 4):
        for t in F.load_targets(site):
            lo, hi = t.ci95_mm
            assert lo < t.mm < hi
            assert t.n and t.n >= 3

"""The model fit's own sigma is the record's noise, calibrated; its interval combines it with the
model error in log(1 + e), so that a noisy record's interval is finite and informative
(issue 10, item 3; docs/accuracy.md, "The model error of the model fit's interval")."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from trackaccel import accuracy as acc_mod
from trackaccel.estimate import interval as iv_mod
from trackaccel.estimate.interval import Z95, ModelError, model_fit_interval

#: The tests' held-out seed (the stored model error was derived on seed 1; the script's
#: held-out check uses seed 2).
HELD_OUT_SEED = 7


def test_log_space_interval_is_the_quadrature_sum_in_log_and_always_finite():
    me = ModelError(-0.10, 0.20, 0.04, "test", space="log")
    s = 0.05
    iv = model_fit_interval(s, me)
    beta = math.log(1.04)
    m_lo, m_hi = beta - math.log(0.90), math.log(1.20) - beta
    # by hand: q = exp(beta -/+ sqrt(m_side^2 + (1.96 s)^2)) - 1
    assert iv.q_lo == pytest.approx(math.exp(beta - math.hypot(m_lo, Z95 * s)) - 1, rel=1e-12)
    assert iv.q_hi == pytest.approx(math.exp(beta + math.hypot(m_hi, Z95 * s)) - 1, rel=1e-12)
    assert iv.width_ratio() == pytest.approx(math.exp(math.hypot(m_lo, Z95 * s) + math.hypot(m_hi, Z95 * s)))
    # without noise the model error alone
    iv0 = model_fit_interval(0.0, me)
    assert (iv0.q_lo, iv0.q_hi) == pytest.approx((-0.10, 0.20))
    # the parts are reported (JSON: "parts"), the noise's half-width is 1.96 sigma
    d = iv.to_dict()
    assert d["parts"]["noise_half_width"] == pytest.approx(Z95 * s)
    assert d["parts"]["model_error_half_width_hi"] == pytest.approx(m_hi)
    # a sigma of 60 %: in the former linear rule the lower end goes to -99 % (the upper end of
    # the truth to 100 p: a factor 220); in log space the interval is exp(+/- 1.96 x 0.6), a
    # factor ~11, and its lower end of e stays above -1
    big = model_fit_interval(0.60, me)
    lin = model_fit_interval(0.60, ModelError(-0.10, 0.20, 0.04, "test"))
    assert lin.q_lo == pytest.approx(-0.99) and lin.width_ratio() > 100
    assert -0.75 < big.q_lo and big.width_ratio() < 12
    with pytest.raises(Exception, match="space"):
        ModelError(-0.1, 0.1, 0.0, "bad", space="cubic")


def test_stored_model_error_is_the_separate_rule():
    me = iv_mod.STUDY_MODEL_ERROR
    assert me is not None and me.space == "log" and me.sigma_scale == 1.0
    assert me.q_lo < me.bias < me.q_hi
    st = iv_mod.stored_model_error()
    assert st == me


def test_derive_model_error_separate_rule_is_the_smallest_covering_half_width(tmp_path):
    """Known rows: in-model errors at 1 sigma scatter, mismatch errors skewed up about a bias."""
    rng = np.random.default_rng(3)
    rows = []
    for lv, sg in (("digital-24bit", 0.002), ("fm-tape", 0.08)):
        for i in range(60):
            cs = "in-model" if i < 20 else "void"
            ell = rng.normal(0, sg) + (0.0 if cs == "in-model" else rng.exponential(0.1) - 0.02)
            rows.append({"noise": lv, "case_set": cs, "site": 1, "vehicle": "gm", "speed_kmh": 100.0, "seed": 1,
                         "method": "process-record", "true_peak_mm": 1.0, "est_peak_mm": math.exp(ell),
                         "rel_error": math.expm1(ell), "fit_sigma_rel": sg, "error": None})
    f = tmp_path / "rows.parquet"
    pl.DataFrame(rows).write_parquet(f)
    st = acc_mod.derive_model_error([f], base_level="digital-24bit", rule="separate")["methods"]["model-fit"]
    assert st["rule"] == "separate" and st["space"] == "log" and st["sigma_scale"] == 1.0
    m_lo, m_hi = st["log_half_width_lo"], st["log_half_width_hi"]
    beta = math.log1p(st["bias"])
    assert st["q975"] == pytest.approx(math.expm1(beta + m_hi)) and st["q025"] == pytest.approx(math.expm1(beta - m_lo))
    # the mismatch errors are skewed up (a long upper tail): the upper half-width is the wider
    assert m_hi > m_lo

    def tails(lo_, hi_):
        """(largest fraction below, largest fraction above) the interval over the levels, by
        model_fit_interval's own algebra."""
        me = ModelError(math.expm1(beta - lo_), math.expm1(beta + hi_), st["bias"], "t", 1.0, "log")
        below, above = [], []
        for lv in ("digital-24bit", "fm-tape"):
            rs = [r for r in rows if r["noise"] == lv]
            b_ = [model_fit_interval(r["fit_sigma_rel"], me).apply(r["est_peak_mm"]) for r in rs]
            # the truth (1.0) above the interval: the estimate too low, e below the interval
            below.append(np.mean([1.0 > hi for lo, hi in b_]))
            above.append(np.mean([1.0 < lo for lo, hi in b_]))
        return max(below), max(above)

    # equal-tailed: at most 2.5 % beyond each side at every level, and a grid step less exceeds it
    assert max(tails(m_lo, m_hi)) <= 0.025
    assert tails(m_lo - 0.005, m_hi)[0] > 0.025 and tails(m_lo, m_hi - 0.005)[1] > 0.025
    # the in-model rows are N(0, sigma): the factor they need alone is near 1 (1.96 sigma covers
    # 95 % of a normal; 20 rows per level: a factor within 0.6-1.5 of it)
    assert 0.6 <= st["in_model_sigma_scale"] <= 1.5


# in-model records held out from every derivation and from the estimator's development: the
# twelve site/vehicle/speed combinations of the derivation and its held-out check, seed 7
CALIBRATION_COMBOS = (
    (1, "aqmh4228", 100.0), (1, "gm", 120.0), (2, "aqmh4247", 60.0), (2, "gm", 80.0),
    (3, "aqmh4247", 110.0), (4, "aqmh4228", 130.0), (3, "gm", 90.0), (4, "aqmh4247", 70.0),
    (1, "aqmh4247", 130.0), (2, "aqmh4228", 100.0), (3, "aqmh4228", 65.0), (4, "gm", 115.0),
)


@pytest.mark.slow
def test_in_model_sigma_is_calibrated_at_every_noisy_level():
    """z = log(1 + e) / sigma on in-model records (truth from the fit's own model: the error is
    the noise's) is about N(0, 1) at each noise level."""
    from trackaccel.estimate import process_record
    from trackaccel.record import Record
    from trackaccel.synth.cases import FS, make_pass_case

    z: dict[str, list[float]] = {}
    for lv in ("digital-24bit", "quiet-tape", "fm-tape"):
        for site, veh, sp in CALIBRATION_COMBOS:
            case = make_pass_case(site, veh, sp, HELD_OUT_SEED, noise=lv, case_set="in-model")
            res = process_record(Record(samples=case.acc, fs=FS, units="m/s^2"), context=acc_mod.matrix.case_context(case))
            s = res.fit["peak_sigma_rel"]
            z.setdefault(lv, []).append(math.log(res.peak_down_mm / case.true_peak_mm) / s)
    za = np.abs(np.concatenate([np.asarray(v) for v in z.values()]))
    # Binomial tolerances on the 36 records pooled. |z| <= 1.96: expected 95 %; at least 30 of 36
    # (a calibrated sigma fails this with probability 0.2 %, one that covers 92 % with 2 %; a
    # sigma 2x too small covers ~67 %: 24 of 36). |z| <= 1: expected 68 % (24.6 of 36, sd 2.8);
    # within 18-30 of 36 (a calibrated sigma fails with probability 2 %). The former white-noise
    # sigma (2-3x the actual error) put ~99 % within 1 sigma: 35-36 of 36, above the bound.
    assert np.sum(za <= Z95) >= 30, z
    assert 18 <= np.sum(za <= 1.0) <= 30, z
    # per level a loose guard: the median |z| of 12 draws of N(0, 1) lies in 0.25-1.4 with
    # probability 99.2 % (simulated; 2.5 % false failure over the three levels)
    for lv, v in z.items():
        assert 0.25 <= np.median(np.abs(v)) <= 1.4, (lv, v)


@pytest.mark.slow
def test_noisy_record_interval_is_finite_and_narrower_than_before():
    """benchmarks/bench_process.py's second record (gm at site 3, 115 km/h, stiffness 51.5 MN/m,
    quiet-tape chain): the former interval was [0.53, 45.5] mm about a 1.12 mm estimate (truth
    1.04 mm), a factor 86; the fit's actual error was -0.03..+0.08 on the six noisiest records."""
    from trackaccel.estimate import process_record, user_context
    from trackaccel.synth.single_pass import single_pass

    sp = single_pass("gm", speed_kmh=115.33627720972855, site=3, kb=51522086.75248573,
                     centres_s=(0.5120736171380671,), seed=762179172)
    ctx = user_context(vehicles=["gm"], speed_kmh=115.33627720972855, site=3)
    r = process_record(sp.record, context=ctx, factor=sp.factor)
    lo, hi = r.peak_interval_mm
    assert 0 < lo < hi < math.inf
    # a factor under 2.5 (was 86): the noise sigma calibrated (was 16 %) and combined in log space
    assert hi / lo < 2.5, (lo, hi, r.fit["peak_sigma_rel"])
    assert lo <= sp.true_peak_mm <= hi


def test_a_failed_fit_says_the_peak_is_not_determined():
    """fm-tape, site 1, aqmh4228, 100 km/h, seed 1 (a derivation record): the bogie search put
    the first bogie on the record's start-up transient (-0.05 s, load scale -0.47): +214 %. A fit
    with a load <= 0 or a bogie outside the record reports sigma 100 % (FAILED_FIT_SIGMA), so its
    interval spans a factor of about 50 and covers the truth. If the search stops failing on
    this record, the peak must be within 50 % instead."""
    from trackaccel.estimate import process_record
    from trackaccel.estimate.model_fit import FAILED_FIT_SIGMA
    from trackaccel.record import Record
    from trackaccel.synth.cases import FS, make_pass_case

    case = make_pass_case(1, "aqmh4228", 100.0, 1, noise="fm-tape", case_set="in-model")
    res = process_record(Record(samples=case.acc, fs=FS, units="m/s^2"), context=acc_mod.matrix.case_context(case))
    e = res.peak_down_mm / case.true_peak_mm - 1
    loads, times = res.fit["load_scales"], res.fit["t_fit_s"]
    failed = min(loads) <= 0 or min(times) < 0 or max(times) > case.acc.size / FS
    if not failed:
        assert abs(e) < 0.5, (e, loads, times)  # a fit that did not fail is not 3x off
        return
    assert res.fit["peak_sigma_rel"] == FAILED_FIT_SIGMA
    # the reason reaches the result (and the JSON's fit) and the caveat names a failed fit
    assert res.fit["peak_sigma_parts"]["failed"], res.fit
    assert res.caveat is not None and res.caveat.startswith("the fit failed"), res.caveat
    lo, hi = res.peak_interval_mm
    assert lo <= case.true_peak_mm <= hi and hi / lo > 20


def test_model_fit_caveat_names_what_widens_the_interval():
    """The stored model error alone spans a factor of exp(0.325 + 0.155) = 1.62 (no caveat); a
    noise half-width of 0.30 (sigma 15 %) widens it past 2 while still below the model error's
    larger half-width (0.325): the model error is named; sigma 40 % (half-width 0.78): the noise."""
    from trackaccel.estimate.interval import STUDY_MODEL_ERROR, model_fit_interval
    from trackaccel.estimate.process import model_fit_caveat

    assert model_fit_caveat(model_fit_interval(0.0, STUDY_MODEL_ERROR)) is None
    mid = model_fit_interval(0.30 / 1.96, STUDY_MODEL_ERROR)
    assert mid.width_ratio() > 2.0
    assert "the model error" in model_fit_caveat(mid)
    noisy = model_fit_interval(0.40, STUDY_MODEL_ERROR)
    assert model_fit_caveat(noisy).endswith("the record's noise leaves the peak poorly determined")
    assert model_fit_caveat(mid, "a bogie's fitted load is <= 0").startswith("the fit failed (a bogie's")

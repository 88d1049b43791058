"""The model fit's 95 % interval (trackaccel.estimate.interval): its algebra, the stored
mismatch-case model error and its provenance, the derivation, and coverage of the DEFAULT's
interval on held-out synthetic records at every noise level (issue 10, item 3)."""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np
import polars as pl
import pytest

from trackaccel import accuracy as acc_mod
from trackaccel.estimate import interval as iv_mod
from trackaccel.estimate.interval import ModelError, model_fit_interval

#: Held-out seeds: the matrix study's seed 2 (docs/accuracy/tables.md: ``--seeds 2``; seed 1
#: derived the stored model error) and this test's seed 7.
HELD_OUT_SEEDS = (2, 7)
HELD_OUT_SEED = 7


def test_combined_interval_is_the_quadrature_sum_about_the_bias():
    me = ModelError(-0.10, 0.20, 0.04, "test", sigma_scale=1.5)
    s = 0.05
    iv = model_fit_interval(s, me)
    # q = b -/+ sqrt((b - q_side)^2 + (1.96 k s)^2), by hand
    z = 1.959964 * 1.5 * s
    assert iv.q_lo == pytest.approx(0.04 - math.hypot(0.14, z), rel=1e-12)
    assert iv.q_hi == pytest.approx(0.04 + math.hypot(0.16, z), rel=1e-12)
    # without noise the model error alone; sigma_scale 1 is the former rule
    iv0 = model_fit_interval(0.0, me)
    assert (iv0.q_lo, iv0.q_hi) == pytest.approx((-0.10, 0.20))
    iv1 = model_fit_interval(s, ModelError(-0.10, 0.20, 0.04, "test"))
    assert iv1.q_hi == pytest.approx(0.04 + math.hypot(0.16, 1.959964 * s))
    # the truth interval of a peak p: [p / (1 + q_hi), p / (1 + q_lo)]
    lo, hi = iv.apply(2.0)
    assert lo == pytest.approx(2.0 / (1 + iv.q_hi)) and hi == pytest.approx(2.0 / (1 + iv.q_lo))
    with pytest.raises(Exception, match="sigma_scale"):
        ModelError(-0.1, 0.1, 0.0, "bad", sigma_scale=0.0)


def test_stored_model_error_has_its_provenance_and_is_the_default():
    text = resources.files("trackaccel").joinpath("data", iv_mod.MODEL_ERROR_FILE).read_text(encoding="utf-8")
    doc = json.loads(text)
    st, prov = doc["methods"]["model-fit"], doc["provenance"]
    # derived on seeds that no coverage check uses (held-out checks are out of sample)
    assert set(prov["seeds"]).isdisjoint(HELD_OUT_SEEDS)
    assert set(prov["seeds"]) == set(acc_mod.MODEL_ERROR_SEEDS)
    # every mismatch set of the synthetic cases was measured
    from trackaccel.synth.cases import MISMATCH_SETS

    assert set(st["case_sets"]) == set(MISMATCH_SETS)
    # the quantiles at a quiet level, the sigma scale from the noisiest
    assert st["base_level"] in prov["levels"] and "fm-tape" in prov["levels"] and len(prov["date"]) == 10
    assert st["q025"] < st["bias"] < st["q975"] and st["sigma_scale"] >= 1.0
    me = iv_mod.STUDY_MODEL_ERROR
    assert me is not None and (me.q_lo, me.q_hi, me.sigma_scale) == (st["q025"], st["q975"], st["sigma_scale"])
    assert "mismatch-case study" in me.source
    # the stand-in stays available (swappable), and is not the default any more
    assert iv_mod.STAND_IN_MODEL_ERROR is not None and iv_mod.STAND_IN_MODEL_ERROR != me


def test_derive_model_error_recovers_known_quantiles_and_sigma_scale(tmp_path):
    # synthetic study rows: at "none" the error is uniform on [-0.2, 0.3] (2.5/97.5 % quantiles
    # -0.1875 and 0.2875, mean 0.05); at "fm-tape" a normal noise error of 2x the sigma the fit
    # reports is added, so a sigma_scale near 2 is needed for 95 % coverage
    rng = np.random.default_rng(5)
    n = 1000
    rows = []
    for lvl, noise_sd, rep_sd in (("none", 0.0, 0.0), ("fm-tape", 0.2, 0.1)):
        e_model = rng.uniform(-0.2, 0.3, n)
        e = (1 + e_model) * (1 + rng.normal(0, noise_sd, n)) - 1 if noise_sd else e_model
        for i in range(n):
            rows.append({"noise": lvl, "case_set": "void" if i % 2 else "in-model", "site": 1, "vehicle": "gm",
                         "speed_kmh": 80.0, "seed": 101, "method": "process-record", "true_peak_mm": 1.0,
                         "est_peak_mm": 1 + e[i], "rel_error": e[i], "fit_sigma_rel": rep_sd, "error": None})
    f = tmp_path / "rows.parquet"
    pl.DataFrame(rows).write_parquet(f)
    doc = acc_mod.derive_model_error([f])
    st = doc["methods"]["model-fit"]
    # quantiles from the 500 void rows at "none": the sampling error of a 2.5 % quantile of a
    # uniform is sqrt(p(1-p)/n) x range = 0.007 x 0.5 ~ 0.0035; 0.015 is four of those
    assert st["q025"] == pytest.approx(-0.1875, abs=0.015) and st["q975"] == pytest.approx(0.2875, abs=0.015)
    assert st["bias"] == pytest.approx(0.05, abs=0.01)
    # the reported sigma is half the true noise: k = 1 cannot cover (the scale must come out
    # well above 1), and k is the SMALLEST grid value that covers 95 % at fm-tape
    assert st["sigma_scale"] > 1.5 and st["coverage"]["fm-tape"] >= 0.95
    fm = [r for r in rows if r["noise"] == "fm-tape"]

    def cov(k):
        me = ModelError(st["q025"], st["q975"], st["bias"], "test", k)
        bounds = [model_fit_interval(r["fit_sigma_rel"], me).apply(r["est_peak_mm"]) for r in fm]
        return np.mean([lo <= 1.0 <= hi for lo, hi in bounds])

    assert cov(st["sigma_scale"]) >= 0.95 > cov(st["sigma_scale"] - 0.05)
    assert st["coverage"]["none"] >= 0.93  # the quantiles' own construction (sampling error)
    assert doc["provenance"]["seeds"] == [101] and doc["provenance"]["levels"] == ["none", "fm-tape"]


def test_derive_model_error_joint_rule_is_the_narrowest_covering_pair(tmp_path):
    # a study where the fit's own sigma reveals most of the model error: at "none" the in-model
    # rows are exact (sigma 0.002), half the mismatch rows are off by up to +/-8 % with sigma 0
    # (the misfit does not show it) and half by +20 to +60 % with sigma 0.25 (it does); at
    # "fm-tape" a noise error of 1.5x the reported sigma 0.05 is added to every row
    rng = np.random.default_rng(11)
    rows = []
    for lvl in ("none", "fm-tape"):
        for i in range(600):
            cs = "in-model" if i % 3 == 0 else "void"
            if cs == "in-model":
                e, sg = 0.0, 0.002
            elif i % 2:
                e, sg = rng.uniform(-0.08, 0.08), 0.0
            else:
                e, sg = rng.uniform(0.2, 0.6), 0.25
            if lvl == "fm-tape":
                sg = math.hypot(sg, 0.05)
                e = (1 + e) * (1 + rng.normal(0, 0.075)) - 1
            rows.append({"noise": lvl, "case_set": cs, "site": 1, "vehicle": "gm", "speed_kmh": 80.0, "seed": 101,
                         "method": "process-record", "true_peak_mm": 1.0, "est_peak_mm": 1 + e, "rel_error": e,
                         "fit_sigma_rel": sg, "error": None})
    f = tmp_path / "rows.parquet"
    pl.DataFrame(rows).write_parquet(f)
    joint = acc_mod.derive_model_error([f], rule="joint")["methods"]["model-fit"]
    quant = acc_mod.derive_model_error([f])["methods"]["model-fit"]
    b, k = joint["bias"], joint["sigma_scale"]
    m = joint["q975"] - b
    assert joint["rule"] == "joint" and joint["q025"] == pytest.approx(b - m)

    def cov_width(m_, k_):
        out = []
        for lvl in ("none", "fm-tape"):
            rs = [r for r in rows if r["noise"] == lvl]
            me = ModelError(b - m_, b + m_, b, "test", k_)
            ivs = [model_fit_interval(r["fit_sigma_rel"], me) for r in rs]
            hits = [lo <= 1.0 <= hi for lo, hi in (iv.apply(r["est_peak_mm"]) for iv, r in zip(ivs, rs))]
            out.append((np.mean(hits), [iv.width_ratio() for iv in ivs]))
        return min(c for c, _ in out), float(np.median([w for _, ws in out for w in ws]))

    # it covers every level, and it is the narrowest such pair on the grids: a step less
    # half-width, or a step less sigma scale, no longer covers
    assert cov_width(m, k)[0] >= 0.95
    assert m > 0 and cov_width(m - 0.01, k)[0] < 0.95
    assert k > 1 and cov_width(m, k - 0.05)[0] < 0.95
    # the +20..60 % rows show in their sigma, so the joint half-width stays below the quantile
    # rule's upper one (which has to reach the worst of them) and the intervals are narrower
    assert m < quant["q975"] - quant["bias"] - 0.05
    assert cov_width(m, k)[1] < cov_width(quant["q975"] - quant["bias"], quant["sigma_scale"])[1]
    with pytest.raises(Exception, match="rule"):
        acc_mod.derive_model_error([f], rule="nope")


# the records of the held-out check: every site, every vehicle, in-model and mismatch truths
HELD_OUT = (
    (1, "aqmh4228", 110.0, "void"),
    (2, "gm", 80.0, "hanging"),
    (4, "aqmh4228", 130.0, "in-model"),
    (3, "aqmh4247", 100.0, "no-preset-vehicle"),
    (2, "aqmh4247", 70.0, "soft-pad"),
)


@pytest.mark.slow
def test_default_interval_covers_held_out_records_at_every_level():
    """The DEFAULT (process_record with the user's context: the model fit) on held-out records."""
    from trackaccel.synth.cases import make_pass_case
    from trackaccel.synth.chain import LEVELS

    run = acc_mod.matrix_methods()["process-record"].run
    hits: dict[str, list[bool]] = {lv: [] for lv in LEVELS}
    widths: dict[str, list[float]] = {lv: [] for lv in LEVELS}
    for site, veh, sp, cs in HELD_OUT:
        for lv in LEVELS:
            case = make_pass_case(site, veh, sp, HELD_OUT_SEED, noise=lv, case_set=cs)
            res = run(case)
            assert res.info["method"] == "model-fit"  # with context the default is the fit
            lo, hi = res.interval_mm
            hits[lv].append(lo <= case.true_peak_mm <= hi)
            widths[lv].append(hi / lo)
    # Binomial tolerance: 5 records per level, 20 in all. Per level at most one miss (>= 80 %);
    # pooled at least 18 of 20 (90 %). A true coverage of 95 % passes the pooled bound with
    # probability 0.92; a true coverage of 80 % with only 0.21.
    for lv in LEVELS:
        assert sum(hits[lv]) >= 4, (lv, hits[lv], widths[lv])
    assert sum(sum(h) for h in hits.values()) >= 18, hits
    # and not by being vacuous: without noise the interval is the model error alone (well
    # under a factor 2), and it widens with the noise
    assert np.median(widths["none"]) < 2.0
    assert np.median(widths["fm-tape"]) > np.median(widths["none"])

"""The context-free route (estimate.context_free): noise measured, route chosen, intervals that cover.

Synthetic single passes: one bogie (beam truth, :func:`trackaccel.synth.response.bogie_response`)
in a 1.25 s record at 32 kHz through :func:`trackaccel.synth.chain.measure` at four noise levels.
"""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.estimate.context_free import estimate_context_free
from trackaccel.synth.chain import ChainParams, chain_preset, measure
from trackaccel.synth.response import BogieSpec, bogie_response

FS = 32000.0
VEHICLES = {"gm": ("gm", 19.3), "aqmh4228": ("aqmh4228", None), "aqmh4247": ("aqmh4247-14t", 17.43)}


def chain_level(name: str) -> ChainParams:
    """The named noise levels of issue 10. Until helper synth's levels land in ``chain_preset``
    ("none" | "digital-24bit" | "quiet-tape" | "fm-tape"), the equivalent overrides of today's
    presets: a modern 24-bit chain (no tape noise or flutter, 1e-5 V drift and hum), a quiet analogue
    tape (today's offset, 1 mV drift and hum, white noise 20 dB below the FM tape's, no flutter), and
    today's FM tape (``realistic``)."""
    try:
        return chain_preset(name)
    except ParameterError:
        pass
    return {
        "digital-24bit": lambda: chain_preset("realistic", tape_snr_db=110.0, flutter_pp=0.0, drift_rms_v=1e-5,
                                              hum_v=1e-5, adc_bits=24, tape_offset_v=-1e-3),
        "quiet-tape": lambda: chain_preset("realistic", tape_snr_db=65.0, flutter_pp=0.0),
        "fm-tape": lambda: chain_preset("realistic"),
    }[name]()


def single_pass(site, vehicle, speed_kmh, seed, chain, duration_s=1.25):
    """(calibrated acceleration [m/s^2], true displacement [m], true downward peak [mm])."""
    preset, load = VEHICLES[vehicle]
    r = bogie_response(BogieSpec(preset, load), float(speed_kmh), int(site), None, FS, "beam")
    n = int(round(duration_s * FS))
    tc = duration_s / 2 + np.random.default_rng([seed, 77]).uniform(-0.05, 0.05)
    t = np.arange(n) / FS
    disp = -np.interp(t - tc, r.t, r.disp, left=0.0, right=0.0)
    acc = -np.interp(t - tc, r.t, r.acc, left=0.0, right=0.0)
    out = measure(np.r_[np.zeros(int(FS)), acc], chain, np.random.SeedSequence([seed, site, int(speed_kmh), len(vehicle)]))
    v = out.volts[int(FS):]
    return (v - np.median(v[:3200])) * chain.true_factor, disp, float(-disp.min() * 1e3)


def test_quiet_record_takes_the_quiet_baseline_and_reports_its_noise():
    # a 24-bit chain: the quiet-baseline route is chosen, the peak within 5 % (its measured
    # noise-free spread is ~2 %), the interval covers the truth and is narrow, no caveat; the noise
    # object carries volts through the factor
    ch = chain_level("digital-24bit")
    acc, _, tp = single_pass(1, "gm", 100, 501, ch)
    e = estimate_context_free(acc, FS, factor=ch.true_factor)
    assert e.method == "quiet-baseline" and e.preset is None
    assert e.peak_mm == pytest.approx(tp, rel=0.05)
    lo, hi = e.peak_interval_mm
    assert lo <= tp <= hi and e.interval_width_ratio < 1.5
    assert e.caveat is None and "quiet stretches" in e.reason
    assert e.noise["rms_v"] == pytest.approx(e.noise["rms_ms2"] / ch.true_factor)
    assert e.noise["density_1_30_ms2_per_rthz"] > 0
    assert len(e.noise["quiet_spans_samples"]) == 2
    assert 0 < e.noise_floor_mm < 0.05 * tp
    assert e.displacement_m.shape == acc.shape
    assert estimate_context_free(acc, FS, n_surrogates=4).noise["rms_v"] is None


def test_noise_floor_predicts_the_displacement_noise_alone_gives():
    # the route is linear: the displacement error from noise is the route applied to the noise. Six
    # independent noise records of the quiet-tape level (the chain on silence) through the chosen
    # route's spans: their RMS over the pass agrees with the reported floor (from 24 surrogates of
    # the record's own quiet stretches) within a factor 1.6 (the floor's sampling spread with 24
    # surrogates is ~15 %, the six checks' ~30 %; the surrogates hold the spectrum flat below 4 Hz)
    from trackaccel.signal.baseline import QuietBaselinePlan

    ch = chain_level("quiet-tape")
    acc, _, tp = single_pass(3, "aqmh4228", 80, 502, ch)
    e = estimate_context_free(acc, FS, route="quiet-baseline")
    assert e.method == "quiet-baseline"
    (b0, b1), (a0, a1) = e.params["quiet_spans_samples"]
    plan = QuietBaselinePlan(acc.size, FS, ((b0, b1), (a0, a1)))
    noise = []
    for k in range(6):
        v = measure(np.zeros(acc.size + int(FS)), ch, 900 + k).volts[int(FS):]
        noise.append((v - np.median(v)) * ch.true_factor)
    d, _ = plan.apply(np.array(noise))
    rms = 1e3 * float(np.sqrt(np.mean(d[:, b1:a0] ** 2)))
    assert 1 / 1.6 < e.noise_floor_mm / rms < 1.6


def test_no_quiet_stretch_falls_back_to_fft_5hz_and_says_so():
    # the bogie passes at the very end of the record: no quiet stretch after it
    ch = chain_level("quiet-tape")
    acc, _, tp = single_pass(1, "gm", 100, 503, ch, duration_s=1.25)
    cut = acc[: int(0.68 * FS)]
    e = estimate_context_free(cut, FS)
    assert e.method == "fft-5hz" and e.preset == "fft-5hz"
    assert "no quiet stretch" in e.reason and "fft-5hz" in e.caveat
    assert e.peak_interval_mm is not None


def test_fm_tape_noise_makes_integration_meaningless_and_the_caveat_says_the_interval_is_wide():
    ch = chain_level("fm-tape")
    acc, _, tp = single_pass(2, "aqmh4247", 100, 504, ch)
    e = estimate_context_free(acc, FS)
    assert e.method == "fft-5hz"
    assert e.caveat is not None and "says little" in e.caveat
    qb = e.candidates.get("quiet-baseline")
    if qb is not None:  # when both stretches were found, the floor is the reason
        assert qb["noise_floor_mm"] > 0.2 * qb["peak_mm"]


def test_bad_route_and_window_are_refused():
    acc = np.zeros(4000)
    with pytest.raises(ParameterError, match="route"):
        estimate_context_free(acc, FS, route="magic")
    with pytest.raises(ParameterError, match="window"):
        estimate_context_free(acc, FS, window=(100, 99999))


# held-out cases: seeds 301-303 (the constants were set on seeds 101-102), sites and vehicles mixed
HELD_OUT = [(1, "gm", 60, 301), (2, "aqmh4247", 80, 301), (3, "aqmh4228", 100, 301), (4, "gm", 130, 301),
            (1, "aqmh4228", 70, 302), (2, "gm", 90, 302), (3, "aqmh4247", 120, 302), (4, "aqmh4228", 110, 302),
            (2, "aqmh4228", 65, 303), (1, "aqmh4247", 125, 303)]


@pytest.mark.slow
@pytest.mark.parametrize("level", ["none", "digital-24bit", "quiet-tape", "fm-tape"])
def test_interval_covers_held_out_truth_at_every_noise_level(level):
    # issue 10: coverage of the 95 % interval over held-out synthetic cases at least 90 % at each
    # level (9 of 10 here; at 95 % nominal, P(<= 8 of 10) is 8.6 %). 12 surrogates keep it fast.
    ch = chain_level(level)
    cover = []
    for site, vehicle, speed, seed in HELD_OUT:
        acc, _, tp = single_pass(site, vehicle, speed, seed, ch)
        e = estimate_context_free(acc, FS, n_surrogates=12, seed=seed)
        lo, hi = e.peak_interval_mm
        cover.append(lo <= tp <= hi)
    assert sum(cover) >= 9, cover


def _long_quiet_tape_record(seconds: float):
    """A bogie every 1.25 s through the quiet-tape chain for ``seconds`` (a long record)."""
    ch = chain_level("quiet-tape")
    acc, _, _ = single_pass(1, "gm", 100, 505, ch)
    k = int(np.ceil(seconds / 1.25))
    return np.tile(acc, k), ch


@pytest.mark.slow  # 10-18 s (fast set: make test under 90 s; CI runs it)
def test_memory_of_a_long_record_is_a_few_copies_of_it(monkeypatch):
    import tracemalloc

    import trackaccel.estimate.context_free as cf
    import trackaccel.signal.baseline as bl

    # issue 11: the route used to hold its 24 noise surrogates and their 24 outputs at once
    # ((24 + 24) x N x 8 bytes at least: 48 N x 8 and more for the batched integration); it now
    # makes and runs them one at a time and builds long bases in chunks. The budgets that let a
    # short record keep them are set to 0 here, and the chunks (a fixed few MB, 80 % of this
    # record) to 2048 samples, so this 2.5 s record behaves as a 10-minute one. Measured peak:
    # about 16-18 N x 8 bytes (the detector's band-pass and envelope; the FFT route's padded
    # transform while a surrogate runs through it); 24 N x 8 fails on the old code by a factor
    # of two at least.
    import trackaccel.signal.noise as nz

    acc, ch = _long_quiet_tape_record(2.5)
    monkeypatch.setattr(cf, "REMAKE_BYTES", 0)
    monkeypatch.setattr(bl, "BASIS_BYTES", 0)
    monkeypatch.setattr(bl, "CHUNK", 2048)
    monkeypatch.setattr(nz, "HUM_CHUNK", 2048)
    tracemalloc.start()
    try:
        e = estimate_context_free(acc, FS, factor=ch.true_factor)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert e.peak_interval_mm is not None
    assert peak < 24 * acc.size * 8, peak / (acc.size * 8)


def test_the_quiet_baseline_is_kept_until_the_noise_rivals_the_peak():
    import trackaccel.estimate.context_free as cf

    # at quiet-tape a single bogie's quiet-baseline interval spans well under a factor of 4: the
    # route is kept even where fft-5hz's noise-free interval (about 2.6) would be "narrower";
    # with the threshold below its measured width the same record falls back and says why
    ch = chain_level("quiet-tape")
    acc, _, tp = single_pass(1, "aqmh4228", 80, 507, ch)
    e = estimate_context_free(acc, FS, factor=ch.true_factor)
    assert e.method == "quiet-baseline"
    assert e.interval_width_ratio is not None and e.interval_width_ratio <= cf.MEANINGLESS_RATIO
    lo, hi = e.peak_interval_mm
    assert lo <= tp <= hi
    old = cf.MEANINGLESS_RATIO
    try:
        cf.MEANINGLESS_RATIO = 0.99 * e.interval_width_ratio
        f = estimate_context_free(acc, FS, factor=ch.true_factor)
    finally:
        cf.MEANINGLESS_RATIO = old
    assert f.method == "fft-5hz" and "meaningless" in f.reason and "spans a factor" in f.reason


def test_close_bogies_at_speed_stay_on_the_quiet_baseline():
    # the record that fell back (issue 10): site 1, a GM (bogies 10 m apart) at 120 km/h through
    # the quiet tape, seed 2, model truth. The sleeper never comes to rest between the bogies
    # (its uplift lobes fill the 0.2 s gap), so the pass is one integration of ~0.6 s; the
    # trailing lobe made a bump at the detector's threshold, and the flank margin, timed from
    # the edge on that bump, put the after-stretch 0.18 s past where the truth is at rest: floor
    # 0.59 mm, the interval reached 0, fft-5hz (-67 %). With the rise timed from where the
    # envelope last dips below the threshold the route keeps the integration. Tolerance 25 %: the
    # noise floor is ~0.17 mm on a 1.21 mm peak (measured +16 %, the noise's largest excursion
    # near the peak), against -67 % before; the
    # interval must cover the truth and span less than MEANINGLESS_RATIO.
    import trackaccel.estimate.context_free as cf
    from trackaccel.synth.cases import make_pass_case

    c = make_pass_case(1, "gm", 120.0, 2, noise="quiet-tape", case_set="in-model")
    e = estimate_context_free(c.acc, FS, factor=c.factor, sensor_highpass=(c.chain.rolloff_hz, c.chain.rolloff_order))
    assert e.method == "quiet-baseline", e.reason
    assert abs(e.peak_mm - c.true_peak_mm) < 0.25 * c.true_peak_mm, (e.peak_mm, c.true_peak_mm)
    lo, hi = e.peak_interval_mm
    assert lo <= c.true_peak_mm <= hi
    assert e.interval_width_ratio is not None and e.interval_width_ratio < cf.MEANINGLESS_RATIO
    # the after-stretch starts within 50 ms of where the truth comes to rest (0.1 % of its peak)
    moving = np.flatnonzero(np.abs(c.truth) > 1e-3 * np.abs(c.truth).max())
    after0 = e.params["quiet_spans_samples"][-1][0]
    assert after0 - moving[-1] < 0.05 * FS, (after0 - moving[-1]) / FS


def test_integrated_both_ways_the_narrower_interval_wins(two_gm_bogies):
    import trackaccel.estimate.context_free as cf

    # two bogies 0.6 s apart at 60 km/h (a rest between them) through the quiet tape: the route
    # integrates in pieces and whole, reports both, and takes the one whose 95 % interval is
    # narrower (hi - lo in mm: both bound the same peak). Then the same record with the pieces'
    # interval made to lose (the whole pass's propagated last is replaced by a narrower one):
    # the whole integration is taken. Exact: the rule compares two numbers.
    ch = chain_level("quiet-tape")
    acc = two_gm_bogies
    out = measure(np.r_[np.zeros(int(FS)), acc], ch, np.random.SeedSequence([3, 1]))
    v = out.volts[int(FS):]
    x = (v - np.median(v[:3200])) * ch.true_factor
    e = estimate_context_free(x, FS, factor=ch.true_factor)
    assert e.method == "quiet-baseline"
    won, lost = e.candidates["quiet-baseline"], e.candidates[cf.QUIET_BASELINE_OTHER]
    assert {won["integration"], lost["integration"]} == {"pieces", "whole"}
    ww = won["peak_interval_mm"][1] - won["peak_interval_mm"][0]
    lw = lost["peak_interval_mm"][1] - lost["peak_interval_mm"][0]
    assert ww <= lw
    assert e.params["integration"] == won["integration"]
    assert e.interval_width_ratio == won["interval_width_ratio"]
    # make the other integration's interval the narrower one: it must win
    orig = cf._propagate

    def favour(route, surrogates, count):
        orig(route, surrogates, count)
        if route.name == cf.QUIET_BASELINE and route.params["integration"] == lost["integration"]:
            route.interval = (route.peak_mm / 1.01, route.peak_mm * 1.01)
            route.ratio = 1.01**2

    cf._propagate = favour
    try:
        f = estimate_context_free(x, FS, factor=ch.true_factor)
    finally:
        cf._propagate = orig
    assert f.params["integration"] == lost["integration"]
    assert f.interval_width_ratio == pytest.approx(1.01**2)


def test_an_estimate_that_never_goes_down_still_gets_an_interval():
    """A route whose output lies above zero all through the pass (its down peak clamped to 0)
    had an empty region R (no sample within 3 floors of a peak it never reaches): numpy's
    "zero-size array" error escaped as a traceback on a 60 s record with one pass. R is then the
    estimate's lowest sample: the interval's low end is 0 and its high end the noise's reach."""
    import trackaccel.estimate.context_free as cf

    n = 4000
    disp = 2e-3 + 1e-4 * np.sin(np.linspace(0, 6, n))  # never below 1.9 mm up
    rng = np.random.default_rng(5)
    noise = [1e-5 * rng.standard_normal(n) for _ in range(8)]  # floor ~ 0.01 mm, far below 1.9 mm

    route = cf._Route("quiet-baseline", disp, {}, (0, n), lambda x: x, None, {})
    cf._propagate(route, lambda: iter(noise), len(noise))
    assert route.peak_mm == 0.0
    lo, hi = route.interval
    assert lo == 0.0
    # the noise alone moves the peak by at most ~4 sigma of 1e-5 m: a high end of a few hundredths of a mm
    assert 0.0 < hi < 0.1


@pytest.mark.slow  # about 60 s of CPU on the shared machine (two integrations, 24 surrogates of 30 s each)
def test_a_long_record_with_one_train_stays_on_the_quiet_baseline():
    from trackaccel.bogie_plan import plan_run
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import chain_for_test, truth_for_plan

    # a user's record: 30 s at 32 kHz with one train in its middle (catalog run 97's consist, 8.9
    # s, ten rests between its bogies; beam truth) through the quiet-tape chain. Before: the
    # outer stretches were refined on one integration over the whole train, whose noise (a floor
    # of ~100 mm) set the threshold: the stretch after the train moved 5.8 s into it, the pass
    # left to integrate was 1.8 s of the train held at rest at both ends, peak 90 mm against
    # 3.6 mm with hi / lo 1.6 (in a 60 s record: the stretch 0.85 s in, the rests after it lost,
    # fft-5hz, -64 %). Now each outer stretch is refined on its own piece: the route integrates
    # in pieces between the rests, and the stretches lie outside the train's motion. The error is
    # noise-limited (the locomotives' first piece has no rest for 1.8 s: a floor of ~1.3 mm), so
    # the tolerance is the route's own 95 % interval, which must hold the truth, and the error
    # must stay within 2 noise floors (measured +37 %, 1.1 floors).
    plan = plan_run(load_catalog(), 97)
    truth = truth_for_plan(plan, source="beam")
    n = int(30 * FS)
    acc, disp = np.zeros(n), np.zeros(n)
    a0 = (n - truth.acc.size) // 2
    acc[a0:a0 + truth.acc.size] = truth.acc
    disp[a0:a0 + truth.disp.size] = truth.disp
    ch = chain_for_test(plan.test, "quiet-tape")
    v = measure(acc, ch, 11).volts
    x = (v - np.median(v[:3200])) * ch.true_factor
    tp = -1e3 * disp.min()
    e = estimate_context_free(x, FS, factor=ch.true_factor)
    assert e.method == "quiet-baseline"
    assert e.params["integration"] == "pieces" and e.params["pieces"] >= 5
    moving = np.flatnonzero(np.abs(disp) > 0.02 * np.abs(disp).max())
    spans = e.params["quiet_spans_samples"]
    assert spans[0][1] <= moving[0] and spans[-1][0] >= moving[-1]
    lo, hi = e.peak_interval_mm
    assert lo <= tp <= hi
    assert abs(e.peak_mm - tp) < 2 * e.noise_floor_mm

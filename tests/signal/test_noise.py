"""The record's own noise (signal.noise): white-noise level, spectrum integrals, quiet spans of a pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.signal.baseline import refine_quiet_spans
from trackaccel.signal.noise import (
    band_envelope,
    displacement_rms_from_psd,
    find_quiet_spans,
    measure_noise,
    noise_surrogates,
    quantisation_step,
)
from trackaccel.synth.chain import chain_preset, measure
from trackaccel.synth.response import BogieSpec, bogie_response

FS = 32000.0


def test_white_noise_level_recovered_within_10_percent():
    # white Gaussian noise of sigma 0.05 m/s^2 over 6 s; quiet spans 0-2.5 s and 3.5-6 s. One-sided
    # density sigma / sqrt(fs / 2). The 1-30 Hz band mean uses ~8 bins x ~70 dof each (Welch, 0.25 s
    # Hann segments, 50 % overlap): relative sd of the amplitude ~3 %, so 10 % is > 3 sigma; the
    # RMS over 176 000 samples is good to 0.2 %.
    sigma = 0.05
    x = np.random.default_rng(3).normal(0.0, sigma, int(6 * FS)) + 7.0  # an offset is not noise
    est = measure_noise(x, FS, [(0, int(2.5 * FS)), (int(3.5 * FS), int(6 * FS))])
    assert est.rms == pytest.approx(sigma, rel=0.10)
    assert est.density_band == pytest.approx(sigma / math.sqrt(FS / 2), rel=0.10)
    j = est.to_json(factor=2000.0)
    assert j["rms_v"] == pytest.approx(est.rms / 2000.0)
    assert j["density_1_30_ms2_per_rthz"] == pytest.approx(est.density_band)
    assert est.to_json()["rms_v"] is None


def test_displacement_rms_of_white_psd_matches_closed_form():
    # int_{f1}^{f2} S / (2 pi f)^4 df = S / (2 pi)^4 (f1^-3 - f2^-3) / 3
    f = np.linspace(0, 500, 2001)
    S = np.full_like(f, 1e-4)
    exact = math.sqrt(1e-4 / (2 * math.pi) ** 4 * (1 / 2.0**3 - 1 / 400.0**3) / 3)
    assert displacement_rms_from_psd(f, S, 2.0, 400.0) == pytest.approx(exact, rel=0.01)


def test_surrogates_carry_the_measured_spectrum():
    # band-limited noise (10-200 Hz): the surrogates' RMS is the PSD's integral (within 5 %, 16 records
    # of 1 s: ~6000 dof), and their 1-30 Hz density is the measured one (15 %: ~3 sigma of the
    # Welch band mean over 16 s, see above), not the 1-30 Hz density of white noise of that RMS
    rng = np.random.default_rng(5)
    n = int(4 * FS)
    spec = np.fft.rfft(rng.normal(size=n))
    fr = np.fft.rfftfreq(n, 1 / FS)
    x = np.fft.irfft(spec * ((fr > 10) & (fr < 200)), n)
    est = measure_noise(x, FS, [(0, n)])
    sur = noise_surrogates(est, int(FS), FS, 16, 9)
    assert sur.shape == (16, int(FS))
    assert np.sqrt(np.mean(sur**2)) == pytest.approx(np.std(x), rel=0.05)
    back = measure_noise(sur.ravel(), FS, [(0, sur.size)])
    assert back.density_band == pytest.approx(est.density_band, rel=0.15)
    assert abs(back.density_band - est.rms / math.sqrt(FS / 2)) > 0.5 * est.density_band


def test_quantisation_step_found_only_on_a_grid():
    codes = np.random.default_rng(1).integers(-40, 40, 5000)
    assert quantisation_step(codes * 0.0125 + 0.3) == pytest.approx(0.0125)
    assert quantisation_step(np.random.default_rng(1).normal(size=5000)) is None


def _pass(speed_kmh, noise, seed):
    r = bogie_response(BogieSpec("gm", 19.3), speed_kmh, 1, None, FS, "beam")
    n = int(1.25 * FS)
    t = np.arange(n) / FS
    d = -np.interp(t - 0.6, r.t, r.disp, left=0.0, right=0.0)
    a = -np.interp(t - 0.6, r.t, r.acc, left=0.0, right=0.0)
    ch = chain_preset("realistic", **noise)
    v = measure(np.r_[np.zeros(int(FS)), a], ch, seed).volts[int(FS):]
    return (v - np.median(v[:3200])) * ch.true_factor, d


@pytest.mark.parametrize("speed", [60.0, 130.0])
def test_quiet_spans_of_a_synthetic_pass_are_at_rest(speed):
    # one GM bogie through a quiet tape chain (offset, 1 mV drift, hum, 65 dB white noise, no flutter):
    # both stretches found, each at least 0.1 s, and the true displacement inside them below 5 % of
    # its peak: the main basin lies outside; the Winkler basin's uplift lobe (exp(-pi) = 4.3 % of
    # the peak, 2-4 m beyond the axles) has too little acceleration to stand above the noise at
    # 60 km/h and may reach into a stretch (its effect on the peak is in the route's measured bias)
    acc, d = _pass(speed, dict(tape_snr_db=65.0, flutter_pp=0.0), 11)
    qs = find_quiet_spans(acc, FS)
    assert qs.both
    peak = np.abs(d).max()
    for a, b in qs.spans():
        assert b - a >= 0.1 * FS
        assert np.abs(d[a:b]).max() < 0.05 * peak
    # and not wasteful once tightened on the first displacement (what the context-free route
    # uses): between the stretches lies the sleeper's main basin (|d| > 5 % of peak) and at most
    # 0.25 s more (the basin's tails below 5 %, the sleeper's ringing, the 20 ms pads)
    rb, ra = refine_quiet_spans(acc, FS, (qs.before, qs.after))
    moving = np.flatnonzero(np.abs(d) > 5e-2 * peak)
    assert rb[1] <= moving[0] and ra[0] >= moving[-1]
    assert (ra[0] - rb[1]) - (moving[-1] - moving[0]) < 0.25 * FS


def test_pure_noise_has_no_pass_and_bad_spans_are_refused():
    x = np.random.default_rng(2).normal(0, 1.0, int(2 * FS))
    assert find_quiet_spans(x, FS).active is None
    with pytest.raises(ParameterError):
        measure_noise(x, FS, [(0, 10)])


def test_streamed_surrogates_are_the_batch_rows_bit_for_bit():
    from trackaccel.signal.noise import (
        iter_noise_surrogates,
        iter_quantisation_surrogates,
        quantisation_surrogates,
    )

    # one record at a time (bounded memory on a long record) must be the same records as the
    # batch, bit for bit, so the seeded answers do not change; even and odd lengths (the Nyquist bin)
    rng = np.random.default_rng(4)
    x = rng.normal(0.0, 0.1, 4000)
    est = measure_noise(x, FS, [(0, 4000)])
    for n in (3000, 3001):
        batch = noise_surrogates(est, n, FS, 5, np.random.SeedSequence([7, 10]))
        rows = np.array(list(iter_noise_surrogates(est, n, FS, 5, np.random.SeedSequence([7, 10]))))
        np.testing.assert_array_equal(rows, batch)
    step = 0.01
    q = np.rint(np.sin(np.arange(4000) / 300) / step) * step
    batch = quantisation_surrogates(q, FS, step, 4, 3)
    np.testing.assert_array_equal(np.array(list(iter_quantisation_surrogates(q, FS, step, 4, 3))), batch)


def test_hum_fitted_in_chunks_is_removed_from_a_quiet_record():
    from trackaccel.signal.noise import _remove_hum

    # 50/100/150 Hz hum of known amplitude on white noise, fitted over every other 1000-sample
    # block and removed chunk by chunk: what remains is the noise (the fit's own error on 8000
    # samples is ~sigma sqrt(6 / 8000) = 3 % of sigma; 10 % bounds it)
    rng = np.random.default_rng(5)
    t = np.arange(16000) / FS
    noise = rng.normal(0.0, 0.2, t.size)
    hum = 1.0 * np.sin(2 * np.pi * 50 * t + 0.3) + 0.4 * np.cos(2 * np.pi * 100 * t) + 0.2 * np.sin(2 * np.pi * 150 * t)
    rows = (np.arange(t.size) // 1000) % 2 == 0
    out = _remove_hum(noise + hum + 3.0, FS, [50.0, 100.0, 150.0], rows, chunk=700)
    resid = out - 3.0 - noise
    assert np.std(resid) < 0.1 * 0.2


def test_rest_between_two_bogies_is_found_and_none_inside_one():
    # two bogies of a vehicle far apart (0.6 s between their centres at 60 km/h: 10 m) leave the
    # sleeper at rest between them; two close ones (0.12 s) do not
    ch = chain_preset("quiet-tape")
    r = bogie_response(BogieSpec("gm", 19.3), 60.0, 1, None, FS, "beam")
    for gap_s, want in ((0.6, True), (0.12, False)):
        n = int(2.2 * FS)
        t = np.arange(n) / FS
        acc = np.zeros(n)
        for tc in (0.7, 0.7 + gap_s):
            acc -= np.interp(t - tc, r.t, r.acc, left=0.0, right=0.0)
        out = measure(np.r_[np.zeros(int(FS)), acc], ch, np.random.SeedSequence([3, 1]))
        v = out.volts[int(FS):]
        qs = find_quiet_spans((v - np.median(v[:3200])) * ch.true_factor, FS)
        assert qs.both
        if want:
            assert len(qs.rests) == 1, qs
            a, b = qs.rests[0]
            # inside the gap between the two pulses, where the beam's response has decayed
            assert 0.7 * FS < a < b < (0.7 + gap_s) * FS
        else:
            assert qs.rests == (), qs


def test_flank_margin_times_the_main_rise_not_a_bump_at_the_edge():
    from trackaccel.signal.noise import _flank_margin

    # a flank (from the detected edge into the pass) whose edge sits on a small bump: 40 ms at
    # 1.05 thresholds, a 10 ms dip to 0.8 thresholds, then the main rise at gamma = 150 /s to the
    # envelope's peak (the trailing uplift lobe of site 1, GM at 120 km/h, quiet-tape seed 2). The
    # margin is the time the basin, decaying at the main rise's rate, takes from the threshold to
    # the at-rest level: ln(thr / floor) / gamma = ln(33.3) / 150 = 23 ms. Timing the rise from
    # the edge gave ~3.4 times that (the bump's 50 ms plus the rise to mid, 9 ms). Tolerance 10 %:
    # the rise to mid takes 9 ms, read on a 32 kHz grid.
    thr, env_max, floor, gamma = 1.0, 15.0, 15.0 * 2e-3, 150.0
    t = np.arange(int(0.05 * FS)) / FS
    rise = np.minimum(thr * np.exp(gamma * t), env_max)
    env = np.r_[thr, np.full(int(0.04 * FS), 1.05 * thr), np.full(int(0.01 * FS), 0.8 * thr), rise]
    want = math.log(thr / floor) / gamma
    got = _flank_margin(env, thr, floor, env_max, FS)
    assert abs(got - want) < 0.1 * want, (got, want)
    # a flank that rises without dipping below the threshold (a basin's slow tail, 60 km/h) is
    # timed from the edge: its slow rate is the basin's own (gamma = 40 /s here)
    slow = np.minimum(thr * np.exp(40.0 * np.arange(int(0.2 * FS)) / FS), env_max)
    want_slow = math.log(thr / floor) / 40.0
    assert abs(_flank_margin(slow, thr, floor, env_max, FS) - want_slow) < 0.1 * want_slow


def test_rest_between_bogies_is_found_at_the_rest_level_on_a_quiet_chain(two_gm_bogies):
    # a 24-bit chain's threshold (4 noise RMS) lies far below the rest level of the rests inside
    # the pass (2 % of the envelope's peak): the gaps are looked for at that level, not at the
    # threshold. Two GM bogies 0.6 s apart at 60 km/h plus, between them, a 12 Hz ripple at 1.5 %
    # of the envelope's peak, above the threshold (1.05 % here), below the rest level (a displacement of 1e-4 of the peak
    # at 12 Hz: the sleeper is at rest in the Milne sense). Before, the ripple stood above the
    # 24-bit threshold and the gap was not a rest: the whole-run records of the GM and AQMH
    # vehicles were integrated over 3.6-4.8 s at a floor of ~1 mm.
    ch = chain_preset("digital-24bit")
    acc = two_gm_bogies
    t = np.arange(acc.size) / FS
    _, env = band_envelope(acc, FS, hum_hz=None)
    gap = (t > 0.9) & (t < 1.1)
    acc[gap] += 0.015 * np.sqrt(2) * env.max() * np.sin(2 * np.pi * 12.0 * t[gap]) * np.hanning(gap.sum())
    out = measure(np.r_[np.zeros(int(FS)), acc], ch, np.random.SeedSequence([3, 1]))
    v = out.volts[int(FS):]
    qs = find_quiet_spans((v - np.median(v[:3200])) * ch.true_factor, FS)
    assert qs.both
    assert qs.threshold < 0.012 * env.max()  # the structure: the ripple is above the threshold
    assert len(qs.rests) == 1, qs
    a, b = qs.rests[0]
    assert 0.7 * FS < a < b < 1.3 * FS

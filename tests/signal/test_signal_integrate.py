"""Double integration (thesis 4.9) checked against analytic displacements and between methods."""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.record import ChannelMeta, Record
from trackaccel.signal import integrate as ig
from trackaccel.signal.filters import highpass_zero_phase
from trackaccel.signal.window import hann_tailed_window, padded_length

FS = 32000.0
N = 18000  # the thesis's section length (4.7)


def hann_burst(t, f, t1, t2, amp=1.0, phase=0.0):
    """Displacement amp * hann(t) * sin(w t + phase) and its exact second derivative."""
    T = t2 - t1
    u = (t - t1) / T
    inside = (u >= 0) & (u <= 1)
    k = 2 * np.pi / T
    e = np.where(inside, 0.5 * (1 - np.cos(k * (t - t1))), 0.0)
    de = np.where(inside, 0.5 * k * np.sin(k * (t - t1)), 0.0)
    dde = np.where(inside, 0.5 * k**2 * np.cos(k * (t - t1)), 0.0)
    w = 2 * np.pi * f
    s, c = np.sin(w * t + phase), np.cos(w * t + phase)
    d = amp * e * s
    a = amp * (dde * s + 2 * de * w * c - e * w**2 * s)
    return d, a


def analytic(n=N, comps=((20.0, 1e-3), (57.0, 3e-4), (180.0, 5e-5), (400.0, 1e-5)), t1=0.08, t2=0.48):
    t = np.arange(n) / FS
    d = np.zeros(n)
    a = np.zeros(n)
    for i, (f, amp) in enumerate(comps):
        dd, aa = hann_burst(t, f, t1, t2, amp, phase=0.4 * i)
        d += dd
        a += aa
    return t, d, a


INNER = slice(2000, N - 2000)  # away from the 2000-point tapers


@pytest.mark.parametrize("method", ["fft", "time"])
def test_analytic_double_integration_within_1_percent(method):
    # Hann-windowed sinusoids between 20 and 400 Hz, high-pass off: the displacement is recovered
    # within 1 % of its peak (measured 4e-5; the trapezoid error at 400 Hz is ~5e-4 of that component)
    _, d, a = analytic()
    res = ig.displacement(Record(a, FS, units="m/s^2"), method=method, highpass_hz=0)
    err = np.max(np.abs(res.record.samples - d)[INNER]) / np.max(np.abs(d))
    assert err < 0.01


def test_analytic_with_thesis_highpass_matches_filtered_truth():
    # with the 15 Hz high-pass on, the FFT route equals the truth through the same zero-phase filter
    _, d, a = analytic()
    res = ig.displacement(Record(a, FS, units="m/s^2"), preset="thesis")
    truth = highpass_zero_phase(d, FS, 15.0, 4)
    err = np.max(np.abs(res.record.samples - truth)[INNER]) / np.max(np.abs(truth))
    assert err < 0.01
    # and the 15 Hz corner does cost the 20 Hz component: the unfiltered truth is off by > 1 %
    assert np.max(np.abs(res.record.samples - d)[INNER]) / np.max(np.abs(d)) > 0.01


def test_sign_is_kept_and_frequency_vector_is_correct():
    # d = A hann(t) sin(wt) and its exact acceleration: the sign of d is kept (not -abs() as in
    # FFTINT4.M). A tone at 3/4 of Nyquist exercises the upper bins that the listing divides by
    # wrong frequencies.
    t = np.arange(N) / FS
    for f in (100.0, 12000.0):
        d, a = hann_burst(t, f, 0.08, 0.48, 1e-6)
        res = ig.displacement(Record(a, FS, units="m/s^2"), highpass_hz=0, taper=2000, preset="thesis")
        inner = res.record.samples[INNER]
        assert np.max(np.abs(inner - d[INNER])) < 0.01 * 1e-6
        # the listing's two-sided vector 32000*(0:N-1)/N would put 12 kHz at 20.77 kHz for the
        # mirrored bins: dividing by that gives the wrong amplitude
        nfft = res.nfft
        wrong = FS * np.arange(nfft) / nfft
        spec = np.fft.fft(np.concatenate([a * hann_tailed_window(N, 0, N, 2000), np.zeros(nfft - N)]))
        spec[1:] /= -((2 * np.pi * wrong[1:]) ** 2)
        spec[0] = 0
        bad = np.real(np.fft.ifft(spec))[:N]
        if f > 1000:
            assert np.max(np.abs(bad[INNER] - d[INNER])) > 0.2 * 1e-6


@pytest.mark.parametrize("method", ["fft", "time"])
def test_offset_and_drift_do_not_leak(method):
    _, d, a = analytic()
    t = np.arange(N) / FS
    base = ig.displacement(Record(a, FS, units="m/s^2"), method=method, highpass_hz=0).record.samples
    spoiled = a + 3.0 + 40.0 * t  # 3 m/s^2 offset and 40 m/s^2/s drift
    res = ig.displacement(Record(spoiled, FS, units="m/s^2"), method=method, highpass_hz=0).record.samples
    # the end-point line (4.9.3) removes offset + linear drift exactly: float round-off only
    assert np.max(np.abs(res - base)) < 1e-6 * np.max(np.abs(d))
    # a mean-only detrend would leave the drift: the check can fail
    mean_only = ig.displacement(Record(spoiled, FS, units="m/s^2"), method=method, highpass_hz=0, detrend="mean")
    assert np.max(np.abs(mean_only.record.samples - base)) > 0.05 * np.max(np.abs(d))


def test_fft_and_time_routes_agree_on_band_limited_signal():
    from scipy.signal import butter, sosfiltfilt

    rng = np.random.default_rng(7)
    sos = butter(4, [60.0, 400.0], btype="bandpass", fs=FS, output="sos")
    a = sosfiltfilt(sos, rng.normal(size=N)) * hann_tailed_window(N, 2000, N - 2000, 4000)
    a *= 10.0 / np.std(a)
    r_fft = ig.displacement(Record(a, FS, units="m/s^2"), method="fft", highpass_hz=15.0)
    r_time = ig.displacement(Record(a, FS, units="m/s^2"), method="time", highpass_hz=15.0)
    peak = np.max(np.abs(r_fft.record.samples[INNER]))
    # well above the corner both routes integrate exactly; they differ by the trapezoid error
    # (~(w h)^2/12 per pass, 2e-4 at 400 Hz) and the extra high-pass passes (|H|^4 = 0.99992 at 60 Hz)
    assert np.max(np.abs(r_fft.record.samples - r_time.record.samples)[INNER]) < 0.02 * peak
    assert r_fft.peak_displacement_mm == pytest.approx(r_time.peak_displacement_mm, rel=0.02)


def test_padding_is_a_power_of_two_and_never_truncates():
    assert padded_length(18000, 2000) == 32768  # the thesis's 2^15 for 18 000 samples
    assert padded_length(40000, 2000) == 65536
    assert padded_length(16384, 0) == 16384
    assert padded_length(16384, 1) == 32768
    t = np.arange(40000) / FS
    res = ig.displacement(Record(np.sin(2 * np.pi * 50 * t), FS, units="m/s^2"), preset="thesis")
    assert res.nfft == 65536 and res.record.n == 40000


def test_window_matches_fftint4_listing():
    # W3 = [zeros(1,8000) W2(1:1000)' ones(1,5000) W2(1001:2000)' zeros], W2 = hanning(2000)
    w = hann_tailed_window(18000, 8000, 15000, 2000)
    k = np.arange(1, 2001)
    w2 = 0.5 * (1 - np.cos(2 * np.pi * k / 2001))
    ref = np.concatenate([np.zeros(8000), w2[:1000], np.ones(5000), w2[1000:], np.zeros(3000)])
    np.testing.assert_array_equal(w, ref)
    assert ig.flat_region((8000, 15000), 2000) == (9000, 14000)


def test_peaks_are_measured_on_the_flat_part_of_the_window():
    t = np.arange(N) / FS
    d = -1e-4 * np.exp(-(((t - 0.3) / 0.004) ** 2)) + 0.5e-4 * np.exp(-(((t - 0.2) / 0.004) ** 2))
    a = np.gradient(np.gradient(d, t), t)
    res = ig.displacement(Record(a, FS, units="m/s^2"), highpass_hz=0, dc_bins=1, window=(3000, 16000), preset="thesis")
    assert res.peak_region == (4000, 15000)
    # the FFT route cannot return the mean over its 2^15-sample block (DC bin removed): the truth
    # without that mean is the reference (the shift is 0.35 % of the downward peak)
    ref = d - d.sum() / res.nfft
    assert res.peak_down_mm == pytest.approx(-1000 * ref.min(), rel=2e-3)
    assert res.peak_up_mm == pytest.approx(1000 * ref.max(), rel=2e-3)
    assert res.peak_displacement_mm == res.peak_down_mm
    assert res.peaks.direction == "down"
    assert abs(res.to_dict()["t_peak_down_s"] - 0.3) < 1e-3


def test_volts_are_scaled_and_history_records_every_parameter():
    _, d, a = analytic()
    meta = ChannelMeta(run=97, site=2, source="x.txt")
    rec = Record(a / 1930.0, FS, units="V", meta=meta)
    res = ig.displacement(rec, factor=1930.0, highpass_hz=0, taper=1000, pad=500, preset="thesis")
    names = [s.name for s in res.record.history]
    assert names == ["scale", "displacement_fft"]
    p = res.record.history[-1].params
    for key in ("taper", "pad", "highpass_hz", "order", "dc_bins", "detrend", "window", "nfft", "method", "preset"):
        assert key in p
    assert p["taper"] == 1000 and p["pad"] == 500 and p["highpass_hz"] == 0
    assert res.record.units == "m"
    ref = ig.displacement(Record(a, FS, units="m/s^2"), highpass_hz=0, taper=1000, pad=500, preset="thesis")
    np.testing.assert_allclose(res.record.samples, ref.record.samples, atol=1e-12)
    out = res.to_dict()
    for key in ("peak_down_mm", "peak_up_mm", "peak_displacement_mm", "fs_hz", "n_samples", "parameters"):
        assert key in out
    assert out["n_samples"] == N and out["fs_hz"] == FS


def test_polarity_flips_the_result():
    _, d, a = analytic()
    up = ig.displacement(Record(a, FS, units="m/s^2"), highpass_hz=0, preset="thesis")
    down = ig.displacement(Record(a, FS, units="m/s^2"), highpass_hz=0, polarity=-1, preset="thesis")
    np.testing.assert_allclose(down.record.samples, -up.record.samples, atol=1e-15)
    assert down.peak_down_mm == pytest.approx(up.peak_up_mm)


def test_frequency_domain_highpass_matches_sosfiltfilt_away_from_edges():
    _, d, a = analytic()
    r_t = ig.displacement(Record(a, FS, units="m/s^2"), highpass_domain="time", preset="thesis")
    r_f = ig.displacement(Record(a, FS, units="m/s^2"), highpass_domain="frequency", preset="thesis")
    peak = np.max(np.abs(r_t.record.samples[INNER]))
    assert np.max(np.abs(r_t.record.samples - r_f.record.samples)[INNER]) < 0.01 * peak


def test_registry_presets_and_errors():
    calls = {}

    def zero_method(acc, fs, *, window=None, gain=1.0, keep_stages=False):
        calls["gain"] = gain
        n = acc.size
        return np.zeros(n), {"nfft": None, "window": (0, n), "flat": (0, n)}

    ig.register_method("zero-test", zero_method, "test method")
    try:
        ig.PRESETS["zero-preset"] = {"method": "zero-test", "gain": 2.5}
        rec = Record(np.ones(100), FS, units="m/s^2")
        res = ig.displacement(rec, preset="zero-preset")
        assert calls["gain"] == 2.5 and res.method == "zero-test" and res.peak_displacement_mm == 0.0
        res = ig.displacement(rec, method="zero-test", gain=4.0)
        assert calls["gain"] == 4.0
        with pytest.raises(ParameterError, match="no parameter 'taper'"):
            ig.displacement(rec, method="zero-test", taper=10)
    finally:
        ig.METHODS.pop("zero-test")
        ig.PRESETS.pop("zero-preset")
    rec = Record(np.ones(5000), FS, units="m/s^2")
    with pytest.raises(ParameterError, match="unknown integration method 'nope'; methods: fft, time"):
        ig.displacement(rec, method="nope")
    with pytest.raises(ParameterError, match="unknown preset"):
        ig.displacement(rec, preset="nope")
    with pytest.raises(ParameterError, match="no parameter 'bogus'"):
        ig.displacement(rec, bogus=1, preset="thesis")
    # a preset's shared parameters carry over to another method
    m, _, p = ig.resolve_params("time", "thesis", highpass_hz=5.0)
    assert m == "time" and p["highpass_hz"] == 5.0 and p["taper"] == 2000 and "dc_bins" not in p


def test_bad_parameters_raise_parameter_error():
    rec = Record(np.ones(1500), FS, units="m/s^2")
    with pytest.raises(ParameterError, match="shorter than the taper"):
        ig.displacement(rec, preset="thesis")  # 1500 samples < 2000-point taper
    rec = Record(np.ones(5000), FS, units="m/s^2")
    with pytest.raises(ParameterError, match="outside the record"):
        ig.displacement(rec, window=(1000, 6000), preset="thesis")
    with pytest.raises(ParameterError, match="shorter than the taper"):
        ig.displacement(rec, window=(1000, 2500), preset="thesis")
    with pytest.raises(ParameterError, match="calibration factor"):
        ig.displacement(Record(np.ones(5000), FS, units="V"), preset="thesis")
    with pytest.raises(ParameterError, match="high-pass corner"):
        ig.displacement(rec, highpass_hz=20000.0, preset="thesis")
    with pytest.raises(ParameterError, match="dc_bins"):
        ig.displacement(rec, dc_bins=0, preset="thesis")

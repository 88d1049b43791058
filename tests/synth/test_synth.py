"""The synthetic measurement chain and recordings (trackaccel.synth), against analytic responses.

Every tolerance is stated where it is used. Records are short (a few seconds at most) to stay fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.synth import chain as ch
from trackaccel.synth.response import BogieSpec, beam_track, bogie_response

FS = 32000.0


def _amplitude(x: np.ndarray, f: float, fs: float = FS) -> float:
    """Amplitude of the f-Hz component of x by least squares (x spans whole cycles)."""
    t = np.arange(x.size) / fs
    A = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(math.hypot(c[0], c[1]))


def test_rolloff_corner_is_minus_3db_and_passband_flat():
    p = ch.chain_preset("none")
    scale = p.amp_units_per_volt * p.accelerometer_factor
    # 1 Hz tone for 14 s; measure the last 8 s (after ~10 time constants the transient is < 1e-4)
    n = int(14 * FS)
    t = np.arange(n) / FS
    y = ch.sensor_amplifier(np.sin(2 * np.pi * p.rolloff_hz * t), p) * scale
    g = _amplitude(y[-int(8 * FS):], p.rolloff_hz)
    # Butterworth: |H(fc)| = 1/sqrt(2) whatever the order; the bilinear transform at 32 kHz warps
    # a 1 Hz corner by < 1e-8, so 0.5 % is generous for the fit over 8 whole cycles.
    assert g == pytest.approx(1 / math.sqrt(2), rel=5e-3)
    assert abs(ch.rolloff_response(np.array([p.rolloff_hz]), p)[0]) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    # at 20 Hz a 2nd-order high-pass at 1 Hz passes 1/sqrt(1 + (1/20)^4) = 0.99999688
    y20 = ch.sensor_amplifier(np.sin(2 * np.pi * 20 * t[: int(3 * FS)]), p) * scale
    assert _amplitude(y20[-int(2 * FS):], 20) == pytest.approx(1.0, abs=2e-4)


def test_adc_quantisation_step_and_clipping():
    p = ch.ChainParams()
    q = p.lsb_v
    assert q == pytest.approx(2 * 1.25 / 4096)  # 12 bits over +/-1.25 V
    v = np.linspace(-1.0, 1.0, 10001)
    out, n_clip = ch.digitise(v, p)
    assert n_clip == 0
    assert np.max(np.abs(out - v)) <= q / 2 + 1e-12  # rounding: at most half a step
    assert np.allclose(out / q, np.round(out / q))  # every value is a whole number of steps
    codes = np.unique(np.round(out / q))
    assert np.all(np.diff(codes) == 1)  # no missing codes on a fine ramp
    big, n_clip = ch.digitise(np.array([-5.0, -1.3, 0.0, 1.3, 5.0]), p)
    assert n_clip == 4
    assert big[0] == pytest.approx(-2048 * q) and big[-1] == pytest.approx(2047 * q)


def test_hum_frequency_and_harmonics():
    p = ch.ChainParams()
    n = int(FS)  # 1 s: 50 whole cycles, bins 1 Hz apart
    h = ch.hum(n, p)
    spec = np.abs(np.fft.rfft(h)) * 2 / n
    f = np.fft.rfftfreq(n, 1 / FS)
    assert f[np.argmax(spec)] == pytest.approx(50.0)
    assert spec[50] == pytest.approx(p.hum_v, rel=1e-9)
    assert spec[150] == pytest.approx(0.3 * p.hum_v, rel=1e-9)  # the 3rd harmonic's stated share


def test_flutter_level_and_time_base_warp():
    p = ch.ChainParams()
    d = ch.flutter(np.random.default_rng(3), int(4 * FS), p)
    assert d.std() == pytest.approx(p.flutter_pp / 6, rel=1e-6)  # p-p = 6 sigma by construction
    # a pure tone replayed with flutter keeps its amplitude (interpolation error at 159 Hz is tiny)
    x = np.sin(2 * np.pi * 159.155 * np.arange(d.size) / FS)
    y = ch.time_base_warp(x, d, FS)
    assert np.sqrt(np.mean(y**2)) == pytest.approx(np.sqrt(np.mean(x**2)), rel=1e-3)
    assert not np.allclose(x, y)


def test_tone_rms_is_one_volt_and_true_factor_matches_table_4_2():
    p = ch.chain_preset("none")
    out = ch.tone(p, seed=1, duration_s=0.5)
    v = (out.volts - p.tape_offset_v) / p.tape_gain
    # 1.414 V peak -> 0.99985 V RMS; quantisation adds LSB^2/12 (0.0002 V RMS): 0.1 %
    assert np.sqrt(np.mean(v**2)) == pytest.approx(1.414 / math.sqrt(2), rel=1e-3)
    # R67: gain from its replayed difference 1.463 V; Table 4.2 prints 1930 (4 significant digits)
    assert ch.true_factor(p) == pytest.approx(1930, rel=5e-4)


def test_calibration_of_synthetic_tone_recovers_true_factor():
    from trackaccel.record import Record
    from trackaccel.signal.calibrate import calibrate
    from trackaccel.synth.recording import chain_for_test

    for test in (1, 2, 3):
        p = chain_for_test(test, "realistic")
        out = ch.tone(p, seed=test, duration_s=0.5)
        rec = Record(samples=out.volts, fs=FS, units="V")
        res = calibrate(rec, accelerometer_factor=p.accelerometer_factor)
        # the bound: within 0.2 % of the factor that made the record
        assert res.calibration_factor == pytest.approx(out.info["true_factor"], rel=2e-3)


def test_measure_is_deterministic_by_seed():
    p = ch.ChainParams()
    acc = np.sin(2 * np.pi * 7 * np.arange(int(0.5 * FS)) / FS)
    a = ch.measure(acc, p, 11).volts
    b = ch.measure(acc, p, 11).volts
    c = ch.measure(acc, p, 12).volts
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_noise_levels_scale_as_stated():
    acc = np.zeros(int(FS))
    real = ch.measure(acc, ch.chain_preset("realistic"), 5)
    # carrier noise: 45 dB below 1 V RMS at the tape input, times the tape gain (the info holds the
    # standard deviation; the noise is scaled to its RMS, which includes the tiny DC bin: 1e-4)
    assert real.info["carrier_noise_rms_v"] == pytest.approx(10 ** (-45 / 20) * ch.ChainParams().tape_gain, rel=1e-4)
    # FM speed error: sigma_d / deviation * 1.414 V
    want = 0.003 / 6 / 0.40 * 1.414 * ch.ChainParams().tape_gain
    assert real.info["fm_speed_error_rms_v"] == pytest.approx(want, rel=1e-4)
    none = ch.measure(acc, ch.chain_preset("none"), 5)
    assert np.ptp(none.volts) == 0  # only the offset, quantised


def test_chain_params_refuse_nonsense():
    with pytest.raises(ParameterError):
        ch.ChainParams(rolloff_hz=-1)
    with pytest.raises(ParameterError):
        ch.ChainParams(tape_bandwidth_hz=20000)
    with pytest.raises(ParameterError):
        ch.chain_preset("loud")
    assert ch.ChainParams.from_dict(ch.ChainParams().to_dict()) == ch.ChainParams()


def test_beam_source_matches_winkler_beam_at_crawl_speed():
    # at 5 km/h the sleeper oscillator (70 Hz) is quasi-static: the peak rail-seat force is the
    # beam's sum over both axles, F = P s beta / 2 (eta(0) + eta(beta axs)); displacement F / kb
    spec = BogieSpec("aqmh4228")
    r = bogie_response(spec, 5.0, 3, 43e6)
    tr = beam_track(43e6)
    b, axs = tr["beta"], 1.753
    P = r.info["axle_load_t"] * 1000 * 9.81 / 2
    eta = math.exp(-b * axs) * (math.cos(b * axs) + math.sin(b * axs))
    want = P * tr["spacing"] * b / 2 * (1 + eta) / 43e6
    # 0.5 %: the discrete 32 kHz grid and the residual dynamic overshoot at crawl speed
    assert r.disp.max() == pytest.approx(want, rel=5e-3)
    # and d''(t) is the acceleration returned: finite-difference check on the smooth part
    acc_fd = np.gradient(np.gradient(r.disp, 1 / FS), 1 / FS)
    k = np.argmax(r.disp)
    assert r.acc[k] == pytest.approx(acc_fd[k], rel=2e-2, abs=1e-3)


def test_windows_line_up_with_placed_bogies():
    from trackaccel.catalog import load_catalog
    from trackaccel.synth.recording import plan_run

    cat = load_catalog()
    for run in sorted(set(cat.windows["run"].to_list())):
        plan = plan_run(cat, run)
        times = {}
        for b in plan.bogies:
            times.setdefault(b.owner, []).append((b.which, b.t_centre_s))
        for w in plan.windows:
            owners = str(w["vehicles"]).split("|")
            for i, o in enumerate(owners):
                if o not in times:
                    continue
                if w["kind"] == "pair":
                    which = "trail" if i == 0 else "lead"
                elif w["kind"] in ("lead", "trail"):
                    which = w["kind"]
                else:
                    which = None
                ts = [t for wh, t in times[o] if which is None or wh == which or wh.startswith("articulated")]
                assert any(w["start_s"] <= t <= w["end_s"] for t in ts), (run, w["letter"], o, ts)


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_written_run_reads_back_with_truth(tmp_path):
    from trackaccel.catalog import load_catalog
    from trackaccel.io import read
    from trackaccel.synth.recording import read_truth, synthesize_run, write_run, write_tone

    cat = load_catalog()
    res = write_run(cat, 94, tmp_path, seed=3, noise="realistic", time_decimals=6, value_digits=6)
    rec = read(res.path)
    assert rec.fs == pytest.approx(FS, rel=1e-6)
    assert rec.n == res.n_samples
    assert rec.meta.run == 94 and rec.meta.site == 2
    assert rec.meta.extra["synthetic"] is True
    t, d, meta = read_truth(res.truth_path)
    assert d.size == rec.n and meta["seed"] == 3 and meta["synthetic"] is True
    assert meta["true_factor"] == pytest.approx(res.true_factor)
    # the truth is the sleeper deflection: negative (down), a few mm at site 2 (kb = 17 MN/m)
    assert 1.0 < -d.min() * 1e3 < 6.0
    # deterministic: the same seed gives the same volts (those written, to the 6 digits printed)
    again, *_ = synthesize_run(cat, 94, seed=3, noise="realistic")
    assert np.allclose(again.samples, rec.samples, rtol=1e-5, atol=1e-7)
    other, *_ = synthesize_run(cat, 94, seed=4, noise="realistic")
    assert not np.allclose(other.samples, rec.samples, rtol=1e-5, atol=1e-7)
    tone = write_tone(cat, 2, tmp_path, seed=3, duration_s=0.25)
    tr = read(tone.path)
    assert tr.n == 8000 and tr.meta.run == 85


# ----------------------------------------------------------------------------------------------
# named noise levels (issue 10, item 4)
# ----------------------------------------------------------------------------------------------


def _butter_power(f: np.ndarray, order: int, fc: float, kind: str) -> np.ndarray:
    """|H(f)|^2 of an analog Butterworth filter (the chain's filters are bilinear Butterworths;
    below 30 Hz and for noise bandwidths the warping at 32 kHz is below 1 %)."""
    r = (fc / np.maximum(f, 1e-12)) ** (2 * order)
    return 1 / (1 + r) if kind == "high" else 1 / (1 + 1 / r)


def _predicted(p: ch.ChainParams) -> tuple[float, float]:
    """(RMS [V] with the drift off, mean 1-30 Hz density [V/sqrt(Hz)]) of a quiet record, from the
    level's stated parameters: carrier noise white to the tape band, FM speed error white over the
    flutter band, hum harmonics, quantisation step^2/12 white to Nyquist, the digitiser's noise
    white to Nyquist, the sensor's white noise shaped by the roll-off and the two low-passes."""
    g, nyq = p.tape_gain, FS / 2
    car = 0.0 if math.isinf(p.tape_snr_db) else g * 10 ** (-p.tape_snr_db / 20)
    fm = g * p.flutter_pp / 6 / p.fm_deviation * p.full_scale_peak_v * 10 ** (-p.tape_speed_compensation_db / 20)
    hum = g * p.hum_v * math.sqrt((1 + sum(h * h for h in p.hum_harmonics)) / 2)
    q2 = p.lsb_v**2 / 12
    sens = g * p.sensor_noise_density / (p.amp_units_per_volt * p.accelerometer_factor)  # V/sqrt(Hz)
    f = np.linspace(0.0, nyq, 400001)
    shape = (_butter_power(f, p.rolloff_order, p.rolloff_hz, "high") * _butter_power(f, 2, p.amp_lowpass_hz, "low")
             * _butter_power(f, p.tape_lowpass_order, p.tape_bandwidth_hz, "low"))
    var = car**2 + fm**2 + hum**2 + q2 + p.adc_noise_rms_v**2 + sens**2 * np.trapezoid(shape, f)
    fb = np.linspace(1.0, 30.0, 2901)
    lo, hi = p.flutter_band_hz
    psd = (car**2 / p.tape_bandwidth_hz + fm**2 / (hi - lo) + (q2 + p.adc_noise_rms_v**2) / nyq
           + sens**2 * np.mean(_butter_power(fb, p.rolloff_order, p.rolloff_hz, "high")))
    return math.sqrt(var), math.sqrt(psd)


@pytest.mark.parametrize("level", ch.LEVELS)
def test_named_level_measured_noise_matches_its_parameters(level):
    p = ch.chain_preset(level)
    if level == "none":
        q = ch.quiet_noise(p, seed=3, duration_s=2.0)
        assert q["rms_v"] == 0 and q["density_1_30_v_per_rthz"] == 0  # no random component at all
        return
    rms_pred, dens_pred = _predicted(p)
    # 16 s of silence, drift off for the RMS (the drift lives below 0.2 Hz: over 16 s its few
    # FFT bins, the DC bin among them, make its mean-removed RMS a random share of the stated one)
    q = ch.quiet_noise(p.replace(drift_rms_v=0.0), seed=3, duration_s=16.0)
    # RMS of >100k independent samples of band-limited Gaussian noise: 0.3 %; the step^2/12
    # quantisation model is within a few % once the noise spans a step (quiet-tape: 0.6 step):
    # 5 %
    assert q["rms_v"] == pytest.approx(rms_pred, rel=0.05), (level, q["rms_v"], rms_pred)
    # the band density with the drift ON (Welch with linear detrend keeps it out of 1-30 Hz):
    # 117 bins of 0.25 Hz x 7 half-overlapping segments: the mean PSD scatters by about 4 %, its
    # square root by 2 %; 10 % is 5 sigma
    qd = ch.quiet_noise(p, seed=3, duration_s=16.0)
    assert qd["density_1_30_v_per_rthz"] == pytest.approx(dens_pred, rel=0.10), (level, qd, dens_pred)
    assert qd["density_1_30_m_s2_per_rthz"] == pytest.approx(qd["density_1_30_v_per_rthz"] * p.true_factor)


def test_levels_are_ordered_and_fm_tape_is_realistic_bit_for_bit():
    from trackaccel.synth.recording import chain_for_test

    acc = 3.0 * np.sin(2 * np.pi * 7 * np.arange(int(0.5 * FS)) / FS)
    real = ch.measure(acc, ch.chain_preset("realistic"), 21)
    fm = ch.measure(acc, ch.chain_preset("fm-tape"), 21)
    assert np.array_equal(real.volts, fm.volts)
    assert chain_for_test(2, "realistic") == chain_for_test(2, "fm-tape")
    assert ch.ALIASES["realistic"] == "fm-tape"
    # the 2-30 Hz noise in acceleration falls with every step down the list (the docs' table):
    # fm-tape about 24 dB above quiet-tape, which is about 20 dB above the 24-bit chain
    d = {lv: ch.quiet_noise(lv, seed=1, duration_s=8.0)["density_2_30_m_s2_per_rthz"] for lv in ch.LEVELS}
    assert d["none"] == 0 < d["digital-24bit"] < d["quiet-tape"] < d["fm-tape"]
    assert 20 < 20 * math.log10(d["fm-tape"] / d["quiet-tape"]) < 28
    assert 15 < 20 * math.log10(d["quiet-tape"] / d["digital-24bit"]) < 25


def test_new_chain_fields_leave_the_1990_provenance_and_draws_alone():
    p = ch.ChainParams()
    d = p.to_dict()
    # the fields added for the digital chain are not in a 1990-chain provenance (its hash is
    # unchanged), but round-trip when set
    assert "sensor_noise_density" not in d and "adc_noise_rms_v" not in d
    q = ch.chain_preset("digital-24bit")
    assert ch.ChainParams.from_dict(q.to_dict()) == q
    # switching the sensor noise on adds exactly the (filtered) sensor noise: every other
    # component's draw is the same (own child of the seed)
    acc = np.zeros(int(0.5 * FS))
    a = ch.measure(acc, p.replace(adc_bits=24, adc_full_scale_v=5.0), 4).volts
    b = ch.measure(acc, p.replace(adc_bits=24, adc_full_scale_v=5.0, sensor_noise_density=1e-2), 4).volts
    diff = b - a
    # 1e-2 m/s^2/sqrt(Hz) over ~5 kHz, times 1/(1000 * 0.9987) V per m/s^2 and the tape gain 0.517:
    # 1e-2 * sqrt(5.1e3) * 0.517 / 998.7 = 0.37 mV RMS (24-bit steps of 0.6 uV add nothing)
    assert np.sqrt(np.mean(diff**2)) == pytest.approx(1e-2 * math.sqrt(5.13e3) * p.tape_gain / 998.7, rel=0.05)


def test_digital_chain_tone_calibrates_to_its_true_factor():
    from trackaccel.record import Record
    from trackaccel.signal.calibrate import calibrate
    from trackaccel.synth.recording import chain_for_test

    p = chain_for_test(1, "digital-24bit")
    assert p.tape_gain == 1.0 and p.adc_bits == 24  # no tape: the day's Table 4.2 gain is not applied
    out = ch.tone(p, seed=2, duration_s=0.5)
    # the thesis's formula with the chain's scaling in place of its "x 1000" amplifier gain
    res = calibrate(Record(samples=out.volts, fs=FS, units="V"), gain=p.amp_units_per_volt,
                    accelerometer_factor=p.accelerometer_factor)
    # 20 mV/g: 9.80665 / 0.020 = 490.3 m/s^2 per V; the 0.2 % bound
    assert out.info["true_factor"] == pytest.approx(9.80665 / 0.020, rel=1e-12)
    assert res.calibration_factor == pytest.approx(out.info["true_factor"], rel=2e-3)

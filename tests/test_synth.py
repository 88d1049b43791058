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

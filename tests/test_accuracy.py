"""Displacement methods against analytic and synthetic truth (trackaccel.signal.methods_extra,
trackaccel.accuracy). Few, short windows: the full study is `trackaccel accuracy` (docs/accuracy.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal as sps

import trackaccel.signal.methods_extra as mx
from trackaccel import accuracy as acc_mod
from trackaccel.errors import ParameterError

FS = 32000.0


def _pulse(n_s: float = 0.8, sigma: float = 0.05, amp: float = 1.5e-3, pre_s: float = 1.0):
    """A one-sided downward Gaussian pulse d(t) = -amp exp(-t^2 / 2 sigma^2) and its exact
    second derivative, centred in a section of n_s seconds that follows pre_s seconds of rest."""
    n = int((pre_s + n_s) * FS)
    t = np.arange(n) / FS - (pre_s + n_s / 2)
    g = np.exp(-(t**2) / (2 * sigma**2))
    d = -amp * g
    a = -amp * g * (t**2 / sigma**4 - 1 / sigma**2)
    return d, a, (int(pre_s * FS), n)


def test_quiet_integration_recovers_analytic_pulse():
    d, a, win = _pulse()
    disp, info = mx.quiet_integrate(a, FS, window=win, rolloff_hz=0.0)
    w0, w1 = win
    # the pulse is 8 sigma from the quiet ends (exp(-32) ~ 1e-14): only the trapezoid rule's
    # O(dt^2) error remains, far below 1e-4 of the peak
    assert np.max(np.abs(disp[w0:w1] - d[w0:w1])) < 1e-4 * 1.5e-3
    assert info["flat"] == (w0 + int(0.03 * FS), w1 - int(0.03 * FS))


def test_quiet_integration_undoes_the_sensor_rolloff():
    d, a, win = _pulse()
    w0, w1 = win
    sos = sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos")
    measured = sps.sosfilt(sos, a)  # the charge amplifier's 1 Hz roll-off, acting from rest
    undone, _ = mx.quiet_integrate(measured, FS, window=win, rolloff_hz=1.0, rolloff_order=2, offset="none")
    meaned, _ = mx.quiet_integrate(measured, FS, window=win, rolloff_hz=1.0, rolloff_order=2)
    kept, _ = mx.quiet_integrate(measured, FS, window=win, rolloff_hz=0.0)
    peak = 1.5e-3
    # exact inverse: the roll-off's start state is a polynomial removed by the fit (0.1 %)
    assert abs(-undone[w0:w1].min() - peak) < 1e-3 * peak
    # removing the section mean first (the default, for records with an offset) costs ~3 %
    assert 0.005 * peak < abs(-meaned[w0:w1].min() - peak) < 0.05 * peak
    # left in, the roll-off distorts the one-sided pulse by more than 2 % even after the fit
    assert abs(-kept[w0:w1].min() - peak) > 0.02 * peak


def test_fft_inverse_undoes_rolloff_on_band_limited_signal():
    # a Hann-windowed 3 Hz burst: inside the band the regularised inverse restores |H|^-1
    n = int(4 * FS)
    t = np.arange(n) / FS
    w = np.where((t > 1) & (t < 3), np.sin(np.pi * (t - 1) / 2) ** 2, 0.0)
    d = 1e-3 * w * np.sin(2 * np.pi * 3 * t)
    a = np.gradient(np.gradient(d, 1 / FS), 1 / FS)
    sos = sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos")
    disp, _ = mx.fft_inverse_integrate(sps.sosfilt(sos, a), FS, pad=64000, reg=1e-3, highpass_hz=0.3)
    sl = slice(int(1.5 * FS), int(2.5 * FS))
    # 3 Hz is 10x the 0.3 Hz high-pass (gain 1 - 1e-8) and |H(3 Hz)| = 0.994 >> reg: 1 %
    assert np.max(np.abs(disp[sl] - d[sl])) < 0.01 * 1e-3


def test_methods_are_registered_with_presets():
    from trackaccel.estimate.methods import METHODS
    from trackaccel.signal.integrate import PRESETS, resolve_params

    # the signal methods in the signal registry; the model fit in the estimation layer's
    for name in ("quiet", "fft-inverse", "model-fit"):
        assert name in METHODS
    m, p, params = resolve_params(preset="quiet")
    assert m == "quiet" and params["rolloff_hz"] == 1.0
    with pytest.raises(ParameterError):
        mx.quiet_integrate(np.zeros(100), FS, quiet_s=0.01)  # stretches do not fit
    assert "thesis" in PRESETS and PRESETS["thesis"]["highpass_hz"] == 15.0


@pytest.fixture(scope="module")
def cases():
    # three windows: site 1 GM at 100 km/h, site 2 AQMH 4228 at 80 km/h, site 4 AQMH 4247 at 120
    # four vehicles per record (the study uses ten) to keep the tests fast
    return [acc_mod.make_case(1, "gm", 100, 1, n_vehicles=4), acc_mod.make_case(2, "aqmh4228", 80, 2, n_vehicles=4),
            acc_mod.make_case(4, "aqmh4247", 120, 3, n_vehicles=4)]


def test_thesis_preset_keeps_about_a_fifth(cases):
    run = acc_mod.study_methods()["thesis (fft, 15 Hz)"]
    kept = np.array([run(c) / c.true_peak_mm for c in cases])
    # the 15 Hz high-pass removes the quasi-static deflection: the study finds 5-35 % kept
    # (docs/accuracy.md); each window must lose more than half and keep something
    assert np.all((kept > 0.03) & (kept < 0.5)), kept
    assert 0.1 < kept.mean() < 0.35


def test_default_method_within_bound_and_interval_covers():
    # truth from the bundled model, the fit with the model's own templates (the study's
    # default): two short trains (3 vehicles) at dip sites; the bound is the default's 97.5 %
    # |error| quantile at realistic noise (docs/accuracy.md), the interval its 95 % band
    assert acc_mod.DEFAULT_METHOD == "model-fit"
    run = acc_mod._model_fit(source="model")
    q_lo, q_hi = acc_mod.ERROR_QUANTILES["model-fit"]
    for site, veh, speed, seed in ((1, "aqmh4228", 130, 5), (4, "gm", 110, 6)):
        c = acc_mod.make_case(site, veh, speed, seed, source="model", n_vehicles=3)
        est = run(c)
        rel = (est - c.true_peak_mm) / c.true_peak_mm
        assert abs(rel) < acc_mod.DEFAULT_WINDOW_BOUND, (site, veh, speed, rel)
        lo, hi = acc_mod.peak_interval(est, q_lo, q_hi)
        assert lo <= c.true_peak_mm <= hi, (lo, c.true_peak_mm, hi)


def test_model_fit_inverse_crime_and_perturbed_model():
    c = acc_mod.make_case(1, "aqmh4228", 110, 4, noise="low", n_vehicles=4)
    times = tuple(t + 0.02 for t in c.all_bogie_times_s)
    spec = c.bogies[0]
    w0, w1 = c.window
    disp, info = mx.model_fit_displacement(
        c.acc, FS, window=(0, c.acc.size), bogies=(spec,) * len(times), speed_kmh=110, site=1,
        t_guess_s=times)
    est = -disp[w0:w1].min() * 1e3
    # same (beam) model as the truth, low noise, one kb for the 8 bogies: the peak within 3 %
    # and kb (35 MN/m) within 15 %
    assert est == pytest.approx(c.true_peak_mm, rel=0.03)
    assert info["kb_fit_n_per_m"] == pytest.approx(35e6, rel=0.15)
    # the true times are found from guesses 20 ms off, between the decimated fit's 1.03 ms grid
    # samples (measured: within 0.15 ms at this low noise; held to the grid up to 0.65 ms)
    assert np.allclose(info["t_fit_s"], c.all_bogie_times_s, atol=0.3e-3)
    # a model with half the ballast damping: the error grows but stays below 15 %
    d2, _ = mx.model_fit_displacement(c.acc, FS, window=(0, c.acc.size), bogies=(spec,) * len(times),
                                      speed_kmh=110, site=1, zeta_b=0.12, t_guess_s=times)
    assert abs(-d2[w0:w1].min() * 1e3 / c.true_peak_mm - 1) < 0.15


def test_peak_interval_and_summary():
    lo, hi = acc_mod.peak_interval(2.0, -0.1, 0.25)
    assert (lo, hi) == (pytest.approx(1.6), pytest.approx(2.0 / 0.9))
    with pytest.raises(ParameterError):
        acc_mod.peak_interval(1.0, 0.2, 0.1)
    rows = [{"method": "m", "rel_error": e} for e in (-0.1, 0.0, 0.1, 0.2)]
    s = acc_mod.summarise(rows)[0]
    assert s["bias"] == pytest.approx(0.05) and s["mare"] == pytest.approx(0.1)
    assert s["spread"] == pytest.approx(np.std([-0.1, 0, 0.1, 0.2], ddof=1))


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_accuracy_and_synth_commands(tmp_path):
    from click.testing import CliRunner

    from trackaccel.cli import main

    r = CliRunner().invoke(main, ["accuracy", "--speeds", "100", "--sites", "3", "--vehicles", "aqmh4228",
                                  "--out", str(tmp_path / "acc"), "--json"])
    assert r.exit_code == 0, r.output
    import json

    out = json.loads(r.output)
    names = [s["method"] for s in out["summary"]]
    assert "thesis (fft, 15 Hz)" in names and acc_mod.DEFAULT_METHOD in names
    assert (tmp_path / "acc" / "accuracy.parquet").is_file()
    bad = CliRunner().invoke(main, ["synth", "--run", "99", "--out", str(tmp_path / "s")])
    assert bad.exit_code == 2 and "run 99" in bad.output and "Traceback" not in bad.output
    ok = CliRunner().invoke(main, ["synth", "--tones", "--out", str(tmp_path / "s"), "--json"])
    assert ok.exit_code == 0, ok.output
    files = json.loads(ok.output)["files"]
    assert {f["run"] for f in files} == {67, 85, 112, 157}
    assert not any(p.name.endswith(".part") for p in (tmp_path / "s").iterdir())


# ----------------------------------------------------------------------------------------------
# issue 10: the matrix study, its mismatch cases
# ----------------------------------------------------------------------------------------------


def _half_width_s(t, d):
    m = d >= d.max() / 2
    return float(t[m][-1] - t[m][0])


@pytest.mark.slow
def test_mismatch_truths_differ_from_the_fits_model_as_expected():
    from trackaccel.model.params import SITE_KB, TrackParams
    from trackaccel.synth import cases

    t0, d0, a0, _ = cases.truth_response(1, "aqmh4228", 100, "in-model")
    peak = {}
    for name in ("void", "hanging", "soft-pad", "speed-off", "no-preset-vehicle"):
        t, d, a, info = cases.truth_response(1, "aqmh4228", 100, name)
        peak[name] = d.max() / d0.max()
    # a rail seat at a tenth of its ballast stiffness: the rail still spreads the wheel load over
    # about 5 sleepers, so the seat does not go 10 x deeper, but clearly deeper: x1.3 to x3
    assert 1.3 < peak["void"] < 3.0, peak
    # the whole sleeper (both seats) at 2 %: deeper still than the one-seat void
    assert peak["hanging"] > peak["void"], peak
    # pads at a quarter of their stiffness spread the load over more sleepers: the seat moves
    # less, by a few % (Winkler: the support length grows as k^(-1/4)), not more
    assert 0.75 < peak["soft-pad"] < 0.99, peak
    # a truth 4 % faster: each bogie's pulse is 4 % shorter (to the 1/32 ms sampling of a
    # 0.2 s pulse: 0.1 %), its peak (quasi-static) within 3 %
    ts, ds, *_ = cases.truth_response(1, "aqmh4228", 100, "speed-off")
    assert _half_width_s(t0, d0) / _half_width_s(ts, ds) == pytest.approx(1.04, abs=2e-3)
    assert abs(peak["speed-off"] - 1) < 0.03
    # the vehicle with no preset, against the nearest preset at the same axle load (what the fit
    # is told): another wheelbase and suspension change the peak by more than 3 % and the
    # 2-30 Hz acceleration (what the fit fits) by more than 5 %
    tb, db, ab, ib = cases.truth_response(1, "aqmh4228", 100, "no-preset-vehicle")
    near = cases._preset_vehicle(cases.BUILT_NEAREST_PRESET, ib["axle_load_t"])
    tn, dn, an, *_ = cases._simulate(near, TrackParams(kb=SITE_KB[1]), 100.0, 1)
    sos = sps.butter(4, [2, 30], btype="bandpass", fs=FS, output="sos")
    band = [np.sqrt(np.mean(sps.sosfiltfilt(sos, np.asarray(x)) ** 2)) for x in (ab, an)]
    assert abs(db.max() / dn.max() - 1) > 0.03
    assert abs(band[0] / band[1] - 1) > 0.05
    # the record of a mismatch case carries the user's context, not the truth's: the labelled
    # speed and the nearest preset
    c = cases.make_pass_case(1, "aqmh4228", 100, 1, case_set="speed-off", noise="none")
    assert c.context["speed_kmh"] == 100.0 and c.truth_info["speed_kmh"] == pytest.approx(104.0)
    c = cases.make_pass_case(1, "aqmh4228", 100, 1, case_set="no-preset-vehicle", noise="none")
    assert c.context["vehicles"][0]["preset"] == cases.BUILT_NEAREST_PRESET
    assert c.context["vehicles"][0]["axle_spacing_m"] == cases.BUILT_VEHICLE["axs"]


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_fine_mesh_case_runs_or_says_why_not():
    import dataclasses

    from trackaccel.model.params import TrackParams
    from trackaccel.synth import cases

    has = cases.FINE_MESH_PARAM in {f.name for f in dataclasses.fields(TrackParams)}
    if not has:
        with pytest.raises(cases.CaseUnavailable, match=cases.FINE_MESH_PARAM):
            cases.make_pass_case(1, "aqmh4228", 100, 1, case_set="fine-mesh")
        pytest.skip(f"TrackParams.{cases.FINE_MESH_PARAM} does not exist yet (helper 'modal'): the case is skipped")
    t0, d0, *_ = cases.truth_response(1, "aqmh4228", 100, "in-model")
    t1, d1, *_ = cases.truth_response(1, "aqmh4228", 100, "fine-mesh")
    # a finer rail mesh changes the rail's bending between sleepers, not the load path: the
    # seat's peak within 10 %, and it is a different model (not bit for bit the same)
    assert d1.max() == pytest.approx(d0.max(), rel=0.10)
    assert not np.array_equal(d0, d1[: d0.size]) or d0.size != d1.size


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_quick_matrix_has_every_level_and_method():
    from trackaccel.synth.chain import LEVELS

    # process-record (the defaults, model templates) is scored in tests/estimate/test_intervals.py
    named = {k: m for k, m in acc_mod.matrix_methods("beam").items() if k != "process-record"}
    res = acc_mod.run_matrix(LEVELS, ("in-model", "in-model-no-context"), acc_mod.QUICK_COMBOS, (1,),
                             methods=named, source="beam")
    methods = [m for m, sm in named.items() if not sm.unavailable]
    got = {(s["noise"], s["case_set"], s["method"]): s for s in res.summary}
    for lv in LEVELS:
        for m in methods:
            assert (lv, "in-model", m) in got, (lv, m)
            # the model fit needs the context; every other method runs without it
            assert ((lv, "in-model-no-context", m) in got) == (m != "model-fit"), (lv, m)
    for s in res.summary:
        assert s["n"] == 1 and s["n_failed"] == 0
        assert np.isnan(s["coverage"]) or 0 <= s["coverage"] <= 1
        # a context-free method sees the same record with and without context
        if s["case_set"] == "in-model-no-context":
            assert s["mare"] == got[(s["noise"], "in-model", s["method"])]["mare"]
    # physics: the inverse crime (beam templates on the beam truth) through the 24-bit chain.
    # It measures -3.9 % on this one record (under 1 % before the estimation layer's rewrite).
    # The cause, measured: the fit places each bogie's template on its decimated grid (33
    # samples, 1.03 ms at 32 kHz for the 30 Hz band top) and does not refine below it, so its
    # error depends on where the true passing time falls on that grid. Without any noise or
    # chain (the truth's own acceleration) the error is +1.9 / -3.1 / -1.2 / +0.1 % with the record
    # shifted by 0 / 8 / 16 / 24 samples (fitted kb 32.8 / 38.3 / 36.1 / 34.7 MN/m against 35);
    # the chain's 5 kHz tape low-pass (a 0.08 ms delay) moves the phase to -4.1 % (-7.3 % at
    # `none`, whose 12-bit converter is not dithered). So 5 % bounds the grid-phase error of
    # this record, not noise; a sub-sample refinement of the passing times in
    # estimate/model_fit.py would remove it. The thesis route loses most of the peak at every
    # level (its 15 Hz high-pass removes the quasi-static deflection)
    assert got[("digital-24bit", "in-model", "model-fit")]["mare"] < 0.05
    for lv in LEVELS:
        assert got[(lv, "in-model", "thesis")]["bias"] < -0.5
    md = acc_mod.matrix_markdown(res)
    for lv in LEVELS:
        assert f"## Noise level `{lv}`" in md
    assert md.count("| in-model | ") == len(LEVELS) * len(methods)
    # the study scores the one process_record path (no guard: it exists)
    pr = acc_mod.matrix_methods()["process-record"]
    assert pr.unavailable is None and pr.uses_context and not pr.needs_context


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_accuracy_matrix_command(tmp_path):
    import json

    from click.testing import CliRunner

    from trackaccel.cli import main

    md = tmp_path / "tables.md"
    r = CliRunner().invoke(main, ["accuracy", "--quick", "--cases", "in-model", "--noise", "digital-24bit",
                                  "--noise", "realistic", "--source", "beam", "--out", str(tmp_path / "m"),
                                  "--markdown", str(md), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["study"] == "matrix" and out["noise"] == ["digital-24bit", "fm-tape"]  # the alias folded
    assert {s["noise"] for s in out["summary"]} == {"digital-24bit", "fm-tape"}
    assert (tmp_path / "m" / "matrix.parquet").is_file() and md.is_file()
    assert "trackaccel accuracy --noise digital-24bit --noise realistic --cases in-model --quick" in md.read_text()
    bad = CliRunner().invoke(main, ["accuracy", "--cases", "nonsense"])
    assert bad.exit_code == 2 and "nonsense" in bad.output and "Traceback" not in bad.output


def test_taper_brings_a_moving_run_to_rest_consistently():
    from scipy.integrate import cumulative_trapezoid

    from trackaccel.synth.cases import taper_to_rest

    # a run cut while the sleeper still moves: d = A sin(w t) + B t (velocity B at both cuts)
    t = np.arange(int(0.4 * FS)) / FS
    w, A, B = 2 * np.pi * 7.0, 1e-3, 2e-3
    d, v, a = A * np.sin(w * t) + B * t, A * w * np.cos(w * t) + B, -A * w**2 * np.sin(w * t)
    D, Acc = taper_to_rest(t, d, v, a, taper_s=0.03)
    # the pair is consistent: the acceleration, integrated twice from rest at the first sample,
    # is the tapered displacement (trapezoid error of a 7 Hz sine at 32 kHz: ~1e-7 relative;
    # 1e-4 of the amplitude bounds it with room); the untapered pair misses by the velocity the
    # cut leaves (B x 0.4 s = 0.8 mm, 80 % of A)
    x = cumulative_trapezoid(cumulative_trapezoid(Acc, dx=1 / FS, initial=0.0), dx=1 / FS, initial=0.0)
    assert np.max(np.abs(x - D)) < 1e-4 * A
    x0 = cumulative_trapezoid(cumulative_trapezoid(a, dx=1 / FS, initial=0.0), dx=1 / FS, initial=0.0)
    assert np.max(np.abs(x0 + v[0] * t - d)) < 1e-4 * A  # (the raw pair needs the start velocity)
    assert abs(x0[-1] - (d[-1] - d[0])) > 0.5 * A
    # at rest at both ends, untouched in the middle
    assert D[0] == 0.0 and abs(D[-1]) < 1e-6 * A
    k = int(0.03 * FS)
    np.testing.assert_array_equal(D[k:-k], d[k:-k])
    np.testing.assert_array_equal(Acc[k:-k], a[k:-k])


@pytest.mark.slow
def test_pass_case_acceleration_integrates_to_its_truth():
    from scipy.integrate import cumulative_trapezoid

    from trackaccel.synth import cases

    # the model's run ends with the sleeper still moving (~2 mm/s); the record's acceleration
    # must still be the second derivative of the truth it is scored against, or a double
    # integration "errs" by the lost velocity step (0.25 mm, 19 % of this peak, before the
    # taper). Residual with the taper: the spline/interpolation mismatch between the model's
    # displacement and velocity series (0.0004 mm measured); 0.5 % of the peak bounds it.
    t, d, a, _ = cases.truth_response(1, "aqmh4228", 100.0, "in-model")
    x = cumulative_trapezoid(cumulative_trapezoid(a, dx=1 / FS, initial=0.0), dx=1 / FS, initial=0.0)
    assert np.max(np.abs(x - d)) < 5e-3 * d.max()

"""process_record: the one record path (context, model fit, intervals, the batch and pipeline).

The records are single passes made with :mod:`trackaccel.synth.single_pass` (1.25 s at 32 kHz,
one bogie of an AQMH 4228 wagon over site 1's weld at 100 km/h, the model's truth, the quiet tape
chain), not in the catalog. Bounds on the peak: the study's whole-run model fit has a 95 % error
range of -9 % to +21 % at realistic tape noise; a single bogie carries less information than a
whole train, so the single-record bound used here is 15 % (measured on these seeds: 1-8 %).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from trackaccel.catalog import Window, parse_vehicles
from trackaccel.errors import ParameterError
from trackaccel.estimate import context_free as cf
from trackaccel.estimate.catalog_context import run_record_context
from trackaccel.estimate.context import RecordContext, user_context
from trackaccel.estimate.interval import ModelError, model_fit_interval
from trackaccel.estimate.process import process_record
from trackaccel.io import write_parquet
from trackaccel.synth.single_pass import single_pass

SPEED = 100.0
CENTRE = 0.55
#: Largest relative peak error accepted of one single-bogie record (module docstring).
PEAK_BOUND = 0.15


@pytest.fixture(scope="module")
def sp():
    return single_pass("aqmh4228", speed_kmh=SPEED, site=1, kb=35e6, centres_s=(CENTRE,), seed=21)


@pytest.fixture(scope="module")
def fitted(sp):
    ctx = user_context(vehicles=["aqmh4228"], speed_kmh=SPEED, site=1)
    return process_record(sp.record, context=ctx, factor=sp.factor)


def rel_err(res, sp) -> float:
    return res.peak_down_mm / sp.true_peak_mm - 1


def test_single_bogie_record_is_fitted_with_one_bogie(fitted, sp):
    r = fitted
    assert (r.method, r.preset) == ("model-fit", "model-fit")
    f = r.fit
    # one bogie named, one bogie fitted: one load scale, one passing time, nothing added
    assert f["n_bogies"] == 1 and len(f["load_scales"]) == 1 and len(f["t_fit_s"]) == 1
    assert r.context.to_dict()["n_bogies"] == 1 and f["located"] == "record"
    # found where it passed: within 5 ms (14 cm at 100 km/h, well under the 1.75 m axle spacing)
    assert abs(f["t_fit_s"][0] - CENTRE) < 0.005
    assert abs(rel_err(r, sp)) < PEAK_BOUND, rel_err(r, sp)
    lo, hi = r.peak_interval_mm
    assert lo < sp.true_peak_mm < hi
    d = r.to_dict()
    assert d["speed_kmh"] == pytest.approx(f["speed_kmh"]) and d["fit"]["kb_n_per_m"] == f["kb_fit_n_per_m"]
    # the model fit's only caveat is a wide interval (issue 10 item 3: say when it says little)
    assert d["context"]["from"] == "user" and (d["caveat"] is None or d["caveat"].startswith("the 95 % interval spans a factor of"))


def test_speed_four_percent_off_is_fitted(sp, fitted):
    """A logged speed 4 % low: the fit searches +/-8 % and reports the speed it used; the peak
    stays within the stated accuracy (PEAK_BOUND and inside its own 95 % interval)."""
    ctx = user_context(vehicles=["aqmh4228"], speed_kmh=0.96 * SPEED, site=1)
    r = process_record(sp.record, context=ctx, factor=sp.factor)
    v = r.speed_kmh
    # fitted within 2 % of the truth: half the logged error or better (the axle spacing fixes the
    # time scale: a 2 % speed error moves the two axle responses 1.2 ms, 1/14 of a 30 Hz cycle)
    assert abs(v / SPEED - 1) < 0.02, v
    assert r.to_dict()["context"]["speed_kmh"] == pytest.approx(96.0)
    assert abs(rel_err(r, sp)) < PEAK_BOUND, rel_err(r, sp)
    lo, hi = r.peak_interval_mm
    assert lo < sp.true_peak_mm < hi
    # the same record with the speed held at the wrong value: the bracket is what helps
    fixed = process_record(sp.record, context=ctx.replace(speed_tolerance=0.0), factor=sp.factor)
    assert fixed.speed_kmh == pytest.approx(96.0)
    assert abs(rel_err(r, sp)) < abs(rel_err(fixed, sp)) + 0.01


@pytest.mark.slow  # seven fits: 20-40 s on a busy 2-core machine
def test_each_context_value_reaches_the_fit(sp, fitted, tmp_path):
    """--kb, --site, --axle-load, --axle-spacing, --defect, --params and --sensor-highpass change
    the context the fit reports and what it fitted. With a known stiffness k0 (given, or the
    site's) the fit searches 0.6-1.65 k0 first (docs/accuracy.md), so the fitted stiffness follows it."""
    ref = fitted

    def run(**kw):
        return process_record(sp.record, context=user_context(**{"vehicles": ["aqmh4228"], "speed_kmh": SPEED,
                                                                   "site": 1, **kw}), factor=sp.factor)

    # a known stiffness is the prior's centre: a soft one pulls the fitted stiffness down
    soft = run(kb_n_per_m=12e6)
    assert soft.context.to_dict()["kb_prior_n_per_m"] == 12e6 and ref.context.to_dict()["kb_prior_n_per_m"] == 35e6
    assert soft.fit["kb_fit_n_per_m"] < ref.fit["kb_fit_n_per_m"]
    # a site: its defect and its fitted stiffness (site 2: 17 MN/m)
    s2 = run(site=2)
    assert s2.context.to_dict()["site"] == 2 and s2.fit["kb_prior_n_per_m"] == 17e6
    assert s2.fit["kb_fit_n_per_m"] != ref.fit["kb_fit_n_per_m"]
    assert s2.result.params["site"] == 2 and s2.fit["scales"] != ref.fit["scales"]
    # axle load: a heavier vehicle named, the same record: the load scale drops in proportion
    own = ref.context.to_dict()["bogies"][0]["axle_load_t"]
    heavy = run(axle_load_t=[1.3 * own])
    assert heavy.context.to_dict()["bogies"][0]["axle_load_t"] == pytest.approx(1.3 * own)
    assert heavy.fit["load_scales"][0] < 0.9 * ref.fit["load_scales"][0]
    # axle spacing
    wide = run(axle_spacing_m=[2.6])
    assert wide.context.to_dict()["bogies"][0]["axle_spacing_m"] == 2.6
    assert wide.fit["band_rms_residual"] > ref.fit["band_rms_residual"]  # not this record's bogie
    # defect
    flat = run(defect="none")
    assert flat.context.to_dict()["defect"] == "none" and flat.fit["scales"] != ref.fit["scales"]
    # a parameter file (as 'trackaccel fit --out' writes): its track, its stiffness as the prior
    p = tmp_path / "fitted.toml"
    p.write_text("[track]\nkb = 25000000.0\n", encoding="utf-8")
    pf = run(params_file=str(p))
    assert pf.context.to_dict()["params_file"] == str(p) and pf.fit["kb_prior_n_per_m"] == 25e6
    # the sensor's roll-off: into the fit's templates
    hp = run(sensor_highpass="0.5:1")
    assert (hp.result.params["rolloff_hz"], hp.result.params["rolloff_order"]) == (0.5, 1)
    assert hp.context.to_dict()["sensor_highpass_hz"] == 0.5 and hp.fit["scales"] != ref.fit["scales"]


def test_unknown_vehicle_lists_the_presets():
    with pytest.raises(ParameterError) as e:
        user_context(vehicles=["tgv"], speed_kmh=100)
    msg = str(e.value)
    assert "\n" not in msg and "'tgv'" in msg
    for name in ("gm", "aqmh4228", "aqmh4247-empty", "primary", "three-piece"):
        assert name in msg


def test_vehicles_map_to_bogies():
    """One vehicle named is one bogie; NAME*N is N; loads once for all or once per name."""
    assert len(user_context(vehicles=["gm"], speed_kmh=90).bogies) == 1
    c = user_context(vehicles=["aqmh4228*2"], axle_load_t=[15.0], speed_kmh=90)
    assert [b.preset for b in c.bogies] == ["aqmh4228", "aqmh4228"] and all(b.axle_load_t == 15.0 for b in c.bogies)
    c = user_context(vehicles=["primary", "three-piece"], axle_load_t=[18.0, 20.0], axle_spacing_m=[2.0], speed_kmh=90)
    assert [b.preset for b in c.bogies] == ["aqmh4228", "aqmh4247-empty"]
    assert [b.axle_load_t for b in c.bogies] == [18.0, 20.0] and {b.axle_spacing_m for b in c.bogies} == {2.0}
    with pytest.raises(ParameterError, match="axle_load"):
        user_context(axle_load_t=[18.0], speed_kmh=90)
    with pytest.raises(ParameterError, match="vehicle and speed|speed"):
        process_record(single_pass(duration_s=0.4, centres_s=(0.2,)).record, context=user_context(vehicles=["gm"]), factor=1.0)


def test_context_free_route_gets_the_sensor_highpass(sp, monkeypatch):
    """Without context process_record calls estimate_context_free with the sensor's roll-off and
    reports its noise, noise floor, interval and caveat."""
    seen = {}
    real = cf.estimate_context_free

    def spy(acc, fs, **kw):
        seen.update(kw)
        est = real(acc, fs, **kw)
        return dataclasses.replace(est, noise={"rms_v": 1e-3}, noise_floor_mm=0.01, peak_interval_mm=(0.5, 2.0),
                                   caveat="spy caveat", reason="spy")

    monkeypatch.setattr(cf, "estimate_context_free", spy)
    r = process_record(sp.record, context=user_context(sensor_highpass="0.5:1"), factor=sp.factor)
    assert seen["sensor_highpass"] == (0.5, 1) and seen["factor"] == sp.factor
    d = r.to_dict()
    assert d["noise"] == {"rms_v": 1e-3} and d["noise_floor_mm"] == 0.01 and d["caveat"] == "spy caveat"
    assert d["peak_interval_mm"] == pytest.approx([0.5, 2.0])
    r = process_record(sp.record, factor=sp.factor)
    assert seen["sensor_highpass"] == (1.0, 2)  # the default roll-off


def test_model_fit_interval_combines_fit_and_model_error():
    """Half-widths add in quadrature about the model error's bias (analytic)."""
    me = ModelError(q_lo=-0.1, q_hi=0.2, bias=0.05, source="test")
    iv = model_fit_interval(0.0, me)
    assert (iv.q_lo, iv.q_hi) == pytest.approx((-0.1, 0.2))
    iv = model_fit_interval(0.05, me)
    z = 1.959964 * 0.05
    assert iv.q_lo == pytest.approx(0.05 - math.hypot(0.15, z)) and iv.q_hi == pytest.approx(0.05 + math.hypot(0.15, z))
    lo, hi = iv.apply(1.0)
    assert lo == pytest.approx(1 / (1 + iv.q_hi)) and hi == pytest.approx(1 / (1 + iv.q_lo))
    assert model_fit_interval(0.05, None).q_hi == pytest.approx(z)


def test_pipeline_stage_and_batch_give_process_record_numbers(sp, fitted, tmp_path):
    from trackaccel.batch import RunTask, process_run, read_results
    from trackaccel.pipeline.library.signal_chain import process_one

    rec_path = tmp_path / "rec.parquet"
    write_parquet(sp.record, rec_path)
    # the pipeline's process stage (no context: the context-free route), as process_record
    job = {"parquet": str(rec_path), "source": str(rec_path), "factor": sp.factor, "method": None, "preset": None,
           "overrides": {}, "polarity": 1, "out": None, "plot": None, "stages_plot": None, "sensor_highpass": None}
    row = process_one(job)["row"]
    direct = process_record(sp.record, factor=sp.factor)
    assert row["peak_down_mm"] == direct.peak_down_mm and row["method"] == direct.method
    assert (row["peak_low_mm"], row["peak_high_mm"]) == (direct.peak_interval_mm or (None, None))
    # the batch's whole-run model fit of a one-bogie "run", as process_record with that context
    bogies = ({"preset": "aqmh4228", "axle_load_t": None, "t_centre_s": CENTRE, "owner": "4228", "which": "lead"},)
    n = sp.record.n  # the whole record as one lead window (the catalog's typed row)
    win = Window(run=900, run_label="900S", test=1, site=1, speed_kmh_listed=int(SPEED), letter="B", vehicles="4228",
                 kind="lead", start_ksample=0, end_ksample=n // 1000, vehicles_raw=None, letter_raw=None,
                 source_line=None, flag=None, start_sample=0, end_sample=n, start_s=0.0, end_s=n / sp.record.fs,
                 fs_hz=int(sp.record.fs), parts=parse_vehicles("4228"))
    owners = {"4228": {"vehicle_id": "4228", "vehicle_class": "AQMH 4228", "kind": "wagon", "preset": "aqmh4228",
                       "axle_load_t": None}}
    from trackaccel.estimate.methods import resolve_params

    m, p, params = resolve_params(None, "model-fit")
    for k in ("bogies", "speed_kmh", "site", "t_guess_s"):
        params.pop(k, None)
    part = tmp_path / "out" / "site=1" / "run=900" / "part.parquet"
    task = RunTask(run=900, test=1, site=1, speed_kmh=SPEED, date="2026-01-01", path=str(rec_path), sha256="x",
                   windows=(win,), owners=owners,
                   calibration={"factor": sp.factor, "source": "test", "sha256": "y", "quality": "good", "key": "k"},
                   method=m, preset=p, params=params, quantiles=None, polarity=1, truth_path=None, truth_sha256=None,
                   partition=str(part), key="k", bogies=bogies)
    process_run(task)
    df = read_results([part])
    ctx = run_record_context(bogies, sp.record.n, sp.record.fs, SPEED, 1, "catalog run 900")
    direct = process_record(sp.record, context=ctx, preset="model-fit", factor=sp.factor)
    assert df["peak_down_mm"][0] == pytest.approx(direct.peak_down_mm, rel=1e-12)
    lo, hi = direct.interval_for(df["peak_displacement_mm"][0])
    assert (df["peak_low_mm"][0], df["peak_high_mm"][0]) == pytest.approx((lo, hi), rel=1e-12)
    # the catalog's placed bogie and the user's vehicle find the same bogie
    assert abs(direct.peak_down_mm - fitted.peak_down_mm) / fitted.peak_down_mm < 0.05


def test_record_context_validates():
    with pytest.raises(ParameterError, match="site"):
        RecordContext(site=7)
    with pytest.raises(ParameterError, match="t_guess_s"):
        RecordContext(bogies=(), t_guess_s=(0.1,))
    assert not RecordContext(speed_kmh=90).fittable and RecordContext(speed_kmh=90).missing() == ["vehicle"]
    assert np.isclose(RecordContext(site=2).kb_prior()[0], 17e6)


def test_a_record_scaled_first_gives_the_same_answer(sp):
    """`trackaccel process FILE --factor F` scales the record before process_record, so that the
    volts of a long record can go before the work (issue 11: one record-length copy fewer). The
    scaled record with the same F gives the same numbers, JSON keys and history; another factor
    is still refused."""
    from trackaccel.signal.integrate import to_acceleration

    volts = process_record(sp.record, factor=sp.factor).to_dict()
    acc = to_acceleration(sp.record, sp.factor)
    scaled = process_record(acc, factor=sp.factor).to_dict()
    assert scaled.keys() == volts.keys()
    for k in ("peak_down_mm", "peak_interval_mm", "noise", "noise_floor_mm", "calibration_factor", "method",
              "history"):
        assert scaled[k] == volts[k], k
    assert scaled["calibration_factor"] == sp.factor
    with pytest.raises(ParameterError, match="already in m/s\\^2"):
        process_record(acc, factor=1.01 * sp.factor)


def test_process_command_scales_first_and_reports_the_library_numbers(sp, tmp_path):
    import json

    from click.testing import CliRunner

    from trackaccel.cli import main

    path = tmp_path / "rec.parquet"
    write_parquet(sp.record, path)
    out = CliRunner().invoke(main, ["process", str(path), "--factor", repr(sp.factor), "--json"])
    assert out.exit_code == 0, out.output
    got = json.loads(out.stdout)
    want = process_record(sp.record, factor=sp.factor).to_dict()
    for k in ("peak_down_mm", "peak_interval_mm", "noise_floor_mm", "calibration_factor", "method"):
        assert got[k] == pytest.approx(want[k]), k

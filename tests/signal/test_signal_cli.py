"""The calibrate / process / ingest commands: JSON contract, options, one-line errors, plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from trackaccel import io as tio
from trackaccel.cli import main
from trackaccel.record import ChannelMeta, Record
from trackaccel.signal.calibrate import factor_from_peaks

FS = 32000.0


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    rng = np.random.default_rng(3)
    t = np.arange(8000) / FS
    tone = -0.0207 + 0.7335 * np.sin(2 * np.pi * 1000 * t + 0.2) + rng.normal(0, 0.003, t.size)
    tio.write_ctran(Record(tone, FS, meta=ChannelMeta(run=85, site=2)), d / "tone.txt")
    tio.write_ctran(Record(np.clip(tone, -0.5, 0.5), FS), d / "clipped.txt")
    tio.write_ctran(Record(rng.normal(0, 0.05, 8000), FS), d / "notone.txt")
    n = 18000
    t = np.arange(n) / FS
    u = np.clip((t - 0.1) / 0.35, 0, 1)
    env = 0.5 * (1 - np.cos(2 * np.pi * u))
    disp = 2e-4 * env * np.sin(2 * np.pi * 60 * t)  # 0.2 mm, 60 Hz burst
    acc = np.gradient(np.gradient(disp, t), t)
    meta = ChannelMeta(run=97, site=2, date="1990-11-13", extra={"vehicle": "4228", "speed_kmh": 110, "letter": "Z"})
    tio.write_ctran(Record(acc / 1925.0, FS, meta=meta), d / "run.txt", value_digits=12)
    return d


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_calibrate_json_contract_and_out_file(files):
    out = files / "cal.json"
    png = files / "cal.png"
    r = run("calibrate", files / "tone.txt", "--accelerometer-factor", "0.9987", "--json", "--out", out, "--plot", png)
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("positive_peak_v", "negative_peak_v", "difference_v", "calibration_factor", "tone_frequency_hz", "quality"):
        assert key in d
    truth = factor_from_peaks(-0.0207 + 0.7335, -0.0207 - 0.7335, accelerometer_factor=0.9987)
    assert d["calibration_factor"] == pytest.approx(truth, rel=2e-3)
    assert d["quality"] == "good" and d["parameters"]["gain"] == 1000.0
    assert json.loads(out.read_text())["calibration_factor"] == d["calibration_factor"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run("calibrate", files / "tone.txt", "--gain", "500", "--json")
    assert json.loads(r.stdout)["calibration_factor"] == pytest.approx(truth / 0.9987 / 2, rel=2e-3)


@pytest.mark.parametrize("name, reason", [("clipped.txt", "clipped"), ("notone.txt", "missing")])
def test_calibrate_rejects_clipped_and_missing_tones(files, name, reason):
    out = files / f"{name}.json"
    r = run("calibrate", files / name, "--out", out)
    assert r.exit_code == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and reason in err[0] and name in err[0]
    assert not out.exists()  # nothing written


def test_process_json_contract(files):
    r = run("process", files / "run.txt", "--preset", "thesis", "--factor", "1925", "--highpass", "0", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("peak_down_mm", "peak_up_mm", "peak_displacement_mm", "fs_hz", "n_samples", "parameters"):
        assert key in d
    assert d["fs_hz"] == FS and d["n_samples"] == 18000
    assert d["peak_displacement_mm"] == pytest.approx(0.2, rel=0.01)  # the 0.2 mm burst
    assert d["peak_displacement_mm"] == max(d["peak_down_mm"], d["peak_up_mm"])
    assert d["parameters"]["highpass_hz"] == 0 and d["parameters"]["taper"] == 2000
    inp = d["provenance"]["inputs"][0]
    assert inp["path"].endswith("run.txt") and len(inp["sha256"]) == 64


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_process_options_and_outputs(files):
    cal = files / "cal2.json"
    assert run("calibrate", files / "tone.txt", "--out", cal).exit_code == 0
    png, stages, out = files / "d.png", files / "s.png", files / "d.parquet"
    r = run("process", files / "run.txt", "--calibration", cal, "--window", "0.05s:0.55s", "--taper", "1000",
            "--pad", "100", "--highpass", "5", "--method", "time", "--plot", png, "--stages-plot", stages, "--out", out, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["window_samples"] == [1600, 17600] and d["method"] == "time"
    assert d["parameters"] == {**d["parameters"], "taper": 1000, "pad": 100, "highpass_hz": 5.0}
    assert png.stat().st_size > 0 and stages.stat().st_size > 0
    back = tio.read(out)
    assert back.units == "m" and [s.name for s in back.history][-2:] == ["scale", "displacement_time"]
    r2 = run("process", files / "run.txt", "--preset", "time-domain", "--factor", "1925", "--json")
    assert json.loads(r2.stdout)["method"] == "time"


@pytest.mark.parametrize(
    "args, text",
    [
        (["--factor", "1925", "--window", "10000:90000"], "outside the record"),
        (["--factor", "1925", "--preset", "thesis", "--window", "100:900"], "shorter than the taper"),
        (["--factor", "1925", "--window", "abc"], "FROM:TO"),
        (["--factor", "1925", "--method", "magic"], "methods: fft, time"),
        ([], "give a calibration factor"),
        (["--factor", "1", "--calibration", "x.json"], "not both"),
        (["--calibration", "nothere.json"], "calibration file not found"),
    ],
)
def test_process_errors_are_one_line_and_write_nothing(files, args, text):
    png = files / "never.png"
    r = run("process", files / "run.txt", *args, "--plot", png)
    assert r.exit_code == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and text in err[0], r.stderr
    assert "Traceback" not in r.output
    assert not png.exists()


def test_record_shorter_than_taper(files):
    short = files / "short.txt"
    tio.write_ctran(Record(np.zeros(1500), FS), short)
    r = run("process", short, "--factor", "1925", "--preset", "thesis")
    assert r.exit_code == 2 and "shorter than the taper" in r.stderr


def test_help_teaches():
    for cmd in ("ingest", "calibrate", "process"):
        r = run(cmd, "--help")
        assert r.exit_code == 0 and "Examples:" in r.output
    assert "SAMPLES" in run("process", "--help").output


# ---------------------------------------------------------------------------------------------
# context on the command (issue 10): a single-pass record that is not in the catalog
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    from trackaccel.synth.single_pass import single_pass

    sp = single_pass("aqmh4228", speed_kmh=100.0, site=1, kb=35e6, centres_s=(0.55,), seed=22)
    path = tmp_path_factory.mktemp("single") / "mine.parquet"
    tio.write_parquet(sp.record, path)
    return sp, path


def test_process_with_user_context(single):
    """Every context flag on the command reaches the fit: the JSON's context says what was used,
    speed_kmh which speed, fit the stiffness and load scales; the default is the model fit."""
    sp, path = single
    r = run("process", path, "--factor", sp.factor, "--vehicle", "primary", "--axle-load", "17.5",
            "--axle-spacing", "1.753", "--speed", "96", "--defect", "site1", "--kb", "3.5e7",
            "--sensor-highpass", "1:2", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    # stderr holds at most the wide-interval caveat of the model fit (issue 10 item 3)
    assert (d["method"], d["preset"]) == ("model-fit", "model-fit")
    assert r.stderr == "" or ("the 95 % interval spans a factor of" in r.stderr
                              and len(r.stderr.strip().splitlines()) == 1)
    c = d["context"]
    assert c["n_bogies"] == 1 and c["bogies"][0]["axle_load_t"] == pytest.approx(17.5)
    assert c["bogies"][0]["axle_spacing_m"] == 1.753 and c["speed_kmh"] == 96.0 and c["defect"] == "site1"
    assert c["kb_n_per_m"] == 3.5e7 and (c["sensor_highpass_hz"], c["sensor_highpass_order"]) == (1.0, 2)
    f = d["fit"]
    assert len(f["load_scales"]) == 1 and f["kb_prior_n_per_m"] == 3.5e7 and f["kb_n_per_m"] > 0
    # the fitted speed, not the logged one (the truth is 100 km/h; the bracket is +/-8 %)
    assert d["speed_kmh"] == f["speed_kmh"] and abs(d["speed_kmh"] - 100.0) < 2.0
    # within 15 % of the truth (tests/estimate/test_process_record.py: single-bogie bound)
    assert abs(d["peak_down_mm"] / sp.true_peak_mm - 1) < 0.15
    lo, hi = d["peak_interval_mm"]
    assert lo < sp.true_peak_mm < hi


@pytest.mark.parametrize("args, text", [
    (["--vehicle", "tgv", "--speed", "100"], "presets: gm, aqmh4228"),
    (["--vehicle", "gm"], "speed"),
    (["--speed", "100"], "vehicle"),
    (["--axle-load", "18"], "--axle-load"),
    (["--sensor-highpass", "fast"], "--sensor-highpass"),
    (["--defect", "nosuch"], "named defect"),
])
def test_process_context_errors_are_one_line(single, args, text):
    sp, path = single
    r = run("process", path, "--factor", sp.factor, *args)
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and text in err[0], r.stderr
    assert "Traceback" not in r.output


def test_process_catalog_missing_or_corrupt_is_an_error(single, tmp_path):
    """--catalog DIR that is missing or corrupt: one line, non-zero exit (not a silent fallback)."""
    sp, path = single
    r = run("process", path, "--factor", sp.factor, "--catalog", tmp_path / "nothere")
    assert r.exit_code == 2 and "catalog folder not found" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "runs.csv").write_text("not,a,catalog\n1,2,3\n", encoding="utf-8")
    r = run("process", path, "--factor", sp.factor, "--catalog", bad, "--preset", "thesis")
    assert r.exit_code == 2 and str(bad) in r.stderr and len(r.stderr.strip().splitlines()) == 1

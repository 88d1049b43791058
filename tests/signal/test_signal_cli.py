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

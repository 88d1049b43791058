"""``trackaccel modes``: JSON contract, plots, errors (issue 3, item 10)."""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from trackaccel.cli import main


def run(*args: str):
    return CliRunner().invoke(main, ["modes", *args])


def test_json_keys_and_defaults() -> None:
    r = run("--json", "--n-modes", "11")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    f = d["frequencies_hz"]
    assert len(f) == 11 == len(d["labels"]) and f == sorted(f)
    assert d["vehicle"] == "aqmh4228" and d["n_bays"] == 24 and d["n_sleepers"] == 23
    assert d["labels"][0] in ("body bounce", "body roll")
    assert {"parameters", "provenance", "k_contact_n_per_m", "energy_groups"} <= set(d)
    assert d["parameters"]["vehicle"]["mv"] == 34700.0


def test_sleeper_component_json() -> None:
    d = json.loads(run("--component", "sleeper", "--json").stdout)
    f = d["frequencies_hz"]
    assert f[:2] == [0.0, 0.0]
    # 32 EI / (ms sl^3), thesis sleeper (see test_modal_sleeper)
    assert f[2] == pytest.approx(math.sqrt(32 * 4.0e6 / (292.6 * 0.95**3)) / (2 * math.pi), rel=1e-12)
    assert d["labels"][2] == "sleeper bending, symmetric"


def test_options_change_the_model() -> None:
    base = json.loads(run("--json", "--n-modes", "12").stdout)["frequencies_hz"]
    soft = json.loads(run("--json", "--n-modes", "12", "--kb", "17e6").stdout)
    assert soft["parameters"]["track"]["kb"] == 17e6
    assert soft["frequencies_hz"][9] < base[9]  # track-on-ballast mode falls with kb
    heavy = json.loads(run("--json", "--n-modes", "3", "--vehicle", "aqmh4247-21t", "--sleepers", "27").stdout)
    assert heavy["vehicle"] == "aqmh4247-21t" and heavy["n_bays"] == 28


def test_plots_written(tmp_path) -> None:
    png = tmp_path / "m6.png"
    r = run("--plot", str(png), "--mode", "6", "--n-modes", "12", "--json")
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(r.stdout)["mode_plotted"] == 6
    sl = tmp_path / "sl.png"
    d = json.loads(run("--component", "sleeper", "--plot", str(sl), "--json").stdout)
    assert d["mode_plotted"] == 3 and sl.stat().st_size > 5000  # first bending mode by default
    sw = tmp_path / "sweep.png"
    r = run("--sweep", "22:24", "--n-modes", "6", "--plot", str(sw), "--json")
    d = json.loads(r.stdout)
    assert d["sweep"]["n_sleepers"] == [22, 23, 24] and len(d["sweep"]["frequencies_hz"][0]) == 6
    assert sw.exists()


def test_text_output() -> None:
    r = run("--n-modes", "5")
    assert r.exit_code == 0
    assert "24 bays" in r.stdout and "bogie pitch" in r.stdout


@pytest.mark.parametrize(
    "args, needle",
    [
        (("--sleepers", "2"), "n_sleepers"),
        (("--vehicle", "tgv"), "unknown preset"),
        (("--n-modes", "0"), "--n-modes"),
        (("--kb", "-5"), "kb"),
        (("--plot", "x.png", "--mode", "999", "--n-modes", "5"), "--mode"),
        (("--sweep", "a:b"), "--sweep"),
        (("--params", "no/such/file.toml"), "no/such/file.toml"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    r = run(*args)
    assert r.exit_code == 2
    err = r.stderr.strip()
    assert "Traceback" not in r.output and needle in err
    assert len(err.splitlines()) == 1 or err.startswith("Usage")
    assert not (tmp_path / "x.png").exists()  # nothing half-written


def test_bad_params_file(tmp_path) -> None:
    bad = tmp_path / "p.toml"
    bad.write_text("[track]\nkb = 'soft'\n")
    r = run("--params", str(bad))
    assert r.exit_code == 2 and str(bad) in r.stderr and "Traceback" not in r.output
    good = tmp_path / "g.toml"
    good.write_text("[track]\nkb = 43e6\n")
    d = json.loads(run("--params", str(good), "--json", "--n-modes", "2").stdout)
    assert d["parameters"]["track"]["kb"] == 43e6


def test_help_teaches() -> None:
    r = CliRunner().invoke(main, ["modes", "--help"])
    assert r.exit_code == 0
    for word in ("Examples", "--component", "--sleepers", "--vehicle", "--n-modes", "--plot", "--mode", "--json"):
        assert word in r.output

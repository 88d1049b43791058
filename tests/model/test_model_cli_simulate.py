"""``trackaccel simulate`` through click's CliRunner."""

import json

import pytest
from click.testing import CliRunner

from trackaccel.cli import main

KEYS = ("peak_sleeper_displacement_mm", "peak_contact_force_kn", "min_contact_force_kn",
        "ballast_energy_j", "wall_time_s", "steps")


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def test_json_keys_and_values(runner, tmp_path):
    out = tmp_path / "run.parquet"
    plot = tmp_path / "run.png"
    res = runner.invoke(main, ["simulate", "--vehicle", "aqmh4228", "--speed", "110", "--kb", "35e6",
                               "--defect", "site1", "--out", str(out), "--plot", str(plot), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    for k in KEYS:
        assert k in d
    assert len(d["ballast_energy_j"]) == 46
    assert d["peak_contact_force_kn"] > d["min_contact_force_kn"] > 0
    assert 0.5 < d["peak_sleeper_displacement_mm"] < 5.0
    assert out.stat().st_size > 0 and plot.stat().st_size > 0


def test_params_file_from_fit_is_applied(runner, tmp_path):
    f = tmp_path / "fitted.toml"
    f.write_text('[fit]\nsite = 2\n[track]\nkb = 17e6\n[defect]\nname = "site2"\n', encoding="utf-8")
    soft = json.loads(runner.invoke(main, ["simulate", "--params", str(f), "--speed", "110", "--json"]).output)
    assert soft["defect"] == "site2" and soft["kb_n_per_m"] == 17e6
    stiff = json.loads(runner.invoke(main, ["simulate", "--params", str(f), "--kb", "43e6", "--json"]).output)
    # a softer foundation deflects more (the fit's lever)
    assert soft["peak_sleeper_displacement_mm"] > 1.5 * stiff["peak_sleeper_displacement_mm"]


@pytest.mark.parametrize("args, needle", [
    (["--vehicle", "tgv"], "unknown preset"),
    (["--direction", "sideways"], "--direction"),
    (["--kb", "-5"], "--kb"),
    (["--defect", "nosuch_profile"], "unknown name"),
    (["--params", "missing.toml"], "missing.toml"),
    (["--method", "euler"], "--method"),
    (["--speed", "0.01"], "time steps"),
    (["--scheme", "rk4"], "--scheme"),
    (["--speed", "nan"], "run.speed_kmh"),
])
def test_bad_input_is_one_line_and_exit_2(runner, args, needle):
    res = runner.invoke(main, ["simulate", *args])
    assert res.exit_code == 2
    msg = res.output.strip()
    assert needle in msg and len(msg.splitlines()) == 1
    assert "Traceback" not in res.output


def test_bad_defect_file_names_file_and_line(runner, tmp_path):
    f = tmp_path / "dip.csv"
    f.write_text("x_m,depth_m\n0.0,-0.001\n0.1,abc\n", encoding="utf-8")
    res = runner.invoke(main, ["simulate", "--defect", str(f)])
    assert res.exit_code == 2
    assert "dip.csv:3" in res.output and "depth_m" in res.output


def test_help_teaches(runner):
    res = runner.invoke(main, ["simulate", "--help"])
    assert res.exit_code == 0
    assert "Examples" in res.output and "--defect" in res.output and "--params" in res.output


def test_json_keeps_the_energy_balance_and_the_text_prints_the_same_numbers(runner):
    # the text does not print the energy balance, so only --json and --out compute it; the
    # numbers the text prints are the JSON's
    args = ["simulate", "--vehicle", "gm", "--speed", "90", "--kb", "35e6", "--defect", "site1"]
    d = json.loads(runner.invoke(main, [*args, "--json"]).output)
    for k in ("energy_balance_relative_residual", "dissipated_total_j", "work_input_j"):
        assert k in d
    text = runner.invoke(main, args).output
    assert f"{d['peak_sleeper_displacement_mm']:.3f} mm" in text
    assert f"peak {d['peak_contact_force_kn']:.1f} kN, minimum {d['min_contact_force_kn']:.1f} kN" in text

"""Tests of trackaccel.settlement: readers, sums and regression (fast, no model), then the sweep
through the real model on a shortened track (directions, defect depth, perfect rail, totals,
Dask LocalCluster against the local pool, CLI JSON keys).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from trackaccel import settlement as S
from trackaccel.errors import InputError, ParameterError

REPO = Path(__file__).resolve().parents[2]
TABLE_6_1 = REPO / "raw" / "catalog" / "traffic_spectrum.csv"


# ---------------------------------------------------------------------------------------------
# traffic table
# ---------------------------------------------------------------------------------------------


def test_table_6_1_reads_as_18_cells():
    cells = S.read_traffic(TABLE_6_1)
    assert len(cells) == 18
    # Table 6.1: 80 km/h westbound 14 t = 4534 bogies; the grand total of the table
    assert next(c for c in cells if c.direction == "westbound" and c.speed_kmh == 80 and c.axle_load_t == 14).bogies == 4534
    # row sums of Table 6.1: 14171 (80 km/h) + 8715 (100 km/h) + 528 (120 km/h)
    assert sum(c.bogies for c in cells) == 14171 + 8715 + 528
    assert {c.preset for c in cells} == {"aqmh4247-empty", "aqmh4247-14t", "aqmh4247-21t"}
    assert {c.model_direction for c in cells} == {"forward", "reverse"}


@pytest.mark.parametrize(
    "body, line, field",
    [
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,x\n", 2, "bogies"),
        ("direction,speed_kmh,axle_load_t,bogies\nnorthbound,80,14,3\n", 2, "direction"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,3\neastbound,nan,14,3\n", 3, "speed_kmh"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,-14,3\n", 2, "axle_load_t"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80,14,2.5\n", 2, "bogies"),
        ("direction,speed_kmh,axle_load_t,bogies\nwestbound,80\n", 2, None),
        ("direction,speed_kmh,bogies\nwestbound,80,3\n", 1, None),
    ],
)
def test_bad_traffic_rows_name_file_line_field(tmp_path, body, line, field):
    p = tmp_path / "traffic.csv"
    p.write_text(body)
    with pytest.raises(InputError) as err:
        S.read_traffic(p)
    msg = str(err.value)
    assert str(p) in msg and f":{line}" in msg and "\n" not in msg
    if field:
        assert f"field '{field}'" in msg


@pytest.mark.parametrize("body", ["", "direction,speed_kmh,axle_load_t,bogies\n"])
def test_empty_traffic_table(tmp_path, body):
    p = tmp_path / "t.csv"
    p.write_text(body)
    with pytest.raises(InputError, match="empty|no rows"):
        S.read_traffic(p)


def test_missing_traffic_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        S.read_traffic(tmp_path / "nope.csv")


def test_axle_load_mapping():
    assert S.vehicle_for_axle_load(5.8) == ("aqmh4247-empty", None)
    assert S.vehicle_for_axle_load(14) == ("aqmh4247-14t", None)
    assert S.vehicle_for_axle_load(21.0) == ("aqmh4247-21t", None)
    assert S.vehicle_for_axle_load(18.0) == ("aqmh4247-21t", 18.0)
    with pytest.raises(ParameterError):
        S.vehicle_for_axle_load(0.0)


def test_rescaled_axle_load_gives_that_static_load():
    from trackaccel.model.params import ModelParams

    cell = S.TrafficCell("eastbound", 90.0, 18.0, 10)
    p = S.cell_params(ModelParams(), cell)
    assert p.vehicle.axle_load_t == pytest.approx(18.0, rel=1e-12)
    assert p.run.direction == "reverse" and p.run.speed_kmh == 90.0


# ---------------------------------------------------------------------------------------------
# sums, rate, regression
# ---------------------------------------------------------------------------------------------


def test_total_energy_is_sum_of_cells_times_bogies():
    rng = np.random.default_rng(7)
    e = rng.uniform(0, 5, size=(6, 23, 2))
    b = [10, 0, 3, 4534, 1, 7]
    tot = S.total_energy(e, b)
    ref = sum(bi * ei for bi, ei in zip(b, e, strict=True))
    np.testing.assert_allclose(tot, ref, rtol=1e-13)
    with pytest.raises(ParameterError):
        S.total_energy(e, b[:-1])


def test_settlement_is_rate_times_energy():
    e = np.array([0.0, 1e6, 2.5e5])
    np.testing.assert_allclose(S.settlement_from_rate(e), [0.0, 23.8, 5.95], rtol=1e-12)
    np.testing.assert_allclose(S.settlement_from_rate(e, 10.0), [0.0, 10.0, 2.5], rtol=1e-12)
    with pytest.raises(ParameterError):
        S.settlement_from_rate(e, float("nan"))


def test_regression_recovers_a_known_line(tmp_path):
    # survey: baseline day 0, then 21 and 63 days; settlement = 0.4 mm + 23.8 mm/MJ x energy
    offsets = list(range(-5, 6))
    e_period = np.linspace(20e3, 120e3, len(offsets))  # J per 28 days
    rows = ["sleeper,date,settlement_mm"]
    d0 = dt.date(1990, 11, 20)
    for days in (0, 21, 63):
        for o, e in zip(offsets, e_period, strict=True):
            s = 0.0 if days == 0 else 0.4 + 23.8 * e * days / 28 / 1e6
            rows.append(f"{o},{(d0 + dt.timedelta(days=days)).isoformat()},{s:.9f}")
    rows.append("40,1990-12-11,9.9")  # a sleeper outside the model: skipped
    p = tmp_path / "survey.csv"
    p.write_text("\n".join(rows) + "\n")
    survey = S.read_survey(p)
    reg = S.regress_survey(survey, offsets, e_period)
    assert reg.slope_mm_per_mj == pytest.approx(23.8, rel=1e-6)
    assert reg.intercept_mm == pytest.approx(0.4, abs=1e-6)
    assert reg.r2 == pytest.approx(1.0, abs=1e-9)
    assert reg.n == 2 * len(offsets)


@pytest.mark.parametrize(
    "body, field",
    [
        ("sleeper,date,settlement_mm\n1,1990-13-01,2\n", "date"),
        ("sleeper,date,settlement_mm\n1.5,1990-11-01,2\n", "sleeper"),
        ("sleeper,date,settlement_mm\n1,1990-11-01,inf\n", "settlement_mm"),
    ],
)
def test_bad_survey_rows(tmp_path, body, field):
    p = tmp_path / "s.csv"
    p.write_text(body)
    with pytest.raises(InputError, match=f"field '{field}'"):
        S.read_survey(p)


# ---------------------------------------------------------------------------------------------
# through the real model, on a shortened track (13 sleepers) with a few cells, to stay fast
# ---------------------------------------------------------------------------------------------

SMALL_TRAFFIC = """direction,speed_kmh,axle_load_t,bogies
westbound,80,5.8,3
eastbound,80,5.8,2
westbound,100,21,5
eastbound,120,14,0
"""


def short_base(defect: str = "site1", centre_bay: float = 7.2, kb: float = 30e6):
    from trackaccel.io.defects import with_defect_file
    from trackaccel.model.params import ModelParams

    # a defect CSV is read at the edge, into the parameters
    return with_defect_file(ModelParams().replace(track__n_sleepers=13, track__kb=kb, defect__name=defect,
                                                  defect__centre_bay=centre_bay, run__start_bay=1.0, run__end_bay=11.0))


@pytest.fixture(scope="module")
def small_traffic(tmp_path_factory):
    p = tmp_path_factory.mktemp("traffic") / "traffic.csv"
    p.write_text(SMALL_TRAFFIC)
    return p


@pytest.fixture(scope="module")
def small_sweep(small_traffic):
    return S.settlement_study(short_base(), S.read_traffic(small_traffic), site=1, executor="serial")


@pytest.fixture(scope="module")
def symmetric_defect(tmp_path_factory):
    """A cosine dip 0.6 mm deep and 0.8 m long, symmetric about its origin."""
    x = np.linspace(-0.4, 0.4, 41)
    z = -0.3e-3 * (1 + np.cos(np.pi * x / 0.4))
    p = tmp_path_factory.mktemp("defect") / "cosine.csv"
    p.write_text("x_m,depth_m\n" + "".join(f"{a:.6f},{b:.9f}\n" for a, b in zip(x, z, strict=True)))
    return p


def test_symmetric_defect_same_energy_both_directions(symmetric_defect):
    # defect at the model's centre (7 bays of 14), so travelling east is the mirror image of west
    base = short_base(str(symmetric_defect), centre_bay=7.0)
    cells = [S.TrafficCell("westbound", 100.0, 14.0, 1), S.TrafficCell("eastbound", 100.0, 14.0, 1)]
    res = S.settlement_study(base, cells, executor="serial")
    west, east = res.cells[0].energy_j, res.cells[1].energy_j
    # identical problems up to the floating-point mirroring of the profile coordinates
    np.testing.assert_allclose(east, west[::-1], rtol=1e-6, atol=1e-9)
    assert east[:, 0].max() == pytest.approx(west[:, 0].max(), rel=1e-6)
    assert east.sum() == pytest.approx(west.sum(), rel=1e-6)
    # ... and the sleeper-by-sleeper pattern itself is not symmetric (the bogie's response lags the
    # dip), so the check above would fail if a direction were run the wrong way round
    assert np.max(np.abs(west - west[::-1])) > 0.05 * west.max()


def test_deeper_dip_dissipates_more_and_perfect_rail_least():
    from trackaccel.settlement import run_energy

    base = short_base("site2").replace(run__speed_kmh=100.0)
    from trackaccel.model.params import vehicle_preset

    base = base.replace(vehicle=vehicle_preset("aqmh4247-14t"))
    energies = {}
    for scale in (0.5, 1.0, 1.5):
        energies[scale] = run_energy(base.replace(defect__scale=scale))
    perfect = run_energy(base.replace(defect__name="none"))
    i0 = energies[1.0].report_sleeper
    at = [perfect.energy_j[i0, 0]] + [energies[s].energy_j[i0, 0] for s in (0.5, 1.0, 1.5)]
    tot = [perfect.energy_j.sum()] + [energies[s].energy_j.sum() for s in (0.5, 1.0, 1.5)]
    assert np.all(np.diff(at) > 0), at  # Fig 5.3: no defect < 1/2 defect < full defect
    assert np.all(np.diff(tot) > 0), tot
    # perfect rail dissipates least at every sleeper end of the loaded rail
    for s in (0.5, 1.0, 1.5):
        assert np.all(perfect.energy_j[:, 0] <= energies[s].energy_j[:, 0] + 1e-9)


def test_total_is_cells_times_bogies(small_sweep):
    res = small_sweep
    d = res.defect_rail
    expect = sum(c.cell.bogies * c.energy_j[:, d] for c in res.cells)
    np.testing.assert_allclose(res.energy_j_per_sleeper, expect, rtol=1e-12)
    expect_p = sum(c.cell.bogies * c.energy_perfect_j[:, d] for c in res.cells)
    np.testing.assert_allclose(res.energy_perfect_j_per_sleeper, expect_p, rtol=1e-12)
    # a cell with 0 bogies is run (it is in the energy figures) but adds nothing
    assert res.model_runs == 2 * len(res.cells) == 8
    # over perfect rail the energy is the same at every fully passed sleeper, within a few %
    ep = np.asarray(res.energy_perfect_j_per_sleeper)[np.asarray(res.complete)]
    assert ep.size >= 3 and np.ptp(ep) < 0.05 * ep.mean()
    # and the defect sleeper dissipates more than over perfect rail
    i0 = res.sleeper_offsets.index(0)
    assert res.energy_j_per_sleeper[i0] > 1.5 * res.energy_perfect_j_per_sleeper[i0]


def test_settlement_is_rate_times_energy_in_the_study(small_sweep, small_traffic):
    res = small_sweep
    e = np.asarray(res.energy_j_per_sleeper)
    np.testing.assert_allclose(res.settlement_mm_per_sleeper, 23.8 * e / 1e6, rtol=1e-12)
    ep = np.asarray(res.energy_perfect_j_per_sleeper)
    np.testing.assert_allclose(res.differential_settlement_mm_per_sleeper, 23.8 * (e - ep) / 1e6, rtol=1e-12, atol=1e-15)


def test_survey_regression_through_the_study(small_sweep, small_traffic, tmp_path):
    # a survey made from the sweep's own energies: settlement = 0.3 mm + 20 mm/MJ x energy, after
    # 28 days (one traffic period); the study must find that line again
    res = small_sweep
    rows = ["sleeper,date,settlement_mm"]
    for off, e in zip(res.sleeper_offsets, res.energy_j_per_sleeper, strict=True):
        rows.append(f"{off},1990-11-01,0")
        rows.append(f"{off},1990-11-29,{0.3 + 20.0 * e / 1e6:.12f}")
    p = tmp_path / "survey.csv"
    p.write_text("\n".join(rows) + "\n")
    again = S.settlement_study(short_base(), S.read_traffic(small_traffic), site=1, executor="serial",
                               survey=S.read_survey(p))
    assert again.regression.slope_mm_per_mj == pytest.approx(20.0, rel=1e-6)
    assert again.rate_mm_per_mj == pytest.approx(20.0, rel=1e-6)
    assert again.regression.intercept_mm == pytest.approx(0.3, abs=1e-6)
    # the Fig. 6.10 and profile figures draw the survey points and the regression line
    import matplotlib.pyplot as plt

    from trackaccel.plots.settlement import settlement_profile, settlement_vs_energy

    fig = settlement_vs_energy(again)
    line = fig.axes[0].lines[1]
    x, y = line.get_data()
    np.testing.assert_allclose(y, 0.3 + 20.0 * np.asarray(x), rtol=1e-6, atol=1e-9)
    assert len(fig.axes[0].lines[0].get_xdata()) == again.regression.n
    plt.close(fig)
    fig = settlement_profile(again, S.read_survey(p))
    assert any(ln.get_label().startswith("survey 1990-11-29") for ln in fig.axes[0].lines)
    plt.close(fig)


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_dask_local_cluster_gives_the_local_pool_numbers(small_traffic):
    from trackaccel.executor import get_executor

    cells = S.read_traffic(small_traffic)[:2]
    with get_executor("local", workers=2) as ex:
        pool = S.settlement_study(short_base(), cells, site=1, executor=ex)
    with get_executor("dask-local", workers=1) as ex:
        dask = S.settlement_study(short_base(), cells, site=1, executor=ex)
        assert ex.spec == "dask-local"
    # the same pure function on the same arguments: bit-for-bit the same
    assert dask.energy_j_per_sleeper == pool.energy_j_per_sleeper
    for a, b in zip(dask.cells, pool.cells, strict=True):
        np.testing.assert_array_equal(a.energy_j, b.energy_j)
        np.testing.assert_array_equal(a.energy_perfect_j, b.energy_perfect_j)


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_cli_settlement_json_and_figures(small_traffic, tmp_path):
    import json

    from click.testing import CliRunner
    from matplotlib.image import imread

    from trackaccel.cli import main
    from trackaccel.io.params import save_params

    params = save_params(short_base(), tmp_path / "p.toml", extra={"fit": {"site": 1, "kb_n_per_m": 30e6}})
    figs = tmp_path / "figs"
    r = CliRunner().invoke(main, ["settlement", "--site", "1", "--params", str(params), "--traffic", str(small_traffic),
                                  "--executor", "serial", "--plot-dir", str(figs), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    for key in ("energy_j_per_sleeper", "settlement_mm_per_sleeper", "model_runs", "wall_time_s"):
        assert key in d
    assert len(d["energy_j_per_sleeper"]) == len(d["settlement_mm_per_sleeper"]) == 13
    assert d["model_runs"] == 8 and d["wall_time_s"] > 0
    assert len(d["figures"]) == 5
    for f in d["figures"]:
        img = imread(f)
        assert img.shape[0] > 100 and img.shape[1] > 100
    # a fit file for another site is refused in one line
    r = CliRunner().invoke(main, ["settlement", "--site", "2", "--params", str(params), "--traffic", str(small_traffic),
                                  "--executor", "serial"])
    assert r.exit_code == 2 and "fitted for site 1" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_settlement_and_write_files(small_traffic, tmp_path):
    import csv
    import json

    from trackaccel.io.params import save_params

    params = save_params(short_base(), tmp_path / "p.toml")
    res, files = S.settlement_and_write(1, tmp_path / "out", params_file=params, traffic_file=small_traffic,
                                        executor="serial")
    names = sorted(p.name for p in files)
    assert names == ["site1-settlement.csv", "site1-settlement.json"]
    rows = list(csv.DictReader((tmp_path / "out" / "site1-settlement.csv").open()))
    assert len(rows) == 13
    assert float(rows[6]["energy_j"]) == pytest.approx(res.energy_j_per_sleeper[6], rel=1e-5)
    d = json.loads((tmp_path / "out" / "site1-settlement.json").read_text())
    assert d["model_runs"] == 8 and [p["path"] for p in d["provenance"]["inputs"]] == [str(params), str(small_traffic)]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--traffic", "{tmp}/missing.csv"], "missing.csv: traffic table not found"),
        (["--rate-mm-per-mj", "-1"], "settlement rate"),
        (["--period-days", "0"], "period_days"),
        (["--survey", "{tmp}/nosurvey.csv"], "nosurvey.csv: survey table not found"),
        (["--plot-dir", "{tmp}/afile/sub"], "is a file, not a folder"),
    ],
)
def test_cli_settlement_bad_input_one_line(small_traffic, tmp_path, args, needle):
    from click.testing import CliRunner

    from trackaccel.cli import main
    from trackaccel.io.params import save_params

    (tmp_path / "afile").write_text("not a folder")
    params = save_params(short_base(), tmp_path / "p.toml")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--traffic" not in args:
        args += ["--traffic", str(small_traffic)]
    r = CliRunner().invoke(main, ["settlement", "--site", "1", "--params", str(params), "--executor", "serial", *args])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "afile").is_dir()


def test_site_params_fitted_on_the_fly_when_no_file():
    from trackaccel.fit import fit_site

    base = short_base("none")
    kw = dict(vehicles=("aqmh4228",), source="table4.3", base_params=base, n_grid=3)
    params, inputs = S.load_site_params(4, None, executor="serial", **kw)
    assert inputs == []
    assert params.defect.name == "site4"  # the site's own defect
    assert params.track.kb == fit_site(4, executor="serial", **kw).kb_n_per_m


def test_params_file_without_defect_gets_the_sites(tmp_path):
    p = tmp_path / "partial.toml"
    p.write_text("[track]\nkb = 25e6\n")
    params, inputs = S.load_site_params(2, p)
    assert params.defect.name == "site2" and params.track.kb == 25e6 and inputs == [str(p)]
    q = tmp_path / "own.toml"
    q.write_text('[track]\nkb = 25e6\n[defect]\nname = "site1"\n')
    assert S.load_site_params(2, q)[0].defect.name == "site1"  # an explicit defect is kept


def test_perfect_rail_energy_scales_as_speed_times_load_squared():
    """Quasi-static check: on perfect rail the seat deflection under a bogie is w(x - v t), linear in
    the wheel load P, so a ballast damper dissipates E = c_b v integral (dw/dx)^2 dx, i.e.
    E ~ v P^2. Dynamic effects (bogie bounce, sleeper passing) are small at 60-120 km/h."""
    base = short_base("none")
    cells = {(v, al): S.TrafficCell("westbound", v, al, 1) for v, al in ((60, 21), (80, 14), (100, 14), (120, 14), (100, 5.8), (100, 21))}
    ratio = {}
    for key, c in cells.items():
        p = S.cell_params(base, c)
        r = S.run_energy(p)
        i = 6  # the middle sleeper of 13: passed fully by every run
        # perfect rail, symmetric vehicle: both rails dissipate the same
        assert r.energy_j[i, 0] == pytest.approx(r.energy_j[i, 1], rel=1e-8)
        ratio[key] = r.energy_j[i, 0] / (c.speed_kmh * p.vehicle.axle_load_t**2)
    # load at a fixed speed: the track is linear, so P^2 holds to the contact nonlinearity (0.5%)
    at100 = [ratio[(100, al)] for al in (5.8, 14, 21)]
    assert np.ptp(at100) < 5e-3 * np.mean(at100)
    # speed at a fixed load: proportional to v within 5% over 60-120 km/h (dynamic amplification)
    r14 = [ratio[(v, 14)] for v in (80, 100, 120)] + [ratio[(60, 21)]]
    assert np.ptp(r14) < 0.05 * np.mean(r14)

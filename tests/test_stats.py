"""Site statistics: regression and intervals against hand computation, Table 4.3, the command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from click.testing import CliRunner

from trackaccel.catalog import load_catalog
from trackaccel.cli import main
from trackaccel.errors import InputError, ParameterError
from trackaccel.stats import (
    compare_with_table_4_3,
    observations,
    site_statistics,
    speed_regression,
)

REPO = Path(__file__).resolve().parents[1]
CATALOG = REPO / "raw" / "catalog"

# A small table worked by hand (see the comments in test_regression_by_hand).
X = [90, 100, 110, 120, 130]
Y = [1.0, 1.2, 1.5, 1.6, 1.9]
T975_DF3 = 3.182  # Student t, 97.5 % quantile, 3 degrees of freedom (printed tables, 4 s.f.)
T975_DF2 = 4.303


@pytest.fixture(scope="module")
def cat():
    return load_catalog(CATALOG)


# ---------------------------------------------------------------------------------------------
# regression
# ---------------------------------------------------------------------------------------------


def test_regression_by_hand():
    # xbar = 110, Sxx = 1000, ybar = 1.44, Sxy = 22.0 -> slope 0.022 mm/(km/h), intercept -0.98 mm
    # residuals 0, -0.02, 0.06, -0.06, 0.02 -> SSE = 0.008, s = sqrt(0.008/3)
    # CI at 110 (= xbar): 1.44 -/+ t(0.975, 3) * s * sqrt(1/5)
    reg = speed_regression(X, Y, reference_speed_kmh=110)
    assert reg.method == "regression" and reg.n == 5 and reg.dof == 3 and not reg.extrapolated
    assert reg.slope == pytest.approx(0.022, abs=1e-12)
    assert reg.intercept == pytest.approx(-0.98, abs=1e-12)
    assert reg.residual_sd == pytest.approx(math.sqrt(0.008 / 3), rel=1e-12)
    assert reg.at_speed == pytest.approx(1.44, abs=1e-12)
    half = T975_DF3 * math.sqrt(0.008 / 3) * math.sqrt(1 / 5)
    # tolerance: the printed t (3.182) is rounded to 4 s.f. (true 3.18245), i.e. 1.5e-4 relative
    assert reg.ci_low == pytest.approx(1.44 - half, abs=2e-5)
    assert reg.ci_high == pytest.approx(1.44 + half, abs=2e-5)


def test_regression_matches_polyfit_and_textbook_band():
    rng = np.random.default_rng(4)
    x = rng.choice([60, 70, 80, 90, 100, 110, 120, 130], size=23).astype(float)
    y = 0.4 + 0.015 * x + rng.normal(0, 0.3, x.size)
    reg = speed_regression(x, y, reference_speed_kmh=75)
    b, a = np.polyfit(x, y, 1)
    assert reg.slope == pytest.approx(b, rel=1e-10)
    assert reg.intercept == pytest.approx(a, rel=1e-10, abs=1e-12)
    # textbook mean-response interval written out independently
    from scipy.stats import t as student

    n = x.size
    s = math.sqrt(np.sum((y - (a + b * x)) ** 2) / (n - 2))
    grid = np.array([60.0, 75.0, 95.0, 140.0])
    half = student.ppf(0.975, n - 2) * s * np.sqrt(1 / n + (grid - x.mean()) ** 2 / np.sum((x - x.mean()) ** 2))
    yhat, lo, hi = reg.band(grid)
    np.testing.assert_allclose(yhat, a + b * grid, rtol=1e-10)
    np.testing.assert_allclose(hi - yhat, half, rtol=1e-10)
    np.testing.assert_allclose(yhat - lo, half, rtol=1e-10)
    assert reg.ci_high - reg.at_speed == pytest.approx(half[1], rel=1e-10)
    # the band is narrowest at the mean speed
    assert np.argmin(hi - lo) == np.argmin(np.abs(grid - x.mean()))


def test_interval_covers_the_true_mean_95_percent_of_the_time():
    # 2000 seeded trials: coverage ~ Binomial(2000, 0.95) -> sd 0.0049; accept 0.93-0.97 (4 sd)
    rng = np.random.default_rng(20261213)
    x = np.repeat([90.0, 100.0, 110.0, 120.0], 2)
    truth = 0.2 + 0.012 * 110
    hits = 0
    for _ in range(2000):
        y = 0.2 + 0.012 * x + rng.normal(0, 0.25, x.size)
        r = speed_regression(x, y, reference_speed_kmh=110)
        hits += r.ci_low <= truth <= r.ci_high
    assert 0.93 <= hits / 2000 <= 0.97


def test_fallbacks():
    one = speed_regression([110, 110, 110], [1.0, 1.2, 1.4], reference_speed_kmh=110)
    assert one.method.startswith("mean at the reference speed") and math.isnan(one.slope)
    assert one.at_speed == pytest.approx(1.2)
    half = T975_DF2 * 0.2 / math.sqrt(3)  # sd = 0.2, t(0.975, 2) = 4.303
    assert one.ci_high - one.at_speed == pytest.approx(half, abs=1e-4)

    off = speed_regression([100, 100], [1.0, 1.2], reference_speed_kmh=110)
    assert off.method == "one speed only (no estimate)" and math.isnan(off.at_speed) and off.extrapolated

    two = speed_regression([100, 120], [1.0, 1.4], reference_speed_kmh=130)
    assert two.method.startswith("line through two points")
    assert two.at_speed == pytest.approx(1.6) and math.isnan(two.ci_low) and two.extrapolated

    none = speed_regression([], [])
    assert none.method == "no data" and math.isnan(none.at_speed)

    single = speed_regression([110], [1.3])
    assert single.at_speed == 1.3 and math.isnan(single.ci_low)

    with pytest.raises(ParameterError):
        speed_regression([100, np.nan], [1, 2])
    with pytest.raises(ParameterError):
        speed_regression([100, 110], [1, 2], reference_speed_kmh=250)
    with pytest.raises(ParameterError):
        speed_regression([100, 110], [1])


# ---------------------------------------------------------------------------------------------
# observations and site statistics on a small table
# ---------------------------------------------------------------------------------------------

SMALL = pl.DataFrame({
    "site": [1, 1, 1, 1, 1, 1, 1, 1],
    "run": [10, 10, 10, 10, 11, 11, 12, 12],
    "letter": ["B", "B", "D", "D", "B", "B", "B", "B"],
    "vehicle": ["GM1", "GM1", "GM2", "4228", "GM1", "GM1", "GM1", "GM1"],
    "speed_kmh": [90, 90, 90, 90, 100, 100, 110, 110],
    "displacement_mm": [1.0, 1.3, 1.6, 0.9, 1.4, 1.1, 1.9, 1.5],
})


def test_units_of_observation():
    v = observations(SMALL, unit="value")
    assert v.height == 8
    b = observations(SMALL, unit="bogie").filter(pl.col("vehicle_class") == "GM")
    # bogies: (10,B,GM1)=1.3, (10,D,GM2)=1.6, (11,B,GM1)=1.4, (12,B,GM1)=1.9
    assert sorted(b["displacement_mm"].to_list()) == [1.3, 1.4, 1.6, 1.9]
    r = observations(SMALL, unit="run").filter(pl.col("vehicle_class") == "GM")
    assert r.sort("run")["displacement_mm"].to_list() == [1.6, 1.4, 1.9]
    assert r.sort("run")["n_values"].to_list() == [3, 2, 2]


def test_site_statistics_small_table():
    s = site_statistics(SMALL, unit="run")
    gm = s.filter(pl.col("vehicle_class") == "GM").row(0, named=True)
    # per-run maxima (90, 1.6), (100, 1.4), (110, 1.9): slope 0.015, at 110: 1.4 + 0.015*10 - ...
    b, a = np.polyfit([90, 100, 110], [1.6, 1.4, 1.9], 1)
    assert gm["n"] == 3 and gm["n_runs"] == 3 and gm["n_speeds"] == 3
    assert gm["slope_mm_per_kmh"] == pytest.approx(b)
    assert gm["at_speed_mm"] == pytest.approx(a + 110 * b)
    assert gm["mean_mm"] == pytest.approx(np.mean([1.6, 1.4, 1.9]))
    assert gm["sd_mm"] == pytest.approx(np.std([1.6, 1.4, 1.9], ddof=1))
    aq = s.filter(pl.col("vehicle_class") == "AQMH 4228").row(0, named=True)
    assert aq["n"] == 1 and aq["method"] == "one speed only (no estimate)" and aq["at_speed_mm"] is None
    assert aq["sd_mm"] is None
    # grouping by class only pools sites
    by_cls = site_statistics(SMALL, unit="value", by=("vehicle_class",))
    assert by_cls.columns[0] == "vehicle_class" and by_cls["n"].sum() == 8


def test_batch_style_windows_table(tmp_path):
    """The batch results layout: one peak per window, `vehicles` lists the window's bogies."""
    t = pl.DataFrame({
        "site": [2, 2, 2, 2, 2, 2],
        "run": [92, 92, 92, 97, 97, 97],
        "window": ["B", "X", "Z", "B", "X", "Z"],
        "vehicles": ["GM43", "4247|4228", "4228", "GM43", "4247|4228", "4228"],
        "speed_kmh": [110, 110, 110, 110, 110, 110],
        "peak_displacement_mm": [3.0, 2.5, 2.0, 3.4, 2.1, 2.6],
    })
    s = site_statistics(t, unit="run")
    aq = s.filter(pl.col("vehicle_class") == "AQMH 4228").row(0, named=True)
    # run maxima of windows containing 4228: run 92 -> 2.5 (mixed window counts), run 97 -> 2.6
    assert aq["n"] == 2 and aq["mean_mm"] == pytest.approx(2.55)
    assert aq["method"].startswith("mean at the reference speed")
    assert set(s["vehicle_class"]) == {"GM", "AQMH 4228", "AQMH 4247"}
    # hive-partitioned Parquet folder, as the batch writes it
    for (site, run), part in t.group_by(["site", "run"]):
        d = tmp_path / "results" / f"site={site}" / f"run={run}"
        d.mkdir(parents=True)
        part.drop("site", "run").write_parquet(d / "part-0.parquet")
    s2 = site_statistics(tmp_path / "results", unit="run")
    assert s2.filter(pl.col("vehicle_class") == "AQMH 4228")["mean_mm"][0] == pytest.approx(2.55)


@pytest.mark.parametrize(
    "column, value, fragment",
    [("speed_kmh", "fast", "non-numeric"), ("speed_kmh", "250", "speed out of range"),
     ("site", "7", "site must be"), ("displacement_mm", "", "missing or non-numeric"),
     ("displacement_mm", "-1", "out of range")],
)
def test_bad_results_csv_names_the_line(tmp_path, column, value, fragment):
    df = SMALL.with_columns(pl.col(column).cast(pl.String))
    df = df.with_columns(pl.when(pl.int_range(pl.len()) == 4).then(pl.lit(value)).otherwise(pl.col(column)).alias(column))
    p = tmp_path / "results.csv"
    df.write_csv(p)
    with pytest.raises(InputError) as exc:
        site_statistics(p)
    assert exc.value.line == 6 and exc.value.field == column  # row 5 of data = line 6 (header 1)
    assert fragment in exc.value.problem


def test_missing_columns(tmp_path):
    with pytest.raises(InputError, match="missing displacement column"):
        observations(SMALL.drop("displacement_mm"))
    with pytest.raises(InputError, match="needs a 'run' column"):
        observations(SMALL.drop("run"), unit="run")
    assert observations(SMALL.drop("run"), unit="value").height == 8
    with pytest.raises(InputError, match="not found"):
        site_statistics(tmp_path / "missing.parquet")


# ---------------------------------------------------------------------------------------------
# the thesis: Table 4.3 from the measured table
# ---------------------------------------------------------------------------------------------

# Cells the per-run-maximum regression reproduces, and the tolerance: Table 4.3 is printed to
# 0.1 mm (+/-0.05 rounding) and was read by eye off hand-drawn graphs (Figs 4.20-4.27), for which
# we allow another +/-0.15 mm; so |ours - thesis| <= 0.2 mm.
REPRODUCED = [(1, "GM"), (3, "GM"), (2, "GM"), (1, "AQMH 4228"), (3, "AQMH 4228")]
# Cells that differ (docs/stats.md explains each): (site, class, sign of ours - thesis)
DIFFERING = [(2, "AQMH 4228", -1), (4, "GM", +1), (4, "AQMH 4228", +1)]


@pytest.fixture(scope="module")
def comparison(cat):
    return compare_with_table_4_3(site_statistics(cat), cat)


@pytest.mark.parametrize("site, cls", REPRODUCED)
def test_table_4_3_reproduced(comparison, site, cls):
    r = comparison.filter((pl.col("site") == site) & (pl.col("vehicle_class") == cls)).row(0, named=True)
    assert abs(r["diff_mm"]) <= 0.2, r
    assert r["table_in_ci"]


@pytest.mark.parametrize("site, cls, sign", DIFFERING)
def test_table_4_3_differing_cells(comparison, site, cls, sign):
    r = comparison.filter((pl.col("site") == site) & (pl.col("vehicle_class") == cls)).row(0, named=True)
    assert abs(r["diff_mm"]) > 0.2 and np.sign(r["diff_mm"]) == sign, r
    # the thesis value is still inside our 95 % interval: the difference is within the scatter
    assert r["table_in_ci"], r


def test_all_eight_cells_are_classified(comparison):
    assert {(r["site"], r["vehicle_class"]) for r in comparison.iter_rows(named=True)} == (
        set(REPRODUCED) | {(s, c) for s, c, _ in DIFFERING})


def test_run_unit_beats_each_value_on_table_4_3(cat):
    """The unit decision: per-run maxima reproduce Table 4.3, every value does not (docs/stats.md)."""
    def mad(unit):
        c = compare_with_table_4_3(site_statistics(cat, unit=unit), cat).filter(pl.col("site") != 4)
        return float(c["diff_mm"].abs().mean())
    assert mad("run") < 0.15
    assert mad("value") > 0.35
    assert mad("bogie") > mad("run")


def test_site_2_passes_differ(cat):
    """Explanation of the site 2 AQMH 4228 cell: runs 95-98 sit well above runs 91-94."""
    obs = observations(cat.peak_displacements.drop("_line"), unit="run").filter(
        (pl.col("site") == 2) & (pl.col("vehicle_class") == "AQMH 4228"))
    first = obs.filter(pl.col("run") <= 94)["displacement_mm"].mean()
    second = obs.filter(pl.col("run") >= 95)["displacement_mm"].mean()
    assert second - first > 0.6


def test_measured_counts(cat):
    s = site_statistics(cat, unit="value")
    n = {(r["site"], r["vehicle_class"]): r["n"] for r in s.iter_rows(named=True)}
    # from peak_displacements.csv: site 2 GM 94 values (8 runs x 12 minus 2 '-' cells)
    assert n[(2, "GM")] == 94 and n[(1, "AQMH 4228")] == 16
    assert sum(n.values()) == 394


# ---------------------------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------------------------

CONTRACT = {"site", "vehicle", "n", "mean_mm", "sd_mm", "at_speed_mm", "ci95_mm", "slope_mm_per_kmh",
            "reference_speed_kmh", "source"}


def test_cli_json_keys():
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG), "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert isinstance(rows, list) and len(rows) == 14
    for r in rows:
        assert CONTRACT <= set(r)
        assert isinstance(r["ci95_mm"], list) and len(r["ci95_mm"]) == 2
    gm1 = next(r for r in rows if r["site"] == 1 and r["vehicle"] == "GM")
    assert gm1["at_speed_mm"] == pytest.approx(1.9555, abs=1e-3) and gm1["reference_speed_kmh"] == 110


def test_cli_filters_and_outputs(tmp_path):
    out = tmp_path / "s.parquet"
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG), "--site", "3", "--vehicle", "4228",
                                    "--reference-speed", "100", "--out", str(out), "--plot-dir", str(tmp_path / "figs"),
                                    "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert [(r["site"], r["vehicle"]) for r in rows] == [(3, "AQMH 4228")]
    assert rows[0]["reference_speed_kmh"] == 100
    back = pl.read_parquet(out)
    assert back["at_speed_mm"][0] == pytest.approx(rows[0]["at_speed_mm"])
    prov = json.loads((tmp_path / "s.parquet.provenance.json").read_text())
    assert prov["parameters"]["reference_speed_kmh"] == 100 and prov["inputs"][0]["sha256"]
    assert (tmp_path / "figs" / "site3_AQMH_4228.png").stat().st_size > 1000


def test_cli_text_shows_table_4_3():
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG)])
    assert res.exit_code == 0
    assert "Table 4.3" in res.output and "thesis 3.3" in res.output


@pytest.mark.parametrize(
    "args, fragment",
    [(["--vehicle", "CL"], "unknown vehicle class"), (["--out", "x.txt"], "must end in .parquet or .csv"),
     (["nowhere.csv"], "not found")],
)
def test_cli_bad_input_is_one_line(args, fragment, tmp_path):
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG), *args])
    assert res.exit_code == 2
    assert fragment in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_cli_bad_table_names_line(tmp_path):
    p = tmp_path / "r.csv"
    SMALL.with_columns(pl.col("speed_kmh").cast(pl.String).replace("100", "x")).write_csv(p)
    res = CliRunner().invoke(main, ["stats", str(p), "--catalog", str(CATALOG)])
    assert res.exit_code == 2
    assert f"{p}:6: field 'speed_kmh'" in res.output


def test_figure_draws_the_regression(cat):
    from trackaccel.plots.stats import speed_displacement_figure

    obs = observations(cat.peak_displacements.drop("_line"), unit="run").filter(
        (pl.col("site") == 2) & (pl.col("vehicle_class") == "GM"))
    fig = speed_displacement_figure(obs, site=2, vehicle_class="GM", table_4_3_mm=3.3,
                                    cork=cat.cork_blocks.filter(pl.col("site") == 2))
    ax = fig.axes[0]
    line = next(ln for ln in ax.get_lines() if ln.get_label().startswith("least squares"))
    xd, yd = line.get_data()
    b, a = np.polyfit(obs["speed_kmh"].to_numpy(), obs["displacement_mm"].to_numpy(), 1)
    np.testing.assert_allclose(yd, a + b * np.asarray(xd), rtol=1e-9)
    assert any(ln.get_label().startswith("Table 4.3") for ln in ax.get_lines())
    assert "Fig. 4.21" in ax.get_title()


def test_parquet_folder_skips_a_bad_file(tmp_path, caplog):
    t = SMALL.with_columns(pl.col("vehicle").alias("vehicles")).drop("vehicle")
    for run, part in t.group_by("run"):
        d = tmp_path / "res" / "site=1" / f"run={run[0]}"
        d.mkdir(parents=True)
        part.drop("site", "run").write_parquet(d / "part.parquet")
    bad = tmp_path / "res" / "site=1" / "run=99" / "part.parquet"
    bad.parent.mkdir()
    bad.write_bytes(b"PAR1 truncated")
    with caplog.at_level("WARNING", logger="trackaccel"):
        s = site_statistics(tmp_path / "res", unit="run")
    assert str(bad) in caplog.text
    gm = s.filter(pl.col("vehicle_class") == "GM").row(0, named=True)
    assert gm["n_runs"] == 3 and gm["mean_mm"] == pytest.approx(np.mean([1.6, 1.4, 1.9]))
    for f in (tmp_path / "res").rglob("*.parquet"):
        f.write_bytes(b"junk")
    with pytest.raises(InputError, match="none of the 4 .parquet files"):
        site_statistics(tmp_path / "res")

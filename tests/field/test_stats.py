"""Site statistics: regression and intervals against hand computation, Table 4.3, the command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from click.testing import CliRunner
from scipy.stats import binom
from scipy.stats import f as fdist
from scipy.stats import t as student

from trackaccel.catalog import load_catalog
from trackaccel.cli import main
from trackaccel.errors import InputError, ParameterError
from trackaccel.plots.stats import pooling_check_figure, site_residuals, speed_displacement_figure
from trackaccel.report.gather import site_stats
from trackaccel.report.sections import stats_section
from trackaccel.stats import (
    compare_with_table_4_3,
    observations,
    pooled_regression,
    pooling_check,
    pooling_check_from_observations,
    row_band,
    site_statistics,
    speed_regression,
)

REPO = Path(__file__).resolve().parents[2]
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
    s = site_statistics(SMALL, unit="run", model="per-site")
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
    by_cls = site_statistics(SMALL, unit="value", by=("vehicle_class",), model="per-site")
    assert by_cls.columns[0] == "vehicle_class" and by_cls["n"].sum() == 8
    # the pooled model: GM is the only group of its class, so its line is the per-site line
    # (the estimate does not depend on the variance); AQMH 4228 has one run at 90 km/h and no
    # other group of its class to lend a slope, so it has no estimate at 110 km/h either
    p = site_statistics(SMALL, unit="run")
    pg = p.filter(pl.col("vehicle_class") == "GM").row(0, named=True)
    assert pg["model"] == "pooled" and pg["at_speed_mm"] == pytest.approx(a + 110 * b, abs=1e-12)
    assert pg["slope_mm_per_kmh"] == pytest.approx(b, abs=1e-12)
    pa = p.filter(pl.col("vehicle_class") == "AQMH 4228").row(0, named=True)
    assert pa["method"] == "one speed only (no estimate)" and pa["at_speed_mm"] is None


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
    # pooled (default): one speed, equal to v0, and no slope for the class: the mean at v0
    assert "mean at the reference speed" in aq["method"] and aq["at_speed_mm"] == pytest.approx(2.55)
    assert site_statistics(t, unit="run", model="per-site").filter(
        pl.col("vehicle_class") == "AQMH 4228")["method"][0].startswith("mean at the reference speed")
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
    """The per-site regression (the thesis's method) beside Table 4.3."""
    return compare_with_table_4_3(site_statistics(cat, model="per-site"), cat)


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
    def mad(unit, model="per-site"):
        c = compare_with_table_4_3(site_statistics(cat, unit=unit, model=model), cat).filter(pl.col("site") != 4)
        return float(c["diff_mm"].abs().mean())
    assert mad("run") < 0.15
    assert mad("value") > 0.35
    assert mad("bogie") > mad("run")
    # the decision does not hinge on the model: pooled, the ranking is the same
    assert mad("run", "pooled") < mad("bogie", "pooled") < mad("value", "pooled")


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
        assert CONTRACT | {"model", "df_resid", "extrapolated", "equal_slopes_p", "pooling_p"} <= set(r)
        assert isinstance(r["ci95_mm"], list) and len(r["ci95_mm"]) == 2
        assert r["model"] == "pooled" and r["df_resid"] == 55  # 73 run maxima - 14 intercepts - 4 slopes
        assert r["extrapolated"] == (r["site"] == 4)  # site 4: 90-100 km/h only
    assert sum(r["n"] for r in rows) == 73


# Today's per-site numbers (recorded from `trackaccel stats --json` at commit a7d3935, before the
# pooled model existed): (site, class) -> (estimate, CI low, CI high) [mm], printed to 4 decimals.
PER_SITE_BEFORE = {(1, "GM"): (1.9555, 0.7011, 3.2099), (4, "GM"): (2.0620, -7.9251, 12.0491),
                   (2, "AQMH 4228"): (2.3690, 1.7936, 2.9444), (4, "AQMH 4228"): (1.4960, 0.1237, 2.8683)}


def test_cli_per_site_model_gives_the_old_numbers(cat):
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG), "--model", "per-site", "--json"])
    assert res.exit_code == 0, res.output
    rows = {(r["site"], r["vehicle"]): r for r in json.loads(res.output)}
    for key, (at, lo, hi) in PER_SITE_BEFORE.items():
        r = rows[key]
        # 4-decimal recording: +/- 5e-5 rounding
        assert r["at_speed_mm"] == pytest.approx(at, abs=6e-5) and r["model"] == "per-site"
        assert r["ci95_mm"][0] == pytest.approx(lo, abs=6e-5) and r["ci95_mm"][1] == pytest.approx(hi, abs=6e-5)
    # and every row is the separate least-squares line of its group's observations
    obs = observations(cat.peak_displacements.drop("_line"), unit="run")
    for (site, cls), r in rows.items():
        o = obs.filter((pl.col("site") == site) & (pl.col("vehicle_class") == cls))
        reg = speed_regression(o["speed_kmh"].to_numpy(), o["displacement_mm"].to_numpy())
        assert r["at_speed_mm"] == pytest.approx(reg.at_speed, rel=1e-12)
        assert r["ci95_mm"] == pytest.approx([reg.ci_low, reg.ci_high], rel=1e-12)
        assert r["df_resid"] == reg.dof == r["n"] - 2 and r["pooling_p"] is None


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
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
    assert "pooled model" in res.output and "equal slopes across sites, all classes: F(10, 45)" in res.output
    assert "residuals by site" in res.output


def test_cli_check_pooling_json():
    res = CliRunner().invoke(main, ["stats", "--catalog", str(CATALOG), "--check-pooling", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["nobs"] == 73 and d["df_resid"] == 55 and d["n_params"] == 18
    t = d["equal_slopes"]
    # 14 groups with own slopes against 4 class slopes: 10 numerator dof, 73 - 28 = 45 denominator
    assert (t["df_num"], t["df_den"]) == (10, 45) and 0 <= t["p_value"] <= 1
    assert [r["site"] for r in d["residuals_by_site"]] == [1, 2, 3, 4]
    assert sum(r["n"] for r in d["residuals_by_site"]) == 73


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


# ---------------------------------------------------------------------------------------------
# the pooled model: site-by-class intercepts, one slope per class, shared residual variance
# ---------------------------------------------------------------------------------------------

# A synthetic field test shaped like the thesis's (unit "run": one maximum per class per run):
# runs per site at these speeds [km/h]; site 4 has three runs at 90, 90 and 100 km/h only.
SPEEDS = {1: [90, 100, 100, 120], 2: [100, 110, 120, 130, 130, 120, 110, 100], 3: [100, 100, 110, 110, 120],
          4: [90, 90, 100]}
TRUE_AT_110 = {(1, "GM"): 2.0, (2, "GM"): 3.2, (3, "GM"): 1.25, (4, "GM"): 2.0,
               (1, "AQMH 4228"): 1.5, (2, "AQMH 4228"): 2.4, (3, "AQMH 4228"): 1.2, (4, "AQMH 4228"): 1.3}
TRUE_SLOPE = {"GM": 0.035, "AQMH 4228": 0.016}  # [mm per km/h]
SIGMA = 0.3  # [mm], about the measured residual SD (0.39 mm)


def synthetic_obs(rng: np.random.Generator | None, sigma: float = SIGMA) -> pl.DataFrame:
    rows, run = [], 0
    for site, speeds in SPEEDS.items():
        for v in speeds:
            run += 1
            for cls, b in TRUE_SLOPE.items():
                mu = TRUE_AT_110[(site, cls)] + b * (v - 110.0)
                rows.append({"site": site, "vehicle_class": cls, "speed_kmh": float(v), "run": run,
                             "displacement_mm": mu + (0.0 if rng is None else sigma * rng.standard_normal())})
    return pl.DataFrame(rows)


def test_pooled_recovers_known_intercepts_and_slopes_exactly():
    # noise-free observations lie on the model: OLS must return the truth to rounding (1e-10 mm)
    fit = pooled_regression(synthetic_obs(None))
    assert fit.nobs == 40 and fit.n_params == 8 + 2 and fit.df_resid == 30
    for key, a in TRUE_AT_110.items():
        assert fit.lines[key].at_speed == pytest.approx(a, abs=1e-10), key
        assert fit.lines[key].slope == pytest.approx(TRUE_SLOPE[key[1]], abs=1e-12)
    assert fit.slopes == pytest.approx(TRUE_SLOPE, abs=1e-12)
    assert fit.residual_sd < 1e-10
    assert fit.lines[(4, "GM")].extrapolated and not fit.lines[(2, "GM")].extrapolated


def test_pooled_matches_an_independent_least_squares_and_hand_f_test():
    """The pooled fit against numpy's lstsq on the same design, and the equal-slopes F statistic
    against the sums of squares of separate per-group lines (np.polyfit): independent routes."""
    obs = synthetic_obs(np.random.default_rng(7))
    fit = pooled_regression(obs)
    keys = list(TRUE_AT_110)
    x = obs["speed_kmh"].to_numpy() - 110
    g = list(zip(obs["site"].to_list(), obs["vehicle_class"].to_list(), strict=True))
    X = np.column_stack([[k == key for k in g] for key in keys]
                        + [[k[1] == c for k in g] * x for c in TRUE_SLOPE]).astype(float)
    y = obs["displacement_mm"].to_numpy()
    beta, ssr, *_ = np.linalg.lstsq(X, y, rcond=None)
    for j, key in enumerate(keys):
        assert fit.lines[key].at_speed == pytest.approx(beta[j], abs=1e-10)
    assert fit.ssr == pytest.approx(float(ssr[0]), rel=1e-10)
    # textbook interval of a_g: t(0.975, 30) * s * sqrt([(X'X)^-1]_gg); t(0.975, 30) = 2.042 (printed tables)
    s = math.sqrt(ssr[0] / 30)
    half = 2.042 * s * math.sqrt(np.linalg.inv(X.T @ X)[3, 3])  # group (4, "GM") is column 3
    ln = fit.lines[(4, "GM")]
    assert ln.ci_high - ln.at_speed == pytest.approx(half, rel=2e-4)  # printed t to 4 s.f.
    # F = ((SSR_pooled - SSR_separate) / (8 - 2)) / (SSR_separate / (40 - 16))
    sse = 0.0
    for key in keys:
        sel = [k == key for k in g]
        xs, ys = obs["speed_kmh"].to_numpy()[sel], y[sel]
        b, a = np.polyfit(xs, ys, 1)
        sse += float(np.sum((ys - a - b * xs) ** 2))
    f_hand = ((ssr[0] - sse) / 6) / (sse / 24)
    chk = pooling_check_from_observations(obs)
    assert (chk.equal_slopes.df_num, chk.equal_slopes.df_den) == (6, 24)
    assert chk.equal_slopes.f == pytest.approx(f_hand, rel=1e-9)
    assert chk.equal_slopes.p_value == pytest.approx(fdist.sf(f_hand, 6, 24), rel=1e-9)


def test_pooled_interval_covers_the_truth_at_the_nominal_rate():
    """400 seeds; coverage of the 95 % interval at 110 km/h at site 4 (three runs, 10 km/h of
    extrapolation) and of the GM slope. A correct interval covers with probability 0.95, so the
    count of hits is Binomial(400, 0.95): sd = 4.4 hits (1.1 %). We accept the central 99.8 % of
    that law (binom.ppf 0.001 and 0.999: 367-392 hits, i.e. 0.9175-0.98), so a correct interval
    fails one check in 500. An interval that ignored the intercept-slope covariance, or used z
    instead of t(30), or the per-site 1-dof variance, lands well outside (checked below)."""
    n_seeds = 400
    lo_ok, hi_ok = binom.ppf(0.001, n_seeds, 0.95) / n_seeds, binom.ppf(0.999, n_seeds, 0.95) / n_seeds
    rng = np.random.default_rng(20261216)
    hits = {"gm4": 0, "aq4": 0, "slope": 0, "naive": 0}
    est = []
    narrower, finite = 0, 0
    t30 = student.ppf(0.975, 30)
    for _ in range(n_seeds):
        obs = synthetic_obs(rng)
        fit = pooled_regression(obs)
        gm4, aq4 = fit.lines[(4, "GM")], fit.lines[(4, "AQMH 4228")]
        hits["gm4"] += gm4.ci_low <= TRUE_AT_110[(4, "GM")] <= gm4.ci_high
        hits["aq4"] += aq4.ci_low <= TRUE_AT_110[(4, "AQMH 4228")] <= aq4.ci_high
        hits["slope"] += abs(gm4.slope - TRUE_SLOPE["GM"]) <= t30 * gm4.slope_se
        # a wrong interval: ignore the slope's uncertainty (the intercept's SE at the site's mean speed)
        o4 = obs.filter((pl.col("site") == 4) & (pl.col("vehicle_class") == "GM"))
        naive_half = t30 * fit.residual_sd / math.sqrt(o4.height)
        hits["naive"] += abs(gm4.at_speed - TRUE_AT_110[(4, "GM")]) <= naive_half
        est.append(gm4.at_speed)
        per_site = speed_regression(o4["speed_kmh"].to_numpy(), o4["displacement_mm"].to_numpy())
        finite += math.isfinite(gm4.ci_low) and math.isfinite(gm4.ci_high)
        narrower += (gm4.ci_high - gm4.ci_low) < (per_site.ci_high - per_site.ci_low)
    for k in ("gm4", "aq4", "slope"):
        assert lo_ok <= hits[k] / n_seeds <= hi_ok, (k, hits[k])
    assert hits["naive"] / n_seeds < lo_ok  # the check has power against a too-narrow interval
    # unbiased: the mean estimate within 4 standard errors of the mean of the truth
    assert abs(np.mean(est) - TRUE_AT_110[(4, "GM")]) < 4 * np.std(est) / math.sqrt(n_seeds)
    # the three-run site: always finite; narrower than the per-site (1 dof) interval unless that
    # one's residual SD happens to be tiny (P(chi2_1 < (pooled/per-site width)^2) ~ 5 %), so >= 90 %
    assert finite == n_seeds
    assert narrower / n_seeds >= 0.90


def test_three_run_site_interval_finite_and_narrower_on_the_measured_table(cat):
    pooled = site_statistics(cat).filter(pl.col("site") == 4)
    per_site = site_statistics(cat, model="per-site").filter(pl.col("site") == 4)
    for p, q in zip(pooled.iter_rows(named=True), per_site.iter_rows(named=True), strict=True):
        assert p["vehicle_class"] == q["vehicle_class"] and p["n_runs"] == 3
        assert p["ci95_low_mm"] > 0 and math.isfinite(p["ci95_high_mm"])  # no negative displacement
        assert (p["ci95_high_mm"] - p["ci95_low_mm"]) < (q["ci95_high_mm"] - q["ci95_low_mm"])
        assert p["extrapolated"] and q["extrapolated"]


def test_pooled_measured_table_against_issue_12(cat):
    """Issue 12 quotes GM at site 4 about 2.0 mm [1.5, 2.6] and AQMH 4228 about 1.3 mm
    [0.7, 1.8], from 73 run-level observations with 55 residual dof; printed to 0.1 mm, so we
    allow the rounding, 0.05 mm."""
    s = site_statistics(cat)
    assert s["n"].sum() == 73 and set(s["df_resid"].to_list()) == {55}
    for cls, (at, lo, hi) in {"GM": (2.0, 1.5, 2.6), "AQMH 4228": (1.3, 0.7, 1.8)}.items():
        r = s.filter((pl.col("site") == 4) & (pl.col("vehicle_class") == cls)).row(0, named=True)
        assert abs(r["at_speed_mm"] - at) <= 0.05 and abs(r["ci95_low_mm"] - lo) <= 0.05, r
        assert abs(r["ci95_high_mm"] - hi) <= 0.05, r


# Table 4.3 against the pooled estimates (docs/stats.md): within 0.2 mm (same tolerance as the
# per-site check) in five cells; three differ, and the thesis's site 2 AQMH 4228 value (2.8 mm)
# falls outside the pooled interval, which uses the shared residual SD (0.39 mm) where site 2's
# own scatter is larger (two passes, see test_site_2_passes_differ).
POOLED_REPRODUCED = [(1, "GM"), (2, "GM"), (3, "GM"), (3, "AQMH 4228"), (4, "AQMH 4228")]
POOLED_DIFFERING = [(1, "AQMH 4228", +1, True), (2, "AQMH 4228", -1, False), (4, "GM", +1, True)]


@pytest.fixture(scope="module")
def pooled_comparison(cat):
    return compare_with_table_4_3(site_statistics(cat), cat)


@pytest.mark.parametrize("site, cls", POOLED_REPRODUCED)
def test_table_4_3_pooled_reproduced(pooled_comparison, site, cls):
    r = pooled_comparison.filter((pl.col("site") == site) & (pl.col("vehicle_class") == cls)).row(0, named=True)
    assert abs(r["diff_mm"]) <= 0.2 and r["table_in_ci"], r


@pytest.mark.parametrize("site, cls, sign, inside", POOLED_DIFFERING)
def test_table_4_3_pooled_differing(pooled_comparison, site, cls, sign, inside):
    r = pooled_comparison.filter((pl.col("site") == site) & (pl.col("vehicle_class") == cls)).row(0, named=True)
    assert abs(r["diff_mm"]) > 0.2 and np.sign(r["diff_mm"]) == sign and r["table_in_ci"] == inside, r


def test_equal_slopes_test_rejects_a_site_with_another_slope():
    """Power: give site 2's GM a slope of 0.10 mm per km/h instead of 0.035 (a 0.65 mm change
    over 100-130 km/h, twice the noise): the F test must reject at 0.1 %; on the true model it
    must not reject in the same seed (p above 0.01)."""
    rng = np.random.default_rng(11)
    obs = synthetic_obs(rng, sigma=0.15)
    bent = obs.with_columns(
        pl.when((pl.col("site") == 2) & (pl.col("vehicle_class") == "GM"))
        .then(pl.col("displacement_mm") + 0.065 * (pl.col("speed_kmh") - 110))
        .otherwise(pl.col("displacement_mm")).alias("displacement_mm"))
    good, bad = pooling_check_from_observations(obs), pooling_check_from_observations(bent)
    assert good.equal_slopes.p_value > 0.01
    assert bad.equal_slopes.p_value < 1e-3 and bad.by_class["GM"].p_value < 1e-3


def test_one_speed_group_borrows_its_class_slope():
    # a site with two runs both at 90 km/h: per-site has no estimate at 110; pooled does (extrapolated)
    obs = synthetic_obs(None).filter(~((pl.col("site") == 4) & (pl.col("speed_kmh") == 100)))
    fit = pooled_regression(obs)
    ln = fit.lines[(4, "GM")]
    assert ln.n_speeds == 1 and ln.extrapolated and ln.at_speed == pytest.approx(2.0, abs=1e-10)
    assert speed_regression([90, 90], [1.0, 1.1]).method == "one speed only (no estimate)"


def test_row_band_equals_the_regression_band():
    # the band from (estimate, slope, SEs, covariance) is the textbook per-site band
    s = site_statistics(pl.DataFrame({"site": [1] * 5, "vehicle_class": ["GM"] * 5, "speed_kmh": X,
                                      "displacement_mm": Y, "run": range(5)}), model="per-site")
    r = s.row(0, named=True)
    grid = np.array([80.0, 110.0, 135.0])
    yhat, lo, hi = row_band(r, grid)
    ry, rlo, rhi = speed_regression(X, Y).band(grid)
    np.testing.assert_allclose([yhat, lo, hi], [ry, rlo, rhi], rtol=1e-12)


def test_pooling_check_and_residual_figures(cat):
    chk = pooling_check(cat)
    fig = pooling_check_figure(chk)
    ax1 = fig.axes[0]
    drawn = np.concatenate([ln.get_ydata() for ln in ax1.get_lines() if ln.get_label().startswith("site")])
    np.testing.assert_allclose(np.sort(drawn), np.sort(chk.residuals["residual_mm"].to_numpy()), atol=1e-12)
    assert "F(10, 45)" in fig.get_suptitle()
    # a panel with a stats row draws that row's line: the site's intercept with the class slope
    rows = {r["vehicle_class"]: r for r in site_statistics(cat).filter(pl.col("site") == 4).iter_rows(named=True)}
    obs = observations(cat.peak_displacements.drop("_line"), unit="run").filter(pl.col("site") == 4)
    gm = rows["GM"]
    f2 = speed_displacement_figure(obs.filter(pl.col("vehicle_class") == "GM"), site=4, vehicle_class="GM",
                                   stats_row=gm)
    line = next(ln for ln in f2.axes[0].get_lines() if ln.get_label().startswith("pooled model"))
    xd, yd = line.get_data()
    np.testing.assert_allclose(yd, gm["at_speed_mm"] + gm["slope_mm_per_kmh"] * (np.asarray(xd) - 110), rtol=1e-12)
    # residuals at the site about the row lines are the pooled model's residuals
    res = site_residuals(obs, rows)
    ref = chk.residuals.filter(pl.col("site") == 4)
    np.testing.assert_allclose(np.sort(res["residual_mm"].to_numpy()), np.sort(ref["residual_mm"].to_numpy()),
                               atol=1e-12)


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_report_section_states_the_pooling(cat):
    sec = stats_section(4, site_stats(cat, 4))
    assert "pooled linear model" in sec.paragraphs[0] and "F(10, 45)" in sec.paragraphs[0]
    assert len(sec.tables) == 2 and any("outside the measured speeds" in n for n in sec.notes)
    assert len(sec.images) == 4  # GM, AQMH 4228, AQMH 4247 and the residuals


def test_bad_model_name():
    with pytest.raises(ParameterError, match="model must be one of"):
        site_statistics(SMALL, model="mixed")

"""Tests of trackaccel.fit: the root finder and combination rule against analytic functions, and
the fit through the real model (synthetic site of known stiffness, no-match case, TOML round trip).
"""

from __future__ import annotations

import json
import math

import numpy as np
import polars as pl
import pytest
from click.testing import CliRunner

from trackaccel import fit as F
from trackaccel.errors import ModelError, ParameterError

EI_RAIL = 3.19e6  # [N m^2], thesis 4.11.1
SPACING = 0.66  # [m]
P_WHEEL = 100e3  # [N]


def winkler_peak_mm(kb: float) -> float:
    """Winkler beam static deflection w0 = P beta / (2 k), k = kb / spacing [N/m^2].

    An analytic, strictly decreasing w(kb) ~ kb^-3/4 standing in for the model.
    """
    k = kb / SPACING
    beta = (k / (4 * EI_RAIL)) ** 0.25
    return 1e3 * P_WHEEL * beta / (2 * k)


def _cached(fn, label="analytic"):
    return F.CachedPeak(lambda kbs: [fn(k) for k in kbs], label)


# ---------------------------------------------------------------------------------------------
# root finder and combination on analytic functions (fast)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kb_true", [8e6, 17e6, 35e6, 43e6, 150e6])
def test_solve_recovers_analytic_root(kb_true):
    target = winkler_peak_mm(kb_true)
    peak = _cached(winkler_peak_mm)
    fit = F.fit_vehicle(peak, F.Target("gm", target), xtol=1e-4)
    # brentq stops when the bracket on ln kb is below xtol -> relative error below ~xtol
    assert abs(fit.kb_n_per_m / kb_true - 1) < 2e-4
    assert fit.model_mm_at_fit == pytest.approx(target, rel=2e-4)
    # the grid (5) plus a handful of Brent steps: the cache makes the grid ends free
    assert fit.model_runs <= 5 + 15


def test_ci_ends_map_in_reverse_order():
    kb_true = 30e6
    t = winkler_peak_mm(kb_true)
    lo_mm, hi_mm = 0.9 * t, 1.1 * t
    fit = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", t, (lo_mm, hi_mm)), xtol=1e-5)
    a, b = fit.kb_ci95_n_per_m
    # w ~ kb^-3/4 exactly for this function -> kb = kb_true * (w / t)^(-4/3)
    assert a == pytest.approx(kb_true * 1.1 ** (-4 / 3), rel=1e-4)
    assert b == pytest.approx(kb_true * 0.9 ** (-4 / 3), rel=1e-4)
    assert a < fit.kb_n_per_m < b
    assert fit.clipped == ()


def test_ci_end_outside_range_is_clipped_not_fatal():
    t = winkler_peak_mm(30e6)
    fit = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", t, (-1.0, 100.0)))
    assert fit.kb_ci95_n_per_m == (F.KB_RANGE_N_PER_M[0], F.KB_RANGE_N_PER_M[1])
    assert set(fit.clipped) == {"low", "high"}


def test_no_match_is_one_line_model_error():
    peak = _cached(winkler_peak_mm, "site 9, gm")
    too_big = winkler_peak_mm(F.KB_RANGE_N_PER_M[0]) * 1.5
    with pytest.raises(ModelError) as err:
        F.fit_vehicle(peak, F.Target("gm", too_big))
    msg = str(err.value)
    assert "\n" not in msg and "no ballast stiffness" in msg and "site 9, gm" in msg


def test_non_monotone_model_is_refused():
    def bumpy(kb):
        return winkler_peak_mm(kb) * (1 + 0.8 * math.sin(kb / 10e6))

    with pytest.raises(ModelError, match="not decreasing"):
        F.fit_vehicle(_cached(bumpy), F.Target("gm", 1.0), n_grid=9)


def test_combine_equal_weights_is_geometric_mean():
    a = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("gm", winkler_peak_mm(20e6)))
    b = F.fit_vehicle(_cached(winkler_peak_mm), F.Target("aqmh4228", winkler_peak_mm(45e6)))
    kb, ci, rule = F.combine_log_kb([a, b])
    assert kb == pytest.approx(math.sqrt(a.kb_n_per_m * b.kb_n_per_m), rel=1e-12)
    assert "equal" in rule
    assert ci is None  # no statistical interval from targets without one


def test_combine_weights_by_interval_and_birge_inflates():
    def vf(kb, lo, hi):
        return F.VehicleFit("gm", 1.0, None, kb, (lo, hi), 1.0, [], [], 0)

    # two consistent fits, the second 4x as precise in ln kb -> weight 16x
    s1, s2 = 0.2, 0.05
    f1 = vf(30e6, 30e6 * math.exp(-1.96 * s1), 30e6 * math.exp(1.96 * s1))
    f2 = vf(31e6, 31e6 * math.exp(-1.96 * s2), 31e6 * math.exp(1.96 * s2))
    kb, ci, _ = F.combine_log_kb([f1, f2])
    w1, w2 = 1 / s1**2, 1 / s2**2
    expect = math.exp((w1 * math.log(30e6) + w2 * math.log(31e6)) / (w1 + w2))
    assert kb == pytest.approx(expect, rel=1e-12)
    se = math.sqrt(1 / (w1 + w2))  # consistent: chi2 < 1, no inflation
    assert math.log(ci[1] / kb) == pytest.approx(1.96 * se, rel=1e-9)
    # strongly inconsistent fits: interval is widened by the Birge ratio
    g1 = vf(15e6, 15e6 * math.exp(-1.96 * s2), 15e6 * math.exp(1.96 * s2))
    g2 = vf(60e6, 60e6 * math.exp(-1.96 * s2), 60e6 * math.exp(1.96 * s2))
    kb2, ci2, _ = F.combine_log_kb([g1, g2])
    assert kb2 == pytest.approx(30e6, rel=1e-12)
    half = math.log(ci2[1] / kb2) / 1.96
    chi2 = 2 * (math.log(2) / s2) ** 2
    assert half == pytest.approx(math.sqrt(1 / (2 / s2**2)) * math.sqrt(chi2), rel=1e-9)


@pytest.mark.parametrize("bad", ["5e6", "a:b", "200e6:5e6", "0:1e6", "1e6:inf"])
def test_kb_range_parse_errors(bad):
    with pytest.raises(ParameterError):
        F.parse_kb_range(bad)


def test_table43_targets_are_the_thesis_values():
    t = F.load_targets(2, ("gm", "aqmh4228"), source="table4.3")
    assert [x.mm for x in t] == [3.3, 2.8]  # Table 4.3, site 2
    assert all(x.ci95_mm is None for x in t)


def test_measured_targets_have_intervals_around_the_estimate():
    for site in (1, 2, 3, 4):
        for model in ("pooled", "per-site"):
            for t in F.load_targets(site, stats_model=model):
                lo, hi = t.ci95_mm
                assert lo < t.mm < hi
                assert t.n and t.n >= 3
                assert f"({model} model)" in t.source


def test_site4_targets_are_the_pooled_statistics_by_default():
    from trackaccel.catalog import load_catalog
    from trackaccel.stats import site_statistics

    cat = load_catalog()
    for model in ("pooled", "per-site"):
        rows = site_statistics(cat, model=model).filter(pl.col("site") == 4)
        want = {F._vehicle_key(r["vehicle_class"]): r for r in rows.iter_rows(named=True)}
        got = F.load_targets(4, stats_model=model) if model == "per-site" else F.load_targets(4)
        for t in got:
            r = want[t.vehicle]
            assert t.mm == r["at_speed_mm"] and t.ci95_mm == (r["ci95_low_mm"], r["ci95_high_mm"])
    pooled = {t.vehicle: t for t in F.load_targets(4)}
    per_site = {t.vehicle: t for t in F.load_targets(4, stats_model="per-site")}
    # the pooled interval is a displacement (positive) and narrower; the per-site GM one is not
    for v in ("gm", "aqmh4228"):
        assert pooled[v].ci95_mm[0] > 0
        assert np.diff(pooled[v].ci95_mm)[0] < np.diff(per_site[v].ci95_mm)[0]
    assert per_site["gm"].ci95_mm[0] < 0


def test_site4_fit_interval_with_pooled_targets_is_not_clipped():
    """Through the fit logic with an analytic stand-in for the model (Winkler beam, 0.37-5.8 mm
    over 5-200 MN/m): the pooled site 4 targets (GM about 2.0 [1.5, 2.6] mm, AQMH 4228 about 1.3
    [0.7, 1.8] mm) lie inside what the model spans, so neither end of either vehicle's stiffness
    interval is clipped; the per-site targets (GM [-7.9, 12.0] mm) are clipped at both range ends."""
    kw = {"source": "measured", "executor": "serial", "peak_fn": lambda p: winkler_peak_mm(p.track.kb)}
    pooled = F.fit_site(4, **kw)
    per_site = F.fit_site(4, stats_model="per-site", **kw)
    assert pooled.parameters["stats_model"] == "pooled" and per_site.parameters["stats_model"] == "per-site"
    for v in pooled.vehicles:
        assert v.clipped == (), v
        lo, hi = v.kb_ci95_n_per_m
        # Winkler: w ~ kb^-3/4 exactly, so kb(w) = kb(w_target) * (w_target / w)^(4/3)
        assert lo == pytest.approx(v.kb_n_per_m * (v.target_mm / v.target_ci95_mm[1]) ** (4 / 3), rel=5e-3)
        assert hi == pytest.approx(v.kb_n_per_m * (v.target_mm / v.target_ci95_mm[0]) ** (4 / 3), rel=5e-3)
    gm = next(v for v in per_site.vehicles if v.vehicle == "gm")
    assert set(gm.clipped) == {"low", "high"}
    lo_p, hi_p = pooled.kb_ci95_n_per_m
    lo_s, hi_s = per_site.kb_ci95_n_per_m
    assert hi_p / lo_p < hi_s / lo_s  # the pooled stiffness interval is the narrower
    with pytest.raises(ParameterError, match="stats model"):
        F.fit_site(4, stats_model="mixed", **kw)


# ---------------------------------------------------------------------------------------------
# through the real model, on a shortened track (13 sleepers, defect at 7.2 bays) to stay fast
# ---------------------------------------------------------------------------------------------


def short_base():
    from trackaccel.model.params import ModelParams

    return ModelParams().replace(track__n_sleepers=13, defect__centre_bay=7.2, run__start_bay=1.0, run__end_bay=9.0)


def model_mm(site: int, vehicle: str, kb: float) -> float:
    return F.peak_displacement_mm(F.site_params(site, vehicle, 110.0, kb, short_base()))


@pytest.fixture(scope="module")
def synthetic_fit():
    """A synthetic site 2 of known stiffness: targets generated by the model at kb = 28 MN/m,
    the GM target's interval from the model at kb x 1.3 and kb / 1.3."""
    kb_true = 28e6
    targets = [
        F.Target("gm", model_mm(2, "gm", kb_true), (model_mm(2, "gm", kb_true * 1.3), model_mm(2, "gm", kb_true / 1.3))),
        F.Target("aqmh4228", model_mm(2, "aqmh4228", kb_true)),
    ]
    res = F.fit_site(2, targets=targets, base_params=short_base(), executor="serial", n_grid=4, xtol=1e-3)
    return kb_true, targets, res


def test_synthetic_site_recovers_known_stiffness(synthetic_fit):
    kb_true, targets, res = synthetic_fit
    # issue 4: within 5%. The model is deterministic, so the error is the root finder's alone:
    # xtol = 1e-3 on ln kb bounds it by ~0.1%; 0.5% leaves room for Brent's last step.
    assert abs(res.kb_n_per_m / kb_true - 1) < 0.05
    for v in res.vehicles:
        assert abs(v.kb_n_per_m / kb_true - 1) < 5e-3, v
        assert v.model_mm_at_fit == pytest.approx(v.target_mm, rel=5e-3)
        # the model is monotone on the grid (checked by the fit) and the grid spans the target
        assert np.all(np.diff(v.grid_mm) < 0)
    gm = next(v for v in res.vehicles if v.vehicle == "gm")
    lo, hi = gm.kb_ci95_n_per_m
    assert lo == pytest.approx(kb_true / 1.3, rel=5e-3)
    assert hi == pytest.approx(kb_true * 1.3, rel=5e-3)
    assert res.model_runs == sum(v.model_runs for v in res.vehicles)
    assert res.params.track.kb == res.kb_n_per_m and res.params.defect.name == "site2"


def test_no_stiffness_in_range_matches(tmp_path):
    # 40 mm of sleeper displacement is beyond anything 5-200 MN/m ballast gives under a GM bogie
    with pytest.raises(ModelError) as err:
        F.fit_site(1, ("gm",), targets=[F.Target("gm", 40.0)], base_params=short_base(), executor="serial", n_grid=2)
    msg = str(err.value)
    assert "\n" not in msg and "site 1, gm" in msg and "40 mm" in msg and "no ballast stiffness" in msg


def test_fit_toml_round_trip_into_the_model(synthetic_fit, tmp_path):
    from trackaccel.io.params import load_params
    from trackaccel.model.params import vehicle_preset
    from trackaccel.model.simulate import simulate

    kb_true, targets, res = synthetic_fit
    path = F.write_fit_toml(res, tmp_path / "site2.toml")
    back = load_params(path)
    assert back == res.params  # every section survives TOML exactly
    # the fitted file reproduces the AQMH 4228 target when run as it is (its vehicle section is
    # AQMH 4228 at 110 km/h); combined kb is within 0.5% of kb_true so is the displacement
    run = simulate(back.replace(vehicle=vehicle_preset("aqmh4228")), energy=False)
    aq = next(t for t in targets if t.vehicle == "aqmh4228")
    assert run.peak_sleeper_displacement_mm == pytest.approx(aq.mm, rel=5e-3)
    import tomllib

    doc = tomllib.loads(path.read_text())
    assert doc["fit"]["site"] == 2 and doc["fit"]["kb_n_per_m"] == pytest.approx(res.kb_n_per_m)
    assert "provenance" in doc


def test_cli_fit_json_keys_and_out(tmp_path):
    from trackaccel.cli import main
    from trackaccel.io.params import save_params

    base = save_params(short_base(), tmp_path / "short.toml")
    out = tmp_path / "fit3.toml"
    r = CliRunner().invoke(main, ["fit", "--site", "3", "--vehicle", "aqmh4228", "--grid", "3", "--base", str(base),
                                  "--executor", "serial", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for key in ("site", "kb_n_per_m", "kb_ci95_n_per_m", "target_mm", "model_runs"):
        assert key in d
    assert d["site"] == 3
    lo, hi = d["kb_ci95_n_per_m"]
    assert lo < d["kb_n_per_m"] < hi
    assert d["target_mm"]["aqmh4228"] > 0
    assert out.is_file()
    from trackaccel.io.params import load_params

    fitted = load_params(out)
    assert fitted.track.kb == pytest.approx(d["kb_n_per_m"]) and fitted.track.n_sleepers == 13
    assert fitted.defect.name == "none"  # site 3 is the machine-ground control


def test_cli_fit_no_match_is_one_line_exit_2(tmp_path):
    from trackaccel.cli import main

    # a results table whose displacements no physical stiffness reaches
    table = tmp_path / "results.csv"
    rows = ["run,site,speed_kmh,vehicle,displacement_mm"]
    for i, v in enumerate((60, 80, 100, 120, 130)):
        rows.append(f"{200 + i},4,{v},4228,{30 + 0.01 * v}")
    table.write_text("\n".join(rows) + "\n")
    from trackaccel.io.params import save_params

    base = save_params(short_base(), tmp_path / "short.toml")
    r = CliRunner().invoke(main, ["fit", "--site", "4", "--vehicle", "aqmh4228", "--source", str(table),
                                  "--base", str(base), "--grid", "2", "--executor", "serial"])
    assert r.exit_code == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "no ballast stiffness" in err and "Traceback" not in r.output


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_fit_toml_runs_in_trackaccel_simulate(synthetic_fit, tmp_path):
    from trackaccel.cli import main

    kb_true, targets, res = synthetic_fit
    path = F.write_fit_toml(res, tmp_path / "site2.toml")
    r = CliRunner().invoke(main, ["simulate", "--params", str(path), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["kb_n_per_m"] == pytest.approx(res.kb_n_per_m, rel=1e-12)
    assert d["defect"] == "site2" and d["vehicle"] == "aqmh4228" and d["speed_kmh"] == 110.0
    aq = next(t for t in targets if t.vehicle == "aqmh4228")
    assert d["peak_sleeper_displacement_mm"] == pytest.approx(aq.mm, rel=5e-3)


def test_fit_and_write(tmp_path):
    import tomllib

    res, files = F.fit_and_write(2, tmp_path, vehicles=("aqmh4228",), source="table4.3", base_params=short_base(),
                                 executor="serial", n_grid=3)
    assert [p.name for p in files] == ["site2.toml", "site2.json"]
    doc = tomllib.loads(files[0].read_text())
    assert doc["track"]["kb"] == pytest.approx(res.kb_n_per_m) and doc["defect"]["name"] == "site2"
    d = json.loads(files[1].read_text())
    assert d["target_mm"] == {"aqmh4228": 2.8} and d["kb_ci95_n_per_m"] is None  # Table 4.3: no interval


def test_vehicle_parallel_fit_equals_serial(synthetic_fit):
    from trackaccel.executor import get_executor

    kb_true, targets, res = synthetic_fit
    with get_executor("local", workers=2) as ex:
        par = F.fit_site(2, targets=targets, base_params=short_base(), executor=ex, n_grid=4, xtol=1e-3)
    # the same runs in another process: identical numbers, whichever executor ran them
    assert par.kb_n_per_m == res.kb_n_per_m
    assert [v.kb_ci95_n_per_m for v in par.vehicles] == [v.kb_ci95_n_per_m for v in res.vehicles]
    assert par.model_runs == res.model_runs


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--kb-range", "200e6:5e6"], "kb range"),
        (["--kb-range", "5e6"], "--kb-range must be LO:HI"),
        (["--xtol", "0"], "xtol"),
        (["--source", "{tmp}/nothere.parquet"], "nothere.parquet: results table not found"),
        (["--base", "{tmp}/nobase.toml"], "nobase.toml: parameter file not found"),
        (["--source", "table4.3", "--reference-speed", "100"], "110 km/h only"),
    ],
)
def test_cli_fit_bad_input_one_line(tmp_path, args, needle):
    from trackaccel.cli import main

    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = CliRunner().invoke(main, ["fit", "--site", "2", "--executor", "serial", *args])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and needle in err, err


def test_fit_evaluation_matches_the_default_scheme():
    """The fit's cheap evaluation (Newmark at 2e-4 s, no histories) against the model's default
    explicit scheme on the full track, site 1 weld, AQMH 4228 at 110 km/h: the issue 12 bound on
    peaks is 0.5 % against RK45, and the explicit default is within 0.025 % of RK45 on the peak
    sleeper displacement (docs/model.md), so 0.4 % here keeps the cheap one inside 0.5 % of RK45
    (measured: -0.14 %). The peak displacement is quasi-static dominated, so a 10x larger step
    moves it little; a broken step (e.g. dt 2e-3 s) moves it by percent."""
    p = F.site_params(1, "aqmh4228", 110.0, 35e6)
    cheap = F.peak_displacement_mm(p)
    default = F.peak_displacement_mm(p, evaluation="default")
    assert abs(cheap / default - 1) < 4e-3, (cheap, default)
    assert 1.0 < default < 1.6  # sanity: Table 4.3 site 1, AQMH 4228: 1.3 mm
    with pytest.raises(ParameterError, match="evaluation"):
        F.peak_displacement_mm(p, evaluation="rk4")
    with pytest.raises(ParameterError, match="evaluation"):
        F.fit_site(1, ("gm",), targets=[F.Target("gm", 1.0)], executor="serial", evaluation="rk4")

"""The sections of a site report, built from the catalog and the typed inputs.

Each ``*_section`` function is pure: inputs in, a :class:`~trackaccel.report.document.Section`
out (figures rendered to PNG). Column headers carry units; every table says where its numbers
came from.

References
----------
Thesis sections 4.1-4.8 (sites, log, calibration, Table 4.2), 4.9-4.10 (displacement, result
tables, Table 4.3), 4.11.4-4.11.6 (stiffness, damping), chapter 6 (energy, settlement).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl

from trackaccel.report.document import Image, Section, Table, display_path, figure_image, png_image
from trackaccel.report.inputs import DampingEstimate, RunResult, SiteStats, ToneCalibration
from trackaccel.signal.calibrate import GAIN


def _rows(df: pl.DataFrame) -> list[dict[str, Any]]:
    return list(df.iter_rows(named=True))


def tests_for_site(catalog: Any, site: int) -> list[int]:
    """Test days with runs at ``site``, in order."""
    df = catalog.runs.filter(pl.col("site") == site)
    return sorted({int(t) for t in df["test"].to_list()})


# ----------------------------------------------------------------------------------------------
# site and test day
# ----------------------------------------------------------------------------------------------
def site_section(site: int, catalog: Any) -> Section:
    """Site, test days, tape, runs with channels and transducer positions, and the consists."""
    cat_runs = display_path(catalog.file("runs"))
    tests = tests_for_site(catalog, site)
    days = catalog.test_days.filter(pl.col("test").is_in(tests)).sort("test")
    day_rows = []
    for d in _rows(days):
        n_here = catalog.runs.filter((pl.col("site") == site) & (pl.col("test") == d["test"])).height
        day_rows.append((d["test"], d["date"], d["tape"], d["calibration_run"], f"{d['first_run']}-{d['last_run']}",
                         n_here, str(d["sites"]).replace("|", ", ")))
    runs = catalog.runs.filter(pl.col("site") == site).sort("run")
    run_rows = []
    for r in _rows(runs):
        run_rows.append((
            r["run"], r["date"], r["tape"], r["tape_count"], r["speed_kmh"],
            r["channel15_position"], r["channel16_position"],
            "calibration" if r["is_calibration"] else ("digitised" if r["in_digitised_listing"] else "logged"),
            r.get("flag") or "",
        ))
    tables = [
        Table(
            ("test", "date [ISO]", "tape", "calibration run", "runs of the day", "runs at this site", "sites that day"),
            tuple(day_rows), caption="Test days at this site",
            source=display_path(catalog.file("test_days")),
        ),
        Table(
            ("run", "date [ISO]", "tape", "tape count [-]", "speed [km/h]", "channel 15 (A1) position",
             "channel 16 (A2) position", "kind", "flag"),
            tuple(run_rows), caption="Runs logged at this site, with the transducer position of each tape channel",
            source=f"{cat_runs} (speeds as logged, 'estimated' in the thesis)",
        ),
    ]
    for t in tests:
        try:
            cons = catalog.consist_for_test(t)
        except Exception:  # noqa: BLE001 - a test without a consist is shown without one
            continue
        rows = tuple(
            (c["position"], c["vehicle_id"], c.get("stats_class") or c["vehicle_class"], c["total_mass_t"], c["axle_load_t"],
             c.get("note") or "")
            for c in _rows(cons)
        )
        tables.append(Table(("position", "vehicle", "class", "total mass [t]", "axle load [t]", "note"), rows,
                            caption=f"Test {t} consist, in running order", source=display_path(catalog.file("consists"))))
    n_cal = int(runs.filter(pl.col("is_calibration")).height)
    n_dig = int(runs.filter(pl.col("in_digitised_listing")).height)
    paras = (
        f"Site {site}: {runs.height} runs logged over {len(tests)} test day(s) "
        f"({', '.join(str(d[1]) for d in day_rows)}); {n_cal} calibration run(s) and {n_dig} run(s) digitised "
        "in the thesis's listing.",
        "Accelerometer A1 is recorded on tape channel 15 and A2 on channel 16; the positions are as logged "
        "(site prefix S1-S4 and location).",
    )
    return Section("site", f"Site {site} and test days", paras, tuple(tables))


# ----------------------------------------------------------------------------------------------
# calibration
# ----------------------------------------------------------------------------------------------
def calibration_section(site: int, catalog: Any, calibrations: Sequence[ToneCalibration]) -> Section:
    """Each tone with its detected peaks, the factor per channel and test day, its quality and spread."""
    from trackaccel.report.figures import tone_figure

    thesis = {int(r["test"]): r for r in _rows(catalog.calibration)}
    cals = sorted(calibrations, key=lambda c: (c.test, c.channel or 0, c.origin))
    factors = [c.factor for c in cals if c.quality != "failed" and math.isfinite(c.factor)]
    mean_f = float(np.mean(factors)) if factors else math.nan
    rows = []
    notes = []
    images: list[Image] = []
    for c in cals:
        th = thesis.get(c.test)
        th_f = float(th["calibration_factor"]) if th else None
        vs_th = 100.0 * (c.factor / th_f - 1.0) if th_f else None
        vs_mean = 100.0 * (c.factor / mean_f - 1.0) if len(factors) > 1 and math.isfinite(mean_f) else None
        rows.append((
            c.test, c.date, c.run, c.channel, c.origin, c.positive_peak_v, c.negative_peak_v,
            c.params.get("printed_difference_v", c.difference_v),
            c.tone_frequency_hz, c.gain, c.accelerometer_factor, c.factor, th_f, vs_th, c.nominal_factor,
            c.factor / c.nominal_factor if c.nominal_factor else None, vs_mean, c.quality,
            "; ".join(c.reasons),
        ))
        if c.quality != "ok":
            notes.append(f"Test {c.test} run {c.run} channel {c.channel}: {c.quality}: {'; '.join(c.reasons) or 'see table'}")
        if c.samples is not None and c.fs:
            images.append(figure_image(
                tone_figure(c),
                f"Run {c.run} (test {c.test}, {c.date}), channel {c.channel}: the +-1.414 V tone with every "
                f"detected positive and negative peak [V against s]; source {c.source}",
            ))
        elif c.figure:
            img = png_image(c.figure, f"Run {c.run} (test {c.test}, {c.date}): the tone with the detected positive "
                                      f"and negative peaks [V against s], as the {c.origin} drew it; source "
                                      f"{display_path(c.figure)}")
            if img is not None:
                images.append(img)
    missing = [t for t in tests_for_site(catalog, site) if not any(c.test == t for c in cals)]
    for t in missing:
        notes.append(f"Test {t}: no calibration available (no tone record and no Table 4.2 row).")
    gains = sorted({c.gain for c in cals if c.gain is not None})
    gain_txt = ("an amplifier gain of " + " / ".join(f"{g:g}" for g in gains)) if gains else "the amplifier gain"
    paras = [
        f"Factor = gain x 2 x 1.414 / (Vpos - Vneg) x accelerometer factor [m/s^2 per V] (thesis 4.8), with "
        f"{gain_txt} and the accelerometer factor each calibration recorded (column 'gain [-]'). 'Nominal' is "
        "gain x accelerometer factor, the factor a lossless tape would give (the tone replayed at +-1.414 V); "
        "factor/nominal is therefore the inverse of the tape's replay gain.",
    ]
    if len(factors) > 1:
        cv = 100.0 * float(np.std(factors, ddof=1) / np.mean(factors))
        paras.append(
            f"Spread over the {len(factors)} factors of this site: {min(factors):.1f} to {max(factors):.1f} "
            f"m/s^2 per V, mean {mean_f:.1f}, coefficient of variation {cv:.2f} %."
        )
    srcs = sorted({c.source for c in cals if c.source})
    table = Table(
        ("test", "date [ISO]", "run", "channel", "from", "Vpos [V]", "Vneg [V]", "difference [V]", "tone [Hz]",
         "gain [-]", "accelerometer factor [-]", "factor [m/s^2 per V]", "Table 4.2 factor [m/s^2 per V]",
         "vs Table 4.2 [%]", "nominal [m/s^2 per V]", "factor / nominal [-]", "vs site mean [%]", "quality", "reasons"),
        tuple(rows), caption="Calibration factor per channel and test day",
        source="; ".join(srcs) + f"; Table 4.2 from {display_path(catalog.file('calibration'))}",
    )
    return Section("calibration", "Calibration", tuple(paras), (table,), tuple(images), tuple(notes))


def thesis_calibrations(site: int, catalog: Any) -> list[ToneCalibration]:
    """Table 4.2's rows for the site's test days, as :class:`ToneCalibration` (origin "Table 4.2").

    The verdict checks the printed factor against the printed formula: ``ok`` within 0.5 %,
    else ``warning`` with the difference (R112: printed 1930, formula 1914.8).
    """
    out = []
    src = display_path(catalog.file("calibration"))
    for t in tests_for_site(catalog, site):
        rows = catalog.calibration.filter(pl.col("test") == t)
        if rows.height == 0:
            continue
        r = rows.row(0, named=True)
        day = catalog.test_days.filter(pl.col("test") == t).row(0, named=True)
        # the printed formula with the printed difference (R112: 1.475, though the peaks give 1.4752)
        diff = float(r["difference_v"])
        # Table 4.2 was computed with the thesis's amplifier gain (GAIN, 1000)
        formula = GAIN * 2 * 1.414 / diff * float(r["accelerometer_factor"])
        printed = float(r["calibration_factor"])
        dev = 100.0 * (printed / formula - 1.0)
        reasons: tuple[str, ...] = ()
        quality = "ok"
        if abs(dev) > 0.5:
            quality = "warning"
            reasons = (f"printed factor {printed:g} differs from the formula ({formula:.1f}) by {dev:+.2f} %",)
        out.append(ToneCalibration(
            test=t, run=int(r["run"]), date=str(day["date"]), channel=None, factor=printed,
            positive_peak_v=float(r["max_pos_voltage_v"]), negative_peak_v=float(r["max_neg_voltage_v"]),
            accelerometer_factor=float(r["accelerometer_factor"]), gain=GAIN, quality=quality, reasons=reasons,
            source=src, origin="Table 4.2", params={"formula_factor": formula, "printed_difference_v": diff},
        ))
    return out


# ----------------------------------------------------------------------------------------------
# runs
# ----------------------------------------------------------------------------------------------
def runs_section(site: int, catalog: Any, runs: Sequence[RunResult], *, max_figures: int = 24) -> Section:
    """The processed runs: displacement plots and peak table; and the thesis's measured table."""
    from trackaccel.report.figures import displacement_figure

    rs = sorted(runs, key=lambda r: (r.run, r.window or "", r.channel or 0))
    rows = tuple(
        (r.run, r.window, r.vehicles, r.speed_kmh, r.channel, r.position, r.peak_down_mm, r.peak_up_mm,
         r.peak_displacement_mm, None if r.ci95_mm is None else f"{r.ci95_mm[0]:.3f}-{r.ci95_mm[1]:.3f}",
         r.truth_peak_mm, r.calibration_factor, r.method, r.source)
        for r in rs
    )
    images: list[Image] = []
    for r in rs:
        if r.time_s is None or r.displacement_mm is None or len(images) >= max_figures:
            continue
        images.append(figure_image(
            displacement_figure(r),
            f"R{r.run}{' ' + r.window if r.window else ''}: displacement [mm] against time [s], "
            f"{r.method or 'processed'}; source {r.source}",
        ))
    tables = []
    paras = []
    notes = []
    if rs:
        params = sorted({str(r.params) for r in rs if r.params})
        tables.append(Table(
            ("run", "window", "vehicles", "speed [km/h]", "channel", "position", "peak down [mm]", "peak up [mm]",
             "peak [mm]", "95 % interval [mm]", "true peak, synthetic records only [mm]", "factor [m/s^2 per V]",
             "method", "source"),
            rows, caption="Peak displacement of the processed runs (trackaccel)",
            source="processing parameters: " + (" | ".join(params) if params else "as recorded per row"),
        ))
        paras.append(f"{len(rs)} processed record window(s) at this site; {len(images)} plotted.")
        n_syn = sum(1 for r in rs if r.synthetic)
        if n_syn:
            notes.append(f"{n_syn} of these records are SYNTHETIC (made by trackaccel's generator, not measured "
                         "in 1990); their true peak is shown for comparison.")
        if sum(1 for r in rs if r.time_s is not None) > len(images):
            notes.append(f"Only the first {max_figures} displacement plots are shown.")
    else:
        paras.append("No processed record of this site in the outputs given.")
    return Section("runs", "Runs processed by trackaccel", tuple(paras), tuple(tables), tuple(images),
                   tuple(notes))


def measured_section(site: int, catalog: Any) -> Section:
    """The thesis's measured peak displacements at the site (Appendix 3 result tables)."""
    tables = []
    meas = catalog.peak_displacements.filter(pl.col("site") == site)
    if meas.height:
        grp = (
            meas.group_by(["run", "letter", "run_id", "speed_kmh", "output_file", "vehicle"], maintain_order=True)
            .agg(pl.col("displacement_mm"), pl.col("flag").drop_nulls().unique())
            .sort("run", "letter")
        )
        trows = tuple(
            (g["run_id"], g["speed_kmh"], g["output_file"], g["vehicle"],
             ", ".join(f"{v:.4g}" for v in g["displacement_mm"]), float(max(g["displacement_mm"])),
             "; ".join(x for x in g["flag"] if x))
            for g in _rows(grp)
        )
        tables.append(Table(
            ("run id", "speed [km/h]", "output file", "vehicle", "peak displacements [mm] (per axle column)",
             "max [mm]", "flag"),
            trows, caption="The thesis's measured peak displacements at this site (Appendix 3 result tables)",
            source=f"{display_path(catalog.file('peak_displacements'))} (values as printed)",
        ))
    n = catalog.peak_displacements.filter(pl.col("site") == site).height
    paras = (
        f"{n} peak-displacement values of this site from the thesis's result tables (double integration of the "
        "1990 recordings, thesis 4.9-4.10), as printed; one row per run-window and vehicle, the values in the "
        "order of the table's axle columns.",
    )
    return Section("measured", "Thesis's measured peak displacements", paras, tuple(tables))


# ----------------------------------------------------------------------------------------------
# damping
# ----------------------------------------------------------------------------------------------
def damping_section(estimates: Sequence[DampingEstimate]) -> Section:
    """Damping estimates: standard damping ratio beside the thesis's convention."""
    from trackaccel.plots.damping import plot_damping
    from trackaccel.report.figures import damping_peaks_figure

    rows = []
    images = []
    for e in estimates:
        r = e.result
        by = {s.sign: s for s in r.series}
        u, lo = by.get("upper"), by.get("lower")
        rows.append((
            e.label, r.method, r.n_cycles,
            None if u is None else u.x0, None if u is None else u.xn,
            None if lo is None else lo.x0, None if lo is None else lo.xn,
            r.log_decrement, 100.0 * r.damping_ratio,
            None if r.fit is None else f"{100 * r.fit.damping_ratio:.2f} ± {100 * r.fit.damping_ratio_sd:.2f}",
            r.frequency_hz, r.thesis_decrement_percent,
            None if r.equivalent_damping_n_s_per_m is None else r.equivalent_damping_n_s_per_m / 1e3,
            None if r.k_n_per_m is None else r.k_n_per_m / 1e6, r.m_kg,
            e.source,
        ))
        if r.method == "record" and e.samples is not None and e.fs:
            images.append(figure_image(
                plot_damping(e.samples, e.fs, r, units=e.units),
                f"{e.label}: the free-vibration stretch with its peaks and the fitted envelope [{e.units} against s]",
            ))
    series_rows = tuple(
        (e.label, sd.sign, sd.x0, sd.xn, sd.n_cycles, sd.log_decrement, 100.0 * sd.damping_ratio,
         100.0 * sd.thesis_decrement)
        for e in estimates for sd in e.result.series
    )
    peak_only = [(e.label, e.result) for e in estimates if e.result.method == "peaks"]
    if peak_only:
        images.append(figure_image(
            damping_peaks_figure(peak_only),
            "Peak magnitudes of the free vibrations against cycles [V, log scale]; slope = decrement per cycle",
        ))
    paras: tuple[str, ...] = (
        "Standard logarithmic decrement delta = (1/n) ln(x0/xn) and damping ratio zeta = delta / sqrt(4 pi^2 + "
        "delta^2) (fraction of critical). The thesis (4.11.5) used (1/n) log10(x0/xn) and read it as a fraction "
        "of critical damping ('Decrement %'); it is shown labelled as such for comparison. For the same peaks "
        "it is about 2.7 times the standard damping ratio.",
        "The peaks are read off the voltage: the decrement of an acceleration record equals that of the "
        "displacement, and the calibration factor cancels in the ratio.",
    )
    if not estimates:
        paras = paras + ("No damping estimate of this site in the outputs given: the thesis found free vibration "
                         "twice (runs 76 and 67, both site 1).",)
    if series_rows:
        thesis_mean = float(np.mean([r[7] for r in series_rows]))
        zeta_mean = float(np.mean([r[6] for r in series_rows]))
        ks = {(e.result.k_n_per_m, e.result.m_kg) for e in estimates if e.result.k_n_per_m and e.result.m_kg}
        c_txt = ""
        if len(ks) == 1:
            (k, m), = ks
            c_std = 2 * math.sqrt(k * m) * zeta_mean / 100 / 1e3
            c_th = 2 * math.sqrt(k * m) * thesis_mean / 100 / 1e3
            c_txt = (f" With k = {k / 1e6:g} MN/m (the site's thesis stiffness) and m = {m:g} kg (31 kg rail + 143 kg "
                     f"half sleeper, 4.11.5) these give c = {c_std:.1f} kN s/m (standard) and {c_th:.1f} kN s/m "
                     "(thesis convention).")
        paras = paras + (
            f"Mean over the {len(series_rows)} peak series: damping ratio {zeta_mean:.1f} % of critical (standard); "
            f"thesis convention {thesis_mean:.1f} % (the thesis: 'the average of these decrements is 24 %', the "
            "model's ballast damping)." + c_txt,
        )
    srcs = sorted({e.source for e in estimates if e.source})
    per_series = Table(
        ("estimate", "series", "x0 [V]", "xn [V]", "n [cycles]", "log decrement [-]", "damping ratio [% of critical]",
         "thesis decrement [%] (thesis convention)"),
        series_rows, caption="Per peak series (the thesis's Tables 4.5/4.6 cells)", source="; ".join(srcs),
    )
    table = Table(
        ("estimate", "method", "n [cycles]", "upper x0 [V]", "upper xn [V]", "lower x0 [V]", "lower xn [V]",
         "log decrement [-]", "damping ratio [% of critical]", "fit zeta ± 1 sd [%]", "frequency [Hz]",
         "thesis decrement [%] (thesis convention)", "damping constant [kN s/m]", "k [MN/m]", "m [kg]", "source"),
        tuple(rows), caption="Damping estimates", source="; ".join(srcs),
    )
    return Section("damping", "Damping (logarithmic decrement)", paras, (table, per_series) if rows else (),
                   tuple(images))


# ----------------------------------------------------------------------------------------------
# optional later stages
# ----------------------------------------------------------------------------------------------
def stats_section(site: int, stats: SiteStats) -> Section:
    """Site statistics per vehicle class, with the speed/displacement figures (Figs 4.20-4.27),
    and the check of the pooled model (equal slopes across sites, residuals at this site)."""
    df = stats.rows
    cmp = {}
    if stats.comparison is not None:
        cmp = {r["vehicle_class"]: r for r in _rows(stats.comparison.filter(pl.col("site") == site))}
    srows = {r["vehicle_class"]: r for r in _rows(df)}
    first = next(iter(srows.values()), {})
    model = first.get("model") or "per-site"
    rows = []
    for r in _rows(df):
        c = cmp.get(r["vehicle_class"], {})
        rows.append((
            r["vehicle_class"], r["n"], r["n_runs"], r["speed_min_kmh"], r["speed_max_kmh"], r["mean_mm"], r["sd_mm"],
            r["slope_mm_per_kmh"], r["reference_speed_kmh"], r["at_speed_mm"],
            None if r["ci95_low_mm"] is None else f"{r['ci95_low_mm']:.2f}-{r['ci95_high_mm']:.2f}",
            "yes" if r.get("extrapolated") else "no", r.get("df_resid"),
            c.get("table_mm"), c.get("diff_mm"), r["unit"],
        ))
    images = []
    resid_rows: list[tuple[Any, ...]] = []
    if stats.observations is not None:
        from trackaccel.plots.stats import (
            THESIS_FIGURE,
            site_residuals,
            site_residuals_figure,
            speed_displacement_figure,
        )

        obs = stats.observations.filter(pl.col("site") == site)
        for cls in ("GM", "AQMH 4228", "AQMH 4247", "other"):
            sub = obs.filter(pl.col("vehicle_class") == cls)
            if sub.height < 2:
                continue
            t43 = cmp.get(cls, {}).get("table_mm")
            fig = speed_displacement_figure(
                sub, site=site, vehicle_class=cls, table_4_3_mm=t43,
                cork=None if stats.cork is None else stats.cork.filter(pl.col("site") == site),
                stats_row=srows.get(cls),
            )
            fig_no = THESIS_FIGURE.get((site, cls))
            line = "the pooled model's line (this site's intercept, the class's slope)" if model == "pooled" \
                else "the regression"
            images.append(figure_image(
                fig, f"Site {site}, {cls}: peak displacement [mm] against speed [km/h] with {line} and its "
                f"95 % band" + (f" (thesis Figure {fig_no})" if fig_no else ""),
            ))
        resid = site_residuals(obs, srows)
        if resid.height:
            for cls in dict.fromkeys(resid["vehicle_class"].to_list()):
                e = resid.filter(pl.col("vehicle_class") == cls)["residual_mm"].to_numpy()
                r = srows[cls]
                resid_rows.append((cls, int(e.size), float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e))),
                                   r.get("equal_slopes_f"), r.get("equal_slopes_df_num"), r.get("equal_slopes_df_den"),
                                   r.get("equal_slopes_p")))
            sd = first.get("residual_sd_mm") if model == "pooled" else None
            images.append(figure_image(
                site_residuals_figure(resid, site=site, residual_sd_mm=sd),
                f"Site {site}: residuals [mm] of the per-run maxima about the {model} model lines, against "
                "speed [km/h]" + (" (grey: ±2 × the shared residual SD)" if sd is not None else ""),
            ))
    table = Table(
        ("vehicle class", "n", "runs", "speed min [km/h]", "speed max [km/h]", "mean [mm]", "sd [mm]",
         "slope [mm per km/h]", "reference speed [km/h]", "at reference speed [mm]", "95 % CI [mm]",
         "reference speed outside measured speeds", "residual dof", "Table 4.3 [mm]", "ours - Table 4.3 [mm]",
         "unit of observation"),
        tuple(rows), caption=f"Site statistics of peak sleeper displacement ({model} model)", source=stats.source,
    )
    tables = [table]
    if resid_rows:
        tables.append(Table(
            ("vehicle class", "n", "rms residual [mm]", "max |residual| [mm]", "equal slopes F [-]", "df num",
             "df den", "equal slopes p [-]"),
            tuple(resid_rows), caption=f"Check of the pooling at site {site}: residuals about the model lines, and "
            "the F test of equal slopes across sites for each class (all sites)", source=stats.source,
        ))
    if model == "pooled":
        p = first.get("pooling_p")
        test = ("the test of equal slopes across sites is not estimable" if p is None else
                f"the F test of equal slopes across sites (pooled model against a slope per site and class) gives "
                f"F({first['pooling_df_num']}, {first['pooling_df_den']}) = {first['pooling_f']:.2f}, p = {p:.2f}"
                + (": the data do not contradict the shared slopes" if p >= 0.05 else
                   ": the sites do not share their class's slope, so the pooled estimates are in doubt"))
        paras = (
            "Per vehicle class: count, mean and standard deviation of the peak displacement, and the estimate "
            "at the reference speed with a 95 % confidence interval (thesis 4.10, Table 4.3), from a pooled linear "
            "model of all sites: an intercept per site and class, one speed slope per vehicle class and one "
            f"residual variance (residual SD {first.get('residual_sd_mm') or float('nan'):.3f} mm, "
            f"{first.get('df_resid')} residual degrees of freedom). A site with few runs borrows the slope and the "
            f"scatter of the others instead of extrapolating its own line. Over all sites {test}.",
        )
    else:
        paras = (
            "Per vehicle class: count, mean and standard deviation of the peak displacement, its regression on "
            "speed at this site alone and the estimate at the reference speed with a 95 % confidence interval "
            "(thesis 4.10, Table 4.3).",
        )
    notes = tuple(
        f"{r['vehicle_class']}: the reference speed {r['reference_speed_kmh']:g} km/h lies outside the measured "
        f"speeds ({r['speed_min_kmh']:g}-{r['speed_max_kmh']:g} km/h); the estimate is an extrapolation"
        for r in _rows(df) if r.get("extrapolated") and r.get("at_speed_mm") is not None
    )
    return Section("stats", "Site statistics", paras, tuple(tables), tuple(images), notes)


def fit_section(fit: dict[str, Any], source: str = "") -> Section:
    """The fitted ballast stiffness of the site (thesis 4.11.4)."""
    from trackaccel.report.figures import fit_figure

    ci = fit.get("kb_ci95_n_per_m")
    summary = Table(
        ("site", "fitted kb [MN/m]", "95 % interval [MN/m]", "thesis kb [MN/m]", "model runs", "combine rule",
         "wall time [s]"),
        ((fit.get("site"), _mn(fit.get("kb_n_per_m")), None if not ci else f"{ci[0] / 1e6:.1f}-{ci[1] / 1e6:.1f}",
          _mn(fit.get("thesis_kb_n_per_m")), fit.get("model_runs"), fit.get("combine_rule"), fit.get("wall_time_s")),),
        caption="Ballast stiffness fitted to the site statistics", source=display_path(source) if source else "",
    )
    vrows = []
    for v in fit.get("vehicles", []):
        vci = v.get("kb_ci95_n_per_m")
        tci = v.get("target_ci95_mm")
        vrows.append((v.get("vehicle"), v.get("target_mm"), None if not tci else f"{tci[0]:.2f}-{tci[1]:.2f}",
                      _mn(v.get("kb_n_per_m")), None if not vci else f"{vci[0] / 1e6:.1f}-{vci[1] / 1e6:.1f}",
                      v.get("model_mm_at_fit"), v.get("model_runs")))
    tables = [summary]
    if vrows:
        tables.append(Table(("vehicle", "target [mm]", "target 95 % CI [mm]", "kb [MN/m]", "kb 95 % CI [MN/m]",
                             "model at fit [mm]", "model runs"), tuple(vrows), caption="Per vehicle", source=display_path(source) if source else ""))
    params = fit.get("parameters") or {}
    paras: tuple[str, ...] = ("The ballast stiffness for which the model's peak sleeper displacement at the site's defect matches "
             "the site statistics at the reference speed (thesis 4.11.4).",)
    if params:
        paras = paras + ("Parameters: " + ", ".join(f"{k} = {v}" for k, v in params.items() if not isinstance(v, dict)),)
    images: tuple[Image, ...] = ()
    if any(v.get("grid_kb_n_per_m") for v in fit.get("vehicles", [])) or fit.get("kb_n_per_m"):
        images = (figure_image(fit_figure(fit), "Model peak sleeper displacement [mm] against ballast stiffness [MN/m], "
                                                "with the targets and the fitted value"),)
    return Section("fit", "Fitted ballast stiffness", paras, tuple(tables), images)


#: The figures `trackaccel settlement` writes beside its JSON (plots.settlement.save_figures), with
#: the thesis figures they redraw.
SETTLEMENT_FIGURES = {
    "energy-per-bogie": "Ballast energy per sleeper end per bogie, over the defect and perfect rail [J] (thesis Fig. 6.6)",
    "cumulative-energy": "Cumulative ballast energy per sleeper over the traffic period [MJ] (thesis Figs 6.7-6.9)",
    "settlement-vs-energy": "Settlement against ballast energy, with the rate or survey regression (thesis Fig. 6.10)",
    "energy-by-cell": "Peak ballast energy per bogie for each speed x axle load x direction cell [J] (thesis Figs 6.11-6.13)",
    "settlement-profile": "Predicted (differential) settlement per sleeper [mm]",
}


def _settlement_stage_figures(source: str) -> tuple[Image, ...]:
    """The settlement command's own figures, when they lie beside its JSON ``source``."""
    from pathlib import Path

    if not source or not Path(source).is_file():
        return ()
    out = []
    for png in sorted(Path(source).parent.glob("*.png")):
        for key, caption in SETTLEMENT_FIGURES.items():
            if png.stem.endswith(key):
                img = png_image(png, f"{caption}; source {png.name}")
                if img is not None:
                    out.append(img)
    return tuple(out)


def settlement_section(st: dict[str, Any], source: str = "") -> Section:
    """Ballast energy and settlement under the traffic mix (thesis chapter 6)."""
    from trackaccel.report.figures import settlement_figure

    e = list(st.get("energy_j_per_sleeper") or [])
    s = list(st.get("settlement_mm_per_sleeper") or [])
    ds = list(st.get("differential_settlement_mm_per_sleeper") or [])
    ep = list(st.get("energy_perfect_j_per_sleeper") or [])
    offs = list(st.get("sleeper_offsets") or range(len(e)))
    comp = list(st.get("complete") or [True] * len(e))
    rows = tuple(
        (offs[i], e[i] if i < len(e) else None, ep[i] if i < len(ep) else None, s[i] if i < len(s) else None,
         ds[i] if i < len(ds) else None, comp[i] if i < len(comp) else None)
        for i in range(len(e))
    )
    summary = Table(
        ("defect", "rate [mm/MJ]", "max energy [J]", "max settlement [mm]", "max differential [mm]", "model runs",
         "wall time [s]"),
        ((st.get("defect"), st.get("rate_mm_per_mj"), max(e) if e else None, max(s) if s else None,
          max(ds) if ds else None, st.get("model_runs"), st.get("wall_time_s")),),
        caption="Settlement study summary", source=display_path(source) if source else "",
    )
    per = Table(("sleeper [offset from defect]", "energy over the period [J]", "energy, perfect rail [J]",
                 "settlement [mm]", "differential settlement [mm]", "all bogies passed fully"), rows,
                caption="Per sleeper", source=display_path(source) if source else "")
    cells = st.get("cells") or []
    tables = [summary, per]
    if cells:
        tables.append(Table(
            ("direction", "speed [km/h]", "axle load [t]", "bogies", "vehicle preset", "peak energy per bogie [J]",
             "peak sleeper displacement [mm]", "peak contact force [kN]"),
            tuple((c.get("direction"), c.get("speed_kmh"), c.get("axle_load_t"), c.get("bogies"), c.get("preset"),
                   c.get("peak_energy_j_per_bogie"), c.get("peak_sleeper_displacement_mm"), c.get("peak_contact_force_kn"))
                  for c in cells),
            caption="Traffic cells (Table 6.1)", source=display_path(source) if source else "",
        ))
    images: tuple[Image, ...] = (figure_image(settlement_figure(st), "Ballast energy [MJ] and settlement [mm] per sleeper over the "
                                                  "traffic period (thesis Figures 6.6-6.13)"),) if e else ()
    images += _settlement_stage_figures(source)
    return Section("settlement", "Energy and settlement", (
        "Energy dissipated in the ballast dampers per sleeper, summed over the traffic spectrum, and the settlement "
        "predicted from it (thesis chapter 6).",), tuple(tables), images)


def provenance_section(prov: dict[str, Any]) -> Section:
    """Inputs with their SHA-256, parameters, trackaccel version."""
    rows = tuple((i.get("path"), i.get("sha256") or "(not a file)") for i in prov.get("inputs", []))
    params = prov.get("parameters") or {}
    prow = tuple((k, str(v)) for k, v in params.items())
    tables = [Table(("input file", "SHA-256"), rows, caption="Inputs", source="")]
    if prow:
        tables.append(Table(("parameter", "value"), prow, caption="Parameters of the report", source=""))
    paras = (
        f"Built by trackaccel {prov.get('trackaccel_version')} (Python {prov.get('python')}). Every number in this "
        "report comes from the files listed here; tables name their own source.",
    )
    return Section("provenance", "Provenance", paras, tuple(tables))


def _mn(v: Any) -> float | None:
    return None if v is None else float(v) / 1e6

"""Speed/displacement figures per site and vehicle class (after the thesis's Figs 4.20-4.27).

Each panel shows the observations (the chosen unit, default the per-run maximum of the class),
the line of the model (the pooled model by default: the site's own intercept with its class's
slope, or the per-site least-squares line) with its 95 % confidence band, the estimate at the
reference speed with its 95 % interval, Table 4.3's value, and beside them the cork-block maxima of
Table 4.1, which are an independent measurement (a sliding block on the ballast, whole-train
maximum). :func:`pooling_check_figure` shows the check of the pooling: residuals by site and the
equal-slopes F tests.

References
----------
Thesis sec. 4.10 (Figs 4.20-4.27, Table 4.3) and sec. 4.6 (Table 4.1).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import polars as pl
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from trackaccel import stats as st
from trackaccel.fsutil import atomic_path
from trackaccel.progress import progress
from trackaccel.stats import PoolingCheck, Regression, row_band, speed_regression

#: Table 4.3's figure numbers for (site, class).
THESIS_FIGURE = {(1, "GM"): "4.20", (2, "GM"): "4.21", (3, "GM"): "4.22", (4, "GM"): "4.23",
                 (1, "AQMH 4228"): "4.24", (2, "AQMH 4228"): "4.25", (3, "AQMH 4228"): "4.26",
                 (4, "AQMH 4228"): "4.27"}


def draw_speed_displacement(
    ax: Axes,
    obs: pl.DataFrame,
    *,
    site: int,
    vehicle_class: str,
    reference_speed_kmh: float = 110.0,
    table_4_3_mm: float | None = None,
    cork: pl.DataFrame | None = None,
    values: pl.DataFrame | None = None,
    unit: str = "run",
    legend: bool = True,
    stats_row: dict | None = None,
) -> Regression | dict:
    """Draw one site/class panel on ``ax`` and return the line drawn.

    Parameters
    ----------
    ax : matplotlib Axes
    obs : polars.DataFrame
        Observations of this site and class (``speed_kmh`` [km/h], ``displacement_mm`` [mm]),
        as from :func:`trackaccel.stats.observations`.
    site : int
    vehicle_class : str
    reference_speed_kmh : float [km/h]
    table_4_3_mm : float [mm], optional
        Table 4.3's value for this cell.
    cork : polars.DataFrame, optional
        Table 4.1 rows of this site (``condition``, ``speed_kmh``, ``max_displacement_mm``).
    values : polars.DataFrame, optional
        Every individual value (drawn faintly behind the observations) when the unit is not
        ``"value"``.
    unit : str
        Label of the unit of observation.
    legend : bool
        Draw the legend on this panel.
    stats_row : dict, optional
        This site and class's row of :func:`trackaccel.stats.site_statistics` (either model):
        its line, band (:func:`trackaccel.stats.row_band`) and estimate are drawn. Without it the
        per-site least-squares line of ``obs`` is computed and drawn.

    Returns
    -------
    Regression (no ``stats_row``) or the ``stats_row`` drawn.
    """
    x = obs["speed_kmh"].to_numpy().astype(float)
    y = obs["displacement_mm"].to_numpy().astype(float)
    reg: Regression | dict
    if stats_row is None:
        reg = speed_regression(x, y, reference_speed_kmh=reference_speed_kmh)
        line = _Line(reg.slope, reg.at_speed, reg.ci_low, reg.ci_high, reg.method, "least squares", reg.band)
    else:
        reg = stats_row
        pooled = stats_row.get("model") == "pooled"

        def nz(k):
            v = stats_row.get(k)
            return np.nan if v is None else float(v)

        line = _Line(nz("slope_mm_per_kmh"), nz("at_speed_mm"), nz("ci95_low_mm"), nz("ci95_high_mm"),
                     stats_row.get("method") or "", "pooled model, class slope" if pooled else "least squares",
                     lambda v: row_band(stats_row, v))
    if values is not None and values.height:
        ax.plot(values["speed_kmh"].to_numpy(), values["displacement_mm"].to_numpy(), ".", color="0.75",
                ms=4, label="each value", zorder=1)
    label = {"run": "per-run maximum", "bogie": "per-bogie maximum", "value": "each value"}.get(unit, unit)
    ax.plot(x, y, "o", color="C0", ms=5, label=f"{label} (n={x.size})", zorder=3)
    lo_v = min([reference_speed_kmh, *(x.tolist() or [reference_speed_kmh])]) - 5
    hi_v = max([reference_speed_kmh, *(x.tolist() or [reference_speed_kmh])]) + 5
    if np.isfinite(line.slope):
        grid = np.linspace(lo_v, hi_v, 100)
        yhat, blo, bhi = line.band(grid)
        ax.plot(grid, yhat, "-", color="C0", lw=1.5, label=f"{line.name} ({line.slope * 10:+.3f} mm per 10 km/h)")
        if np.all(np.isfinite(blo)):
            ax.fill_between(grid, blo, bhi, color="C0", alpha=0.15, label="95% band (mean response)")
    if np.isfinite(line.at_speed):
        err = None
        if np.isfinite(line.ci_low):
            err = [[line.at_speed - line.ci_low], [line.ci_high - line.at_speed]]
        ax.errorbar([reference_speed_kmh], [line.at_speed], yerr=err, fmt="D", color="C3", capsize=4, zorder=4,
                    label=f"estimate at {reference_speed_kmh:g} km/h: {line.at_speed:.2f} mm")
    if table_4_3_mm is not None:
        ax.plot([reference_speed_kmh + 1.5], [table_4_3_mm], "*", color="k", ms=11, zorder=5,
                label=f"Table 4.3: {table_4_3_mm:.1f} mm")
    if cork is not None and cork.height:
        runs = cork.filter(pl.col("speed_kmh").is_not_null())
        if runs.height:
            ax.plot(runs["speed_kmh"].to_numpy() - 1.5, runs["max_displacement_mm"].to_numpy(), "s", mfc="none",
                    mec="C2", ms=7, zorder=4, label="cork block, Table 4.1 (whole train)")
        for r in cork.filter(pl.col("speed_kmh").is_null()).iter_rows(named=True):
            ax.axhline(r["max_displacement_mm"], color="C2", ls=":", lw=1)
            ax.annotate(f"cork, {r['condition']}", (lo_v, r["max_displacement_mm"]), fontsize=7, color="C2",
                        va="bottom")
    fig_no = THESIS_FIGURE.get((site, vehicle_class))
    title = f"Site {site}: {vehicle_class}" + (f" (cf. Fig. {fig_no})" if fig_no else "")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("peak sleeper displacement [mm]")
    ax.set_xlim(lo_v, hi_v)
    # y range from the data, the estimate and the references (a very wide band may run off the top)
    tops = [*y.tolist(), line.at_speed, table_4_3_mm or 0.0]
    if values is not None and values.height:
        tops += values["displacement_mm"].to_list()
    if cork is not None and cork.height:
        tops += cork["max_displacement_mm"].to_list()
    top = max([t for t in tops if t is not None and np.isfinite(t)] or [1.0])
    ax.set_ylim(0, 1.35 * top)
    ax.grid(alpha=0.3)
    if line.method not in ("regression", "pooled regression"):
        ax.text(0.02, 0.02, line.method, transform=ax.transAxes, fontsize=7, color="C3")
    elif np.isfinite(line.ci_high) and line.ci_high > 1.35 * top:
        ax.text(0.02, 0.02, f"95% CI at {reference_speed_kmh:g} km/h: [{line.ci_low:.2f}, {line.ci_high:.2f}] mm",
                transform=ax.transAxes, fontsize=7, color="C3")
    if stats_row is not None and stats_row.get("extrapolated") and np.isfinite(line.at_speed):
        ax.text(0.98, 0.02, f"{reference_speed_kmh:g} km/h outside the measured speeds", transform=ax.transAxes,
                fontsize=7, color="C3", ha="right")
    if legend:
        ax.legend(fontsize=6, loc="upper left", framealpha=0.8)
    return reg


class _Line:
    """What a panel draws: slope, estimate, interval, method, legend name and a band function."""

    def __init__(self, slope, at_speed, ci_low, ci_high, method, name, band):
        self.slope, self.at_speed, self.ci_low, self.ci_high = slope, at_speed, ci_low, ci_high
        self.method, self.name, self.band = method, name, band


def speed_displacement_figure(obs: pl.DataFrame, *, site: int, vehicle_class: str, **kw) -> Figure:
    """One panel as its own Figure (see :func:`draw_speed_displacement` for the arguments)."""
    fig = Figure(figsize=(6, 4.5), layout="constrained")
    draw_speed_displacement(fig.add_subplot(), obs, site=site, vehicle_class=vehicle_class, **kw)
    return fig


def speed_displacement_grid(
    obs: pl.DataFrame,
    *,
    classes: Sequence[str] = ("GM", "AQMH 4228"),
    sites: Sequence[int] = (1, 2, 3, 4),
    reference_speed_kmh: float = 110.0,
    table_4_3: dict[tuple[int, str], float] | None = None,
    cork: pl.DataFrame | None = None,
    values: pl.DataFrame | None = None,
    unit: str = "run",
    stats_rows: dict[tuple[int, str], dict] | None = None,
    check: PoolingCheck | None = None,
) -> Figure:
    """A grid of panels, one row per class and one column per site (Figs 4.20-4.27 together).

    ``obs`` and ``values`` hold all sites and classes (columns ``site``, ``vehicle_class``,
    ``speed_kmh``, ``displacement_mm``); ``table_4_3`` maps (site, class) to Table 4.3 [mm];
    ``cork`` is Table 4.1 (all sites); ``stats_rows`` maps (site, class) to its
    :func:`~trackaccel.stats.site_statistics` row (the model's lines; default the per-site
    least-squares lines); ``check`` puts the equal-slopes test of each class in its row's first
    panel and the overall test in the figure title.
    """
    fig = Figure(figsize=(4.2 * len(sites), 3.6 * len(classes)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(classes), len(sites), squeeze=False))
    for i, cls in enumerate(classes):
        for j, site in enumerate(sites):
            sel = (pl.col("site") == site) & (pl.col("vehicle_class") == cls)
            draw_speed_displacement(
                axes[i, j], obs.filter(sel), site=site, vehicle_class=cls,
                reference_speed_kmh=reference_speed_kmh,
                table_4_3_mm=(table_4_3 or {}).get((site, cls)),
                cork=None if cork is None else cork.filter(pl.col("site") == site),
                values=None if values is None else values.filter(sel), unit=unit,
                legend=False, stats_row=(stats_rows or {}).get((site, cls)),
            )
        if check is not None and check.by_class.get(cls) is not None:
            t = check.by_class[cls]
            axes[i, 0].text(0.98, 0.97, f"equal slopes, {cls}: F({t.df_num},{t.df_den}) = {t.f:.2f}, "
                            f"p = {t.p_value:.2f}", transform=axes[i, 0].transAxes, ha="right", va="top",
                            fontsize=7, bbox={"fc": "white", "ec": "0.7", "alpha": 0.8})
    if check is not None:
        fig.suptitle(_check_title(check), fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    keep = [(h, lab.split(":")[0].split(" (n=")[0].split(" (")[0]) for h, lab in zip(handles, labels, strict=False)]
    fig.legend([h for h, _ in keep], [lab for _, lab in keep], loc="outside lower center", ncol=len(keep), fontsize=8)
    return fig


def _check_title(check: PoolingCheck) -> str:
    f = check.fit
    t = check.equal_slopes
    test = ("equal slopes not testable" if t is None else
            f"equal slopes across sites: F({t.df_num}, {t.df_den}) = {t.f:.2f}, p = {t.p_value:.2f}")
    return (f"Pooled model: intercept per site and class, one slope per class "
            f"({f.nobs} observations, {f.df_resid} residual dof, s = {f.residual_sd:.3f} mm)\n{test}")


def pooling_check_figure(check: PoolingCheck) -> Figure:
    """The check of the pooling: residuals against speed by site, and by site and class.

    Left: residuals [mm] of the pooled model against speed, one colour per site (a site whose
    points trend with speed does not share its class's slope). Right: studentized residuals by
    site, one marker per class, with the RMS per site (about 1 when the shared residual variance
    holds) and the Brown-Forsythe test of equal spread. The title gives the equal-slopes F test.

    Parameters
    ----------
    check : PoolingCheck
        From :func:`trackaccel.stats.pooling_check`.
    """
    res = check.residuals
    fig = Figure(figsize=(11, 4.4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    sites = sorted(set(res["site"].to_list())) if "site" in res.columns else []
    classes = list(dict.fromkeys(res["vehicle_class"].to_list())) if "vehicle_class" in res.columns else []
    markers = dict(zip(classes, "osD^vP", strict=False))
    for k, site in enumerate(sites):
        sub = res.filter(pl.col("site") == site)
        ax1.plot(sub["speed_kmh"].to_numpy() + 0.8 * (k - (len(sites) - 1) / 2), sub["residual_mm"].to_numpy(), "o", ms=4,
                 color=f"C{k}", label=f"site {site}")
        for cls in classes:
            sc = sub.filter(pl.col("vehicle_class") == cls)
            if sc.height:
                jitter = np.linspace(-0.15, 0.15, len(classes))[classes.index(cls)]
                ax2.plot(np.full(sc.height, k + jitter), sc["studentized"].to_numpy(), markers[cls],
                         color=f"C{k}", ms=4, mfc="none", label=cls if k == 0 else None)
    ax1.axhline(0, color="k", lw=0.8)
    ax1.set_xlabel("speed [km/h]")
    ax1.set_ylabel("residual [mm]")
    ax1.set_title("Residuals of the pooled model against speed", fontsize=10)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7)
    for thr in (-2, 0, 2):
        ax2.axhline(thr, color="k" if thr == 0 else "0.6", lw=0.8, ls="-" if thr == 0 else "--")
    ax2.set_xticks(range(len(sites)), [f"site {s}" for s in sites])
    ax2.set_ylabel("studentized residual [-]")
    by_site = {r["site"]: r for r in check.residuals_by_site.iter_rows(named=True)} if check.residuals_by_site.height else {}
    for k, site in enumerate(sites):
        r = by_site.get(site)
        if r and r.get("rms_studentized") is not None:
            ax2.annotate(f"rms {r['rms_studentized']:.2f}\nn={r['n']}", (k, 1.0), xycoords=("data", "axes fraction"),
                         ha="center", va="top", fontsize=7)
    ev = check.equal_variance
    spread = "" if ev.get("p_value") is None else f"\nequal spread across sites (Brown-Forsythe): p = {ev['p_value']:.3f}"
    ax2.set_title(f"Studentized residuals by site{spread}", fontsize=10)
    ax2.grid(alpha=0.3, axis="y")
    if classes:
        ax2.legend(fontsize=7, loc="lower right")
    fig.suptitle(_check_title(check), fontsize=10)
    return fig


def site_residuals(obs: pl.DataFrame, stats_rows: dict[str, dict]) -> pl.DataFrame:
    """Residuals [mm] of one site's observations about its model lines.

    ``obs`` holds one site's observations (``vehicle_class``, ``speed_kmh``, ``displacement_mm``);
    ``stats_rows`` maps class to its :func:`~trackaccel.stats.site_statistics` row. The residual
    is ``d - (at_speed + slope (v - v0))``; classes without a line are left out.
    """
    parts = []
    for cls, r in stats_rows.items():
        if r.get("slope_mm_per_kmh") is None or r.get("at_speed_mm") is None:
            continue
        sub = obs.filter(pl.col("vehicle_class") == cls)
        if not sub.height:
            continue
        line = r["at_speed_mm"] + r["slope_mm_per_kmh"] * (pl.col("speed_kmh") - r["reference_speed_kmh"])
        parts.append(sub.select("vehicle_class", "speed_kmh", "displacement_mm",
                                (pl.col("displacement_mm") - line).alias("residual_mm")))
    if not parts:
        return pl.DataFrame(schema={"vehicle_class": pl.String, "speed_kmh": pl.Float64,
                                    "displacement_mm": pl.Float64, "residual_mm": pl.Float64})
    return pl.concat(parts)


def site_residuals_figure(resid: pl.DataFrame, *, site: int, residual_sd_mm: float | None = None,
                          title: str | None = None) -> Figure:
    """Residuals [mm] against speed at one site, one colour per class (from :func:`site_residuals`).

    ``residual_sd_mm`` (the pooled model's shared residual SD) is drawn as a +/-2 s band: under
    the model about 95 % of the residuals fall inside it.
    """
    fig = Figure(figsize=(6, 3.6), layout="constrained")
    ax = fig.add_subplot()
    for k, cls in enumerate(dict.fromkeys(resid["vehicle_class"].to_list())):
        sub = resid.filter(pl.col("vehicle_class") == cls)
        ax.plot(sub["speed_kmh"].to_numpy() + 0.6 * (k - 1.5), sub["residual_mm"].to_numpy(), "o", ms=5,
                color=f"C{k}", label=cls)
    ax.axhline(0, color="k", lw=0.8)
    if residual_sd_mm is not None and np.isfinite(residual_sd_mm):
        ax.axhspan(-2 * residual_sd_mm, 2 * residual_sd_mm, color="0.85", alpha=0.5, zorder=0,
                   label=f"±2 s (shared residual SD {residual_sd_mm:.2f} mm)")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("residual [mm]")
    ax.set_title(title or f"Site {site}: residuals about the model lines", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def write_stats_figures(plot_dir: Path, source, cat, result, reference_speed, unit, site, vehicle, check=None) -> None:
    """Write the statistics figures as PNG under ``plot_dir`` (atomically): the speed/displacement figures (lines from ``result``'s rows, either model) and, for
    the pooled model, ``pooling_check.png`` (residuals by site, equal-slopes test)."""
    obs, _src = st.load_observations(source, unit=unit, source=None)
    values = None
    if unit != "value":
        values, _ = st.load_observations(source, unit="value", source=None)
    t43 = {}
    for cls, src in st.TABLE_4_3_SOURCE.items():
        for r in cat.site_displacements_110.filter(pl.col("source") == src).iter_rows(named=True):
            t43[(r["site"], cls)] = r["displacement_mm"]
    if reference_speed != 110.0:
        t43 = {}
    cork = st.cork_block_maxima(cat)
    plot_dir.mkdir(parents=True, exist_ok=True)
    rows = {(r["site"], r["vehicle_class"]): r for r in result.iter_rows(named=True)}
    cells = list(rows)
    for s, cls in progress(cells, desc="figures", total=len(cells)):
        sel = (pl.col("site") == s) & (pl.col("vehicle_class") == cls)
        fig = speed_displacement_figure(
            obs.filter(sel), site=s, vehicle_class=cls, reference_speed_kmh=reference_speed,
            table_4_3_mm=t43.get((s, cls)), cork=cork.filter(pl.col("site") == s),
            values=None if values is None else values.filter(sel), unit=unit, stats_row=rows[(s, cls)])
        name = f"site{s}_{cls.replace(' ', '_')}.png"
        with atomic_path(plot_dir / name) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    if site is None and vehicle is None:
        fig = speed_displacement_grid(obs, reference_speed_kmh=reference_speed, table_4_3=t43, cork=cork,
                                      values=values, unit=unit, stats_rows=rows, check=check)
        with atomic_path(plot_dir / "speed_displacement_grid.png") as tmp:
            fig.savefig(tmp, format="png", dpi=100)
    if check is not None:
        fig = pooling_check_figure(check)
        with atomic_path(plot_dir / "pooling_check.png") as tmp:
            fig.savefig(tmp, format="png", dpi=100)

"""Speed/displacement figures per site and vehicle class (after the thesis's Figs 4.20-4.27).

Each panel shows the observations (the chosen unit, default the per-run maximum of the class),
the least-squares line with its 95 % confidence band, the estimate at the reference speed with its
95 % interval, Table 4.3's value, and beside them the cork-block maxima of Table 4.1, which are an
independent measurement (a sliding block on the ballast, whole-train maximum).

References
----------
Thesis sec. 4.10 (Figs 4.20-4.27, Table 4.3) and sec. 4.6 (Table 4.1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from trackaccel.stats import Regression, speed_regression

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
) -> Regression:
    """Draw one site/class panel on ``ax`` and return the regression drawn.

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
    """
    x = obs["speed_kmh"].to_numpy().astype(float)
    y = obs["displacement_mm"].to_numpy().astype(float)
    reg = speed_regression(x, y, reference_speed_kmh=reference_speed_kmh)
    if values is not None and values.height:
        ax.plot(values["speed_kmh"].to_numpy(), values["displacement_mm"].to_numpy(), ".", color="0.75",
                ms=4, label="each value", zorder=1)
    label = {"run": "per-run maximum", "bogie": "per-bogie maximum", "value": "each value"}.get(unit, unit)
    ax.plot(x, y, "o", color="C0", ms=5, label=f"{label} (n={x.size})", zorder=3)
    lo_v = min([reference_speed_kmh, *(x.tolist() or [reference_speed_kmh])]) - 5
    hi_v = max([reference_speed_kmh, *(x.tolist() or [reference_speed_kmh])]) + 5
    if reg.has_line:
        grid = np.linspace(lo_v, hi_v, 100)
        yhat, blo, bhi = reg.band(grid)
        ax.plot(grid, yhat, "-", color="C0", lw=1.5, label=f"least squares ({reg.slope * 10:+.3f} mm per 10 km/h)")
        if np.all(np.isfinite(blo)):
            ax.fill_between(grid, blo, bhi, color="C0", alpha=0.15, label="95% band (mean response)")
    if np.isfinite(reg.at_speed):
        err = None
        if np.isfinite(reg.ci_low):
            err = [[reg.at_speed - reg.ci_low], [reg.ci_high - reg.at_speed]]
        ax.errorbar([reference_speed_kmh], [reg.at_speed], yerr=err, fmt="D", color="C3", capsize=4, zorder=4,
                    label=f"estimate at {reference_speed_kmh:g} km/h: {reg.at_speed:.2f} mm")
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
    tops = [*y.tolist(), reg.at_speed, table_4_3_mm or 0.0]
    if values is not None and values.height:
        tops += values["displacement_mm"].to_list()
    if cork is not None and cork.height:
        tops += cork["max_displacement_mm"].to_list()
    top = max([t for t in tops if t is not None and np.isfinite(t)] or [1.0])
    ax.set_ylim(0, 1.35 * top)
    ax.grid(alpha=0.3)
    if reg.method != "regression":
        ax.text(0.02, 0.02, reg.method, transform=ax.transAxes, fontsize=7, color="C3")
    elif np.isfinite(reg.ci_high) and reg.ci_high > 1.35 * top:
        ax.text(0.02, 0.02, f"95% CI at {reference_speed_kmh:g} km/h: [{reg.ci_low:.2f}, {reg.ci_high:.2f}] mm",
                transform=ax.transAxes, fontsize=7, color="C3")
    if legend:
        ax.legend(fontsize=6, loc="upper left", framealpha=0.8)
    return reg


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
) -> Figure:
    """A grid of panels, one row per class and one column per site (Figs 4.20-4.27 together).

    ``obs`` and ``values`` hold all sites and classes (columns ``site``, ``vehicle_class``,
    ``speed_kmh``, ``displacement_mm``); ``table_4_3`` maps (site, class) to Table 4.3 [mm];
    ``cork`` is Table 4.1 (all sites).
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
                legend=False,
            )
    handles, labels = axes[0, 0].get_legend_handles_labels()
    keep = [(h, lab.split(":")[0].split(" (n=")[0].split(" (")[0]) for h, lab in zip(handles, labels, strict=False)]
    fig.legend([h for h, _ in keep], [lab for _, lab in keep], loc="outside lower center", ncol=len(keep), fontsize=8)
    return fig

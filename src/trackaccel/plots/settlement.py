"""Figures of the settlement study (thesis Figures 6.6-6.13).

Every function takes a :class:`~trackaccel.settlement.SettlementResult` and returns a matplotlib
Figure (Agg). :func:`save_figures` writes them all as PNG (atomically).

References
----------
Thesis section 6.3: Figure 6.6 (ballast energy per sleeper), 6.7-6.9 (cumulative energy per
site), 6.10 (settlement against energy, regression), 6.11-6.13 (peak energy per cell).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from trackaccel.fsutil import atomic_path  # noqa: E402

_LOAD_COLOURS = {5.8: "tab:green", 14.0: "tab:blue", 21.0: "tab:red"}


def _site_label(res: Any) -> str:
    return f"site {res.site}" if res.site is not None else "site"


def _shade_partial(ax: Any, res: Any) -> None:
    off = np.asarray(res.sleeper_offsets)
    for o, ok in zip(off, res.complete, strict=True):
        if not ok:
            ax.axvspan(o - 0.5, o + 0.5, color="0.92", zorder=0, lw=0)


def energy_diagram(res: Any) -> Figure:
    """Ballast energy per sleeper for one bogie of every traffic cell (thesis Fig. 6.6).

    Solid: over the defect; dotted: over perfect rail. Grey bands mark sleepers the bogie did not
    pass fully in the run (their energy is partial).
    """
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    off = np.asarray(res.sleeper_offsets)
    d = res.defect_rail
    _shade_partial(ax, res)
    for c in res.cells:
        col = _LOAD_COLOURS.get(float(c.cell.axle_load_t), None)
        ls = "-" if c.cell.model_direction == "forward" else "--"
        ax.plot(off, c.energy_j[:, d], ls, color=col, lw=1.0, alpha=0.85,
                label=f"{c.cell.direction[:1].upper()} {c.cell.speed_kmh:g} km/h {c.cell.axle_load_t:g} t")
        ax.plot(off, c.energy_perfect_j[:, d], ":", color=col, lw=0.8, alpha=0.6)
    ax.set_xlabel("sleeper (offset from the defect sleeper)")
    ax.set_ylabel("ballast energy per bogie [J]")
    ax.set_title(f"Ballast energy loss per bogie, {_site_label(res)} ({res.defect}); dotted: perfect rail")
    ax.legend(fontsize=6, ncol=3, loc="upper left")
    ax.grid(alpha=0.3)
    return fig


def cumulative_energy(res: Any) -> Figure:
    """Total ballast energy per sleeper over the traffic period (thesis Figs 6.7-6.9)."""
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    off = np.asarray(res.sleeper_offsets)
    e = np.asarray(res.energy_j_per_sleeper) / 1e3
    ep = np.asarray(res.energy_perfect_j_per_sleeper) / 1e3
    _shade_partial(ax, res)
    ax.bar(off, e, width=0.7, color="tab:brown", label=f"over the defect ({res.defect})")
    ax.plot(off, ep, "o-", color="k", ms=3, lw=1, label="over perfect rail")
    ax.set_xlabel("sleeper (offset from the defect sleeper)")
    ax.set_ylabel("ballast energy over the period [kJ]")
    ax.set_title(f"Cumulative ballast energy loss, {_site_label(res)}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return fig


def settlement_profile(res: Any, survey: Any = None) -> Figure:
    """Predicted settlement per sleeper, total and differential, with surveyed points if given."""
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    off = np.asarray(res.sleeper_offsets)
    _shade_partial(ax, res)
    ax.plot(off, res.settlement_mm_per_sleeper, "o-", color="tab:blue", ms=3, label="predicted settlement")
    ax.plot(off, res.differential_settlement_mm_per_sleeper, "s--", color="tab:red", ms=3,
            label="differential (defect minus perfect rail)")
    if survey:
        last = max(p.date for p in survey)
        pts = [(p.sleeper, p.settlement_mm) for p in survey if p.date == last]
        if pts:
            x, y = zip(*pts, strict=True)
            ax.plot(x, y, "k^", ms=4, label=f"survey {last.isoformat()}")
    ax.invert_yaxis()
    ax.set_xlabel("sleeper (offset from the defect sleeper)")
    ax.set_ylabel("settlement [mm] (down)")
    how = "survey regression" if res.regression is not None else f"{res.rate_mm_per_mj:g} mm/MJ"
    ax.set_title(f"Predicted settlement, {_site_label(res)} ({how})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def settlement_vs_energy(res: Any) -> Figure:
    """Settlement against ballast energy with the regression or rate line (thesis Fig. 6.10)."""
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    e = np.asarray(res.energy_j_per_sleeper) / 1e6
    if res.regression is not None:
        r = res.regression
        ax.plot(r.energy_mj, r.settlement_mm, "o", color="tab:blue", ms=4, label="survey points")
        x = np.linspace(0, max(max(r.energy_mj), float(e.max())) * 1.05, 50)
        ax.plot(x, r.intercept_mm + r.slope_mm_per_mj * x, "k-",
                label=f"regression: {r.slope_mm_per_mj:.1f} mm/MJ (r$^2$ {r.r2:.2f})")
    else:
        x = np.linspace(0, float(e.max()) * 1.05, 50)
        ax.plot(e, res.settlement_mm_per_sleeper, "o", color="tab:blue", ms=4, label="sleepers (predicted)")
        ax.plot(x, res.rate_mm_per_mj * x, "k-", label=f"rate {res.rate_mm_per_mj:g} mm/MJ (thesis 6.3)")
    ax.set_xlabel("ballast energy over the period [MJ]")
    ax.set_ylabel("settlement [mm]")
    ax.set_title(f"Settlement and energy loss, {_site_label(res)}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def energy_sensitivity(res: Any) -> Figure:
    """Peak per-bogie sleeper energy against speed, by axle load and direction (Figs 6.11-6.13)."""
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    d = res.defect_rail
    groups: dict[tuple[float, str], list[tuple[float, float, float]]] = {}
    for c in res.cells:
        groups.setdefault((float(c.cell.axle_load_t), c.cell.direction), []).append(
            (c.cell.speed_kmh, float(np.max(c.energy_j[:, d])), float(np.max(c.energy_perfect_j[:, d]))))
    for (load, direction), pts in sorted(groups.items()):
        pts.sort()
        v, e, ep = (np.asarray(a) for a in zip(*pts, strict=True))
        col = _LOAD_COLOURS.get(load, None)
        mk = "o-" if direction in ("westbound", "forward") else "s--"
        ax.plot(v, e, mk, color=col, ms=4, label=f"{load:g} t {direction}")
        ax.plot(v, ep, ":", color=col, lw=0.8)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("peak sleeper energy per bogie [J]")
    ax.set_title(f"Ballast energy loss by cell, {_site_label(res)}; dotted: perfect rail")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


#: File stem -> figure function, in the thesis's order.
FIGURES = {
    "energy-per-bogie": energy_diagram,
    "cumulative-energy": cumulative_energy,
    "settlement-vs-energy": settlement_vs_energy,
    "energy-by-cell": energy_sensitivity,
    "settlement-profile": settlement_profile,
}


def save_figures(res: Any, out_dir: str | os.PathLike[str], dpi: int = 110) -> list[Path]:
    """Write every settlement figure as PNG into ``out_dir`` (atomically); return the paths."""
    out_dir = Path(out_dir)
    paths = []
    for stem, fn in FIGURES.items():
        fig = fn(res)
        target = out_dir / f"site{res.site if res.site is not None else ''}-{stem}.png"
        try:
            with atomic_path(target) as tmp:
                fig.savefig(tmp, dpi=dpi, format="png")
        finally:
            plt.close(fig)
        paths.append(target)
    return paths

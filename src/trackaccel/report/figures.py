"""The report's own figures (matplotlib, Agg): tones with their peaks, displacement, damping
peaks, stiffness fit, energy and settlement. Each function returns a Figure."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from trackaccel.report.inputs import TONE_PEAK_V, RunResult, ToneCalibration
from trackaccel.signal.damping import DampingResult, peak_series


def tone_figure(cal: ToneCalibration, *, cycles_shown: int = 6) -> Figure:
    """The calibration tone with its detected per-cycle peaks (thesis Figures 4.4-4.6).

    Top: the whole record with every detected positive and negative peak; bottom: a few cycles
    from the middle of the tone, with the estimated peak voltages as lines.
    """
    x = np.asarray(cal.samples, dtype=float)
    if cal.fs is None:
        raise ValueError("a tone figure needs the tone's samples and sampling rate")
    fs = float(cal.fs)
    t = cal.t0 + np.arange(x.size) / fs
    # hysteresis at a quarter of the tone's half range: one peak per half cycle whatever the level
    half_range = 0.5 * float(np.percentile(x, 99.5) - np.percentile(x, 0.5)) or TONE_PEAK_V
    up, lo = peak_series(x, fs, baseline=float(np.median(x)), threshold=0.25 * half_range)
    fig = Figure(figsize=(8.0, 4.6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1)
    step = max(1, x.size // 20000)
    ax1.plot(t[::step], x[::step], color="0.5", lw=0.4)
    ax1.plot(cal.t0 + up.times, up.values, ".", color="tab:red", ms=2, label=f"positive peaks ({len(up)})")
    ax1.plot(cal.t0 + lo.times, lo.values, ".", color="tab:blue", ms=2, label=f"negative peaks ({len(lo)})")
    ax1.set_ylabel("tone [V]")
    ax1.set_xlabel("time [s]")
    ax1.legend(fontsize=7, loc="upper right")
    ax1.set_title(
        f"Run {cal.run}, channel {cal.channel if cal.channel is not None else '?'}, {cal.date}: "
        f"+-{TONE_PEAK_V} V tone as replayed", fontsize=9,
    )
    f = cal.tone_frequency_hz
    if not f and len(up) > 2:
        f = 1.0 / float(np.median(np.diff(up.times)))
    if f and len(up) > 2:
        mid = float(up.times[len(up) // 2])
        span = cycles_shown / f
        sel = (t >= cal.t0 + mid - span / 2) & (t <= cal.t0 + mid + span / 2)
        ax2.plot(t[sel], x[sel], color="0.3", lw=0.8)
        su = (cal.t0 + up.times >= t[sel][0]) & (cal.t0 + up.times <= t[sel][-1])
        sl = (cal.t0 + lo.times >= t[sel][0]) & (cal.t0 + lo.times <= t[sel][-1])
        ax2.plot(cal.t0 + up.times[su], up.values[su], "^", color="tab:red", ms=5)
        ax2.plot(cal.t0 + lo.times[sl], lo.values[sl], "v", color="tab:blue", ms=5)
    ax2.axhline(cal.positive_peak_v, color="tab:red", lw=0.8, ls="--", label=f"Vpos = {cal.positive_peak_v:.4f} V")
    ax2.axhline(cal.negative_peak_v, color="tab:blue", lw=0.8, ls="--", label=f"Vneg = {cal.negative_peak_v:.4f} V")
    ax2.set_ylabel("tone [V]")
    ax2.set_xlabel("time [s]")
    ax2.legend(fontsize=7, loc="upper right")
    ax2.set_title(f"{cycles_shown} cycles; factor {cal.factor:.1f} m/s^2 per V ({cal.quality})", fontsize=9)
    return fig


def displacement_figure(r: RunResult) -> Figure:
    """Displacement against time with its peaks (after the thesis's Figure 4.19)."""
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    ax = fig.add_subplot()
    t = np.asarray(r.time_s, dtype=float)
    d = np.asarray(r.displacement_mm, dtype=float)
    ax.plot(t, d, color="tab:blue", lw=0.8)
    i_dn, i_up = int(np.argmin(d)), int(np.argmax(d))
    ax.plot(t[i_dn], d[i_dn], "v", color="tab:red", ms=6, label=f"down {r.peak_down_mm:.3f} mm")
    ax.plot(t[i_up], d[i_up], "^", color="tab:green", ms=6, label=f"up {r.peak_up_mm:.3f} mm")
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("displacement [mm]")
    win = f" window {r.window}" if r.window else ""
    spd = f", {r.speed_kmh:g} km/h" if r.speed_kmh is not None else ""
    ax.set_title(f"R{r.run}{win}: {r.vehicles or 'record'}{spd}, {r.position}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, lw=0.3)
    return fig


def damping_peaks_figure(results: list[tuple[str, DampingResult]]) -> Figure:
    """Peak magnitude against cycle number on a log axis, one line per series (Tables 4.5/4.6).

    A straight line on this plot is an exponential decay; its slope per cycle is the
    logarithmic decrement.
    """
    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    ax = fig.add_subplot()
    markers = {"upper": "^", "lower": "v"}
    for label, res in results:
        for s in res.series:
            ax.semilogy([0, s.n_cycles], [abs(s.x0), abs(s.xn)], marker=markers.get(s.sign, "o"), lw=1.2,
                        label=f"{label} {s.sign}: zeta {100 * s.damping_ratio:.1f} %, thesis {100 * s.thesis_decrement:.1f} %")
    ax.set_xlabel("cycles after the first peak [-]")
    ax.set_ylabel("|peak| [V]")
    ax.set_title("Free-vibration peaks (log scale): slope = logarithmic decrement per cycle", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", lw=0.3)
    return fig


def fit_figure(fit: dict[str, Any]) -> Figure:
    """Model peak displacement against ballast stiffness per vehicle, with the targets."""
    fig = Figure(figsize=(7.0, 3.8), layout="constrained")
    ax = fig.add_subplot()
    for v in fit.get("vehicles", []):
        kb = np.asarray(v.get("grid_kb_n_per_m") or [], dtype=float)
        mm = np.asarray(v.get("grid_mm") or [], dtype=float)
        if kb.size:
            line, = ax.plot(kb / 1e6, mm, "o-", ms=3, lw=1, label=f"model, {v.get('vehicle')}")
            col = line.get_color()
        else:
            col = None
        if v.get("target_mm") is not None:
            ax.axhline(v["target_mm"], color=col, ls="--", lw=0.8, label=f"target {v.get('vehicle')} {v['target_mm']:.2f} mm")
        if v.get("kb_n_per_m") is not None:
            ax.axvline(v["kb_n_per_m"] / 1e6, color=col, ls=":", lw=0.8)
    if fit.get("kb_n_per_m") is not None:
        ax.axvline(fit["kb_n_per_m"] / 1e6, color="k", lw=1.2, label=f"fitted kb {fit['kb_n_per_m'] / 1e6:.1f} MN/m")
    if fit.get("thesis_kb_n_per_m"):
        ax.axvline(fit["thesis_kb_n_per_m"] / 1e6, color="tab:red", lw=1, ls="-.",
                   label=f"thesis {fit['thesis_kb_n_per_m'] / 1e6:.0f} MN/m")
    ax.set_xlabel("ballast stiffness kb [MN/m]")
    ax.set_ylabel("peak sleeper displacement [mm]")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    return fig


def settlement_figure(st: dict[str, Any]) -> Figure:
    """Energy per sleeper (defect and perfect rail) and settlement per sleeper (Figs 6.6-6.13)."""
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    e = np.asarray(st.get("energy_j_per_sleeper") or [], dtype=float)
    x = np.asarray(st.get("sleeper_offsets") or np.arange(e.size), dtype=float)
    ep = np.asarray(st.get("energy_perfect_j_per_sleeper") or [], dtype=float)
    w = 0.4
    ax1.bar(x - w / 2, e / 1e6, width=w, label="over the defect")
    if ep.size == e.size and ep.size:
        ax1.bar(x + w / 2, ep / 1e6, width=w, label="perfect rail")
    ax1.set_ylabel("ballast energy [MJ]")
    ax1.legend(fontsize=7)
    ax1.grid(True, lw=0.3)
    s = np.asarray(st.get("settlement_mm_per_sleeper") or [], dtype=float)
    ds = np.asarray(st.get("differential_settlement_mm_per_sleeper") or [], dtype=float)
    if s.size:
        ax2.bar(x - w / 2, s, width=w, label="settlement")
    if ds.size == s.size and ds.size:
        ax2.bar(x + w / 2, ds, width=w, label="differential (due to the defect)")
    ax2.set_ylabel("settlement [mm]")
    ax2.set_xlabel("sleeper (0 = nearest the defect) [-]")
    ax2.legend(fontsize=7)
    ax2.grid(True, lw=0.3)
    return fig

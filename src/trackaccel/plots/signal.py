"""Figures of the signal chain: final displacement (Fig 4.19), stages (Figs 4.7-4.18), tone.

References
----------
Thesis 4.8 (Figures 4.4-4.6, the recorded +/-1.414 V tone), 4.9 (Figures 4.7-4.18, the stages
of FFTINT, and 4.19, the final graph titled with run, vehicle, speed and location).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path
from trackaccel.record import Record
from trackaccel.signal.calibrate import CalibrationResult
from trackaccel.signal.integrate import DisplacementResult


def record_title(record: Record, *, vehicle: str | None = None, speed_kmh: float | None = None, extra: str | None = None) -> str:
    """Title in the thesis's style: run, vehicle, speed, site, date, file.

    Missing items are left out. ``vehicle`` and ``speed_kmh`` default to ``meta.extra``'s
    ``vehicle`` and ``speed_kmh``.
    """
    m = record.meta
    vehicle = vehicle if vehicle is not None else m.extra.get("vehicle")
    speed_kmh = speed_kmh if speed_kmh is not None else m.extra.get("speed_kmh")
    run = f"R{m.run}{m.extra.get('letter', '')}" if m.run is not None else None
    parts = [
        run,
        str(vehicle) if vehicle else None,
        f"{float(speed_kmh):g} km/h" if speed_kmh not in (None, "") else None,
        f"site {m.site}" if m.site is not None else None,
        m.date or None,
        Path(m.source).name if m.source else None,
        extra,
    ]
    return ", ".join(p for p in parts if p)


def displacement_figure(
    result: DisplacementResult,
    *,
    title: str | None = None,
    vehicle: str | None = None,
    speed_kmh: float | None = None,
    show_peaks: bool = True,
) -> Figure:
    """The final displacement graph (thesis Fig 4.19): time [s] against displacement [mm].

    Parameters
    ----------
    result : DisplacementResult
        From :func:`trackaccel.signal.integrate.displacement`.
    title : str, optional
        Default: run, vehicle, speed, site, date and file (:func:`record_title`).
    vehicle, speed_kmh : optional
        For the default title.
    show_peaks : bool
        Mark the downward and upward peaks and shade the section they were taken from.

    Returns
    -------
    matplotlib.figure.Figure
    """
    r = result.record
    t = r.time
    d_mm = 1000.0 * r.samples
    fig = Figure(figsize=(8.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, d_mm, lw=0.8, color="C0")
    if show_peaks:
        a, b = result.peak_region
        ax.axvspan(t[a], t[b - 1], color="0.9", zorder=0, label="peak section")
        p = result.peaks
        ax.plot(t[p.i_down], d_mm[p.i_down], "v", color="C3", label=f"down {result.peak_down_mm:.2f} mm")
        ax.plot(t[p.i_up], d_mm[p.i_up], "^", color="C2", label=f"up {result.peak_up_mm:.2f} mm")
        ax.legend(loc="best", fontsize=8)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Displacement [mm] (positive up)")
    hp = result.params.get("highpass_hz")
    sub = f"{result.method}" + (f", high-pass {hp:g} Hz" if hp else ", no high-pass")
    ax.set_title(title if title is not None else record_title(r, vehicle=vehicle, speed_kmh=speed_kmh), fontsize=10)
    fig.text(0.99, 0.01, sub, ha="right", va="bottom", fontsize=7, color="0.4")
    fig.tight_layout()
    return fig


def stages_figure(result: DisplacementResult, *, title: str | None = None, max_freq_hz: float = 1000.0) -> Figure:
    """The stages of the chain (thesis Figs 4.7-4.18) in one figure.

    Panels: raw input (volts), acceleration (scaled and end-point corrected), windowed
    acceleration with the window, acceleration and displacement spectra, displacement before and
    after the high-pass.

    Parameters
    ----------
    result : DisplacementResult
        Computed with ``keep_stages=True``.
    title : str, optional
    max_freq_hz : float [Hz]
        Upper limit of the spectrum panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    st = result.stages
    if not st:
        raise ParameterError("stages_figure needs a result computed with keep_stages=True")
    r = result.record
    t = r.time
    fig = Figure(figsize=(8.5, 11.0), dpi=100)
    axs = fig.subplots(5, 1)
    axs[0].plot(t, st["input"], lw=0.5, color="0.3")
    axs[0].set_ylabel(f"input [{st.get('input_units', 'V')}]")
    axs[0].set_title(title if title is not None else record_title(r), fontsize=10)
    axs[1].plot(t, st["acceleration"], lw=0.5, color="C0", label="scaled")
    axs[1].plot(t, st["detrended"], lw=0.5, color="C1", alpha=0.7, label="end-point corrected")
    axs[1].set_ylabel("acceleration [m/s²]")
    axs[1].legend(fontsize=7, loc="upper right")
    axs[2].plot(t, st["windowed"], lw=0.5, color="C0")
    ax2b = axs[2].twinx()
    ax2b.plot(t, st["window"], lw=0.8, color="C3")
    ax2b.set_ylim(-0.05, 1.1)
    ax2b.set_ylabel("window", color="C3")
    axs[2].set_ylabel("windowed [m/s²]")
    f = st["freq_hz"]
    keep = (f > 0) & (f <= max_freq_hz)
    axs[3].semilogy(f[keep], np.maximum(st["acc_spectrum"][keep], 1e-30), lw=0.6, color="C0", label="|A(f)| [m/s²]")
    axs[3].semilogy(f[keep], np.maximum(st["disp_spectrum"][keep], 1e-30), lw=0.6, color="C2", label="|D(f)| [m]")
    top = max(float(np.max(st["acc_spectrum"][keep], initial=0)), float(np.max(st["disp_spectrum"][keep], initial=0)))
    if top > 0:
        axs[3].set_ylim(top * 1e-12, top * 3)
    axs[3].set_xlabel("frequency [Hz]")
    axs[3].set_ylabel("spectrum")
    axs[3].legend(fontsize=7, loc="upper right")
    axs[4].plot(t, 1000 * st["raw_displacement"], lw=0.6, color="0.6", label="before high-pass")
    axs[4].plot(t, 1000 * r.samples, lw=0.8, color="C0", label="final")
    axs[4].set_ylabel("displacement [mm]")
    axs[4].set_xlabel("time [s]")
    axs[4].legend(fontsize=7, loc="upper right")
    for ax in axs:
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    return fig


def calibration_figure(record: Record, result: CalibrationResult, *, cycles: float = 8.0, title: str | None = None) -> Figure:
    """The recorded tone with the detected positive and negative peaks (thesis Figs 4.4-4.6).

    Parameters
    ----------
    record : Record
        The tone [V].
    result : CalibrationResult
    cycles : float
        Tone cycles shown (from the start of the record).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = record.time
    x = record.samples
    f = result.tone_frequency_hz
    if np.isfinite(f) and f > 0:
        m = min(record.n, max(16, int(cycles * record.fs / f)))
    else:
        m = min(record.n, 2000)
    fig = Figure(figsize=(8.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t[:m], x[:m], ".-", lw=0.6, ms=2, color="C0", label="tone")
    if np.isfinite(result.positive_peak_v):
        ax.axhline(result.positive_peak_v, color="C2", lw=1, label=f"+ peak {result.positive_peak_v:.4f} V")
        ax.axhline(result.negative_peak_v, color="C3", lw=1, label=f"- peak {result.negative_peak_v:.4f} V")
        ax.axhline(result.dc_offset_v, color="0.5", lw=0.6, ls="--", label=f"offset {result.dc_offset_v:.4f} V")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Voltage [V]")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="upper right")
    q = result.quality + (": " + "; ".join(result.reasons) if result.reasons else "")
    fac = f"factor {result.calibration_factor:.1f} m/s² per V" if np.isfinite(result.calibration_factor) else "no factor"
    ax.set_title(title if title is not None else f"{record_title(record)}\n{fac}, {f:.4g} Hz, {q}", fontsize=9)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save a figure atomically (PNG/PDF/SVG by suffix)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)
    return path

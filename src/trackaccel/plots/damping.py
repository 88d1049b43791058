"""Figures of a damping estimate: the free-vibration stretch, its peaks and the fitted envelope.

References
----------
Thesis section 4.11.5, Figures 4.29 and 4.30 (voltage of the free vibration with three upper and
three lower peaks).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from trackaccel.signal.damping import DampingResult


def plot_damping(
    x: np.ndarray,
    fs: float,
    result: DampingResult,
    *,
    t0: float = 0.0,
    units: str = "V",
    title: str | None = None,
    context_s: float | None = None,
) -> Figure:
    """The stretch with its upper and lower peaks, the fitted curve and the fitted envelope.

    Parameters
    ----------
    x : ndarray [units]
        The whole record the result was computed from.
    fs : float [Hz]
        Sample rate.
    result : DampingResult
        From :func:`trackaccel.signal.damping.analyse_damping` (``method == "record"``).
    t0 : float [s]
        Time of the first sample (for the time axis).
    units : str
        Unit of ``x`` for the axis label.
    title : str, optional
        Figure title (default: the standard damping ratio, the thesis decrement and frequency).
    context_s : float, optional [s]
        Record shown before and after the stretch (default: a quarter of the stretch).

    Returns
    -------
    matplotlib.figure.Figure
    """
    x = np.asarray(x, dtype=float)
    fig = Figure(figsize=(8.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    st = result.stretch
    if st is None:
        ax.text(0.5, 0.5, "damping from given peaks: no record to show", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    span = (st.stop - st.start) / fs
    ctx = 0.25 * span if context_s is None else float(context_s)
    i0 = max(0, int(st.start - ctx * fs))
    i1 = min(x.size, int(st.stop + ctx * fs))
    t = t0 + np.arange(i0, i1) / fs
    ax.plot(t, x[i0:i1], color="0.55", lw=0.8, label="record")
    ax.axvspan(t0 + st.start / fs, t0 + st.stop / fs, color="tab:blue", alpha=0.07, label="free vibration")
    if result.fit is not None:
        tf = t0 + np.arange(st.start, st.stop) / fs
        tm = tf - t0
        ax.plot(tf, result.fit.model(tm), color="tab:blue", lw=1.0, label="fitted decaying sinusoid")
        env = result.fit.envelope(tm)
        ax.plot(tf, result.fit.offset + env, color="tab:red", lw=1.2, ls="--", label="fitted envelope")
        ax.plot(tf, result.fit.offset - env, color="tab:red", lw=1.2, ls="--")
    if result.upper is not None and len(result.upper):
        ax.plot(t0 + result.upper.times, result.upper.values, "^", color="tab:green", ms=6, label="upper peaks")
    if result.lower is not None and len(result.lower):
        ax.plot(t0 + result.lower.times, result.lower.values, "v", color="tab:purple", ms=6, label="lower peaks")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"signal [{units}]")
    if title is None:
        f = f", f_d = {result.frequency_hz:.1f} Hz" if result.frequency_hz else ""
        fit = ""
        if result.fit is not None:
            fit = f"; fit {100 * result.fit.damping_ratio:.1f} ± {100 * result.fit.damping_ratio_sd:.1f} %"
        title = (
            f"damping ratio {100 * result.damping_ratio:.1f} % of critical over {result.n_cycles} cycles{fit}{f}\n"
            f"(thesis convention (1/n) log10(x0/xn): {result.thesis_decrement_percent:.1f} %)"
        )
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    return fig

"""The displacement figure of one bogie window (optional: matplotlib only when asked for).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.fsutil import atomic_path

if TYPE_CHECKING:  # only for annotations: process imports this module
    from trackaccel.batch.process import RunTask

log = logging.getLogger("trackaccel")


def _plot_path(task: RunTask, letter: str) -> Path:
    if task.plots_dir is None:
        raise ParameterError(f"run {task.run}: no figures folder was given")
    return Path(task.plots_dir) / f"site={task.site}" / f"R{task.run}{letter}.png"


def window_figure(res, window: tuple[int, int], rows: list[dict[str, Any]], truth: np.ndarray | None = None,
                  title: str | None = None):
    """Displacement of one window [mm] against time [s], with each vehicle's peak and the truth.

    Parameters
    ----------
    res : DisplacementResult
    window : (int, int) [samples]
    rows : list of dict
        The window's table rows (segments and peaks).
    truth : ndarray [m], optional
        True displacement of the whole record.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure  # deferred: matplotlib only when a figure is asked for

    r = res.record
    s, e = window
    t = np.arange(s, e) / r.fs
    fig = Figure(figsize=(8.0, 4.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, 1e3 * r.samples[s:e], lw=0.9, color="C0", label=f"{res.method} ({res.preset or 'custom'})")
    if truth is not None:
        ax.plot(t, 1e3 * truth[s:e], lw=0.8, color="k", ls="--", label="truth (synthetic)")
    for i, row in enumerate(rows):
        a, b = row["segment_start"], row["segment_end"]
        ax.axvspan(a / r.fs, (b - 1) / r.fs, color=("0.93" if i % 2 == 0 else "0.86"), zorder=0)
        ax.text((a + b) / 2 / r.fs, 0.02, f"{row['vehicle']} {row['peak_displacement_mm']:.2f} mm",
                transform=ax.get_xaxis_transform(), ha="center", fontsize=8)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Sleeper displacement [mm] (up +)")
    ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _save_window_plot(task, letter, res, window, rows, truth) -> None:
    fig = window_figure(res, window, rows, truth,
                        title=f"R{task.run}{letter}  site {task.site}  {task.speed_kmh:g} km/h  "
                              f"{rows[0]['vehicles'] if rows else ''}")
    with atomic_path(_plot_path(task, letter)) as tmp:
        fig.savefig(tmp, format="png", dpi=100)

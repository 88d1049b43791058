"""Figures of the signal chain carry the thesis's labels and the computed numbers."""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.plots.signal import (
    calibration_figure,
    displacement_figure,
    record_title,
    stages_figure,
)
from trackaccel.record import ChannelMeta, Record
from trackaccel.signal.calibrate import calibrate
from trackaccel.signal.integrate import displacement

FS = 32000.0


def result(keep_stages=True):
    t = np.arange(18000) / FS
    d = -1e-4 * np.exp(-(((t - 0.3) / 0.003) ** 2))
    a = np.gradient(np.gradient(d, t), t)
    meta = ChannelMeta(run=97, site=2, date="1990-11-13", source="/x/R97Z.txt",
                       extra={"vehicle": "AQMH 4228", "speed_kmh": 110, "letter": "Z"})
    return displacement(Record(a / 1925, FS, meta=meta), factor=1925, highpass_hz=0, keep_stages=keep_stages, preset="thesis")


def test_displacement_figure_is_fig_4_19():
    res = result()
    fig = displacement_figure(res)
    ax = fig.axes[0]
    assert ax.get_title() == "R97Z, AQMH 4228, 110 km/h, site 2, 1990-11-13, R97Z.txt"
    assert ax.get_xlabel() == "Time [s]" and ax.get_ylabel().startswith("Displacement [mm]")
    line = ax.get_lines()[0]
    np.testing.assert_allclose(line.get_ydata(), 1000 * res.record.samples)
    down = [ln for ln in ax.get_lines() if ln.get_marker() == "v"][0]
    assert down.get_ydata()[0] == pytest.approx(-res.peak_down_mm)


def test_stages_figure_has_five_panels_and_needs_stages():
    fig = stages_figure(result())
    labels = [ax.get_ylabel() for ax in fig.axes]
    for want in ("input [V]", "acceleration [m/s²]", "windowed [m/s²]", "spectrum", "displacement [mm]"):
        assert want in labels
    with pytest.raises(ParameterError):
        stages_figure(result(keep_stages=False))


def test_calibration_figure_marks_the_peaks():
    t = np.arange(8000) / FS
    rec = Record(0.01 + 0.73 * np.sin(2 * np.pi * 1000 * t), FS, meta=ChannelMeta(run=85))
    cal = calibrate(rec)
    ax = calibration_figure(rec, cal).axes[0]
    levels = sorted(ln.get_ydata()[0] for ln in ax.get_lines()[1:])
    assert levels[0] == pytest.approx(cal.negative_peak_v) and levels[-1] == pytest.approx(cal.positive_peak_v)
    assert "R85" in ax.get_title() and "good" in ax.get_title()


def test_title_leaves_out_missing_items():
    assert record_title(Record(np.zeros(3), FS)) == ""
    assert record_title(Record(np.zeros(3), FS, meta=ChannelMeta(run=5, site=1))) == "R5, site 1"

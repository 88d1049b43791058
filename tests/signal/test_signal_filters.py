"""The zero-phase Butterworth high-pass (thesis 4.9.13): -6 dB at the corner, zero phase."""

from __future__ import annotations

import numpy as np
import pytest

from trackaccel.errors import ParameterError
from trackaccel.signal.filters import (
    butter_highpass_sos,
    highpass_gain_zero_phase,
    highpass_zero_phase,
)
from trackaccel.signal.window import remove_endpoint_line

FS = 32000.0


def steady_gain_and_lag(f, fc=15.0, order=4, seconds=4.0):
    t = np.arange(int(seconds * FS)) / FS
    x = np.sin(2 * np.pi * f * t)
    y = highpass_zero_phase(x, FS, fc, order)
    mid = slice(len(t) // 4, 3 * len(t) // 4)  # away from the edge transients
    # least-squares amplitude of the in-phase and quadrature parts
    s, c = np.sin(2 * np.pi * f * t[mid]), np.cos(2 * np.pi * f * t[mid])
    a_in = 2 * np.mean(y[mid] * s)
    a_q = 2 * np.mean(y[mid] * c)
    return np.hypot(a_in, a_q), np.arctan2(a_q, a_in)


def test_minus_6_db_at_the_corner_and_zero_phase():
    g, phase = steady_gain_and_lag(15.0)
    # forward-backward 4th order Butterworth: |H|^2 = 1/2 at fc (-6.02 dB); 0.5 % covers the
    # finite averaging window (60 whole cycles, leakage < 1e-3)
    assert g == pytest.approx(0.5, rel=5e-3)
    assert 20 * np.log10(g) == pytest.approx(-6.02, abs=0.05)
    assert abs(phase) < 1e-3  # zero phase (rad)


@pytest.mark.parametrize("f", [5.0, 10.0, 30.0, 100.0])
def test_gain_follows_the_squared_butterworth_response(f):
    g, phase = steady_gain_and_lag(f)
    assert g == pytest.approx(highpass_gain_zero_phase(np.array([f]), 15.0, 4)[0], rel=5e-3, abs=1e-4)
    assert abs(phase) < 2e-3


def test_corner_zero_is_off_and_bad_corners_raise():
    x = np.random.default_rng(0).normal(size=1000)
    np.testing.assert_array_equal(highpass_zero_phase(x, FS, 0.0), x)
    for bad in (-1.0, 16000.0, float("nan")):
        with pytest.raises(ParameterError):
            butter_highpass_sos(FS, bad, 4)
    with pytest.raises(ParameterError):
        butter_highpass_sos(FS, 15.0, 0)
    assert highpass_gain_zero_phase(np.array([15.0]), 15.0, 4)[0] == pytest.approx(0.5)


def test_endpoint_line_zeroes_both_ends():
    x = np.linspace(2.0, -3.0, 101) + np.sin(np.linspace(0, 7, 101))
    y = remove_endpoint_line(x)
    assert y[0] == pytest.approx(0.0, abs=1e-12) and y[-1] == pytest.approx(0.0, abs=1e-12)

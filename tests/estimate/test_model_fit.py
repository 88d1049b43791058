"""The model fit on records of its own model: a bogie's passing time is not held to the fit's grid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal as sps

from trackaccel.estimate.model_fit import model_fit_displacement
from trackaccel.estimate.templates import BogieSpec, bogie_response

FS = 32000.0
#: The fit's decimated grid at 32 kHz and a 30 Hz band top: 32000 // (32 * 30) = 33 samples.
GRID_STEP_S = 33 / FS
KB_TRUE = 35e6
SPEED = 110.0


def _record(frac: float):
    """One AQMH 4228 bogie (beam source, site 1, 35 MN/m) centred ``frac`` of a grid step past
    0.6 s, through the sensor's 1 Hz 2nd-order roll-off, no noise: (acc, true peak [mm], centre [s])."""
    spec = BogieSpec("aqmh4228")
    r = bogie_response(spec, SPEED, 1, KB_TRUE, FS, "beam")
    t = np.arange(int(1.25 * FS)) / FS
    tc = 0.6 + frac * GRID_STEP_S
    acc = -np.interp(t - tc, r.t, r.acc, left=0.0, right=0.0)
    disp = -np.interp(t - tc, r.t, r.disp, left=0.0, right=0.0)
    hp = sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos")
    return sps.sosfilt(hp, acc), float(-disp.min() * 1e3), tc


@pytest.mark.parametrize("frac", [0.0, 0.5, 0.75])
def test_bogie_between_grid_samples_is_fitted(frac):
    acc, true_mm, tc = _record(frac)
    disp, info = model_fit_displacement(acc, FS, bogies=(BogieSpec("aqmh4228"),), speed_kmh=SPEED, site=1,
                                        source="beam", kb_prior=(KB_TRUE, 1.5),
                                        kb_grid=(0.6 * KB_TRUE, KB_TRUE, 1.65 * KB_TRUE), speed_range=0.08)
    err = -disp.min() * 1e3 / true_mm - 1
    # The truth is the fit's own model without noise, so what is left is numerical: the template
    # grid's half-sample (15 us) rounding, the kb interpolation between grid points (a parabola
    # in log kb) and the parabola vertices of the time, kb and speed searches. Measured with
    # continuous times: |error| <= 0.13 %, kb within 0.06 %, time within 0.014 ms over four
    # grid phases. Held to the 1.03 ms grid (the code before) the same records gave -4.4 to
    # +0.3 % and time errors up to 0.45 ms, with kb up to +15 % off.
    assert abs(err) < 0.005, err
    assert abs(info["t_fit_s"][0] - tc) < 0.05e-3, info["t_fit_s"]
    assert info["kb_fit_n_per_m"] == pytest.approx(KB_TRUE, rel=0.01)
    assert info["speed_kmh"] == pytest.approx(SPEED, rel=0.002)

"""The model fit's band-pass (``model_fit._bandpass``) is scipy's ``sosfiltfilt`` bit for bit,
also when it skips the leading zeros of a padded template, and the template's roll-off started
at its first sample equals the roll-off of the padded template."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal as sps

from trackaccel.estimate.model_fit import _bandpass

FS, LO, HI = 32000.0, 2.0, 30.0


def _scipy(x):
    return sps.sosfiltfilt(sps.butter(2, [LO, HI], btype="bandpass", fs=FS, output="sos"), x)


def _padded(rng, pad=32000, n=14000):
    t = np.linspace(-1, 1, n)
    x = np.zeros(2 * pad + n)
    x[pad:pad + n] = np.exp(-20 * t**2) * np.sin(40 * t) + 1e-3 * rng.standard_normal(n)
    return x


@pytest.mark.parametrize("case", ["noise", "padded", "zeros", "leading zero only", "short"])
def test_bandpass_is_sosfiltfilt_bit_for_bit(case):
    rng = np.random.default_rng(12)
    x = {"noise": rng.standard_normal(50000), "padded": _padded(rng), "zeros": np.zeros(5000),
         "leading zero only": np.r_[0.0, rng.standard_normal(3000)], "short": rng.standard_normal(200)}[case]
    assert np.array_equal(_bandpass(x, FS, LO, HI), _scipy(x))  # the same bits, not merely close


def test_bandpass_refuses_what_scipy_refuses():
    with pytest.raises(ValueError, match="padlen"):
        _bandpass(np.ones(10), FS, LO, HI)


def test_rolloff_from_the_first_sample_equals_the_padded_rolloff():
    # what model_fit's components() does: the leading pad of zeros is not filtered
    rng = np.random.default_rng(5)
    x = _padded(rng, pad=3000, n=2000)
    hp = sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos")
    skipped = np.zeros_like(x)
    skipped[3000:] = sps.sosfilt(hp, x[3000:])
    assert np.array_equal(skipped, sps.sosfilt(hp, x))

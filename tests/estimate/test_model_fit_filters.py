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


@pytest.mark.parametrize("source", ["beam", "model"])
def test_combined_filtered_templates_agree_with_filtering_again(monkeypatch, source):
    # between stiffness grid points the fit combines the grid points' filtered templates instead
    # of filtering the combined templates (model_fit.COMBINE_FILTERED): every step is linear, so
    # the two routes differ by rounding only; the fitted stiffness (a parabola's vertex through
    # residuals that differ in their last bits) and the peak agree to 1e-8 (measured: ~4e-11).
    # The model's templates share one time axis at every stiffness (combined); the beam's reach
    # grows as the track softens, so the beam source filters again (the same bits).
    from trackaccel.estimate import model_fit as mf
    from trackaccel.estimate.templates import BogieSpec, bogie_response

    spec = BogieSpec("aqmh4228")
    r = bogie_response(spec, 100.0, 1, 30e6, FS, source, dt=2e-4 if source == "model" else None)
    t = np.arange(int(1.3 * FS)) / FS
    rng = np.random.default_rng(7)
    acc = -np.interp(t - 0.62, r.t, r.acc, left=0.0, right=0.0) + 0.02 * rng.standard_normal(t.size)
    acc = sps.sosfilt(sps.butter(2, 1.0, btype="highpass", fs=FS, output="sos"), acc)
    kw = dict(bogies=(spec,), speed_kmh=103.0, site=1, source=source, kb_grid=(15e6, 25e6, 40e6, 60e6),
              speed_range=0.08, template_dt=2e-4 if source == "model" else None)
    d1, i1 = mf.model_fit_displacement(acc, FS, **kw)
    monkeypatch.setattr(mf, "COMBINE_FILTERED", False)
    d0, i0 = mf.model_fit_displacement(acc, FS, **kw)
    assert 15e6 < i1["kb_fit_n_per_m"] < 60e6  # the fine grid ran between grid points (the route tested)
    if source == "beam":
        assert np.array_equal(d1, d0)  # templates of different lengths: filtered again
    else:
        assert not np.array_equal(d1, d0)  # the combined route ran (its last bits differ)
    assert i1["kb_fit_n_per_m"] == pytest.approx(i0["kb_fit_n_per_m"], rel=1e-8)
    assert -d1.min() == pytest.approx(-d0.min(), rel=1e-8)
    assert i1["peak_sigma_rel"] == pytest.approx(i0["peak_sigma_rel"], rel=1e-6)

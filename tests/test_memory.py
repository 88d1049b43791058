"""Bounded memory of the FFT double integration (issue 11, item 5): the in-place pieces give the
numbers of the whole-array route they replace, and a long record is integrated without a second
full-length buffer. (Peak memory of the commands against the file size is a benchmark:
benchmarks/bench_memory.py.)"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from trackaccel.signal import double_integration as di
from trackaccel.signal import fft_inplace
from trackaccel.signal import integrate as ig
from trackaccel.signal.filtfilt_inplace import sosfiltfilt_inplace
from trackaccel.signal.window import prepare_section

FS = 32000.0


def _response(k: np.ndarray) -> np.ndarray:
    # a real response with the shape of the integrator: zero at DC, 1/k^2 above, a notch at bin 3
    kf = k.astype(float)
    return np.where(k == 0, 0.0, -1.0 / (kf + 0.5) ** 2) * np.where(k == 3, 0.0, 1.0)


@pytest.mark.parametrize("batches", [(1 << 18, 1 << 16), (8, 4)])
@pytest.mark.parametrize("p", [2, 3, 4, 7, 10, 13, 16])
def test_in_place_real_filter_equals_numpy_rfft_irfft(p, batches, monkeypatch):
    # the four-step transform (square and 2:1 shapes: even and odd powers of two) with its batches
    # split anywhere gives numpy's irfft(rfft(x) H); FFT rounding grows like log2(n) eps, so
    # 1e-14 of the largest value (measured <= 2e-15 up to 2^20) separates rounding from any
    # wrong bin, twiddle or pairing (those give errors of order 1)
    monkeypatch.setattr(fft_inplace, "BATCH", batches[0])
    monkeypatch.setattr(fft_inplace, "PAIR_BATCH", batches[1])
    n = 1 << p
    x = np.random.default_rng(p).normal(size=n)
    ref = np.fft.irfft(np.fft.rfft(x) * _response(np.arange(n // 2 + 1)), n)
    y = x.copy()
    out = fft_inplace.filter_real_inplace(y, _response)
    assert out is y
    assert np.max(np.abs(y - ref)) <= 1e-14 * np.max(np.abs(ref))


def test_in_place_real_filter_refuses_what_it_cannot_do():
    for bad in (np.zeros(12), np.zeros(16, np.float32), np.zeros(32)[::2], np.zeros(2)):
        with pytest.raises(ValueError):
            fft_inplace.filter_real_inplace(bad, _response)


@pytest.mark.parametrize("n", [40, 1000, 4097, 20001])
def test_block_sosfiltfilt_is_scipys_to_the_bit(n):
    # the state is carried between blocks as scipy's loop carries it between samples: identical
    x = np.cumsum(np.random.default_rng(n).normal(size=n))
    sos = butter(4, 15.0, btype="highpass", fs=FS, output="sos")
    y = x.copy()
    sosfiltfilt_inplace(sos, y, block=997)
    assert np.array_equal(y, sosfiltfilt(sos, x))


@pytest.mark.parametrize("detrend", ["endpoints", "mean", "linear", "none"])
def test_lean_prepare_section_is_the_windowed_padded_record(detrend, monkeypatch):
    # detrending straight into the padded array, in blocks, gives the bits of detrend * window
    import trackaccel.signal.window as win

    monkeypatch.setattr(win, "DETREND_BLOCK", 1000)
    x = np.random.default_rng(1).normal(size=12345) + np.linspace(3, -2, 12345)
    full = prepare_section(x, FS, (700, 11000), 2000, 2000, detrend, True)
    lean = prepare_section(x, FS, (700, 11000), 2000, 2000, detrend, False)
    assert lean[0] is None and lean[1] is None
    assert np.array_equal(full[3], lean[3]) and full[4:] == lean[4:]


def test_crop_in_place_keeps_the_samples_and_owns_them():
    x = np.arange(100.0)
    y = di.crop_inplace(x, 30, 40, block=7)
    assert np.array_equal(y, np.arange(30.0, 70.0)) and y.flags.owndata and y.size == 40
    view = np.arange(100.0)[10:]
    assert np.array_equal(di.crop_inplace(view, 5, 3), [15.0, 16.0, 17.0])  # not its own: a copy


@pytest.mark.parametrize("preset", ["fft-5hz", "fft-low", "thesis"])
def test_lean_route_gives_the_whole_array_route(preset, monkeypatch):
    # a long record (nfft >= LEAN_MIN_NFFT) takes the in-place route; forced here on a short one.
    # The frequency-domain presets agree to 1e-12 of the peak (measured 1e-15). The thesis preset
    # (only DC and one bin removed, then a time-domain high-pass) cancels a low-frequency part far
    # larger than its result, so a 1-ulp change of the input already moves today's result by
    # ~1e-9 of its peak: the lean route must stay within a few times that sensitivity
    t = np.arange(200_000) / FS
    rng = np.random.default_rng(7)
    acc = 1925.0 * (0.8 * np.sin(2 * np.pi * 40 * t) + rng.normal(0, 0.05, t.size))
    p = {k: v for k, v in ig.PRESETS[preset].items() if k != "method"}
    monkeypatch.setattr(di, "LEAN_MIN_NFFT", 1 << 40)
    ref, info_ref = ig.fft_double_integrate(acc, FS, window=(1000, 190_000), **p)
    ulp, _ = ig.fft_double_integrate(acc * (1 + 2**-52), FS, window=(1000, 190_000), **p)
    monkeypatch.setattr(di, "LEAN_MIN_NFFT", 1 << 10)
    lean, info = ig.fft_double_integrate(acc, FS, window=(1000, 190_000), **p)
    assert info == info_ref
    err = np.max(np.abs(lean - ref))
    sensitivity = np.max(np.abs(ulp / (1 + 2**-52) - ref))
    if preset == "thesis":
        assert err <= 5 * sensitivity + 1e-15 * np.max(np.abs(ref))
    else:
        assert err <= 1e-12 * np.max(np.abs(ref))


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
@pytest.mark.parametrize("preset", ["fft-5hz", "thesis"])
def test_a_long_record_needs_no_second_full_length_buffer(preset):
    # 3 M samples, padded to 2^22 (32 MB): numpy's route holds the padded input, its spectrum
    # (32 MB) and the inverse (32 MB) at once, >= 3 x 32 MB of new arrays; the lean route holds
    # the padded buffer and batches of a few MB. 1.5 x the padded size tells the two apart
    n = 3_000_000
    nfft = 1 << 22
    acc = np.random.default_rng(3).normal(size=n)
    p = {k: v for k, v in ig.PRESETS[preset].items() if k != "method"}
    tracemalloc.start()
    try:
        disp, info = ig.fft_double_integrate(acc, FS, **p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert info["nfft"] == nfft and disp.shape == (n,)
    assert peak < 1.5 * nfft * 8, f"peak {peak / 1e6:.0f} MB of new arrays"

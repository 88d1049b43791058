"""Bounded memory of the context-free route (issue 11, item 5): the detector's band-pass and
envelope in blocks, and the one-pass noise propagation, give the numbers of the whole-array code
they replace (to the bit), and a long record's detector holds no more than a few record-length
arrays. (Peak memory of the commands against the file size is a benchmark:
benchmarks/bench_memory.py.)"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy import signal as sps
from scipy.ndimage import uniform_filter1d

from trackaccel.signal import level_max
from trackaccel.signal import noise as nz
from trackaccel.signal.filtfilt_inplace import sosfiltfilt_inplace
from trackaccel.signal.level_max import SublevelOrder
from trackaccel.signal.sliding_mean import uniform_nearest

FS = 32000.0


@pytest.mark.parametrize(("n", "size", "block"), [(1000, 7, 100), (1000, 8, 33), (50, 60, 7), (123_457, 1600, 4096),
                                                  (10, 1, 3), (5, 12, 2)])
def test_block_uniform_filter_is_scipys_to_the_bit(n, size, block):
    # the running sum is carried between blocks by a cumulative sum: the same additions in the
    # same order as scipy's line loop, so identical (windows longer than the record included)
    rng = np.random.default_rng(n + size)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3)
    assert np.array_equal(uniform_nearest(x, size, block=block), uniform_filter1d(x, size, mode="nearest"))
    assert np.array_equal(uniform_nearest(x, size, square=True, block=block),
                          uniform_filter1d(x**2, size, mode="nearest"))
    a = rng.random(n) > 0.7
    assert np.array_equal(uniform_nearest(a, size, block=block),
                          uniform_filter1d(a.astype(float), size, mode="nearest"))


@pytest.mark.parametrize("n", [40, 1000, 20001])
def test_block_sosfiltfilt_without_padding_is_scipys_to_the_bit(n):
    x = np.cumsum(np.random.default_rng(n).normal(size=n))
    sos = sps.butter(2, [4.0, 30.0], btype="bandpass", fs=FS, output="sos")
    y = x.copy()
    sosfiltfilt_inplace(sos, y, block=997, padlen=0)
    assert np.array_equal(y, sps.sosfiltfilt(sos, x, padlen=0))


def _whole_array_band_envelope(x, fs, band=nz.DETECT_BAND_HZ, win_s=0.05, hum_hz=50.0, hum_rows=None):
    # the detector as it was before the blocks (every step on whole arrays)
    if hum_hz:
        x = nz._remove_hum(x, fs, [k * hum_hz for k in (1, 2, 3) if k * hum_hz < fs / 2], hum_rows)
    lo, hi = band
    sos = sps.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    L = int(3 * fs / lo)
    W = max(8, min(int(0.1 * fs), x.size // 4))
    ext = []
    for seg, tt in ((x[:W], -np.arange(L, 0, -1)), (x[-W:], W - 1 + np.arange(1, L + 1))):
        ext.append(np.polyval(np.polyfit(np.arange(W), seg, 1), tt))
    bp = sps.sosfiltfilt(sos, np.r_[ext[0], x, ext[1]] - x.mean(), padlen=0)[L:L + x.size]
    w = max(1, int(round(win_s * fs)))
    return bp, np.sqrt(uniform_filter1d(bp**2, w, mode="nearest"))


def _pass_record(seconds=2.0, seed=1):
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    pulse = -2e3 * np.exp(-(((t - 0.4 * seconds) / 0.02) ** 2)) * np.cos(2 * np.pi * 12 * (t - 0.4 * seconds))
    return pulse + 0.3 * np.sin(2 * np.pi * 50 * t) + rng.normal(0, 0.5, n) + 0.2


@pytest.mark.parametrize("hum", [None, 50.0])
def test_block_band_envelope_is_the_whole_array_one_to_the_bit(hum, monkeypatch):
    monkeypatch.setattr(nz, "BLOCK", 1000)  # blocks of every kind: first, inner, last, the ends' extension
    x = _pass_record()
    rows = np.random.default_rng(2).random(x.size) > 0.3
    bp, env = nz.band_envelope(x, FS, hum_hz=hum, hum_rows=rows)
    rbp, renv = _whole_array_band_envelope(x, FS, hum_hz=hum, hum_rows=rows)
    assert np.array_equal(bp, rbp) and np.array_equal(env, renv)


def test_quiet_spans_do_not_depend_on_the_block(monkeypatch):
    x = _pass_record()
    ref = nz.find_quiet_spans(x, FS)
    monkeypatch.setattr(nz, "BLOCK", 997)
    assert nz.find_quiet_spans(x, FS) == ref
    assert ref.before is not None and ref.after is not None


@pytest.mark.parametrize("block", [7, 1 << 19])
def test_maxima_over_every_sublevel_set_from_one_staircase(block, monkeypatch):
    # max(y[d <= t]) read from the running maxima in the order of d is numpy's max over the
    # region itself, for every level t (ties in d included), of y and of -y
    monkeypatch.setattr(level_max, "BLOCK", block)
    rng = np.random.default_rng(4)
    d = np.round(rng.normal(size=5000), 2)  # many ties
    y = rng.normal(size=5000)
    order = SublevelOrder(d)
    # the order packed to int32 in the argsort's own buffer
    assert order.order.dtype == np.int32 and np.array_equal(d[order.order], np.sort(d))
    assert np.array_equal(np.sort(order.order), np.arange(d.size))
    up, dn = order.staircase(y, negate=True), order.staircase(y)
    assert up.pos.size < 200 and dn.pos.size < 200  # a few records, not the record
    for t in [*np.quantile(d, [0.0, 0.001, 0.3, 0.5, 0.99]), d.max(), 0.0, d[17]]:
        region = d <= t
        size = order.count_le(d, float(t))
        assert size == region.sum()
        assert dn.max_first(size) == np.max(y[region]) and up.max_first(size) == np.max(-y[region])
    with pytest.raises(ValueError):
        dn.max_first(0)


def test_detector_of_a_long_record_holds_two_record_length_arrays(monkeypatch):
    # the whole-array detector held the band-pass input, sosfiltfilt's copies, the squares and
    # scipy's line buffers at once: 7.4 record lengths (float64, tracemalloc) at its peak; in
    # blocks, with a long record's masked sums (forced here from LEAN_MIN_SAMPLES), it holds the
    # band-pass, the envelope and a few masks: measured 2.5 (3.3 with numpy's masked means, the
    # short-record route). 3 tells the two apart
    n = 1_000_000
    x = np.random.default_rng(5).normal(size=n)
    monkeypatch.setattr(nz, "BLOCK", 1 << 15)
    monkeypatch.setattr(nz, "LEAN_MIN_SAMPLES", 1000)
    tracemalloc.start()
    try:
        nz.find_quiet_spans(x, FS)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 3 * n * 8, f"peak {peak / (n * 8):.1f} record lengths"


@pytest.mark.parametrize("kind", ["normal", "ties", "heavy"])
def test_quantile_without_a_copy_is_numpys_to_the_bit(kind):
    # two order statistics found exactly and interpolated by numpy itself: the same number for
    # any q, ties and heavy tails included (a bracket that missed would fall back to numpy's)
    from trackaccel.signal.order_stats import quantile

    rng = np.random.default_rng(len(kind))
    for n in (300, 4097, 150_001):
        a = {"normal": rng.normal(size=n), "ties": np.round(rng.exponential(size=n), 1),
             "heavy": np.abs(rng.standard_cauchy(n))}[kind]
        for q in (0.0, 0.1, 0.5, 0.999, 1.0, float(rng.random())):
            assert quantile(a, q, block=997) == float(np.quantile(a, q))


@pytest.mark.parametrize(("n", "batches"), [(19_200, (1 << 18, 1 << 15)), (19_200, (64, 8)), (120_120, (100, 7)),
                                            (129_152, (500, 13))])
def test_in_place_irfft_from_pieces_equals_numpy_irfft(n, batches, monkeypatch):
    # the spectrum asked for in pieces of any size, placed for the four-step inverse of any
    # factorisation (96 x 100, 231 x 260, 64 x 1009), batches split anywhere: numpy's irfft to
    # rounding (FFT rounding ~log2(n) eps of the largest value, measured <= 8e-16; a wrong bin,
    # twiddle or pairing is an error of order 1)
    from trackaccel.signal import fft_inplace

    monkeypatch.setattr(fft_inplace, "BATCH", batches[0])
    monkeypatch.setattr(fft_inplace, "PAIR_BATCH", batches[1])
    rng = np.random.default_rng(n)
    X = rng.normal(size=n // 2 + 1) + 1j * rng.normal(size=n // 2 + 1)
    ref = np.fft.irfft(X, n)
    x = np.empty(n)
    assert fft_inplace.irfft_inplace(x, lambda a, b: X[a:b], chunk=777) is x
    assert np.max(np.abs(x - ref)) <= 1e-14 * np.max(np.abs(ref))


def test_in_place_irfft_refuses_what_it_cannot_do():
    from trackaccel.signal import fft_inplace

    assert fft_inplace.factor_shape(2 * 1_000_003) is None  # twice a prime: no useful shape
    for bad in (np.empty(1001), np.empty(2 * 1_000_003), np.empty(19_200, np.float32)):
        with pytest.raises(ValueError):
            fft_inplace.irfft_inplace(bad, lambda a, b: np.zeros(b - a, complex))


def test_long_record_surrogates_are_the_batch_rows_to_rounding(monkeypatch):
    # from LEAN_MIN_SAMPLES on, a surrogate is drawn piece by piece (the same normals: the stream
    # is the same in pieces) and transformed in its own buffer: the batch rows to FFT rounding;
    # a record whose half does not factor keeps numpy's transform (the same bits)
    x = np.random.default_rng(1).normal(size=40_000)
    est = nz.measure_noise(x, FS, [(0, 20_000), (25_000, 40_000)])
    monkeypatch.setattr(nz, "LEAN_MIN_SAMPLES", 1000)
    for n, exact in ((120_000, False), (2 * 100_003, True)):
        ref = nz.noise_surrogates(est, n, FS, 3, np.random.SeedSequence([1, 10]))
        rows = np.array(list(nz.iter_noise_surrogates(est, n, FS, 3, np.random.SeedSequence([1, 10]))))
        if exact:
            assert np.array_equal(rows, ref)
        else:
            assert np.max(np.abs(rows - ref)) <= 1e-14 * np.max(np.abs(ref))


@pytest.mark.parametrize("preset", ["fft-5hz", "thesis"])
def test_fft_route_in_the_records_own_buffer_gives_the_same_bits(preset, monkeypatch):
    # a surrogate's buffer grown into the padded array (detrend and taper in place, moved into the
    # padding) holds the numbers prepare_section writes into a new one: the long-record route's bits
    from trackaccel.signal import double_integration as di
    from trackaccel.signal import integrate as ig

    monkeypatch.setattr(di, "LEAN_MIN_NFFT", 1 << 10)
    p = {k: v for k, v in ig.PRESETS[preset].items() if k != "method"}
    acc = np.random.default_rng(8).normal(size=50_001) + np.linspace(0, 3, 50_001)
    ref, info_ref = di.fft_double_integrate(acc, FS, **p)
    x = acc.copy()
    got, info = di.fft_double_integrate_consuming(x, FS, **p)
    assert info == info_ref and np.array_equal(got, ref) and got.flags.owndata
    # a view is not consumed (the numbers as well)
    view = acc.copy()[1:]
    before = view.copy()
    assert np.array_equal(di.fft_double_integrate_consuming(view, FS, **p)[0], di.fft_double_integrate(before, FS, **p)[0])
    assert np.array_equal(view, before)


@pytest.mark.parametrize("route", ["auto", "fft-5hz"])
def test_estimate_made_again_after_the_surrogates_is_the_same(route, monkeypatch):
    # a long record's displacement is dropped while the surrogates run and made again after:
    # forced on a short record, every number is the same
    from trackaccel.estimate import context_free as cf

    x = _pass_record(1.5, seed=3)
    ref = cf.estimate_context_free(x, FS, n_surrogates=6, route=route)
    monkeypatch.setattr(cf, "REMAKE_BYTES", 0)
    got = cf.estimate_context_free(x, FS, n_surrogates=6, route=route)
    assert np.array_equal(got.displacement_m, ref.displacement_m)
    assert (got.noise_floor_mm, got.peak_interval_mm, got.candidates) == (ref.noise_floor_mm, ref.peak_interval_mm,
                                                                        ref.candidates)


@pytest.mark.parametrize("route", ["auto", "fft-5hz"])
def test_every_long_record_path_forced_gives_the_whole_array_answers(route, monkeypatch):
    # the detector in blocks, the surrogates drawn into their own buffers, the FFT route in the
    # padded buffer and the estimate made again: the spans are the same and the numbers agree to
    # rounding. The in-place transforms sum in another order (6e-16 of a surrogate's largest
    # value); fft-5hz passes that on (floor and interval equal, displacement 3e-16), the
    # quiet-baseline integration (integrator poles, a degree-7 fit) turns it into 2.3e-10 of its
    # floor (as a change of summation order did: docs/accuracy.md "Memory of a long record").
    # 1e-8 is 40x that; a wrong bin, twiddle or block edge is an error of order 1
    from trackaccel.estimate import context_free as cf
    from trackaccel.signal import double_integration as di

    x = _pass_record(1.5, seed=3)
    ref = cf.estimate_context_free(x, FS, n_surrogates=6, route=route)
    monkeypatch.setattr(nz, "BLOCK", 4096)
    monkeypatch.setattr(nz, "LEAN_MIN_SAMPLES", 1000)
    monkeypatch.setattr(di, "LEAN_MIN_NFFT", 1 << 10)
    monkeypatch.setattr(cf, "REMAKE_BYTES", 0)
    got = cf.estimate_context_free(x, FS, n_surrogates=6, route=route)
    assert got.noise["quiet_spans_samples"] == ref.noise["quiet_spans_samples"] and got.method == ref.method
    assert got.noise_floor_mm == pytest.approx(ref.noise_floor_mm, rel=1e-8)
    np.testing.assert_allclose(got.peak_interval_mm, ref.peak_interval_mm, rtol=1e-8)
    np.testing.assert_allclose(got.displacement_m, ref.displacement_m, rtol=0, atol=1e-12 * np.max(np.abs(ref.displacement_m)))


def test_one_pass_propagation_is_the_two_pass_definition():
    # the floor, then the maxima of every kept output over the region the floor defines (the
    # definition, and the code before the staircases): the same numbers to the bit
    from trackaccel.estimate import context_free as cf

    x = _pass_record(1.5, seed=3)
    est = nz.measure_noise(x, FS, [(0, 8000), (40_000, 48_000)])

    def surrogates():
        return nz.iter_noise_surrogates(est, x.size, FS, 6, np.random.SeedSequence([0, 10]))

    for route in (cf._fft_route(x, FS, False),
                  cf._quiet_route(x, FS, [(0, 8000), (40_000, 48_000)], (1.0, 2), 50.0, 7, False)):
        cf._propagate(route, surrogates, 6)
        f0, f1 = route.flat
        outs = [route.run(s)[f0:f1].copy() for s in surrogates()]
        sq = 0.0
        for nd in outs:
            sq += float(np.dot(nd, nd))
        floor = np.sqrt(sq / (6 * (f1 - f0)))
        p = max(0.0, -float(np.min(route.disp[f0:f1])))
        region = -route.disp[f0:f1] >= p - 3.0 * floor
        up = float(np.quantile([float(np.max(-nd[region])) for nd in outs], 0.975))
        dn = float(np.quantile([float(np.max(nd[region])) for nd in outs], 0.975))
        assert route.floor_mm == 1e3 * floor and route.shift_mm == (1e3 * up, 1e3 * dn)

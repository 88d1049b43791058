"""The thesis's double integration routes on arrays: the Hann-tailed FFT route (4.9,
FFTINT4.M) with its spectrum factor and lean in-place route for long records, and the time-domain
cross-check (cumulative trapezoid between zero-phase high-passes).

Pure functions, ``acc`` [m/s^2] and ``fs`` [Hz] in, displacement [m] and an info dict out; the
registry, the presets and the Record wrapper that runs them are in :mod:`trackaccel.signal.integrate`.

References
----------
Thesis 4.9.1-4.9.13 and Appendix 1.4 (FFTINT4.M); Lynn [63] p. 179 (integration as 1/s).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from scipy.integrate import cumulative_trapezoid

from trackaccel.errors import ParameterError
from trackaccel.signal.fft_inplace import filter_real_inplace
from trackaccel.signal.filters import (
    butter_highpass_sos,
    highpass_gain_zero_phase,
    highpass_zero_phase,
)
from trackaccel.signal.filtfilt_inplace import sosfiltfilt_inplace
from trackaccel.signal.window import (
    detrend_into,
    hann_halves,
    padded_length,
    section_info,
    section_stages,
)
from trackaccel.signal.window import prepare_section as _prepare

log = logging.getLogger("trackaccel")

Window = tuple[int, int] | None


#: Frequency bins scaled per block by :func:`scale_spectrum` (16 MB of complex128).
SPECTRUM_BLOCK = 1 << 20

#: From this FFT length on (2^21 points: a record of 33 s or more at 32 kHz), and without stages,
#: the integration runs in the padded array's own buffer (:func:`~trackaccel.signal.fft_inplace.filter_real_inplace`):
#: numpy's rfft/irfft would hold ~4 transform lengths at once (1.1 GB at 2^25; ~67 MB, twice a 60
#: s record's text file, at 2^21). Below it numpy's route is kept: the lean route is slower on short
#: records (CPU, 2026-12-24: 2.1x at 2^16 points, 1.5x at 2^19, 1.1x at 2^21) and the bits of
#: every committed record, test record and thesis section stay as they were (all under 2^20).
#: Was 2^22 (two minutes) until 2026-12-24.
LEAN_MIN_NFFT = 1 << 21


def spectrum_factor(k: np.ndarray, nfft: int, fs: float, dc_bins: int, highpass_hz: float = 0.0,
                    order: int = 4) -> np.ndarray:
    """The real factor of the rfft bins ``k``: ``-1/(2 pi f)^2`` (zero in the first ``dc_bins``),
    times the zero-phase high-pass gain with ``highpass_hz``; ``f = k fs / nfft`` as ``rfftfreq``."""
    val = 1.0 / (nfft * (1.0 / fs))  # as numpy.fft.rfftfreq(nfft, 1/fs)
    f = k * val
    out = np.zeros(f.shape)
    ok = k >= int(dc_bins)
    out[ok] = -1.0 / (2.0 * np.pi * f[ok]) ** 2  # correct one-sided frequencies
    if highpass_hz:
        out *= highpass_gain_zero_phase(f, float(highpass_hz), int(order))
    return out


def scale_spectrum(spec: np.ndarray, nfft: int, fs: float, dc_bins: int, highpass_hz: float = 0.0,
                   order: int = 4) -> np.ndarray:
    """Divide an ``rfft`` spectrum by ``-(2 pi f)^2`` in place, zero its first ``dc_bins`` bins and,
    with ``highpass_hz``, multiply it by the zero-phase high-pass gain; returns ``spec``.

    The frequencies (``rfftfreq(nfft, 1/fs)``), the factor and the gain are made per block of
    :data:`SPECTRUM_BLOCK` bins with the same arithmetic as the whole-length vectors, so the
    result is the same to the bit as ``spec * inv * gain`` while no full-length vector exists
    (2 x 134 MB for a 10-minute record at 32 kHz).
    """
    val = 1.0 / (nfft * (1.0 / fs))  # as numpy.fft.rfftfreq(nfft, 1/fs)
    k = int(dc_bins)
    spec[:k] *= 0.0
    for a in range(k, spec.size, SPECTRUM_BLOCK):
        b = min(spec.size, a + SPECTRUM_BLOCK)
        f = np.arange(a, b) * val
        spec[a:b] *= -1.0 / (2.0 * np.pi * f) ** 2  # correct one-sided frequencies
        if highpass_hz:
            spec[a:b] *= highpass_gain_zero_phase(f, float(highpass_hz), int(order))
    return spec


def fft_double_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    taper: int = 2000,
    pad: int = 2000,
    detrend: str = "endpoints",
    dc_bins: int = 1,
    highpass_hz: float = 15.0,
    order: int = 4,
    highpass_domain: str = "time",
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement from acceleration by division by ``-(2 pi f)^2`` in the frequency domain.

    Parameters
    ----------
    acc : ndarray, shape (n,) [m/s^2]
        Acceleration.
    fs : float [Hz]
        Sample rate.
    window : (int, int), optional
        Section of interest ``start:stop`` [samples], Hann tails inside it; zeros outside.
        Default: the whole record.
    taper : int [samples]
        Length of the Hann window split into the two tails (thesis: 2000).
    pad : int [samples]
        Minimum zeros on each side; the FFT length is the smallest power of two
        ``>= n + 2 pad``, the data centred (2000 gives 2^15 for the thesis's 18 000 samples).
    detrend : {"endpoints", "mean", "linear", "none"}
        Trend removed first (thesis 4.9.3: the line through the end points).
    dc_bins : int
        Number of lowest frequency bins zeroed (>= 1: DC). FFTINT4.M zeroes two (``F1=2``).
    highpass_hz : float [Hz]
        Corner of the zero-phase Butterworth high-pass applied to the displacement; 0 = off.
    order : int
        Order of the Butterworth filter per pass (thesis: 4).
    highpass_domain : {"time", "frequency"}
        ``"time"``: ``sosfiltfilt`` on the padded displacement (as the thesis's ``filtfilt``).
        ``"frequency"``: multiply the spectrum by the forward-backward gain
        ``1/(1+(fc/f)^(2 order))`` (exactly zero phase, -6 dB at the corner, no edge effects).
    keep_stages : bool
        Return the intermediate signals (for the stage figure) in ``info["stages"]``.

    Returns
    -------
    disp : ndarray, shape (n,) [m]
        Displacement, positive in the direction of positive acceleration.
    info : dict
        ``nfft``, ``window``, ``flat`` and, with ``keep_stages``, ``stages``.

    Notes
    -----
    FFTINT4.M builds its frequency vector as ``32000*(0:N-1)/N`` and divides every bin by
    ``(2 pi f)^2`` with it, so bins above Nyquist (the negative frequencies) are divided by too
    large frequencies; it also divides by ``+(2 pi f)^2`` and plots ``-1000*abs(disp)``. Here
    ``rfft`` with ``rfftfreq`` gives the correct frequency of every bin, the division is by
    ``-(2 pi f)^2`` and the sign of the displacement is kept.

    References
    ----------
    Thesis 4.9.3-4.9.13; Appendix 1.4.
    """
    if int(dc_bins) < 1:
        raise ParameterError(f"dc_bins must be >= 1 (DC is always removed), got {dc_bins}")
    if highpass_domain not in ("time", "frequency"):
        raise ParameterError(f"highpass_domain must be 'time' or 'frequency', got {highpass_domain!r}")
    if highpass_hz < 0:
        raise ParameterError(f"high-pass corner must be >= 0 Hz (0 = off), got {highpass_hz}")
    # Memory (a 10-minute record at 32 kHz: n = 19.2 M, nfft = 2^25): the padded input, its
    # spectrum and the inverse are 268 MB each and never more than two live at once; the spectrum
    # is scaled in place in blocks and the time-domain high-pass runs in place (docs/reliability.md).
    n = np.asarray(acc).size
    a1, w, a2, padded, lead, nfft, sec = _prepare(acc, fs, window, taper, pad, detrend, keep_stages)
    freq_hp = float(highpass_hz) if (highpass_hz and highpass_domain == "frequency") else 0.0
    info = section_info(nfft, sec, taper)
    if not keep_stages and nfft >= LEAN_MIN_NFFT:  # a long record: in the padded buffer itself
        del a1, w, a2
        return _lean_integrate(padded, lead, n, fs, dc_bins, freq_hp, highpass_hz, highpass_domain, order), info
    spec = np.fft.rfft(padded)
    del padded
    stages: dict[str, Any] = {}
    if keep_stages:
        stages = section_stages(a1, w, a2, spec, nfft, fs)
    del a1, w, a2  # without stages a2 is a view into padded: the padded input is freed here
    scale_spectrum(spec, nfft, float(fs), int(dc_bins), freq_hp, int(order))
    if keep_stages:
        stages["disp_spectrum"] = np.abs(spec) / nfft
    raw = np.fft.irfft(spec, nfft)
    del spec
    if keep_stages:
        stages["raw_displacement"] = raw[lead : lead + n].copy()
    disp = _finish(raw, fs, lead, n, highpass_hz, highpass_domain, order)
    del raw
    if keep_stages:
        info["stages"] = stages
    return disp, info


def _lean_integrate(padded: np.ndarray, lead: int, n: int, fs: float, dc_bins: int, freq_hp: float,
                    highpass_hz: float, highpass_domain: str, order: int) -> np.ndarray:
    """The long-record route on the padded section, in its own buffer (consumed): the
    displacement's ``n`` samples."""
    nfft = padded.size

    def factor(k: np.ndarray) -> np.ndarray:
        return spectrum_factor(k, nfft, float(fs), int(dc_bins), freq_hp, int(order))

    filter_real_inplace(padded, factor)
    if highpass_hz and highpass_domain == "time":
        sosfiltfilt_inplace(butter_highpass_sos(float(fs), float(highpass_hz), int(order)), padded)
    return crop_inplace(padded, lead, n)


def fft_double_integrate_consuming(acc: np.ndarray, fs: float, **params: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """:func:`fft_double_integrate` of the whole record ``acc`` (no window, no stages) that may use
    ``acc``'s own buffer as its padded array: a long record (FFT length from
    :data:`LEAN_MIN_NFFT`) owning its buffer is detrended and tapered in place, grown to the FFT
    length (``realloc``: no second copy), moved to its place in the padding, integrated there and
    shrunk back to the displacement, which is returned (``acc`` is consumed: the caller must hold
    no view of it). The same bits as :func:`fft_double_integrate`; anything else goes to it.
    Used for the noise surrogates of :mod:`trackaccel.estimate.context_free` (each is made for
    this and dropped after)."""
    p = {"taper": 2000, "pad": 2000, "detrend": "endpoints", "dc_bins": 1, "highpass_hz": 15.0, "order": 4,
         "highpass_domain": "time", **params}
    taper, pad, detrend = int(p["taper"]), int(p["pad"]), p["detrend"]
    own = (isinstance(acc, np.ndarray) and acc.dtype == np.float64 and acc.ndim == 1 and acc.flags.owndata
           and acc.base is None and acc.flags.c_contiguous and acc.flags.writeable)
    hp = float(p["highpass_hz"])
    if (not own or detrend not in ("endpoints", "mean", "none") or pad < 0 or taper < 0 or acc.size < max(2, taper)
            or int(p["dc_bins"]) < 1 or p["highpass_domain"] not in ("time", "frequency") or hp < 0
            or not (np.isfinite(fs) and fs > 0) or padded_length(acc.size, pad) < LEAN_MIN_NFFT):
        return fft_double_integrate(acc, fs, window=None, **params)
    n = acc.size
    nfft = padded_length(n, pad)
    lead = (nfft - n) // 2
    info = section_info(nfft, (0, n), taper)
    detrend_into(acc, detrend, 0, n, acc)  # in place: each block read before it is written
    if taper:
        half = taper // 2
        h = hann_halves(taper)
        acc[:half] *= h[:half]
        acc[n - (taper - half) : n] *= h[half:]
    acc.resize(nfft, refcheck=False)  # grown in place; the new tail is zeros
    if lead:  # to [lead, lead + n), from the end, in blocks no longer than the shift (none overlaps its source)
        step = min(1 << 20, lead)
        for b in range(n, 0, -step):
            a = max(0, b - step)
            acc[lead + a : lead + b] = acc[a:b]
        acc[:lead] = 0.0
    freq_hp = hp if (hp and p["highpass_domain"] == "frequency") else 0.0
    return _lean_integrate(acc, lead, n, fs, int(p["dc_bins"]), freq_hp, hp, p["highpass_domain"],
                           int(p["order"])), info


def _finish(raw: np.ndarray, fs: float, lead: int, n: int, highpass_hz: float, highpass_domain: str,
            order: int) -> np.ndarray:
    """The time-domain high-pass (in place) and the record's samples cut out of the padding."""
    if highpass_hz and highpass_domain == "time":
        sosfiltfilt_inplace(butter_highpass_sos(float(fs), float(highpass_hz), int(order)), raw)
    return raw[lead : lead + n].copy()


def crop_inplace(x: np.ndarray, start: int, n: int, block: int = 1 << 20) -> np.ndarray:
    """``x[start:start + n]`` as an array of its own, made by moving the samples to the front of
    ``x``'s buffer and shrinking it (no second buffer: 154 MB less at the peak of a 10-minute
    record). ``x`` must own its data and have no other views; it is consumed. Falls back to a copy."""
    if not (x.flags.owndata and x.flags.c_contiguous and x.base is None):
        return x[start : start + n].copy()
    if start:
        step = max(1, min(block, start))  # a block never overlaps its own source
        for a in range(0, n, step):
            b = min(n, a + step)
            x[a:b] = x[start + a : start + b]
    x.resize(n, refcheck=False)  # the caller holds no view of x (checked by the caller's design)
    return x


def time_double_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    taper: int = 2000,
    pad: int = 2000,
    detrend: str = "endpoints",
    highpass_hz: float = 15.0,
    order: int = 4,
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement by cumulative trapezoidal integration, twice, with zero-phase high-passes.

    Steps: detrend, Hann-tailed window, zero padding (as :func:`fft_double_integrate`), then
    high-pass the acceleration, integrate, high-pass the velocity, integrate, high-pass the
    displacement (each a forward-backward Butterworth of ``order``; ``highpass_hz=0`` turns them
    off and only the means are removed).

    Parameters
    ----------
    acc : ndarray [m/s^2]
    fs : float [Hz]
    window, taper, pad, detrend, highpass_hz, order, keep_stages
        As in :func:`fft_double_integrate`.

    Returns
    -------
    disp : ndarray [m]
    info : dict

    Notes
    -----
    The high-pass acts three times here (|H|^6 overall against |H|^2 for the FFT route), so
    the two routes agree only well above the corner; that is the band where both are meant to
    be used.

    References
    ----------
    Thesis 4.9 (the FFT route it cross-checks).
    """
    if highpass_hz < 0:
        raise ParameterError(f"high-pass corner must be >= 0 Hz (0 = off), got {highpass_hz}")
    n = np.asarray(acc).size
    a1, w, a2, padded, lead, nfft, sec = _prepare(acc, fs, window, taper, pad, detrend, keep_stages)
    dt = 1.0 / fs

    def hp(x):
        return highpass_zero_phase(x, fs, highpass_hz, order) if highpass_hz else x - x.mean()

    a = hp(padded)
    v = hp(cumulative_trapezoid(a, dx=dt, initial=0.0))
    raw = cumulative_trapezoid(v, dx=dt, initial=0.0)
    d = hp(raw)
    disp = d[lead : lead + n].copy()
    info = section_info(nfft, sec, taper)
    if keep_stages:
        info["stages"] = {
            **section_stages(a1, w, a2, np.fft.rfft(padded), nfft, fs),
            "disp_spectrum": np.abs(np.fft.rfft(d)) / nfft,
            "raw_displacement": (raw - raw.mean())[lead : lead + n].copy(),
        }
    return disp, info

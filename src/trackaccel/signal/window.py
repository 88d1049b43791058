"""End-point correction, the Hann-tailed window and zero padding (thesis 4.9.3-4.9.6).

References
----------
Thesis 4.9.3 (end points adjusted to zero), 4.9.4-4.9.5 (2000-point Hann window split into its
rising and falling halves around a run of ones), 4.9.6 (zero tails to a power of two, 2^15 for the
18 000-sample sections); Appendix 1.4 (FFTINT4.M).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError


def remove_endpoint_line(x: np.ndarray) -> np.ndarray:
    """Subtract the straight line through the first and last samples (thesis 4.9.3).

    Parameters
    ----------
    x : ndarray, shape (n,) [any unit]

    Returns
    -------
    ndarray
        ``x - line`` with the first and last samples exactly zero.

    Notes
    -----
    FFTINT4.M builds the line as ``-b1 + (b1-b2)/n * i`` for ``i = 1..n``, which is zero at
    neither end exactly; this implementation uses the line through both end points, as the text
    of 4.9.3 describes ("the end points of the data are adjusted to zero").
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if n < 2:
        return x - x
    line = x[0] + (x[-1] - x[0]) * (np.arange(n) / (n - 1))
    return x - line


def remove_mean(x: np.ndarray) -> np.ndarray:
    """Subtract the mean."""
    x = np.asarray(x, dtype=np.float64)
    return x - x.mean()


def remove_linear(x: np.ndarray) -> np.ndarray:
    """Subtract the least-squares straight line."""
    from scipy.signal import detrend

    return detrend(np.asarray(x, dtype=np.float64), type="linear")


DETRENDS = {"endpoints": remove_endpoint_line, "mean": remove_mean, "linear": remove_linear, "none": None}


def detrend(x: np.ndarray, kind: str = "endpoints") -> np.ndarray:
    """Remove a trend: ``"endpoints"`` (thesis 4.9.3), ``"mean"``, ``"linear"`` or ``"none"``."""
    if kind not in DETRENDS:
        raise ParameterError(f"detrend must be one of {', '.join(DETRENDS)}, got {kind!r}")
    f = DETRENDS[kind]
    return np.asarray(x, dtype=np.float64).copy() if f is None else f(x)


def hann_tailed_window(n: int, start: int = 0, stop: int | None = None, taper: int = 2000) -> np.ndarray:
    """Window of ones over ``start:stop`` with Hann tails inside it, zeros outside (4.9.4-4.9.5).

    A ``taper``-point symmetric Hann window is split into its rising half (first ``taper//2``
    points) and falling half (the rest); the window is the rising half at ``start``, ones, and the
    falling half ending at ``stop``.

    Parameters
    ----------
    n : int
        Length of the record [samples].
    start, stop : int
        Section of interest [samples], tails included (``stop`` exclusive; default the whole
        record).
    taper : int
        Length of the Hann window that is split [samples] (thesis: 2000). 0 gives a boxcar.

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    ParameterError
        The section lies outside the record or is shorter than the taper.

    References
    ----------
    Thesis 4.9.4-4.9.5; FFTINT4.M ``W3 = [zeros W2(1:1000)' ones W2(1001:2000)' zeros]`` with
    MATLAB's ``hanning(2000)`` (which omits the zero end points).
    """
    stop = n if stop is None else stop
    taper = int(taper)
    if taper < 0:
        raise ParameterError(f"taper must be >= 0 samples, got {taper}")
    if not (0 <= start < stop <= n):
        raise ParameterError(f"window {start}:{stop} samples lies outside the record (0:{n})")
    if stop - start < taper:
        raise ParameterError(
            f"window {start}:{stop} ({stop - start} samples) is shorter than the taper ({taper} samples)"
        )
    w = np.zeros(n)
    w[start:stop] = 1.0
    if taper:
        # MATLAB hanning(N): 0.5*(1-cos(2*pi*k/(N+1))), k=1..N (no zero end points)
        k = np.arange(1, taper + 1)
        h = 0.5 * (1.0 - np.cos(2.0 * np.pi * k / (taper + 1)))
        half = taper // 2
        w[start : start + half] = h[:half]
        w[stop - (taper - half) : stop] = h[half:]
    return w


def next_pow2(n: int) -> int:
    """Smallest power of two >= n."""
    return 1 << max(0, int(n - 1).bit_length())


def padded_length(n: int, pad: int) -> int:
    """FFT length: the smallest power of two >= ``n + 2 * pad`` (thesis 4.9.6: 2^15 for 18 000)."""
    if pad < 0:
        raise ParameterError(f"pad must be >= 0 samples, got {pad}")
    return next_pow2(n + 2 * pad)


def zero_pad(x: np.ndarray, nfft: int) -> tuple[np.ndarray, int]:
    """Centre ``x`` in ``nfft`` zeros, as FFTINT4.M does; returns (padded, offset of x[0])."""
    n = x.size
    if nfft < n:
        raise ParameterError(f"FFT length {nfft} is shorter than the data ({n})")
    lead = (nfft - n) // 2
    out = np.zeros(nfft)
    out[lead : lead + n] = x
    return out, lead


# ------------------------------------------------------------------ a section, ready for the FFT


def record_section(n: int, window: tuple[int, int] | None) -> tuple[int, int]:
    """The section ``start:stop`` [samples] of a record of ``n`` (default all), checked to lie inside it."""
    start, stop = (0, n) if window is None else (int(window[0]), int(window[1]))
    if not (0 <= start < stop <= n):
        raise ParameterError(f"window {start}:{stop} samples lies outside the record (0:{n})")
    return start, stop


def tapered_section(n: int, window: tuple[int, int] | None, taper: int) -> tuple[int, int]:
    """The section ``start:stop`` [samples] of a record of ``n`` (default all), checked against the taper."""
    start, stop = record_section(n, window)
    if n < taper or stop - start < taper:
        raise ParameterError(
            f"window {start}:{stop} ({stop - start} samples) is shorter than the taper ({taper} samples)"
        )
    return start, stop


def flat_region(window: tuple[int, int], taper: int) -> tuple[int, int]:
    """Samples where the Hann-tailed window is one (the taper's halves excluded)."""
    start, stop = window
    half = taper // 2
    a, b = start + half, stop - (taper - half)
    return (a, b) if b > a else (start, stop)


def section_info(nfft: int | None, section: tuple[int, int], taper: int) -> dict[str, Any]:
    """The ``info`` a route over a :func:`prepare_section` section starts from: the FFT length
    ``nfft``, the ``window`` and the ``flat`` region where its peaks are measured."""
    return {"nfft": nfft, "window": section, "flat": flat_region(section, int(taper))}


def section_stages(detrended: np.ndarray | None, window: np.ndarray | None, windowed: np.ndarray,
                   spectrum: np.ndarray, nfft: int, fs: float) -> dict[str, Any]:
    """The first stages (for the stage figure) of a route over a :func:`prepare_section`
    section: its detrended record, window and windowed record, the FFT frequencies ``freq_hz``
    and ``acc_spectrum``, the magnitude of ``spectrum`` (the padded section's rfft) over ``nfft``.
    Each route adds its own ``disp_spectrum`` and ``raw_displacement``."""
    return {"detrended": detrended, "window": window, "windowed": windowed,
            "freq_hz": np.fft.rfftfreq(nfft, 1.0 / fs), "acc_spectrum": np.abs(spectrum) / nfft}


def prepare_section(acc, fs, window, taper, pad, detrend, keep_stages=True):
    """Detrend, window and zero-pad: (detrended, window, windowed, padded, lead, nfft, section).

    With ``keep_stages=False`` neither the detrended record nor the n-point window is built
    (``detrended`` and ``window`` are None): the detrended section is written straight into the
    zero-padded array, in blocks, and ``windowed`` is a view into ``padded`` (the same numbers as
    the ``keep_stages=True`` route, without two n-sample intermediates). Shared by the FFT routes of
    :mod:`trackaccel.signal.integrate` and :mod:`trackaccel.signal.methods_extra` (keep the signature).
    """
    acc = np.asarray(acc, dtype=np.float64)
    if acc.ndim != 1 or acc.size < 2:
        raise ParameterError(f"acceleration must be a 1-D array of >= 2 samples, got shape {acc.shape}")
    if not (math.isfinite(fs) and fs > 0):
        raise ParameterError(f"sample rate must be positive, got {fs!r}")
    n = acc.size
    taper = int(taper)
    start, stop = tapered_section(n, window, taper)
    if detrend not in DETRENDS:
        raise ParameterError(f"detrend must be one of {', '.join(DETRENDS)}, got {detrend!r}")
    nfft = padded_length(n, int(pad))
    if keep_stages:
        a1 = detrend_(acc, detrend)
        w = hann_tailed_window(n, start, stop, taper)
        a2 = a1 * w
        padded, lead = zero_pad(a2, nfft)
        return a1, w, a2, padded, lead, nfft, (start, stop)
    # the same product without building the n-point window: ones need no multiplication
    lead = (nfft - n) // 2
    padded = np.zeros(nfft)
    _detrend_into(acc, detrend, start, stop, padded[lead + start : lead + stop])
    if taper:
        half = taper // 2
        h = _hann_halves(taper)
        padded[lead + start : lead + start + half] *= h[:half]
        padded[lead + stop - (taper - half) : lead + stop] *= h[half:]
    return None, None, padded[lead : lead + n], padded, lead, nfft, (start, stop)


#: Samples detrended per block by :func:`_detrend_into` (2 MB of float64; three such temporaries).
DETREND_BLOCK = 1 << 18


def _detrend_into(x: np.ndarray, kind: str, start: int, stop: int, out: np.ndarray) -> None:
    """``out[:] = detrend(x, kind)[start:stop]`` in blocks, with the same arithmetic as
    :func:`detrend` (so the same bits): the trend is fitted to the whole of ``x``."""
    n = x.size
    if kind == "none":
        out[:] = x[start:stop]
        return
    if kind == "linear":  # least squares needs the whole record; not a long-record route
        out[:] = remove_linear(x)[start:stop]
        return
    if kind == "mean":
        m = x.mean()
        np.subtract(x[start:stop], m, out=out)
        return
    # endpoints: x - (x[0] + (x[-1] - x[0]) * (arange(n) / (n - 1)))
    x0, d = x[0], x[-1] - x[0]
    for a in range(start, stop, DETREND_BLOCK):
        b = min(stop, a + DETREND_BLOCK)
        line = x0 + d * (np.arange(a, b) / (n - 1))
        np.subtract(x[a:b], line, out=out[a - start : b - start])


@lru_cache(maxsize=16)
def _hann_halves(taper: int) -> np.ndarray:
    return hann_tailed_window(taper, 0, taper, taper)


def hann_halves(taper: int) -> np.ndarray:
    """The ``taper``-point window whose halves are the section's tails (as :func:`prepare_section`)."""
    return _hann_halves(int(taper))


def detrend_into(x: np.ndarray, kind: str, start: int, stop: int, out: np.ndarray) -> None:
    """``out[:] = detrend(x, kind)[start:stop]`` in blocks, as :func:`prepare_section` does it (the
    same bits); ``out`` may be ``x`` itself for ``start = 0, stop = x.size`` (each block is read
    before it is written)."""
    if kind not in DETRENDS:
        raise ParameterError(f"detrend must be one of {', '.join(DETRENDS)}, got {kind!r}")
    _detrend_into(x, kind, start, stop, out)


def detrend_(x: np.ndarray, kind: str) -> np.ndarray:
    """:func:`detrend` (the name ``detrend`` is taken by a parameter of :func:`prepare_section`)."""
    return detrend(x, kind)

"""Filtering a long real signal by a real frequency response, in place, in bounded memory.

``numpy.fft.rfft`` and ``irfft`` of 2^25 points (a 10-minute record at 32 kHz, padded) each hold
the input, the output and about two transform lengths of scratch: 1.1 GB besides the input.
:func:`filter_real_inplace` computes ``irfft(rfft(x) * H, n)`` in ``x``'s own buffer: the real
signal is viewed as ``n/2`` complex numbers (even samples real, odd imaginary), transformed by the
four-step algorithm (``n/2 = n1 n2``: FFTs of the columns in batches, twiddles, FFTs of the rows,
each batch a few MB), the half-length spectrum is split into the real signal's spectrum and
multiplied by ``H`` bin pair by bin pair ``(k, n/2 - k)``, recombined, and transformed back the
same way. The spectrum is never in natural order (the four-step leaves bin ``k1 + n1 k2`` at row
``k1``, column ``k2``), which the bin-pair pass indexes directly.

The result equals numpy's to rounding (~1e-16 of the signal's largest value; a different order
of the same floating-point sums), not to the bit.

References
----------
Bailey, D. H. (1990), FFTs in external or hierarchical memory, J. Supercomputing 4, 23-35 (the
four-step algorithm); Press et al., Numerical Recipes, 12.3 (the FFT of real data as a complex
FFT of half the length).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Elements per batch of the column/row FFTs (4 MB of complex128).
BATCH = 1 << 18
#: Bin pairs per batch of the split/scale/recombine pass (about 15 temporaries of 0.5 MB each).
PAIR_BATCH = 1 << 15


def _shape(m: int) -> tuple[int, int]:
    """``(n1, n2)`` with ``n1 n2 = m`` (a power of two), ``n1 <= n2``, as square as possible."""
    b = m.bit_length() - 1
    n1 = 1 << (b // 2)
    return n1, m // n1


def _twiddle(a: np.ndarray, n1: int, n2: int, r0: int, r1: int, sign: float) -> None:
    """``a[k1, n2_] *= exp(sign 2 pi i k1 n2_ / m)`` for the rows ``r0:r1``."""
    m = n1 * n2
    k1 = np.arange(r0, r1)[:, None]
    j = np.arange(n2)[None, :]
    a[r0:r1] *= np.exp((sign * 2j * np.pi / m) * ((k1 * j) % m))


def factor_shape(m: int, min_n1: int = 64) -> tuple[int, int] | None:
    """``(n1, n2)`` with ``n1 n2 = m``, ``n1`` the largest divisor of ``m`` up to ``sqrt(m)``; None
    when that is below ``min_n1`` (``m`` nearly prime: a row would be most of the signal)."""
    for n1 in range(math.isqrt(m), min_n1 - 1, -1):
        if m % n1 == 0:
            return n1, m // n1
    return None


def _fft4(z: np.ndarray, inverse: bool, shape: tuple[int, int] | None = None) -> None:
    """Forward: natural order -> spectrum at [k1, k2] (bin k1 + n1 k2) of z viewed (n1, n2).
    Inverse: that layout -> natural order, normalised by 1/m (as ``numpy.fft.ifft``). ``shape``
    ``(n1, n2)``: default :func:`_shape` (``m`` a power of two)."""
    m = z.size
    n1, n2 = _shape(m) if shape is None else shape
    a = z.reshape(n1, n2)
    cols = max(1, BATCH // n1)
    rows = max(1, BATCH // n2)
    if not inverse:
        for c in range(0, n2, cols):
            a[:, c : c + cols] = np.fft.fft(a[:, c : c + cols], axis=0)
        for r in range(0, n1, rows):
            _twiddle(a, n1, n2, r, min(n1, r + rows), -1.0)
            a[r : r + rows] = np.fft.fft(a[r : r + rows], axis=1)
    else:
        for r in range(0, n1, rows):
            a[r : r + rows] = np.fft.ifft(a[r : r + rows], axis=1)
            _twiddle(a, n1, n2, r, min(n1, r + rows), +1.0)
        for c in range(0, n2, cols):
            a[:, c : c + cols] = np.fft.ifft(a[:, c : c + cols], axis=0)


def filter_real_inplace(x: np.ndarray, response: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``x[:] = numpy.fft.irfft(numpy.fft.rfft(x) * response(k), x.size)`` without the copies.

    Parameters
    ----------
    x : ndarray, shape (n,), float64, C-contiguous, writeable; ``n`` a power of two >= 4
        Overwritten with the filtered signal.
    response : callable
        ``response(k)`` for an int array of rfft bin indices (0 .. n/2) gives the real factor of
        those bins.

    Returns
    -------
    ndarray
        ``x`` itself.
    """
    n = x.size
    if x.dtype != np.float64 or not x.flags.c_contiguous or not x.flags.writeable or n < 4 or n & (n - 1):
        raise ValueError("filter_real_inplace needs a writeable contiguous float64 array of 2^j >= 4 samples")
    m = n // 2
    z = x.view(np.complex128)
    _fft4(z, inverse=False)
    n1, n2 = _shape(m)

    def pos(k: np.ndarray) -> np.ndarray:  # where bin k of the half-length spectrum is
        return (k % n1) * n2 + k // n1

    # bins 0 and n/2 (both real) come from Z[0]
    z0 = z[0]
    h = response(np.array([0, m]))
    x0, xm = (z0.real + z0.imag) * h[0], (z0.real - z0.imag) * h[1]
    z[0] = complex(0.5 * (x0 + xm), 0.5 * (x0 - xm))
    # bin pairs (k, m - k), k = 1 .. m/2
    for a in range(1, m // 2 + 1, PAIR_BATCH):
        k = np.arange(a, min(m // 2 + 1, a + PAIR_BATCH))
        j = m - k
        pk, pj = pos(k), pos(j)
        zk, zj = z[pk], z[pj]
        w = np.exp((-1j * np.pi / m) * k)  # W_n^k = exp(-2 pi i k / n)
        # X[k] = E[k] + W^k O[k];  X[m-k] = conj(E[k]) - conj(W^k O[k])  (W^(m-k) = -conj(W^k))
        e = 0.5 * (zk + np.conj(zj))
        o = -0.5j * (zk - np.conj(zj)) * w
        xk = (e + o) * response(k)
        xj = (np.conj(e) - np.conj(o)) * response(j)
        # back: E = (X[k] + conj X[m-k]) / 2, O = (X[k] - conj X[m-k]) / 2 * conj(W^k); Z = E + i O
        e = 0.5 * (xk + np.conj(xj))
        o = 0.5 * (xk - np.conj(xj)) * np.conj(w)
        z[pk] = e + 1j * o
        z[pj] = np.conj(e) + 1j * np.conj(o)  # the same for bin m - k (its E, O are the conjugates)
    _fft4(z, inverse=True)
    return x


def irfft_inplace(x: np.ndarray, spectrum: Callable[[int, int], np.ndarray], chunk: int = 1 << 18) -> np.ndarray:
    """``x[:] = numpy.fft.irfft(X, x.size)`` in ``x``'s own buffer, the spectrum given in pieces.

    ``X`` (the ``x.size / 2 + 1`` bins of a real signal; the imaginary parts of bins 0 and
    ``x.size / 2`` are ignored, as numpy does) is asked for as ``spectrum(a, b)`` -> ``X[a:b]``, for
    consecutive ranges from 0, so a random spectrum can be drawn as it is used. The bins are put
    where the four-step inverse of ``x / 2`` complex points (``n1 n2``, :func:`factor_shape`) wants
    them, combined pair by pair ``(k, n/2 - k)`` into the half-length spectrum (the inverse of the
    split in :func:`filter_real_inplace`) and transformed back. To rounding numpy's numbers (a
    different order of the same sums), with batches of a few MB besides ``x``.

    ``x``: writeable contiguous float64 of even length whose half has a :func:`factor_shape`.
    """
    n = x.size
    shape = factor_shape(n // 2) if n >= 4 and n % 2 == 0 else None
    if x.dtype != np.float64 or not x.flags.c_contiguous or not x.flags.writeable or shape is None:
        raise ValueError("irfft_inplace needs a writeable contiguous float64 array of an even length "
                         "whose half factors (see factor_shape)")
    m = n // 2
    n1, n2 = shape
    z = x.view(np.complex128)

    def pos(k: np.ndarray) -> np.ndarray:  # where bin k of the half-length spectrum goes
        return (k % n1) * n2 + k // n1

    x_nyq = 0.0
    for a in range(0, m + 1, chunk):
        b = min(m + 1, a + chunk)
        v = np.asarray(spectrum(a, b), dtype=np.complex128)
        if v.shape != (b - a,):
            raise ValueError(f"spectrum({a}, {b}) gave shape {v.shape}")
        if b == m + 1:
            x_nyq = float(v[-1].real)
            v, b = v[:-1], m
        z[pos(np.arange(a, b))] = v
    x0 = float(z[0].real)
    z[0] = complex(0.5 * (x0 + x_nyq), 0.5 * (x0 - x_nyq))
    for a in range(1, m // 2 + 1, PAIR_BATCH):
        k = np.arange(a, min(m // 2 + 1, a + PAIR_BATCH))
        pk, pj = pos(k), pos(m - k)
        xk, xj = z[pk], z[pj]
        w = np.exp((-1j * np.pi / m) * k)
        # E = (X[k] + conj X[m-k]) / 2, O = (X[k] - conj X[m-k]) / 2 * conj(W^k); Z = E + i O
        e = 0.5 * (xk + np.conj(xj))
        o = 0.5 * (xk - np.conj(xj)) * np.conj(w)
        z[pk] = e + 1j * o
        z[pj] = np.conj(e) + 1j * np.conj(o)
    _fft4(z, inverse=True, shape=shape)
    return x


__all__ = ["BATCH", "PAIR_BATCH", "factor_shape", "filter_real_inplace", "irfft_inplace"]

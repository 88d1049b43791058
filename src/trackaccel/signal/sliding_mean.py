"""``scipy.ndimage.uniform_filter1d(x, size, mode="nearest")`` in blocks, to the bit.

scipy's filter copies the whole line into a buffer with its ends extended, and writes a second
buffer before the output: about two copies of a long record besides the input and the output.
It is a running sum: ``tmp`` starts as the sum of the first window (added in order from 0.0) and
moves by ``tmp += next - last`` one sample at a time; each output is ``tmp / size``.
:func:`uniform_nearest_blocks` does the same additions in the same order, block by block (a
cumulative sum carries ``tmp`` between blocks), on the input (or its square) read in blocks: the
same numbers, with a few MB of temporaries.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

#: Output samples per block (2 MB of float64).
BLOCK = 1 << 18


def _extended(x: np.ndarray, j0: int, j1: int, square: bool) -> np.ndarray:
    """``x[clip(j, 0, n - 1)]`` for ``j`` in ``j0:j1`` as float64 (squared with ``square``)."""
    n = x.size
    lo, hi = min(max(j0, 0), n), max(min(j1, n), 0)
    left, right = max(0, min(j1, 0) - j0), max(0, j1 - max(j0, n))
    mid = np.asarray(x[lo:hi], dtype=np.float64)
    if left or right:
        mid = np.concatenate([np.full(left, float(x[0])), mid, np.full(right, float(x[-1]))])
    return mid * mid if square else mid


def uniform_nearest_blocks(x: np.ndarray, size: int, square: bool = False,
                           block: int = BLOCK) -> Iterator[tuple[int, int, np.ndarray]]:
    """``(a, b, m)`` with ``m == uniform_filter1d(x ** 2 if square else x, size, mode="nearest")[a:b]``
    (float64, the same bits), for consecutive blocks covering ``x`` (1-D, any real or bool dtype)."""
    n = x.size
    size = int(size)
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    s1 = size // 2
    tmp = 0.0
    for a in range(0, n, block):
        b = min(n, a + block)
        t = np.empty(b - a + (1 if a else 0))
        if a == 0:
            # the first window, added in order from 0.0 (cumsum's first value is the sample itself)
            t[0] = np.cumsum(_extended(x, -s1, size - s1, square))[-1]
            lead, start = _extended(x, -s1, b - 1 - s1, square), 1
            t[1:] = _extended(x, size - s1, b - 1 + size - s1, square)
        else:
            t[0] = tmp
            lead, start = _extended(x, a - 1 - s1, b - 1 - s1, square), 1
            t[1:] = _extended(x, a - 1 + size - s1, b - 1 + size - s1, square)
        t[start:] -= lead  # next - last, as scipy's ``*l2++ - *l1++``
        np.cumsum(t, out=t)
        tmp = float(t[-1])
        yield a, b, (t if a == 0 else t[1:]) / size


def uniform_nearest(x: np.ndarray, size: int, square: bool = False, out: np.ndarray | None = None,
                    block: int = BLOCK) -> np.ndarray:
    """``uniform_filter1d(x ** 2 if square else x, size, mode="nearest")`` written into ``out``
    (float64, a new array by default; it must not be ``x``), block by block."""
    out = np.empty(x.size) if out is None else out
    for a, b, m in uniform_nearest_blocks(x, size, square, block):
        out[a:b] = m
    return out


__all__ = ["BLOCK", "uniform_nearest", "uniform_nearest_blocks"]

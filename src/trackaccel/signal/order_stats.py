"""``numpy.quantile`` (linear method) of a long array without its copy.

``numpy.quantile`` partitions a copy of its input: one more record length at the peak of the
detector (:func:`trackaccel.signal.noise.find_quiet_spans`). The quantile is a weighted mean of
two order statistics, so :func:`quantile` finds those two exactly (a sorted sample of every 64th
value brackets them; the values in the bracket, a small fraction of the array, are gathered in
blocks and partitioned) and interpolates them with numpy's own arithmetic (``numpy.quantile`` of
the two at the same weight): the same number, to the bit. A bracket that misses (never seen; a
sample is a few thousand values) or a NaN gives numpy's own answer.
"""

from __future__ import annotations

import math

import numpy as np

#: Values examined per block (2 MB of float64).
BLOCK = 1 << 18
#: Every this many values go into the bracketing sample.
SAMPLE_STEP = 64


def quantile(a: np.ndarray, q: float, block: int = BLOCK) -> float:
    """``float(numpy.quantile(a, q))`` of a 1-D float array, with memory of a small fraction of it."""
    a = np.asarray(a, dtype=np.float64)
    n = a.size
    if a.ndim != 1 or n < 4 * SAMPLE_STEP or not 0.0 <= q <= 1.0:
        return float(np.quantile(a, q))
    if any(bool(np.isnan(a[i : i + block]).any()) for i in range(0, n, block)):
        return float(np.quantile(a, q))
    v = (n - 1) * q  # numpy's virtual index (linear method)
    lo = int(math.floor(v))
    if lo >= n - 1:  # the top value: numpy's own (no interpolation)
        return float(np.quantile(a, q))
    hi = lo + 1
    gamma = v - math.floor(v)
    s = np.sort(a[::SAMPLE_STEP])
    m = s.size
    margin = 8 * math.isqrt(m) + 8  # about 16 standard deviations of a sampled rank
    i1, i2 = int(lo / n * m) - margin, int(hi / n * m) + margin
    t1 = -math.inf if i1 <= 0 else float(s[i1])
    t2 = math.inf if i2 >= m - 1 else float(s[i2])
    del s
    below = 0
    parts = []
    for i in range(0, n, block):
        blk = a[i : i + block]
        below += int(np.count_nonzero(blk < t1))
        parts.append(blk[(blk >= t1) & (blk <= t2)])
    cand = np.concatenate(parts)
    del parts
    if not (below <= lo and hi < below + cand.size):
        return float(np.quantile(a, q))
    k_lo, k_hi = lo - below, hi - below
    cand.partition([k_lo, k_hi])
    # numpy's interpolation between the two order statistics: the same weight on two values
    return float(np.quantile(np.array([cand[k_lo], cand[k_hi]]), gamma))


__all__ = ["BLOCK", "SAMPLE_STEP", "quantile"]

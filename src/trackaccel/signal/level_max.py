"""The largest value of a signal over a sublevel set of another, for every level at once.

The context-free route's interval needs, for each noise surrogate's output ``y``, the largest
``y`` (and ``-y``) over the region where the estimate ``d`` lies below a level ``t``
(``d <= t``), and ``t`` depends on the noise floor, which is known only once every surrogate has
run. Keeping every output until then costs ``count`` copies of the record; running them all
again doubles the time. :class:`SublevelOrder` sorts ``d`` once; :meth:`SublevelOrder.staircase`
reduces one ``y`` to the running maximum of ``y`` taken in that order, kept only where it
rises (a few tens of steps: the records of a sequence), from which :meth:`Staircase.max_below`
reads ``max(y[d <= t])`` for any ``t``: the same number as ``numpy.max(y[d <= t])`` (a maximum
does not depend on the order it is taken in), with no full-length array kept per surrogate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Samples gathered per block by :meth:`SublevelOrder.staircase` (4 MB of float64 and its index).
BLOCK = 1 << 19


@dataclass(frozen=True)
class Staircase:
    """The running maximum of ``y`` in the order of increasing ``d``, where it changes.

    ``pos[i]``: the position (in that order) from which the running maximum is ``val[i]``.
    """

    pos: np.ndarray
    val: np.ndarray

    def max_first(self, count: int) -> float:
        """``max`` of the first ``count`` values in the order (``count`` >= 1)."""
        if count <= 0:
            return float(np.max(np.empty(0)))  # numpy's own error for an empty region
        i = int(np.searchsorted(self.pos, count - 1, side="right")) - 1
        return float(self.val[i])


class SublevelOrder:
    """The samples of ``d`` in increasing order (NaN last; ties in any order), to read ``max(y[d <= t])`` for any ``t``
    from a :class:`Staircase` of ``y``. Holds only the order (4 bytes a sample below 2^31
    samples), not ``d``."""

    def __init__(self, d: np.ndarray) -> None:
        d = np.asarray(d, dtype=float)
        self.shape = d.shape
        # any ascending order will do (the first count_le(d, t) samples are {d <= t}, ties or
        # not); quicksort sorts the indices in place, a stable sort needs half as much again
        idx = np.argsort(d, kind="quicksort")
        self.order = _as_int32_inplace(idx) if d.size < 2**31 else idx
        del idx

    @staticmethod
    def count_le(d: np.ndarray, t: float) -> int:
        """How many samples of ``d`` are ``<= t`` (the region's size), in blocks."""
        return sum(int(np.count_nonzero(d[a : a + BLOCK] <= t)) for a in range(0, d.size, BLOCK))

    def staircase(self, y: np.ndarray, negate: bool = False) -> Staircase:
        """The running maximum of ``y`` (of ``-y`` with ``negate``) in the order of ``d``, where it changes."""
        y = np.asarray(y, dtype=float)
        if y.shape != self.shape:
            raise ValueError(f"y has shape {y.shape}, the order was made for {self.shape}")
        pos: list[np.ndarray] = []
        val: list[np.ndarray] = []
        cur: float | None = None
        for a in range(0, y.size, BLOCK):
            blk = y[self.order[a : a + BLOCK]]
            if negate:
                np.negative(blk, out=blk)
            run = np.maximum.accumulate(blk)
            if cur is not None:
                np.maximum(run, cur, out=run)
            changed = np.empty(run.size, dtype=bool)
            changed[0] = cur is None or not (run[0] == cur)
            np.not_equal(run[1:], run[:-1], out=changed[1:])
            ch = np.flatnonzero(changed)
            pos.append(ch + a)
            val.append(run[ch])
            cur = float(run[-1])
        return Staircase(np.concatenate(pos) if pos else np.empty(0, np.int64),
                         np.concatenate(val) if val else np.empty(0))


def _as_int32_inplace(idx: np.ndarray) -> np.ndarray:
    """``idx.astype(numpy.int32)`` (values below 2^31) in ``idx``'s own buffer: the int32 values are
    packed to its front block by block (each block's source lies beyond what was written) and the
    buffer is shrunk to them. ``idx`` (a fresh int64 array) is consumed."""
    n = idx.size
    if idx.dtype != np.int64 or not idx.flags.owndata or idx.base is not None or n < 2:
        return idx.astype(np.int32)
    v = idx.view(np.int32)
    for a in range(0, n, BLOCK):
        b = min(n, a + BLOCK)
        v[a:b] = idx[a:b]  # element j (8 bytes at 8j) is read before 4j.. is written: a <= j
    del v
    idx.resize((n + 1) // 2, refcheck=False)  # no view of idx is left
    return idx.view(np.int32)[:n]


__all__ = ["BLOCK", "Staircase", "SublevelOrder"]

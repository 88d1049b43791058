"""Forward-backward second-order-section filtering written into its input, in blocks.

``scipy.signal.sosfiltfilt`` on an array of ``n`` samples holds the odd extension (``n + 2 edge``),
the forward pass (a copy of it) and the backward pass (another copy) at once: about three times
the input besides the input itself, 0.8 GB for the 2^25-point padded displacement of a 10-minute
record. :func:`sosfiltfilt_inplace` gives the same numbers bit for bit (the filter is run sample
by sample with its state carried between blocks, exactly as scipy's loop carries it between
samples) while holding only one block and the two ``edge``-sample extensions besides the input.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import sosfilt, sosfilt_zi, sosfiltfilt

#: Samples filtered per call (2 MB of float64): large enough that the per-call cost is negligible.
BLOCK = 1 << 18


def sosfiltfilt_inplace(sos: np.ndarray, x: np.ndarray, block: int = BLOCK, padlen: int | None = None) -> np.ndarray:
    """``x[:] = scipy.signal.sosfiltfilt(sos, x, padlen=padlen)`` (odd padding) without the copies.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
        Second-order sections.
    x : ndarray, shape (n,), float64, writeable
        Overwritten with the filtered signal.
    block : int
        Samples per ``sosfilt`` call.
    padlen : int, optional
        As scipy's: None gives its default length; 0 no extension (the caller extended ``x``).

    Returns
    -------
    ndarray
        ``x`` itself.
    """
    sos = np.asarray(sos, dtype=np.float64)
    if x.ndim != 1 or x.dtype != np.float64 or not x.flags.writeable:
        raise ValueError("sosfiltfilt_inplace needs a writeable 1-D float64 array")
    n_sections = sos.shape[0]
    ntaps = 2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    edge = 3 * ntaps if padlen is None else int(padlen)  # scipy's default padlen
    n = x.size
    if n <= edge + 1 or n <= 2 * block:
        x[:] = sosfiltfilt(sos, x, padlen=padlen)  # small: scipy's own (and its error for too short a signal)
        return x
    zi = sosfilt_zi(sos)
    if edge == 0:  # no extension: forward from x[0], backward from the forward pass's last sample
        z = zi * x[0:1]
        for a in range(0, n, block):
            x[a : a + block], z = sosfilt(sos, x[a : a + block], zi=z)
        z = zi * x[-1:]
        for b in range(n, 0, -block):
            a = max(0, b - block)
            y, z = sosfilt(sos, x[a:b][::-1], zi=z)
            x[a:b] = y[::-1]
        return x
    # scipy's odd extension: 2 x[0] - x[edge:0:-1] before, 2 x[-1] - x[-2:-(edge+2):-1] after
    left = 2 * x[0:1] - x[edge:0:-1]
    right = 2 * x[-1:] - x[-2 : -(edge + 2) : -1]
    # forward over left extension, x, right extension
    _, z = sosfilt(sos, left, zi=zi * left[0:1])
    for a in range(0, n, block):
        y, z = sosfilt(sos, x[a : a + block], zi=z)
        x[a : a + block] = y
    y_right, z = sosfilt(sos, right, zi=z)
    # backward over the reversed forward output: right extension, then x from its end
    _, z = sosfilt(sos, y_right[::-1], zi=zi * y_right[-1:])
    for b in range(n, 0, -block):
        a = max(0, b - block)
        y, z = sosfilt(sos, x[a:b][::-1], zi=z)
        x[a:b] = y[::-1]
    return x


__all__ = ["BLOCK", "sosfiltfilt_inplace"]

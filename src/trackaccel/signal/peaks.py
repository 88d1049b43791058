"""Peak displacement of a section: the largest downward and upward excursions.

Sign convention: displacement is positive upwards (the accelerometer's sensitive axis pointing
up; flip with ``polarity=-1`` in :func:`trackaccel.signal.integrate.displacement`). The
downward excursion is reported as a positive magnitude, as in the thesis's result tables.

References
----------
Thesis 4.10 and Appendix 3 (peak displacements per bogie window, in mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackaccel.errors import ParameterError


@dataclass(frozen=True)
class Excursions:
    """Largest excursions of a displacement section.

    Attributes
    ----------
    down_m : float [m]
        Largest downward excursion, as a magnitude (>= 0): ``max(0, -min(d))``.
    up_m : float [m]
        Largest upward excursion (>= 0): ``max(0, max(d))``.
    i_down, i_up : int
        Sample index (in the full array) of each.
    """

    down_m: float
    up_m: float
    i_down: int
    i_up: int

    @property
    def peak_m(self) -> float:
        """The larger of the two magnitudes [m]."""
        return max(self.down_m, self.up_m)

    @property
    def direction(self) -> str:
        """``"down"`` or ``"up"``: which excursion is larger."""
        return "down" if self.down_m >= self.up_m else "up"


def excursions(d: np.ndarray, start: int = 0, stop: int | None = None) -> Excursions:
    """Largest downward and upward excursion of ``d[start:stop]``.

    Parameters
    ----------
    d : ndarray [m]
        Displacement, positive up.
    start, stop : int
        Section [samples].

    Returns
    -------
    Excursions
    """
    d = np.asarray(d, dtype=np.float64)
    stop = d.size if stop is None else stop
    if not (0 <= start < stop <= d.size):
        raise ParameterError(f"peak section {start}:{stop} lies outside the record (0:{d.size})")
    seg = d[start:stop]
    i_lo = int(np.argmin(seg))
    i_hi = int(np.argmax(seg))
    return Excursions(
        down_m=max(0.0, -float(seg[i_lo])),
        up_m=max(0.0, float(seg[i_hi])),
        i_down=start + i_lo,
        i_up=start + i_hi,
    )

"""Track damping from free vibration: logarithmic decrement and a decaying-sinusoid fit.

Pure functions on numpy arrays; the sample rate is passed in. Nothing here reads files, plots or
keeps state. The command ``trackaccel damping`` and the reports are thin wrappers over
:func:`analyse_damping`, :func:`find_free_vibration` and :func:`damping_from_peaks`.

Two conventions are offered and always named apart:

* **standard** (default): the logarithmic decrement with the natural log,
  ``delta = (1/n) ln(x0/xn)``, and the damping ratio ``zeta = delta / sqrt(4 pi^2 + delta^2)``
  (exact for a viscously damped single-degree-of-freedom oscillator);
* **thesis** (section 4.11.5): ``(1/n) log10(x0/xn)``, which the thesis reads directly as a
  fraction of critical damping (its Tables 4.5/4.6 "Decrement %" and the 24 % used in the model).
  It is *not* a damping ratio: for the same peaks it is ``delta / ln(10)``, about 2.7 times the
  standard ``zeta`` for light damping. See ``docs/damping.md``.

The decay of the peaks of an acceleration (or volt) record is the same as that of the
displacement: every time derivative of ``A exp(-sigma t) cos(w_d t + phi)`` is again a sinusoid
with the same ``sigma`` and ``w_d``, only phase-shifted. Peaks read off the raw volts, as the
thesis did, therefore give the same decrement.

References
----------
Thesis section 4.11.5 (track damping; Tables 4.5 and 4.6, Figures 4.29 and 4.30) and section
2.3 (Mair's free-vibration method). Standard relations: e.g. W. T. Thomson, *Theory of Vibration
with Applications*, section on logarithmic decrement.

The closed-form relations live in :mod:`trackaccel.signal.decrement` and the record-side steps
(peaks, the free-vibration stretch, the sinusoid fit) in :mod:`trackaccel.signal.free_vibration`;
both are re-exported here, so every name below is importable from this module as before.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError, QualityError
from trackaccel.signal.decrement import (
    damping_ratio,
    equivalent_damping_constant,
    log_decrement,
    log_decrement_from_ratio,
    thesis_decrement,
)
from trackaccel.signal.free_vibration import (
    DampingFit,
    FreeVibration,
    PeakSeries,
    _as_signal,
    find_free_vibration,
    fit_damped_sinusoid,
    noise_rms,
    peak_series,
)

log = logging.getLogger("trackaccel")

__all__ = [
    "DampingFit",
    "DampingResult",
    "FreeVibration",
    "PeakSeries",
    "SeriesDecrement",
    "analyse_damping",
    "analyse_record",
    "damping_from_peaks",
    "damping_ratio",
    "equivalent_damping_constant",
    "find_free_vibration",
    "fit_damped_sinusoid",
    "log_decrement",
    "log_decrement_from_ratio",
    "noise_rms",
    "peak_series",
    "thesis_decrement",
]


# ----------------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SeriesDecrement:
    """The decrement of one peak series over ``n_cycles``.

    Attributes
    ----------
    sign : str
        ``"upper"`` or ``"lower"``.
    x0, xn : float [signal unit]
        First peak and the peak ``n_cycles`` later (measured from the baseline).
    n_cycles : int [cycles]
    log_decrement : float [-]
        ``(1/n) ln(x0/xn)``.
    damping_ratio : float [-]
    thesis_decrement : float [-]
        ``(1/n) log10(x0/xn)`` (thesis convention, read there as a fraction of critical).
    """

    sign: str
    x0: float
    xn: float
    n_cycles: int
    log_decrement: float
    damping_ratio: float
    thesis_decrement: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "series": self.sign,
            "x0": self.x0,
            "xn": self.xn,
            "n_cycles": self.n_cycles,
            "log_decrement": self.log_decrement,
            "damping_ratio": self.damping_ratio,
            "thesis_decrement": self.thesis_decrement,
        }


@dataclass(frozen=True)
class DampingResult:
    """Damping estimated from one free vibration (or from given peaks).

    Attributes
    ----------
    log_decrement : float [-]
        Standard logarithmic decrement per cycle (natural log), mean of the series used.
    damping_ratio : float [-]
        ``zeta = delta / sqrt(4 pi^2 + delta^2)``: fraction of critical damping (standard).
    thesis_decrement : float [-]
        ``(1/n) log10(x0/xn)``, mean of the series: the thesis's convention (section 4.11.5), which
        it reads as a fraction of critical damping. Kept for comparison only.
    frequency_hz : float or None [Hz]
        Damped frequency: from the fit when it converged, else from the peak spacing; None when
        only peaks were given.
    n_cycles : int [cycles]
        Cycles between ``x0`` and ``xn``.
    frequency_from_peaks_hz : float or None [Hz]
        Damped frequency from the mean spacing of the half-cycle extremes.
    series : tuple of SeriesDecrement
        Per series (upper, lower) decrements.
    fit : DampingFit or None
        The decaying-sinusoid fit (None when only peaks were given).
    stretch : FreeVibration or None
        Where the free vibration lies (None when only peaks were given).
    upper, lower : PeakSeries or None
        All picked peaks of the stretch (for plots).
    equivalent_damping_n_s_per_m : float or None [N s/m]
        ``zeta * 2 sqrt(k m)`` when ``k`` and ``m`` were given.
    k_n_per_m, m_kg : float or None
        The stiffness [N/m] and mass [kg] used for it.
    method : str
        ``"record"`` or ``"peaks"``.
    params : dict
        The parameters of the analysis (for provenance).
    """

    log_decrement: float
    damping_ratio: float
    thesis_decrement: float
    frequency_hz: float | None
    n_cycles: int
    frequency_from_peaks_hz: float | None = None
    series: tuple[SeriesDecrement, ...] = ()
    fit: DampingFit | None = None
    stretch: FreeVibration | None = None
    upper: PeakSeries | None = None
    lower: PeakSeries | None = None
    equivalent_damping_n_s_per_m: float | None = None
    k_n_per_m: float | None = None
    m_kg: float | None = None
    method: str = "record"
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def thesis_decrement_percent(self) -> float:
        """The thesis's "Decrement %" (``100 * thesis_decrement``)."""
        return 100.0 * self.thesis_decrement

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (the keys of ``trackaccel damping --json``)."""

        def peaks(p: PeakSeries | None) -> dict[str, Any] | None:
            if p is None:
                return None
            return {"times_s": p.times.tolist(), "values": p.values.tolist(), "baseline": p.baseline}

        return {
            "log_decrement": self.log_decrement,
            "damping_ratio": self.damping_ratio,
            "damping_percent_of_critical": 100.0 * self.damping_ratio,
            "thesis_decrement": self.thesis_decrement,
            "thesis_decrement_percent": self.thesis_decrement_percent,
            "thesis_convention": "(1/n) log10(x0/xn), read by the thesis (4.11.5) as a fraction of critical damping",
            "frequency_hz": self.frequency_hz,
            "frequency_from_peaks_hz": self.frequency_from_peaks_hz,
            "n_cycles": self.n_cycles,
            "series": [s.to_dict() for s in self.series],
            "fit": self.fit.to_dict() if self.fit is not None else None,
            "stretch": self.stretch.to_dict() if self.stretch is not None else None,
            "equivalent_damping_n_s_per_m": self.equivalent_damping_n_s_per_m,
            "k_n_per_m": self.k_n_per_m,
            "m_kg": self.m_kg,
            "method": self.method,
            "params": dict(self.params),
            "upper_peaks": peaks(self.upper),
            "lower_peaks": peaks(self.lower),
        }


# ----------------------------------------------------------------------------------------------
# from peaks
# ----------------------------------------------------------------------------------------------
def _series_decrement(sign: str, x0: float, xn: float, n: int) -> SeriesDecrement:
    d = log_decrement(x0, xn, n)
    return SeriesDecrement(
        sign=sign,
        x0=float(x0),
        xn=float(xn),
        n_cycles=int(n),
        log_decrement=d,
        damping_ratio=float(damping_ratio(d)),
        thesis_decrement=thesis_decrement(x0, xn, n),
    )


def _mean_decrements(series: Sequence[SeriesDecrement]) -> dict[str, float]:
    """The result's decrements, the means over its series: logarithmic, the damping ratio of that
    mean and the thesis's (percent-per-cycle) decrement."""
    delta = float(np.mean([s.log_decrement for s in series]))
    return {"log_decrement": delta, "damping_ratio": float(damping_ratio(delta)),
            "thesis_decrement": float(np.mean([s.thesis_decrement for s in series]))}


def _with_constant(result_kw: dict[str, Any], k: float | None, m: float | None) -> dict[str, Any]:
    if (k is None) != (m is None):
        raise ParameterError("give both the stiffness k [N/m] and the mass m [kg], or neither")
    if k is not None and m is not None:
        result_kw["equivalent_damping_n_s_per_m"] = equivalent_damping_constant(result_kw["damping_ratio"], k, m)
        result_kw["k_n_per_m"] = float(k)
        result_kw["m_kg"] = float(m)
    return result_kw


def damping_from_peaks(
    pairs: list[tuple[float, float]] | tuple[float, float],
    n_cycles: int = 2,
    *,
    k: float | None = None,
    m: float | None = None,
) -> DampingResult:
    """Damping from peak values, as Tables 4.5 and 4.6 give them.

    Parameters
    ----------
    pairs : (x0, xn) or list of (x0, xn) [any unit]
        One pair per peak series (e.g. the upper and the lower series); a positive pair is called
        ``upper``, a negative one ``lower``. The results are the mean over the pairs, as the thesis
        averaged its upper and lower series.
    n_cycles : int [cycles]
        Cycles between ``x0`` and ``xn`` (2 for the thesis's 1st and 3rd peaks).
    k : float, optional [N/m]
        Stiffness for the equivalent damping constant.
    m : float, optional [kg]
        Mass for the equivalent damping constant.

    Returns
    -------
    DampingResult
        ``frequency_hz`` is None (no time information).

    References
    ----------
    Thesis section 4.11.5, Tables 4.5 and 4.6.
    """
    if isinstance(pairs, tuple) and len(pairs) == 2 and not isinstance(pairs[0], (tuple, list)):
        pairs = [pairs]
    pairs = list(pairs)
    if not pairs:
        raise ParameterError("no peaks given: pass at least one pair X0,XN")
    if int(n_cycles) != n_cycles or n_cycles < 1:
        raise ParameterError(f"n_cycles must be a positive whole number, got {n_cycles!r}")
    n = int(n_cycles)
    series = []
    for pair in pairs:
        if len(pair) != 2:
            raise ParameterError(f"a peak pair is X0,XN (two numbers), got {pair!r}")
        x0, xn = pair
        sign = "upper" if float(x0) > 0 else "lower"
        series.append(_series_decrement(sign, x0, xn, n))
    kw: dict[str, Any] = {
        **_mean_decrements(series),
        "frequency_hz": None,
        "n_cycles": n,
        "series": tuple(series),
        "method": "peaks",
        "params": {"pairs": [list(map(float, p)) for p in pairs], "n_cycles": n},
    }
    return DampingResult(**_with_constant(kw, k, m))


# ----------------------------------------------------------------------------------------------
# the whole analysis
# ----------------------------------------------------------------------------------------------
def _decrements_of_series(p: PeakSeries, n_cycles: int | None, stop_amp: float) -> SeriesDecrement | None:
    """x0 = first peak; xn = the peak n cycles later (default: the last one above stop_amp)."""
    amps = p.amplitudes
    keep = np.flatnonzero(amps >= stop_amp)
    if keep.size == 0:
        return None
    # peaks must be consecutive from the first: cut at the first one below stop_amp
    last = int(keep[-1])
    if np.any(amps[: last + 1] < stop_amp):
        last = int(np.argmax(amps < stop_amp)) - 1
    n_avail = last
    if n_avail < 1:
        return None
    n = n_avail if n_cycles is None else int(n_cycles)
    if n > n_avail:
        return None
    sgn = 1.0 if p.sign == "upper" else -1.0
    x0 = sgn * float(amps[0])
    xn = sgn * float(amps[n])
    if abs(xn) >= abs(x0):
        return None
    return _series_decrement(p.sign, x0, xn, n)


def analyse_damping(
    x: np.ndarray,
    fs: float,
    *,
    start: float | None = None,
    end: float | None = None,
    n_cycles: int | None = None,
    k: float | None = None,
    m: float | None = None,
    min_cycles: int = 2,
    min_snr: float = 8.0,
    stop_snr: float = 5.0,
    fit: bool = True,
) -> DampingResult:
    """Damping of the strongest free vibration in ``x`` (or of the stretch ``start``-``end``).

    Steps: find the stretch (:func:`find_free_vibration`) unless given; fit the decaying
    sinusoid (:func:`fit_damped_sinusoid`) and take its offset as the baseline; pick the upper
    and lower peaks (:func:`peak_series`, parabolic interpolation); take ``x0`` (the first peak of
    each series) and ``xn`` (the peak ``n_cycles`` later); compute the standard decrement, the
    damping ratio and the thesis's decrement per series and their mean over the two series (as the
    thesis averaged them); damped frequency from the fit (or the peak spacing).

    Parameters
    ----------
    x : ndarray [signal unit, e.g. V or m/s^2]
        The record.
    fs : float [Hz]
        Sample rate.
    start, end : float, optional [s]
        A given stretch, in seconds from the first sample; skips the detector (both or neither).
    n_cycles : int, optional [cycles]
        Cycles between x0 and xn. Default: as many as both series hold above ``stop_snr`` x noise
        (at least ``min_cycles``).
    k : float, optional [N/m]
    m : float, optional [kg]
        Stiffness and mass for the equivalent damping constant (both or neither).
    min_cycles, min_snr, stop_snr :
        Detector criteria (see :func:`find_free_vibration`); ``stop_snr`` also limits the peaks used.
    fit : bool
        Also fit the decaying sinusoid (default True).

    Returns
    -------
    DampingResult

    Raises
    ------
    QualityError
        No free vibration in the record (or in the given stretch), or too few cycles above the
        noise for ``n_cycles``.
    ParameterError
        A stretch outside the record, or only one of start/end, or only one of k/m.

    References
    ----------
    Thesis section 4.11.5 (Tables 4.5, 4.6; Figures 4.29, 4.30).
    """
    a, fs = _as_signal(x, fs)
    if (k is None) != (m is None):
        raise ParameterError("give both the stiffness k [N/m] and the mass m [kg], or neither")
    if n_cycles is not None and (int(n_cycles) != n_cycles or n_cycles < 1):
        raise ParameterError(f"n_cycles must be a positive whole number, got {n_cycles!r}")
    noise_all = noise_rms(a, fs)
    params: dict[str, Any] = {
        "fs_hz": fs,
        "start_s": start,
        "end_s": end,
        "n_cycles": n_cycles,
        "min_cycles": min_cycles,
        "min_snr": min_snr,
        "stop_snr": stop_snr,
        "fit": fit,
    }
    if (start is None) != (end is None):
        raise ParameterError("give both start and end of the stretch [s], or neither")
    if start is not None and end is not None:
        i0, i1 = int(round(float(start) * fs)), int(round(float(end) * fs))
        if not (0 <= i0 < i1 <= a.size):
            raise ParameterError(
                f"stretch {start:g}-{end:g} s lies outside the record (0-{a.size / fs:g} s) or is empty"
            )
        seg = a[i0:i1]
        # within a given stretch the quiet tail may be short: use the record-wide noise if smaller
        noise = min(noise_all, noise_rms(seg, fs)) if seg.size >= 8 else noise_all
        cands = find_free_vibration(
            seg, fs, min_cycles=1, min_snr=min_snr, stop_snr=stop_snr, min_decay=1.2, min_r2=0.5, noise=noise
        )
        if not cands:
            raise QualityError(
                f"no free vibration in the stretch {start:g}-{end:g} s: no decaying oscillation "
                f"with at least 3 peaks above {min_snr:g} x the noise ({noise:.3g})"
            )
        fv0 = min(cands, key=lambda c: c.start)
        stretch = FreeVibration(
            start=i0,
            stop=i1,
            start_s=i0 / fs,
            end_s=i1 / fs,
            n_peaks=fv0.n_peaks,
            first_amplitude=fv0.first_amplitude,
            snr=fv0.snr,
            decay_r2=fv0.decay_r2,
            frequency_hz=fv0.frequency_hz,
        )
    else:
        noise = noise_all
        cands = find_free_vibration(a, fs, min_cycles=min_cycles, min_snr=min_snr, stop_snr=stop_snr, noise=noise)
        if not cands:
            raise QualityError(
                "no free vibration found: no decaying oscillation with at least "
                f"{2 * min_cycles + 1} regular peaks starting above {min_snr:g} x the noise "
                f"({noise:.3g}) and falling by half or more (give a stretch with start/end to "
                "override)"
            )
        stretch = cands[0]
    seg = a[stretch.start : stretch.stop]
    params["noise_rms"] = noise

    dfit: DampingFit | None = None
    baseline = float(np.median(a)) if start is None else float(np.median(seg))
    if fit:
        try:
            dfit = fit_damped_sinusoid(seg, fs)
            baseline = dfit.offset
            dfit = DampingFit(**{**dfit.__dict__, "t_ref": stretch.start / fs})
        except QualityError as err:
            log.warning("decaying-sinusoid fit failed: %s", err)
            dfit = None
    up, lo = peak_series(seg, fs, baseline=baseline, threshold=3.0 * noise)
    stop_amp = stop_snr * noise
    series = []
    for p in (up, lo):
        sd = _decrements_of_series(p, n_cycles, stop_amp) if n_cycles is not None else None
        series.append((p, sd))
    if n_cycles is None:
        # common n: as many cycles as both usable series hold (or the longer one if only one is usable)
        avail = []
        for p in (up, lo):
            s_all = _decrements_of_series(p, None, stop_amp)
            avail.append(s_all.n_cycles if s_all is not None else 0)
        usable = [v for v in avail if v >= 1]
        if not usable:
            raise QualityError(
                "no free vibration: fewer than two peaks of the same sign above "
                f"{stop_snr:g} x the noise ({noise:.3g})"
            )
        n_use = min(usable)
        series = [(p, _decrements_of_series(p, n_use, stop_amp)) for p in (up, lo)]
    used = [sd for _, sd in series if sd is not None]
    if not used:
        raise QualityError(
            f"not enough free vibration for {n_cycles} cycles: the peaks fall below "
            f"{stop_snr:g} x the noise ({noise:.3g}) sooner"
        )
    n_final = used[0].n_cycles
    tt = np.sort(np.concatenate([up.times, lo.times]))
    freq_peaks = 1.0 / (2.0 * float(np.mean(np.diff(tt)))) if tt.size >= 2 else None
    # the fit uses every sample and is the better frequency; the peak spacing is the fallback
    freq = dfit.frequency_hz if dfit is not None else freq_peaks
    t0 = stretch.start / fs
    up = PeakSeries("upper", up.times + t0, up.values, up.baseline)
    lo = PeakSeries("lower", lo.times + t0, lo.values, lo.baseline)
    kw: dict[str, Any] = {
        **_mean_decrements(used),
        "frequency_hz": freq,
        "frequency_from_peaks_hz": freq_peaks,
        "n_cycles": n_final,
        "series": tuple(used),
        "fit": dfit,
        "stretch": stretch,
        "upper": up,
        "lower": lo,
        "method": "record",
        "params": params,
    }
    return DampingResult(**_with_constant(kw, k, m))


def analyse_record(record: Any, **kw: Any) -> DampingResult:
    """:func:`analyse_damping` on a :class:`~trackaccel.record.Record` (thin wrapper).

    Errors name the record's source file; the result's ``params`` also hold the record's
    source, units, sample rate and processing history, so the estimate carries its provenance.

    Parameters
    ----------
    record : Record
        The record (volts or m/s^2; the decrement does not depend on the unit).
    **kw
        Passed to :func:`analyse_damping` (``start``, ``end`` [s], here on the record's own time
        axis ``record.time``, i.e. including ``record.t0``; ``n_cycles``, ``k`` [N/m], ``m`` [kg]).

    Returns
    -------
    DampingResult
    """
    src = record.meta.source or "<record>"
    for key in ("start", "end"):
        if kw.get(key) is not None:
            kw[key] = float(kw[key]) - record.t0
    try:
        res = analyse_damping(record.samples, record.fs, **kw)
    except QualityError as err:
        raise QualityError(f"{src}: {err}") from None
    except ParameterError as err:
        raise ParameterError(f"{src}: {err}") from None
    params = {
        **res.params,
        "source": src,
        "units": record.units,
        "t0_s": record.t0,
        "history": record.history_dicts(),
    }
    return dataclasses.replace(res, params=params)

"""Double integration of acceleration to displacement: a registry of methods with presets.

Two layers. The methods are pure functions on arrays (``acc`` [m/s^2], ``fs`` [Hz]) registered in
:data:`METHODS`; :func:`displacement` is the Record wrapper that scales volts to m/s^2, runs a
method with parameters from a named preset (:data:`PRESETS`) and the caller's overrides, records
every parameter in the history and measures the peak excursions.

Methods
-------
``fft``
    The thesis route (4.9, FFTINT4.M): end-point line removed; window of ones with Hann tails;
    zeros to a power of two; ``rfft``; DC (and, as the listing does, the first ``dc_bins``) bins
    zeroed; divide by ``-(2 pi f)^2`` with the correct one-sided frequency vector; ``irfft``;
    zero-phase 4th-order Butterworth high-pass; crop to the record.
``time``
    Time-domain cross-check: detrend, taper, pad, then high-pass, cumulative trapezoid, twice,
    and a final high-pass (each high-pass zero phase).

``quiet`` and ``fft-inverse`` (:mod:`trackaccel.signal.methods_extra`) are in :data:`METHODS`
too. The registry is a value (:class:`Registry`): nothing registers itself on import. The model
fit, which needs the vehicle/track model, is not a signal method: the estimation layer
(:mod:`trackaccel.estimate.methods`) adds it to its own registry.

References
----------
Thesis 4.9.1-4.9.13 and Appendix 1.4 (FFTINT4.M); Lynn [63] p. 179 (integration as 1/s).
"""

from __future__ import annotations

import inspect
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import cumulative_trapezoid

from trackaccel.errors import ParameterError
from trackaccel.record import Record
from trackaccel.signal.fft_inplace import filter_real_inplace
from trackaccel.signal.filters import (
    butter_highpass_sos,
    highpass_gain_zero_phase,
    highpass_zero_phase,
)
from trackaccel.signal.filtfilt_inplace import sosfiltfilt_inplace
from trackaccel.signal.methods_extra import fft_inverse_integrate, quiet_integrate
from trackaccel.signal.peaks import Excursions, excursions
from trackaccel.signal.window import flat_region, section_info, section_stages
from trackaccel.signal.window import prepare_section as _prepare

log = logging.getLogger("trackaccel")

Window = tuple[int, int] | None


#: Frequency bins scaled per block by :func:`scale_spectrum` (16 MB of complex128).
SPECTRUM_BLOCK = 1 << 20

#: From this FFT length on (2^22 points: a 2-minute record at 32 kHz), and without stages, the
#: integration runs in the padded array's own buffer (:func:`~trackaccel.signal.fft_inplace.filter_real_inplace`):
#: numpy's rfft/irfft would hold ~4 transform lengths at once (1.1 GB at 2^25). Below it numpy's
#: route is kept, so short records give the same bits as before.
LEAN_MIN_NFFT = 1 << 22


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

        def factor(k: np.ndarray) -> np.ndarray:
            return spectrum_factor(k, nfft, float(fs), int(dc_bins), freq_hp, int(order))

        filter_real_inplace(padded, factor)
        if highpass_hz and highpass_domain == "time":
            sosfiltfilt_inplace(butter_highpass_sos(float(fs), float(highpass_hz), int(order)), padded)
        return crop_inplace(padded, lead, n), info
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


# --------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class Method:
    """A registered integration method: ``func(acc, fs, **params) -> (disp, info)``."""

    name: str
    func: Callable[..., tuple[np.ndarray, dict[str, Any]]]
    description: str = ""

    @property
    def defaults(self) -> dict[str, Any]:
        """Keyword parameters and their defaults (``window`` and ``keep_stages`` excluded)."""
        sig = inspect.signature(self.func)
        return {
            k: p.default
            for k, p in sig.parameters.items()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and k not in ("keep_stages", "window")
        }


@dataclass(frozen=True)
class Registry:
    """Methods and named parameter sets a caller resolves names in, and the default preset.

    The signal layer's own is :data:`SIGNAL_REGISTRY`; the estimation layer
    (:mod:`trackaccel.estimate.methods`) builds a larger one with the model fit. Nothing is
    registered as a side effect of an import: a registry is a value, extended with
    :meth:`with_method` / :meth:`with_preset`.
    """

    methods: Mapping[str, Method]
    presets: Mapping[str, Mapping[str, Any]]
    default_preset: str

    def with_method(self, name: str, func: Callable[..., tuple[np.ndarray, dict[str, Any]]],
                    description: str = "") -> Registry:
        """A copy with ``name`` added (or replaced)."""
        return Registry({**self.methods, name: Method(name, func, description)}, self.presets, self.default_preset)

    def with_preset(self, name: str, params: Mapping[str, Any]) -> Registry:
        """A copy with the preset ``name`` (a ``method`` and its parameters) added or replaced."""
        if "method" not in params:
            raise ParameterError(f"preset {name!r} names no method")
        return Registry(self.methods, {**self.presets, name: dict(params)}, self.default_preset)


#: Integration methods of the signal layer by name (the estimation layer adds ``model-fit``).
METHODS: dict[str, Method] = {
    "fft": Method("fft", fft_double_integrate, "thesis FFT double integration (4.9), corrected frequency vector"),
    "time": Method("time", time_double_integrate, "cumulative trapezoid twice with zero-phase high-passes"),
    "quiet": Method("quiet", quiet_integrate,
                    "double integration pinned to zero over the quiet ends, sensor roll-off undone"),
    "fft-inverse": Method("fft-inverse", fft_inverse_integrate,
                          "FFT route with the sensor roll-off regularised-inverted and a 0.5 Hz high-pass"),
}


def register_method(name: str, func: Callable[..., tuple[np.ndarray, dict[str, Any]]], description: str = "") -> None:
    """Register (or replace) an integration method in :data:`METHODS` (an explicit call, for a
    user's own method; the package itself registers nothing this way).

    ``func(acc [m/s^2], fs [Hz], *, window=None, ..., keep_stages=False) -> (disp [m], info)``:
    keyword-only parameters with defaults; ``info`` should hold ``nfft`` (or None), ``window``
    and ``flat`` (the section where peaks are measured).
    """
    METHODS[name] = Method(name, func, description)


#: Named parameter sets of the signal layer. Each has a ``method`` and that method's parameters.
PRESETS: dict[str, dict[str, Any]] = {
    "thesis": {"method": "fft", "detrend": "endpoints", "taper": 2000, "pad": 2000, "dc_bins": 2,
               "highpass_hz": 15.0, "order": 4, "highpass_domain": "time"},
    "time-domain": {"method": "time", "detrend": "endpoints", "taper": 2000, "pad": 2000,
                    "highpass_hz": 15.0, "order": 4},
    "fft-low": {"method": "fft", "detrend": "endpoints", "taper": 2000, "pad": 32000, "dc_bins": 1,
                "highpass_hz": 2.0, "order": 4, "highpass_domain": "frequency"},
    "fft-inverse": {"method": "fft-inverse", "taper": 2000, "pad": 32000, "rolloff_hz": 1.0, "rolloff_order": 2,
                    "reg": 0.05, "highpass_hz": 0.5, "order": 4},
    #: The study's "fft 5 Hz" route (docs/accuracy.md): its peak is biased low (-56 % at realistic noise).
    "fft-5hz": {"method": "fft", "detrend": "endpoints", "taper": 2000, "pad": 32000, "dc_bins": 1,
                "highpass_hz": 5.0, "order": 4, "highpass_domain": "frequency"},
    "quiet": {"method": "quiet", "quiet_s": 0.03, "rolloff_hz": 1.0, "rolloff_order": 2},
}

#: Preset the signal layer runs when neither a method nor a preset is named: FFT integration with
#: a 5 Hz corner (bias -56 %, spread 22 %; docs/accuracy.md). The estimation layer's defaults
#: (the model fit with context, the context-free route without) are in
#: :mod:`trackaccel.estimate.methods`; ``thesis`` stays the thesis's exact steps.
SIGNAL_DEFAULT_PRESET = "fft-5hz"

#: The signal layer's registry (methods and presets above). The dicts are shared, so a user's
#: :func:`register_method` call is seen here.
SIGNAL_REGISTRY = Registry(METHODS, PRESETS, SIGNAL_DEFAULT_PRESET)


def resolve_params(method: str | None = None, preset: str | None = None, *, registry: Registry | None = None,
                   **overrides: Any) -> tuple[str, str | None, dict[str, Any]]:
    """The method name, preset name and full parameter set a call will run with.

    Order: the method's defaults, then the preset (only keys the method takes), then
    ``overrides`` (``None`` values ignored). Unknown methods, presets or parameters raise
    :class:`ParameterError` listing what is allowed. ``registry`` (default
    :data:`SIGNAL_REGISTRY`) is where the names are looked up; with neither a method nor a preset
    its ``default_preset`` runs.
    """
    reg = SIGNAL_REGISTRY if registry is None else registry
    if preset is None and method is None:
        preset = reg.default_preset
    if preset is not None and preset not in reg.presets:
        raise ParameterError(f"unknown preset {preset!r}; presets: {', '.join(reg.presets)}")
    pset = dict(reg.presets[preset]) if preset is not None else {}
    mname = method or pset.get("method", "fft")
    if mname not in reg.methods:
        raise ParameterError(f"unknown integration method {mname!r}; methods: {', '.join(reg.methods)}")
    m = reg.methods[mname]
    params = dict(m.defaults)
    params.update({k: v for k, v in pset.items() if k != "method" and k in params})
    for k, v in overrides.items():
        if v is None:
            continue
        if k not in params:
            raise ParameterError(
                f"method {mname!r} has no parameter {k!r}; parameters: {', '.join(sorted(params))}"
            )
        params[k] = v
    return mname, preset, params


@dataclass(frozen=True, eq=False)
class DisplacementResult:
    """Displacement of one record section and its peak excursions.

    Attributes
    ----------
    record : Record
        Displacement [m], same length as the input, with the history of every step.
    method : str
    preset : str or None
    params : dict
        Every parameter the method ran with (also in the last history step).
    factor : float or None
        Calibration factor applied [m/s^2 per V] (None if the input was already m/s^2).
    window : (int, int)
        Section of interest [samples].
    peak_region : (int, int)
        Samples over which the peaks were measured (the flat part of the window).
    peaks : Excursions
    nfft : int or None
    stages : dict or None
        Intermediate signals (``keep_stages=True``): input volts/acceleration and the method's.
    fit : dict or None
        What a fitting method found (``model-fit``: ``kb_fit_n_per_m``, ``scales``,
        ``t_fit_s``, ``band_rms_residual``).
    """

    record: Record
    method: str
    preset: str | None
    params: dict[str, Any]
    factor: float | None
    window: tuple[int, int]
    peak_region: tuple[int, int]
    peaks: Excursions
    nfft: int | None = None
    stages: dict[str, Any] | None = field(default=None, repr=False)
    fit: dict[str, Any] | None = None

    @property
    def peak_down_mm(self) -> float:
        """Largest downward excursion [mm] (a magnitude)."""
        return 1000.0 * self.peaks.down_m

    @property
    def peak_up_mm(self) -> float:
        """Largest upward excursion [mm]."""
        return 1000.0 * self.peaks.up_m

    @property
    def peak_displacement_mm(self) -> float:
        """The larger of the two [mm]."""
        return 1000.0 * self.peaks.peak_m

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the keys ``trackaccel process --json`` prints)."""
        r = self.record
        return {
            "source": r.meta.source,
            "run": r.meta.run,
            "site": r.meta.site,
            "peak_down_mm": self.peak_down_mm,
            "peak_up_mm": self.peak_up_mm,
            "peak_displacement_mm": self.peak_displacement_mm,
            "peak_direction": self.peaks.direction,
            "t_peak_down_s": r.t0 + self.peaks.i_down / r.fs,
            "t_peak_up_s": r.t0 + self.peaks.i_up / r.fs,
            "fs_hz": r.fs,
            "n_samples": r.n,
            "method": self.method,
            "preset": self.preset,
            "calibration_factor": self.factor,
            "window_samples": list(self.window),
            "peak_region_samples": list(self.peak_region),
            "nfft": self.nfft,
            "parameters": dict(self.params),
            "fit": self.fit,
            "history": r.history_dicts(),
        }


def signed(samples: np.ndarray, polarity: int) -> np.ndarray:
    """``polarity * samples`` without a copy for ``polarity == 1`` (the same numbers: 1 * x == x
    and -1 * x == -x exactly); a 10-minute record is 154 MB."""
    return samples if polarity == 1 else -samples


def to_acceleration(record: Record, factor: float | None = None) -> Record:
    """Volts to m/s^2 by the calibration factor (thesis 4.9.2); an m/s^2 record passes through.

    Parameters
    ----------
    record : Record
        Units ``V`` (needs ``factor``) or ``m/s^2``.
    factor : float [m/s^2 per V]
        From the tone calibration (:func:`trackaccel.signal.calibrate.calibrate`).
    """
    if record.units == "m/s^2":
        if factor is not None:
            raise ParameterError(f"{record.meta.source or '<record>'}: record is already in m/s^2; a calibration factor does not apply")
        return record
    if record.units != "V":
        raise ParameterError(f"{record.meta.source or '<record>'}: cannot integrate a record in {record.units}")
    if factor is None:
        raise ParameterError(
            f"{record.meta.source or '<record>'}: record is in volts; give a calibration factor "
            "(factor, or a calibration file)"
        )
    factor = float(factor)
    if not math.isfinite(factor) or factor == 0:
        raise ParameterError(f"calibration factor must be finite and non-zero, got {factor!r}")
    return record.with_step(record.samples * factor, "scale", {"factor": factor, "from": "V", "to": "m/s^2"}, units="m/s^2")


def displacement(
    record: Record,
    method: str | None = None,
    *,
    preset: str | None = None,
    factor: float | None = None,
    window: Window = None,
    polarity: int = 1,
    keep_stages: bool = False,
    registry: Registry | None = None,
    **params: Any,
) -> DisplacementResult:
    """Displacement of a record by a registered method, with its peak excursions.

    Parameters
    ----------
    record : Record
        Volts (then ``factor`` is needed) or m/s^2.
    method : str, optional
        A name in the registry's methods; default the preset's.
    preset : str, optional
        A name in the registry's presets. When neither a method nor a preset is named: the
        registry's default (the signal layer's: ``fft-5hz``, biased low: docs/accuracy.md).
        ``thesis`` reproduces the thesis's steps. The record-level entry point with context
        (the model fit) and the context-free route is
        :func:`trackaccel.estimate.process_record`.
    factor : float [m/s^2 per V], optional
        Calibration factor for a record in volts.
    window : (int, int), optional
        Section of interest [samples], tails included; default the whole record.
    polarity : {1, -1}
        Multiply the acceleration by this first (-1 when the accelerometer's positive axis
        points down); displacement is reported positive up.
    keep_stages : bool
        Keep the intermediate signals for :func:`trackaccel.plots.signal.stages_figure`.
    registry : Registry, optional
        Where method and preset names are looked up (default :data:`SIGNAL_REGISTRY`).
    **params
        Overrides of the method's parameters (e.g. ``highpass_hz=0``, ``taper=1000``, ``pad=0``).

    Returns
    -------
    DisplacementResult

    Raises
    ------
    ParameterError
        Unknown method/preset/parameter, missing factor, window outside the record, record or
        window shorter than the taper.

    References
    ----------
    Thesis 4.9 and Appendix 1.4.
    """
    if polarity not in (1, -1):
        raise ParameterError(f"polarity must be 1 or -1, got {polarity!r}")
    mname, pname, p = resolve_params(method, preset, registry=registry, **params)
    reg = SIGNAL_REGISTRY if registry is None else registry
    acc_rec = to_acceleration(record, factor)
    src = record.meta.source or "<record>"
    try:
        disp, info = reg.methods[mname].func(
            signed(acc_rec.samples, polarity), acc_rec.fs, window=window, keep_stages=keep_stages, **p
        )
    except ParameterError as exc:
        raise ParameterError(f"{src}: {exc}") from None
    return result_from_method(record, acc_rec, disp, info, method=mname, preset=pname, params=p,
                              factor=factor, polarity=polarity, keep_stages=keep_stages)


def result_from_method(record: Record, acc_rec: Record, disp: np.ndarray, info: Mapping[str, Any], *,
                       method: str, preset: str | None, params: Mapping[str, Any], factor: float | None,
                       polarity: int, keep_stages: bool = False) -> DisplacementResult:
    """The :class:`DisplacementResult` of a method's ``(disp, info)`` on ``acc_rec`` (the
    acceleration record made from ``record``): history step, peaks over ``info["flat"]``, stages
    and the fitting method's ``fit`` keys."""
    sec = tuple(int(x) for x in info.get("window", (0, record.n)))
    flat = tuple(int(x) for x in info.get("flat", sec))
    p = dict(params)
    step_params = {"method": method, "preset": preset, "window": list(sec), "polarity": polarity, **p}
    if info.get("nfft") is not None:
        step_params["nfft"] = int(info["nfft"])
    out = acc_rec.with_step(disp, f"displacement_{method}", step_params, units="m")
    ex = excursions(disp, *flat)
    stages = None
    if keep_stages:
        stages = {"input": record.samples, "input_units": record.units, "acceleration": polarity * acc_rec.samples}
        stages.update(info.get("stages") or {})
    return DisplacementResult(
        record=out,
        method=method,
        preset=preset,
        params=p,
        factor=None if record.units == "m/s^2" or factor is None else float(factor),
        window=sec,  # type: ignore[arg-type]
        peak_region=flat,  # type: ignore[arg-type]
        peaks=ex,
        nfft=info.get("nfft"),
        stages=stages,
        fit={k: info[k] for k in FIT_KEYS if k in info} or None,
    )


#: What a fitting method's ``info`` may carry into :attr:`DisplacementResult.fit`.
FIT_KEYS = ("kb_fit_n_per_m", "scales", "t_fit_s", "band_rms_residual", "speed_kmh", "speed_scale",
            "load_scales", "kb_prior_n_per_m", "stiffness_scale", "n_bogies", "peak_sigma_rel", "template_source",
            "template_dt_s", "located")


__all__ = [
    "FIT_KEYS",
    "METHODS",
    "PRESETS",
    "SIGNAL_DEFAULT_PRESET",
    "SIGNAL_REGISTRY",
    "DisplacementResult",
    "Method",
    "Registry",
    "displacement",
    "fft_double_integrate",
    "fft_inverse_integrate",
    "flat_region",
    "quiet_integrate",
    "register_method",
    "resolve_params",
    "result_from_method",
    "signed",
    "time_double_integrate",
    "to_acceleration",
]

"""Double integration of acceleration to displacement: a registry of methods with presets.

Two layers. The methods are pure functions (the thesis's two routes in
:mod:`trackaccel.signal.double_integration`) on arrays (``acc`` [m/s^2], ``fs`` [Hz]) registered in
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

from trackaccel.errors import ParameterError
from trackaccel.record import Record
from trackaccel.signal.double_integration import fft_double_integrate, time_double_integrate
from trackaccel.signal.methods_extra import fft_inverse_integrate, quiet_integrate
from trackaccel.signal.peaks import Excursions, excursions
from trackaccel.signal.window import flat_region

log = logging.getLogger("trackaccel")


Window = tuple[int, int] | None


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


def _scaled_by(record: Record) -> float | None:
    """The factor of the record's last volts-to-m/s^2 step, if it has one."""
    for step in reversed(record.history):
        if step.name == "scale" and step.params.get("to") == "m/s^2":
            f = step.params.get("factor")
            return float(f) if isinstance(f, (int, float)) else None
    return None


def to_acceleration(record: Record, factor: float | None = None) -> Record:
    """Volts to m/s^2 by the calibration factor (thesis 4.9.2); an m/s^2 record passes through.

    Parameters
    ----------
    record : Record
        Units ``V`` (needs ``factor``) or ``m/s^2`` (then no factor, or the very factor its last
        scale step was made with: a record scaled by :func:`to_acceleration` passes through).
    factor : float [m/s^2 per V]
        From the tone calibration (:func:`trackaccel.signal.calibrate.calibrate`).
    """
    if record.units == "m/s^2":
        if factor is not None and _scaled_by(record) == float(factor):
            return record  # already scaled by this very factor (its last scale step says so)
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
        factor=None if factor is None else float(factor),  # an m/s^2 record has one only if scaled by it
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
            "template_dt_s", "located", "peak_sigma_parts")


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

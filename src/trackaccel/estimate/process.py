"""``process_record``: the one path from a record to its displacement, peaks, interval and caveat.

``trackaccel process``, the pipeline's process stage and the batch all call it. Which method runs:

* a method or preset named: that one (the model fit by name needs a context);
* FFT settings (``highpass_hz``, ``taper``, ``pad``) without a method: the FFT route
  (:data:`~trackaccel.estimate.methods.CONTEXT_FREE_PRESET`) with them;
* a context that can be fitted (bogies and a speed): the model fit
  (:data:`~trackaccel.estimate.methods.DEFAULT_PRESET`) over the whole record;
* otherwise: the context-free route (:func:`trackaccel.estimate.context_free.estimate_context_free`),
  which chooses its method from the record's own noise.

The interval: the model fit's own uncertainty combined with the model error
(:mod:`trackaccel.estimate.interval`); the context-free route's own; another method's study
quantiles (none when its parameters were changed).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.estimate import context_free as cf
from trackaccel.estimate.context import RecordContext
from trackaccel.estimate.interval import (
    ERROR_STATS,
    STUDY_MODEL_ERROR,
    ModelError,
    RelativeInterval,
    model_fit_interval,
    study_interval,
)
from trackaccel.estimate.methods import (
    CONTEXT_FREE_PRESET,
    DEFAULT_PRESET,
    REGISTRY,
    resolve_params,
)
from trackaccel.record import Record
from trackaccel.signal.integrate import (
    DisplacementResult,
    result_from_method,
    signed,
    to_acceleration,
)
from trackaccel.signal.peaks import Excursions, excursions

#: FFT settings a caller may give without naming a method (they select the FFT route).
FFT_SETTINGS = ("highpass_hz", "taper", "pad")
#: Methods that undo or model the sensor's roll-off: the parameters it is passed as.
ROLLOFF_PARAMS = ("rolloff_hz", "rolloff_order")


@dataclass(frozen=True, eq=False)
class ProcessResult:
    """What :func:`process_record` found for one record.

    Attributes
    ----------
    result : DisplacementResult
        The displacement record [m] (with its history), method, preset, parameters, peaks.
    interval : RelativeInterval or None
        Relative quantiles of the downward peak's error; :attr:`peak_interval_mm` applies them.
    caveat : str or None
        One line for the user about what the number means (None for a fit within its study).
    context : RecordContext or None
        The context the model fit used (None for the other methods).
    note : str
        Why this method (where the context came from, or why there is none).
    noise, noise_floor_mm : the context-free route's measurement of the record's noise
    fit : dict or None
        The model fit's stiffness and load scales, fitted speed, passing times ...
    """

    result: DisplacementResult
    interval: RelativeInterval | None
    caveat: str | None
    context: RecordContext | None
    note: str
    noise: dict[str, Any] | None = None
    noise_floor_mm: float | None = None
    context_free: dict[str, Any] | None = None
    inputs: tuple[str, ...] = field(default_factory=tuple)

    # ---- views
    @property
    def record(self) -> Record:
        return self.result.record

    @property
    def peaks(self) -> Excursions:
        return self.result.peaks

    @property
    def method(self) -> str:
        return self.result.method

    @property
    def preset(self) -> str | None:
        return self.result.preset

    @property
    def fit(self) -> dict[str, Any] | None:
        return self.result.fit

    @property
    def peak_down_mm(self) -> float:
        return self.result.peak_down_mm

    @property
    def peak_up_mm(self) -> float:
        return self.result.peak_up_mm

    @property
    def peak_displacement_mm(self) -> float:
        return self.result.peak_displacement_mm

    @property
    def speed_kmh(self) -> float | None:
        """The speed the model fit used (fitted within the bracket), else None."""
        return None if not self.fit else self.fit.get("speed_kmh")

    @property
    def peak_interval_mm(self) -> tuple[float, float] | None:
        """95 % interval of the true downward peak [mm]."""
        return None if self.interval is None else self.interval.apply(self.peak_down_mm)

    def interval_for(self, peak_mm: float) -> tuple[float, float] | None:
        """The same relative interval applied to another peak read off this displacement."""
        return None if self.interval is None else self.interval.apply(peak_mm)

    def fit_summary(self) -> dict[str, Any] | None:
        """The ``fit`` object of the JSON: stiffness and load scales, speed, bogie times."""
        f = self.fit
        if not f:
            return None
        return {**f, "kb_n_per_m": f.get("kb_fit_n_per_m")}

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``trackaccel process`` (every key it printed before, and more)."""
        d = self.result.to_dict()
        d["caveat"] = self.caveat
        iv = self.peak_interval_mm
        d["peak_interval_mm"] = None if iv is None else [float(iv[0]), float(iv[1])]
        d["interval"] = None if self.interval is None else self.interval.to_dict()
        d["context"] = None if self.context is None else self.context.to_dict()
        if d["context"] is not None:
            d["context"]["note"] = self.note
        d["speed_kmh"] = self.speed_kmh
        d["fit"] = self.fit_summary()
        d["noise"] = self.noise
        d["noise_floor_mm"] = self.noise_floor_mm
        d["context_free"] = self.context_free
        d["method_reason"] = self.note
        return d


def _jsonable_params(p: dict[str, Any]) -> dict[str, Any]:
    """Method parameters for the history (bogies, defect and track as plain values)."""
    out = dict(p)
    if out.get("bogies"):
        out["bogies"] = [{"preset": b.preset, "axle_load_t": b.axle_load_t, "owner": b.owner,
                          "axle_spacing_m": b.axle_spacing_m, "described": b.vehicle is not None}
                         if hasattr(b, "preset") else list(b) for b in out["bogies"]]
    if out.get("defect") is not None and hasattr(out["defect"], "name"):
        out["defect"] = out["defect"].name
    track = out.get("track")
    if track is not None and dataclasses.is_dataclass(track) and not isinstance(track, type):
        out["track"] = {k: v for k, v in dataclasses.asdict(track).items() if v is not None}
    for k, v in list(out.items()):
        if isinstance(v, tuple):
            out[k] = list(v)
    return out


def _check_window(win: tuple[int, int] | None, n: int) -> None:
    if win is not None:
        a, b = win
        if not 0 <= a < b <= n:
            raise ParameterError(f"window {a}:{b} samples lies outside the record (0:{n})")


def process_record(
    record: Record,
    *,
    context: RecordContext | None = None,
    method: str | None = None,
    preset: str | None = None,
    factor: float | None = None,
    window: tuple[int, int] | None = None,
    polarity: int = 1,
    keep_stages: bool = False,
    model_error: ModelError | None = STUDY_MODEL_ERROR,
    note: str = "",
    **params: Any,
) -> ProcessResult:
    """Displacement of one record [m] with its peaks, 95 % interval, caveat and provenance.

    Parameters
    ----------
    record : Record
        Volts (then ``factor``) or m/s^2.
    context : RecordContext, optional
        What is known about the record (vehicles, speed, site ...). With bogies and a speed the
        default is the model fit.
    method, preset : str, optional
        Name a method or preset of :data:`trackaccel.estimate.methods.REGISTRY`.
    factor : float [m/s^2 per V], optional
    window : (int, int), optional
        Section of interest [samples]. The model fit uses the whole record and reads the peaks in
        the window; the other methods integrate the window.
    polarity : {1, -1}
    keep_stages : bool
        Keep intermediate signals (for the stage figure).
    model_error : ModelError, optional
        The model error term of the model fit's interval (default the study's stand-in).
    note : str
        Where the context came from (reported).
    **params
        Method parameter overrides (``highpass_hz``, ``taper``, ``pad`` ...).

    Returns
    -------
    ProcessResult
    """
    given = {k: v for k, v in params.items() if v is not None}
    fft_given = {k: v for k, v in given.items() if k in FFT_SETTINGS}
    ctx = context
    if method is None and preset is None:
        if fft_given:  # FFT settings asked for: the context-free FFT route with them
            preset = CONTEXT_FREE_PRESET
            note = note or f"{'/'.join(fft_given)} given: FFT route"
        elif ctx is not None and ctx.fittable:
            preset = DEFAULT_PRESET
        elif ctx is not None and ctx.describes_record and not ctx.fittable:
            raise ParameterError(f"the model fit needs the {' and '.join(ctx.missing())} too (context: {ctx.source})")
    if method is None and preset is None:
        return _context_free(record, ctx, factor=factor, window=window, polarity=polarity,
                             keep_stages=keep_stages, note=note or "no context (vehicle, speed, site) given",
                             overrides=given)
    mname, pname, _ = resolve_params(method, preset)
    if mname == "model-fit":
        if fft_given:
            raise ParameterError(f"{'/'.join(fft_given)} do not apply to the model fit; "
                                 "choose an FFT preset (fft-5hz or thesis) for them")
        if ctx is None or not ctx.fittable:
            need = "vehicle and speed" if ctx is None else " and ".join(ctx.missing())
            raise ParameterError(f"the model fit needs the record's context: {need}")
        return _model_fit(record, ctx, mname, pname, factor=factor, window=window, polarity=polarity,
                          keep_stages=keep_stages, model_error=model_error, note=note, overrides=given)
    # another method by name: the context (if any) only gives the sensor roll-off
    m_defaults = REGISTRY.methods[mname].defaults
    over = dict(given)
    if ctx is not None and ctx.sensor_highpass is not None and all(k in m_defaults for k in ROLLOFF_PARAMS):
        over.setdefault("rolloff_hz", ctx.rolloff[0])
        over.setdefault("rolloff_order", ctx.rolloff[1])
    res = _run(record, mname, pname, factor=factor, window=window, polarity=polarity, keep_stages=keep_stages,
               overrides=over)
    name = pname or mname
    # a preset with changed parameters is not the one the study measured: no interval then
    interval = None if given else study_interval(name)
    st = ERROR_STATS.get(name)
    how = note or ("preset asked for" if pname else "method asked for")
    if st is not None and not given:
        caveat = (f"method result ({how}): preset {name} has a measured bias of {100 * st['bias']:+.0f} % "
                  f"(spread {100 * st['spread']:.0f} %, {st['n']} synthetic windows at "
                  f"{', '.join(st.get('noise', []))} noise); give the vehicle and speed for the model fit")
    else:
        caveat = (f"method result ({how}): {res.method} ({name}) with these parameters has no measured error; "
                  "FFT routes with a high-pass lose most of the one-sided deflection (docs/accuracy.md)")
    if fft_given and method is None and preset == CONTEXT_FREE_PRESET:
        caveat = "context-free " + caveat
    return ProcessResult(result=res, interval=interval, caveat=caveat, context=None, note=how)


def _run(record, mname, pname, *, factor, window, polarity, keep_stages, overrides) -> DisplacementResult:
    if polarity not in (1, -1):
        raise ParameterError(f"polarity must be 1 or -1, got {polarity!r}")
    mname, pname, p = resolve_params(mname, pname, **overrides)
    acc_rec = to_acceleration(record, factor)
    src = record.meta.source or "<record>"
    try:
        disp, info = REGISTRY.methods[mname].func(signed(acc_rec.samples, polarity), acc_rec.fs, window=window,
                                                  keep_stages=keep_stages, **p)
    except ParameterError as exc:
        raise ParameterError(f"{src}: {exc}") from None
    return result_from_method(record, acc_rec, disp, info, method=mname, preset=pname,
                              params=_jsonable_params(p), factor=factor, polarity=polarity, keep_stages=keep_stages)


def model_fit_caveat(interval: RelativeInterval, failed: str | None = None) -> str | None:
    """The caveat of a model fit's result: a failed fit (``failed``: the reason) says so; an
    interval wider than a factor of 2 names what widens it, the record's noise or the model
    error (the larger of the interval's half-widths, ``interval.parts``); else None."""
    if failed:
        return (f"the fit failed ({failed}): the peak is not determined (the 95 % interval spans a "
                f"factor of {interval.width_ratio():.0f}); check the vehicle, speed and the record's edges")
    if interval.width_ratio() <= 2.0:
        return None
    parts = interval.parts or {}
    noise_hw = float(parts.get("noise_half_width", math.inf))
    model_hw = max(float(parts.get("model_error_half_width_lo", 0.0)),
                   float(parts.get("model_error_half_width_hi", 0.0)))
    why = ("the record's noise leaves the peak poorly determined" if noise_hw >= model_hw else
           "the model error (what the fit's model cannot express: a void, a hanging sleeper, a vehicle "
           "unlike its preset) and the record's noise leave the peak poorly determined")
    return f"the 95 % interval spans a factor of {interval.width_ratio():.1f}: {why}"


def _model_fit(record, ctx: RecordContext, mname, pname, *, factor, window, polarity, keep_stages,
               model_error, note, overrides) -> ProcessResult:
    _check_window(window, record.n)
    over = {**ctx.fit_params(), **overrides}
    res = _run(record, mname, pname, factor=factor, window=None, polarity=polarity, keep_stages=keep_stages,
               overrides=over)
    if window is not None:  # the fit saw the whole record; the peaks in the window
        a, b = window
        res = dataclasses.replace(res, window=(a, b), peak_region=(a, b), peaks=excursions(res.record.samples, a, b))
    caveat = None
    interval = model_fit_interval((res.fit or {}).get("peak_sigma_rel"), model_error)
    if "window" in ctx.source:
        interval = None  # the study's model error is for whole-run fits
        caveat = ("single-window record: the fit sees only the window's bogies, placed from the catalog; "
                  "a window-alone fit had about twice the whole-run error in the study (MARE 16 %) and no "
                  "interval is claimed; it is only as good as the bogie placement and the model "
                  "(docs/accuracy.md); process the whole run record where there is one")
    elif interval is not None:
        caveat = model_fit_caveat(interval, ((res.fit or {}).get("peak_sigma_parts") or {}).get("failed"))
    return ProcessResult(result=res, interval=interval, caveat=caveat, context=ctx, note=note or ctx.source)


def _context_free(record, ctx, *, factor, window, polarity, keep_stages, note, overrides) -> ProcessResult:
    if overrides:
        raise ParameterError(f"parameters {', '.join(sorted(overrides))} need a method or preset named")
    if polarity not in (1, -1):
        raise ParameterError(f"polarity must be 1 or -1, got {polarity!r}")
    acc_rec = to_acceleration(record, factor)
    hp = ctx.rolloff if ctx is not None else cf.DEFAULT_SENSOR_HIGHPASS
    est = cf.estimate_context_free(signed(acc_rec.samples, polarity), acc_rec.fs, factor=factor, window=window,
                                   sensor_highpass=None if hp[0] == 0 else (float(hp[0]), int(hp[1])), keep_stages=keep_stages)
    info = {"window": est.window, "flat": est.flat, "nfft": est.nfft, "stages": est.stages}
    res = result_from_method(record, acc_rec, np.asarray(est.displacement_m, float), info, method=est.method,
                             preset=est.preset, params=_jsonable_params(dict(est.params)), factor=factor,
                             polarity=polarity, keep_stages=keep_stages)
    interval = None
    if est.peak_interval_mm is not None:
        lo, hi = (float(x) for x in est.peak_interval_mm)
        p = res.peak_down_mm
        if lo >= 0 and hi >= lo and hi > 0 and p > 0:  # lo = 0: the noise allows no peak at all
            interval = RelativeInterval(p / hi - 1, p / lo - 1 if lo > 0 else math.inf,
                                        f"context-free route: {est.reason}")
    caveat = est.caveat
    name = est.preset or est.method
    if interval is None and est.peak_interval_mm is None:  # the route gives none: the study's, if any
        interval = study_interval(name)
    if caveat is None and name in ERROR_STATS:  # the route says nothing: the study's numbers
        st = ERROR_STATS[name]
        caveat = (f"context-free result ({note}): preset {name} has a measured bias of {100 * st['bias']:+.0f} % "
                  f"(spread {100 * st['spread']:.0f} %, {st['n']} synthetic windows at "
                  f"{', '.join(st.get('noise', []))} noise); give --vehicle and --speed (or --run N) for the model fit")
        if interval is not None and interval.width_ratio() > 3.0:
            caveat += f"; its 95 % interval spans a factor of {interval.width_ratio():.1f}"
    nf = est.noise_floor_mm
    return ProcessResult(result=res, interval=interval, caveat=caveat, context=None, note=note,
                         noise=dict(est.noise) if est.noise is not None else None,
                         noise_floor_mm=None if nf is None or not math.isfinite(nf) else float(nf),
                         context_free={"method": est.method, "preset": est.preset, "reason": est.reason,
                                       "interval_width_ratio": est.interval_width_ratio})


__all__ = ["FFT_SETTINGS", "ProcessResult", "model_fit_caveat", "process_record"]

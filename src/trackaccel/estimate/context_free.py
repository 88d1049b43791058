"""The context-free displacement route: a record with no vehicle, speed or site.

What it does with one record (:func:`estimate_context_free`):

1. **Quiet stretches**: before the first axle and after the last, from the envelope of the
   band-passed acceleration (:func:`trackaccel.signal.noise.find_quiet_spans`), tightened to where
   a first integration shows the sleeper moving (:func:`trackaccel.signal.baseline.refine_quiet_spans`),
   or given.
2. **The record's noise** there: RMS, Welch spectrum, its mean density in 1-30 Hz
   (:func:`trackaccel.signal.noise.measure_noise`); the digitiser's step when the samples sit on
   a grid and the noise is too small to dither it.
3. **Two candidate routes**: the quiet-baseline integration (displacement and velocity at rest in
   both quiet stretches, :func:`trackaccel.signal.baseline.quiet_baseline_integrate`) when the
   record has both stretches (with rests inside the pass, integrated both ways: in pieces between
   the rests and whole), and the high-pass route ``fft-5hz`` (always possible).
4. **Each route's noise floor and interval**: the route is linear, so the noise's share of its
   displacement is the route applied to the noise alone. ``n_surrogates`` Gaussian noise records
   with the measured spectrum (seeded; plus re-quantisation errors when the digitiser is not
   dithered) are run through the route: their RMS over the pass is ``noise_floor_mm``; their
   largest excursions near the estimate's peak bound what the noise can have done to it. With
   the route's own bias and spread measured on noise-free synthetic passes
   (:data:`METHOD_ERROR`) this gives the 95 % interval of the true peak (see :func:`_propagate`).
5. **The choice**: the quiet-baseline route, held at rest before, after and in every rest inside
   the pass (between bogies or vehicles far enough apart) or only before and after, whichever
   gives the narrower 95 % interval on this record, unless the record's noise makes its
   integration meaningless: its 95 % interval reaches 0 or spans more than
   :data:`MEANINGLESS_RATIO`. Only then, or when the record has no quiet stretch on one side, the
   high-pass route ``fft-5hz`` (biased: it keeps about a third of the peak, stable); ``reason``
   and ``caveat`` say so.

Nothing is registered globally: the estimate layer calls these functions directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trackaccel.errors import ParameterError
from trackaccel.signal.baseline import (
    DEFAULT_DEGREE,
    PiecewiseQuietBaselinePlan,
    refine_quiet_spans,
)
from trackaccel.signal.double_integration import (
    fft_double_integrate,
    fft_double_integrate_consuming,
)
from trackaccel.signal.integrate import METHODS, resolve_params
from trackaccel.signal.level_max import Staircase, SublevelOrder
from trackaccel.signal.noise import (
    NoiseEstimate,
    QuietSpans,
    find_quiet_spans,
    iter_noise_surrogates,
    iter_quantisation_surrogates,
    measure_noise,
    quantisation_step,
)
from trackaccel.signal.peaks import excursions
from trackaccel.signal.window import record_section

#: The accelerometer/amplifier's own low-frequency roll-off when the user names none:
#: (corner [Hz], Butterworth order).
DEFAULT_SENSOR_HIGHPASS: tuple[float, int] = (1.0, 2)

#: Relative error of each route's downward peak on noise-free synthetic passes: (bias, 95 %
#: half-width about it). Measured by ``benchmarks/bench_context_free.py --calibrate`` on single
#: bogies in 1.25 s records (beam truth: sites 1-4, three vehicles, 60/80/100/130 km/h,
#: calibration seeds 101-102, the ``digital-24bit`` chain, whose noise is negligible;
#: docs/accuracy.md "Context-free route"). The half-width is the 95th percentile of
#: |error - bias| over the calibration set. No seed of the tests or of the study tables is among
#: them.
METHOD_ERROR: dict[str, tuple[float, float]] = {
    # re-derived 2026-12-24 by scripts/derive_method_error.py on the study's tapered model truths
    # (12 site/vehicle/speed combinations, every case set, calibration seeds 101-102,
    # digital-24bit, the route forced): 165 passes with both quiet stretches (of 168): bias
    # +1.8 %, sd 3.3 %, p95 |e - b| 6.4 %, max 13.4 %. Before: beam-truth single bogies, +0.7 %,
    # 5.3 % (bench_context_free.py --calibrate)
    "quiet-baseline": (0.018, 0.064),
    # 168 passes: bias -65.4 %, sd 8.5 %, max |e - b| 20.5 % (the max is used, as before: -67.2 %,
    # 14.6 % on the beam-truth bogies)
    "fft-5hz": (-0.654, 0.205),
}

QUIET_BASELINE = "quiet-baseline"
#: Key in ``candidates`` of the quiet-baseline integration not chosen (in pieces or whole).
QUIET_BASELINE_OTHER = "quiet-baseline-other"
FALLBACK_PRESET = "fft-5hz"
#: An interval wider than this (hi / lo) says little: the caveat says so.
WIDE_RATIO = 2.0
#: The quiet-baseline route is used unless the record's noise rivals the peak: its 95 % interval
#: reaches 0 (the noise alone can make the peak) or spans more than this factor (hi / lo). Chosen
#: on the matrix records (docs/accuracy.md "Context-free route: the fallback rule"): at
#: ``quiet-tape`` the route's error stays below the high-pass route's (-65 %) up to widths of 5-6;
#: at ``fm-tape`` widths of 4.6-8 already go with errors of 130-3400 % (the tape's flutter is not
#: in the quiet stretches, so the noise there understates what the pass carries). The previous
#: rule (the narrower interval wins, about 2.6-3.3 for fft-5hz) fell back on half the
#: ``quiet-tape`` records.
MEANINGLESS_RATIO = 4.0


@dataclass(frozen=True)
class ContextFreeEstimate:
    """What the context-free route found for one record.

    displacement_m : displacement [m], same length as the input acceleration
    method, preset, params : what ran (``params`` complete, JSON-ready)
    window, flat : section integrated and section where peaks are read [samples]
    nfft : FFT length or None
    noise : JSON-ready ``noise`` object (at least ``rms_v`` (None without a factor), ``rms_ms2``,
        ``density_1_30_ms2_per_rthz``, ``density_1_30_v_per_rthz``, ``quiet_spans_samples``)
    noise_floor_mm : the displacement noise alone gives with the chosen method [mm]
    peak_interval_mm : 95 % interval of the true downward peak [mm], or None
    interval_width_ratio : hi / lo of that interval (None without one, or when lo is 0)
    reason : one line: why this method for this record
    caveat : one line for the user, or None
    stages : intermediate signals when asked for
    peak_mm : the downward peak read in ``flat`` [mm]
    candidates : per route tried: peak, noise floor, interval, ratio (JSON-ready)
    """

    displacement_m: np.ndarray
    method: str
    preset: str | None
    params: dict[str, Any]
    window: tuple[int, int]
    flat: tuple[int, int]
    nfft: int | None
    noise: dict[str, Any]
    noise_floor_mm: float | None
    peak_interval_mm: tuple[float, float] | None
    interval_width_ratio: float | None
    reason: str
    caveat: str | None
    stages: dict[str, Any] | None = field(default=None, repr=False)
    peak_mm: float | None = None
    candidates: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Route:
    name: str
    disp: np.ndarray  # over the section
    info: dict[str, Any]
    flat: tuple[int, int]  # in section samples
    run: Any  # callable(one section acceleration) -> its displacement
    preset: str | None
    params: dict[str, Any]
    peak_mm: float = 0.0
    floor_mm: float | None = None
    interval: tuple[float, float] | None = None
    ratio: float | None = None
    shift_mm: tuple[float, float] | None = None  # the noise's 97.5 % bounds up / down on the peak [mm]
    remake: Any = None  # callable() -> ``disp`` again (the same bits), or None (stages kept)


def _quiet_route(acc: np.ndarray, fs: float, spans, sensor_highpass, hum_hz, degree, keep_stages) -> _Route:
    """``spans``: the quiet stretches in order (before, the rests inside the pass, after); with
    only the two outer ones the pass is integrated whole (``integration`` "whole"), else piece by
    piece between neighbouring stretches ("pieces")."""
    plan = PiecewiseQuietBaselinePlan(acc.size, fs, spans, sensor_highpass=sensor_highpass, hum_hz=hum_hz,
                                      degree=degree)
    disp, info = plan.apply(acc, keep_stages=keep_stages)

    def run(x):
        return plan.apply(x)[0]

    def remake():
        return plan.apply(acc)[0]

    params = {"quiet_spans_samples": [list(s) for s in spans], "degree": int(degree),
              "sensor_highpass": list(sensor_highpass) if sensor_highpass else None, "hum_hz": hum_hz,
              "section_samples": list(info["window"]), "pieces": len(spans) - 1,
              "integration": "pieces" if len(spans) > 2 else "whole"}
    return _Route(QUIET_BASELINE, disp, info, tuple(info["flat"]), run, None, params,
                  remake=None if keep_stages else remake)


def _fft_route(acc: np.ndarray, fs: float, keep_stages: bool) -> _Route:
    mname, pname, p = resolve_params(None, FALLBACK_PRESET)
    func = METHODS[mname].func
    disp, info = func(acc, fs, window=None, keep_stages=keep_stages, **p)
    sec = info.get("window", (0, acc.size))
    f = info.get("flat", sec)
    flat = (int(f[0]), int(f[1]))

    def run(x):  # x: a surrogate made for this call: its buffer may become the padded array
        return (fft_double_integrate_consuming if func is fft_double_integrate else func)(x, fs, **p)[0]

    def remake():
        return func(acc, fs, window=None, **p)[0]

    params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.items()}
    return _Route(FALLBACK_PRESET, disp, info, flat, run, pname, {"method": mname, **params},
                  remake=None if keep_stages else remake)


Surrogates = Callable[[], Iterator[np.ndarray]]

#: A route's displacement larger than this is not kept while its surrogates run (a long record:
#: it would sit beside each surrogate's transform); it is made again after them, the same bits.
REMAKE_BYTES = 8 << 20  # 2^20 samples, as the lean paths (64 MB until 2026-12-24: docs/reliability.md)


def _propagate(route: _Route, surrogates: Surrogates | None, count: int) -> None:
    """Noise floor and interval of a route (fills ``route`` in place).

    With ``d`` the route's noise-free output, ``n`` its output for the noise alone and
    ``p = max(-(d + n))`` the reported peak: wherever the true peak ``T`` lies in the region R
    where the estimate comes within the noise of its own peak, ``T - max_R n <= p <= T +
    max_R(-n)``. The 97.5 % quantiles of ``max_R n`` and ``max_R (-n)`` over the surrogates bound
    ``T`` by noise; the route's relative error ``e`` (bias b, 95 % half-width h, measured without
    noise) scales it: ``T in [(p - up) / (1 + b + h), (p + down) / (1 + b - h)]``. Both bounds
    hold at once with at least 95 % (each part is a 95 % bound), so the interval is
    conservative; it widens by itself when the noise rivals the signal (R becomes the whole pass
    and ``max_R`` the noise's own largest excursion).

    ``surrogates()`` gives a fresh iterator over the same ``count`` noise records (seeded), one
    record at a time. R depends on the floor, which needs every surrogate, so each output is
    reduced to its running maxima in the order of the estimate (:mod:`trackaccel.signal.level_max`),
    from which the maxima over R are read once the floor is known: one pass over the surrogates,
    the same numbers as the maxima over R themselves, and no output kept.
    """
    f0, f1 = route.flat
    ex = excursions(route.disp, f0, f1)
    p = ex.down_m
    lowest = float(route.disp[ex.i_down])  # the estimate's own minimum (above 0 when it never goes down)
    route.peak_mm = 1e3 * p
    if surrogates is None or count <= 0:
        return
    span = f1 - f0
    order = SublevelOrder(route.disp[f0:f1])  # the region below is {disp <= -(p - 3 floor)}
    dropped = route.remake is not None and route.disp.nbytes > REMAKE_BYTES
    if dropped:
        route.disp = np.empty(0)
    stairs: list[tuple[Staircase, Staircase]] = []
    sq = 0.0
    for x in surrogates():
        nd = route.run(x)[f0:f1]
        del x  # the next surrogate is made without this one alive
        sq += float(np.dot(nd, nd))
        stairs.append((order.staircase(nd, negate=True), order.staircase(nd)))
        del nd
    floor = math.sqrt(sq / (count * span))
    route.floor_mm = 1e3 * floor
    # where the true peak may lie, given the noise: -disp >= p - 3 floor
    if dropped:
        route.disp = route.remake()
    # an estimate that never goes down (p clamped to 0) above the noise has no sample in that
    # region: the region is then its own lowest sample (R never empty; unchanged otherwise, as
    # lowest = -p <= -(p - 3 floor) whenever p > 0)
    size = order.count_le(route.disp[f0:f1], max(-(p - 3.0 * floor), lowest))
    del order
    ups = [s_up.max_first(size) for s_up, _ in stairs]
    dns = [s_dn.max_first(size) for _, s_dn in stairs]
    up = float(np.quantile(ups, 0.975))
    dn = float(np.quantile(dns, 0.975))
    route.shift_mm = (1e3 * up, 1e3 * dn)
    b, hw = METHOD_ERROR[route.name]
    lo = max(0.0, (p - up) / (1 + b + hw))
    hi = (p + dn) / (1 + b - hw)
    route.interval = (1e3 * lo, 1e3 * hi)
    route.ratio = hi / lo if lo > 0 else None


def _park_others(routes: list[_Route], keep: _Route | None) -> None:
    """Drop the displacement of every route but ``keep`` that can make it again and is larger
    than :data:`REMAKE_BYTES` (a long record: each is a record-length array); :func:`_unpark`
    makes it again, the same bits."""
    for r in routes:
        if r is not keep and r.remake is not None and r.disp.size and r.disp.nbytes > REMAKE_BYTES:
            r.disp = np.empty(0)


def _unpark(r: _Route) -> None:
    if r.disp.size == 0 and r.remake is not None:
        r.disp = r.remake()


def _quietest_pieces_noise(x: np.ndarray, fs: float) -> NoiseEstimate | None:
    """Noise of the quietest tenth of the record, in 50 ms pieces (at least two)."""
    w = int(0.05 * fs)
    k = x.size // w
    if k < 2:
        return None
    pieces = x[: k * w].reshape(k, w)
    rms = np.sqrt(np.mean((pieces - pieces.mean(axis=1, keepdims=True)) ** 2, axis=1))
    pick = np.sort(np.argsort(rms)[: max(2, k // 10)])
    try:
        return measure_noise(x, fs, [(int(i) * w, int(i + 1) * w) for i in pick])
    except ParameterError:
        return None


def _abs_width(r: _Route) -> float:
    """hi - lo of a route's interval [mm]; 0 when none was propagated."""
    if r.interval is None:
        return 0.0
    return r.interval[1] - r.interval[0]


def _meaningful(r: _Route) -> bool:
    """True unless the noise rivals the route's peak: its 95 % interval reaches 0 or spans more
    than :data:`MEANINGLESS_RATIO` (a route whose noise was not propagated counts as meaningful)."""
    if r.interval is None:
        return True
    return r.ratio is not None and r.ratio <= MEANINGLESS_RATIO


def estimate_context_free(
    acc_ms2: np.ndarray,
    fs: float,
    *,
    factor: float | None = None,
    window: tuple[int, int] | None = None,
    sensor_highpass: tuple[float, int] | None = DEFAULT_SENSOR_HIGHPASS,
    keep_stages: bool = False,
    quiet_spans: tuple[tuple[int, int], tuple[int, int]] | None = None,
    hum_hz: float | None = 50.0,
    degree: int = DEFAULT_DEGREE,
    n_surrogates: int = 24,
    seed: int = 0,
    route: str = "auto",
    refine: bool = True,
    use_rests: bool = True,
) -> ContextFreeEstimate:
    """Displacement of an acceleration record [m/s^2] with no context (see the module docstring).

    Parameters
    ----------
    acc_ms2 : ndarray [m/s^2]
        Calibrated acceleration, positive up.
    fs : float [Hz]
    factor : float, optional [m/s^2 per V]
        The calibration factor the record was made with: the noise is also given in volts.
    window : (int, int), optional
        Section of the record to work on [samples]; default the whole record.
    sensor_highpass : (float, int) or None
        The sensor/amplifier roll-off (corner [Hz], Butterworth order) the quiet-baseline route
        undoes.
    keep_stages : bool
    quiet_spans : ((int, int), (int, int)), optional
        The quiet stretches before and after the pass [samples of the record]; default found.
    hum_hz : float or None [Hz]
        Mains frequency to remove (quiet-baseline route).
    degree : int
        Degree of the quiet-baseline polynomial.
    n_surrogates : int
        Noise records run through each route for its noise floor and interval (0: none, no
        interval).
    seed : int
        Seed of the surrogates (and of the interval's Monte Carlo).
    route : {"auto", "quiet-baseline", "fft-5hz"}
        ``auto`` chooses from the record's noise; the others force a route.
    refine : bool
        Tighten detected quiet stretches to where the first integration shows the sleeper moving
        (:func:`trackaccel.signal.baseline.refine_quiet_spans`); given stretches are kept.
    use_rests : bool
        Also hold the sleeper at rest where it rests inside the pass (between bogies or
        vehicles far enough apart, :attr:`trackaccel.signal.noise.QuietSpans.rests`): the pass is
        integrated piece by piece (:class:`trackaccel.signal.baseline.PiecewiseQuietBaselinePlan`).
    """
    acc = np.asarray(acc_ms2, dtype=float)
    if acc.ndim != 1 or acc.size < 16:
        raise ParameterError(f"acceleration must be a 1-D record of at least 16 samples, got shape {acc.shape}")
    if route not in ("auto", QUIET_BASELINE, FALLBACK_PRESET):
        raise ParameterError(f"route must be auto, {QUIET_BASELINE} or {FALLBACK_PRESET}, got {route!r}")
    n = acc.size
    w0, w1 = record_section(n, window)
    x = acc[w0:w1]
    # 1) quiet stretches
    if quiet_spans is not None:
        (b0, b1), (a0, a1) = ((int(s[0]) - w0, int(s[1]) - w0) for s in quiet_spans)
        qs = QuietSpans((b0, b1), (a0, a1), (b1, a0), float("nan"), float("nan"))
        detector = "given"
    else:
        try:
            qs = find_quiet_spans(x, fs)
            detector = "envelope"
        except ParameterError:  # too short to look for quiet stretches: the high-pass fallback
            qs = QuietSpans(None, None, None, float("nan"), float("nan"))
            detector = "none (record too short)"
    # 2) noise
    est: NoiseEstimate | None = None
    noise_source = "quiet stretches"
    if qs.spans():
        try:
            est = measure_noise(x, fs, qs.spans())
        except ParameterError:
            est = None
    if est is None:
        # no quiet stretch: the quietest tenth of the record in 50 ms pieces stands in; it holds
        # some of the pass, so the noise (and the interval) comes out larger, not smaller
        est = _quietest_pieces_noise(x, fs)
        noise_source = "quietest 50 ms pieces (no quiet stretch)"
    step = quantisation_step(x)
    undithered = step is not None and est is not None and est.rms < 0.5 * step
    noise: dict[str, Any] = (est.to_json(factor) if est is not None else
                             {"rms_ms2": None, "rms_v": None, "density_1_30_ms2_per_rthz": None,
                              "density_1_30_v_per_rthz": None, "quiet_spans_samples": []})
    noise["quiet_spans_samples"] = [[a + w0, b + w0] for a, b in (est.spans if est is not None else [])]
    noise["detector"] = detector
    noise["source"] = noise_source if est is not None else None
    noise["quantisation_step_ms2"] = step
    noise["dithered"] = None if step is None else not undithered
    # 3) candidates
    routes: list[_Route] = []
    if qs.both and route in ("auto", QUIET_BASELINE):
        try:
            assert qs.before is not None and qs.after is not None  # qs.both
            spans: tuple[tuple[int, int], tuple[int, int]] = (qs.before, qs.after)
            if refine and quiet_spans is None:
                spans = refine_quiet_spans(x, fs, spans, sensor_highpass=sensor_highpass, hum_hz=hum_hz, degree=degree,
                                           rests=qs.rests if use_rests else ())
            rests = [r for r in qs.rests if spans[0][1] < r[0] and r[1] < spans[1][0]] if use_rests else []
            routes.append(_quiet_route(x, fs, [spans[0], *rests, spans[1]], sensor_highpass, hum_hz, degree,
                                       keep_stages))
            if rests:  # integrated both ways: in pieces between the rests and whole (see step 4)
                routes.append(_quiet_route(x, fs, [spans[0], spans[1]], sensor_highpass, hum_hz, degree,
                                           keep_stages))
        except ParameterError:
            if route == QUIET_BASELINE:
                raise
    elif route == QUIET_BASELINE:
        raise ParameterError("quiet-baseline route: the record has no quiet stretch "
                             f"{'before' if qs.before is None else 'after'} the pass")
    if route in ("auto", FALLBACK_PRESET):
        routes.append(_fft_route(x, fs, keep_stages))
    # 4) noise through each route, one surrogate at a time (a long record's memory stays bounded)
    m = x.size
    count = int(n_surrogates) if est is not None else 0
    surrogates: Surrogates | None = None
    if est is not None and count > 0:
        est_ = est

        def surrogates() -> Iterator[np.ndarray]:
            it = iter_noise_surrogates(est_, m, fs, count, np.random.SeedSequence([int(seed), 10]))
            if not undithered:
                return it
            assert step is not None  # undithered needs a step
            q = iter_quantisation_surrogates(x, fs, step, count, np.random.SeedSequence([int(seed), 11]))
            return (a + b for a, b in zip(it, q, strict=True))
    qbs = [r for r in routes if r.name == QUIET_BASELINE]
    for r in qbs:
        _unpark(r)
        _park_others(routes, r)  # a long record's other candidates are not kept beside the surrogates
        _propagate(r, surrogates, count)
    # in pieces or whole: the narrower 95 % interval wins (a tie, or no interval at all, keeps the
    # pieces). Pieces between short rests can be less well determined than one long integration
    # (a degree-7 baseline on 50-100 ms of rest), so which is better is read off the record's own
    # noise, like the rest of the route. Both bound the same true peak, so they are compared by
    # their width in mm (hi - lo), not by hi / lo: a whole integration over a 7 s train whose
    # noise (a floor of 115 mm) made its peak 756 mm had hi / lo 1.25 against the pieces' 2.2
    # (peak 4.1 mm, truth 3.6 mm) and won by the ratio (docs/accuracy.md, "A long record").
    qb = min(qbs, key=_abs_width, default=None)
    for r in routes:
        if r.name == QUIET_BASELINE:
            continue
        if route == "auto" and qb is not None and _meaningful(qb):
            # the quiet-baseline route is taken: the fallback's peak is reported, its noise spared
            f0, f1 = r.flat
            _unpark(r)
            r.peak_mm = 1e3 * excursions(r.disp, f0, f1).down_m
            _park_others(routes, qb)  # only the quiet route's output is needed now
            continue
        _unpark(r)
        _park_others(routes, r)
        _propagate(r, surrogates, count)
    # 5) choice: the quiet-baseline route unless the noise makes its integration meaningless
    if route != "auto":
        chosen = qb if qb is not None else routes[0]
    else:
        chosen = qb if qb is not None and _meaningful(qb) else routes[-1]
    if chosen.name == QUIET_BASELINE:
        if chosen.floor_mm is None:
            reason = "quiet stretches on both sides (noise not propagated)"
        else:
            reason = (f"quiet stretches on both sides; noise floor {chosen.floor_mm:.3g} mm against a peak of "
                      f"{chosen.peak_mm:.3g} mm: integration with the sleeper at rest in both")
            if len(qbs) > 1:
                k = chosen.params["pieces"]
                reason += (f", in {k} pieces between its rests inside the pass (narrower interval than whole)"
                           if k > 1 else ", whole (narrower interval than in pieces between its rests)")
        caveat = None
    else:
        if route == FALLBACK_PRESET:
            reason = "fft-5hz asked for"
        elif qb is None:
            side = "before" if qs.before is None else "after"
            reason = f"no quiet stretch {side} the pass: integration with the sleeper at rest is not possible"
        else:
            reason = (f"the record's noise floor with the quiet-baseline route ({qb.floor_mm or 0:.3g} mm, peak "
                      f"{qb.peak_mm:.3g} mm) makes its integration meaningless: its 95 % interval "
                      f"{'reaches 0' if qb.ratio is None else f'spans a factor of {qb.ratio:.3g}'} "
                      f"(at most {MEANINGLESS_RATIO:g} is used)")
        b, _hw = METHOD_ERROR[FALLBACK_PRESET]
        caveat = (f"context-free high-pass route (fft-5hz): {reason}; it keeps about {100 * (1 + b):.0f} % of the "
                  f"true peak")
    if chosen.interval is not None and (chosen.ratio is None or chosen.ratio > WIDE_RATIO):
        lo, hi = chosen.interval
        wide = (f"the 95 % interval [{lo:.3g}, {hi:.3g}] mm "
                f"{'reaches 0' if chosen.ratio is None else f'spans a factor of {chosen.ratio:.2g}'}: it says little")
        caveat = wide if caveat is None else f"{caveat}; {wide}"
    _park_others(routes, chosen)
    _unpark(chosen)
    s0, s1 = (int(v) for v in chosen.info.get("window", (0, m)))
    if (w0, w1) == (0, n):
        disp = chosen.disp  # the whole record: the route's own array (no second copy of a long record)
    else:
        disp = np.zeros(n)
        disp[w0:w1] = chosen.disp
    cands = {(r.name if r is qb or r.name != QUIET_BASELINE else QUIET_BASELINE_OTHER):
             {"peak_mm": r.peak_mm, "noise_floor_mm": r.floor_mm,
              "peak_interval_mm": None if r.interval is None else list(r.interval),
              "interval_width_ratio": r.ratio,
              "noise_bounds_mm": None if r.shift_mm is None else list(r.shift_mm),
              "method_error": list(METHOD_ERROR[r.name]),
              **({"integration": r.params["integration"]} if r.name == QUIET_BASELINE else {})} for r in routes}
    params = {**chosen.params, "n_surrogates": int(n_surrogates), "seed": int(seed), "route": route}
    return ContextFreeEstimate(
        displacement_m=disp, method=chosen.name, preset=chosen.preset, params=params,
        window=(s0 + w0, s1 + w0), flat=(chosen.flat[0] + w0, chosen.flat[1] + w0),
        nfft=chosen.info.get("nfft"), noise=noise, noise_floor_mm=chosen.floor_mm,
        peak_interval_mm=chosen.interval, interval_width_ratio=chosen.ratio, reason=reason, caveat=caveat,
        stages=chosen.info.get("stages") if keep_stages else None, peak_mm=chosen.peak_mm, candidates=cands)

"""The model fit: displacement read off the vehicle/track model fitted to a record's acceleration.

Per bogie, simulated sleeper accelerations (:func:`trackaccel.estimate.templates.bogie_response`,
passed through the sensor's roll-off) are fitted to the measured acceleration in the band where
it is reliable (default 2-30 Hz, zero-phase band-pass on both): the load scale of each bogie by
(regularised) linear least squares, its passing time by cross-correlation refined between the
decimated grid's samples (below), the ballast
stiffness over a grid (refined by a parabola in log kb, the templates interpolated between grid
points) and, when asked (``speed_range``), the speed within a bracket around the logged one by a
time scale of the templates. The displacement is the fitted sum of the bogies' simulated
displacements. Needs the vehicle(s), speed and site (or defect and stiffness).

**Inverse crime**: on synthetic data made by the same model the fit is flattered; its
robustness is measured with a perturbed model and on mismatch cases (:mod:`trackaccel.accuracy`).

Where the bogies are
    With ``t_guess_s`` (a catalog run's plan) each bogie is searched near its guess. Without, the
    bogies are found in the record: the band-passed acceleration is matched against the first
    bogie's template over the whole section and the ``len(bogies)`` strongest separated
    responses, in time order, are the bogies in passing order.

The speed
    The quasi-static response is a function of position ``x = v t``: at a speed ``sigma v0`` the
    sleeper's displacement is ``d0(sigma t)`` and its acceleration ``sigma^2 a0(sigma t)``. The
    templates are simulated once at the logged speed ``v0`` and time-scaled over the bracket; the
    scale with the smallest band residual (parabola refined) gives the fitted speed. Axle and
    bogie spacings fix the time scale, so the fit does not trade speed against load (which a
    fixed wrong speed would do: the acceleration grows as ``v^2``).

Continuous passing times
    The fit runs on a decimated grid (:data:`SAMPLES_PER_CYCLE` samples per cycle of the band's
    top, 33 samples at 32 kHz and 30 Hz: about 1 ms), but a bogie's centre is not held to it:
    its time is a real number. The correlation's best grid lag is refined by the vertex of the
    parabola through it and its neighbours (the least-squares time for the current scales: the
    correlation is the misfit's only time-dependent term), and each design column is the
    full-rate band-passed template read at the decimated samples' times by linear interpolation
    (at 32 kHz a 30 Hz band signal has ~1000 samples per cycle: the interpolation error is about
    1e-6 of it). Held to the grid, a bogie half a step (0.5 ms) off gave peak errors of -4.7 to
    +2.8 % on noise-free records of the fit's own model (the scales, stiffness and speed trade
    against the misplacement); docs/accuracy.md "Inverse crime: continuous passing times".

Uncertainty
    ``peak_sigma_rel``: the standard deviation of the downward peak from the record's noise
    through the fit: the peak's linear sensitivity to the band samples (``u = dp/dy`` from the
    scales' normal equations with the priors) against the residual's spectrum where the peak's
    information comes from (the residual weighted by the envelope of ``u``, so the record's
    edge transients do not enter; the depletion of the residual along the fitted directions
    undone), plus the profile's curvature in log kb and in the time scale with the noise along
    each profile's own direction (``peak_sigma_parts`` holds the parts; white-in-band is kept as
    ``white_in_band``). A fit with a bogie load <= 0 or a bogie outside the record reports
    :data:`FAILED_FIT_SIGMA`. docs/accuracy.md "The noise sigma now".

References
----------
Thesis 4.11 (the model and its fitted stiffness per site); Tarantola, *Inverse Problem Theory*
(SIAM 2005) ch. 3 (least-squares covariance, Gaussian priors).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal as sps

from trackaccel.errors import ParameterError
from trackaccel.estimate.templates import BogieSpec, bogie_response, same_physics, vehicle_of
from trackaccel.model.params import DefectParams, TrackParams
from trackaccel.signal.window import record_section

Window = tuple[int, int] | None

#: Samples per cycle of the band's top frequency the fit runs at (the decimated grid).
SAMPLES_PER_CYCLE = 32
#: Largest record length x bogies [samples] whose design columns are band-passed one by one
#: with the record's edges (beyond it: band-passed once and shifted, which differs only near the
#: record's ends).
EXACT_DESIGN_SAMPLES = 2_000_000
#: Zeros [s] around a template before the roll-off and the band-pass (their responses to the
#: template's ends decay to 1e-3 within it: the 2 Hz band edge, the 1 Hz roll-off).
TEMPLATE_PAD_S = 1.0
#: Times the stiffness grid may grow past an end where the best point lies (one simulation each).
MAX_GRID_EXTENSIONS = 2
#: Stiffnesses the grid does not grow past [N/m] (ballast per rail seat: 5-200 MN/m).
KB_LIMITS = (5e6, 200e6)
#: Points of the fine stiffness grid between the best coarse point's neighbours.
FINE_KB_STEPS = 13
#: Templates between stiffness grid points from the grid points' filtered templates (True) or
#: filtered again (False: the former route; the two agree to rounding, see ``components_at``).
COMBINE_FILTERED = True


@functools.lru_cache(maxsize=16)
def _bandpass_design(fs: float, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The band-pass's sections, their steady-state initial conditions (``sosfilt_zi``) and the
    odd extension's length ``sosfiltfilt`` uses by default (scipy's ``3 * ntaps``). Private and
    never written to (scipy's filter wants writable buffers, so they are not flagged read-only)."""
    sos = sps.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    ntaps = 2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return sos, sps.sosfilt_zi(sos), 3 * ntaps


def _bandpass(x: np.ndarray, fs: float, lo: float, hi: float) -> np.ndarray:
    """``scipy.signal.sosfiltfilt`` of the order-2 Butterworth band-pass (odd extension of the
    default length), bit for bit, with less work: the design and its initial conditions are made
    once per band, and when the extended signal starts with zeros (a template padded for the
    filters, ``components`` below: 70-80 % of its samples are padding) the forward pass starts
    at its first nonzero sample: from a zero state, zeros in give exact zeros out and leave the
    state zero (tests/estimate/test_model_fit_filters.py)."""
    sos, zi, edge = _bandpass_design(float(fs), float(lo), float(hi))
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size <= edge:
        return sps.sosfiltfilt(sos, x)  # scipy's own route (and its error for a short signal)
    # scipy's odd extension (signal._arraytools.odd_ext), written out for one axis
    ext = np.concatenate((2 * x[:1] - x[edge:0:-1], x, 2 * x[-1:] - x[-2:-(edge + 2):-1]))
    k0 = int(np.argmax(ext != 0))  # the first nonzero sample (0 when there is none)
    if k0 > 0:  # ext[0] == 0: scipy's initial state zi * ext[0] is zero
        y = np.zeros(ext.size)
        y[k0:] = sps.sosfilt(sos, ext[k0:])
    else:
        y = sps.sosfilt(sos, ext, zi=zi * ext[:1])[0]
    y = sps.sosfilt(sos, y[::-1], zi=zi * y[-1:])[0]
    return y[::-1][edge:-edge]


def as_specs(bogies: Sequence[Any]) -> list[BogieSpec]:
    """BogieSpec of each item: a BogieSpec, a ``(preset, axle_load_t)`` pair or a dict with them."""
    out = []
    for b in bogies:
        if isinstance(b, BogieSpec):
            out.append(b)
        elif isinstance(b, dict):
            out.append(BogieSpec(str(b["preset"]), None if b.get("axle_load_t") is None else float(b["axle_load_t"]),
                                 str(b.get("owner", "")),
                                 None if b.get("axle_spacing_m") is None else float(b["axle_spacing_m"])))
        else:
            out.append(BogieSpec(str(b[0]), None if b[1] is None else float(b[1])))
    return out


@dataclass(frozen=True)
class _Template:
    """One linear part of a bogie's response at the record's rate: sample ``i0`` is at
    ``i0 / fs`` from the bogie centre over the sleeper; acceleration and displacement positive UP."""

    kind: str
    i0: int
    acc: np.ndarray
    disp: np.ndarray


def _raw_templates(spec: BogieSpec, kb: float, common: dict[str, Any], split: bool) -> list[_Template]:
    r = bogie_response(spec, common["speed_kmh"], common["site"], float(kb), common["fs"], common["source"],
                       common["zeta_b"], track=common["track"], defect=common["defect"], dt=common["dt"])
    parts = r.parts if (r.parts and split) else {"static": (r.disp, r.acc)}
    i0 = int(round(r.t[0] * common["fs"]))
    # responses are positive down; records positive up
    return [_Template(kind, i0, -np.asarray(a), -np.asarray(d)) for kind, (d, a) in parts.items()]


def _blend(lo: list[_Template], hi: list[_Template], w: float, *, add: bool = False,
           sign: float = 1.0) -> list[_Template]:
    """Templates between two grid points (weight ``w`` of ``hi``) on their common time axis;
    ``add``: ``lo + sign * hi`` instead (a correction added or a difference taken)."""
    out = []
    for a, b in zip(lo, hi, strict=True):
        i0 = min(a.i0, b.i0)
        i1 = max(a.i0 + a.acc.size, b.i0 + b.acc.size)
        idx = np.arange(i0, i1)

        def on(t: _Template, x: np.ndarray, idx=idx) -> np.ndarray:
            return np.interp(idx, t.i0 + np.arange(x.size), x, left=0.0 if x is t.acc else x[0],
                             right=0.0 if x is t.acc else x[-1])

        if add:
            out.append(_Template(a.kind, i0, on(a, a.acc) + sign * on(b, b.acc), on(a, a.disp) + sign * on(b, b.disp)))
        else:
            out.append(_Template(a.kind, i0, (1 - w) * on(a, a.acc) + w * on(b, b.acc),
                                 (1 - w) * on(a, a.disp) + w * on(b, b.disp)))
    return out


def _mix(lists: list[list[_Template]], weights: list[float]) -> list[_Template]:
    """``sum w_i lists[i]`` part by part on the parts' common time axis (beyond a template's
    ends: acceleration 0, displacement held at its end value)."""
    out = []
    for parts in zip(*lists, strict=True):
        i0 = min(t.i0 for t in parts)
        idx = np.arange(i0, max(t.i0 + t.acc.size for t in parts))
        acc = np.zeros(idx.size)
        disp = np.zeros(idx.size)
        for t, w in zip(parts, weights, strict=True):
            src = t.i0 + np.arange(t.acc.size)
            acc += w * np.interp(idx, src, t.acc, left=0.0, right=0.0)
            disp += w * np.interp(idx, src, t.disp, left=t.disp[0], right=t.disp[-1])
        out.append(_Template(parts[0].kind, i0, acc, disp))
    return out


def _time_scaled(tmpls: list[_Template], sigma: float) -> list[_Template]:
    """The templates at ``sigma`` times the speed: ``d(sigma t)``, ``sigma^2 a(sigma t)``."""
    if sigma == 1.0:
        return tmpls
    out = []
    for t in tmpls:
        j0 = math.ceil(t.i0 / sigma)
        j1 = math.floor((t.i0 + t.acc.size - 1) / sigma)
        u = np.arange(j0, j1 + 1) * sigma  # in template samples
        src = t.i0 + np.arange(t.acc.size)
        out.append(_Template(t.kind, j0, sigma**2 * np.interp(u, src, t.acc), np.interp(u, src, t.disp)))
    return out


def model_fit_displacement(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    bogies: tuple = (),
    speed_kmh: float = 100.0,
    site: int | None = 1,
    kb_grid: tuple[float, ...] = (12e6, 17e6, 24e6, 35e6, 50e6, 70e6),
    zeta_b: float | None = None,
    band_hz: tuple[float, float] = (2.0, 30.0),
    rolloff_hz: float = 1.0,
    rolloff_order: int = 2,
    t_guess_s: tuple[float, ...] = (),
    search_s: float = 0.08,
    load_prior: float = 0.15,
    kb_prior: tuple[float, float] = (30e6, 2.0),
    split_dynamic: bool = True,
    dynamic_prior: float = 1.0,
    source: str = "beam",
    speed_range: float = 0.0,
    speed_steps: int = 9,
    track: TrackParams | None = None,
    defect: DefectParams | None = None,
    template_dt: float | None = None,
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement read off the model fitted to the measured acceleration (see the module).

    Parameters
    ----------
    acc : ndarray [m/s^2]
        Acceleration, positive up.
    fs : float [Hz]
    window : (int, int), optional
        Section [samples].
    bogies : tuple of BogieSpec or of (preset, axle_load_t)
        The bogies in the section, in passing order (required).
    speed_kmh : float [km/h]
        The logged speed (the centre of the bracket with ``speed_range``).
    site : int or None
        Sets the defect of the simulated runs (unless ``defect``); None: no known site.
    kb_grid : tuple of float [N/m]
    zeta_b : float, optional
        Ballast damping ratio of the model (default the model's).
    band_hz : (float, float) [Hz]
        Band where the measured acceleration is trusted.
    rolloff_hz, rolloff_order
        The sensor roll-off applied to the simulated accelerations (0 = none).
    t_guess_s : tuple of float [s], optional
        Guessed passing time of each bogie centre from the section start; default: found in the
        record (module docstring).
    search_s : float [s]
        Half-width of the search for a common shift of the guessed times; each bogie is then
        refined within a quarter of it.
    load_prior : float [-]
        Relative uncertainty of the bogies' loads: the load scales are pulled towards 1 with
        weight (noise variance / load_prior^2). 0 = free scales.
    kb_prior : (float, float) [N/m, -]
        Log-normal prior on the ballast stiffness: median and factor of one standard deviation.
        A factor <= 1 turns it off.
    split_dynamic : bool
        Fit a scale to each linear part of a template where the source gives parts (beam).
    dynamic_prior : float [-]
        Relative uncertainty of the dynamic part's scale (pulled towards 1); 0 = free.
    source : {"beam", "model"}
        Simulator of the templates.
    speed_range : float [-]
        Half-width of the speed bracket as a fraction of ``speed_kmh`` (0.08: +/-8 %); 0 = the
        speed is exact.
    speed_steps : int
        Points of the speed grid over the bracket (refined by a parabola).
    track : TrackParams, optional
        Track parameters of the templates other than kb (e.g. a ``trackaccel fit --out`` file).
    defect : DefectParams, optional
        Rail-surface defect of the templates (default the site's).
    template_dt : float [s], optional
        Time step of the model source (default the model's).

    Returns
    -------
    disp : ndarray [m]
    info : dict
        ``kb_fit_n_per_m``, ``scales``, ``load_scales`` (the static scale of each bogie),
        ``t_fit_s``, ``speed_kmh`` (fitted), ``speed_scale``, ``band_rms_residual``,
        ``peak_sigma_rel``, ``located`` (``"record"`` or ``"guess"``), ``n_bogies`` ...
    """
    if not bogies:
        raise ParameterError("model-fit needs the bogies in the section (bogies=...)")
    specs = as_specs(bogies)
    for sp in specs:
        vehicle_of(sp)  # a bad bogie fails here, named by its owner
    specs = [same_physics(sp) for sp in specs]  # one template and one filtering per distinct bogie
    acc = np.asarray(acc, dtype=float)
    n = acc.size
    start, stop = record_section(n, window)
    m = stop - start
    lo, hi = band_hz
    if not 0 < lo < hi < fs / 2:
        raise ParameterError(f"band_hz must satisfy 0 < low < high < fs/2, got {band_hz!r}")
    if not 0 <= speed_range < 0.5:
        raise ParameterError(f"speed_range must be in [0, 0.5), got {speed_range!r}")
    kb_grid = tuple(sorted(float(k) for k in kb_grid))
    if not kb_grid or min(kb_grid) <= 0:
        raise ParameterError(f"kb_grid must hold positive stiffnesses, got {kb_grid!r}")
    # the fit runs on the band-passed signals decimated to ~32 samples per cycle of the band's top
    dec = max(1, int(fs // (SAMPLES_PER_CYCLE * hi)))
    y = _bandpass(acc - acc[start:stop].mean(), fs, lo, hi)[start:stop][::dec]
    md = y.size
    n_eff = max(1.0, 2 * (hi - lo) * m / fs)  # independent samples of the band
    hp = sps.butter(rolloff_order, rolloff_hz, btype="highpass", fs=fs, output="sos") \
        if rolloff_hz > 0 and rolloff_order > 0 else None
    common = dict(speed_kmh=float(speed_kmh), site=None if site is None else int(site), fs=float(fs),
                  source=source, zeta_b=zeta_b, track=track, defect=defect, dt=template_dt)
    uniq = list(dict.fromkeys(specs))
    raw = {k: {s: _raw_templates(s, k, common, split_dynamic) for s in uniq} for k in kb_grid}

    def components(tmpl_by_spec: dict[BogieSpec, list[_Template]]):
        """(bogie, kind, band-passed decimated acc, its first index rel. to the centre [decimated],
        displacement, its first index [samples], rolled-off acc, its first index [samples],
        band-passed acc at the full rate) of every part of every bogie."""
        return _per_bogie(filtered(tmpl_by_spec))

    def _per_bogie(done: dict[BogieSpec, list[tuple]]) -> list[tuple]:
        return [(bi, *p) for bi, s in enumerate(specs) for p in done[s]]

    def filtered(tmpl_by_spec: dict[BogieSpec, list[_Template]]) -> dict[BogieSpec, list[tuple]]:
        """Each distinct bogie's parts rolled off and band-passed (the tuples of ``components``
        without the bogie index)."""
        done: dict[BogieSpec, list[tuple]] = {}
        for s, tl in tmpl_by_spec.items():
            parts = []
            for t in tl:
                pad = int(TEMPLATE_PAD_S * fs)  # room for the roll-off and the band-pass to act
                a_t = np.zeros(2 * pad + t.acc.size)
                a_t[pad:pad + t.acc.size] = t.acc
                if hp is not None:  # from a zero state the leading zeros filter to zeros: skipped
                    a_t[pad:] = sps.sosfilt(hp, a_t[pad:])
                i_r0 = t.i0 - pad
                ph = (-i_r0) % dec  # the decimated template of a centre on the section's decimated grid
                bp = _bandpass(a_t, fs, lo, hi)
                parts.append((t.kind, bp[ph::dec], (i_r0 + ph) // dec, t.disp, t.i0, a_t, i_r0, bp))
            done[s] = parts
        return done

    def lagrange(kb: float) -> tuple[tuple[float, ...], list[float]]:
        """The three grid points around the nearest one to ``kb`` and their Lagrange weights in
        log kb (linear interpolation between two grid points a factor 1.65 apart biased the fitted
        kb by about +2 % and the peak by about -0.6 % on noise-free records of the fit's own
        model)."""
        x = np.log(kb_grid)
        i = min(max(int(np.argmin(np.abs(x - math.log(kb)))), 1), len(kb_grid) - 2)
        xs, u = x[i - 1:i + 2], math.log(kb)
        return kb_grid[i - 1:i + 2], [float(np.prod([(u - xs[b]) / (xs[a] - xs[b]) for b in range(3) if b != a]))
                                      for a in range(3)]

    # The filtered templates of the grid points at one time scale (``grid_sigma``), kept so that a
    # stiffness between grid points combines them (:func:`components_at`) instead of filtering
    # the combined templates again: the mix in log kb, the time scale, the speed correction, the
    # roll-off and the band-pass are all linear, so the two orders agree to rounding, and the
    # fine stiffness grid with the peak's sensitivity (15 of a run record's ~33 filterings) costs
    # additions only. The fitted stiffness, a parabola's vertex through residuals that differ in
    # their last bits, moves by about 1e-10 of itself: the batch's peaks by at most 2.5e-10 of
    # themselves on the committed run records (docs/batch.md "Speed").
    grid_filtered: dict[float, dict[BogieSpec, list[tuple]]] = {}
    grid_sigma: list[float | None] = [None]

    def grid_components(kb: float, sigma: float) -> list[tuple]:
        """``components(templates_at(kb, sigma))`` of a grid point, kept for :func:`components_at`."""
        if grid_sigma[0] != sigma:
            grid_filtered.clear()
            grid_sigma[0] = sigma
        grid_filtered[kb] = filtered(templates_at(kb, sigma))
        return _per_bogie(grid_filtered[kb])

    def components_at(kb: float, sigma: float) -> list[tuple]:
        """``components(templates_at(kb, sigma))``, from the kept grid points when it can be."""
        if not COMBINE_FILTERED or kb in raw or len(kb_grid) < 3 or sigma != grid_sigma[0]:
            return components(templates_at(kb, sigma))
        near, w3 = lagrange(kb)
        if any(k not in grid_filtered for k in near):
            return components(templates_at(kb, sigma))
        got = [grid_filtered[k] for k in near]
        done: dict[BogieSpec, list[tuple]] = {}
        for sp in uniq:
            rows = [g[sp] for g in got]
            if len({len(r) for r in rows}) != 1:
                return components(templates_at(kb, sigma))
            parts = []
            for ps in zip(*rows, strict=True):
                k0, _, j0, d0, i0, a0, r0, b0 = ps[0]
                if any((q[0], q[2], q[4], q[6], q[3].size, q[5].size) != (k0, j0, i0, r0, d0.size, a0.size)
                       for q in ps[1:]):  # the grid points' templates do not share a time axis
                    return components(templates_at(kb, sigma))
                bp = w3[0] * ps[0][7] + w3[1] * ps[1][7] + w3[2] * ps[2][7]
                parts.append((k0, bp[(-r0) % dec::dec], j0, w3[0] * d0 + w3[1] * ps[1][3] + w3[2] * ps[2][3], i0,
                              w3[0] * a0 + w3[1] * ps[1][5] + w3[2] * ps[2][5], r0, bp))
            done[sp] = parts
        return _per_bogie(done)

    def templates_at(kb: float, sigma: float) -> dict[BogieSpec, list[_Template]]:
        if kb not in raw and len(kb_grid) >= 3:
            near, w3 = lagrange(kb)
        if kb in raw:
            base = raw[kb]
        elif len(kb_grid) < 3:  # between two grid points: interpolated linearly in log kb
            k0, k1 = kb_grid[0], kb_grid[-1]
            w = (math.log(kb) - math.log(k0)) / (math.log(k1) - math.log(k0))
            base = {s: _blend(raw[k0][s], raw[k1][s], w) for s in uniq}
        else:  # by the parabola in log kb through the nearest grid point and its neighbours
            base = {s: _mix([raw[k][s] for k in near], w3) for s in uniq}
        out = {s: _time_scaled(tl, sigma) for s, tl in base.items()}
        if correction and sigma == correction["sigma"]:
            # what time scaling misses (the dip's and the sleeper's own dynamics do not scale
            # with speed), measured at one stiffness by a simulation at the fitted speed
            out = {s: [_blend([t], [dt], 1.0, add=True)[0] for t, dt in zip(tl, correction["delta"][s], strict=True)]
                   for s, tl in out.items()}
        return out

    correction: dict[str, Any] = {}

    def place(full: np.ndarray, first: float, size: int, step: int = 1, out: np.ndarray | None = None) -> np.ndarray:
        """``full`` (a template at the full rate) with its first sample at full-rate index
        ``first`` (a real number: linear interpolation between its samples), read at every
        ``step``-th index from 0 on, ``size`` values; zero outside (``out``: a zeroed array of
        ``size`` to write into)."""
        out = np.zeros(size) if out is None else out
        j0 = max(0, math.ceil(first / step))
        j1 = min(size, math.floor((first + full.size - 1) / step) + 1)
        if j1 > j0:
            u = np.arange(j0, j1) * step - first
            i = np.minimum(u.astype(np.int64), full.size - 2)
            f = u - i
            out[j0:j1] = full[i] * (1 - f) + full[i + 1] * f
        return out

    lam = [0.0, 0.0]  # weights of the load and stiffness priors, set from the noise once (below)
    wdyn = 1.0 / dynamic_prior**2 if dynamic_prior > 0 else 0.0  # relative to the load prior's

    def weights(kinds):
        return np.array([lam[0] if k == "static" else lam[0] * wdyn for k in kinds])

    def solve(A, kinds):
        """Scales: least squares, static parts pulled towards 1 (the consist's axle loads) with
        weight lam, dynamic parts (the dip's force, least certain) with lam * wdyn."""
        if lam[0] == 0:
            return np.linalg.lstsq(A, y, rcond=None)[0]
        w = weights(kinds)
        return np.linalg.solve(A.T @ A + np.diag(w), A.T @ y + w)

    exact_ok = n * len(specs) <= EXACT_DESIGN_SAMPLES

    def vertex(cc: np.ndarray, ok: np.ndarray, pos: np.ndarray) -> float:
        """Position of the largest ``cc`` where ``ok``, refined by the vertex of the parabola
        through it and its neighbours (``pos`` in unit steps)."""
        idx = np.flatnonzero(ok)
        j = int(idx[np.argmax(cc[idx])])
        x = float(pos[j])
        if 0 < j < cc.size - 1:
            a, b, c = float(cc[j - 1]), float(cc[j]), float(cc[j + 1])
            den = a - 2 * b + c
            if den < 0:
                x += min(0.5, max(-0.5, 0.5 * (a - c) / den))
        return x

    def design(comps, ks, exact=False):
        """Columns of the bogies centred at full-rate section indices ``ks`` (real numbers)."""
        if not (exact and exact_ok):  # band-passed once, shifted: exact but for the record's edges
            return np.column_stack([place(c[8], ks[c[0]] + c[7], md, dec) for c in comps])
        # each column through the same steps as the record (mean removed, band-passed with the
        # record's edges): a bogie near an edge, whose roll-off tail the record cuts, fits too
        cols = []
        for c in comps:
            full = place(c[6], start + ks[c[0]] + c[7], n)
            cols.append(_bandpass(full - full[start:stop].mean(), fs, lo, hi)[start:stop][::dec])
        return np.column_stack(cols)

    def locate(comps) -> list[float]:
        """Bogie centres [full-rate samples from the section start] found in the record (module
        docstring; on the decimated grid, refined by :func:`fit`)."""
        mine = [c for c in comps if c[0] == 0]
        n_t = max(c[2].size for c in mine)
        tmpl = np.zeros(n_t)
        off = min(c[3] for c in mine)
        for c in mine:
            tmpl[c[3] - off:c[3] - off + c[2].size] += c[2]
        cc = sps.correlate(y, tmpl, mode="full", method="fft")
        centre = np.arange(-(n_t - 1), md) - off
        ok = (centre >= -0.05 * fs / dec) & (centre < md + 0.05 * fs / dec)
        score = np.where(ok, cc, -np.inf)
        axs = max(vehicle_of(s).axs for s in uniq)
        sep = max(1, int(round(1.2 * axs / (speed_kmh / 3.6) * fs / dec)))
        found = []
        for _ in specs:
            j = int(np.argmax(score))
            if not np.isfinite(score[j]):
                break
            found.append(int(centre[j]))
            score[max(0, j - sep):j + sep + 1] = -np.inf
        if len(found) < len(specs):  # not enough separate responses: spread the rest evenly
            found += [int((i + 0.5) * md / len(specs)) for i in range(len(found), len(specs))]
        return [float(k * dec) for k in sorted(found)]

    def fit(comps, ks, kb, refine: bool, exact: bool = False):
        """Residual (with priors), scales, bogie centres [full-rate samples, real], design A.
        ``exact``: the final design through the record's own edges (:data:`EXACT_DESIGN_SAMPLES`)."""
        kinds = [c[1] for c in comps]
        ks = list(ks)
        A = design(comps, ks)
        if refine:
            # 1) one common shift of all the bogies (the guesses share the window's error) ...
            tot = A.sum(axis=1)
            cc = sps.correlate(y, tot, mode="full", method="fft")
            lags = np.arange(-(md - 1), md)
            ok = np.abs(lags * dec / fs) <= search
            shift = vertex(cc, ok, lags)
            ks = [k + shift * dec for k in ks]
            A = design(comps, ks)
        s = solve(A, kinds)
        if refine:
            # 2) ... then each bogie within a quarter of the search, against what the others leave
            for _sweep in range(2):
                for b in range(len(specs)):
                    mine = [j for j, c in enumerate(comps) if c[0] == b]
                    others = A @ s - sum((s[j] * A[:, j] for j in mine), np.zeros(md))
                    off = min(comps[j][3] for j in mine)
                    n_t = max(comps[j][3] - off + comps[j][2].size for j in mine)
                    tmpl = np.zeros(n_t)
                    for j in mine:
                        c = comps[j]
                        tmpl[c[3] - off:c[3] - off + c[2].size] += s[j] * c[2] if abs(s[j]) > 1e-6 else c[2]
                    # lags on the grid; the vertex between them is the least-squares centre
                    cc = sps.correlate(y - others, tmpl, mode="full", method="fft")
                    centre = np.arange(-(n_t - 1), md) - off
                    ok = np.abs((centre * dec - ks[b]) / fs) <= search / 4
                    if ok.any():
                        ks[b] = vertex(cc, ok, centre) * dec
                A = design(comps, ks)
                s = solve(A, kinds)
        if exact:
            A = design(comps, ks, exact=True)
            s = solve(A, kinds)
        pen = float(np.sum(weights(kinds) * (s - 1) ** 2))
        if lam[1]:
            pen += lam[1] * (math.log(kb / kb_prior[0]) / math.log(kb_prior[1])) ** 2
        res = float(np.sqrt((np.sum((y - A @ s) ** 2) + pen) / md))
        return res, s, ks, A

    def disp_of(comps, ks, s) -> np.ndarray:
        # the columns written as the rows of one zeroed array and transposed (a Fortran-ordered
        # view): column_stack's strided copy of the record-long columns took ~45 ms a call, and
        # stacking a list of rows (np.array) still copied them all once more (~30 ms a call)
        D = np.zeros((len(comps), m))
        for j, c in enumerate(comps):
            place(c[4], ks[c[0]] + c[5], m, out=D[j])
        return D.T

    kb_mid = kb_grid[len(kb_grid) // 2]
    comps_mid = grid_components(kb_mid, 1.0)
    if t_guess_s:
        if len(t_guess_s) != len(specs):
            raise ParameterError("t_guess_s needs one time per bogie")
        ks0 = [float(tg * fs) for tg in t_guess_s]
        search = float(search_s)
        located = "guess"
    else:
        ks0 = locate(comps_mid)
        search = min(float(search_s), 0.03)
        located = "record"
    if load_prior > 0 or kb_prior[1] > 1:
        # noise variance of the band from an unconstrained fit at the middle of the grid, per
        # independent sample of the band (2 (hi - lo) T of them: the decimated samples are not)
        r0 = fit(comps_mid, ks0, kb_mid, True)[0]
        var0 = r0**2 * md / n_eff
        lam[0] = var0 / load_prior**2 if load_prior > 0 else 0.0
        lam[1] = var0 if kb_prior[1] > 1 else 0.0

    def best_on_grid(xs, res):
        """Index of the smallest residual and the parabola's vertex through it and its neighbours
        (None at an edge or without a minimum), with the parabola's curvature."""
        i = int(np.argmin(res))
        if 0 < i < len(xs) - 1:
            c = np.polyfit(np.asarray(xs[i - 1:i + 2]), np.asarray(res[i - 1:i + 2]), 2)
            if c[0] > 0:
                xv = -c[1] / (2 * c[0])
                if xs[i - 1] <= xv <= xs[i + 1]:
                    return i, float(xv)
        return i, None

    # 1) the stiffness at the logged speed, every bogie placed
    fits = [fit(comps_mid if k == kb_mid else grid_components(k, 1.0), ks0, k, True) for k in kb_grid]
    # a best stiffness at an end of the grid: the grid grows that way (the data against the prior)
    for _ in range(MAX_GRID_EXTENSIONS):
        i = int(np.argmin([f[0] for f in fits]))
        if len(kb_grid) < 2 or 0 < i < len(kb_grid) - 1:
            break
        step = kb_grid[1] / kb_grid[0] if i == 0 else kb_grid[-1] / kb_grid[-2]
        k_new = kb_grid[0] / step if i == 0 else kb_grid[-1] * step
        if not KB_LIMITS[0] <= k_new <= KB_LIMITS[1]:
            break
        raw[k_new] = {sp: _raw_templates(sp, k_new, common, split_dynamic) for sp in uniq}
        f_new = fit(grid_components(k_new, 1.0), ks0, k_new, True)
        kb_grid = (k_new, *kb_grid) if i == 0 else (*kb_grid, k_new)
        fits = [f_new, *fits] if i == 0 else [*fits, f_new]
    res_kb = np.array([f[0] for f in fits])
    i_kb, _ = best_on_grid(np.log(kb_grid), res_kb)
    ks = fits[i_kb][2]
    kb_best = kb_grid[i_kb]
    sigma = 1.0
    sig_grid: np.ndarray | None = None
    res_sig: np.ndarray | None = None
    if speed_range > 0:
        # 2) the time scale at that stiffness (bogie centres kept), 3) the stiffness again at it
        sig_grid = np.linspace(1 - speed_range, 1 + speed_range, max(3, int(speed_steps)))
        res_sig = np.array([fit(components(templates_at(kb_best, float(g))), ks, kb_best, False)[0]
                            for g in sig_grid])
        i_s, sv = best_on_grid(sig_grid, res_sig)
        sigma = float(sig_grid[i_s] if sv is None else sv)
        if abs(sigma - 1) > 0.005:  # the templates at that speed: one simulation corrects them all
            exact_t = {sp: _raw_templates(sp, kb_best, {**common, "speed_kmh": float(speed_kmh) * sigma}, split_dynamic)
                       for sp in uniq}
            scaled = {sp: _time_scaled(raw[kb_best][sp], sigma) for sp in uniq}
            correction.update(sigma=sigma, delta={sp: [_blend([e], [c], 1.0, add=True, sign=-1.0)[0]
                                                       for e, c in zip(exact_t[sp], scaled[sp], strict=True)]
                                                  for sp in uniq})
        res_kb = np.array([fit(grid_components(k, sigma), ks, k, False)[0] for k in kb_grid])
    # 4) the stiffness on a fine grid between the best grid point's neighbours (templates
    #    interpolated in log kb: the misfit is far from a parabola over the coarse grid)
    i_kb = int(np.argmin(res_kb))
    if len(kb_grid) > 1:
        a_, b_ = max(i_kb - 1, 0), min(i_kb + 1, len(kb_grid) - 1)
        fine = np.exp(np.linspace(math.log(kb_grid[a_]), math.log(kb_grid[b_]), FINE_KB_STEPS))
        res_fine = np.array([fit(components_at(float(k), sigma), ks, float(k), False)[0] for k in fine])
        j, xv = best_on_grid(np.log(fine), res_fine)
        kb_fit = float(fine[j] if xv is None else math.exp(xv))
        kb_curve, res_curve = np.log(fine), res_fine
    else:
        kb_fit = kb_grid[0]
        kb_curve, res_curve = None, None
    # 5) the final fit on templates simulated at the fitted stiffness and speed
    final = {"speed_kmh": float(speed_kmh) * sigma}
    tmpl_final = {sp: _raw_templates(sp, kb_fit, {**common, **final}, split_dynamic) for sp in uniq}
    comps = components(tmpl_final)
    res, s, ks, A = fit(comps, ks, kb_fit, True, exact=True)
    D = disp_of(comps, ks, s)
    disp_sec = D @ s
    disp = np.zeros(n)
    disp[start:stop] = disp_sec

    # ---- the peak's uncertainty from the record's noise (module docstring)
    i_pk = int(np.argmin(disp_sec))
    p_down = -float(disp_sec[i_pk])
    var = res**2 * md / n_eff  # white-in-band noise variance per decimated sample (the priors' scale)
    kinds = [c[1] for c in comps]
    G = A.T @ A + np.diag(weights(kinds)) if lam[0] else A.T @ A
    g = -D[i_pk]
    r_band = y - A @ s

    def profile_at(xs, res_arr, make) -> list[Any] | None:
        """[i, (x, peak, prediction) at the grid's points either side of the misfit's minimum
        ``i``], the scales refitted there (the profile), or None. ``make(x)``: (components, kb)."""
        if xs is None or res_arr is None or len(xs) < 3:
            return None
        i = min(max(int(np.argmin(res_arr)), 1), len(xs) - 2)
        out: list[Any] = [i]
        for x in (float(xs[i - 1]), float(xs[i + 1])):
            c, kb_x = make(x)
            _, s_, ks_, A_ = fit(c, ks, kb_x, False)
            out.append((x, -float(np.min(disp_of(c, ks_, s_) @ s_)), A_ @ s_))
        return out

    prof_kb = profile_at(kb_curve, res_curve, lambda x: (components_at(math.exp(x), sigma), math.exp(x)))
    prof_sig = profile_at(sig_grid, res_sig, lambda x: (components(templates_at(kb_fit, x)), kb_fit))
    # directions the fit has taken out of the residual: the scales' columns, each bogie's time
    # and the profiles' directions in log kb and speed (the residual's spectrum is depleted along
    # them: the leverage below)
    dirs = [A]
    for b in range(len(specs)):
        mine = [j for j, c in enumerate(comps) if c[0] == b]
        kp, km = list(ks), list(ks)
        kp[b] += dec
        km[b] -= dec
        sub = [comps[j] for j in mine]
        dirs.append(((design(sub, kp) - design(sub, km)) @ s[mine])[:, None])
    prof_dirs = {}
    for name, pr in (("kb", prof_kb), ("speed", prof_sig)):
        if pr is not None:
            (x0, _, m0), (x1, _, m1) = pr[1], pr[2]
            prof_dirs[name] = (m1 - m0) / (x1 - x0)
            dirs.append(prof_dirs[name][:, None])
    B = np.hstack(dirs)
    # the noise where the peak's information comes from: the residual weighted by the envelope
    # of the peak's influence on the record (dp/dy at the fitted stiffness and speed) averaged
    # over NOISE_WINDOW_S; a record's edges (the band-pass's and the chain's start-up
    # transients) and stretches far from the bogies do not enter (they held 90 % of the band
    # residual of in-model records: 86 % of one quiet-tape record's was in its first 0.1 s; with them the
    # white-noise sigma was 2-3x the actual error)
    try:
        Gg = np.linalg.solve(G, g)
    except np.linalg.LinAlgError:
        Gg = np.full(G.shape[0], np.nan)
    u_lin = A @ Gg
    S_noise: np.ndarray | None = None
    if np.all(np.isfinite(u_lin)) and np.any(u_lin):
        k_w = max(1, int(round(NOISE_WINDOW_S * fs / dec)))
        wt = np.convolve(np.abs(sps.hilbert(u_lin)), np.ones(k_w) / k_w, mode="same")
        S_noise = _noise_spectrum(r_band, B, fs / dec, NOISE_SMOOTH_HZ, weights=wt / wt.max())

    def var_along(u: np.ndarray, S: np.ndarray) -> float:
        """Var(u . noise) for a noise of spectrum ``S`` (the sandwich u^T C u)."""
        nf = 2 * S.size - 2
        return float(np.sum(np.abs(np.fft.rfft(u, nf)) ** 2 * _rfft_weights(S.size) * S) / nf)

    def curvature_term(xs, res_arr, pr, v, prior_c: float, S) -> float:
        """(dp/dx sigma_x)^2 from the misfit's curvature around its minimum on a grid, the
        in-band white noise of ``var`` replaced by the noise along the profile's direction ``v``
        (``S`` None: kept). ``prior_c``: the prior's part of the curvature of J = md res^2 / var
        (J ~ c0 (x - x0)^2: -2 log L, sigma_x^2 = 1 / c0)."""
        if pr is None:
            return 0.0
        i = pr[0]
        J = md * np.asarray(res_arr[i - 1:i + 2]) ** 2 / var
        c = np.polyfit(np.asarray(xs[i - 1:i + 2]), J, 2)
        if c[0] <= 0:
            return 0.0
        (x0, p0, _), (x1, p1, _) = pr[1], pr[2]
        dpdx = (p1 - p0) / (x1 - x0)
        c_new = float(c[0])
        vv = float(v @ v)
        if S is not None and vv > 0:
            rho = var_along(v, S) / (vv * var)  # noise along v / white in-band noise
            c_new = max(float(c[0]) - prior_c, 0.0) / rho + prior_c if rho > 0 else c_new
        return dpdx**2 / c_new if c_new > 0 else 0.0

    # the stiffness prior's curvature in J: lam[1] (x / ln f)^2 / var
    kb_prior_c = lam[1] / (var * math.log(kb_prior[1]) ** 2) if lam[1] and kb_prior[1] > 1 else 0.0

    def peak_var(S) -> tuple[float, float, float]:
        """(linear, stiffness, speed) parts of the peak's variance for a noise of spectrum ``S``
        (None: white in the band at ``var``)."""
        v_lin = float(var * g @ Gg) if S is None else var_along(u_lin, S)
        return (v_lin, curvature_term(kb_curve, res_curve, prof_kb, prof_dirs.get("kb", np.zeros(1)), kb_prior_c, S),
                curvature_term(sig_grid, res_sig, prof_sig, prof_dirs.get("speed", np.zeros(1)), 0.0, S))

    def rel(v_: float) -> float | None:
        return math.sqrt(v_) / p_down if p_down > 0 and math.isfinite(v_) and v_ >= 0 else None

    white = peak_var(None)
    parts = white if S_noise is None else peak_var(S_noise)
    sig_rel = rel(sum(parts))
    sigma_parts: dict[str, Any] = {"linear": rel(parts[0]), "kb": rel(parts[1]), "speed": rel(parts[2]),
                                   "white_in_band": rel(sum(white)),
                                   "spectrum": "white" if S_noise is None else "local", "failed": None}
    # a fit no noise excursion explains: a bogie with no or a negative load, or a bogie centred
    # outside the record (found on an edge transient: +214 % on an fm-tape record). Its sigma
    # says the peak is not determined (FAILED_FIT_SIGMA), not what the noise would give.
    if any(float(s[j]) <= 0 for j, c in enumerate(comps) if c[1] == "static"):
        sigma_parts["failed"] = "a bogie's fitted load is <= 0"
    elif any(not 0 <= k <= m for k in ks):
        sigma_parts["failed"] = "a bogie's fitted centre is outside the record"
    if sigma_parts["failed"] is not None:
        sig_rel = max(sig_rel or 0.0, FAILED_FIT_SIGMA)

    static = [float(s[j]) for j, c in enumerate(comps) if c[1] == "static"]
    info: dict[str, Any] = {
        "nfft": None, "window": (start, stop), "flat": (start, stop), "kb_fit_n_per_m": kb_fit,
        "scales": [float(v) for v in s], "load_scales": static, "t_fit_s": [float(k) / fs for k in ks],
        "band_rms_residual": float(res), "source": source, "template_source": source,
        "speed_kmh": float(speed_kmh) * sigma, "speed_scale": sigma, "n_bogies": len(specs),
        "kb_prior_n_per_m": float(kb_prior[0]), "stiffness_scale": kb_fit / float(kb_prior[0]),
        "peak_sigma_rel": sig_rel, "located": located, "template_dt_s": template_dt,
        "peak_sigma_parts": sigma_parts,
    }
    if keep_stages:
        info["stages"] = {"band_acceleration": y, "band_fit": A @ s}
    return disp, info


#: Width [Hz] of the boxcar over which the residual's periodogram is averaged into the noise
#: spectrum of the peak's uncertainty (:func:`_noise_spectrum`): wide enough to average several
#: independent periodogram bins of a 1.25 s record (0.8 Hz apart), narrow against the band
#: (2-30 Hz) so that a noise that is not white in it (hum leaking past 30 Hz, a rising tape
#: noise) is seen where the templates are.
NOISE_SMOOTH_HZ = 4.0
#: Window [s] over which the envelope of the peak's influence on the record is averaged into
#: the weights of the noise estimate: several cycles of the band's middle (10 Hz) and short
#: against a 1.25 s record, so that its edges do not enter (0.1 s and 0.4 s gave the same
#: sigma within 10 % on in-model records).
NOISE_WINDOW_S = 0.2
#: ``peak_sigma_rel`` of a fit that has failed (a bogie's load <= 0 or its centre outside the
#: record): 100 %, so that the 95 % interval spans a factor of about 50 and says so.
FAILED_FIT_SIGMA = 1.0


def _rfft_weights(nfreq: int) -> np.ndarray:
    """Weights of an even-length rfft's bins that sum them over the whole circle (DC and Nyquist once)."""
    w = np.full(nfreq, 2.0)
    w[0] = w[-1] = 1.0
    return w


def _noise_spectrum(r: np.ndarray, dirs: np.ndarray, fs: float, smooth_hz: float,
                    weights: np.ndarray | None = None) -> np.ndarray:
    """The noise's power spectrum [per sample, rfft bins of ``2 len(r)`` rounded up to a power of
    two] from a least-squares residual ``r``, its depletion along the fitted directions undone.

    A residual is the noise with its projection on the fitted directions (``dirs``' columns)
    taken out: at rfft bin ``k``, ``E |R_k|^2 = S_k (n - h_k)`` for a noise spectrum ``S`` smooth
    on the scale of the fitted directions' spectra, with ``h_k = sum_j |Q_jk|^2`` the leverage of
    bin ``k`` (``Q`` an orthonormal basis of ``dirs``, ``sum_k`` of ``h`` over the circle ``=
    nfft p``). ``S`` is the ratio of ``|R|^2`` and ``n - h``, each averaged over ``smooth_hz``.
    Without the correction the spectrum is low exactly where the templates are: the residual is
    orthogonal to them.
    """
    n = r.size
    nfft = 1 << max(1, int(math.ceil(math.log2(max(2 * n, 2)))))
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    P = np.abs(np.fft.rfft(r * w, nfft)) ** 2
    d = np.asarray(dirs, dtype=float)
    nrm = np.linalg.norm(d, axis=0)
    d = d[:, nrm > 0] / nrm[nrm > 0]
    h = np.zeros(P.size)
    if d.shape[1]:
        U, sv, _ = np.linalg.svd(d, full_matrices=False)
        Q = U[:, sv > 1e-8 * sv[0]]
        h = np.sum(np.abs(np.fft.rfft(Q * w[:, None], nfft, axis=0)) ** 2, axis=1)
    width = max(1, int(round(smooth_hz / (fs / nfft))))
    ker = np.ones(width)
    num = np.convolve(P, ker, mode="same")
    n_in = float(np.sum(w**2))
    den = np.convolve(np.maximum(n_in - h, 0.0), ker, mode="same")
    return num / np.maximum(den, 1e-3 * n_in * width)


__all__ = ["as_specs", "model_fit_displacement"]

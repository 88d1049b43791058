"""Better displacement methods than the thesis's 15 Hz route, registered on import.

The sleeper's deflection under a bogie is one-sided and lasts a few tenths of a second: most of
it lies below 10 Hz and its mean is not zero, so any high-pass takes part of it away. These
methods recover it from the record instead of filtering it out.

``quiet``
    Integration constrained by the record's quiet stretches. The section is cut so that the
    sleeper is at rest at both ends (the listing's windows run from mid vehicle to mid vehicle;
    a whole run starts and ends with no train). The mean acceleration is removed; the sensor's
    own low-frequency roll-off (a Butterworth high-pass of known corner and order, from the
    charge amplifier's data) is undone by its exact inverse filter; the result is integrated
    twice (trapezoid). The unknown initial state of the roll-off (``order`` values), the unknown
    initial velocity and displacement, and the residual offset make the error a polynomial in
    time of degree ``order + 2``, which is fitted to the two quiet stretches (where the true
    displacement is zero) and removed. No high-pass is applied.
``fft-inverse``
    The FFT route with the roll-off undone by a regularised (Tikhonov) inverse
    ``H* / (|H|^2 + lam^2)`` and a low high-pass corner: the frequency-domain counterpart of
    ``quiet`` for records without quiet stretches.
``model-fit``
    Estimation through the model: per bogie, simulated sleeper accelerations (through the same
    roll-off) are fitted to the measured acceleration in the band where it is reliable (default
    2-30 Hz, zero-phase band-pass on both), over a grid of ballast stiffness with the load scale
    and the passing time free; the displacement is read off the fitted model. Needs the
    vehicle(s), speed and site. **Inverse crime**: on synthetic data made by the same model it
    is flattered; its robustness is measured with a perturbed model (different kb and damping)
    in :mod:`trackaccel.accuracy`.

References
----------
Thesis 4.9 (the FFT route these improve on) and 4.11 (the model); Tikhonov regularisation of
deconvolution as in e.g. Hansen, *Discrete Inverse Problems* (SIAM 2010), ch. 4.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import signal as sps
from scipy.integrate import cumulative_trapezoid

from trackaccel.errors import ParameterError
from trackaccel.signal.integrate import PRESETS, fft_double_integrate, register_method

Window = tuple[int, int] | None


def _section(n: int, window: Window) -> tuple[int, int]:
    start, stop = (0, n) if window is None else (int(window[0]), int(window[1]))
    if not (0 <= start < stop <= n):
        raise ParameterError(f"window {start}:{stop} samples lies outside the record (0:{n})")
    return start, stop


def rolloff_inverse_sos(fs: float, corner_hz: float, order: int) -> np.ndarray:
    """SOS of the exact inverse of the digital Butterworth high-pass ``(order, corner_hz)``.

    The high-pass has ``order`` zeros at z = 1, so the inverse has poles there (integrators):
    stable only over a finite section, where its unknown start state is a polynomial.
    """
    z, p, k = sps.butter(order, corner_hz, btype="highpass", fs=fs, output="zpk")
    return sps.zpk2sos(p, z, 1.0 / k)


def undo_rolloff(acc: np.ndarray, fs: float, corner_hz: float, order: int) -> np.ndarray:
    """Apply the exact inverse of the sensor's roll-off high-pass from rest (see above)."""
    if order <= 0 or corner_hz <= 0:
        return np.asarray(acc, dtype=float).copy()
    return sps.sosfilt(rolloff_inverse_sos(fs, corner_hz, order), acc)


def quiet_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    quiet_s: float = 0.03,
    rolloff_hz: float = 1.0,
    rolloff_order: int = 2,
    poly_degree: int | None = None,
    offset: str = "mean",
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement by double integration constrained to zero over the section's quiet ends.

    Parameters
    ----------
    acc : ndarray [m/s^2]
        Acceleration (positive up).
    fs : float [Hz]
    window : (int, int), optional
        Section [samples] whose first and last ``quiet_s`` seconds the sleeper is at rest in.
        Default the whole record. Outside the section the result is zero.
    quiet_s : float [s]
        Length of each quiet stretch (default 0.03 s: at 130 km/h the nearest axle of a wagon
        at mid vehicle stays > 5 m, i.e. > 6 / beta, from the sleeper over the stretch).
    rolloff_hz : float [Hz]
        Corner of the sensor/charge-amplifier roll-off to undo (0 = leave it).
    rolloff_order : int
        Order of that Butterworth high-pass.
    poly_degree : int, optional
        Degree of the polynomial fitted to the quiet stretches; default 3 (for a 2nd-order
        roll-off: its start state, initial velocity and displacement; without the correction the
        cubic also takes up part of the roll-off's distortion). Two short stretches fix value and slope at each end, so a degree above 3
        is not identifiable (``(t^2 - 1)^2`` vanishes there with its slope).
    offset : {"mean", "none"}
        ``mean``: remove the section's mean acceleration first (needed when the record still
        carries the tape's DC offset). Undoing the roll-off turns any residual offset e into a
        quartic ``e omega^2 t^4 / 24`` that the end constraints cannot see, so the mean (which
        is not exactly the offset under a roll-off) costs about 3 % on a 0.8 s window.
        ``none``: the offset was removed beforehand (e.g. from the quiet stretch before the
        train); then the inverse is exact.
    keep_stages : bool

    Returns
    -------
    disp : ndarray [m]
    info : dict
        ``window``, ``flat`` (the section between the quiet stretches), ``nfft`` None, and the
        RMS of the fitted residual over the quiet stretches ``quiet_rms_m``.

    References
    ----------
    Thesis 4.9 (double integration); the sleeper at rest before and after a bogie, 4.7.
    """
    acc = np.asarray(acc, dtype=float)
    n = acc.size
    start, stop = _section(n, window)
    q = int(round(quiet_s * fs))
    if q < 2 or 2 * q >= stop - start:
        raise ParameterError(
            f"quiet stretches of {quiet_s} s ({q} samples each) do not fit in the section of "
            f"{stop - start} samples")
    deg = 3 if poly_degree is None else int(poly_degree)
    if not 0 <= deg <= 8:
        raise ParameterError(f"poly_degree must be 0-8, got {deg}")
    if offset not in ("mean", "none"):
        raise ParameterError(f"offset must be 'mean' or 'none', got {offset!r}")
    a = acc[start:stop] - (acc[start:stop].mean() if offset == "mean" else 0.0)
    a_true = undo_rolloff(a, fs, rolloff_hz, rolloff_order) if rolloff_hz else a
    dt = 1.0 / fs
    v = cumulative_trapezoid(a_true, dx=dt, initial=0.0)
    d = cumulative_trapezoid(v, dx=dt, initial=0.0)
    m = stop - start
    tt = (np.arange(m) - m / 2) / (m / 2)  # scaled to [-1, 1] for conditioning
    qi = np.r_[0:q, m - q:m]
    coef = np.polynomial.polynomial.polyfit(tt[qi], d[qi], deg)
    d_fit = d - np.polynomial.polynomial.polyval(tt, coef)
    disp = np.zeros(n)
    disp[start:stop] = d_fit
    info: dict[str, Any] = {"nfft": None, "window": (start, stop), "flat": (start + q, stop - q),
                            "quiet_rms_m": float(np.sqrt(np.mean(d_fit[qi] ** 2))), "poly_degree": deg}
    if keep_stages:
        info["stages"] = {"rolloff_undone": a_true, "raw_displacement": d}
    return disp, info


def fft_inverse_integrate(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    taper: int = 2000,
    pad: int = 32000,
    detrend: str = "endpoints",
    rolloff_hz: float = 1.0,
    rolloff_order: int = 2,
    reg: float = 0.05,
    highpass_hz: float = 0.5,
    order: int = 4,
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """FFT double integration with the sensor roll-off undone by a regularised inverse.

    The thesis's steps (:func:`~trackaccel.signal.integrate.fft_double_integrate`) with its
    high-pass moved down to ``highpass_hz`` (applied in the frequency domain, exactly zero
    phase) and the spectrum multiplied by ``conj(H) / (|H|^2 + reg^2)``, H the analog
    Butterworth roll-off ``(rolloff_order, rolloff_hz)``.

    Parameters
    ----------
    acc : ndarray [m/s^2]
    fs : float [Hz]
    window, taper, pad, detrend, order
        As in the thesis route (``pad`` longer by default: 1 s each side).
    rolloff_hz : float [Hz]
    rolloff_order : int
    reg : float [-]
        Tikhonov parameter: the inverse gain is capped near ``1 / (2 reg)`` where |H| ~ reg.
    highpass_hz : float [Hz]
        Zero-phase high-pass corner (-6 dB) of the result.

    Returns
    -------
    disp : ndarray [m]
    info : dict
    """
    if reg <= 0:
        raise ParameterError(f"reg must be > 0, got {reg}")
    from trackaccel.signal.filters import highpass_gain_zero_phase
    from trackaccel.signal.integrate import _prepare, flat_region

    a1, w, a2, padded, lead, nfft, sec = _prepare(acc, fs, window, taper, pad, detrend)
    spec = np.fft.rfft(padded)
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    if rolloff_hz > 0 and rolloff_order > 0:
        b, a = sps.butter(rolloff_order, 2 * np.pi * rolloff_hz, btype="highpass", analog=True)
        _, h = sps.freqs(b, a, worN=2 * np.pi * f)
        spec = spec * np.conj(h) / (np.abs(h) ** 2 + reg**2)
    dspec = np.zeros_like(spec)
    dspec[1:] = spec[1:] / (-((2 * np.pi * f[1:]) ** 2))
    if highpass_hz > 0:
        dspec = dspec * highpass_gain_zero_phase(f, highpass_hz, order)
    raw = np.fft.irfft(dspec, nfft)
    disp = raw[lead:lead + a2.size].copy()
    info = {"nfft": nfft, "window": sec, "flat": flat_region(sec, int(taper))}
    if keep_stages:
        info["stages"] = {"detrended": a1, "window": w, "windowed": a2, "freq_hz": f,
                          "acc_spectrum": np.abs(np.fft.rfft(padded)) / nfft,
                          "disp_spectrum": np.abs(dspec) / nfft, "raw_displacement": disp}
    return disp, info


# ----------------------------------------------------------------------------------------------
# model fit
# ----------------------------------------------------------------------------------------------


def _bandpass(x: np.ndarray, fs: float, lo: float, hi: float) -> np.ndarray:
    sos = sps.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    return sps.sosfiltfilt(sos, x)


def model_fit_displacement(
    acc: np.ndarray,
    fs: float,
    *,
    window: Window = None,
    bogies: tuple = (),
    speed_kmh: float = 100.0,
    site: int = 1,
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
    keep_stages: bool = False,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Displacement read off the model fitted to the measured acceleration.

    For each ballast stiffness of ``kb_grid``: each bogie's simulated sleeper acceleration
    (:func:`trackaccel.synth.response.bogie_response`) is passed through the roll-off and the
    band-pass; its passing time is found by cross-correlation within ``search_s`` of the guess
    (default: bogies equally spaced in the section); the load scales are fitted by linear least
    squares. The stiffness with the smallest band residual wins (refined by a parabola through
    the neighbouring grid points in log kb); the displacement is the fitted sum of the bogies'
    simulated displacements.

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
    site : int
        Sets the defect of the simulated runs.
    kb_grid : tuple of float [N/m]
    zeta_b : float, optional
        Ballast damping ratio of the model (default the model's).
    band_hz : (float, float) [Hz]
        Band where the measured acceleration is trusted.
    rolloff_hz, rolloff_order
        The sensor roll-off applied to the simulated accelerations.
    t_guess_s : tuple of float [s], optional
        Guessed passing time of each bogie centre from the section start.
    search_s : float [s]
        Half-width of the search for a common shift of the guessed times; each bogie is then
        refined within a quarter of it.
    load_prior : float [-]
        Relative uncertainty of the bogies' loads (the consist's axle loads): the load scales
        are pulled towards 1 with weight (noise variance / load_prior^2), which keeps a noisy
        window from trading a soft track against a light load. 0 = free scales.
    kb_prior : (float, float) [N/m, -]
        Log-normal prior on the ballast stiffness: median and factor of one standard deviation
        (30 MN/m, x/÷ 2: the range of ballast/formation stiffness per rail seat in the
        literature the thesis reviews, and its own 17-43 MN/m). A factor <= 1 turns it off.
    split_dynamic : bool
        Where the simulator gives the response in parts (the beam source: constant wheel loads,
        and the dip's P2 force), fit a scale to each part: the dip's dynamics, the least certain
        part of any model (dip geometry, contact), then cannot bias the quasi-static estimate.
    dynamic_prior : float [-]
        Relative uncertainty of the dynamic part's scale (pulled towards 1); 0 = free.
    source : {"beam", "model"}
        Simulator of the templates.

    Returns
    -------
    disp : ndarray [m]
    info : dict
        ``kb_fit_n_per_m``, ``scales``, ``t_fit_s``, ``band_rms_residual``.
    """
    from trackaccel.synth.response import BogieSpec, bogie_response

    if not bogies:
        raise ParameterError("model-fit needs the bogies in the section (bogies=...)")
    specs = [b if isinstance(b, BogieSpec) else BogieSpec(str(b[0]), None if b[1] is None else float(b[1]))
             for b in bogies]
    acc = np.asarray(acc, dtype=float)
    n = acc.size
    start, stop = _section(n, window)
    m = stop - start
    lo, hi = band_hz
    if not 0 < lo < hi < fs / 2:
        raise ParameterError(f"band_hz must satisfy 0 < low < high < fs/2, got {band_hz!r}")
    # the fit runs on the band-passed signals decimated to ~32 samples per cycle of the band's top
    dec = max(1, int(fs // (32 * hi)))
    y = _bandpass(acc - acc[start:stop].mean(), fs, lo, hi)[start:stop][::dec]
    md = y.size
    if not t_guess_s:
        t_guess_s = tuple((i + 0.5) * m / fs / len(specs) for i in range(len(specs)))
    if len(t_guess_s) != len(specs):
        raise ParameterError("t_guess_s needs one time per bogie")
    hp = sps.butter(rolloff_order, rolloff_hz, btype="highpass", fs=fs, output="sos") if rolloff_hz > 0 else None

    def place(full: np.ndarray, first: int, size: int) -> np.ndarray:
        """``full`` (a template) with its first sample at section index ``first``, cut to ``size``."""
        out = np.zeros(size)
        j0, j1 = max(first, 0), min(first + full.size, size)
        if j1 > j0:
            out[j0:j1] = full[j0 - first:j1 - first]
        return out

    lam = [0.0, 0.0]  # weights of the load and stiffness priors, set from the noise once (below)
    wdyn = 1.0 / dynamic_prior**2 if dynamic_prior > 0 else 0.0  # relative to the load prior's

    def solve(A, kinds):
        """Scales: least squares, static parts pulled towards 1 (the consist's axle loads) with
        weight lam, dynamic parts (the dip's force, least certain) with lam * wdyn."""
        if lam[0] == 0:
            return np.linalg.lstsq(A, y, rcond=None)[0]
        w = np.array([lam[0] if k == "static" else lam[0] * wdyn for k in kinds])
        G = A.T @ A + np.diag(w)
        return np.linalg.solve(G, A.T @ y + w)

    def fit_for_kb(kb):
        comps = []  # (bogie index, kind, band-passed acc template, its first index, disp, its first index)
        for bi, spec in enumerate(specs):
            r = bogie_response(spec, float(speed_kmh), int(site), float(kb), float(fs), source, zeta_b)
            parts = r.parts if (r.parts and split_dynamic) else {"static": (r.disp, r.acc)}
            for kind, (d_p, a_p) in parts.items():
                a_t = -np.asarray(a_p)  # responses are positive down; records positive up
                pad = int(fs)  # room for the roll-off and the band-pass to act before and after
                a_t = np.r_[np.zeros(pad), a_t, np.zeros(pad)]
                if hp is not None:
                    a_t = sps.sosfilt(hp, a_t)
                i_r0 = int(round(r.t[0] * fs)) - pad  # template sample 0 relative to the bogie centre
                ph = (-i_r0) % dec  # keep the decimated template on the section's decimated grid
                a_b = _bandpass(a_t, fs, lo, hi)[ph::dec]
                comps.append((bi, kind, a_b, (i_r0 + ph) // dec, -np.asarray(d_p), int(round(r.t[0] * fs))))
        kinds = [c[1] for c in comps]
        ks = [int(round(tg * fs / dec)) for tg in t_guess_s]

        def design(ks):
            return np.column_stack([place(c[2], ks[c[0]] + c[3], md) for c in comps])

        # 1) one common shift of all the bogies (the guesses share the window's error) ...
        tot = design(ks).sum(axis=1)
        cc = sps.correlate(y, tot, mode="full", method="fft")
        lags = np.arange(-(md - 1), md)
        ok = np.abs(lags * dec / fs) <= search_s
        shift = int(lags[ok][np.argmax(cc[ok])])
        ks = [k + shift for k in ks]
        A = design(ks)
        s = solve(A, kinds)
        # 2) ... then each bogie within a quarter of the search, against what the others leave
        for _sweep in range(2):
            for b in range(len(specs)):
                mine = [j for j, c in enumerate(comps) if c[0] == b]
                others = A @ s - sum((s[j] * A[:, j] for j in mine), np.zeros(md))
                # the bogie's own template with its current scales, on its own (unshifted) axis
                full0 = comps[mine[0]]
                n_t = max(comps[j][2].size for j in mine)
                tmpl = np.zeros(n_t)
                for j in mine:
                    tmpl[: comps[j][2].size] += s[j] * comps[j][2] if abs(s[j]) > 1e-6 else comps[j][2]
                cc = sps.correlate(y - others, tmpl, mode="full", method="fft")
                centre = np.arange(-(n_t - 1), md) - full0[3]
                ok = np.abs((centre - ks[b]) * dec / fs) <= search_s / 4
                if ok.any():
                    ks[b] = int(centre[ok][np.argmax(cc[ok])])
            A = design(ks)
            s = solve(A, kinds)
        w = np.array([lam[0] if k == "static" else lam[0] * wdyn for k in kinds])
        pen = float(np.sum(w * (s - 1) ** 2))
        if lam[1]:
            pen += lam[1] * (math.log(kb / kb_prior[0]) / math.log(kb_prior[1])) ** 2
        res = float(np.sqrt((np.sum((y - A @ s) ** 2) + pen) / md))
        D = np.column_stack([place(c[4], ks[c[0]] * dec + c[5], m) for c in comps])
        return res, s, [k * dec / fs for k in ks], D

    if load_prior > 0 or kb_prior[1] > 1:
        # noise variance of the band from an unconstrained fit at the middle of the grid, per
        # independent sample of the band (2 (hi - lo) T of them: the decimated samples are not)
        r0 = fit_for_kb(kb_grid[len(kb_grid) // 2])[0]
        var = r0**2 * md / max(1.0, 2 * (hi - lo) * m / fs)
        lam[0] = var / load_prior**2 if load_prior > 0 else 0.0
        lam[1] = var if kb_prior[1] > 1 else 0.0
    results = [fit_for_kb(kb) for kb in kb_grid]
    res = np.array([r[0] for r in results])
    i = int(np.argmin(res))
    kb_fit = float(kb_grid[i])
    if 0 < i < len(kb_grid) - 1:
        x = np.log(np.asarray(kb_grid[i - 1:i + 2], dtype=float))
        cpar = np.polyfit(x, res[i - 1:i + 2], 2)
        if cpar[0] > 0:
            xv = -cpar[1] / (2 * cpar[0])
            if x[0] <= xv <= x[2]:
                kb_fit = float(math.exp(xv))
                results_fit = fit_for_kb(kb_fit)
                if results_fit[0] <= res[i]:
                    results = results + [results_fit]
                    i = len(results) - 1
    best = results[i]
    _, s, times, D = best
    disp = np.zeros(n)
    disp[start:stop] = D @ s
    info = {"nfft": None, "window": (start, stop), "flat": (start, stop), "kb_fit_n_per_m": kb_fit,
            "scales": [float(v) for v in s], "t_fit_s": [float(t) for t in times],
            "band_rms_residual": float(best[0]), "source": source}
    return disp, info


register_method("quiet", quiet_integrate,
                "double integration pinned to zero over the quiet ends, sensor roll-off undone")
register_method("fft-inverse", fft_inverse_integrate,
                "FFT route with the sensor roll-off regularised-inverted and a 0.5 Hz high-pass")
register_method("model-fit", model_fit_displacement,
                "model fitted to the acceleration in its reliable band; displacement read off the model")

PRESETS.setdefault("fft-low", {"method": "fft", "detrend": "endpoints", "taper": 2000, "pad": 32000,
                               "dc_bins": 1, "highpass_hz": 2.0, "order": 4, "highpass_domain": "frequency"})
PRESETS.setdefault("fft-inverse", {"method": "fft-inverse", "taper": 2000, "pad": 32000, "rolloff_hz": 1.0,
                                   "rolloff_order": 2, "reg": 0.05, "highpass_hz": 0.5, "order": 4})
#: The context-free default (docs/accuracy.md): the study's "fft 5 Hz" route, for a record whose
#: run (bogies, speed, site) is unknown; its peak is biased low (-56 % at realistic noise).
PRESETS.setdefault("fft-5hz", {"method": "fft", "detrend": "endpoints", "taper": 2000, "pad": 32000,
                               "dc_bins": 1, "highpass_hz": 5.0, "order": 4, "highpass_domain": "frequency"})
PRESETS.setdefault("quiet", {"method": "quiet", "quiet_s": 0.03, "rolloff_hz": 1.0, "rolloff_order": 2})
#: The recommended default (docs/accuracy.md): needs the context bogies, speed_kmh, site and
#: t_guess_s; call it on the whole run record so one stiffness serves every bogie.
PRESETS.setdefault("model-fit", {"method": "model-fit", "source": "model", "kb_grid": (15e6, 25e6, 40e6, 60e6),
                                 "band_hz": (2.0, 30.0), "load_prior": 0.15, "kb_prior": (30e6, 2.0),
                                 "rolloff_hz": 1.0, "rolloff_order": 2})

_unused = fft_double_integrate
